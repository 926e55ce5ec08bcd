//! The results tree read by real clients: pyarrow (dataset with hive partitioning, file
//! metadata) and DuckDB (`read_parquet(..., hive_partitioning = true)`). Needs Python with
//! `pyarrow` and `duckdb` (`.ci/run` installs them from the Python package registry); without
//! them the test fails when `CI=true` and is skipped with a note otherwise.

use crate::pipeline_support;

use pipeline_support::*;

const CHECK: &str = r#"
import sys, json
import pyarrow.dataset as ds, pyarrow.parquet as pq, duckdb
root, expected = sys.argv[1], json.loads(sys.argv[2])
for table, rows in expected["rows"].items():
    d = ds.dataset(root, format="parquet", partitioning="hive",
                   exclude_invalid_files=True)
    files = [f for f in d.files if f.endswith("/" + table + ".parquet")]
    t = ds.dataset(files, format="parquet", partitioning="hive",
                   partition_base_dir=root).to_table()
    assert t.num_rows == rows, (table, t.num_rows, rows)
    for col in ("experiment", "algo", "variant", "section", "seed"):
        assert col in t.column_names, (table, col, t.column_names)
    n = duckdb.sql(f"select count(*) from read_parquet('{root}/**/{table}.parquet', "
                   "hive_partitioning = true)").fetchall()[0][0]
    assert n == rows, ("duckdb", table, n, rows)
per_algo = duckdb.sql(f"select algo, count(*) from read_parquet('{root}/**/episodes.parquet', "
                      "hive_partitioning = true) group by algo order by algo").fetchall()
assert per_algo == [tuple(x) for x in expected["per_algo"]], per_algo
energy = duckdb.sql(f"select count(*) from read_parquet('{root}/**/episodes.parquet', "
                    "hive_partitioning = true) where energy_traction_kwh > 0 and section = 'up-3'").fetchall()[0][0]
assert energy == expected["up3_episodes"], energy
for f in files:
    meta = {k.decode(): v.decode() for k, v in pq.read_metadata(f).metadata.items()}
    assert meta["ssa_drl.table"] == "timings", meta
    assert meta["ssa_drl.version"] == expected["version"], meta
    assert len(meta["ssa_drl.cell_key"]) == 64, meta
    assert 'section = "' in meta["ssa_drl.cell_config"], meta
    for key in ("git_commit", "git_dirty", "seed", "started_at", "finished_at", "host", "schema_version"):
        assert meta["ssa_drl." + key], key
print("clients ok", len(files), "cells")
"#;

#[test]
fn pyarrow_and_duckdb_read_the_results_tree() {
    if !python_can_check("pyarrow, duckdb", "the pyarrow/DuckDB check") {
        return;
    }
    let dir = temp_dir("clients");
    let pipeline = write_pipeline(
        &dir,
        &["up-1", "up-3"],
        &["flat-out", "constant:0.4"],
        &[1, 2],
        3,
        "",
    );
    let results = dir.join("r");
    run_pipeline_ok(&pipeline, &results, &[]);
    let steps: usize = parquet_files(&results)
        .iter()
        .filter(|p| p.ends_with("steps.parquet"))
        .map(|p| {
            read_batches(&results.join(p))
                .iter()
                .map(|b| b.num_rows())
                .sum::<usize>()
        })
        .sum();
    assert!(steps > 0);
    let cells = 2 * 2 * 2;
    let expected = format!(
        r#"{{"rows": {{"episodes": {}, "steps": {steps}, "interventions": 0, "timings": {cells}}},
            "per_algo": [["constant:0.4", 12], ["flat-out", 12]], "up3_episodes": 12,
            "version": "{}"}}"#,
        cells * 3,
        env!("CARGO_PKG_VERSION")
    );
    let out = python_ok(&["-c", CHECK, results.to_str().unwrap(), &expected]);
    assert!(out.contains("clients ok 8 cells"));
}

/// Swept hyperparameters are hive partitions after `seed=`: pyarrow and DuckDB read them back as
/// columns (as strings or numbers, whichever they infer; compared as numbers here).
const SWEEP_CHECK: &str = r#"
import sys, pyarrow.dataset as ds, duckdb
root = sys.argv[1]
d = ds.dataset(root, format="parquet", partitioning="hive", exclude_invalid_files=True)
files = [f for f in d.files if f.endswith("/episodes.parquet")]
t = ds.dataset(files, format="parquet", partitioning="hive", partition_base_dir=root).to_table()
pairs = sorted(zip(t.column("env_coast_band").to_pylist(), t.column("sac_actor_lr").to_pylist()))
got = sorted(set((float(a), float(b)) for a, b in pairs))
assert got == [(0.0, 1e-05), (0.05, 1e-05)], got
rows = duckdb.sql(f"select cast(env_coast_band as double), cast(sac_actor_lr as double), count(*) "
                  f"from read_parquet('{root}/**/episodes.parquet', hive_partitioning = true) "
                  "group by all order by all").fetchall()
assert rows == [(0.0, 1e-05, 4), (0.05, 1e-05, 4)], rows
print("sweep partitions ok")
"#;

#[test]
fn pyarrow_and_duckdb_read_swept_keys_as_hive_partitions() {
    if !python_can_check("pyarrow, duckdb", "the pyarrow/DuckDB sweep check") {
        return;
    }
    let dir = temp_dir("clients-sweep");
    // A fixed policy reads the env sweep (two cells per section) but not the SAC one (its
    // partition holds the default learning rate).
    let sweep = "[grid.sweep]\n\"env.coast_band\" = [0.0, 0.05]\n\"sac.actor_lr\" = [1e-5, 3e-5]\n";
    let pipeline = write_pipeline(&dir, &["up-1", "up-3"], &["flat-out"], &[1], 2, sweep);
    let results = dir.join("r");
    let summary = run_pipeline_ok(&pipeline, &results, &[]);
    assert!(summary.contains("4 cells"), "{summary}");
    let out = python_ok(&["-c", SWEEP_CHECK, results.to_str().unwrap()]);
    assert!(out.contains("sweep partitions ok"));
}
