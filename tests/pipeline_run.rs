//! Running pipelines end to end through the binary: determinism across worker counts, resume
//! after SIGKILL at random points, skipping done cells, the plan's reasons, provenance metadata.

mod pipeline_support;

use std::path::Path;
use std::time::Duration;

use pipeline_support::*;
use ssa_drl::pipeline::cell::{cell_key, CellState, Status};

const SECTIONS: [&str; 3] = ["up-1", "up-3", "down-2"];
const ALGOS: [&str; 2] = ["flat-out", "switching:600"];

fn run_into(pipeline: &Path, results: &Path, jobs: &str) -> String {
    let out = run_ok(&[
        "run",
        pipeline.to_str().unwrap(),
        "--results",
        results.to_str().unwrap(),
        "--jobs",
        jobs,
        "--quiet",
    ]);
    stdout(&out)
}

fn plan_lines(pipeline: &Path, results: &Path, extra: &[&str]) -> Vec<String> {
    let mut args = vec![
        "plan",
        pipeline.to_str().unwrap(),
        "--results",
        results.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    stdout(&run_ok(&args))
        .lines()
        .filter(|l| l.starts_with("run ") || l.starts_with("skip "))
        .map(String::from)
        .collect()
}

#[test]
fn jobs_1_and_jobs_2_write_identical_rows() {
    let dir = temp_dir("determinism");
    let pipeline = write_pipeline(&dir, &SECTIONS, &ALGOS, &[1, 2], 3, "");
    let (a, b) = (dir.join("a"), dir.join("b"));
    let summary = run_into(&pipeline, &a, "1");
    assert!(
        summary.contains("12 cells (shard 0/1): 12 ran"),
        "{summary}"
    );
    run_into(&pipeline, &b, "2");
    let (rows_a, rows_b) = (deterministic_rows(&a), deterministic_rows(&b));
    assert_eq!(rows_a.len(), 12 * 4, "four tables per cell");
    assert_eq!(rows_a, rows_b);
    // Row counts follow the budgets: 3 execution episodes per cell, every step recorded.
    let ep = Path::new("experiment=basic/algo=flat-out/variant=none/section=up-3/seed=1");
    let episodes: usize = rows_a[&ep.join("episodes.parquet")]
        .iter()
        .map(|b| b.num_rows())
        .sum();
    assert_eq!(episodes, 3);
    let steps: usize = rows_a[&ep.join("steps.parquet")]
        .iter()
        .map(|b| b.num_rows())
        .sum();
    assert_eq!(steps, 3 * 165, "up-3 has the paper's 165 steps");
    // Same cells, same keys, in both trees.
    let key =
        |root: &Path| metadata(&root.join(ep).join("steps.parquet"))["ssa_drl.cell_key"].clone();
    assert_eq!(key(&a), key(&b));
}

#[test]
fn every_file_carries_provenance() {
    let dir = temp_dir("provenance");
    let pipeline = write_pipeline(&dir, &["up-1"], &["flat-out"], &[7], 2, "");
    let results = dir.join("r");
    run_into(&pipeline, &results, "1");
    let cell = results.join("experiment=basic/algo=flat-out/variant=none/section=up-1/seed=7");
    let state = std::fs::read_to_string(cell.join("_cell.toml")).unwrap();
    let success = std::fs::read_to_string(cell.join("_SUCCESS")).unwrap();
    for table in ["episodes", "steps", "interventions", "timings"] {
        let meta = metadata(&cell.join(format!("{table}.parquet")));
        assert_eq!(meta["ssa_drl.table"], table);
        assert_eq!(meta["ssa_drl.schema_version"], "1");
        assert_eq!(meta["ssa_drl.version"], env!("CARGO_PKG_VERSION"));
        assert_eq!(meta["ssa_drl.seed"], "7");
        assert_eq!(meta["ssa_drl.pipeline"], "t");
        assert_eq!(meta["ssa_drl.cell_key"], success.trim());
        assert!(state.contains(&meta["ssa_drl.cell_key"]));
        assert!(meta["ssa_drl.cell_config"].contains("section = \"up-1\""));
        assert!(meta["ssa_drl.git_commit"].len() == 40 || meta["ssa_drl.git_commit"] == "unknown");
        assert!(["true", "false", "unknown"].contains(&meta["ssa_drl.git_dirty"].as_str()));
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
    assert!(
        lines.iter().all(|l| l.starts_with("run   new")),
        "{lines:?}"
    );
    run_into(&pipeline, &results, "2");
    let file = results
        .join("experiment=basic/algo=flat-out/variant=none/section=up-1/seed=1/episodes.parquet");
    let before = std::fs::metadata(&file).unwrap().modified().unwrap();
    let again = run_into(&pipeline, &results, "2");
    assert!(again.contains("0 ran, 6 already done"), "{again}");
    assert_eq!(
        std::fs::metadata(&file).unwrap().modified().unwrap(),
        before
    );
    let lines = plan_lines(&pipeline, &results, &[]);
    assert!(
        lines.iter().all(|l| l.starts_with("skip  done")),
        "{lines:?}"
    );
    let forced = plan_lines(&pipeline, &results, &["--force"]);
    assert!(
        forced.iter().all(|l| l.starts_with("run   forced")),
        "{forced:?}"
    );

    // Doctor the state files into each situation plan must recognise.
    let cell = |s: &str| {
        results.join(format!(
            "experiment=basic/algo=flat-out/variant=none/section={s}/seed=1"
        ))
    };
    let rewrite = |s: &str, f: &dyn Fn(&mut CellState)| {
        let mut state = CellState::read(&cell(s)).unwrap().unwrap();
        f(&mut state);
        state.write(&cell(s)).unwrap();
    };
    rewrite("up-1", &|st| {
        st.version = "0.0.0".into();
        st.key = cell_key(&st.config, "0.0.0");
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
    let lines = plan_lines(&pipeline, &results, &["--rerun-failed"]);
    assert!(
        shown(&lines, "up-3").starts_with("run   failed before"),
        "{lines:?}"
    );
    // A failed cell makes the run fail until it is retried.
    let out = ssa_drl()
        .args([
            "run",
            pipeline.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        stdout(&out).contains("2 ran, 3 already done, 0 failed, 1 failed before"),
        "{}",
        stdout(&out)
    );
    run_ok(&[
        "run",
        pipeline.to_str().unwrap(),
        "--results",
        results.to_str().unwrap(),
        "--quiet",
        "--rerun-failed",
    ]);

    // A changed setting reruns every cell, with its reason.
    let changed = write_pipeline(
        &dir,
        &SECTIONS,
        &ALGOS,
        &[1],
        2,
        "[env]\ncoast_band = 0.01\n",
    );
    let lines = plan_lines(&changed, &results, &[]);
    assert!(
        lines.iter().all(|l| l.starts_with("run   config changed")),
        "{lines:?}"
    );
}

#[test]
fn shards_split_the_cells_and_together_cover_them() {
    let dir = temp_dir("shards");
    let pipeline = write_pipeline(&dir, &SECTIONS, &ALGOS, &[1], 1, "");
    let results = dir.join("r");
    for shard in ["0/2", "1/2"] {
        let out = stdout(&run_ok(&[
            "run",
            pipeline.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
            "--quiet",
            "--shard",
            shard,
        ]));
        assert!(out.contains("3 cells (shard"), "{out}");
    }
    // The environment of a Slurm array task selects the shard the same way.
    let out = ssa_drl()
        .args([
            "plan",
            pipeline.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
        ])
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .output()
        .unwrap();
    assert!(stdout(&out).contains("(shard 1/2)"), "{}", stdout(&out));
    let lines = plan_lines(&pipeline, &results, &[]);
    assert!(
        lines.iter().all(|l| l.starts_with("skip  done")),
        "{lines:?}"
    );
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

#[test]
fn sigkill_at_random_points_then_resume_equals_an_uninterrupted_run() {
    let dir = temp_dir("kill");
    let sections = [
        "up-1", "up-2", "up-3", "up-4", "up-5", "up-6", "up-7", "up-8", "down-1", "down-2",
        "down-3", "down-4",
    ];
    let pipeline = write_pipeline(
        &dir,
        &sections,
        &["flat-out", "switching:700", "constant:0.3"],
        &[1],
        4,
        "",
    );
    let reference = dir.join("reference");
    run_into(&pipeline, &reference, "2");
    let killed = dir.join("killed");
    let args = [
        "run",
        pipeline.to_str().unwrap(),
        "--results",
        killed.to_str().unwrap(),
        "--jobs",
        "2",
        "--quiet",
    ];
    let mut completed_early = 0;
    for delay in delays_ms(0x5eed_cafe, 6, 400) {
        let mut child = ssa_drl()
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay));
        if child.try_wait().unwrap().is_some() {
            completed_early += 1;
        }
        child.kill().ok(); // SIGKILL on Unix
        child.wait().unwrap();
        // Whatever is on disk now opens fully: no truncated Parquet file.
        if killed.exists() {
            for rel in parquet_files(&killed) {
                read_batches(&killed.join(rel));
            }
        }
    }
    assert!(
        completed_early < 6,
        "no kill landed mid-run; the test proves nothing"
    );
    let out = stdout(&run_ok(&args));
    assert!(out.contains("36 cells"), "{out}");
    assert_eq!(deterministic_rows(&killed), deterministic_rows(&reference));
    let leftovers: Vec<String> = all_files(&killed)
        .into_iter()
        .filter(|f| f.contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let lines = plan_lines(&pipeline, &killed, &[]);
    assert!(
        lines.iter().all(|l| l.starts_with("skip  done")),
        "{lines:?}"
    );
}

#[test]
fn an_invalid_pipeline_fails_with_its_file_and_key_and_writes_nothing() {
    let dir = temp_dir("invalid");
    let pipeline = write_pipeline(&dir, &["up-1", "up-99"], &["flat-out"], &[1], 1, "");
    let results = dir.join("r");
    let out = ssa_drl()
        .args([
            "run",
            pipeline.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("t.toml: grid.sections[1]: unknown section `up-99`"),
        "{err}"
    );
    assert!(!results.exists());
}

#[test]
fn ctrl_c_stops_cleanly_and_the_next_run_finishes_the_rest() {
    let dir = temp_dir("sigint");
    let sections = [
        "up-1", "up-2", "up-3", "up-4", "up-5", "up-6", "up-7", "up-8",
    ];
    let pipeline = write_pipeline(
        &dir,
        &sections,
        &["flat-out", "switching:700"],
        &[1, 2],
        4,
        "",
    );
    let results = dir.join("r");
    let args = [
        "run",
        pipeline.to_str().unwrap(),
        "--results",
        results.to_str().unwrap(),
        "--jobs",
        "2",
        "--quiet",
    ];
    let child = ssa_drl()
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(250));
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
    for rel in parquet_files(&results) {
        read_batches(&results.join(rel));
    }
    let rest = stdout(&run_ok(&args));
    assert!(rest.contains("32 cells"), "{rest}");
    let reference = dir.join("reference");
    run_into(&pipeline, &reference, "1");
    assert_eq!(deterministic_rows(&results), deterministic_rows(&reference));
}
