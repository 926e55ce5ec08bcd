//! `[grid.sweep]`: the hyperparameters and environment settings a pipeline sweeps, and the hive
//! partitions they add to the cells' folders.
//!
//! Sweeps: `[grid.sweep]` maps a dotted key to a list of values, e.g.
//! `"sac.actor_lr" = [1e-5, 3e-5]`. The plan is the cartesian product of the grid with every swept
//! key; each swept key becomes a hive partition after `seed=` named by the key with `_` for `.`
//! (`.../seed=1/sac_actor_lr=3e-05`), keys in sorted order. Every cell gets every swept partition,
//! because DuckDB (and polars' hive scan) reject a tree whose files differ in their partitions: a
//! cell that does not read a swept key (a DDPG cell under a `sac.*` sweep, a fixed policy, a
//! `drl` cell under an `ssa.tree.width` sweep) runs once, and its partition holds the base value
//! (the override, or the default) of that key.
//!
//! Partition values: integers and booleans as written, floats as Python's `repr` writes them
//! (`3e-05`, `0.99`, `1.0`), lists of integers joined by `x` (`64x64`), names of letters, digits,
//! `.`, `_` and `-` as they are, anything else (an LTL formula) as `h` + the first 8 hex digits of
//! the SHA-256 of its TOML text, and an unset optional key as `default`. Readers see them as
//! strings.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;

use serde::de::DeserializeOwned;
use sha2::{Digest, Sha256};

use super::error::PipelineError;
use super::sections::{
    problem, reads_key, CellHyper, Checked, HyperConfig, HyperSettings, Problem,
};
use super::vocabulary::{hex, protected, Algo, Variant};
use crate::shield::{Shield, ShieldConfig};
use crate::sim::env::{EnvConfig, EnvError, TrainEnv};
use crate::sim::line::Line;

/// The sections a sweep key may start with.
pub const SWEEPABLE: [&str; 6] = ["env", "shield", "ddpg", "sac", "training", "ssa"];

/// Everything a sweep may change, as written and as read: each sweepable section's TOML table
/// (the file's, with the swept values put in) and the typed settings serde reads from it, so a
/// swept value is read exactly as if the file had written it (flat alias or nested table).
#[derive(Debug, Clone, PartialEq)]
struct SweepSettings {
    written: toml::Table,
    env: EnvConfig,
    hyper: HyperSettings,
}

/// Why a value could not be set at a key.
enum SetError {
    Unknown(String),
    Invalid(String),
}

impl SweepSettings {
    /// The file's settings: `written` is the whole document (only its sweepable sections count).
    fn new(document: &toml::Table, env: &EnvConfig, hyper: &HyperSettings) -> SweepSettings {
        let written = SWEEPABLE
            .iter()
            .filter_map(|&s| document.get(s).map(|v| (s.to_string(), v.clone())))
            .collect();
        SweepSettings {
            written,
            env: env.clone(),
            hyper: hyper.clone(),
        }
    }

