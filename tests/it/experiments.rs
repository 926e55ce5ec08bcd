//! The transfer, robustness and ablation experiment kinds end to end on tiny budgets: pipeline ->
//! Parquet -> the report's table5, fig:robustnessv and fig:Adexp from real results. Checks the
//! partitions, the noise test, the maximum step against the environment's own step count, the
//! shield's supervision curve against the executed speeds, and `--jobs 1` vs `--jobs 2` rows.

use crate::pipeline_support;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, UInt32Type};
use arrow_array::RecordBatch;
use pipeline_support::*;
use ssa_drl::sim::env::{EnvConfig, TrainEnv};
use ssa_drl::sim::line::Line;
use ssa_drl_report::inspect;

/// Coarse distance steps keep the dev-build tests short (the shield and tree work at any dx).
const DX_M: f64 = 100.0;

fn pipeline(dir: &Path, name: &str, body: &str) -> PathBuf {
    let text = format!(
        "name = \"{name}\"\nline = \"{LINE}\"\n{body}\n[budget]\nepisodes = 3\n\
         execution_episodes = 2\n[env]\ndx_m = {DX_M}\n"
    );
    let path = dir.join(format!("{name}.toml"));
    fs::write(&path, text).unwrap();
    path
}

/// The record batches of one table of a cell.
fn table(cell: &Path, name: &str) -> Vec<RecordBatch> {
    read_batches(&cell.join(format!("{name}.parquet")))
}

fn f64s(batches: &[RecordBatch], name: &str) -> Vec<f64> {
    batches
        .iter()
        .flat_map(|b| {
            let c = b.column_by_name(name).unwrap_or_else(|| panic!("{name}"));
            c.as_primitive::<Float64Type>().values().to_vec()
        })
        .collect()
}

fn u32s(batches: &[RecordBatch], name: &str) -> Vec<u32> {
    batches
        .iter()
        .flat_map(|b| {
            let c = b.column_by_name(name).unwrap_or_else(|| panic!("{name}"));
            c.as_primitive::<UInt32Type>().values().to_vec()
        })
        .collect()
}

fn phases(batches: &[RecordBatch]) -> Vec<String> {
    strings(batches, "phase")
}

