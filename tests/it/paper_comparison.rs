//! `paper-vs-ours` end to end on a reduced real pipeline (SAC and DDPG, shield and SSA, two seeds,
//! a fixed policy; tiny budgets, coarse distance steps): `run` ends with the report, whose
//! paper-vs-ours and optimality-gap tables are then recomputed independently from the Parquet
//! files with DuckDB (not the report's polars code) and compared cell by cell. Needs python3 with
//! duckdb (`.ci/run` installs it); without it the test fails when `CI=true` and skips the Python
//! part with a note otherwise.

use crate::pipeline_support;

use std::fs;
use std::path::Path;

use pipeline_support::*;
use ssa_drl_report::inspect;

/// Recomputes, from the Parquet files alone: per-seed means then mean ± std over seeds of the
/// protect times (tablecompare, every section/algo/phase), the signed reduction and its verdict;
/// table4's SSA running time and summed overspeed; the optimality gap's net energy and its
/// difference to the optimum the table states. Prints "paper-vs-ours ok N" with the cells checked.
const CHECK: &str = include_str!("pipeline_support/paper_vs_ours_check.py");

#[test]
fn paper_vs_ours_from_a_reduced_pipeline_agrees_with_duckdb() {
    let dir = temp_dir("paper-vs-ours");
    let pipeline = dir.join("pvo.toml");
    fs::write(
        &pipeline,
        format!(
            "name = \"pvo\"\nexperiment = \"basic\"\nline = \"{LINE}\"\n[grid]\n\
             sections = [\"up-1\"]\nalgos = [\"sac\", \"ddpg\", \"switching:800\"]\n\
             variants = [\"shield\", \"ssa\"]\nseeds = [1, 2]\n[budget]\nepisodes = 3\n\
             execution_episodes = 2\n[env]\ndx_m = 100.0\n"
        ),
    )
    .unwrap();
    let results = dir.join("r");
    let summary = run_pipeline_ok(&pipeline, &results, &["--jobs", "2"]);
    assert!(
        summary.contains("10 cells (shard 0/1): 10 ran"),
        "{summary}"
    );
    let tables = results.join("tables");
    for name in [
        "paper-vs-ours",
        "paper-vs-ours-table4",
        "paper-vs-ours-tablecompare",
        "optimality-gap",
    ] {
        assert!(tables.join(format!("{name}.csv")).is_file(), "{name}");
    }
    // The shield's guarantee: SSA-DRL never overspeeds, so the claim holds wherever it ran.
    let claims = tables.join("paper-vs-ours.csv");
    for algo in ["SAC", "DDPG"] {
        let row = inspect::csv_row(
            &claims,
            &[
                "zero-overspeed",
                "table4",
                &format!("SSA-{algo} basic: every section; training + execution"),
            ],
        )
        .expect("zero-overspeed row");
        assert_eq!(inspect::value(&row, "Verdict"), Some("holds"), "{row:?}");
    }
    // The fixed policy stops: the CLI solved the DP at its running time.
    let row = inspect::csv_row(
        &tables.join("optimality-gap.csv"),
        &["1", "Up", "switching:800"],
    )
    .expect("switching:800 row");
    let optimum: f64 = inspect::value(&row, "DP optimum (kWh)")
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no optimum: {row:?}"));
    let ours: f64 = inspect::value(&row, "Net energy (kWh)")
        .and_then(|v| v.split(" ± ").next()?.parse().ok())
        .unwrap();
    // Coasting from 800 m is slower than the fastest run: the DP at its time saves energy.
    assert!(optimum <= ours + 0.05, "{row:?}");

    // 4 tablecompare rows (2 algos x 2 phases), 2 table4 rows, and at least the fixed policy's gap.
    if let Some(checked) = recompute_with_duckdb(&results, &tables) {
        assert!(checked >= 7, "{checked}");
    }
}

/// Runs [`CHECK`] on a results tree and its tables; the number of cells it checked, or `None`
/// (with a note) where python3 lacks duckdb outside CI.
fn recompute_with_duckdb(results: &Path, tables: &Path) -> Option<usize> {
    if !python_can_check("duckdb", "the DuckDB recomputation") {
        return None;
    }
    let text = python_ok(&[
        "-c",
        CHECK,
        results.to_str().unwrap(),
        tables.to_str().unwrap(),
    ]);
    text.trim().rsplit(' ').next().and_then(|n| n.parse().ok())
}

