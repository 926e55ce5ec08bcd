//! `[grid.sweep]`: the hyperparameters and environment settings a pipeline sweeps, and the hive
//! partitions they add to the cells' folders.
//!
//! Sweeps: `[grid.sweep]` maps a dotted key to a list of values, e.g.
//! `"sac.actor_lr" = [1e-5, 3e-5]`. The plan is the cartesian product of the grid with every swept
//! key; each swept key becomes a hive partition after `seed=` named by the key with `_` for `.`
//! (`.../seed=1/sac_actor_lr=3e-05`), keys in sorted order. Every cell gets every swept partition,
//! because DuckDB (and polars' hive scan) reject a tree whose files differ in their partitions: a
//! cell that does not read a swept key (a DDPG cell under a `sac.*` sweep, a fixed policy, a
//! `drl` cell under an `ssa.tree_width` sweep) runs once, and its partition holds the base value
//! (the override, or the default) of that key.
//!
//! Partition values: integers and booleans as written, floats as Python's `repr` writes them
//! (`3e-05`, `0.99`, `1.0`), lists of integers joined by `x` (`64x64`), names of letters, digits,
//! `.`, `_` and `-` as they are, anything else (an LTL formula) as `h` + the first 8 hex digits of
//! the SHA-256 of its TOML text, and an unset optional key as `default`. Readers see them as
//! strings.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;
use sha2::{Digest, Sha256};

use super::error::PipelineError;
use super::sections::{problem, reads_key, CellHyper, Checked, HyperSettings, Problem};
use super::vocabulary::{hex, Algo, Variant};
use crate::shield::{Shield, ShieldConfig};
use crate::sim::env::{EnvConfig, EnvError, TrainEnv};
use crate::sim::line::Line;

/// The sections a sweep key may start with.
pub const SWEEPABLE: [&str; 6] = ["env", "shield", "ddpg", "sac", "training", "ssa"];

/// Everything a sweep may change: the environment and the hyperparameter sections.
#[derive(Debug, Clone, PartialEq)]
struct SweepSettings {
    env: EnvConfig,
    hyper: HyperSettings,
}

/// Why a value could not be set at a key.
enum SetError {
    Unknown(String),
    Invalid(String),
}

impl SweepSettings {
    /// Sets the dotted `key` to `value` (checked by the section's settings struct).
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
        match section {
            "env" => set_in(&mut self.env, &path, value),
            "shield" => set_in(&mut self.hyper.shield, &path, value),
            "ddpg" => set_in(&mut self.hyper.ddpg, &path, value),
            "sac" => set_in(&mut self.hyper.sac, &path, value),
            "training" => set_in(&mut self.hyper.training, &path, value),
            "ssa" => set_in(&mut self.hyper.ssa, &path, value),
            _ => Err(SetError::Unknown(format!(
                "unknown section `{section}` (sweepable: {})",
                SWEEPABLE.join(", ")
            ))),
        }
    }

    /// The value at a dotted key after resolution (`None`: an unset optional key).
    fn get(&self, key: &str) -> Option<toml::Value> {
        let (section, rest) = key.split_once('.')?;
        let value = match section {
            "env" => toml::Value::try_from(&self.env),
            "shield" => toml::Value::try_from(&self.hyper.shield),
            "ddpg" => toml::Value::try_from(&self.hyper.ddpg),
            "sac" => toml::Value::try_from(&self.hyper.sac),
            "training" => toml::Value::try_from(&self.hyper.training),
            "ssa" => toml::Value::try_from(&self.hyper.ssa),
            _ => return None,
        }
        .ok()?;
        rest.split('.')
            .try_fold(value, |v, p| v.as_table().and_then(|t| t.get(p)).cloned())
    }
}

