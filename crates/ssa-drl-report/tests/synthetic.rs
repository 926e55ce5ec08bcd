//! Every table and figure kind on a synthetic results tree that holds every experiment kind and
//! the optional columns later schemas add (supervision curve, per-step calculation times,
//! robustness partitions, learner structures, transfer source). Values follow simple formulas so
//! the tables can be checked against numbers computed here independently.

mod common;

use std::fs;
use std::path::{Path, PathBuf};

use common::{
    base_interventions, csv_row, get, png_size, FIGURES, PAPER_VS_OURS_TABLES, TABLE_FORMATS,
};
use polars::prelude::*;
use ssa_drl_report::{report, OptimumAt, OptimumValue, Options, Results, SectionRef};

const STEPS: usize = 30;
const DX_M: f64 = 50.0;
const TRAINING: u32 = 20;
const EXECUTION: u32 = 3;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ssa-drl-report-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn write(dir: &Path, table: &str, mut df: DataFrame) {
    fs::create_dir_all(dir).unwrap();
    let file = fs::File::create(dir.join(format!("{table}.parquet"))).unwrap();
    ParquetWriter::new(file).finish(&mut df).unwrap();
}

/// Interventions per episode: the shield intervenes most, SSA less, plain DRL never.
fn interventions(variant: &str, phase: &str, episode: u32, seed: u64) -> u32 {
    let base = u64::from(base_interventions(variant, phase, [30, 12, 20, 2]));
    (base + (episode % 4) as u64 + seed) as u32
}

fn running_time(variant: &str, episode: u32, seed: u64) -> f64 {
    let offset = match variant {
        "ssa" => 0.0,
        "shield" => 4.0,
        "drl" => 9.0,
        _ => -6.0,
    };
    100.0 + offset + episode as f64 * 0.5 + seed as f64
}

fn energy(variant: &str, episode: u32) -> f64 {
    20.0 + variant.len() as f64 + episode as f64 * 0.25
}

struct Cell<'a> {
    experiment: &'a str,
    algo: &'a str,
    variant: &'a str,
    section: &'a str,
    seed: u64,
    extra: Vec<(&'a str, String)>,
}

