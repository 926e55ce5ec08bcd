//! `ssa-drl report`: the quick pipeline's report (run calls it at the end) and a synthetic results
//! tree, written with the library's own Parquet writer (`results::Columns`,
//! `write_parquet_atomic`), that holds every experiment kind and the optional columns later
//! schemas add, so every figure function runs. Figure files are checked for size and PNG
//! dimensions; table numbers against values computed here from the Parquet files or the
//! fixture's formulas. The notebook script (`notebooks/analysis.py`) runs against the quick
//! results when python3 has polars and duckdb (fails when `CI=true` and they are missing).

use crate::pipeline_support;

/// The report crate's test helpers (panicking readers, fixture counts), one file for both.
#[path = "../../crates/ssa-drl-report/tests/common/mod.rs"]
mod report_common;

use std::fs;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type};
use pipeline_support::*;
use report_common::{base_interventions, csv_row, get, png_size, FIGURES};
use ssa_drl::results::{write_parquet_atomic, write_text_atomic, Columns};

/// The figure exists as PNG (at least one 640 x 460 panel, not blank) and SVG (with text).
fn assert_figure(dir: &Path, stem: &str) {
    let png = dir.join(format!("{stem}.png"));
    let (w, h) = png_size(&png);
    assert!(w >= 640 && h >= 460, "{stem}.png is {w}x{h}");
    assert!(
        fs::metadata(&png).unwrap().len() > 20_000,
        "{stem}.png is nearly empty"
    );
    let svg = fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
    assert!(svg.len() > 5_000 && svg.contains("<text"), "{stem}.svg");
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn quick_pipeline_run_ends_with_its_report() {
    let dir = temp_dir("report-quick");
    let results = dir.join("quick");
    let quick = concat!(env!("CARGO_MANIFEST_DIR"), "/pipelines/quick.toml");
    let out = run_ok(&[
        "run",
        quick,
        "--results",
        results.to_str().unwrap(),
        "--quiet",
    ]);
    let text = stdout(&out);
    for kind in ["table5", "robustness", "adexp"] {
        assert!(
            text.contains(&format!("note: {kind}: skipped: ")),
            "{kind}:\n{text}"
        );
    }
    let figures = results.join("figures");
    // The quick pipeline runs no robustness or adexp experiment: all figures but those two.
    for figure in &FIGURES[..5] {
        assert_figure(&figures, figure);
    }

    // table4 against the episodes file of one cell, and the line's schedule.
    let cell = results.join("experiment=basic/algo=switching:800/variant=none/section=up-4/seed=1");
    let batches = read_batches(&cell.join("episodes.parquet"));
    let (mut times, mut energies) = (Vec::new(), Vec::new());
    for b in &batches {
        let phase = b
            .column_by_name("phase")
            .unwrap()
            .as_dictionary::<Int32Type>();
        let names = phase.values().as_string::<i32>();
        let t = b
            .column_by_name("running_time_s")
            .unwrap()
            .as_primitive::<Float64Type>();
        let e = b
            .column_by_name("energy_net_kwh")
            .unwrap()
            .as_primitive::<Float64Type>();
        for i in 0..b.num_rows() {
            if names.value(phase.keys().value(i) as usize) == "execution" {
                times.push(t.value(i));
                energies.push(e.value(i));
            }
        }
    }
    assert_eq!(times.len(), 5);
    let tables = results.join("tables");
    let row = csv_row(&tables.join("table4.csv"), &["4", "Up"]);
    let line = ssa_drl::sim::line::Line::shipped();
    let up4 = line.section("up-4").unwrap();
    assert_eq!(
        get(&row, "Time (s)"),
        format!("{:.2}", up4.scheduled_time_s)
    );
    let cell_text = get(&row, "Simulation time (s) switching:800");
    assert!(
        cell_text.starts_with(&format!("{:.2} ± ", mean(&times))),
        "{cell_text}"
    );
    let cell_text = get(&row, "Simulation energy (kWh) switching:800");
    assert!(
        cell_text.starts_with(&format!("{:.2} ± ", mean(&energies))),
        "{cell_text}"
    );
    let min_time = ssa_drl::sim::reference::schedule_check(up4, line.vehicle()).min_running_time_s;
    assert_eq!(get(&row, "Minimum time (s)"), format!("{min_time:.2}"));
    let cells = fs::read_to_string(tables.join("cells.csv")).unwrap();
    assert_eq!(
        cells.lines().filter(|l| l.contains(",done,")).count(),
        16,
        "{cells}"
    );
    for ext in ["md", "tex"] {
        assert!(tables.join(format!("table4.{ext}")).is_file());
    }

    // The notebook users' script rebuilds table4's time columns with polars and DuckDB.
    if !python_can_check("polars, duckdb", "notebooks/analysis.py") {
        return;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/notebooks/analysis.py");
    let text = python_ok(&[
        script,
        results.to_str().unwrap(),
        tables.join("table4.csv").to_str().unwrap(),
    ]);
    assert!(text.contains("analysis ok: 16 rows"), "{text}");
}

// ---------------------------------------------------------------------------------------------
// A synthetic tree written with the library's Parquet writer.

const STEPS: u32 = 25;
const TRAINING: u32 = 12;
const EXECUTION: u32 = 2;

fn protect(variant: &str, phase: &str, episode: u32, seed: u64) -> u32 {
    base_interventions(variant, phase, [25, 9, 14, 1]) + episode % 3 + seed as u32
}

/// One cell folder with episodes, steps, timings and its state file.
fn write_cell(root: &Path, parts: &[(&str, &str)], training: u32, optional: bool) -> PathBuf {
    let dir = parts
        .iter()
        .fold(root.to_path_buf(), |d, (k, v)| d.join(format!("{k}={v}")));
    let part = |k: &str| parts.iter().find(|(p, _)| *p == k).map(|(_, v)| *v);
    let variant = part("variant").unwrap();
    let seed: u64 = part("seed").unwrap().parse().unwrap();
    let wiggle = part("epsilon_r").map_or(0.0, |e| e.parse::<f64>().unwrap())
        * part("delta_r").map_or(1.0, |d| 1.0 + d.parse::<f64>().unwrap());
    let top = part("learner").map_or(15.0, |l| 12.0 + l.len() as f64 * 0.5);
    let mut rows: Vec<(&str, u32)> = (0..training).map(|e| ("training", e)).collect();
    rows.extend((0..EXECUTION).map(|e| ("execution", e)));
    let batch = Columns::new()
        .dict("phase", rows.iter().map(|r| r.0))
        .u32("episode", rows.iter().map(|r| r.1))
        .u32("steps", rows.iter().map(|_| STEPS))
        .f64(
            "return",
            rows.iter().map(|r| -150.0 + 5.0 * r.1 as f64 + seed as f64),
        )
        .f64(
            "running_time_s",
            rows.iter().map(|r| 90.0 + r.1 as f64 + seed as f64),
        )
        .f64(
            "energy_traction_kwh",
            rows.iter().map(|r| 25.0 + r.1 as f64),
        )
        .f64("energy_regen_kwh", rows.iter().map(|_| 4.0))
        .f64("energy_net_kwh", rows.iter().map(|r| 21.0 + r.1 as f64))
        .u32("overspeed_steps", rows.iter().map(|_| 0))
        .u32(
            "interventions",
            rows.iter().map(|r| protect(variant, r.0, r.1, seed)),
        )
        .into_batch("episodes")
        .unwrap();
    write_parquet_atomic(&dir.join("episodes.parquet"), &batch, &[]).unwrap();
    let n = (EXECUTION * STEPS) as usize;
    let k = |i: usize| (i % STEPS as usize) as f64;
    let speed = |s: f64| {
        ((s * 2.5).min(top).min((STEPS as f64 - s) * 3.0) + wiggle * (s * 1.3).sin()).max(0.0)
    };
    let mut steps = Columns::new()
        .dict("phase", (0..n).map(|_| "execution"))
        .u32("episode", (0..n).map(|i| i as u32 / STEPS))
        .u32("step", (0..n).map(|i| k(i) as u32))
        .f64("x_start_m", (0..n).map(|i| k(i) * 40.0))
        .f64("x_end_m", (0..n).map(|i| (k(i) + 1.0) * 40.0))
        .f64("v_start_mps", (0..n).map(|i| speed(k(i))))
        .f64("v_end_mps", (0..n).map(|i| speed(k(i) + 1.0)))
        .f64("v_end_kmh", (0..n).map(|i| speed(k(i) + 1.0) * 3.6))
        .f64(
            "action",
            (0..n).map(|i| ((speed(k(i) + 1.0) - speed(k(i))) / 2.5).clamp(-1.0, 1.0)),
        )
        .f64(
            "accel_mps2",
            (0..n).map(|i| (speed(k(i) + 1.0).powi(2) - speed(k(i)).powi(2)) / 80.0),
        )
        .f64(
            "limit_kmh",
            (0..n).map(|i| if k(i) < 24.0 { 70.0 } else { 0.0 }),
        );
    if optional {
        if variant != "drl" {
            steps = steps.f64("supervision_kmh", (0..n).map(|i| 70.0 - k(i) * 0.4));
        }
        steps = steps
            .f64("get_action_s", (0..n).map(|i| 2e-5 * (1.0 + k(i) % 4.0)))
            .f64("transition_s", (0..n).map(|i| 3e-6 * (1.0 + k(i) % 2.0)));
    }
    let steps = steps.into_batch("steps").unwrap();
    write_parquet_atomic(&dir.join("steps.parquet"), &steps, &[]).unwrap();
    let timings = Columns::new()
        .dict("phase", ["training", "execution"])
        .u32("episodes", [training, EXECUTION])
        .u64(
            "steps",
            [(training * STEPS) as u64, (EXECUTION * STEPS) as u64],
        )
        .f64("wall_time_s", [0.125, 0.5])
        .f64("steps_per_s", [1.0, 1.0])
        .into_batch("timings")
        .unwrap();
    write_parquet_atomic(&dir.join("timings.parquet"), &timings, &[]).unwrap();
    write_text_atomic(
        &dir.join("_cell.toml"),
        "key = \"0123456789abcdef\"\nstatus = \"done\"\n",
    )
    .unwrap();
    dir
}

fn synthetic_tree(root: &Path) {
    for section in ["up-1", "down-1"] {
        for seed in ["1", "2"] {
            for variant in ["drl", "shield", "ssa"] {
                let parts = [
                    ("experiment", "basic"),
                    ("algo", "sac"),
                    ("variant", variant),
                    ("section", section),
                    ("seed", seed),
                ];
                write_cell(root, &parts, TRAINING, true);
            }
        }
    }
    for (algo, variant) in [("ddpg", "ssa"), ("constant:1", "none")] {
        let parts = [
            ("experiment", "transfer"),
            ("algo", algo),
            ("variant", variant),
            ("section", "up-2"),
            ("seed", "1"),
        ];
        write_cell(root, &parts, 0, false);
    }
    for (eps, delta) in [
        ("0", "0"),
        ("0.2", "0.1"),
        ("0.4", "0.1"),
        ("0.2", "0.3"),
        ("0.4", "0.3"),
    ] {
        let parts = [
            ("experiment", "robustness"),
            ("algo", "ddpg"),
            ("variant", "ssa"),
            ("section", "up-1"),
            ("seed", "1"),
            ("epsilon_r", eps),
            ("delta_r", delta),
        ];
        write_cell(root, &parts, 0, false);
    }
    for learner in ["half", "double", "one-layer-more"] {
        let parts = [
            ("experiment", "ablation"),
            ("algo", "sac"),
            ("variant", "ssa"),
            ("section", "up-4"),
            ("seed", "1"),
            ("learner", learner),
        ];
        write_cell(root, &parts, 0, false);
    }
}

#[test]
fn every_figure_and_table_from_a_synthetic_tree() {
    let dir = temp_dir("report-synthetic");
    let results = dir.join("results").join("synthetic");
    synthetic_tree(&results);
    let out = ssa_drl()
        .current_dir(&dir)
        .args(["report", results.to_str().unwrap()])
        .output()
        .unwrap();
    let text = stdout(&out);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!text.contains("skipped"), "{text}");
    // results/<name> puts the figures in figures/<name> beside results/.
    let figures = dir.join("figures").join("synthetic");
    for stem in FIGURES {
        assert_figure(&figures, stem);
    }
    let tables = results.join("tables");
    for (phase, process, n) in [
        ("training", "Train", TRAINING),
        ("execution", "Execution", EXECUTION),
    ] {
        let m = |variant: &str| {
            let v: Vec<f64> = [1u64, 2]
                .iter()
                .flat_map(|&s| (0..n).map(move |e| protect(variant, phase, e, s) as f64))
                .collect();
            mean(&v)
        };
        let row = csv_row(&tables.join("tablecompare.csv"), &["1", "Up", process]);
        assert_eq!(
            get(&row, "SSA-SAC protect times"),
            format!("{:.2}", m("ssa"))
        );
        assert_eq!(
            get(&row, "Sh-SAC protect times"),
            format!("{:.2}", m("shield"))
        );
        let decline = (m("shield") - m("ssa")) / m("shield") * 100.0;
        assert_eq!(get(&row, "SAC reduction (%)"), format!("{decline:.2}"));
    }
    let row = csv_row(&tables.join("table5.csv"), &["2", "Up"]);
    assert_eq!(get(&row, "Actor"), "SSA-DDPG");
    let noise: Vec<f64> = (0..EXECUTION)
        .map(|e| protect("none", "execution", e, 1) as f64)
        .collect();
    assert_eq!(get(&row, "Noise test"), format!("{:.2}", mean(&noise)));
    assert_eq!(get(&row, "Maximum step"), STEPS.to_string());
    let cells = fs::read_to_string(tables.join("cells.csv")).unwrap();
    assert_eq!(cells.lines().count(), 1 + 12 + 2 + 5 + 3);
    assert!(
        cells
            .lines()
            .all(|l| l.starts_with("experiment") || l.ends_with(",done,0123456789ab,0.625")),
        "{cells}"
    );
}
