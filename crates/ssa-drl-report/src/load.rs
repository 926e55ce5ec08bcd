//! Loading a results tree: every `<table>.parquet` under `experiment=../algo=../variant=../
//! section=../seed=../` is scanned lazily with polars, given its hive partitions as columns
//! (`seed` as Int64, the others as strings) and its dictionary strings as plain strings, then the
//! files of one table are concatenated. Files may differ in optional columns (a later schema adds
//! e.g. `supervision_kmh`): a column missing from a file is null there.
//!
//! A tree swept over a `[grid.sweep]` key holds one cell per value under the same algorithm,
//! variant, section and seed: [`Results::sweeps`] lists such keys and [`Results::load_where`]
//! loads one value's cells, so a report never pools different configurations.
//!
//! Files are scanned one by one rather than with one glob so that such optional columns (and
//! hive keys beyond the five documented ones, e.g. `epsilon_r` of a robustness experiment) do not
//! make the scan fail.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::ReportError;

/// The four tables of a results tree (None when no cell wrote that table) and the cells' states.
pub struct Results {
    pub root: PathBuf,
    pub episodes: Option<DataFrame>,
    pub steps: Option<DataFrame>,
    pub interventions: Option<DataFrame>,
    pub timings: Option<DataFrame>,
    pub cells: Vec<CellRow>,
}

/// A cell folder: its partitions and what `_cell.toml` says about it.
#[derive(Debug, Clone, PartialEq)]
pub struct CellRow {
    /// `key=value` folder names from the results root down, in order.
    pub partitions: Vec<(String, String)>,
    pub status: String,
    pub key: String,
}

impl CellRow {
    pub fn get(&self, key: &str) -> Option<&str> {
        self.partitions
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Hive keys a results tree has by design (`results/README.md`); any other key is one of a
/// pipeline's `[grid.sweep]` keys.
const DESIGN_KEYS: [&str; 9] = [
    "experiment",
    "algo",
    "variant",
    "section",
    "seed",
    "source_section",
    "epsilon_r",
    "delta_r",
    "learner",
];

/// Hive keys whose values are integers.
const INTEGER_KEYS: [&str; 1] = ["seed"];
/// Hive keys whose values are real numbers (robustness disturbance parameters).
const FLOAT_KEYS: [&str; 2] = ["epsilon_r", "delta_r"];

impl Results {
    pub fn load(root: &Path) -> Result<Results, ReportError> {
        Results::load_where(root, &[])
    }

    /// [`Results::load`] of only the cells whose partitions agree with every `(key, value)` of
    /// `only` (a cell without such a partition key is kept).
    pub fn load_where(root: &Path, only: &[(String, String)]) -> Result<Results, ReportError> {
        let mut files: BTreeMap<String, Vec<(PathBuf, Partitions)>> = BTreeMap::new();
        let mut cells = Vec::new();
        let mut walk = Walk {
            only,
            files: &mut files,
            cells: &mut cells,
        };
        walk.dir(root, &mut Vec::new())?;
        if files.is_empty() && cells.is_empty() {
            return Err(ReportError::Empty {
                dir: root.to_path_buf(),
            });
        }
        let mut take = |table: &str| -> Result<Option<DataFrame>, ReportError> {
            match files.remove(table) {
                Some(list) => concat_files(table, &list).map(Some),
                None => Ok(None),
            }
        };
        Ok(Results {
            root: root.to_path_buf(),
            episodes: take("episodes")?,
            steps: take("steps")?,
            interventions: take("interventions")?,
            timings: take("timings")?,
            cells,
        })
    }

    /// The `[grid.sweep]` keys of the cells (hive keys beyond the design's) with their distinct
    /// values, sorted: a tree swept over several values of a key holds results of different
    /// configurations under the same algorithm, variant, section and seed. A key with one value
    /// per design point is no such sweep: e.g. `ssa_*` keys, `default` in a Shield-DRL cell (it
    /// reads no `[ssa]`) and set in its SSA-DRL twin, must not part the two.
    pub fn sweeps(&self) -> Vec<(String, Vec<String>)> {
        let mut sweeps: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
        let mut per_point: BTreeMap<(DesignPoint, &str), BTreeSet<&str>> = BTreeMap::new();
        for cell in &self.cells {
            let (design, swept): (Vec<_>, Vec<_>) = cell
                .partitions
                .iter()
                .partition(|(k, _)| DESIGN_KEYS.contains(&k.as_str()));
            for (k, v) in swept {
                sweeps.entry(k).or_default().insert(v);
                per_point.entry((design.clone(), k)).or_default().insert(v);
            }
        }
        let varying: BTreeSet<&str> = per_point
            .into_iter()
            .filter(|(_, values)| values.len() > 1)
            .map(|((_, k), _)| k)
            .collect();
        sweeps
            .into_iter()
            .filter(|(k, _)| varying.contains(k))
            .map(|(k, vs)| (k.to_string(), vs.into_iter().map(str::to_string).collect()))
            .collect()
    }
}

type Partitions = Vec<(String, String)>;

/// A cell's design partitions (algorithm, variant, section, seed, ...), borrowed.
type DesignPoint<'a> = Vec<&'a (String, String)>;

/// A depth-first walk in name order (so the concatenation order is deterministic) that keeps
/// only the partitions `only` allows.
struct Walk<'a> {
    only: &'a [(String, String)],
    files: &'a mut BTreeMap<String, Vec<(PathBuf, Partitions)>>,
    cells: &'a mut Vec<CellRow>,
}

impl Walk<'_> {
    fn allows(&self, key: &str, value: &str) -> bool {
        self.only.iter().all(|(k, v)| k != key || v == value)
    }