impl Cell<'_> {
    fn dir(&self, root: &Path) -> PathBuf {
        let mut d = root.join(format!(
            "experiment={}/algo={}/variant={}/section={}/seed={}",
            self.experiment, self.algo, self.variant, self.section, self.seed
        ));
        for (k, v) in &self.extra {
            d = d.join(format!("{k}={v}"));
        }
        d
    }

    fn write(&self, root: &Path, training: u32, optional: bool) {
        let dir = self.dir(root);
        let mut phase = Vec::new();
        let mut episode = Vec::new();
        for (p, n) in [("training", training), ("execution", EXECUTION)] {
            for e in 0..n {
                phase.push(p);
                episode.push(e);
            }
        }
        let v = self.variant;
        let inter: Vec<u32> = phase
            .iter()
            .zip(&episode)
            .map(|(p, &e)| interventions(v, p, e, self.seed))
            .collect();
        let time: Vec<f64> = episode
            .iter()
            .map(|&e| running_time(v, e, self.seed))
            .collect();
        let en: Vec<f64> = episode.iter().map(|&e| energy(v, e)).collect();
        let ret: Vec<f64> = phase
            .iter()
            .zip(&episode)
            .map(|(_, &e)| -200.0 + 6.0 * e as f64 - inter[e as usize] as f64 + self.seed as f64)
            .collect();
        let n = phase.len();
        let mut episodes = df!(
            "phase" => &phase,
            "episode" => &episode,
            "steps" => vec![STEPS as u32; n],
            "return" => &ret,
            "running_time_s" => &time,
            "energy_traction_kwh" => en.iter().map(|e| e + 5.0).collect::<Vec<_>>(),
            "energy_regen_kwh" => vec![5.0; n],
            "energy_net_kwh" => &en,
            "overspeed_steps" => vec![0u32; n],
            "interventions" => &inter,
        )
        .unwrap();
        if self.experiment == "transfer" {
            episodes
                .with_column(Column::new("source_section".into(), vec!["up-8"; n]))
                .unwrap();
        }
        write(&dir, "episodes", episodes);
        write(&dir, "steps", self.steps(optional));
        let timings = df!(
            "phase" => ["training", "execution"],
            "episodes" => [training, EXECUTION],
            "steps" => [training as u64 * STEPS as u64, EXECUTION as u64 * STEPS as u64],
            "wall_time_s" => [0.5, 0.25],
            "steps_per_s" => [1.0, 1.0],
        )
        .unwrap();
        write(&dir, "timings", timings);
        fs::write(
            dir.join("_cell.toml"),
            format!(
                "key = \"{}\"\nstatus = \"done\"\nversion = \"0.1.0\"\n",
                "ab".repeat(32)
            ),
        )
        .unwrap();
    }

    /// Execution steps: accelerate, cruise, brake; disturbed runs wiggle.
    fn steps(&self, optional: bool) -> DataFrame {
        let wiggle = self
            .extra
            .iter()
            .find(|(k, _)| *k == "epsilon_r")
            .map_or(0.0, |(_, v)| v.parse::<f64>().unwrap())
            * self
                .extra
                .iter()
                .find(|(k, _)| *k == "delta_r")
                .map_or(1.0, |(_, v)| 1.0 + v.parse::<f64>().unwrap());
        let shape = match self.variant {
            "ssa" => 1.0,
            "shield" => 0.95,
            _ => 0.9,
        } * self
            .extra
            .iter()
            .find(|(k, _)| *k == "learner")
            .map_or(1.0, |(_, v)| 0.8 + v.len() as f64 * 0.03);
        let (mut phase, mut episode, mut step) = (Vec::new(), Vec::new(), Vec::new());
        let (mut xs, mut xe, mut vs, mut ve, mut vkmh) = (vec![], vec![], vec![], vec![], vec![]);
        let (mut action, mut accel, mut limit, mut sup) = (vec![], vec![], vec![], vec![]);
        let (mut get_t, mut trans_t) = (vec![], vec![]);
        let speed = |k: usize| -> f64 {
            let k = k as f64;
            let top = 18.0 * shape;
            let v = (k * 3.0).min(top).min((STEPS as f64 - k) * 3.5);
            (v + wiggle * (k * 1.7).sin() * 2.0).max(0.0)
        };
        for e in 0..EXECUTION {
            for k in 0..STEPS {
                phase.push("execution");
                episode.push(e);
                step.push(k as u32);
                xs.push(k as f64 * DX_M);
                xe.push((k + 1) as f64 * DX_M);
                let (a, b) = (speed(k), speed(k + 1));
                vs.push(a);
                ve.push(b);
                vkmh.push(b * 3.6);
                action.push(((b - a) / 3.0).clamp(-1.0, 1.0) + wiggle * 0.2 * (k as f64).cos());
                accel.push((b * b - a * a) / (2.0 * DX_M));
                let l = if k < 20 { 80.0 } else { 60.0 };
                limit.push(if k + 1 == STEPS { 0.0 } else { l });
                sup.push(l - 5.0);
                get_t.push(
                    1e-5 * (1 + k % 3) as f64 * if self.variant == "ssa" { 10.0 } else { 1.0 },
                );
                trans_t.push(2e-6 * (1 + k % 2) as f64);
            }
        }
        let mut df = df!(
            "phase" => &phase,
            "episode" => &episode,
            "step" => &step,
            "x_start_m" => &xs,
            "x_end_m" => &xe,
            "v_start_mps" => &vs,
            "v_end_mps" => &ve,
            "v_end_kmh" => &vkmh,
            "action" => &action,
            "accel_mps2" => &accel,
            "limit_kmh" => &limit,
        )
        .unwrap();
        if optional {
            if self.variant == "shield" || self.variant == "ssa" {
                df.with_column(Column::new("supervision_kmh".into(), sup))
                    .unwrap();
            }
            df.with_column(Column::new("get_action_s".into(), get_t))
                .unwrap();
            df.with_column(Column::new("transition_s".into(), trans_t))
                .unwrap();
        }
        df
    }
}

fn cell<'a>(
    experiment: &'a str,
    algo: &'a str,
    variant: &'a str,
    section: &'a str,
    seed: u64,
) -> Cell<'a> {
    Cell {
        experiment,
        algo,
        variant,
        section,
        seed,
        extra: Vec::new(),
    }
}

