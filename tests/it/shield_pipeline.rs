//! Real pipeline output of learned, shielded cells checked against the static limit by code that
//! does not use the shield, the environment or the table's own overspeed flag
//! ([`pipeline_support::limit`]): SAC and DDPG, `shield` and `ssa` variants, both replacement
//! rules, at the paper's step counts; every recorded training and execution episode.

use crate::pipeline_support;

use pipeline_support::limit::{assert_steps_under_limit, step_excess, Coverage};
use pipeline_support::*;
use ssa_drl::sim::line::Line;

#[test]
fn shielded_learned_cells_stay_under_the_static_limit_by_an_independent_check() {
    let dir = temp_dir("shield-limit");
    let sections = ["up-1", "down-4"];
    let text = format!(
        "name = \"limit\"\nexperiment = \"basic\"\nline = \"{LINE}\"\n[grid]\n\
         sections = [\"up-1\", \"down-4\"]\nalgos = [\"sac\", \"ddpg\"]\n\
         variants = [\"shield\", \"ssa\"]\nseeds = [1]\n\
         [grid.sweep]\n\"shield.replacement\" = [\"closest\", \"witness\"]\n\
         [budget]\nepisodes = 2\nexecution_episodes = 2\n\
         [sac]\nhidden = [16, 16]\n[ddpg]\nhidden = [16, 16]\n\
         [training]\nbatch_size = 16\nrecord_every = 1\n[ssa]\nactor_hidden = [16, 16]\n"
    );
    let pipeline = dir.join("limit.toml");
    std::fs::write(&pipeline, text).unwrap();
    let results = dir.join("r");
    let summary = run_pipeline_ok(&pipeline, &results, &["--jobs", "2"]);
    assert!(
        summary.contains("16 cells (shard 0/1): 16 ran"),
        "{summary}"
    );

    let line = Line::shipped();
    let mut total = Coverage::default();
    let mut interventions = 0;
    for algo in ["sac", "ddpg"] {
        for variant in ["shield", "ssa"] {
            for section in sections {
                for replacement in ["closest", "witness"] {
                    let cell = results.join(format!(
                        "experiment=basic/algo={algo}/variant={variant}/section={section}/seed=1/\
                         shield_replacement={replacement}"
                    ));
                    let c = assert_steps_under_limit(&cell, line.section(section).unwrap());
                    // Two training and two execution episodes, all recorded.
                    assert_eq!(c.episodes, 4, "{}", cell.display());
                    total.episodes += c.episodes;
                    total.steps += c.steps;
                    total.breakpoints += c.breakpoints;
                    total.max_ratio = total.max_ratio.max(c.max_ratio);
                    interventions += read_batches(&cell.join("interventions.parquet"))
                        .iter()
                        .map(|b| b.num_rows())
                        .sum::<usize>();
                }
            }
        }
    }
    // Not vacuous: the shield corrected the learners, the runs crossed limit changes inside
    // steps, and came close to the limit.
    assert_eq!(total.steps, 8 * 4 * (146 + 54));
    assert!(interventions > 0);
    assert!(total.breakpoints > 0, "{total:?}");
    assert!(total.max_ratio > 0.5, "{total:?}");
}

/// The checker itself: up-1 has 80 km/h to 240 m, 120 km/h to 1025 m, 80 km/h to the stop at
/// 1470 m. A step that ends under both limits but crosses a breakpoint too fast is caught.
#[test]
fn the_chord_check_sees_a_breakpoint_inside_a_step() {
    let line = Line::shipped();
    let s = line.section("up-1").unwrap();
    let (v80, v120) = (80.0 / 3.6, 120.0 / 3.6);
    let excess = |x0, v0, x1, v1| step_excess(s, x0, v0, x1, v1).0;
    // Into the 80 km/h piece from 120 km/h, under 80 at the end, over it at 1025 m.
    assert!(excess(1020.0, v120 - 1.0, 1030.0, v80 - 1.0) > 0.0);
    assert!(excess(1020.0, v80, 1030.0, v80 - 0.5) <= 0.0);
    // Out of the first 80 km/h piece: over 80 at 240 m though under 120 at the end.
    assert!(excess(230.0, v80 - 0.1, 250.0, v80 + 2.0) > 0.0);
    assert!(excess(235.0, v80 - 1.0, 245.0, v80 + 0.5) <= 0.0);
    // The stopping point: moving there breaks its limit of 0.
    assert!(excess(1460.0, 3.0, 1470.0, 0.01) > 0.0);
    assert!(excess(1460.0, 3.0, 1470.0, 0.0) <= 0.0);
    assert_eq!(
        step_excess(s, 1020.0, v80, 1030.0, v80).2,
        1,
        "one breakpoint inside"
    );
}
