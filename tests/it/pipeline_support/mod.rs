//! Shared helpers of the pipeline tests: the binary, temporary folders, small pipelines and
//! reading the results tree back.
#![allow(dead_code)]

pub mod limit;

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use arrow_array::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::reader::{FileReader, SerializedFileReader};

pub const LINE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/pipelines/lines/chengdu-line17.toml"
);

pub fn ssa_drl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ssa-drl"))
}

pub fn run_ok(args: &[&str]) -> Output {
    let out = ssa_drl().args(args).output().expect("the binary runs");
    assert!(
        out.status.success(),
        "ssa-drl {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A fresh, empty folder for one test, removed with everything in it when the guard drops (a
/// learned pipeline's tree is hundreds of MB; a failing test's folder goes too, its assertion
/// message says what failed).
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl TempDir {
    /// The folder, kept after the guard drops (shared by the tests of a file).
    pub fn keep(self) -> PathBuf {
        let dir = self.0.clone();
        std::mem::forget(self);
        dir
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn temp_dir(name: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("ssa-drl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    TempDir(dir)
}

/// A basic pipeline over fixed policies, written into `dir`; `extra` is appended.
pub fn write_pipeline(
    dir: &Path,
    sections: &[&str],
    algos: &[&str],
    seeds: &[u64],
    execution_episodes: u32,
    extra: &str,
) -> PathBuf {
    let list = |xs: &[&str]| {
        xs.iter()
            .map(|x| format!("\"{x}\""))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let seeds: Vec<String> = seeds.iter().map(|s| s.to_string()).collect();
    let text = format!(
        "name = \"t\"\nexperiment = \"basic\"\nline = \"{LINE}\"\n[grid]\nsections = [{}]\n\
         algos = [{}]\nseeds = [{}]\n[budget]\nexecution_episodes = {execution_episodes}\n{extra}",
        list(sections),
        list(algos),
        seeds.join(", ")
    );
    let path = dir.join("t.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Every visible `*.parquet` under `dir`, relative paths sorted.
pub fn parquet_files(dir: &Path) -> Vec<PathBuf> {
    all_files(dir)
        .into_iter()
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            name.ends_with(".parquet") && !name.starts_with('.')
        })
        .collect()
}

/// Every file under `dir`, relative paths sorted.
pub fn all_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.push(path.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// Opens a Parquet file fully (footer and every row group): panics on a truncated file.
pub fn read_batches(path: &Path) -> Vec<RecordBatch> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .build()
        .unwrap();
    reader
        .map(|b| b.unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .collect()
}

/// The key-value metadata of a Parquet file.
pub fn metadata(path: &Path) -> BTreeMap<String, String> {
    let reader = SerializedFileReader::new(File::open(path).unwrap()).unwrap();
    reader
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|kv| {
            kv.iter()
                .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
                .collect()
        })
        .unwrap_or_default()
}

/// Columns that hold measured wall time, which no two runs share: the timings table's
/// wall-clock columns (its phase counts must agree between runs) and the steps table's per-step
/// times.
const WALL_TIME_COLUMNS: [&str; 12] = [
    "wall_time_s",
    "get_action_s",
    "transition_s",
    "steps_per_s",
    "policy_s",
    "shield_s",
    "tree_s",
    "env_step_s",
    "agent_update_s",
    "bc_update_s",
    "deployment_check_s",
    "bookkeeping_s",
];

/// Every table under `dir` with its rows, wall-time columns removed: what must be identical
/// between runs of the same pipeline.
pub fn deterministic_rows(dir: &Path) -> BTreeMap<PathBuf, Vec<RecordBatch>> {
    parquet_files(dir)
        .into_iter()
        .map(|rel| {
            let batches = read_batches(&dir.join(&rel))
                .into_iter()
                .map(|b| {
                    let keep: Vec<usize> = (0..b.num_columns())
                        .filter(|&i| {
                            !WALL_TIME_COLUMNS.contains(&b.schema().field(i).name().as_str())
                        })
                        .collect();
                    b.project(&keep).unwrap()
                })
                .collect();
            (rel, batches)
        })
        .collect()
}

/// `COMMAND PIPELINE --results RESULTS EXTRA...`
pub fn args<'a>(
    command: &'a str,
    pipeline: &'a Path,
    results: &'a Path,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut v = vec![
        command,
        pipeline.to_str().unwrap(),
        "--results",
        results.to_str().unwrap(),
    ];
    v.extend_from_slice(extra);
    v
}

/// `ssa-drl run PIPELINE --results RESULTS --quiet EXTRA...`, whatever its exit status.
pub fn run_pipeline(pipeline: &Path, results: &Path, extra: &[&str]) -> Output {
    let mut a = args("run", pipeline, results, &["--quiet"]);
    a.extend_from_slice(extra);
    ssa_drl().args(a).output().expect("the binary runs")
}

/// As [`run_pipeline`], asserting success; its stdout.
pub fn run_pipeline_ok(pipeline: &Path, results: &Path, extra: &[&str]) -> String {
    let mut a = args("run", pipeline, results, &["--quiet"]);
    a.extend_from_slice(extra);
    stdout(&run_ok(&a))
}

/// The cell lines of `ssa-drl plan`.
pub fn plan_lines(pipeline: &Path, results: &Path, extra: &[&str]) -> Vec<String> {
    stdout(&run_ok(&args("plan", pipeline, results, extra)))
        .lines()
        .filter(|l| l.starts_with("run ") || l.starts_with("skip "))
        .map(String::from)
        .collect()
}

#[track_caller]
pub fn assert_all_start_with(lines: &[String], prefix: &str) {
    assert!(!lines.is_empty());
    assert!(
        lines.iter().all(|l| l.starts_with(prefix)),
        "not all `{prefix}`: {lines:#?}"
    );
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Whether python3 can import `modules` (e.g. `"polars, duckdb"`) for a check of `what`. Under
/// `CI=true` a missing module fails the test (`.ci/run` installs them); elsewhere a note says
/// what is skipped.
pub fn python_can_check(modules: &str, what: &str) -> bool {
    let found = Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    let install = modules.replace(',', "");
    if !found {
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("CI=true but python3 cannot import {modules}: run `pip install {install}`");
        }
        eprintln!("note: skipping {what} (python3 lacks {modules}; `pip install {install}`)");
    }
    found
}

/// Starts `ssa-drl run PIPELINE --results RESULTS --jobs 2 --quiet`, SIGKILLs it after `delay`
/// and returns whether it had already finished by then.
pub fn run_then_sigkill(pipeline: &Path, results: &Path, delay: std::time::Duration) -> bool {
    let mut child = ssa_drl()
        .args(args("run", pipeline, results, &["--jobs", "2", "--quiet"]))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(delay);
    let finished = child.try_wait().unwrap().is_some();
    child.kill().ok(); // SIGKILL on Unix
    child.wait().unwrap();
    finished
}

/// `python3 ARGS`, asserting success (the failure shows stdout and stderr); its stdout.
pub fn python_ok(args: &[&str]) -> String {
    let out = Command::new("python3").args(args).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}