/// Builds the whole synthetic tree under `root`.
fn synthetic_tree(root: &Path) {
    for section in ["up-1", "down-1", "up-2"] {
        for seed in [1, 2] {
            for variant in ["drl", "shield", "ssa"] {
                cell("basic", "sac", variant, section, seed).write(root, TRAINING, true);
            }
            cell("basic", "flat-out", "none", section, seed).write(root, 0, false);
        }
        cell("basic", "optimal", "none", section, 1).write(root, 0, false);
    }
    for section in ["up-2", "down-2"] {
        cell("transfer", "ddpg", "ssa", section, 1).write(root, 0, false);
        cell("transfer", "constant:1", "none", section, 1).write(root, 0, false);
    }
    for (eps, delta) in [
        ("0", "0"),
        ("0.1", "0.1"),
        ("0.3", "0.1"),
        ("0.1", "0.5"),
        ("0.3", "0.5"),
    ] {
        let mut c = cell("robustness", "ddpg", "ssa", "up-1", 1);
        c.extra = vec![("epsilon_r", eps.into()), ("delta_r", delta.into())];
        c.write(root, 0, false);
    }
    for learner in ["half", "quarter", "double", "one-layer-less"] {
        let mut c = cell("ablation", "sac", "ssa", "up-4", 1);
        c.extra = vec![("learner", learner.into())];
        c.write(root, 0, false);
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn std(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

#[test]
fn every_table_and_figure_from_a_synthetic_tree() {
    let dir = temp_dir("synthetic");
    let root = dir.join("results").join("synthetic");
    synthetic_tree(&root);
    let mut options = Options::for_results(&root);
    options.references = vec![SectionRef {
        section: "up-1".into(),
        scheduled_time_s: 86.0,
        recorded_traction_kwh: Some(51.56),
        min_running_time_s: Some(80.25),
    }];
    // The DP optimum (which the CLI computes) at SSA-SAC up-1's mean running time: 102 s.
    options.optima = vec![OptimumAt {
        section: "up-1".into(),
        time_limit_s: 102.0,
        result: Ok(OptimumValue {
            energy_net_kwh: 17.0,
            running_time_s: 101.99,
        }),
    }];
    assert_eq!(options.figures_dir, dir.join("figures").join("synthetic"));
    let summary = report(&root, &options).unwrap();
    assert!(summary.skipped.is_empty(), "{:?}", summary.skipped);

    // Every figure, and the learning curves the supervision column adds.
    for stem in FIGURES.into_iter().chain(["learningcurves"]) {
        let png = options.figures_dir.join(format!("{stem}.png"));
        let svg = options.figures_dir.join(format!("{stem}.svg"));
        let (w, h) = png_size(&png);
        assert!(w >= 640 && h >= 460, "{stem}: {w}x{h}");
        assert!(
            fs::metadata(&png).unwrap().len() > 20_000,
            "{stem}.png is nearly empty"
        );
        let svg_text = fs::read_to_string(&svg).unwrap();
        assert!(
            svg_text.len() > 5_000 && svg_text.contains("<text"),
            "{stem}.svg"
        );
    }
    let own = ["table4", "tablecompare", "table5", "cells"];
    for table in own.into_iter().chain(PAPER_VS_OURS_TABLES) {
        for ext in TABLE_FORMATS {
            assert!(
                options.tables_dir.join(format!("{table}.{ext}")).is_file(),
                "{table}.{ext}"
            );
        }
    }

    // table4, section 1 up, SSA-SAC: time and energy over 3 execution episodes x 2 seeds.
    let times: Vec<f64> = [1u64, 2]
        .iter()
        .flat_map(|&s| (0..EXECUTION).map(move |e| running_time("ssa", e, s)))
        .collect();
    let energies: Vec<f64> = [1u64, 2]
        .iter()
        .flat_map(|_| (0..EXECUTION).map(|e| energy("ssa", e)))
        .collect();
    let row = csv_row(&options.tables_dir.join("table4.csv"), &["1", "Up"]);
    assert_eq!(get(&row, "Time (s)"), "86.00");
    assert_eq!(get(&row, "Minimum time (s)"), "80.25");
    assert_eq!(get(&row, "Energy (kWh)"), "51.56");
    assert_eq!(
        get(&row, "Simulation time (s) SSA-SAC"),
        format!("{:.2} ± {:.2}", mean(&times), std(&times))
    );
    assert_eq!(
        get(&row, "Simulation energy (kWh) SSA-SAC"),
        format!("{:.2} ± {:.2}", mean(&energies), std(&energies))
    );
    assert_eq!(
        get(&row, "Optimal energy (kWh)"),
        format!(
            "{:.2}",
            mean(
                &(0..EXECUTION)
                    .map(|e| energy("none", e))
                    .collect::<Vec<_>>()
            )
        )
    );
    assert_eq!(get(&row, "Overspeed counts SSA-SAC"), "0");
    let gap = csv_row(
        &options.tables_dir.join("optimality-gap.csv"),
        &["1", "Up", "SSA-SAC"],
    );
    assert_eq!(
        get(&gap, "Above the optimum (kWh)"),
        format!("{:.2}", mean(&energies) - 17.0)
    );
    // A section without reference values shows a dash there.
    assert_eq!(
        get(
            &csv_row(&options.tables_dir.join("table4.csv"), &["1", "Down"]),
            "Time (s)"
        ),
        "—"
    );

    // tablecompare, section 1 down, training: mean interventions and the signed reduction.
    let protect = |variant: &str, phase: &str, n: u32| {
        let v: Vec<f64> = [1u64, 2]
            .iter()
            .flat_map(|&s| (0..n).map(move |e| interventions(variant, phase, e, s) as f64))
            .collect();
        mean(&v)
    };
    for (phase, process, n) in [
        ("training", "Train", TRAINING),
        ("execution", "Execution", EXECUTION),
    ] {
        let (ssa, sh) = (protect("ssa", phase, n), protect("shield", phase, n));
        let row = csv_row(
            &options.tables_dir.join("tablecompare.csv"),
            &["1", "Down", process],
        );
        assert_eq!(get(&row, "SSA-SAC protect times"), format!("{ssa:.2}"));
        assert_eq!(get(&row, "Sh-SAC protect times"), format!("{sh:.2}"));
        assert_eq!(
            get(&row, "SAC reduction (%)"),
            format!("{:.2}", (sh - ssa) / sh * 100.0)
        );
    }

    // table5, section 2 down: the deployed actor, its protect counts and the noise test.
    let row = csv_row(&options.tables_dir.join("table5.csv"), &["2", "Down"]);
    assert_eq!(get(&row, "Actor"), "up-8 (SSA-DDPG)");
    let exec = |variant: &str| {
        mean(
            &(0..EXECUTION)
                .map(|e| interventions(variant, "execution", e, 1) as f64)
                .collect::<Vec<_>>(),
        )
    };
    assert_eq!(get(&row, "Protect counts"), format!("{:.2}", exec("ssa")));
    assert_eq!(get(&row, "Noise test"), format!("{:.2}", exec("none")));
    assert_eq!(get(&row, "Maximum step"), STEPS.to_string());

    // cells: one row per cell folder, wall time = training + execution wall time.
    let cells = fs::read_to_string(options.tables_dir.join("cells.csv")).unwrap();
    assert_eq!(cells.lines().count(), 1 + 3 * (2 * 4 + 1) + 4 + 5 + 4);
    assert!(
        cells
            .lines()
            .nth(1)
            .unwrap()
            .ends_with(",done,abababababab,0.750"),
        "{cells}"
    );
    eprintln!("synthetic report in {}", dir.display());
}

#[test]
fn absent_kinds_are_skipped_with_a_note() {
    let dir = temp_dir("skips");
    let root = dir.join("results").join("fixed");
    cell("basic", "flat-out", "none", "up-3", 1).write(&root, 0, false);
    let summary = report(&root, &Options::for_results(&root)).unwrap();
    let skipped = summary.skipped.join("\n");
    // Fixed policies only: every table and figure but table4 and the speed profile is skipped.
    for name in ["tablecompare", "table5"].iter().chain(&FIGURES[1..]) {
        assert!(
            skipped.contains(&format!("{name}: skipped: ")),
            "{name} not skipped:\n{skipped}"
        );
    }
    assert!(summary
        .written
        .iter()
        .any(|p| p.ends_with("speedprofile.png")));
    assert!(summary.written.iter().any(|p| p.ends_with("table4.md")));
    assert!(matches!(
        report(&dir.join("nothing"), &Options::for_results(&root)),
        Err(ssa_drl_report::ReportError::Io { .. })
    ));
    fs::create_dir_all(dir.join("empty")).unwrap();
    assert!(matches!(
        report(&dir.join("empty"), &Options::for_results(&root)),
        Err(ssa_drl_report::ReportError::Empty { .. })
    ));
}

#[test]
fn a_swept_tree_lists_its_sweep_keys_and_loads_one_value_at_a_time() {
    let dir = temp_dir("swept");
    let root = dir.join("results").join("swept");
    for scale in ["1.0", "0.01"] {
        for seed in [1, 2] {
            let mut c = cell("basic", "sac", "ssa", "up-3", seed);
            c.extra = vec![("training_reward_scale", scale.into())];
            c.write(&root, TRAINING, false);
        }
    }
    cell("basic", "flat-out", "none", "up-3", 1).write(&root, 0, false);
    let all = Results::load(&root).unwrap();
    assert_eq!(
        all.sweeps(),
        vec![(
            "training_reward_scale".to_string(),
            vec!["0.01".to_string(), "1.0".to_string()]
        )]
    );
    let rows = |r: &Results| r.episodes.as_ref().unwrap().height();
    let per_cell = (TRAINING + EXECUTION) as usize;
    assert_eq!(rows(&all), 4 * per_cell + EXECUTION as usize);
    let only = [("training_reward_scale".to_string(), "0.01".to_string())];
    let one = Results::load_where(&root, &only).unwrap();
    // Both seeds at 0.01, and the fixed policy, which has no such partition.
    assert_eq!(rows(&one), 2 * per_cell + EXECUTION as usize);
    assert_eq!(one.cells.len(), 3);
    assert!(one
        .cells
        .iter()
        .all(|c| c.get("training_reward_scale").is_none_or(|v| v == "0.01")));
}

/// A key set in SSA-DRL cells and `default` in their Shield-DRL twins (which read no `[ssa]`)
/// is one configuration per design point, not a sweep: the report keeps the twins together.
#[test]
fn a_key_with_one_value_per_design_point_is_not_a_sweep() {
    let dir = temp_dir("twins");
    let root = dir.join("results").join("twins");
    for (variant, demonstration) in [("ssa", "optimal"), ("shield", "default")] {
        for seed in [1, 2] {
            let mut c = cell("basic", "ddpg", variant, "up-4", seed);
            c.extra = vec![
                ("env_coast_band", "0.01".into()),
                ("ssa_demonstration", demonstration.into()),
            ];
            c.write(&root, TRAINING, false);
        }
    }
    assert_eq!(Results::load(&root).unwrap().sweeps(), vec![]);
    // A second value of a key under the same design point is a sweep again.
    let mut c = cell("basic", "ddpg", "ssa", "up-4", 1);
    c.extra = vec![
        ("env_coast_band", "0.025".into()),
        ("ssa_demonstration", "optimal".into()),
    ];
    c.write(&root, TRAINING, false);
    assert_eq!(
        Results::load(&root).unwrap().sweeps(),
        vec![(
            "env_coast_band".to_string(),
            vec!["0.01".to_string(), "0.025".to_string()]
        )]
    );
}

#[test]
fn a_report_removes_what_an_earlier_one_wrote_and_no_longer_writes() {
    let dir = temp_dir("manifest");
    let root = dir.join("results").join("manifest");
    cell("basic", "flat-out", "none", "up-1", 1).write(&root, 0, false);
    let options = Options::for_results(&root);
    report(&root, &options).unwrap();
    let manifest = options.figures_dir.join(ssa_drl_report::MANIFEST);
    let listed = fs::read_to_string(&manifest).unwrap();
    assert!(listed.lines().any(|l| l == "speedprofile.png"), "{listed}");
    // A figure an earlier report wrote, which this one does not.
    let stale = options.figures_dir.join("robustness.png");
    fs::write(&stale, b"old").unwrap();
    fs::write(&manifest, format!("{listed}robustness.png\n")).unwrap();
    let untracked = options.figures_dir.join("notes.txt");
    fs::write(&untracked, b"mine").unwrap();
    report(&root, &options).unwrap();
    assert!(!stale.exists(), "the stale figure is gone");
    assert!(untracked.exists(), "a file no report listed stays");
    assert!(options.figures_dir.join("speedprofile.png").exists());
}
