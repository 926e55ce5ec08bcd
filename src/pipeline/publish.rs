//! Publishing a results tree: a slim copy of its finished cells that every table and figure of the
//! report can still be rebuilt from, small enough to commit (`results/reference/`).
//!
//! What a published cell holds: `episodes.parquet` without its learning-diagnostic columns
//! ([`LEARNING_DIAGNOSTICS`]: no table or figure reads them; the reward and learning curves read
//! the training rows, which stay); `timings.parquet` whole; `steps.parquet` and
//! `interventions.parquet` without their training rows (the report reads execution steps only,
//! and training interventions are most of a learned cell's bytes); its saved model only where
//! asked (the source cells that transfer and robustness deploy); `_cell.toml`, then `_SUCCESS`
//! last, so an interrupted publish leaves a cell that reads as unfinished, never a half one as
//! finished. Every table is written in the [`Layout::Published`] layout and keeps its `ssa_drl.*`
//! metadata, plus `ssa_drl.published` (what was left out) and `ssa_drl.published_format`.
//!
//! Publishing is incremental (a cell whose `_cell.toml` is already there byte for byte, in this
//! [`PUBLISHED_FORMAT`], is skipped; one of an older format is published again) and refuses to
//! mix results models: a destination that holds cells of another [`RESULTS_MODEL_VERSION`] than
//! the one being published is an error naming such a cell.

use std::fs;
use std::path::{Path, PathBuf};

use arrow_array::{Array, BooleanArray, RecordBatch};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::reader::{FileReader, SerializedFileReader};

use super::cell::{partition, CellState, Status, RESULTS_MODEL_VERSION, STATE_FILE, SUCCESS_FILE};
use super::error::PipelineError;
use super::saved_model::MODEL_FILE;
use crate::results::{strings, write_bytes_atomic, write_parquet_atomic_as, Layout};

/// The published layout's version, in every published table's `ssa_drl.published_format`: a
/// cell published in another format (or before formats were recorded) is published again, so a
/// change of what publishing keeps reaches every cell once. 2: [`Layout::Published`] and the
/// episodes' learning diagnostics left out (1: working layout, only training rows left out).
pub const PUBLISHED_FORMAT: &str = "2";

/// Episode columns that diagnose learning (losses, the critic's value of the start, the return it
/// estimates, the additional actor's and noise's extremes): in the full tree, not published.
pub const LEARNING_DIAGNOSTICS: [&str; 8] = [
    "critic_loss",
    "actor_loss",
    "value_loss",
    "q_start",
    "discounted_return",
    "actor_error_max",
    "imitation_error_max",
    "noise_floor_max",
];

/// What a table's published copy leaves out.
#[derive(Clone, Copy)]
enum LeftOut {
    Nothing,
    TrainingRows,
    Columns(&'static [&'static str]),
}

impl LeftOut {
    fn describe(self) -> String {
        match self {
            LeftOut::Nothing => "nothing left out".into(),
            LeftOut::TrainingRows => "training rows dropped".into(),
            LeftOut::Columns(columns) => format!("columns dropped: {}", columns.join(", ")),
        }
    }
}

/// The tables of a cell and what each published copy leaves out.
const TABLES: [(&str, LeftOut); 4] = [
    ("episodes.parquet", LeftOut::Columns(&LEARNING_DIAGNOSTICS)),
    ("timings.parquet", LeftOut::Nothing),
    ("steps.parquet", LeftOut::TrainingRows),
    ("interventions.parquet", LeftOut::TrainingRows),
];
/// Files of a results root that describe the whole tree.
const ROOT_FILES: [&str; 1] = ["_reproduce.toml"];

/// Which finished cells keep their saved model.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ModelSelection {
    /// Sections (`up-8`) whose basic-experiment SSA-DRL cells of seed
    /// [`ModelSelection::seed`] keep it: the variant the transfer and robustness experiments
    /// deploy (a SAC checkpoint is about 10 MB, so the other variants' are left out).
    pub sections: Vec<String>,
    pub seed: u64,
}

