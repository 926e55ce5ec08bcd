//! Running pipelines end to end through the binary: determinism across worker counts, resume
//! after SIGKILL at random points and after Ctrl-C, skipping done cells, the plan's reasons,
//! shards, provenance metadata.

use crate::pipeline_support;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use pipeline_support::*;
use ssa_drl::pipeline::cell::{cell_key, CellState, Status, RESULTS_MODEL_VERSION};

const SECTIONS: [&str; 3] = ["up-1", "up-3", "down-2"];
const ALGOS: [&str; 2] = ["flat-out", "switching:600"];
const EIGHT: [&str; 8] = [
    "up-1", "up-2", "up-3", "up-4", "up-5", "up-6", "up-7", "up-8",
];

fn flat_out_cell(results: &Path, section: &str, seed: u64) -> std::path::PathBuf {
    results.join(format!(
        "experiment=basic/algo=flat-out/variant=none/section={section}/seed={seed}"
    ))
}

#[test]
fn jobs_1_and_jobs_2_write_identical_rows() {
    let dir = temp_dir("determinism");
    let pipeline = write_pipeline(&dir, &SECTIONS, &ALGOS, &[1, 2], 3, "");
    let (a, b) = (dir.join("a"), dir.join("b"));
    let summary = run_pipeline_ok(&pipeline, &a, &["--jobs", "1"]);
    assert!(
        summary.contains("12 cells (shard 0/1): 12 ran"),
        "{summary}"
    );
    run_pipeline_ok(&pipeline, &b, &["--jobs", "2"]);
    let (rows_a, rows_b) = (deterministic_rows(&a), deterministic_rows(&b));
    assert_eq!(rows_a.len(), 12 * 4, "four tables per cell");
    assert_eq!(rows_a, rows_b);
    // Row counts follow the budgets: 3 execution episodes per cell, every step recorded.
    let cell = flat_out_cell(Path::new(""), "up-3", 1);
    let rows =
        |table: &str| -> usize { rows_a[&cell.join(table)].iter().map(|b| b.num_rows()).sum() };
    assert_eq!(rows("episodes.parquet"), 3);
    assert_eq!(
        rows("steps.parquet"),
        3 * 165,
        "up-3 has the paper's 165 steps"
    );
    let key =
        |root: &Path| metadata(&root.join(&cell).join("steps.parquet"))["ssa_drl.cell_key"].clone();
    assert_eq!(key(&a), key(&b));
}

/// The commit a binary says it was built from (`ssa-drl --version`).
struct BuiltFrom {
    commit: String,
    dirty: String,
}

impl BuiltFrom {
    fn binary() -> BuiltFrom {
        let out = Command::new(env!("CARGO_BIN_EXE_ssa-drl"))
            .arg("--version")
            .output()
            .unwrap();
        let text = String::from_utf8(out.stdout).unwrap();
        let inner = text.split_once("(commit ").unwrap().1;
        let (commit, dirty) = inner
            .trim_end()
            .trim_end_matches(')')
            .split_once(", dirty: ")
            .unwrap();
        BuiltFrom {
            commit: commit.to_string(),
            dirty: dirty.to_string(),
        }
    }
}

/// Runs `git` on this checkout, `None` outside one.
fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

#[test]
fn the_binary_names_the_commit_it_was_built_from() {
    // cargo reruns build.rs whenever HEAD moves, so the binary this test runs was built from the
    // checkout's HEAD; a run records that commit, not the one the checkout has at run time.
    let built = BuiltFrom::binary();
    match git(&["rev-parse", "HEAD"]) {
        Some(head) => assert_eq!(built.commit, head),
        None => assert_eq!(built.commit, "unknown"),
    }
    assert!(["true", "false", "unknown"].contains(&built.dirty.as_str()));
}