    /// Sets the dotted `key` to `value` in the written section and reads that section again.
    fn set(&mut self, key: &str, value: &toml::Value) -> Result<(), SetError> {
        let mut parts = key.split('.');
        let section = parts.next().unwrap_or_default();
        let path: Vec<&str> = parts.collect();
        if path.is_empty() || path.iter().any(|p| p.is_empty()) {
            return Err(SetError::Unknown(format!(
                "`{key}` is not a dotted key `<section>.<name>` (sections: {})",
                SWEEPABLE.join(", ")
            )));
        }
        if !SWEEPABLE.contains(&section) {
            return Err(SetError::Unknown(format!(
                "unknown section `{section}` (sweepable: {})",
                SWEEPABLE.join(", ")
            )));
        }
        let table = self
            .written
            .entry(section.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        insert_at(table, &path, value)?;
        let table = table.clone();
        let h = &mut self.hyper;
        match section {
            "env" => self.env = read(table)?,
            "shield" => h.shield = read(table)?,
            "ddpg" => h.ddpg = read(table)?,
            "sac" => h.sac = read(table)?,
            "training" => h.training = read(table)?,
            _ => h.ssa = read(table)?,
        }
        Ok(())
    }

    /// The value at a dotted key after resolution (`None`: an unset optional key), read from the
    /// canonical form the cell key hashes, which writes `[ssa]` flat
    /// ([`crate::ssa::settings::SsaSettings::canonical`]): a legacy flat key keeps the label it
    /// always had (`ssa_demonstration=default` for an unset demonstration), and a key of a nested
    /// `[ssa.*]` table is read from the table.
    fn get(&self, key: &str) -> Option<toml::Value> {
        let (section, rest) = key.split_once('.')?;
        let value = match section {
            "env" => toml::Value::try_from(&self.env),
            "shield" => toml::Value::try_from(&self.hyper.shield),
            "ddpg" => toml::Value::try_from(&self.hyper.ddpg),
            "sac" => toml::Value::try_from(&self.hyper.sac),
            "training" => toml::Value::try_from(&self.hyper.training),
            "ssa" if rest.contains('.') => toml::Value::try_from(&self.hyper.ssa),
            "ssa" => toml::Value::try_from(self.hyper.ssa.canonical()),
            _ => return None,
        }
        .ok()?;
        rest.split('.')
            .try_fold(value, |v, p| v.as_table().and_then(|t| t.get(p)).cloned())
    }
}

/// Puts `value` at `path` inside `target`, making the tables on the way.
fn insert_at(target: &mut toml::Value, path: &[&str], value: &toml::Value) -> Result<(), SetError> {
    let mut at = target;
    let (last, parents) = path.split_last().expect("a non-empty path");
    for p in parents {
        let table = at
            .as_table_mut()
            .ok_or_else(|| SetError::Unknown(format!("`{p}` is not inside a table")))?;
        at = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    let table = at
        .as_table_mut()
        .ok_or_else(|| SetError::Unknown(format!("`{last}` is not inside a table")))?;
    table.insert(last.to_string(), value.clone());
    Ok(())
}

/// A section's settings read from its written table (names and types checked by serde).
fn read<T: DeserializeOwned>(table: toml::Value) -> Result<T, SetError> {
    table.try_into().map_err(|e: toml::de::Error| {
        let message = e.message().trim_end().to_string();
        if message.contains("unknown field") {
            SetError::Unknown(message)
        } else {
            SetError::Invalid(message)
        }
    })
}

/// One `[grid.sweep]` entry, validated.
#[derive(Debug, Clone)]
struct Sweep {
    key: String,
    /// The hive key: `key` with `_` for `.`.
    partition: String,
    values: Vec<toml::Value>,
    /// Partition values of `values`, and of the base value (for cells that do not read the key).
    labels: Vec<String>,
    base_label: String,
}

/// A choice of values over the sweeps: an index into each sweep's values, or its base (`None`).
type Choice = Vec<Option<usize>>;

/// One point of the sweep, resolved once when the plan is built.
#[derive(Debug, Clone)]
struct Point {
    env: EnvConfig,
    hyper: HyperSettings,
    config: Arc<HyperConfig>,
}

/// The validated hyperparameters of a plan: the sweeps and every point a cell stands on,
/// resolved.
#[derive(Debug, Clone)]
pub(crate) struct HyperPlan {
    sweeps: Vec<Sweep>,
    points: BTreeMap<Choice, Point>,
}

/// One cell's point in the sweep: its environment and hyperparameters.
pub(crate) struct SweepPoint {
    pub env: EnvConfig,
    pub hyper: CellHyper,
}

/// What a pipeline's hyperparameters are checked against: its file (for errors), the grid's line
/// and sections, and the (algorithm, variant) pairs of its cells.
pub(crate) struct PlanGrid<'a> {
    pub file: &'a Path,
    pub line: &'a Line,
    pub sections: &'a [String],
    pub cells: &'a [(Algo, Option<Variant>)],
}

impl HyperPlan {
    /// Validates the overrides and the sweeps of a pipeline: every section, every swept value,
    /// every combination of swept values and every point a cell reads, and (where a cell is
    /// shielded) the shield on every section of the grid. `document` is the pipeline file's
    /// TOML, whose sections the swept values go into.
    pub(crate) fn new(
        grid: &PlanGrid,
        document: &toml::Table,
        env: &EnvConfig,
        hyper: &HyperSettings,
        sweep: &toml::Table,
    ) -> Result<HyperPlan, PipelineError> {
        let err = |key: String, problem: String| PipelineError::Invalid {
            file: grid.file.to_path_buf(),
            key,
            problem,
        };
        let at = |p: Problem| err(p.key, p.problem);
        let base = SweepSettings::new(document, env, hyper);
        let config = HyperConfig::try_from(&base.hyper).map_err(at)?;
        let checker = SectionChecker {
            line: grid.line,
            sections: grid.sections,
            protects: grid
                .cells
                .iter()
                .any(|&(algo, variant)| protected(algo, variant)),
        };
        checker.check(&base.env, &config.shield).map_err(at)?;
        let mut flat = BTreeMap::new();
        flatten_sweep("", sweep, &mut flat).map_err(|(key, p)| err(key, p))?;
        let mut sweeps = Vec::new();
        let mut hive_keys = BTreeSet::new();
        for (key, values) in &flat {
            let entry = format!("grid.sweep.\"{key}\"");
            let partition = key.replace('.', "_");
            if values.is_empty() {
                return Err(err(
                    entry,
                    "the sweep is empty: list at least one value".into(),
                ));
            }
            if !hive_keys.insert(partition.clone()) {
                return Err(err(
                    entry,
                    format!("two swept keys share the partition `{partition}`"),
                ));
            }
            let mut labels = Vec::new();
            for (i, value) in values.iter().enumerate() {
                let mut s = base.clone();
                s.set(key, value).map_err(|e| match e {
                    SetError::Unknown(p) => {
                        err(entry.clone(), format!("unknown hyperparameter: {p}"))
                    }
                    SetError::Invalid(p) => err(format!("{entry}[{i}]"), format!("{key}: {p}")),
                })?;
                let label = label(s.get(key).as_ref());
                if labels.contains(&label) {
                    return Err(err(
                        format!("{entry}[{i}]"),
                        format!("value `{label}` is listed twice"),
                    ));
                }
                labels.push(label);
            }
            sweeps.push(Sweep {
                key: key.clone(),
                partition,
                values: values.clone(),
                labels,
                base_label: label(base.get(key).as_ref()),
            });
        }
        let mut plan = HyperPlan {
            sweeps,
            points: BTreeMap::new(),
        };
        plan.resolve_points(&base, grid.cells, &checker)
            .map_err(|(key, p)| err(key, p))?;
        Ok(plan)
    }