impl ModelSelection {
    fn keeps(&self, rel: &Path) -> bool {
        let is = |key: &str, value: &str| partition(rel, key).as_deref() == Some(value);
        is("experiment", "basic")
            && is("variant", "ssa")
            && is("seed", &self.seed.to_string())
            && self.sections.iter().any(|s| is("section", s))
    }
}

/// What a publish did.
#[derive(Debug, Default, PartialEq)]
pub struct Published {
    /// Cells written (new or changed).
    pub written: usize,
    /// Cells already published unchanged.
    pub unchanged: usize,
    /// Cells of the source that are not finished (running, failed): not published.
    pub unfinished: Vec<PathBuf>,
    /// Saved models copied.
    pub models: usize,
    /// Bytes of the published files of the written cells.
    pub bytes: u64,
}

/// Publishes the finished cells of `from` into `to` (see the module documentation).
pub fn publish(
    from: &Path,
    to: &Path,
    models: &ModelSelection,
) -> Result<Published, PipelineError> {
    let mut cells = Vec::new();
    cell_dirs(from, &mut cells)?;
    if cells.is_empty() {
        return Err(PipelineError::Run(format!(
            "{}: no cells here (no `{STATE_FILE}` under it)",
            from.display()
        )));
    }
    refuse_other_results_models(to)?;
    let mut out = Published::default();
    for dir in cells {
        let rel = dir.strip_prefix(from).unwrap_or(&dir).to_path_buf();
        let state = read_state(&dir)?;
        if state.status != Status::Done || !dir.join(SUCCESS_FILE).is_file() {
            out.unfinished.push(rel);
            continue;
        }
        if state.results_model != RESULTS_MODEL_VERSION {
            return Err(PipelineError::Run(format!(
                "{}: results model {} (this build publishes {RESULTS_MODEL_VERSION}): rerun it first",
                dir.join(STATE_FILE).display(),
                state.results_model
            )));
        }
        let target = to.join(&rel);
        if same_file(&dir.join(STATE_FILE), &target.join(STATE_FILE))
            && target.join(SUCCESS_FILE).is_file()
            && in_this_format(&target)
        {
            out.unchanged += 1;
            continue;
        }
        out.bytes += publish_cell(&dir, &target, models.keeps(&rel), &mut out.models)?;
        out.written += 1;
    }
    for name in ROOT_FILES {
        if from.join(name).is_file() {
            copy(&from.join(name), &to.join(name))?;
        }
    }
    Ok(out)
}

/// Writes one cell's files into `target` (the state files last); returns the bytes written.
fn publish_cell(
    dir: &Path,
    target: &Path,
    keep_model: bool,
    models: &mut usize,
) -> Result<u64, PipelineError> {
    // A changed cell: its old success marker goes first, so it never vouches for new files.
    remove_if_present(&target.join(SUCCESS_FILE))?;
    let mut bytes = 0;
    for (name, left_out) in TABLES {
        if dir.join(name).is_file() {
            bytes += slim_copy(&dir.join(name), &target.join(name), left_out)?;
        } else {
            remove_if_present(&target.join(name))?;
        }
    }
    if keep_model && dir.join(MODEL_FILE).is_file() {
        bytes += copy(&dir.join(MODEL_FILE), &target.join(MODEL_FILE))?;
        *models += 1;
    } else {
        remove_if_present(&target.join(MODEL_FILE))?;
    }
    bytes += copy(&dir.join(STATE_FILE), &target.join(STATE_FILE))?;
    bytes += copy(&dir.join(SUCCESS_FILE), &target.join(SUCCESS_FILE))?;
    Ok(bytes)
}

