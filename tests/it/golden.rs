//! Golden results: a short run of every algorithm and variant (SAC and DDPG x drl / shield / ssa,
//! a fixed policy, the optimum; a few episodes, small networks, dx 100 m), pinned per cell and
//! table by a SHA-256 of its result columns (wall-clock columns excluded) in `tests/it/golden.txt`.
//!
//! A change that alters results fails here until it is declared: bump `RESULTS_MODEL_VERSION`
//! (`src/pipeline/cell.rs`), so stale cached cells rerun, then rewrite the golden file with
//!
//! ```text
//! SSA_DRL_BLESS=1 cargo test --test it golden::
//! ```
//!
//! Blessing refuses to record changed hashes under an unchanged version.
//!
//! Instruction sets: the AVX-512 and AVX2 + FMA kernels sum every product as one FMA chain in `k`
//! order and give the same bits (`crates/ssa-drl-nn/src/kernels/`), so one set of hashes, `[fma]`, covers both;
//! the portable path (`matrixmultiply`, separate multiply and add) rounds differently and has its
//! own section, `[portable]`, blessed on such a machine. Hashes are exact: no tolerance. The
//! `[fma]` hashes, blessed on an AMD EPYC (AVX2 + FMA), pass unchanged on an Intel Xeon whose
//! products ran on the AVX-512 kernel (2026-12-18).

use crate::pipeline_support;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, UInt32Type, UInt64Type};
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use pipeline_support::*;
use sha2::{Digest, Sha256};
use ssa_drl::pipeline::cell::RESULTS_MODEL_VERSION;

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/it/golden.txt");
const BLESS: &str = "SSA_DRL_BLESS=1 cargo test --test it golden::";

/// The pinned run: every algorithm kind and variant on one section, tiny budgets.
const PIPELINE: &str = "experiment = \"basic\"\n\
    [grid]\nsections = [\"up-1\"]\nalgos = [\"sac\", \"ddpg\", \"optimal\", \"switching:800\"]\n\
    variants = [\"drl\", \"shield\", \"ssa\"]\nseeds = [1]\n\
    [budget]\nepisodes = 3\nexecution_episodes = 2\n\
    [env]\ndx_m = 100.0\n\
    [sac]\nhidden = [16, 16]\n[ddpg]\nhidden = [16, 16]\n\
    [training]\nbatch_size = 16\nwarmup_steps = 20\n\
    [ssa]\nactor_hidden = [16]\n";

/// Which summation order the networks use on this CPU (see the module comment).
fn kernel_class() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            || (std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"))
        {
            return "fma";
        }
    }
    "portable"
}

/// Feeds every value of one column (all batches, in order) to the hash, floats by bit pattern.
fn hash_column(h: &mut Sha256, batches: &[RecordBatch], i: usize) {
    for b in batches {
        let c = b.column(i);
        assert_eq!(c.null_count(), 0, "result columns have no nulls");
        match c.data_type() {
            DataType::Float64 => {
                for v in c.as_primitive::<Float64Type>().values() {
                    h.update(v.to_bits().to_le_bytes());
                }
            }
            DataType::UInt32 => {
                for v in c.as_primitive::<UInt32Type>().values() {
                    h.update(v.to_le_bytes());
                }
            }
            DataType::UInt64 => {
                for v in c.as_primitive::<UInt64Type>().values() {
                    h.update(v.to_le_bytes());
                }
            }
            DataType::Boolean => {
                for v in c.as_boolean().values() {
                    h.update([u8::from(v)]);
                }
            }
            DataType::Utf8 => {
                for v in c.as_string::<i32>().iter().flatten() {
                    h.update(v.as_bytes());
                    h.update([0]);
                }
            }
            DataType::Dictionary(_, _) => {
                let dict = c.as_dictionary::<Int32Type>();
                let values = dict.values().as_string::<i32>();
                for &k in dict.keys().values() {
                    h.update(values.value(k as usize).as_bytes());
                    h.update([0]);
                }
            }
            other => panic!("golden hash: add the column type {other} to hash_column"),
        }
    }
}

