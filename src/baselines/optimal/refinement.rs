//! The grid refinement study of the optimal-control baseline: the DP's optimum again with its
//! own grids halved ([`Refinement::Solver`]) and with the distance step halved
//! ([`Refinement::Distance`], which changes the environment too), so a reader can see how far
//! the reported optimum is from converged. Apart from the solver: it only calls it.

use super::{OptimalConfig, OptimalError, OptimalSolution, Rules, Solver};
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Section;
use crate::sim::vehicle::Vehicle;

/// Which grids a refinement study halves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Refinement {
    /// The DP's own grids, the speed step and the action step, on the same environment: how far
    /// the reported optimum is from the environment's (the solver's convergence).
    Solver,
    /// The distance step and the speed step. Halving dx changes the environment itself: a step
    /// holds its action over dx with forces and resistance at the entry speed and efficiencies at
    /// the mean speed, so the model's own error is first order in dx. Measured with one fixed
    /// control ([`distance_model_shift`]: the base optimum's actions, each held over both half
    /// steps): on the 40 m steps of up-5 the same actions run 0.50 s slower on dx/2, worth
    /// 0.3 kWh at its price of time, which is the size of the optimum's change there (+0.22 kWh,
    /// 1.3 % of its net); on down-7 their net energy rises by 0.14 kWh (less regeneration), more
    /// than the optimum's change there (+0.06 kWh). That is the environment moving, not the
    /// solver; [`Refinement::Solver`] is the solver's own convergence.
    Distance,
}

impl Refinement {
    pub const ALL: [Refinement; 2] = [Refinement::Solver, Refinement::Distance];

    pub fn as_str(self) -> &'static str {
        match self {
            Refinement::Solver => "solver",
            Refinement::Distance => "distance",
        }
    }

    /// `config` with this study's grids halved.
    pub fn refine(self, section: &Section, config: &OptimalConfig) -> OptimalConfig {
        match self {
            Refinement::Solver => OptimalConfig {
                speed_step_mps: config.speed_step_mps / 2.0,
                action_levels_per_side: config.action_levels_per_side * 2,
                ..config.clone()
            },
            Refinement::Distance => OptimalConfig {
                env: EnvConfig {
                    dx_m: Some(config.env.dx_m.unwrap_or(section.default_dx_m) / 2.0),
                    ..config.env.clone()
                },
                speed_step_mps: config.speed_step_mps / 2.0,
                ..config.clone()
            },
        }
    }
}

/// One comparison of the refinement study: the same rules and time limit on the base grids
/// and on the refined ones.
#[derive(Debug, Clone, PartialEq)]
pub struct RefinementRow {
    pub refinement: Refinement,
    pub base: OptimalSolution,
    pub refined: OptimalSolution,
}

impl RefinementRow {
    /// Refined minus base net energy (kWh).
    pub fn change_kwh(&self) -> f64 {
        self.refined.energy_net_kwh() - self.base.energy_net_kwh()
    }

    pub fn percent_of_net(&self) -> f64 {
        100.0 * self.change_kwh() / self.base.energy_net_kwh().abs()
    }

    pub fn percent_of_traction(&self) -> f64 {
        100.0 * self.change_kwh() / self.base.energy_traction_kwh()
    }

    /// The study's criterion: the change of net energy is below 1 % of the traction energy.
    ///
    /// Why not 1 % of the net energy: net = traction - regeneration, and a grid's error acts on
    /// both flows, so relative to net it is amplified by (traction + regen) / |net|: 23x on
    /// down-6 (net 1.9 kWh of 22.9 kWh traction), 9x on down-7 (net -5.8 kWh of 22.5 kWh). A 1 %
    /// bound on net would ask the grids for 0.05 % of the flows there; the traction energy,
    /// what the profile draws, is the scale the error lives on. Under the distance refinement
    /// the change is moreover the environment's own (see [`Refinement::Distance`]). Both
    /// percentages are printed, so a reader sees the change of net as well.
    pub fn within_one_percent(&self) -> bool {
        self.percent_of_traction().abs() < 1.0
    }
}

/// One line: section, rules, refinement, time limit, both solutions' energies and running
/// times, the change in % of net and of traction energy, and `ok` / `OVER` for the criterion.
impl std::fmt::Display for RefinementRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (b, r) = (&self.base, &self.refined);
        write!(
            f,
            "{} {} {} T={:.3} s base net={:.4} kWh traction={:.4} kWh ({:.3} s) refined net={:.4} \
             kWh traction={:.4} kWh ({:.3} s) change={:+.3} % of net, {:+.3} % of traction {}",
            b.section,
            b.rules.as_str(),
            self.refinement.as_str(),
            b.time_limit_s.unwrap_or(f64::NAN),
            b.energy_net_kwh(),
            b.energy_traction_kwh(),
            b.running_time_s(),
            r.energy_net_kwh(),
            r.energy_traction_kwh(),
            r.running_time_s(),
            self.percent_of_net(),
            self.percent_of_traction(),
            if self.within_one_percent() {
                "ok"
            } else {
                "OVER"
            }
        )
    }
}

