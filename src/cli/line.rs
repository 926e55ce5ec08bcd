//! `ssa-drl line check`: per-section minimum running time against the schedule.

use std::process::ExitCode;

use clap::Subcommand;
use ssa_drl::sim::reference::schedule_check;

use super::LineArg;

#[derive(Debug, Subcommand)]
pub enum LineCommand {
    /// Validate the line and print each section's minimum running time, slack and feasibility.
    Check {
        #[command(flatten)]
        line: LineArg,
    },
}

pub fn run(command: LineCommand) -> anyhow::Result<ExitCode> {
    let LineCommand::Check { line } = command;
    let line = line.load()?;
    println!(
        "line: {} ({} sections)",
        line.source().display(),
        line.sections().len()
    );
    println!(
        "{:<8} {:>9} {:>12} {:>12} {:>9}  note",
        "section", "length_m", "scheduled_s", "min_time_s", "slack_s"
    );
    for section in line.sections() {
        let check = schedule_check(section, line.vehicle());
        let note = if check.feasible {
            String::new()
        } else if check.uses_alternative {
            format!(
                "infeasible; the pipeline uses the alternative {:.3} s",
                check.planned_time_s
            )
        } else {
            "infeasible; no feasible alternative recorded".to_string()
        };
        println!(
            "{:<8} {:>9.0} {:>12.3} {:>12.1} {:>9.1}  {}",
            section.id,
            section.length_m,
            section.scheduled_time_s,
            check.min_running_time_s,
            check.slack_s,
            note
        );
    }
    Ok(ExitCode::SUCCESS)
}
