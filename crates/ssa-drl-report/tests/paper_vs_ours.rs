//! The `paper-vs-ours` verdicts on a synthetic results tree whose answers are known by
//! construction: SSA-DRL protects more than Shield-DRL in one section and phase (a negative
//! reduction and "does not hold" there, "holds" elsewhere), one overspeed step, one seed over the
//! schedule, a transferable target with its noise test, disturbed runs whose speed keeps its
//! shape while the action does not, and an additional-learner structure with another profile.
//! Claims of experiments that are absent say "not run".

mod common;

use std::fs;
use std::path::{Path, PathBuf};

use common::{csv_row, get, PAPER_VS_OURS_TABLES, TABLE_FORMATS};
use polars::prelude::*;
use ssa_drl_report::compare::{time_limit, DOES_NOT_HOLD, HOLDS, NOT_RUN};
use ssa_drl_report::{report, OptimumAt, OptimumValue, Options, SectionRef};

const STEPS: usize = 40;
const DX_M: f64 = 50.0;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ssa-drl-pvo-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// One episode row.
#[derive(Clone, Copy)]
struct Ep {
    phase: &'static str,
    episode: u32,
    time_s: f64,
    energy_kwh: f64,
    overspeed: u32,
    protects: u32,
    met: bool,
    deployed: &'static str,
}

fn ep(phase: &'static str, episode: u32, time_s: f64, protects: u32) -> Ep {
    Ep {
        phase,
        episode,
        time_s,
        energy_kwh: 20.0 + episode as f64,
        overspeed: 0,
        protects,
        met: true,
        deployed: "actor",
    }
}

/// Speed profile of an episode (m/s per step end), action = a shape the caller picks.
type Profile<'a> = dyn Fn(usize) -> (f64, f64) + 'a;

fn write_cell(root: &Path, parts: &[(&str, &str)], eps: &[Ep], profile: Option<&Profile<'_>>) {
    let dir = parts
        .iter()
        .fold(root.to_path_buf(), |d, (k, v)| d.join(format!("{k}={v}")));
    fs::create_dir_all(&dir).unwrap();
    let n = eps.len();
    let col = |f: &dyn Fn(&Ep) -> f64| eps.iter().map(f).collect::<Vec<f64>>();
    let mut episodes = df!(
        "phase" => eps.iter().map(|e| e.phase).collect::<Vec<_>>(),
        "episode" => eps.iter().map(|e| e.episode).collect::<Vec<_>>(),
        "steps" => vec![STEPS as u32; n],
        "return" => vec![-100.0; n],
        "running_time_s" => col(&|e| e.time_s),
        "energy_traction_kwh" => col(&|e| e.energy_kwh + 5.0),
        "energy_regen_kwh" => vec![5.0; n],
        "energy_net_kwh" => col(&|e| e.energy_kwh),
        "overspeed_steps" => eps.iter().map(|e| e.overspeed).collect::<Vec<_>>(),
        "interventions" => eps.iter().map(|e| e.protects).collect::<Vec<_>>(),
        "schedule_met" => eps.iter().map(|e| e.met).collect::<Vec<_>>(),
        "stopped" => vec![true; n],
        "deployed_policy" => eps.iter().map(|e| e.deployed).collect::<Vec<_>>(),
    )
    .unwrap();
    write(&dir, "episodes", &mut episodes);
    if let Some(profile) = profile {
        let exec: Vec<&Ep> = eps.iter().filter(|e| e.phase == "execution").collect();
        let (mut ph, mut epi, mut step) = (vec![], vec![], vec![]);
        let (mut xs, mut vs, mut ve, mut vk, mut act, mut acc) =
            (vec![], vec![], vec![], vec![], vec![], vec![]);
        for e in exec {
            for k in 0..STEPS {
                let (a, _) = if k == 0 { (0.0, 0.0) } else { profile(k - 1) };
                let (b, action) = profile(k);
                ph.push("execution");
                epi.push(e.episode);
                step.push(k as u32);
                xs.push(k as f64 * DX_M);
                vs.push(a);
                ve.push(b);
                vk.push(b * 3.6);
                act.push(action);
                acc.push((b * b - a * a) / (2.0 * DX_M));
            }
        }
        let mut steps = df!(
            "phase" => ph,
            "episode" => epi,
            "step" => step,
            "x_start_m" => &xs,
            "x_end_m" => xs.iter().map(|x| x + DX_M).collect::<Vec<_>>(),
            "v_start_mps" => vs,
            "v_end_mps" => ve,
            "v_end_kmh" => vk,
            "action" => act,
            "accel_mps2" => acc,
            "limit_kmh" => vec![80.0; xs.len()],
        )
        .unwrap();
        write(&dir, "steps", &mut steps);
    }
    fs::write(
        dir.join("_cell.toml"),
        "key = \"00\"\nstatus = \"done\"\nversion = \"0.1.0\"\n",
    )
    .unwrap();
}