/// The grid refinement study of one section: both variants under `config.time` on `config`'s
/// grids, and again with each [`Refinement`]: one row per refinement and rule set.
pub fn refinement_study(
    section: &Section,
    vehicle: &Vehicle,
    config: &OptimalConfig,
) -> Result<Vec<RefinementRow>, OptimalError> {
    let both = |config: &OptimalConfig| {
        let solver = Solver::new(section, vehicle, config)?;
        Rules::ALL
            .iter()
            .map(|&v| solver.solve(v, config.time))
            .collect::<Result<Vec<_>, _>>()
    };
    let base = both(config)?;
    let mut rows = Vec::new();
    for refinement in Refinement::ALL {
        let refined = both(&refinement.refine(section, config))?;
        rows.extend(
            base.iter()
                .zip(refined)
                .map(|(base, refined)| RefinementRow {
                    refinement,
                    base: base.clone(),
                    refined,
                }),
        );
    }
    Ok(rows)
}

/// The environment's own change under [`Refinement::Distance`] for one fixed control: `base`'s
/// actions replayed on the environment with dx halved, each held over the two half steps of its
/// step, up to the start of `base`'s last step (whose stopping action is solved for, not held).
/// Returns the change of running time (s) and net energy (kWh) at that point, fine minus base.
pub fn distance_model_shift(
    section: &Section,
    vehicle: &Vehicle,
    config: &OptimalConfig,
    base: &OptimalSolution,
) -> Result<(f64, f64), OptimalError> {
    let fine_config = Refinement::Distance.refine(section, config);
    let fine = TrainEnv::new(section, vehicle, &fine_config.env)?;
    let last = base.episode.transitions.len() - 1;
    let at_last = &base.episode.transitions[last].state;
    let base_net_kwh: f64 = base.episode.transitions[..last]
        .iter()
        .map(|t| t.step.energy_traction_kwh - t.step.energy_regen_kwh)
        .sum();
    let mut state = fine.initial_state();
    let mut net_kwh = 0.0;
    while !state.done && (state.step as usize) < 2 * last {
        let step = fine.transition(&state, base.actions[state.step as usize / 2])?;
        net_kwh += step.energy_traction_kwh - step.energy_regen_kwh;
        state = step.next;
    }
    Ok((state.time_s - at_last.time_s, net_kwh - base_net_kwh))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::optimal::tests::TIGHT_TIME_S;
    use crate::sim::line::Line;

    /// Checks one section's refinement study against its criterion and prints its numbers: every
    /// profile meets its limit within [`TIGHT_TIME_S`] (so the grids are compared at the same
    /// running time) and never overspeeds.
    fn check_refinement(id: &str) {
        let line = Line::shipped();
        let section = line.section(id).unwrap();
        let config = OptimalConfig::default();
        for row in refinement_study(section, line.vehicle(), &config).unwrap() {
            println!("{row}");
            let (b, f) = (&row.base, &row.refined);
            for sol in [b, f] {
                let slack_s = sol.time_limit_s.unwrap() - sol.running_time_s();
                assert!(
                    (0.0..TIGHT_TIME_S).contains(&slack_s),
                    "{id} {:?}: {slack_s} s under the limit",
                    sol.rules
                );
                assert_eq!(sol.episode.summary.overspeed_steps, 0);
            }
            assert!(row.within_one_percent(), "{id} {row:?}");
            if row.refinement == Refinement::Distance {
                let (dt_s, dnet_kwh) =
                    distance_model_shift(section, line.vehicle(), &config, b).unwrap();
                println!(
                    "{id} {}: the base actions on dx/2: {dt_s:+.3} s, net {dnet_kwh:+.4} kWh",
                    b.rules.as_str()
                );
            }
        }
    }

    /// The refinement study on the two sections that bound it: up-5 (40.8 m steps, the largest
    /// change of net energy under the distance refinement, 1.3 %: the environment's own dx
    /// error) and down-6 (regeneration nearly cancels traction: net 1.9 kWh of 22.9 kWh).
    /// All sixteen: `ssa-drl optimal --refinement`.
    #[test]
    fn halving_the_grids_changes_the_optimum_by_less_than_one_percent() {
        for id in ["up-5", "down-6"] {
            check_refinement(id);
        }
    }
}
