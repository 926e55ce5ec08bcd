//! `ssa-drl publish`: the slim copy of a results tree that gets committed rebuilds the same
//! report tables as the full tree, holds the same values but for the training rows of the steps
//! and interventions tables and the episodes' learning diagnostics, in a smaller layout, keeps
//! saved models only of the chosen cells, is incremental (publishing again a cell of an older
//! published format), and never mixes results models.

use crate::pipeline_support;

use std::fs;
use std::path::Path;

use arrow_array::Array;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use pipeline_support::*;
use ssa_drl::pipeline::publish::{LEARNING_DIAGNOSTICS, PUBLISHED_FORMAT};
use ssa_drl::results::strings;

/// A table's columns by name, each as printable values (strings plain or dictionary-encoded
/// alike, which the published layout does not keep apart; floats by their bits).
fn table(path: &Path) -> Vec<(String, Vec<String>)> {
    let batches = read_batches(path);
    // A table may have no rows (e.g. a controller's interventions): its schema from the file.
    let file = fs::File::open(path).unwrap();
    let schema = ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .schema()
        .clone();
    let concat = arrow_select::concat::concat_batches(&schema, &batches).unwrap();
    schema
        .fields()
        .iter()
        .zip(concat.columns())
        .map(|(field, column)| (field.name().clone(), values(column.as_ref())))
        .collect()
}

fn values(column: &dyn Array) -> Vec<String> {
    use arrow_array::cast::AsArray;
    use arrow_array::types::{Float64Type, Int64Type, UInt32Type, UInt64Type};
    use arrow_schema::DataType;
    if let Some(s) = strings(column) {
        return s;
    }
    match column.data_type() {
        DataType::Float64 => column
            .as_primitive::<Float64Type>()
            .values()
            .iter()
            .map(|v| v.to_bits().to_string())
            .collect(),
        DataType::UInt32 => integers::<UInt32Type>(column),
        DataType::UInt64 => integers::<UInt64Type>(column),
        DataType::Int64 => integers::<Int64Type>(column),
        DataType::Boolean => column
            .as_boolean()
            .iter()
            .map(|v| format!("{v:?}"))
            .collect(),
        other => panic!("a column of type {other}"),
    }
}

fn integers<T: arrow_array::ArrowPrimitiveType>(column: &dyn Array) -> Vec<String>
where
    T::Native: std::fmt::Display,
{
    use arrow_array::cast::AsArray;
    let values = column.as_primitive::<T>().values();
    values.iter().map(|v| v.to_string()).collect()
}

/// `full`'s table as its published copy should hold it: training rows out where `rows` says so,
/// learning diagnostics out of the episodes.
fn expected(full: Vec<(String, Vec<String>)>, name: &str) -> Vec<(String, Vec<String>)> {
    let training_out = matches!(name, "steps.parquet" | "interventions.parquet");
    let phase = &full.iter().find(|(c, _)| c == "phase").unwrap().1.clone();
    full.into_iter()
        .filter(|(c, _)| name != "episodes.parquet" || !LEARNING_DIAGNOSTICS.contains(&c.as_str()))
        .map(|(c, v)| {
            let kept = v
                .into_iter()
                .zip(phase)
                .filter(|(_, p)| !training_out || *p != "training")
                .map(|(v, _)| v)
                .collect();
            (c, kept)
        })
        .collect()
}

const TABLES: [&str; 4] = [
    "episodes.parquet",
    "timings.parquet",
    "steps.parquet",
    "interventions.parquet",
];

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
    let mut episodes_with_diagnostics = 0;
    for cell in &cells {
        for name in ["_cell.toml", "_SUCCESS"] {
            assert_eq!(
                fs::read(full.join(cell).join(name)).unwrap(),
                fs::read(slim.join(cell).join(name)).unwrap(),
                "{} {name}",
                cell.display()
            );
        }
        for name in TABLES {
            let (from, to) = (full.join(cell).join(name), slim.join(cell).join(name));
            let before = table(&from);
            if name == "episodes.parquet" && before.iter().any(|(c, _)| c == "critic_loss") {
                episodes_with_diagnostics += 1;
            }
            assert_eq!(
                table(&to),
                expected(before, name),
                "{} {name}",
                cell.display()
            );
            let meta = metadata(&to);
            assert_eq!(
                meta["ssa_drl.published_format"], PUBLISHED_FORMAT,
                "{meta:?}"
            );
            assert!(meta.contains_key("ssa_drl.published"), "{meta:?}");
            assert!(!meta.contains_key("ARROW:schema"), "{meta:?}");
            assert_eq!(
                meta["ssa_drl.results_model_version"],
                metadata(&from)["ssa_drl.results_model_version"]
            );
        }
        // The timings keep every row and column: the published layout alone makes it smaller.
        let bytes = |tree: &Path| {
            fs::metadata(tree.join(cell).join("timings.parquet"))
                .unwrap()
                .len()
        };
        assert!(bytes(&slim) < bytes(&full), "{} timings", cell.display());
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
    let publish_again = [
        "publish",
        full.to_str().unwrap(),
        "--to",
        slim.to_str().unwrap(),
    ];
    let again = stdout(&run_ok(&publish_again));
    assert!(
        again.contains("published 0 cells") && again.contains("6 unchanged"),
        "{again}"
    );
    assert!(
        episodes_with_diagnostics > 0,
        "the learned cells write diagnostics"
    );

    // A cell published in an older format (here: a table as the run wrote it) is published again.
    let older = slim.join(&cells[0]).join("episodes.parquet");
    fs::copy(full.join(&cells[0]).join("episodes.parquet"), &older).unwrap();
    let again = stdout(&run_ok(&publish_again));
    assert!(
        again.contains("published 1 cells") && again.contains("5 unchanged"),
        "{again}"
    );
    assert_eq!(
        metadata(&older)["ssa_drl.published_format"],
        PUBLISHED_FORMAT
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
    let refused = ssa_drl().args(publish_again).output().unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains(&state.display().to_string()) && err.contains("results model 0"),
        "{err}"
    );
}
