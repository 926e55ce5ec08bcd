//! `ssa-drl publish RESULTS --to DIR`: a slim copy of a results tree's finished cells to commit
//! (`ssa_drl::pipeline::publish`), e.g. the paper campaign's `results/reference/`.

use std::path::PathBuf;
use std::process::ExitCode;

use ssa_drl::pipeline::publish::{publish, ModelSelection};

#[derive(Debug, clap::Args)]
pub struct PublishArgs {
    /// Results folder to publish from (a pipeline's or `reproduce-all`'s).
    results: PathBuf,
    /// Folder to publish into (created; cells already there unchanged are skipped).
    #[arg(long, value_name = "DIR")]
    to: PathBuf,
    /// Sections whose basic-experiment SSA-DRL cells keep their saved model (default: the
    /// sources of the transfer and robustness experiments). `--models ""` keeps none.
    #[arg(
        long,
        value_name = "SECTIONS",
        value_delimiter = ',',
        default_value = "up-8,down-8,up-1,down-1"
    )]
    models: Vec<String>,
    /// Seed of the cells that keep their model.
    #[arg(long, default_value_t = 1)]
    models_seed: u64,
}

pub fn run(args: PublishArgs) -> anyhow::Result<ExitCode> {
    let models = ModelSelection {
        sections: args.models.into_iter().filter(|s| !s.is_empty()).collect(),
        seed: args.models_seed,
    };
    let out = publish(&args.results, &args.to, &models)?;
    println!(
        "published {} cells ({:.1} MB, {} saved models) into {}; {} unchanged",
        out.written,
        out.bytes as f64 / 1e6,
        out.models,
        args.to.display(),
        out.unchanged
    );
    if !out.unfinished.is_empty() {
        println!(
            "note: {} unfinished cells not published, e.g. {}",
            out.unfinished.len(),
            out.unfinished[0].display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