#[test]
fn every_file_carries_provenance() {
    let dir = temp_dir("provenance");
    let pipeline = write_pipeline(&dir, &["up-1"], &["flat-out"], &[7], 2, "");
    let results = dir.join("r");
    run_pipeline_ok(&pipeline, &results, &[]);
    let cell = flat_out_cell(&results, "up-1", 7);
    let state = std::fs::read_to_string(cell.join("_cell.toml")).unwrap();
    let success = std::fs::read_to_string(cell.join("_SUCCESS")).unwrap();
    let built = BuiltFrom::binary();
    for table in ["episodes", "steps", "interventions", "timings"] {
        let meta = metadata(&cell.join(format!("{table}.parquet")));
        assert_eq!(meta["ssa_drl.table"], table);
        assert_eq!(
            meta["ssa_drl.schema_version"],
            ssa_drl::pipeline::tables::SCHEMA_VERSION
        );
        assert_eq!(meta["ssa_drl.version"], env!("CARGO_PKG_VERSION"));
        assert_eq!(meta["ssa_drl.seed"], "7");
        assert_eq!(meta["ssa_drl.pipeline"], "t");
        assert_eq!(meta["ssa_drl.cell_key"], success.trim());
        assert!(state.contains(&meta["ssa_drl.cell_key"]));
        assert!(meta["ssa_drl.cell_config"].contains("section = \"up-1\""));
        assert_eq!(meta["ssa_drl.git_commit"], built.commit);
        assert_eq!(meta["ssa_drl.git_dirty"], built.dirty);
        assert!(meta["ssa_drl.started_at"].ends_with('Z'));
        assert!(meta["ssa_drl.finished_at"] >= meta["ssa_drl.started_at"]);
        assert!(!meta["ssa_drl.host"].is_empty());
    }
    // Fixed policies are never overridden: an empty interventions table with its schema.
    let interventions = read_batches(&cell.join("interventions.parquet"));
    assert_eq!(interventions.iter().map(|b| b.num_rows()).sum::<usize>(), 0);
}

#[test]
fn a_second_run_skips_done_cells_and_plan_says_why() {
    let dir = temp_dir("resume");
    let pipeline = write_pipeline(&dir, &SECTIONS, &ALGOS, &[1], 2, "");
    let results = dir.join("r");
    let lines = plan_lines(&pipeline, &results, &[]);
    assert_eq!(lines.len(), 6);
    assert_all_start_with(&lines, "run   new");
    run_pipeline_ok(&pipeline, &results, &[]);
    let file = flat_out_cell(&results, "up-1", 1).join("episodes.parquet");
    let before = std::fs::metadata(&file).unwrap().modified().unwrap();
    let again = run_pipeline_ok(&pipeline, &results, &[]);
    assert!(again.contains("0 ran, 6 already done"), "{again}");
    assert_eq!(
        std::fs::metadata(&file).unwrap().modified().unwrap(),
        before
    );
    assert_all_start_with(&plan_lines(&pipeline, &results, &[]), "skip  done");
    assert_all_start_with(
        &plan_lines(&pipeline, &results, &["--force"]),
        "run   forced",
    );

    // Doctor the state files into each situation plan must recognise.
    let switching =
        results.join("experiment=basic/algo=switching:600/variant=none/section=up-1/seed=1");
    let rewrite_at = |cell: &Path, f: &dyn Fn(&mut CellState)| {
        let mut state = CellState::read(cell).unwrap().unwrap();
        f(&mut state);
        state.write(cell).unwrap();
    };
    let rewrite =
        |s: &str, f: &dyn Fn(&mut CellState)| rewrite_at(&flat_out_cell(&results, s, 1), f);
    rewrite("up-1", &|st| {
        st.version = "0.0.0".into();
        st.key = cell_key(&st.config, "0.0.0", st.results_model);
    });
    // Results of an older results model are stale even where config and version agree.
    let older = RESULTS_MODEL_VERSION - 1;
    rewrite_at(&switching, &|st| {
        st.results_model = older;
        st.key = cell_key(&st.config, &st.version, older);
    });
    rewrite("up-3", &|st| st.status = Status::Failed);
    rewrite("down-2", &|st| st.status = Status::Running);
    let shown = |lines: &[String], s: &str| {
        lines
            .iter()
            .find(|l| l.contains("algo=flat-out") && l.contains(&format!("section={s}/")))
            .unwrap()
            .clone()
    };
    let lines = plan_lines(&pipeline, &results, &[]);
    assert!(
        shown(&lines, "up-1").starts_with("run   code changed"),
        "{lines:?}"
    );
    assert!(
        shown(&lines, "up-3").starts_with("skip  failed before"),
        "{lines:?}"
    );
    assert!(
        shown(&lines, "down-2").starts_with("run   interrupted before"),
        "{lines:?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("run   stale: results model changed")
                && l.contains("algo=switching:600/variant=none/section=up-1/")),
        "{lines:?}"
    );
    let lines = plan_lines(&pipeline, &results, &["--rerun-failed"]);
    assert!(
        shown(&lines, "up-3").starts_with("run   failed before"),
        "{lines:?}"
    );
    // A failed cell makes the run fail until it is retried.
    let out = run_pipeline(&pipeline, &results, &[]);
    assert!(!out.status.success());
    let summary = stdout(&out);
    assert!(
        summary.contains("3 ran, 2 already done, 0 failed, 1 failed before"),
        "{summary}"
    );
    // The stale cell was rerun by this model: its state and every table say so.
    let stale = &switching;
    let state = CellState::read(stale).unwrap().unwrap();
    assert_eq!(state.results_model, RESULTS_MODEL_VERSION);
    assert_eq!(state.status, Status::Done);
    for table in ["episodes", "steps", "timings"] {
        let meta = metadata(&stale.join(format!("{table}.parquet")));
        assert_eq!(
            meta["ssa_drl.results_model_version"],
            RESULTS_MODEL_VERSION.to_string(),
            "{table}"
        );
    }
    run_pipeline_ok(&pipeline, &results, &["--rerun-failed"]);

    // A changed setting reruns every cell, with its reason.
    let changed = write_pipeline(
        &dir,
        &SECTIONS,
        &ALGOS,
        &[1],
        2,
        "[env]\ncoast_band = 0.01\n",
    );
    assert_all_start_with(&plan_lines(&changed, &results, &[]), "run   config changed");
}

