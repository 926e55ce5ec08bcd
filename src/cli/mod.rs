//! Command-line arguments (clap derive) and the commands they run. Errors surface through anyhow
//! with the library's messages (file, key, problem) and a non-zero exit.

mod controller;
mod line;
mod optimal;
mod plan;
mod publish;
mod report;
mod reproduce;
mod run;
mod shield;
mod simulate;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// `--version`: the package version and the commit the binary was built from (`build.rs`).
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("SSA_DRL_GIT_COMMIT"),
    ", dirty: ",
    env!("SSA_DRL_GIT_DIRTY"),
    ")"
);

#[derive(Debug, Parser)]
#[command(
    name = "ssa-drl",
    version = VERSION,
    about = "Safe DRL (SSA-DRL) for urban-rail train control"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect a line file.
    Line {
        #[command(subcommand)]
        command: line::LineCommand,
    },
    /// Run one episode with a fixed policy and write its trajectory to Parquet.
    Simulate(simulate::SimulateArgs),
    /// Minimum-energy speed profiles by dynamic programming (the optimal-control baseline).
    Optimal(optimal::OptimalArgs),
    /// Run a pipeline's cells (resuming an earlier run) and write their Parquet tables.
    Run(run::RunArgs),
    /// Dry run: each cell of a pipeline with whether and why it would run, and the projected cost.
    Plan(plan::PlanArgs),
    /// The paper's whole evaluation (section IV): basic, transfer, robustness and
    /// additional-learner experiments into one results tree, then the report with paper-vs-ours.
    ReproduceAll(reproduce::ReproduceArgs),
    /// The post-posed shield: adversarial audit of its guarantee.
    Shield {
        #[command(subcommand)]
        command: shield::ShieldCommand,
    },
    /// Rebuild the paper's tables and figures from a pipeline's Parquet results.
    Report(report::ReportArgs),
    /// A slim copy of a results tree's finished cells, to commit (training rows of the steps and
    /// interventions tables dropped; saved models of chosen cells only).
    Publish(publish::PublishArgs),
    /// A finished shield or ssa cell as one deployable controller file (policy, shield tables,
    /// section, tree settings, provenance).
    Export(controller::ExportArgs),
    /// Drive one episode in the simulator with an exported controller.
    Drive(controller::DriveArgs),
    /// Micro-benchmarks: median and p99 per measurement.
    Bench {
        /// What to measure.
        #[arg(value_enum)]
        topic: ssa_drl::bench::Topic,
    },
}

/// `--line FILE`, shared by every command that reads a line.
#[derive(Debug, clap::Args)]
pub struct LineArg {
    /// Line file (default: the shipped pipelines/lines/chengdu-line17.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    line: Option<PathBuf>,
}

impl LineArg {
    pub fn load(&self) -> anyhow::Result<ssa_drl::sim::line::Line> {
        Ok(match &self.line {
            Some(path) => ssa_drl::sim::line::Line::load(path)?,
            None => ssa_drl::sim::line::Line::shipped(),
        })
    }
}

pub fn main() -> ExitCode {
    end_quietly_on_a_closed_pipe();
    let args = Args::parse();
    match run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Rust ignores SIGPIPE, so a `println!` into a pipe its reader closed (`ssa-drl plan | head`)
/// panics with a backtrace. Restore the default action: the process ends silently, as any Unix
/// tool does. A run killed this way resumes like any interrupted run (its finished cells are kept).
fn end_quietly_on_a_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: called first in `main`, before any thread exists; SIG_DFL is a valid disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::Line { command } => line::run(command),
        Command::Simulate(args) => simulate::run(args),
        Command::Optimal(args) => optimal::run(args),
        Command::Run(args) => run::run(args),
        Command::Plan(args) => plan::run(args),
        Command::ReproduceAll(args) => reproduce::run(args),
        Command::Shield { command } => shield::run(command),
        Command::Report(args) => report::run(args),
        Command::Publish(args) => publish::run(args),
        Command::Export(args) => controller::export(args),
        Command::Drive(args) => controller::drive(args),
        Command::Bench { topic } => bench(topic),
    }
}

fn bench(topic: ssa_drl::bench::Topic) -> anyhow::Result<ExitCode> {
    for m in ssa_drl::bench::run_topic(topic) {
        println!("{m}");
    }
    Ok(ExitCode::SUCCESS)
}
