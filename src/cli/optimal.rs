//! `ssa-drl optimal`: the minimum-energy speed profile (dynamic programming) per section and
//! variant, printed one line each; with `--section` and `--out` the trajectory goes to Parquet.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rayon::prelude::*;
use ssa_drl::baselines::optimal::{
    distance_model_shift, refinement_study, Objective, OptimalConfig, OptimalSolution, Refinement,
    RefinementRow, Rules, Solver, TimeLimit,
};
use ssa_drl::results::trajectory::trajectory_batch;
use ssa_drl::results::write_parquet_atomic;
use ssa_drl::sim::env::EnvConfig;
use ssa_drl::sim::line::Section;
use ssa_drl::sim::reward::RewardWeights;

use super::LineArg;

#[derive(Debug, clap::Args)]
pub struct OptimalArgs {
    /// Section id (up-1 ... down-8); default: all sixteen, in parallel.
    #[arg(long)]
    section: Option<String>,
    /// Running-time limit (s); default: the scheduled time and the scheduled time + --extra-time.
    #[arg(long, value_name = "S")]
    time: Option<f64>,
    /// Extra running time (s) of the second row per section and variant; 0: scheduled time only.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 30.0,
        conflicts_with = "time"
    )]
    extra_time: f64,
    /// The switching rules whose trajectory `--out` writes: free | switching.
    #[arg(long = "variant", default_value = "switching")]
    rules: Rules,
    /// What the DP minimises at the running time: `energy` (net energy, the baseline) or
    /// `reward` (the paper's reward without its terminal and comfort terms: where the reward
    /// itself puts its optimum, with a sweep over --time).
    #[arg(long, default_value = "energy")]
    objective: Objective,
    /// Output Parquet file (one row per step); needs --section.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Distance step (m); default: the section's (the environment's).
    #[arg(long, value_name = "M")]
    dx: Option<f64>,
    /// A reward weight other than table1's, by its pipeline name (`[env.reward]`), e.g.
    /// `step_speed=0`; repeatable. The objective `reward` then prices steps with it.
    #[arg(long = "reward", value_name = "KEY=VALUE")]
    reward: Vec<String>,
    /// Speed grid spacing (m/s).
    #[arg(long, value_name = "MPS", default_value_t = OptimalConfig::default().speed_step_mps)]
    speed_step: f64,
    /// Non-zero action levels per sign (action grid spacing 1 / levels).
    #[arg(long, value_name = "N", default_value_t = OptimalConfig::default().action_levels_per_side)]
    action_levels: u32,
    /// Grid refinement study instead, at the scheduled time: the solver's speed and action steps
    /// halved, and dx and the speed step halved.
    #[arg(long, conflicts_with_all = ["out", "time"])]
    refinement: bool,
    #[command(flatten)]
    line: LineArg,
}