    /// Resolves every combination of swept values (validated like the overrides they stand
    /// for, even where no cell reads them all) and every point a cell of `cells` stands on; the
    /// error names the swept value (one sweep) or the combination (several).
    fn resolve_points(
        &mut self,
        base: &SweepSettings,
        cells: &[(Algo, Option<Variant>)],
        checker: &SectionChecker,
    ) -> Result<(), (String, String)> {
        let mut choices = self.product(|_| true);
        for &(algo, variant) in cells {
            choices.extend(self.product(|sw| reads_key(&sw.key, algo, variant)));
        }
        let mut seen = BTreeSet::new();
        for choice in choices {
            if self.points.contains_key(&choice) {
                continue;
            }
            let s = self.settings(base, &choice);
            let blame = |p: Problem| self.blame(&choice, p);
            let config = HyperConfig::try_from(&s.hyper).map_err(blame)?;
            // The shield per section is the expensive check: once per distinct (env, shield).
            if seen.insert(format!("{:?}{:?}", s.env, config.shield)) {
                checker.check(&s.env, &config.shield).map_err(blame)?;
            }
            let point = Point {
                env: s.env,
                hyper: s.hyper,
                config: Arc::new(config),
            };
            self.points.insert(choice, point);
        }
        Ok(())
    }