/// A seconds-scale profile: the four experiments of `reproduce-all --profile quick` with tiny
/// budgets on a coarse distance step, written where `--pipelines` finds them.
fn tiny_profile(pipelines: &Path, dir: &str) {
    let budget = "[budget]\nepisodes = 2\nexecution_episodes = 2\n[env]\ndx_m = 100.0\n";
    let files = [
        (
            "basic",
            "experiment = \"basic\"\n[grid]\nsections = [\"up-1\", \"up-8\"]\n\
             algos = [\"sac\", \"ddpg\"]\nvariants = [\"shield\", \"ssa\"]\nseeds = [1, 2]\n",
        ),
        (
            "transfer",
            "experiment = \"transfer\"\n[transfer]\nsources = [\"up-8\"]\n[grid]\n\
             sections = [\"up-1\"]\nalgos = [\"ddpg\"]\nvariants = [\"ssa\"]\nseeds = [1]\n",
        ),
        (
            "robustness",
            "experiment = \"robustness\"\n[robustness]\nepsilon_r = [0.1, 0.5]\n\
             delta_r = [0.1, 0.5]\n[grid]\nsections = [\"up-1\"]\nalgos = [\"ddpg\"]\n\
             variants = [\"ssa\"]\nseeds = [1]\n",
        ),
        (
            "ablation",
            "experiment = \"ablation\"\n[grid]\nsections = [\"up-1\"]\nalgos = [\"ddpg\"]\n\
             variants = [\"ssa\"]\nseeds = [1]\nlearners = [\"same\", \"half\"]\n",
        ),
    ];
    fs::create_dir_all(pipelines.join(dir)).unwrap();
    for (name, body) in files {
        fs::write(
            pipelines.join(dir).join(format!("{name}.toml")),
            format!("name = \"tiny-{name}\"\nline = \"{LINE}\"\n{body}{budget}"),
        )
        .unwrap();
    }
}

#[test]
fn reproduce_all_runs_every_experiment_resumes_and_its_tables_agree_with_duckdb() {
    let dir = temp_dir("reproduce-all");
    let pipelines = dir.join("pipelines");
    tiny_profile(&pipelines, "reproduce-quick");
    let results = dir.join("r");
    let reproduce = |extra: &[&str]| {
        let mut a = vec![
            "reproduce-all",
            "--pipelines",
            pipelines.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
            "--jobs",
            "2",
            "--quiet",
        ];
        a.extend_from_slice(extra);
        ssa_drl().args(&a).output().unwrap()
    };

    // The dry run prints the plan and its projection and writes nothing.
    let out = reproduce(&["--profile", "quick", "--dry-run"]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    for name in [
        "tiny-basic",
        "tiny-transfer",
        "tiny-robustness",
        "tiny-ablation",
        "total",
    ] {
        assert!(text.lines().any(|l| l.starts_with(name)), "{name}: {text}");
    }
    assert!(!results.exists());

    let out = reproduce(&["--profile", "quick"]);
    let text = stdout(&out);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("tiny-basic: 16 cells (shard 0/1): 16 ran"),
        "{text}"
    );
    assert!(text.contains("every experiment complete"), "{text}");
    for kind in ["basic", "transfer", "robustness", "ablation"] {
        assert!(
            results.join(format!("experiment={kind}")).is_dir(),
            "{kind}"
        );
    }
    let tables = results.join("tables");
    for name in [
        "paper-vs-ours",
        "paper-vs-ours-table5",
        "optimality-gap",
        "table5",
    ] {
        assert!(tables.join(format!("{name}.csv")).is_file(), "{name}");
    }
    let figures = results.join("figures");
    for stem in ["robustness", "adexp", "speedprofile"] {
        assert!(figures.join(format!("{stem}.png")).is_file(), "{stem}");
    }
    if let Some(checked) = recompute_with_duckdb(&results, &tables) {
        // 2 sections x 2 algos x 2 phases in tablecompare, 4 table4 rows.
        assert!(checked >= 12, "{checked}");
    }

    // A second run finds every cell done.
    let out = reproduce(&["--profile", "quick"]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("tiny-basic: 16 cells (shard 0/1): 0 ran, 16 already done"),
        "{text}"
    );

    // The tree belongs to the quick profile: another profile is refused by name.
    for file in ["paper", "transfer", "robustness", "ablation"] {
        let src = if file == "paper" { "basic" } else { file };
        fs::copy(
            pipelines
                .join("reproduce-quick")
                .join(format!("{src}.toml")),
            pipelines.join(format!("{file}.toml")),
        )
        .unwrap();
    }
    let out = reproduce(&["--profile", "paper"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("_reproduce.toml") && err.contains("profile `quick`"),
        "{err}"
    );
}