fn write(dir: &Path, table: &str, df: &mut DataFrame) {
    let file = fs::File::create(dir.join(format!("{table}.parquet"))).unwrap();
    ParquetWriter::new(file).finish(df).unwrap();
}

fn basic<'a>(
    algo: &'a str,
    variant: &'a str,
    section: &'a str,
    seed: &'a str,
) -> Vec<(&'a str, &'a str)> {
    vec![
        ("experiment", "basic"),
        ("algo", algo),
        ("variant", variant),
        ("section", section),
        ("seed", seed),
    ]
}

/// Training protects t0, t0+1, t0+2; execution: two identical copies with `exec` protects.
fn learned(t0: u32, exec: u32, time_s: f64) -> Vec<Ep> {
    let mut v: Vec<Ep> = (0..3).map(|e| ep("training", e, 150.0, t0 + e)).collect();
    v.extend((0..2).map(|e| ep("execution", e, time_s, exec)));
    v
}

/// A trapezoid speed profile of top speed `top` m/s, action +1 / 0 / -1.
fn trapezoid(top: f64) -> impl Fn(usize) -> (f64, f64) {
    move |k: usize| {
        let k = k as f64;
        let up = (k + 1.0) * 2.0;
        let down = (STEPS as f64 - 1.0 - k) * 2.0;
        let v = up.min(down).min(top).max(0.0);
        let a = if up < top && up <= down {
            1.0
        } else if down < top {
            -1.0
        } else {
            0.0
        };
        (v, a)
    }
}

fn tree(root: &Path) {
    // Basic: SAC shield and SSA on up-1 and down-6, two seeds. SSA protects less on up-1 in both
    // phases and on down-6 in training; on down-6 execution SSA protects 25 vs Shield's 20.
    for seed in ["1", "2"] {
        let s: u32 = seed.parse().unwrap();
        write_cell(
            root,
            &basic("sac", "shield", "up-1", seed),
            &learned(30, 20, 100.0),
            None,
        );
        let mut ssa = learned(10, 2 + s, 100.0 + f64::from(s));
        if seed == "2" {
            ssa[1].overspeed = 1; // one training episode overran once
        }
        write_cell(root, &basic("sac", "ssa", "up-1", seed), &ssa, None);
        write_cell(
            root,
            &basic("sac", "shield", "down-6", seed),
            &learned(30, 20, 110.0),
            None,
        );
        let mut ssa = learned(12, 24 + s, 110.0);
        if seed == "2" {
            for e in ssa.iter_mut().filter(|e| e.phase == "execution") {
                e.met = false; // seed 2 misses the schedule + 30 s
            }
        }
        write_cell(root, &basic("sac", "ssa", "down-6", seed), &ssa, None);
    }
    // Transfer: the up-8 SSA-DDPG actor on up-1 (protects 10 vs noise test 40: transferable).
    let mut t: Vec<Ep> = (0..2).map(|e| ep("execution", e, 95.0, 10)).collect();
    t.extend((0..2).map(|e| ep("noise-test", e, 90.0, 40)));
    let mut parts = basic("ddpg", "ssa", "up-1", "1");
    parts[0].1 = "transfer";
    parts.push(("source_section", "up-8"));
    write_cell(root, &parts, &t, None);
    // A SAC actor from another source (down-6): not the paper's experiment for the claim.
    let mut parts = basic("sac", "ssa", "down-1", "1");
    parts[0].1 = "transfer";
    parts.push(("source_section", "down-6"));
    write_cell(root, &parts, &t, None);
    // Robustness: SSA-DDPG on up-1, original and two disturbed cells: the speed keeps its shape,
    // the action of the strongly disturbed cell alternates (PCC far below 0.7).
    let trap = trapezoid(12.0);
    for (eps_r, delta_r) in [("0", "0"), ("0.1", "0.1"), ("0.5", "0.5")] {
        let mut parts = basic("ddpg", "ssa", "up-1", "1");
        parts[0].1 = "robustness";
        parts.push(("epsilon_r", eps_r));
        parts.push(("delta_r", delta_r));
        let strong = eps_r == "0.5";
        let profile = |k: usize| {
            let (v, a) = trap(k);
            if strong {
                // Same speed shape (scaled), actions alternating full traction and braking.
                (v * 0.99, if k.is_multiple_of(2) { 1.0 } else { -1.0 })
            } else {
                (v, a)
            }
        };
        let eps: Vec<Ep> = (0..2).map(|e| ep("execution", e, 100.0, 1)).collect();
        write_cell(root, &parts, &eps, Some(&profile));
    }
    // Ablation: SSA-SAC on down-4, mu-hat executes; `double` runs a profile of another shape.
    for (learner, top) in [("same", 12.0), ("half", 11.5), ("double", 4.0)] {
        let mut parts = basic("sac", "ssa", "down-4", "1");
        parts[0].1 = "ablation";
        parts.push(("learner", learner));
        let mut eps = learned(10, 1, 100.0 + top);
        for e in &mut eps {
            e.deployed = "mu-hat";
        }
        let shape: Box<Profile<'static>> = if learner == "double" {
            // Accelerate, brake to a crawl, accelerate again: not the trapezoid's trend.
            Box::new(move |k: usize| {
                let v = if k < 10 || (20..30).contains(&k) {
                    10.0
                } else {
                    2.0
                };
                (if k + 1 == STEPS { 0.0 } else { v }, 0.0)
            })
        } else {
            Box::new(trapezoid(top))
        };
        write_cell(root, &parts, &eps, Some(&*shape));
    }
}

