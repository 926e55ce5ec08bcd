//! The committed results (`results/reference/<run>/`, published slim copies) and the committed
//! report (`figures/reference/<run>/`) cannot drift apart: every table is rebuilt here from the
//! committed Parquet files alone (no training reruns) and must equal the committed one, file for
//! file. After a change that alters a table (a new column, a formatting change), regenerate them
//! with `ssa-drl report results/reference/<run> --tables figures/reference/<run>/tables
//! --figures figures/reference/<run>` and commit the result.

mod pipeline_support;

use std::fs;
use std::path::{Path, PathBuf};

use pipeline_support::*;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The committed runs: folders of `results/reference/` that hold cells.
fn committed_runs() -> Vec<PathBuf> {
    let dir = Path::new(ROOT).join("results/reference");
    let Ok(entries) = fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut runs: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir() && all_files(p).iter().any(|f| f.ends_with("_SUCCESS")))
        .collect();
    runs.sort();
    runs
}

#[test]
fn committed_tables_are_rebuilt_from_the_committed_results() {
    let runs = committed_runs();
    assert!(
        !runs.is_empty(),
        "no committed run under results/reference/"
    );
    let tmp = temp_dir("reference");
    for run in runs {
        let name = run.file_name().unwrap().to_string_lossy().into_owned();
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