#[test]
fn shards_split_the_cells_and_together_cover_them() {
    let dir = temp_dir("shards");
    let pipeline = write_pipeline(&dir, &SECTIONS, &ALGOS, &[1], 1, "");
    let results = dir.join("r");
    for shard in ["0/2", "1/2"] {
        let out = run_pipeline_ok(&pipeline, &results, &["--shard", shard]);
        assert!(
            out.contains(&format!("3 cells (shard {shard}): 3 ran")),
            "{out}"
        );
    }
    assert_all_start_with(&plan_lines(&pipeline, &results, &[]), "skip  done");
    // The environment of a Slurm array task selects the shard the same way.
    let out = ssa_drl()
        .args(args("plan", &pipeline, &results, &[]))
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .output()
        .unwrap();
    assert!(stdout(&out).contains("(shard 1/2)"), "{}", stdout(&out));
}

/// A small deterministic generator for the kill delays (the test's own, seeded).
fn delays_ms(seed: u64, n: usize, max_ms: u64) -> Vec<u64> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            20 + x % max_ms
        })
        .collect()
}

/// Every Parquet file under `dir` opens fully: nothing truncated.
fn assert_all_readable(dir: &Path) {
    if dir.exists() {
        for rel in parquet_files(dir) {
            read_batches(&dir.join(rel));
        }
    }
}

/// After an interrupted or drained run: the next run finishes the cells left (32 in all), to the
/// rows one uninterrupted run with one job writes to `reference`.
fn assert_the_next_run_completes(pipeline: &Path, results: &Path, reference: &Path) {
    let rest = run_pipeline_ok(pipeline, results, &[]);
    assert!(rest.contains("32 cells"), "{rest}");
    run_pipeline_ok(pipeline, reference, &["--jobs", "1"]);
    assert_eq!(deterministic_rows(results), deterministic_rows(reference));
}

