//! The pipeline's guarantees on learned cells, whose runners draw from the cell's RNG and train
//! networks: SAC and DDPG in the shield and ssa variants, and transfer and robustness cells (an
//! actor trained once per process, restored by every cell) give the same rows (every column but
//! the wall-clock ones, floats by bit pattern) with `--jobs 1` and `--jobs 2`, with two shards,
//! and after SIGKILLs that landed inside a running learned cell followed by a resume.

use crate::pipeline_support;

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use pipeline_support::*;
use ssa_drl::pipeline::cell::{CellState, Status};

/// Learned cells at a small budget (dx 100 m: about a fifth of the paper's steps).
fn learned_pipeline(dir: &Path, name: &str, episodes: u32, experiment: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    fs::write(
        &path,
        format!(
            "name = \"{name}\"\nline = \"{LINE}\"\n{experiment}\n[budget]\nepisodes = {episodes}\n\
             execution_episodes = 2\n[env]\ndx_m = 100.0\n"
        ),
    )
    .unwrap();
    path
}

const BASIC: &str = "experiment = \"basic\"\n[grid]\nsections = [\"up-1\", \"down-2\"]\n\
    algos = [\"sac\", \"ddpg\"]\nvariants = [\"shield\", \"ssa\"]\nseeds = [1, 2]";

const TRANSFER: &str = "experiment = \"transfer\"\n[transfer]\nsources = [\"up-8\"]\n[grid]\n\
    sections = [\"up-1\", \"up-2\"]\nalgos = [\"sac\", \"ddpg\"]\nvariants = [\"ssa\"]\nseeds = [1]";

const ROBUSTNESS: &str = "experiment = \"robustness\"\n[robustness]\nepsilon_r = [0.2, 0.5]\n\
    delta_r = [0.3]\n[grid]\nsections = [\"up-1\"]\nalgos = [\"sac\", \"ddpg\"]\n\
    variants = [\"ssa\"]\nseeds = [1]";

#[track_caller]
fn assert_same_rows(a: &Path, b: &Path, cells: usize) {
    let (rows_a, rows_b) = (deterministic_rows(a), deterministic_rows(b));
    assert_eq!(rows_a.len(), cells * 4, "four tables per cell");
    assert_eq!(
        rows_a.keys().collect::<Vec<_>>(),
        rows_b.keys().collect::<Vec<_>>()
    );
    for (file, batches) in &rows_a {
        assert!(batches == &rows_b[file], "{} differs", file.display());
    }
}

#[test]
fn learned_cells_are_identical_across_worker_counts_and_shards() {
    let dir = temp_dir("learned-jobs");
    for (name, experiment, cells) in [
        ("basic", BASIC, 16),
        ("transfer", TRANSFER, 4),
        ("robustness", ROBUSTNESS, 6),
    ] {
        let pipeline = learned_pipeline(&dir, name, 3, experiment);
        let (one, two, sharded) = (
            dir.join(format!("{name}-1")),
            dir.join(format!("{name}-2")),
            dir.join(format!("{name}-shards")),
        );
        let summary = run_pipeline_ok(&pipeline, &one, &["--jobs", "1"]);
        assert!(
            summary.contains(&format!("{cells} cells (shard 0/1): {cells} ran")),
            "{summary}"
        );
        run_pipeline_ok(&pipeline, &two, &["--jobs", "2"]);
        assert_same_rows(&one, &two, cells);
        // Each shard is its own process: it trains its own copy of a shared source.
        for shard in ["0/2", "1/2"] {
            run_pipeline_ok(&pipeline, &sharded, &["--jobs", "2", "--shard", shard]);
        }
        assert_same_rows(&one, &sharded, cells);
    }
}

/// Cell folders under `dir` whose state file says `running`.
fn running_cells(dir: &Path) -> Vec<PathBuf> {
    all_files(dir)
        .into_iter()
        .filter(|f| f.ends_with("_cell.toml"))
        .filter_map(|f| {
            let cell = dir.join(&f).parent()?.to_path_buf();
            let state = CellState::read(&cell)?.ok()?;
            (state.status == Status::Running).then_some(cell)
        })
        .collect()
}

