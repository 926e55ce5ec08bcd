//! `ssa-drl shield audit`: the shield's guarantee, tested adversarially on every section.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rayon::prelude::*;
use ssa_drl::shield::audit::{grid_game_outside, Auditor, SectionAudit, Source};
use ssa_drl::shield::{Shield, ShieldConfig};
use ssa_drl::sim::env::{EnvConfig, TrainEnv};

use super::LineArg;

#[derive(Debug, clap::Subcommand)]
pub enum ShieldCommand {
    /// Drive the shielded environment on all sections with random, constant, bang-bang, crawling, fuzzed,
    /// alternating and edge-of-W actions, then decide every action level from a grid of start
    /// states inside W; exit non-zero on any overspeed or other violation.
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
    /// Worker threads (default: all cores). The counts do not depend on it.
    #[arg(long)]
    jobs: Option<usize>,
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
    if args.jobs == Some(0) {
        anyhow::bail!("--jobs must be at least 1");
    }
    let line = args.line.load()?;
    let sections = line.sections();
    let per_section = args.steps.div_ceil(sections.len() as u64);
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(jobs) = args.jobs {
        pool = pool.num_threads(jobs);
    }
    let pool = pool.build().context("starting the worker threads")?;
    // Sections in parallel, and each section's episodes and start steps inside it; each phase
    // timed on its own.
    let shields = pool.install(|| {
        sections
            .par_iter()
            .map(|section| -> anyhow::Result<Shield> {
                let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default())?;
                Shield::new(&env, &ShieldConfig::default())
                    .with_context(|| format!("building the shield of {}", section.id))
            })
            .collect::<anyhow::Result<Vec<_>>>()
    })?;
    let auditors: Vec<Auditor> = sections
        .iter()
        .zip(&shields)
        .map(|(section, shield)| Auditor::new(shield, section))
        .collect();
    let started = Instant::now();
    let mut audits = pool.install(|| {
        auditors
            .par_iter()
            .map(|a| a.drive_episodes(per_section, args.seed))
            .collect::<Result<Vec<_>, _>>()
    })?;
    let drive_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let starts: Vec<SectionAudit> = pool.install(|| {
        auditors
            .par_iter()
            .map(|a| a.check_start_states(args.speeds_per_state))
            .collect()
    });
    let starts_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let outside: Vec<u64> = pool.install(|| {
        shields
            .par_iter()
            .map(|shield| grid_game_outside(shield, args.grid_cell))
            .collect()
    });
    let grid_s = started.elapsed().as_secs_f64();
    for ((a, s), o) in audits.iter_mut().zip(&starts).zip(outside) {
        a.add(s);
        a.grid_cells_outside = o;
    }
    let mut total = SectionAudit {
        section: "total".into(),
        ..SectionAudit::default()
    };
    println!(
        "{:<8} {:>9} {:>11} {:>13} {:>9} {:>7} {:>5} {:>8} {:>11} {:>8}",
        "section",
        "episodes",
        "steps",
        "interventions",
        "overspeed",
        "breach",
        "ltl",
        "starts",
        "start-acts",
        "other"
    );
    for a in &audits {
        print_row(a);
        total.add(a);
    }
    print_row(&total);
    let sources: Vec<&str> = Source::ALL.iter().map(|s| s.name()).collect();
    println!(
        "covered: {} shielded steps in {} episodes ({} sources in turn: {}); {} start states \
         (every step x monitor state x {} speeds in [0, S_k(q)]) x {} proposed actions = {} \
         decisions; grid game at {} m/s",
        total.steps,
        total.episodes,
        sources.len(),
        sources.join(", "),
        total.start_states,
        args.speeds_per_state + 1,
        2 * ShieldConfig::default().action_levels,
        total.start_actions,
        args.grid_cell
    );
    println!(
        "{} overspeed events (environment), {} limit breaches (independent check), {} episodes \
         rejected by the recursive LTL evaluator, {} violations in all",
        total.overspeed,
        total.limit_breaches,
        total.ltl_violations,
        total.violations(),
    );
    println!(
        "wall time on {} threads: driving {:.1} s ({:.3e} shielded steps/s), start states {:.1} s \
         ({:.3e} decisions/s), grid game {:.1} s",
        pool.current_num_threads(),
        drive_s,
        total.steps as f64 / drive_s,
        starts_s,
        total.start_actions as f64 / starts_s,
        grid_s
    );
    Ok(if total.violations() == 0 {
        ExitCode::SUCCESS
    } else {
        eprintln!("error: the shield's guarantee was violated (see the counts above)");
        ExitCode::FAILURE
    })
}

fn print_row(a: &SectionAudit) {
    let other = a.outside_w
        + a.no_safe_action
        + a.not_stopped
        + a.empty_start_sets
        + a.start_failures
        + a.grid_cells_outside;
    println!(
        "{:<8} {:>9} {:>11} {:>13} {:>9} {:>7} {:>5} {:>8} {:>11} {:>8}",
        a.section,
        a.episodes,
        a.steps,
        a.interventions,
        a.overspeed,
        a.limit_breaches,
        a.ltl_violations,
        a.start_states,
        a.start_actions,
        other
    );
}
