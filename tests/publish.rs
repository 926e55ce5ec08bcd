//! `ssa-drl publish`: the slim copy of a results tree that gets committed rebuilds the same
//! report tables as the full tree, holds no training rows of the steps and interventions tables,
//! keeps saved models only of the chosen cells, is incremental, and never mixes results models.

mod pipeline_support;

use std::fs;
use std::path::Path;

use arrow_array::types::Int32Type;
use arrow_array::{Array, DictionaryArray, StringArray};
use pipeline_support::*;

/// The `phase` of every row of a table.
fn phases(path: &Path) -> Vec<String> {
    read_batches(path)
        .iter()
        .flat_map(|b| {
            let c = b.column_by_name("phase").expect("a phase column");
            let dict = c
                .as_any()
                .downcast_ref::<DictionaryArray<Int32Type>>()
                .expect("dictionary strings");
            let values = dict
                .values()
                .as_any()
                .downcast_ref::<StringArray>()
                .unwrap();
            (0..dict.len())
                .map(|i| values.value(dict.keys().value(i) as usize).to_string())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn report(results: &Path, out: &Path) {
    let (tables, figures) = (out.join("tables"), out.join("figures"));
    run_ok(&[
        "report",
        results.to_str().unwrap(),
        "--tables",
        tables.to_str().unwrap(),
        "--figures",
        figures.to_str().unwrap(),
    ]);
}

#[test]
fn a_published_tree_is_slim_and_rebuilds_the_same_report() {
    let dir = temp_dir("publish");
    let pipeline = dir.join("p.toml");
    fs::write(
        &pipeline,
        format!(
            "name = \"p\"\nline = \"{LINE}\"\nexperiment = \"basic\"\n[grid]\n\
             sections = [\"up-1\", \"down-2\"]\nalgos = [\"sac\", \"flat-out\"]\n\
             variants = [\"shield\", \"ssa\"]\nseeds = [1]\n[budget]\nepisodes = 3\n\
             execution_episodes = 2\n[env]\ndx_m = 100.0\n"
        ),
    )
    .unwrap();
    let (full, slim) = (dir.join("full"), dir.join("slim"));
    run_pipeline_ok(&pipeline, &full, &["--jobs", "2"]);
    let out = stdout(&run_ok(&[
        "publish",
        full.to_str().unwrap(),
        "--to",
        slim.to_str().unwrap(),
        "--models",
        "up-1",
    ]));
    assert!(out.contains("published 6 cells"), "{out}");
    assert!(out.contains("1 saved models"), "{out}");

    let cells: Vec<_> = all_files(&full)
        .into_iter()
        .filter(|p| p.ends_with("_SUCCESS"))
        .map(|p| p.parent().unwrap().to_path_buf())
        .collect();
    assert_eq!(cells.len(), 6);
    for cell in &cells {
        for name in [
            "episodes.parquet",
            "timings.parquet",
            "_cell.toml",
            "_SUCCESS",
        ] {
            assert_eq!(
                fs::read(full.join(cell).join(name)).unwrap(),
                fs::read(slim.join(cell).join(name)).unwrap(),
                "{} {name}",
                cell.display()
            );
        }
        for name in ["steps.parquet", "interventions.parquet"] {
            let (before, after) = (
                phases(&full.join(cell).join(name)),
                phases(&slim.join(cell).join(name)),
            );
            let kept: Vec<String> = before.into_iter().filter(|p| p != "training").collect();
            assert_eq!(after, kept, "{} {name}", cell.display());
            let meta = metadata(&slim.join(cell).join(name));
            assert_eq!(meta["ssa_drl.published"], "training rows dropped");
            assert!(
                meta.contains_key("ssa_drl.results_model_version"),
                "{meta:?}"
            );
        }
        let model = slim.join(cell).join("model.safetensors");
        let name = cell.to_string_lossy();
        let ssa_up_1 = name.contains("section=up-1") && name.contains("variant=ssa");
        assert_eq!(model.is_file(), ssa_up_1, "{}", cell.display());
    }

    // Every table of the report is the same from either tree.
    report(&full, &dir.join("report-full"));
    report(&slim, &dir.join("report-slim"));
    let tables = |d: &Path| all_files(&d.join("tables"));
    let names = tables(&dir.join("report-full"));
    assert!(names.len() > 10, "{names:?}");
    assert_eq!(names, tables(&dir.join("report-slim")));
    for name in names {
        assert_eq!(
            fs::read_to_string(dir.join("report-full/tables").join(&name)).unwrap(),
            fs::read_to_string(dir.join("report-slim/tables").join(&name)).unwrap(),
            "{}",
            name.display()
        );
    }

    // Again: nothing to write.
    let again = stdout(&run_ok(&[
        "publish",
        full.to_str().unwrap(),
        "--to",
        slim.to_str().unwrap(),
    ]));
    assert!(
        again.contains("published 0 cells") && again.contains("6 unchanged"),
        "{again}"
    );

    // A destination that holds another results model's cell is refused, naming that cell.
    let state = slim.join(&cells[0]).join("_cell.toml");
    let text = fs::read_to_string(&state).unwrap();
    let older = text
        .lines()
        .map(|l| {
            if l.starts_with("results_model") {
                "results_model = 0".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(older, text, "the state file has a results_model line");
    fs::write(&state, older).unwrap();
    let refused = ssa_drl()
        .args([
            "publish",
            full.to_str().unwrap(),
            "--to",
            slim.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains(&state.display().to_string()) && err.contains("results model 0"),
        "{err}"
    );
}