#[test]
fn sigkill_at_random_points_then_resume_equals_an_uninterrupted_run() {
    let dir = temp_dir("kill");
    let sections: Vec<&str> = EIGHT
        .iter()
        .copied()
        .chain(["down-1", "down-2", "down-3", "down-4"])
        .collect();
    let algos = ["flat-out", "switching:700", "constant:0.3"];
    let pipeline = write_pipeline(&dir, &sections, &algos, &[1], 4, "");
    let reference = dir.join("reference");
    run_pipeline_ok(&pipeline, &reference, &["--jobs", "2"]);
    let killed = dir.join("killed");
    let mut completed_early = 0;
    for delay in delays_ms(0x5eed_cafe, 6, 400) {
        if run_then_sigkill(&pipeline, &killed, Duration::from_millis(delay)) {
            completed_early += 1;
        }
        assert_all_readable(&killed);
    }
    assert!(
        completed_early < 6,
        "no kill landed mid-run; the test proves nothing"
    );
    let out = run_pipeline_ok(&pipeline, &killed, &["--jobs", "2"]);
    assert!(out.contains("36 cells"), "{out}");
    assert_eq!(deterministic_rows(&killed), deterministic_rows(&reference));
    let leftovers: Vec<_> = all_files(&killed)
        .into_iter()
        .filter(|f| f.to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    assert_all_start_with(&plan_lines(&pipeline, &killed, &[]), "skip  done");
}

#[test]
fn ctrl_c_stops_cleanly_and_the_next_run_finishes_the_rest() {
    let dir = temp_dir("sigint");
    let pipeline = write_pipeline(&dir, &EIGHT, &["flat-out", "switching:700"], &[1, 2], 4, "");
    let results = dir.join("r");
    let child = ssa_drl()
        .args(args(
            "run",
            &pipeline,
            &results,
            &["--jobs", "2", "--quiet"],
        ))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Ctrl-C once the run has started a cell (its handler is installed before any cell starts;
    // a fixed delay could land before it on a loaded machine and kill the process outright).
    let started = std::time::Instant::now();
    let cell_started = || {
        results.exists()
            && all_files(&results)
                .iter()
                .any(|f| f.ends_with("_cell.toml"))
    };
    while !cell_started() && started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let sent = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    let summary = stdout(&out);
    if summary.contains("32 ran") {
        eprintln!("note: the run finished before Ctrl-C arrived");
    } else {
        assert!(
            !out.status.success(),
            "an interrupted run must not report success"
        );
        assert!(summary.contains("interrupted"), "{summary}");
    }
    assert_all_readable(&results);
    assert_the_next_run_completes(&pipeline, &results, &dir.join("reference"));
}

/// `--drain-after`: no cell starts after the drain time, the running ones finish (none is left
/// running or interrupted), the exit is non-zero while cells are left, and the next run
/// finishes them to the same results as one run.
#[test]
fn a_drained_run_finishes_what_it_started_and_the_next_run_the_rest() {
    let dir = temp_dir("drain");
    let pipeline = write_pipeline(&dir, &EIGHT, &["flat-out", "switching:700"], &[1, 2], 4, "");
    let results = dir.join("r");
    let none = run_pipeline(&pipeline, &results, &["--drain-after", "0"]);
    assert!(!none.status.success(), "cells are left: not a success");
    let first = stdout(&none);
    assert!(
        first.contains(" 0 ran") && first.contains("32 not started"),
        "{first}"
    );
    assert!(
        !results.exists()
            || !all_files(&results)
                .iter()
                .any(|f| f.ends_with("_cell.toml"))
    );
    let some = run_pipeline(
        &pipeline,
        &results,
        &["--drain-after", "0.002", "--jobs", "2"],
    );
    let summary = stdout(&some);
    assert!(summary.contains(" 0 interrupted"), "{summary}");
    // On a loaded machine the 0.12 s may pass before any cell starts: then no folder exists.
    let written = if results.exists() {
        all_files(&results)
    } else {
        Vec::new()
    };
    for state in written.iter().filter(|f| f.ends_with("_cell.toml")) {
        let text = std::fs::read_to_string(results.join(state)).unwrap();
        assert!(
            text.contains("status = \"done\""),
            "{}: {text}",
            state.display()
        );
    }
    assert_the_next_run_completes(&pipeline, &results, &dir.join("reference"));
}

#[test]
fn an_invalid_pipeline_fails_with_its_file_and_key_and_writes_nothing() {
    let dir = temp_dir("invalid");
    let pipeline = write_pipeline(&dir, &["up-1", "up-99"], &["flat-out"], &[1], 1, "");
    let results = dir.join("r");
    let out = run_pipeline(&pipeline, &results, &[]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("t.toml: grid.sections[1]: unknown section `up-99`"),
        "{err}"
    );
    assert!(!results.exists());
}

#[test]
fn a_swept_pipeline_with_its_own_shield_spec_runs_end_to_end() {
    let dir = temp_dir("sweep");
    // One training and one execution episode of a small SAC behind a shield whose spec drops
    // the paper's mode-switch clauses, swept over two actor learning rates; a fixed policy
    // alongside shows the base value in its partition.
    let spec = "G(above_floor | stopped) & G(within_limit)";
    let text = format!(
        "name = \"s\"\nexperiment = \"basic\"\nline = \"{LINE}\"\n[grid]\nsections = [\"up-1\"]\n\
         algos = [\"sac\", \"flat-out\"]\nvariants = [\"shield\"]\nseeds = [3]\n\
         [grid.sweep]\n\"sac.actor_lr\" = [1e-4, 3e-4]\n\
         [budget]\nepisodes = 1\nexecution_episodes = 1\n\
         [sac]\nhidden = [16, 16]\n[training]\nbatch_size = 16\n[shield]\nspec = \"{spec}\"\n"
    );
    let pipeline = dir.join("s.toml");
    std::fs::write(&pipeline, text).unwrap();
    let results = dir.join("r");
    let summary = run_pipeline_ok(&pipeline, &results, &[]);
    assert!(summary.contains("3 cells (shard 0/1): 3 ran"), "{summary}");
    let base = "experiment=basic/algo=sac/variant=shield/section=up-1/seed=3";
    for (lr, written) in [("0.0001", "0.0001"), ("0.0003", "0.0003")] {
        let cell = results.join(format!("{base}/sac_actor_lr={lr}"));
        let meta = metadata(&cell.join("episodes.parquet"));
        let config = &meta["ssa_drl.cell_config"];
        assert!(config.contains("[hyper.sac]"), "{config}");
        assert!(
            config.contains(&format!("actor_lr = {written}")),
            "{config}"
        );
        assert!(config.contains("hidden = [16, 16]"), "{config}");
        assert!(config.contains("batch_size = 16"), "{config}");
        assert!(config.contains(spec), "{config}");
        let episodes: usize = read_batches(&cell.join("episodes.parquet"))
            .iter()
            .map(|b| b.num_rows())
            .sum();
        assert_eq!(episodes, 2, "one training and one execution episode");
        // The shield judged with the pipeline's spec: no intervention cites a mode-switch clause.
        for batch in read_batches(&cell.join("interventions.parquet")) {
            for r in strings(batch.column_by_name("reason").unwrap()) {
                assert!(!r.contains("traction ->"), "{r}");
            }
        }
    }
    let fixed = results
        .join("experiment=basic/algo=flat-out/variant=none/section=up-1/seed=3/sac_actor_lr=1e-05");
    assert!(fixed.join("_SUCCESS").exists());
    let meta = metadata(&fixed.join("episodes.parquet"));
    assert!(
        !meta["ssa_drl.cell_config"].contains("[hyper"),
        "a fixed policy reads none"
    );
}

/// A string column, plain or dictionary-encoded.
fn strings(col: &arrow_array::ArrayRef) -> Vec<String> {
    use arrow_array::cast::AsArray;
    if let Some(s) = col.as_string_opt::<i32>() {
        return s.iter().flatten().map(String::from).collect();
    }
    let d = col.as_any_dictionary();
    let values = d.values().as_string::<i32>();
    d.normalized_keys()
        .iter()
        .map(|&k| values.value(k).to_string())
        .collect()
}
