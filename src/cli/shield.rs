//! `ssa-drl shield audit`: the shield's guarantee, tested adversarially on every section.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use ssa_drl::shield::audit::{audit_section, AuditConfig, SectionAudit};
use ssa_drl::shield::{Shield, ShieldConfig};
use ssa_drl::sim::env::{EnvConfig, TrainEnv};

use super::LineArg;

#[derive(Debug, clap::Subcommand)]
pub enum ShieldCommand {
    /// Drive the shielded environment on all sections with random, constant +1, constant -1,
    /// bang-bang, crawling and fuzzed actions; exit non-zero on any overspeed or other violation.
    Audit(AuditArgs),
}

#[derive(Debug, clap::Args)]
pub struct AuditArgs {
    /// Shielded steps in total, split evenly over the sections.
    #[arg(long, default_value_t = 1_000_000)]
    steps: u64,
    /// Seed of the random and fuzzed action sequences.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Speeds per (step, monitor state) in the start-state check inside W.
    #[arg(long, default_value_t = 64)]
    speeds_per_state: u32,
    /// Cell size (m/s) of the grid game cross-check.
    #[arg(long, default_value_t = 0.1)]
    grid_cell: f64,
    #[command(flatten)]
    line: LineArg,
}

pub fn run(command: ShieldCommand) -> anyhow::Result<ExitCode> {
    match command {
        ShieldCommand::Audit(args) => audit(args),
    }
}

fn audit(args: AuditArgs) -> anyhow::Result<ExitCode> {
    if !(args.grid_cell.is_finite() && args.grid_cell > 0.0) {
        anyhow::bail!(
            "--grid-cell {} must be a positive speed (m/s)",
            args.grid_cell
        );
    }
    let line = args.line.load()?;
    let sections = line.sections();
    let per_section = args.steps.div_ceil(sections.len() as u64);
    let started = Instant::now();
    let mut total = SectionAudit {
        section: "total".into(),
        ..SectionAudit::default()
    };
    println!(
        "{:<8} {:>9} {:>11} {:>13} {:>9} {:>7} {:>8} {:>10} {:>8}",
        "section",
        "episodes",
        "steps",
        "interventions",
        "overspeed",
        "breach",
        "monitor",
        "starts",
        "other"
    );
    for section in sections {
        let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default())?;
        let shield = Shield::new(&env, &ShieldConfig::default())
            .with_context(|| format!("building the shield of {}", section.id))?;
        let config = AuditConfig {
            steps: per_section,
            seed: args.seed,
            speeds_per_state: args.speeds_per_state,
            grid_cell_mps: Some(args.grid_cell),
        };
        let a = audit_section(&shield, section, &config)
            .with_context(|| format!("auditing {}", section.id))?;
        print_row(&a);
        total.add(&a);
    }
    print_row(&total);
    println!(
        "{} shielded steps, {} overspeed events, {} violations in all, {:.1} s",
        total.steps,
        total.overspeed,
        total.violations(),
        started.elapsed().as_secs_f64()
    );
    Ok(if total.violations() == 0 {
        ExitCode::SUCCESS
    } else {
        eprintln!("error: the shield's guarantee was violated (see the counts above)");
        ExitCode::FAILURE
    })
}

fn print_row(a: &SectionAudit) {
    let other =
        a.outside_w + a.no_safe_action + a.not_stopped + a.empty_start_sets + a.grid_cells_outside;
    println!(
        "{:<8} {:>9} {:>11} {:>13} {:>9} {:>7} {:>8} {:>10} {:>8}",
        a.section,
        a.episodes,
        a.steps,
        a.interventions,
        a.overspeed,
        a.limit_breaches,
        a.monitor_violations,
        a.start_states,
        other
    );
}