    fn dir(&mut self, dir: &Path, partitions: &mut Partitions) -> Result<(), ReportError> {
        let io = |action| {
            let file = dir.to_path_buf();
            move |source| ReportError::Io {
                file,
                action,
                source,
            }
        };
        let mut entries: Vec<_> = fs::read_dir(dir)
            .map_err(io("listing"))?
            .collect::<Result<_, _>>()
            .map_err(io("listing"))?;
        entries.sort_by_key(|e| e.file_name());
        for entry in entries {
            let name = entry.file_name().to_string_lossy().into_owned();
            let path = entry.path();
            if path.is_dir() {
                if let Some((k, v)) = name.split_once('=') {
                    if self.allows(k, v) {
                        partitions.push((k.to_string(), v.to_string()));
                        self.dir(&path, partitions)?;
                        partitions.pop();
                    }
                }
            } else if name == "_cell.toml" {
                self.cells.push(read_cell_state(&path, partitions)?);
            } else if let Some(table) = name.strip_suffix(".parquet") {
                if !name.starts_with('.') && !partitions.is_empty() {
                    self.files
                        .entry(table.to_string())
                        .or_default()
                        .push((path, partitions.clone()));
                }
            }
        }
        Ok(())
    }
}

/// Reads `key` and `status` from a `_cell.toml` (top-level `name = "value"` lines).
fn read_cell_state(path: &Path, partitions: &Partitions) -> Result<CellRow, ReportError> {
    let text = fs::read_to_string(path).map_err(|source| ReportError::Io {
        file: path.to_path_buf(),
        action: "reading",
        source,
    })?;
    let value = |key: &str| {
        text.lines()
            .filter_map(|l| l.split_once('='))
            .find(|(k, _)| k.trim() == key)
            .map(|(_, v)| v.trim().trim_matches('"').to_string())
            .unwrap_or_else(|| "unknown".into())
    };
    Ok(CellRow {
        partitions: partitions.clone(),
        status: value("status"),
        key: value("key"),
    })
}