    /// Where a problem of the point `choice` is reported: at the swept value (one sweep), at
    /// `grid.sweep` naming the combination (several), or at its own key (no sweep: the base).
    fn blame(&self, choice: &[Option<usize>], p: Problem) -> (String, String) {
        match self.sweeps.as_slice() {
            [] => (p.key, p.problem),
            [one] => (
                format!("grid.sweep.\"{}\"[{}]", one.key, choice[0].unwrap_or(0)),
                format!("{}: {}", p.key, p.problem),
            ),
            _ => {
                let combo: Vec<String> = self
                    .sweeps
                    .iter()
                    .zip(choice)
                    .map(|(sw, c)| {
                        let label = c.map_or(&sw.base_label, |i| &sw.labels[i]);
                        format!("{} = {label}", sw.key)
                    })
                    .collect();
                (
                    "grid.sweep".to_string(),
                    format!(
                        "the combination {}: {}: {}",
                        combo.join(", "),
                        p.key,
                        p.problem
                    ),
                )
            }
        }
    }

    /// Index choices over the sweeps: every value where `applies(sweep)`, else the base (`None`).
    fn product(&self, applies: impl Fn(&Sweep) -> bool) -> Vec<Choice> {
        let mut out: Vec<Choice> = vec![Vec::new()];
        for sweep in &self.sweeps {
            let options: Vec<Option<usize>> = if applies(sweep) {
                (0..sweep.values.len()).map(Some).collect()
            } else {
                vec![None]
            };
            out = out
                .into_iter()
                .flat_map(|prefix| {
                    options.iter().map(move |o| {
                        let mut c = prefix.clone();
                        c.push(*o);
                        c
                    })
                })
                .collect();
        }
        out
    }

    fn settings(&self, base: &SweepSettings, choice: &[Option<usize>]) -> SweepSettings {
        let mut s = base.clone();
        for (sweep, c) in self.sweeps.iter().zip(choice) {
            if let Some(i) = *c {
                if s.set(&sweep.key, &sweep.values[i]).is_err() {
                    unreachable!("the sweep values were validated when the plan was built");
                }
            }
        }
        s
    }

    /// The settings of every cell of (`algo`, `variant`) for one (section, seed): one per
    /// combination of the swept values the cell reads, in sweep order, each resolved when the
    /// plan was built.
    pub(crate) fn cells_for(&self, algo: Algo, variant: Option<Variant>) -> Vec<SweepPoint> {
        self.product(|sw| reads_key(&sw.key, algo, variant))
            .into_iter()
            .map(|choice| {
                let point = &self.points[&choice];
                let partitions = self
                    .sweeps
                    .iter()
                    .zip(&choice)
                    .map(|(sw, c)| {
                        let value = c.map_or(&sw.base_label, |i| &sw.labels[i]);
                        (sw.partition.clone(), value.clone())
                    })
                    .collect();
                SweepPoint {
                    hyper: CellHyper::new(
                        &point.hyper,
                        Arc::clone(&point.config),
                        algo,
                        variant,
                        partitions,
                    ),
                    env: point.env.clone(),
                }
            })
            .collect()
    }
}

/// `[grid.sweep]` as (dotted key, values): `"sac.actor_lr" = [..]` and `sac.actor_lr = [..]`
/// (a nested table) both name `sac.actor_lr`.
fn flatten_sweep(
    prefix: &str,
    table: &toml::Table,
    out: &mut BTreeMap<String, Vec<toml::Value>>,
) -> Result<(), (String, String)> {
    for (name, value) in table {
        let key = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        match value {
            toml::Value::Array(values) => {
                if out.insert(key.clone(), values.clone()).is_some() {
                    return Err((format!("grid.sweep.\"{key}\""), "is swept twice".into()));
                }
            }
            toml::Value::Table(inner) => flatten_sweep(&key, inner, out)?,
            other => {
                return Err((
                    format!("grid.sweep.\"{key}\""),
                    format!("a sweep lists its values, e.g. `[1, 2]`, not `{other}`"),
                ))
            }
        }
    }
    Ok(())
}

/// Checks an environment on every section of the grid, and the shield on each where a cell is
/// shielded (a spec whose winning region excludes the start at rest fails here, not mid-run).
struct SectionChecker<'a> {
    line: &'a Line,
    sections: &'a [String],
    protects: bool,
}