#[test]
fn sigkill_inside_learned_cells_then_resume_equals_an_uninterrupted_run() {
    let dir = temp_dir("learned-kill");
    let pipeline = learned_pipeline(&dir, "basic", 6, BASIC);
    let reference = dir.join("reference");
    run_pipeline_ok(&pipeline, &reference, &["--jobs", "2"]);
    let killed = dir.join("killed");
    let mut landed_in_a_cell = 0;
    for attempt in 0..12u64 {
        // Spread over the run: cells start every few hundred milliseconds.
        let delay = Duration::from_millis(300 + (attempt * 733) % 2500);
        let finished = run_then_sigkill(&pipeline, &killed, delay);
        if !finished && !running_cells(&killed).is_empty() {
            landed_in_a_cell += 1;
        }
        for rel in parquet_files(&killed) {
            read_batches(&killed.join(rel));
        }
        if landed_in_a_cell >= 3 {
            break;
        }
    }
    eprintln!("{landed_in_a_cell} kills landed inside a running learned cell");
    assert!(
        landed_in_a_cell > 0,
        "no kill landed inside a running learned cell; the test proves nothing"
    );
    let out = run_pipeline_ok(&pipeline, &killed, &["--jobs", "2"]);
    assert!(out.contains("16 cells"), "{out}");
    assert_same_rows(&reference, &killed, 16);
    assert!(running_cells(&killed).is_empty());
    let leftovers: Vec<_> = all_files(&killed)
        .into_iter()
        .filter(|f| f.to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// The transfer grid's sources as basic cells, with the same budgets and settings.
const SOURCES: &str = "experiment = \"basic\"\n[grid]\nsections = [\"up-8\"]\n\
    algos = [\"sac\", \"ddpg\"]\nvariants = [\"ssa\"]\nseeds = [1]";

fn transfer_rows(results: &Path) -> Vec<(PathBuf, Vec<arrow_array::RecordBatch>)> {
    deterministic_rows(results)
        .into_iter()
        .filter(|(f, _)| f.starts_with("experiment=transfer"))
        .collect()
}

#[test]
fn a_transfer_deploys_the_saved_source_model_and_refuses_a_broken_one() {
    let dir = temp_dir("saved-models");
    let transfer = learned_pipeline(&dir, "transfer", 3, TRANSFER);
    let sources = learned_pipeline(&dir, "sources", 3, SOURCES);

    // Alone, the transfer trains its sources and keeps them under _models/.
    let alone = dir.join("alone");
    run_pipeline_ok(&transfer, &alone, &["--jobs", "2"]);
    let kept: Vec<_> = all_files(&alone.join("_models"));
    assert_eq!(kept.len(), 2, "one model per algorithm: {kept:?}");

    // After the basic cells, it deploys their models: nothing is trained again, same rows.
    let after_basic = dir.join("after-basic");
    run_pipeline_ok(&sources, &after_basic, &["--jobs", "2"]);
    for algo in ["sac", "ddpg"] {
        let model = after_basic.join(format!(
            "experiment=basic/algo={algo}/variant=ssa/section=up-8/seed=1/model.safetensors"
        ));
        assert!(model.is_file(), "{}", model.display());
    }
    run_pipeline_ok(&transfer, &after_basic, &["--jobs", "2"]);
    assert!(!after_basic.join("_models").exists());
    assert_eq!(transfer_rows(&alone), transfer_rows(&after_basic));

    // A rerun restores the kept models: still the same rows.
    run_pipeline_ok(&transfer, &alone, &["--jobs", "2", "--force"]);
    assert_eq!(transfer_rows(&alone), transfer_rows(&after_basic));

    // A truncated model fails the cells that need it, naming the file, and is never used.
    let broken = after_basic.join("experiment=basic/algo=sac/variant=ssa/section=up-8/seed=1");
    let bytes = fs::read(broken.join("model.safetensors")).unwrap();
    fs::write(broken.join("model.safetensors"), &bytes[..bytes.len() / 3]).unwrap();
    let out = run_pipeline(&transfer, &after_basic, &["--jobs", "2", "--force"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("model.safetensors") && err.contains("algo=sac"),
        "{err}"
    );
    // The DDPG cells' source is intact: they finish.
    assert!(
        !err.lines()
            .any(|l| l.starts_with("failed:") && l.contains("algo=ddpg")),
        "{err}"
    );
    // Restored, only the failed cells rerun.
    fs::write(broken.join("model.safetensors"), &bytes).unwrap();
    let summary = run_pipeline_ok(&transfer, &after_basic, &["--jobs", "2", "--rerun-failed"]);
    assert!(summary.contains("2 ran, 2 already done"), "{summary}");
    assert_eq!(transfer_rows(&alone), transfer_rows(&after_basic));
}