/// Writes the published copy of table `from` to `to`, without what `left_out` names, keeping
/// the file's metadata; returns the bytes written.
fn slim_copy(from: &Path, to: &Path, left_out: LeftOut) -> Result<u64, PipelineError> {
    let bad = |problem: String| PipelineError::Run(format!("{}: {problem}", from.display()));
    let file = fs::File::open(from).map_err(|e| bad(format!("cannot open: {e}")))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| bad(format!("not a Parquet file: {e}")))?;
    let mut metadata: Vec<(String, String)> = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .into_iter()
        .flatten()
        // The working layout's Arrow schema, and what an earlier publish added.
        .filter(|kv| !matches!(kv.key.as_str(), "ARROW:schema" | PUBLISHED_KEY | FORMAT_KEY))
        .map(|kv| (kv.key.clone(), kv.value.clone().unwrap_or_default()))
        .collect();
    metadata.push((PUBLISHED_KEY.into(), left_out.describe()));
    metadata.push((FORMAT_KEY.into(), PUBLISHED_FORMAT.into()));
    let schema = builder.schema().clone();
    let reader = builder
        .build()
        .map_err(|e| bad(format!("unreadable: {e}")))?;
    let mut kept = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| bad(format!("unreadable: {e}")))?;
        kept.push(leave_out(batch, left_out).map_err(bad)?);
    }
    let batch = match kept.first() {
        Some(first) => arrow_select::concat::concat_batches(&first.schema(), &kept)
            .map_err(|e| bad(format!("concatenating: {e}")))?,
        None => leave_out(RecordBatch::new_empty(schema), left_out).map_err(bad)?,
    };
    write_parquet_atomic_as(to, &batch, &metadata, Layout::Published)?;
    Ok(fs::metadata(to).map(|m| m.len()).unwrap_or(0))
}

const PUBLISHED_KEY: &str = "ssa_drl.published";
const FORMAT_KEY: &str = "ssa_drl.published_format";

/// `batch` without the rows or columns `left_out` names (a column it names may be absent: files
/// of older schemas lack some).
fn leave_out(batch: RecordBatch, left_out: LeftOut) -> Result<RecordBatch, String> {
    match left_out {
        LeftOut::Nothing => Ok(batch),
        LeftOut::TrainingRows => {
            let phase = batch.column_by_name("phase").ok_or("no column `phase`")?;
            let mask = not_training(phase.as_ref()).ok_or("`phase` is not a string column")?;
            arrow_select::filter::filter_record_batch(&batch, &mask)
                .map_err(|e| format!("filtering: {e}"))
        }
        LeftOut::Columns(columns) => {
            let schema = batch.schema();
            let keep: Vec<usize> = (0..schema.fields().len())
                .filter(|&i| !columns.contains(&schema.field(i).name().as_str()))
                .collect();
            batch
                .project(&keep)
                .map_err(|e| format!("dropping columns: {e}"))
        }
    }
}

/// Whether every table of the published cell `target` is in this [`PUBLISHED_FORMAT`].
fn in_this_format(target: &Path) -> bool {
    TABLES
        .iter()
        .map(|(name, _)| target.join(name))
        .filter(|path| path.is_file())
        .all(|path| published_format(&path).as_deref() == Some(PUBLISHED_FORMAT))
}

/// A published table's `ssa_drl.published_format` (None: unreadable, or published before formats).
fn published_format(path: &Path) -> Option<String> {
    let reader = SerializedFileReader::new(fs::File::open(path).ok()?).ok()?;
    let metadata = reader.metadata().file_metadata().key_value_metadata()?;
    metadata
        .iter()
        .find(|kv| kv.key == FORMAT_KEY)
        .and_then(|kv| kv.value.clone())
}

/// `phase != "training"` per row of a plain or dictionary-encoded string column.
fn not_training(phase: &dyn Array) -> Option<BooleanArray> {
    let phases = strings(phase)?;
    Some(phases.iter().map(|p| Some(p != "training")).collect())
}