impl SectionChecker<'_> {
    fn check(&self, env: &EnvConfig, shield: &ShieldConfig) -> Checked<()> {
        for id in self.sections {
            let section = self.line.section(id).expect("sections are checked first");
            let train_env =
                TrainEnv::new(section, self.line.vehicle(), env).map_err(|e| match e {
                    EnvError::Config {
                        section,
                        key,
                        problem: p,
                    } => problem(&format!("env.{key}"), format!("section {section}: {p}")),
                    other => problem("env", other.to_string()),
                })?;
            if self.protects {
                Shield::new(&train_env, shield)
                    .map_err(|e| problem("shield.spec", format!("section {id}: {e}")))?;
            }
        }
        Ok(())
    }
}

/// A partition value for a resolved setting (see the module doc).
fn label(value: Option<&toml::Value>) -> String {
    let Some(value) = value else {
        return "default".to_string();
    };
    match value {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => float_label(*x),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::String(s) if is_plain_name(s) => s.clone(),
        toml::Value::Array(items) if items.iter().all(toml::Value::is_integer) => {
            if items.is_empty() {
                "none".to_string()
            } else {
                items
                    .iter()
                    .map(|i| i.to_string())
                    .collect::<Vec<_>>()
                    .join("x")
            }
        }
        other => {
            let digest = Sha256::digest(other.to_string().as_bytes());
            format!("h{}", &hex(&digest)[..8])
        }
    }
}

fn is_plain_name(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

/// `x` as Python's `repr` writes it: positional for exponents -4..16, else `1e-05` style.
pub fn float_label(x: f64) -> String {
    if !x.is_finite() {
        return x.to_string();
    }
    let sci = format!("{x:e}");
    let (mantissa, exp) = sci.split_once('e').expect("`{:e}` has an exponent");
    let exp: i32 = exp.parse().expect("an integer exponent");
    if x == 0.0 || (-4..16).contains(&exp) {
        let s = x.to_string();
        if s.contains('.') {
            s
        } else {
            format!("{s}.0")
        }
    } else {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{mantissa}e{sign}{:02}", exp.abs())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_are_labelled_like_python_repr() {
        for (x, want) in [
            (3e-5, "3e-05"),
            (1e-5, "1e-05"),
            (0.99, "0.99"),
            (1.0, "1.0"),
            (0.0001, "0.0001"),
            (2.5e-7, "2.5e-07"),
            (1e16, "1e+16"),
            (123456.0, "123456.0"),
            (-0.5, "-0.5"),
            (0.0, "0.0"),
        ] {
            assert_eq!(float_label(x), want, "{x}");
        }
    }

    #[test]
    fn labels_are_path_safe() {
        let v = |s: &str| toml::Value::String(s.to_string());
        assert_eq!(label(Some(&v("witness"))), "witness");
        let spec = label(Some(&v("G(within_limit) & G(above_floor | stopped)")));
        assert!(spec.starts_with('h') && spec.len() == 9, "{spec}");
        let layers = toml::Value::Array(vec![64.into(), 32.into()]);
        assert_eq!(label(Some(&layers)), "64x32");
        assert_eq!(label(None), "default");
    }
}
