//! The committed results (`results/reference/<run>/`, published slim copies) and the committed
//! report (`figures/reference/<run>/`) cannot drift apart: every table is rebuilt here from the
//! committed Parquet files alone (no training reruns) and must equal the committed one, file for
//! file. After a change that alters a table (a new column, a formatting change), regenerate them
//! with `ssa-drl report results/reference/<run> --tables figures/reference/<run>/tables
//! --figures figures/reference/<run>` and commit the result.
//!
//! By default only the paper campaign (`results/reference/paper/`) is rebuilt;
//! `SSA_DRL_REFERENCE_RUNS=others` rebuilds the other committed runs (`.ci/run` runs it after the
//! plain `cargo test`), `all` every run.

use crate::pipeline_support;

use std::fs;
use std::path::{Path, PathBuf};

use pipeline_support::*;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The committed runs: folders under `results/reference/` whose children are `experiment=`
/// partitions (a run may sit one level down, e.g. `beyond/screen`), with at least one cell.
fn committed_runs() -> Vec<PathBuf> {
    let mut runs = Vec::new();
    collect_runs(&Path::new(ROOT).join("results/reference"), &mut runs);
    runs.sort();
    runs
}

fn collect_runs(dir: &Path, runs: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let children: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    let is_partition = |p: &PathBuf| {
        p.file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("experiment="))
    };
    if children.iter().any(is_partition) {
        if all_files(dir).iter().any(|f| f.ends_with("_SUCCESS")) {
            runs.push(dir.to_path_buf());
        }
        return;
    }
    for child in children {
        collect_runs(&child, runs);
    }
}

/// The environment variable that picks the runs: unset, the paper campaign; `others`, every
/// other committed run (`.ci/run` sets it after a plain `cargo test`); `all`, every run.
const RUNS: &str = "SSA_DRL_REFERENCE_RUNS";

fn runs_to_rebuild() -> Vec<PathBuf> {
    let paper = Path::new(ROOT).join("results/reference/paper");
    let runs = committed_runs();
    let wanted = std::env::var(RUNS).unwrap_or_default();
    let keep = |r: &PathBuf| match wanted.as_str() {
        "all" => true,
        "others" => *r != paper,
        "" => *r == paper,
        other => panic!("{RUNS}={other}: expected all, others or nothing"),
    };
    let chosen: Vec<PathBuf> = runs.iter().filter(|r| keep(r)).cloned().collect();
    eprintln!(
        "rebuilding {} of {} committed runs ({RUNS}={wanted:?})",
        chosen.len(),
        runs.len()
    );
    chosen
}

#[test]
fn committed_tables_are_rebuilt_from_the_committed_results() {
    let runs = runs_to_rebuild();
    assert!(
        !runs.is_empty(),
        "no committed run under results/reference/"
    );
    let tmp = temp_dir("reference");
    for run in runs {
        let name = run
            .strip_prefix(Path::new(ROOT).join("results/reference"))
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let committed = Path::new(ROOT)
            .join("figures/reference")
            .join(&name)
            .join("tables");
        let (tables, figures) = (
            tmp.join(&name).join("tables"),
            tmp.join(&name).join("figures"),
        );
        run_ok(&[
            "report",
            run.to_str().unwrap(),
            "--tables",
            tables.to_str().unwrap(),
            "--figures",
            figures.to_str().unwrap(),
        ]);
        let files = all_files(&committed);
        assert!(
            !files.is_empty(),
            "{}: no committed tables",
            committed.display()
        );
        assert_eq!(
            files,
            all_files(&tables),
            "{name}: the tables differ in their files"
        );
        for file in files {
            assert!(
                fs::read(committed.join(&file)).unwrap() == fs::read(tables.join(&file)).unwrap(),
                "{name}: {} differs from the report rebuilt from results/reference/{name}",
                file.display()
            );
        }
    }
}