/// The folders under `dir` that hold a `_cell.toml`, in name order.
fn cell_dirs(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), PipelineError> {
    if dir.join(STATE_FILE).is_file() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    let entries = fs::read_dir(dir)
        .map_err(|e| PipelineError::Run(format!("{}: cannot list: {e}", dir.display())))?;
    let mut subdirs: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().contains('='))
        })
        .collect();
    subdirs.sort();
    for sub in subdirs {
        cell_dirs(&sub, out)?;
    }
    Ok(())
}

fn read_state(dir: &Path) -> Result<CellState, PipelineError> {
    let file = dir.join(STATE_FILE);
    CellState::read(dir)
        .unwrap_or_else(|| Err("missing".into()))
        .map_err(|e| PipelineError::Run(format!("{}: {e}", file.display())))
}

/// A destination holding cells of another results model must not receive this one's.
fn refuse_other_results_models(to: &Path) -> Result<(), PipelineError> {
    if !to.is_dir() {
        return Ok(());
    }
    let mut cells = Vec::new();
    cell_dirs(to, &mut cells)?;
    for dir in cells {
        let state = read_state(&dir)?;
        if state.results_model != RESULTS_MODEL_VERSION {
            return Err(PipelineError::Run(format!(
                "{}: published by results model {}, this build's is {RESULTS_MODEL_VERSION}: \
                 results of two models are never mixed; publish into an empty folder",
                dir.join(STATE_FILE).display(),
                state.results_model
            )));
        }
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((fs::read(a), fs::read(b)), (Ok(x), Ok(y)) if x == y)
}

/// Copies `from` to `to` atomically; returns the bytes copied.
fn copy(from: &Path, to: &Path) -> Result<u64, PipelineError> {
    let bytes = fs::read(from)
        .map_err(|e| PipelineError::Run(format!("{}: cannot read: {e}", from.display())))?;
    write_bytes_atomic(to, &bytes)?;
    Ok(bytes.len() as u64)
}

fn remove_if_present(path: &Path) -> Result<(), PipelineError> {
    match fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(PipelineError::Run(format!(
            "{}: cannot remove: {e}",
            path.display()
        ))),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::types::Int32Type;
    use arrow_array::{DictionaryArray, StringArray};

    #[test]
    fn models_are_kept_for_the_ssa_cells_of_the_chosen_sections_and_seed_of_the_basic_experiment() {
        let m = ModelSelection {
            sections: vec!["up-8".into(), "down-1".into()],
            seed: 1,
        };
        let p = |s: &str| PathBuf::from(s);
        assert!(m.keeps(&p(
            "experiment=basic/algo=sac/variant=ssa/section=up-8/seed=1"
        )));
        assert!(m.keeps(&p(
            "experiment=basic/algo=ddpg/variant=ssa/section=down-1/seed=1"
        )));
        assert!(!m.keeps(&p(
            "experiment=basic/algo=ddpg/variant=drl/section=down-1/seed=1"
        )));
        assert!(!m.keeps(&p(
            "experiment=basic/algo=sac/variant=shield/section=up-8/seed=1"
        )));
        assert!(!m.keeps(&p(
            "experiment=basic/algo=sac/variant=ssa/section=up-8/seed=2"
        )));
        assert!(!m.keeps(&p(
            "experiment=basic/algo=sac/variant=ssa/section=up-7/seed=1"
        )));
        assert!(!m.keeps(&p(
            "experiment=transfer/algo=sac/variant=ssa/section=up-1/seed=1"
        )));
    }

    #[test]
    fn the_training_mask_reads_plain_and_dictionary_strings() {
        let plain = StringArray::from(vec!["training", "execution", "noise-test"]);
        let expect = BooleanArray::from(vec![false, true, true]);
        assert_eq!(not_training(&plain), Some(expect.clone()));
        let dict: DictionaryArray<Int32Type> = vec!["training", "execution", "noise-test"]
            .into_iter()
            .collect();
        assert_eq!(not_training(&dict), Some(expect));
    }
}
