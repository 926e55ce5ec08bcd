//! `ssa-drl export` (a finished cell as one controller file) and `ssa-drl drive` (an episode
//! with an exported controller in the simulator).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use ssa_drl::controller::{ChosenBy, Controller};
use ssa_drl::results::trajectory::trajectory_batch;
use ssa_drl::results::{write_parquet_atomic, Columns};
use ssa_drl::sim::episode::{EpisodeSummary, Transition};

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// A finished shield or ssa cell's folder (with `_cell.toml` and `model.safetensors`).
    cell: PathBuf,
    /// The controller file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// The line file the cell ran on, where it is neither the compiled-in line nor
    /// `pipelines/<line_file>`.
    #[arg(long, value_name = "FILE")]
    line: Option<PathBuf>,
}

pub fn export(args: ExportArgs) -> anyhow::Result<ExitCode> {
    let artifact = ssa_drl::pipeline::export::export(&args.cell, args.line.as_deref())?;
    ssa_drl::pipeline::export::write(&artifact, &args.out)?;
    println!(
        "wrote {}: {} on {} behind the {} protection (cell {}, results model {})",
        args.out.display(),
        artifact.policy_kind.as_str(),
        artifact.section,
        artifact.protection.as_str(),
        artifact.provenance.cell_key,
        artifact.provenance.results_model
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, clap::Args)]
pub struct DriveArgs {
    /// An exported controller file.
    controller: PathBuf,
    /// Deadline for one decision (ms): a tree not finished by then gives way to the shield's
    /// replacement.
    #[arg(long, value_name = "MS", default_value_t = 10.0)]
    deadline_ms: f64,
    /// Write the episode's trajectory (one row per step, with the decisions) to this Parquet file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

pub fn drive(args: DriveArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.deadline_ms.is_finite() && args.deadline_ms > 0.0,
        "--deadline-ms: {} must be a positive number of milliseconds",
        args.deadline_ms
    );
    let mut controller = Controller::load(&args.controller)?
        .with_deadline(Duration::from_secs_f64(args.deadline_ms / 1000.0));
    let steps = controller.drive()?;
    let section = controller.artifact().section.clone();
    let transitions: Vec<Transition> = steps
        .iter()
        .map(|s| Transition {
            state: s.state.env,
            step: s.checked.step,
        })
        .collect();
    let mut summary = EpisodeSummary::default();
    for t in &transitions {
        summary.add(&t.step);
    }
    let count = |by: ChosenBy| steps.iter().filter(|s| s.decision.chosen_by == by).count();
    let mut times: Vec<f64> = steps
        .iter()
        .map(|s| s.decision.elapsed.as_secs_f64())
        .collect();
    times.sort_by(f64::total_cmp);
    println!(
        "{section}: {} steps, time {:.1} s (scheduled {:.1} s), net energy {:.2} kWh, overspeed \
         steps {}, stopped {}; protects {} (tree {}, shield {}, deadline fallbacks {}); decision \
         time median {:.3} ms, max {:.3} ms",
        summary.steps,
        summary.running_time_s,
        controller.shield().env().scheduled_time_s(),
        summary.energy_net_kwh(),
        summary.overspeed_steps,
        summary.stopped,
        steps.len() - count(ChosenBy::Policy),
        count(ChosenBy::Tree),
        count(ChosenBy::Shield),
        count(ChosenBy::DeadlineFallback),
        1e3 * times[times.len() / 2],
        1e3 * times[times.len() - 1],
    );
    if let Some(out) = &args.out {
        let policy = controller.artifact().policy_kind.as_str();
        let batch = Columns::new()
            .columns_of(&trajectory_batch(&section, policy, &transitions)?)
            .f64("proposed_action", steps.iter().map(|s| s.decision.proposed))
            .dict(
                "chosen_by",
                steps.iter().map(|s| s.decision.chosen_by.as_str()),
            )
            .string(
                "reason",
                steps
                    .iter()
                    .map(|s| s.decision.reason.as_deref().unwrap_or("")),
            )
            .f64(
                "decision_s",
                steps.iter().map(|s| s.decision.elapsed.as_secs_f64()),
            )
            .into_batch("drive")?;
        let p = &controller.artifact().provenance;
        let metadata = vec![
            ("ssa_drl.version".to_string(), p.version.clone()),
            ("ssa_drl.cell_key".to_string(), p.cell_key.clone()),
            (
                "ssa_drl.results_model_version".to_string(),
                p.results_model.to_string(),
            ),
            ("ssa_drl.section".to_string(), section.clone()),
        ];
        write_parquet_atomic(out, &batch, &metadata)
            .with_context(|| format!("writing the trajectory of {section}"))?;
        println!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}
