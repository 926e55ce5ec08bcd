//! `ssa-drl simulate`: one episode with a fixed policy, trajectory written to Parquet.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use ssa_drl::baselines::fixed::{FixedController, FixedPolicy};
use ssa_drl::results::trajectory::trajectory_batch;
use ssa_drl::results::write_parquet_atomic;
use ssa_drl::sim::env::{EnvConfig, TrainEnv};
use ssa_drl::sim::episode::run_episode;

use super::LineArg;

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Section id: up-1 ... up-8, down-1 ... down-8.
    #[arg(long)]
    section: String,
    /// flat-out | switching:<coast_from_m> | constant:<a>
    #[arg(long, default_value = "flat-out")]
    policy: FixedPolicy,
    /// Distance step (m); default: the section's (the paper's step count).
    #[arg(long, value_name = "M")]
    dx: Option<f64>,
    /// Output Parquet file (one row per step).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    #[command(flatten)]
    line: LineArg,
}

pub fn run(args: SimulateArgs) -> anyhow::Result<ExitCode> {
    let line = args.line.load()?;
    let section = line.section(&args.section)?;
    let config = EnvConfig {
        dx_m: args.dx,
        ..EnvConfig::default()
    };
    let env = TrainEnv::new(section, line.vehicle(), &config)?;
    let controller = FixedController::new(args.policy, section, line.vehicle());
    let episode = run_episode(&env, |s| controller.action(&env, s))?;
    let policy = args.policy.to_string();
    let batch = trajectory_batch(&section.id, &policy, &episode.transitions)?;
    let metadata = vec![
        (
            "ssa_drl.version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
        ("ssa_drl.section".to_string(), section.id.clone()),
        ("ssa_drl.policy".to_string(), policy.clone()),
        (
            "ssa_drl.line_file".to_string(),
            line.source().display().to_string(),
        ),
        ("ssa_drl.dx_m".to_string(), env.step_span(0).1.to_string()),
        (
            "ssa_drl.scheduled_time_s".to_string(),
            env.scheduled_time_s().to_string(),
        ),
    ];
    write_parquet_atomic(&args.out, &batch, &metadata)
        .with_context(|| format!("writing the trajectory of {}", section.id))?;
    let s = &episode.summary;
    println!(
        "{} {} steps={} time={:.1} s (scheduled {:.1} s) traction={:.2} kWh regen={:.2} kWh net={:.2} kWh overspeed_steps={} stopped={} short={:.2} m return={:.1}",
        section.id,
        policy,
        s.steps,
        s.running_time_s,
        env.scheduled_time_s(),
        s.energy_traction_kwh,
        s.energy_regen_kwh,
        s.energy_net_kwh(),
        s.overspeed_steps,
        s.stopped,
        s.stop_short_m,
        s.return_
    );
    println!("wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