/// A dictionary-encoded string column.
fn strings(batches: &[RecordBatch], name: &str) -> Vec<String> {
    batches
        .iter()
        .flat_map(|b| {
            let c = b.column_by_name(name).unwrap_or_else(|| panic!("{name}"));
            let dict = c.as_dictionary::<Int32Type>();
            let values = dict.values().as_string::<i32>();
            dict.keys()
                .values()
                .iter()
                .map(|&k| values.value(k as usize).to_string())
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The environment's step count of a section at the tests' dx.
fn n_steps(section: &str) -> u32 {
    let line = Line::shipped();
    let config = EnvConfig {
        dx_m: Some(DX_M),
        ..EnvConfig::default()
    };
    TrainEnv::new(line.section(section).unwrap(), line.vehicle(), &config)
        .unwrap()
        .n_steps()
}

/// Rows that must agree between runs: the wall-time and per-step timing columns removed.
fn comparable(dir: &Path) -> BTreeMap<PathBuf, Vec<RecordBatch>> {
    deterministic_rows(dir)
        .into_iter()
        .map(|(path, batches)| {
            let batches = batches
                .into_iter()
                .map(|b| {
                    let keep: Vec<usize> = (0..b.num_columns())
                        .filter(|&i| {
                            !["get_action_s", "transition_s"]
                                .contains(&b.schema().field(i).name().as_str())
                        })
                        .collect();
                    b.project(&keep).unwrap()
                })
                .collect();
            (path, batches)
        })
        .collect()
}

/// Every finite supervision value bounds the speed the shielded train reached there.
fn assert_supervised(steps: &[RecordBatch]) {
    let sup = f64s(steps, "supervision_kmh");
    let v = f64s(steps, "v_end_kmh");
    let finite = sup.iter().filter(|s| s.is_finite()).count();
    assert!(finite * 10 >= sup.len() * 9, "{finite} of {}", sup.len());
    for (s, v) in sup.iter().zip(&v) {
        if s.is_finite() {
            assert!(
                *v <= s + 1e-6,
                "speed {v} km/h above the supervision {s} km/h"
            );
        }
    }
}

/// Every recorded step of a shielded cell under the static limit, checked from the steps table
/// and the line data without the shield ([`pipeline_support::limit`]).
fn assert_under_limit(cell: &Path, section: &str) {
    let line = Line::shipped();
    let c = pipeline_support::limit::assert_steps_under_limit(cell, line.section(section).unwrap());
    assert!(c.steps > 0, "{}", cell.display());
}

fn assert_figure(dir: &Path, stem: &str) {
    let png = dir.join(format!("{stem}.png"));
    let (w, h) = inspect::png_size(&png).unwrap_or_else(|| panic!("{}", png.display()));
    assert!(w >= 640 && h >= 460, "{stem}.png is {w}x{h}");
    assert!(fs::metadata(&png).unwrap().len() > 20_000, "{stem}.png");
    let svg = fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
    assert!(svg.contains("<text"), "{stem}.svg");
}

#[test]
fn transfer_deploys_one_trained_actor_on_every_target_with_the_noise_test() {
    let dir = temp_dir("exp-transfer");
    let file = pipeline(
        &dir,
        "transfer",
        "experiment = \"transfer\"\n[transfer]\nsources = [\"up-6\"]\n[grid]\n\
         sections = [\"up-1\", \"up-4\"]\nalgos = [\"ddpg\"]\nvariants = [\"ssa\"]\nseeds = [1]",
    );
    let (a, b) = (dir.join("a"), dir.join("b"));
    let summary = run_pipeline_ok(&file, &a, &["--jobs", "2"]);
    assert!(summary.contains("2 cells (shard 0/1): 2 ran"), "{summary}");
    run_pipeline_ok(&file, &b, &["--jobs", "1"]);
    let rows_a = comparable(&a);
    assert_eq!(rows_a.len(), 2 * 4);
    assert_eq!(rows_a, comparable(&b), "--jobs 2 and --jobs 1 differ");

    for target in ["up-1", "up-4"] {
        let cell = a.join(format!(
            "experiment=transfer/algo=ddpg/variant=ssa/section={target}/seed=1/source_section=up-6"
        ));
        let episodes = table(&cell, "episodes");
        // Nothing is trained in a target cell: execution, then the noise test.
        assert_eq!(
            phases(&episodes),
            ["execution", "execution", "noise-test", "noise-test"]
        );
        let steps = u32s(&episodes, "steps");
        assert!(
            steps.iter().all(|&s| s == n_steps(target)),
            "{target}: {steps:?}"
        );
        let protects = u32s(&episodes, "interventions");
        let noise_mean = f64::from(protects[2] + protects[3]) / 2.0;
        // All-1 behind the shield is corrected wherever traction would leave W.
        assert!(noise_mean > 0.0, "{protects:?}");
        assert_supervised(&table(&cell, "steps"));
        assert_under_limit(&cell, target);

        let num = &target[3..];
        let row = inspect::csv_row(&a.join("tables/table5.csv"), &[num, "Up"])
            .unwrap_or_else(|| panic!("no table5 row for {target}"));
        let get = |c: &str| inspect::value(&row, c).unwrap().to_string();
        assert_eq!(get("Actor"), "up-6 (SSA-DDPG)");
        assert_eq!(get("Noise test"), format!("{noise_mean:.2}"));
        assert_eq!(get("Maximum step"), n_steps(target).to_string());
        let exec_protects = f64::from(protects[0] + protects[1]) / 2.0;
        assert_eq!(get("Protect counts"), format!("{exec_protects:.2}"));
        let energy = f64s(&episodes, "energy_traction_kwh");
        assert_eq!(
            get("Real energy (kWh)"),
            format!("{:.2}", (energy[0] + energy[1]) / 2.0)
        );
    }
    for ext in ["md", "tex", "csv"] {
        assert!(a.join(format!("tables/table5.{ext}")).is_file());
    }
}

#[test]
fn robustness_disturbs_the_trained_policy_and_the_report_draws_the_pccs() {
    let dir = temp_dir("exp-robustness");
    let file = pipeline(
        &dir,
        "robustness",
        "experiment = \"robustness\"\n[robustness]\nepsilon_r = [0.2, 0.5]\ndelta_r = [0.5]\n\
         [grid]\nsections = [\"up-1\"]\nalgos = [\"ddpg\"]\nvariants = [\"ssa\"]\nseeds = [1]",
    );
    let results = dir.join("r");
    let summary = run_pipeline_ok(&file, &results, &["--jobs", "2"]);
    assert!(summary.contains("3 cells (shard 0/1): 3 ran"), "{summary}");
    let cell = |e: &str, d: &str| {
        results.join(format!(
            "experiment=robustness/algo=ddpg/variant=ssa/section=up-1/seed=1/epsilon_r={e}/delta_r={d}"
        ))
    };
    let original = table(&cell("0", "0"), "steps");
    let disturbed = table(&cell("0.5", "0.5"), "steps");
    for (e, d) in [("0", "0"), ("0.2", "0.5"), ("0.5", "0.5")] {
        assert_under_limit(&cell(e, d), "up-1");
    }
    assert_supervised(&original);
    assert_supervised(&disturbed);
    // Execution only; same policy, so every difference comes from the disturbance.
    assert!(phases(&original).iter().all(|p| p == "execution"));
    let (po, pd) = (
        f64s(&original, "proposed_action"),
        f64s(&disturbed, "proposed_action"),
    );
    assert_eq!(po.len(), pd.len(), "distance steps: same count");
    assert!(po.iter().zip(&pd).any(|(x, y)| x != y));
    assert!(pd.iter().all(|a| (-1.0..=1.0).contains(a)));
    let report = fs::read_to_string(dir.join("r/tables/cells.md")).unwrap();
    assert!(report.contains("epsilon_r"), "{report}");
    assert_figure(&results.join("figures"), "robustness");
}

#[test]
fn ablation_varies_the_additional_actor_and_the_report_draws_each_structure() {
    let dir = temp_dir("exp-ablation");
    let file = pipeline(
        &dir,
        "ablation",
        "experiment = \"ablation\"\n[grid]\nsections = [\"up-1\"]\nalgos = [\"ddpg\"]\n\
         variants = [\"ssa\"]\nseeds = [1]\nlearners = [\"same\", \"quarter\", \"one-layer-more\"]",
    );
    let results = dir.join("r");
    let summary = run_pipeline_ok(&file, &results, &["--jobs", "2"]);
    assert!(summary.contains("3 cells (shard 0/1): 3 ran"), "{summary}");
    for learner in ["same", "quarter", "one-layer-more"] {
        let cell = results.join(format!(
            "experiment=ablation/algo=ddpg/variant=ssa/section=up-1/seed=1/learner={learner}"
        ));
        let episodes = table(&cell, "episodes");
        let p = phases(&episodes);
        assert_eq!(p.iter().filter(|p| *p == "training").count(), 3);
        assert_eq!(p.iter().filter(|p| *p == "execution").count(), 2);
        // Three episodes leave D-hat below deploy_min_trajectories (10): the actor executes, and
        // every training row records the check on the trajectories kept so far.
        assert!(strings(&episodes, "deployed_policy")
            .iter()
            .all(|d| d == "actor"));
        let kept = u32s(&episodes, "d_hat_trajectories");
        assert!(kept[..3].iter().all(|&k| (1..=3).contains(&k)), "{kept:?}");
        assert_eq!(kept[3..], [0, 0]);
        let errors = f64s(&episodes, "imitation_error_max");
        assert!(
            errors[..3].iter().all(|e| e.is_finite()) && errors[3..].iter().all(|e| e.is_nan())
        );
        let config = &metadata(&cell.join("episodes.parquet"))["ssa_drl.cell_config"];
        assert!(
            config.contains(&format!("learner = \"{learner}\"")),
            "{config}"
        );
    }
    assert_figure(&results.join("figures"), "adexp");
}

#[test]
fn basic_shielded_cells_record_the_supervision_curve() {
    let dir = temp_dir("exp-supervision");
    let file = pipeline(
        &dir,
        "basic",
        "experiment = \"basic\"\n[grid]\nsections = [\"up-1\"]\nalgos = [\"ddpg\", \"flat-out\"]\n\
         variants = [\"drl\", \"shield\"]\nseeds = [1]",
    );
    let results = dir.join("r");
    run_pipeline_ok(&file, &results, &["--jobs", "2"]);
    let steps = |algo: &str, variant: &str| {
        table(
            &results.join(format!(
                "experiment=basic/algo={algo}/variant={variant}/section=up-1/seed=1"
            )),
            "steps",
        )
    };
    assert_supervised(&steps("ddpg", "shield"));
    assert_under_limit(
        &results.join("experiment=basic/algo=ddpg/variant=shield/section=up-1/seed=1"),
        "up-1",
    );
    for (algo, variant) in [("ddpg", "drl"), ("flat-out", "none")] {
        let sup = f64s(&steps(algo, variant), "supervision_kmh");
        assert!(sup.iter().all(|s| s.is_nan()), "{algo} {variant}");
    }
}