/// SHA-256 of a table's columns (names, types and values), wall-clock columns already removed.
fn table_hash(batches: &[RecordBatch]) -> String {
    let mut h = Sha256::new();
    if let Some(first) = batches.first() {
        for (i, field) in first.schema().fields().iter().enumerate() {
            h.update(format!("{}:{}\0", field.name(), field.data_type()).as_bytes());
            hash_column(&mut h, batches, i);
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// `<cell folder> <table>` -> hash, for every table of the run under `results`.
fn hashes(results: &Path) -> BTreeMap<String, String> {
    deterministic_rows(results)
        .into_iter()
        // The cells' own tables, not the report's summaries of them.
        .filter(|(rel, _)| rel.starts_with("experiment=basic"))
        .map(|(rel, batches)| {
            let table = rel.file_stem().unwrap().to_string_lossy().into_owned();
            let cell = rel.parent().unwrap_or(Path::new("")).display().to_string();
            (format!("{cell} {table}"), table_hash(&batches))
        })
        .collect()
}

/// The golden file: the results model version it was blessed under, and per kernel class the
/// hashes.
#[derive(Debug, Default, PartialEq)]
struct Golden {
    version: u32,
    classes: BTreeMap<String, BTreeMap<String, String>>,
}

impl Golden {
    fn read(path: &Path) -> Golden {
        let Ok(text) = std::fs::read_to_string(path) else {
            return Golden::default();
        };
        let mut golden = Golden::default();
        let mut class = None;
        for line in text.lines().map(str::trim) {
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if let Some(v) = line.strip_prefix("results_model_version = ") {
                golden.version = v.parse().expect("golden.txt: a version number");
            } else if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                class = Some(name.to_string());
            } else {
                let (entry, hash) = line
                    .rsplit_once(' ')
                    .expect("golden.txt: `cell table hash`");
                let class = class.clone().expect("golden.txt: a [class] first");
                let table = golden.classes.entry(class).or_default();
                table.insert(entry.to_string(), hash.to_string());
            }
        }
        golden
    }

    fn write(&self, path: &Path) {
        let mut text = format!(
            "# Golden result hashes of tests/it/golden.rs (one per cell and table, wall-clock columns\n\
             # excluded). Written by `{BLESS}`; never edit by hand.\n\
             results_model_version = {}\n",
            self.version
        );
        for (class, entries) in &self.classes {
            writeln!(text, "\n[{class}]").unwrap();
            for (entry, hash) in entries {
                writeln!(text, "{entry} {hash}").unwrap();
            }
        }
        std::fs::write(path, text).unwrap();
    }
}

/// The lines that differ between the recorded and the current hashes, by cell and table.
fn differences(recorded: &BTreeMap<String, String>, now: &BTreeMap<String, String>) -> Vec<String> {
    let mut out = Vec::new();
    for (entry, hash) in now {
        match recorded.get(entry) {
            Some(h) if h == hash => {}
            Some(_) => out.push(format!("changed: {entry}")),
            None => out.push(format!("new:     {entry}")),
        }
    }
    for entry in recorded.keys().filter(|e| !now.contains_key(*e)) {
        out.push(format!("gone:    {entry}"));
    }
    out
}

fn run_pinned() -> BTreeMap<String, String> {
    let dir = temp_dir("golden");
    let pipeline = dir.join("golden.toml");
    let text = format!("name = \"golden\"\nline = \"{LINE}\"\n{PIPELINE}");
    std::fs::write(&pipeline, text).unwrap();
    let results = dir.join("r");
    run_pipeline_ok(&pipeline, &results, &[]);
    let now = hashes(&results);
    let _ = std::fs::remove_dir_all(&dir);
    now
}

#[test]
fn results_match_the_golden_hashes() {
    let class = kernel_class();
    let now = run_pinned();
    // Every algorithm and variant produced its cell.
    for cell in [
        "algo=sac/variant=drl",
        "algo=sac/variant=shield",
        "algo=sac/variant=ssa",
        "algo=ddpg/variant=drl",
        "algo=ddpg/variant=shield",
        "algo=ddpg/variant=ssa",
        "algo=optimal/variant=none",
        "algo=switching:800/variant=none",
    ] {
        assert!(
            now.keys()
                .any(|k| k.contains(cell) && k.ends_with(" episodes")),
            "{cell}: {now:#?}"
        );
    }
    let path = PathBuf::from(GOLDEN);
    let mut golden = Golden::read(&path);
    let recorded = golden.classes.get(class).cloned().unwrap_or_default();
    let diff = differences(&recorded, &now);
    if std::env::var_os("SSA_DRL_BLESS").is_some() {
        assert!(
            diff.is_empty() || golden.version != RESULTS_MODEL_VERSION || recorded.is_empty(),
            "results changed under the same RESULTS_MODEL_VERSION ({RESULTS_MODEL_VERSION}): \
             bump it in src/pipeline/cell.rs first, so cached cells of the old model rerun.\n{}",
            diff.join("\n")
        );
        if golden.version != RESULTS_MODEL_VERSION {
            // Other kernel classes' hashes are of the old model: drop them (bless them there).
            golden.classes.clear();
            golden.version = RESULTS_MODEL_VERSION;
        }
        golden.classes.insert(class.to_string(), now);
        golden.write(&path);
        return;
    }
    assert!(
        golden.version == RESULTS_MODEL_VERSION,
        "RESULTS_MODEL_VERSION is {RESULTS_MODEL_VERSION} but tests/it/golden.txt was blessed under \
         {}: rewrite it with `{BLESS}`",
        golden.version
    );
    assert!(
        !recorded.is_empty(),
        "tests/it/golden.txt has no hashes for the `{class}` kernel path of this CPU: record them \
         with `{BLESS}` on this machine"
    );
    assert!(
        diff.is_empty(),
        "results changed ({class} kernel path):\n{}\n\
         If the change is intended, bump RESULTS_MODEL_VERSION in src/pipeline/cell.rs (cached \
         cells of the old model then rerun) and rewrite the golden hashes with `{BLESS}`.",
        diff.join("\n")
    );
}

#[test]
fn the_hash_sees_every_value_bit_and_column_name() {
    use arrow_array::{Float64Array, RecordBatch};
    use arrow_schema::{Field, Schema};
    use std::sync::Arc;
    let batch = |name: &str, x: f64| {
        let schema = Schema::new(vec![Field::new(name, DataType::Float64, false)]);
        let column = Arc::new(Float64Array::from(vec![1.0, x]));
        RecordBatch::try_new(Arc::new(schema), vec![column]).unwrap()
    };
    let base = table_hash(&[batch("a", 0.5)]);
    assert_eq!(base, table_hash(&[batch("a", 0.5)]));
    assert_ne!(
        base,
        table_hash(&[batch("a", f64::from_bits(0.5f64.to_bits() + 1))])
    );
    assert_ne!(base, table_hash(&[batch("b", 0.5)]));
    // Batch boundaries do not matter, only the values in order.
    let one = table_hash(&[batch("a", 0.5), batch("a", 2.0)]);
    let schema = Schema::new(vec![Field::new("a", DataType::Float64, false)]);
    let joined = Arc::new(Float64Array::from(vec![1.0, 0.5, 1.0, 2.0]));
    let joined = RecordBatch::try_new(Arc::new(schema), vec![joined]).unwrap();
    assert_eq!(one, table_hash(&[joined]));
}

#[test]
fn differences_name_the_cell_and_table() {
    let map = |pairs: &[(&str, &str)]| -> BTreeMap<String, String> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    };
    let recorded = map(&[
        ("c1 episodes", "aa"),
        ("c1 steps", "bb"),
        ("c2 steps", "cc"),
    ]);
    let now = map(&[
        ("c1 episodes", "aa"),
        ("c1 steps", "bd"),
        ("c3 steps", "dd"),
    ]);
    assert_eq!(
        differences(&recorded, &now),
        [
            "changed: c1 steps",
            "new:     c3 steps",
            "gone:    c2 steps"
        ]
    );
}