/// Sets `path` in `target` through its TOML form, so the settings struct checks names and types.
fn set_in<T: Serialize + DeserializeOwned>(
    target: &mut T,
    path: &[&str],
    value: &toml::Value,
) -> Result<(), SetError> {
    let mut root = toml::Value::try_from(&*target).map_err(|e| SetError::Invalid(e.to_string()))?;
    let mut at = &mut root;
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
    *target = root.try_into().map_err(|e: toml::de::Error| {
        let message = e.message().trim_end().to_string();
        if message.contains("unknown field") {
            SetError::Unknown(message)
        } else {
            SetError::Invalid(message)
        }
    })?;
    Ok(())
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

/// The validated hyperparameters of a plan: the base settings and the sweeps over them.
#[derive(Debug, Clone)]
pub(crate) struct HyperPlan {
    base: SweepSettings,
    sweeps: Vec<Sweep>,
}

/// One cell's point in the sweep: its environment and hyperparameters.
pub(crate) struct SweepPoint {
    pub env: EnvConfig,
    pub hyper: CellHyper,
}

impl HyperPlan {
    /// Validates the overrides and the sweeps of a pipeline: every section, every swept value,
    /// every combination of swept values, and (where a cell is shielded) the shield on every
    /// section of the grid. `protects`: whether any cell runs behind the shield.
    pub(crate) fn new(
        file: &Path,
        env: &EnvConfig,
        hyper: &HyperSettings,
        sweep: &toml::Table,
        line: &Line,
        sections: &[String],
        protects: bool,
    ) -> Result<HyperPlan, PipelineError> {
        let err = |key: String, problem: String| PipelineError::Invalid {
            file: file.to_path_buf(),
            key,
            problem,
        };
        let at = |p: Problem| err(p.key, p.problem);
        let base = SweepSettings {
            env: env.clone(),
            hyper: hyper.clone(),
        };
        let shield = base.hyper.check().map_err(at)?;
        let checker = SectionChecker {
            line,
            sections,
            protects,
        };
        checker.check(&base.env, &shield).map_err(at)?;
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
        let plan = HyperPlan { base, sweeps };
        plan.check_combinations(&checker)
            .map_err(|(key, p)| err(key, p))?;
        Ok(plan)
    }

    /// Every combination of swept values, validated like the overrides they stand for; the
    /// error names the swept value (one sweep) or the combination (several).
    fn check_combinations(&self, checker: &SectionChecker) -> Result<(), (String, String)> {
        if self.sweeps.is_empty() {
            return Ok(()); // the base was checked on its own
        }
        let mut seen = BTreeSet::new();
        for choice in self.product(|_| true) {
            let s = self.settings(&choice);
            let blame = |p: Problem| match self.sweeps.as_slice() {
                [one] => (
                    format!("grid.sweep.\"{}\"[{}]", one.key, choice[0].unwrap_or(0)),
                    format!("{}: {}", p.key, p.problem),
                ),
                _ => {
                    let combo: Vec<String> = self
                        .sweeps
                        .iter()
                        .zip(&choice)
                        .map(|(sw, c)| format!("{} = {}", sw.key, sw.labels[c.unwrap_or(0)]))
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
            };
            let shield = s.hyper.check().map_err(blame)?;
            // The shield per section is the expensive check: once per distinct (env, shield).
            if seen.insert(format!("{:?}{:?}", s.env, shield)) {
                checker.check(&s.env, &shield).map_err(blame)?;
            }
        }
        Ok(())
    }

    /// Index choices over the sweeps: every value where `applies(sweep)`, else the base (`None`).
    fn product(&self, applies: impl Fn(&Sweep) -> bool) -> Vec<Vec<Option<usize>>> {
        let mut out: Vec<Vec<Option<usize>>> = vec![Vec::new()];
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

    fn settings(&self, choice: &[Option<usize>]) -> SweepSettings {
        let mut s = self.base.clone();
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
    /// combination of the swept values the cell reads, in sweep order.
    pub(crate) fn cells_for(&self, algo: Algo, variant: Option<Variant>) -> Vec<SweepPoint> {
        self.product(|sw| reads_key(&sw.key, algo, variant))
            .into_iter()
            .map(|choice| {
                let s = self.settings(&choice);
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
                    hyper: s.hyper.for_cell(algo, variant, partitions),
                    env: s.env,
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