#[test]
fn paper_vs_ours_verdicts_on_a_tree_with_known_answers() {
    let dir = temp_dir("verdicts");
    let root = dir.join("results").join("pvo");
    tree(&root);
    let mut options = Options::for_results(&root);
    options.references = ["up-1", "down-6"]
        .map(|s| SectionRef {
            section: s.into(),
            scheduled_time_s: if s == "up-1" { 86.0 } else { 106.156 },
            recorded_traction_kwh: Some(40.0),
            min_running_time_s: None,
        })
        .to_vec();
    // The optimum at SSA-SAC up-1's mean running time (101.5 s: seeds at 101 s and 102 s) is
    // 16.4 kWh: its mean net energy, 20.5 kWh, is 25 % above it.
    let up1_time = (101.0 + 102.0) / 2.0;
    options.optima = vec![OptimumAt {
        section: "up-1".into(),
        time_limit_s: time_limit(up1_time),
        result: Ok(OptimumValue {
            energy_net_kwh: 16.4,
            running_time_s: up1_time,
        }),
    }];
    let summary = report(&root, &options).unwrap();
    let tables = &options.tables_dir;
    for name in PAPER_VS_OURS_TABLES {
        for ext in TABLE_FORMATS {
            assert!(
                tables.join(format!("{name}.{ext}")).is_file(),
                "{name}.{ext}: {:?}",
                summary.skipped
            );
        }
        // Every cell is comma-free, so CSV readers that split on commas read it right.
        let csv = fs::read_to_string(tables.join(format!("{name}.csv"))).unwrap();
        assert!(!csv.contains('"'), "{name}.csv quotes a cell:\n{csv}");
    }

    // tablecompare: SSA worse on down-6 execution -> a negative reduction and "does not hold".
    let tc = tables.join("paper-vs-ours-tablecompare.csv");
    let row = csv_row(&tc, &["6", "Down", "Execution", "SAC"]);
    let (ssa, sh) = ((25.0 + 26.0) / 2.0, 20.0);
    assert_eq!(
        get(&row, "Reduction (%) ours"),
        format!("{:.2}", (sh - ssa) / sh * 100.0)
    );
    assert!(get(&row, "Reduction (%) ours").starts_with('-'));
    assert!(get(&row, "Verdict: SSA-DRL protects less").starts_with(DOES_NOT_HOLD));
    assert_eq!(get(&row, "Seeds"), "2");
    assert_eq!(get(&row, "SSA-DRL ours"), "25.50 ± 0.71");
    assert_eq!(get(&row, "Comparison (%) paper"), "99.60");
    let row = csv_row(&tc, &["1", "Up", "Train", "SAC"]);
    // Training: per seed mean of 10, 11, 12 = 11 vs 31: +64.52 %.
    assert_eq!(
        get(&row, "Reduction (%) ours"),
        format!("{:.2}", (31.0 - 11.0) / 31.0 * 100.0)
    );
    assert_eq!(get(&row, "Verdict: SSA-DRL protects less"), HOLDS);
    let row = csv_row(&tc, &["3", "Up", "Train", "DDPG"]);
    assert_eq!(get(&row, "Verdict: SSA-DRL protects less"), NOT_RUN);

    // The claims.
    let claims = tables.join("paper-vs-ours.csv");
    let claim = |id: &str, scope: &str| {
        let text = fs::read_to_string(&claims).unwrap();
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{id},")) && l.contains(scope))
            .unwrap_or_else(|| panic!("no claim {id} / {scope} in\n{text}"));
        let first: Vec<&str> = line.split(',').take(3).collect();
        csv_row(&claims, &first)
    };
    let r = claim("fewer-protects", "SSA-SAC vs Sh-SAC: execution");
    assert_eq!(
        get(&r, "Verdict"),
        format!("{DOES_NOT_HOLD} in 1 of 2 sections")
    );
    assert!(get(&r, "Ours").contains("down-6 (-27.50 %)"), "{r:?}");
    let r = claim("fewer-protects", "SSA-SAC vs Sh-SAC: training");
    assert_eq!(get(&r, "Verdict"), HOLDS);
    let r = claim("fewer-protects", "SSA-DDPG vs Sh-DDPG: training");
    assert_eq!(get(&r, "Verdict"), NOT_RUN);
    let r = claim("zero-overspeed", "SSA-SAC basic");
    assert_eq!(get(&r, "Verdict"), DOES_NOT_HOLD);
    assert!(get(&r, "Ours").contains("up-1 (1 steps)"), "{r:?}");
    let r = claim("zero-overspeed", "SSA-DDPG basic");
    assert_eq!(get(&r, "Verdict"), NOT_RUN);
    let r = claim("zero-overspeed", "transfer experiment");
    assert_eq!(get(&r, "Verdict"), HOLDS);
    let r = claim("schedule-margin", "SSA-SAC");
    assert_eq!(
        get(&r, "Verdict"),
        format!("{DOES_NOT_HOLD} in 1 of 2 sections")
    );
    assert!(get(&r, "Ours").contains("down-6 (1 seeds)"), "{r:?}");
    // The paper's own means are over its schedule + 30 s in some sections (up-1 SAC: 135.66 s).
    assert!(get(&r, "Paper").contains("up-1"), "{r:?}");
    let r = claim("traction-energy", "SSA-SAC");
    assert!(get(&r, "Verdict").starts_with("not comparable"), "{r:?}");
    let r = claim("transferability", "SSA-DDPG");
    assert_eq!(
        get(&r, "Verdict"),
        "holds on the paper's 1 transferable targets run"
    );
    let r = claim("transferability", "SSA-SAC");
    assert_eq!(get(&r, "Verdict"), NOT_RUN);
    assert_eq!(
        get(&r, "Ours"),
        "not run from section 8 (1 targets from other sources)"
    );
    let r = claim("noise-test", "SSA-SAC");
    assert_eq!(get(&r, "Verdict"), HOLDS);
    let r = claim("noise-test", "SSA-DDPG");
    assert_eq!(get(&r, "Verdict"), HOLDS);
    let r = claim("robustness-pcc", "speed");
    assert_eq!(get(&r, "Verdict"), HOLDS, "{r:?}");
    let r = claim("robustness-pcc", "action");
    assert_eq!(
        get(&r, "Verdict"),
        format!("{DOES_NOT_HOLD} in 2 of 4 episodes"),
        "{r:?}"
    );
    let r = claim("additional-learner", "down-4 SSA-SAC");
    // One of two structures differs (double); the paper allows three for SSA-SAC.
    assert_eq!(get(&r, "Verdict"), HOLDS, "{r:?}");
    assert!(
        get(&r, "Ours").starts_with("1 of 2 structures differ much"),
        "{r:?}"
    );
    let r = claim("max-decline", "execution");
    assert!(get(&r, "Ours").starts_with("82.50 % (up-1 SAC)"), "{r:?}");

    // table4: SSA-SAC up-1 beside the paper, with the optimum's gap.
    let row = csv_row(
        &tables.join("paper-vs-ours-table4.csv"),
        &["1", "Up", "SSA-SAC"],
    );
    assert_eq!(get(&row, "Time (s) paper"), "135.66 ± 57.90");
    assert_eq!(get(&row, "Time (s) ours"), "101.50 ± 0.71");
    assert_eq!(get(&row, "Within schedule + 30 s paper"), "no");
    assert_eq!(get(&row, "Within schedule + 30 s ours"), "yes");
    assert_eq!(get(&row, "Net energy (kWh) ours"), "20.50 ± 0.00");
    assert_eq!(get(&row, "DP optimum at our time (kWh)"), "16.40");
    assert_eq!(get(&row, "Above the optimum (%)"), "25.00");
    assert_eq!(get(&row, "Overspeed ours"), "1");
    let row = csv_row(
        &tables.join("paper-vs-ours-table4.csv"),
        &["6", "Down", "SSA-SAC"],
    );
    assert_eq!(
        get(&row, "Within schedule + 30 s ours"),
        "no (1 of 2 seeds)"
    );
    let row = csv_row(
        &tables.join("paper-vs-ours-table4.csv"),
        &["2", "Up", "SSA-DDPG"],
    );
    assert_eq!(get(&row, "Time (s) ours"), NOT_RUN);

    // table5: the paper's up-1 row beside ours.
    let row = csv_row(&tables.join("paper-vs-ours-table5.csv"), &["1", "Up"]);
    assert_eq!(get(&row, "Actor"), "up-8 (SSA-DDPG)");
    assert_eq!(get(&row, "Protect counts ours"), "10.00");
    assert_eq!(get(&row, "Noise test ours"), "40.00");
    assert_eq!(get(&row, "Protect / noise ours"), "0.25");
    assert_eq!(get(&row, "Transferable paper"), "yes");
    assert_eq!(get(&row, "Transferable ours"), "yes");

    // optimality-gap: the optimum given, and "not computed" where the caller gave none.
    let row = csv_row(&tables.join("optimality-gap.csv"), &["1", "Up", "SSA-SAC"]);
    assert_eq!(get(&row, "Above the optimum (kWh)"), "4.10");
    let row = csv_row(&tables.join("optimality-gap.csv"), &["1", "Up", "Sh-SAC"]);
    assert_eq!(get(&row, "DP optimum (kWh)"), "not computed");

    // adexp: double differs, half does not.
    let ad = tables.join("paper-vs-ours-adexp.csv");
    assert_eq!(
        get(
            &csv_row(&ad, &["4", "Down", "SSA-SAC", "yes", "double"]),
            "Differs much"
        ),
        "yes"
    );
    assert_eq!(
        get(
            &csv_row(&ad, &["4", "Down", "SSA-SAC", "yes", "half"]),
            "Differs much"
        ),
        "no"
    );
    // The Markdown carries the notes: per-seed averaging and the quotes.
    let md = fs::read_to_string(tables.join("paper-vs-ours.md")).unwrap();
    assert!(
        md.contains("each seed's episodes are averaged first"),
        "{md}"
    );
    assert!(
        md.contains("SSA-DRL can always reduce the protect times"),
        "{md}"
    );
}

#[test]
fn claims_of_absent_experiments_say_not_run() {
    let dir = temp_dir("absent");
    let root = dir.join("results").join("fixed");
    write_cell(
        &root,
        &basic("flat-out", "none", "up-3", "1"),
        &[ep("execution", 0, 200.0, 0)],
        None,
    );
    let options = Options::for_results(&root);
    let summary = report(&root, &options).unwrap();
    let skipped = summary.skipped.join("\n");
    for name in [
        "paper-vs-ours-table5",
        "paper-vs-ours-robustness",
        "paper-vs-ours-adexp",
        "optimality-gap",
    ] {
        assert!(
            skipped.contains(&format!("{name}: skipped: ")),
            "{name}:\n{skipped}"
        );
    }
    let text = fs::read_to_string(options.tables_dir.join("paper-vs-ours.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let verdict = header.iter().position(|h| *h == "Verdict").unwrap();
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells[verdict], NOT_RUN, "{line}");
    }
}