/// One file as a frame with its partitions as columns and dictionary strings as strings.
fn read_file(path: &Path, partitions: &Partitions) -> Result<DataFrame, ReportError> {
    let err = |source| ReportError::Parquet {
        file: path.to_path_buf(),
        source,
    };
    let text = path.to_string_lossy();
    // Partitions are added below from the folder names: polars' own hive inference would try to
    // parse values like `up-3` as dates.
    let args = ScanArgsParquet {
        hive_options: HiveOptions::new_disabled(),
        ..ScanArgsParquet::default()
    };
    let df = LazyFrame::scan_parquet(PlRefPath::from(text.as_ref()), args)
        .and_then(LazyFrame::collect)
        .map_err(err)?;
    let mut exprs: Vec<Expr> = df
        .schema()
        .iter()
        .filter(|(_, dtype)| matches!(dtype, DataType::Categorical(..) | DataType::Enum(..)))
        .map(|(name, _)| col(name.clone()).cast(DataType::String))
        .collect();
    for (k, v) in partitions {
        let value = if INTEGER_KEYS.contains(&k.as_str()) {
            v.parse::<i64>().map(lit).map_err(|_| k)
        } else if FLOAT_KEYS.contains(&k.as_str()) {
            v.parse::<f64>().map(lit).map_err(|_| k)
        } else {
            Ok(lit(v.as_str()))
        };
        let value = value.unwrap_or_else(|_| lit(v.as_str()));
        exprs.push(value.alias(k.as_str()));
    }
    df.lazy().with_columns(exprs).collect().map_err(err)
}

/// Concatenates the files of one table; columns missing from a file are null there.
fn concat_files(table: &str, files: &[(PathBuf, Partitions)]) -> Result<DataFrame, ReportError> {
    let frames = files
        .iter()
        .map(|(path, partitions)| read_file(path, partitions))
        .collect::<Result<Vec<_>, _>>()?;
    let mut union: Vec<(PlSmallStr, DataType)> = Vec::new();
    for df in &frames {
        for (name, dtype) in df.schema().iter() {
            if !union.iter().any(|(n, _)| n == name) {
                union.push((name.clone(), dtype.clone()));
            }
        }
    }
    let lazies: Vec<LazyFrame> = frames
        .into_iter()
        .map(|df| {
            let have = df.schema().clone();
            let exprs: Vec<Expr> = union
                .iter()
                .map(|(name, dtype)| {
                    if have.contains(name) {
                        col(name.clone()).cast(dtype.clone())
                    } else {
                        lit(NULL).cast(dtype.clone()).alias(name.clone())
                    }
                })
                .collect();
            df.lazy().select(exprs)
        })
        .collect();
    concat(lazies, UnionArgs::default())
        .and_then(LazyFrame::collect)
        .map_err(|source| ReportError::Polars {
            what: format!("concatenating the {table} files"),
            source,
        })
}

/// A column as f64 values (nulls as NaN); an absent column is None.
pub fn f64s(df: &DataFrame, name: &str) -> Option<Vec<f64>> {
    let column = df.column(name).ok()?.cast(&DataType::Float64).ok()?;
    let values = column.f64().ok()?;
    Some(values.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

/// A column as strings (nulls as ""); an absent column is None.
pub fn strs(df: &DataFrame, name: &str) -> Option<Vec<String>> {
    let column = df.column(name).ok()?.cast(&DataType::String).ok()?;
    let values = column.str().ok()?;
    Some(
        values
            .iter()
            .map(|v| v.unwrap_or_default().to_string())
            .collect(),
    )
}

/// Rows of `df` where every `(column, value)` string equality holds.
pub fn filter_eq(df: &DataFrame, conditions: &[(&str, &str)]) -> Result<DataFrame, ReportError> {
    let mut lf = df.clone().lazy();
    for (name, value) in conditions {
        if !df.schema().contains(name) {
            return Ok(df.clear());
        }
        lf = lf.filter(col(*name).cast(DataType::String).eq(lit(*value)));
    }
    lf.collect().map_err(|source| ReportError::Polars {
        what: format!("filtering on {conditions:?}"),
        source,
    })
}