pub fn run(args: OptimalArgs) -> anyhow::Result<ExitCode> {
    let line = args.line.load()?;
    let sections: Vec<&Section> = match &args.section {
        Some(id) => vec![line.section(id)?],
        None => {
            if args.out.is_some() {
                anyhow::bail!("--out writes one section's trajectory: give --section too");
            }
            line.sections().iter().collect()
        }
    };
    let config = OptimalConfig {
        rules: args.rules,
        time: TimeLimit::Scheduled { extra_s: 0.0 },
        objective: args.objective,
        env: EnvConfig {
            dx_m: args.dx,
            reward: reward_weights(&args.reward)?,
            ..EnvConfig::default()
        },
        speed_step_mps: args.speed_step,
        action_levels_per_side: args.action_levels,
    };
    if args.refinement {
        return refinement(&sections, line.vehicle(), &config);
    }
    let limits: Vec<TimeLimit> = match args.time {
        Some(t) => vec![TimeLimit::Fixed(t)],
        None if args.extra_time == 0.0 => vec![TimeLimit::Scheduled { extra_s: 0.0 }],
        None => vec![
            TimeLimit::Scheduled { extra_s: 0.0 },
            TimeLimit::Scheduled {
                extra_s: args.extra_time,
            },
        ],
    };
    let start = Instant::now();
    let results: Vec<Vec<OptimalSolution>> = sections
        .par_iter()
        .map(|section| -> anyhow::Result<Vec<OptimalSolution>> {
            let solver = Solver::new(section, line.vehicle(), &config)?;
            let mut out = Vec::new();
            for rules in Rules::ALL {
                for &limit in &limits {
                    out.push(solver.solve(rules, limit)?);
                }
            }
            Ok(out)
        })
        .collect::<anyhow::Result<_>>()?;
    let wall_s = start.elapsed().as_secs_f64();
    for solution in results.iter().flatten() {
        print_line(solution);
    }
    println!(
        "solved {} profiles on {} sections in {wall_s:.2} s wall ({} rayon threads)",
        results.iter().map(Vec::len).sum::<usize>(),
        sections.len(),
        rayon::current_num_threads()
    );
    if let Some(out) = &args.out {
        let solution = results[0]
            .iter()
            .find(|s| s.rules == args.rules)
            .expect("both rule sets were solved");
        write_trajectory(out, solution, &line, &config)?;
        println!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `KEY=VALUE` pairs as the weights of `[env.reward]`: unknown keys and bad values are errors
/// naming them.
fn reward_weights(pairs: &[String]) -> anyhow::Result<RewardWeights> {
    let mut table = toml::Table::new();
    for pair in pairs {
        let (key, value) = pair
            .split_once('=')
            .with_context(|| format!("--reward {pair}: expected KEY=VALUE"))?;
        let value: f64 = value
            .trim()
            .parse()
            .with_context(|| format!("--reward {pair}: `{value}` is not a number"))?;
        table.insert(key.trim().to_string(), toml::Value::Float(value));
    }
    let weights: RewardWeights = table
        .try_into()
        .map_err(|e| anyhow::anyhow!("--reward: {e}"))?;
    weights
        .check()
        .map_err(|(key, problem)| anyhow::anyhow!("--reward {key}: {problem}"))?;
    Ok(weights)
}

fn print_line(s: &OptimalSolution) {
    let summary = &s.episode.summary;
    println!(
        "{} {} T={:.3} s achieved={:.3} s net={:.4} kWh traction={:.4} kWh regen={:.4} kWh overspeed_steps={} stopped={} return={:.1} lambda={:.3e} /s passes={}",
        s.section,
        s.rules.as_str(),
        s.time_limit_s.unwrap_or(f64::NAN),
        s.running_time_s(),
        s.energy_net_kwh(),
        s.energy_traction_kwh(),
        s.energy_regen_kwh(),
        summary.overspeed_steps,
        summary.stopped,
        summary.return_,
        s.lambda_kwh_per_s,
        s.passes
    );
}

fn write_trajectory(
    out: &std::path::Path,
    solution: &OptimalSolution,
    line: &ssa_drl::sim::line::Line,
    config: &OptimalConfig,
) -> anyhow::Result<()> {
    let policy = solution.rules.policy_name();
    let batch = trajectory_batch(&solution.section, policy, &solution.episode.transitions)?;
    let metadata = vec![
        (
            "ssa_drl.version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
        ("ssa_drl.section".to_string(), solution.section.clone()),
        ("ssa_drl.policy".to_string(), policy.to_string()),
        (
            "ssa_drl.line_file".to_string(),
            line.source().display().to_string(),
        ),
        (
            "ssa_drl.time_limit_s".to_string(),
            solution.time_limit_s.unwrap_or(f64::NAN).to_string(),
        ),
        (
            "ssa_drl.optimal.speed_step_mps".to_string(),
            config.speed_step_mps.to_string(),
        ),
        (
            "ssa_drl.optimal.action_levels_per_side".to_string(),
            config.action_levels_per_side.to_string(),
        ),
        (
            "ssa_drl.optimal.lambda_kwh_per_s".to_string(),
            solution.lambda_kwh_per_s.to_string(),
        ),
    ];
    write_parquet_atomic(out, &batch, &metadata)
        .with_context(|| format!("writing the optimal trajectory of {}", solution.section))?;
    Ok(())
}

/// The grid refinement study at the scheduled time, both variants: the solver's grids (speed and
/// action step) halved, and the distance and speed step halved, with the environment's own
/// change under the latter for the base profile's actions.
fn refinement(
    sections: &[&Section],
    vehicle: &ssa_drl::sim::vehicle::Vehicle,
    config: &OptimalConfig,
) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    let rows: Vec<Vec<String>> = sections
        .par_iter()
        .map(|section| -> anyhow::Result<Vec<String>> {
            let study = refinement_study(section, vehicle, config)?;
            let mut lines: Vec<String> = study.iter().map(RefinementRow::to_string).collect();
            for row in study.iter().filter(|r| r.refinement == Refinement::Distance) {
                let (dt_s, dnet_kwh) =
                    distance_model_shift(section, vehicle, config, &row.base)?;
                lines.push(format!(
                    "{} {} distance model shift: the base actions on dx/2, to the last step: {dt_s:+.3} s, net {dnet_kwh:+.4} kWh",
                    row.base.section,
                    row.base.rules.as_str(),
                ));
            }
            Ok(lines)
        })
        .collect::<anyhow::Result<_>>()?;
    for row in rows.iter().flatten() {
        println!("{row}");
    }
    println!(
        "refinement study of {} sections in {:.2} s wall",
        sections.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
