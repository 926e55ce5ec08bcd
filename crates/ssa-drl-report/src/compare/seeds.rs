//! Per-seed statistics of the `paper-vs-ours` tables: each seed's episodes reduced to one value
//! first (execution episodes of a deterministic policy on the deterministic environment are
//! identical copies), then mean ± std (ddof 1) over the seeds ([`SeedValues`]).

use std::collections::BTreeMap;

use polars::prelude::*;

use super::{polars_err, NOT_RUN};
use crate::load::{f64s, strs};
use crate::stats::mean_std;
use crate::ReportError;

/// One value per seed (in seed order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SeedValues(pub Vec<f64>);

impl SeedValues {
    pub fn n(&self) -> usize {
        self.0.len()
    }

    pub fn mean(&self) -> Option<f64> {
        mean_std(&self.0).map(|(m, _)| m)
    }

    /// Sample std over seeds; None for fewer than two.
    pub fn std(&self) -> Option<f64> {
        (self.n() >= 2).then(|| mean_std(&self.0).map(|(_, s)| s))?
    }

    pub fn max(&self) -> Option<f64> {
        self.0.iter().copied().reduce(f64::max)
    }

    pub fn min(&self) -> Option<f64> {
        self.0.iter().copied().reduce(f64::min)
    }

    pub fn sum(&self) -> f64 {
        self.0.iter().sum()
    }

    /// `mean ± std` over seeds, the value alone for one seed, `not run` for none.
    pub fn fmt(&self) -> String {
        match (self.mean(), self.std()) {
            (Some(m), Some(s)) => format!("{m:.2} ± {s:.2}"),
            (Some(m), None) => format!("{m:.2}"),
            _ => NOT_RUN.into(),
        }
    }

    /// Two standard errors of the difference of two means (None below two seeds on a side).
    pub(super) fn two_se(&self, other: &SeedValues) -> Option<f64> {
        let (s1, s2) = (self.std()?, other.std()?);
        Some(2.0 * (s1 * s1 / self.n() as f64 + s2 * s2 / other.n() as f64).sqrt())
    }
}

/// Seed values per key (e.g. section, algo, variant).
pub(super) type Keyed = BTreeMap<Vec<String>, SeedValues>;

/// How a seed's episodes (or steps) become its one value.
#[derive(Debug, Clone, Copy)]
pub(super) enum Agg {
    Mean,
    Sum,
    Min,
    Max,
}

/// `agg` of `value` per (keys, seed), then the seeds' values per key (seed order).
pub(super) fn per_seed(
    df: &DataFrame,
    keys: &[&str],
    value: &str,
    agg: Agg,
    what: &str,
) -> Result<Keyed, ReportError> {
    let schema = df.schema();
    if df.height() == 0
        || !schema.contains(value)
        || !schema.contains("seed")
        || keys.iter().any(|k| !schema.contains(k))
    {
        return Ok(Keyed::new());
    }
    let x = col(value).cast(DataType::Float64);
    let e = match agg {
        Agg::Mean => x.mean(),
        Agg::Sum => x.sum(),
        Agg::Min => x.min(),
        Agg::Max => x.max(),
    };
    let mut by: Vec<Expr> = keys.iter().map(|k| col(*k)).collect();
    by.push(col("seed"));
    let g = df
        .clone()
        .lazy()
        .group_by(by)
        .agg([e.alias("__v")])
        .collect()
        .map_err(polars_err(what))?;
    let key_cols: Vec<Vec<String>> = keys
        .iter()
        .map(|k| strs(&g, k).unwrap_or_default())
        .collect();
    let seeds = f64s(&g, "seed").unwrap_or_default();
    let values = f64s(&g, "__v").unwrap_or_default();
    let mut by_seed: BTreeMap<Vec<String>, Vec<(f64, f64)>> = BTreeMap::new();
    for i in 0..g.height() {
        let key = key_cols.iter().map(|c| c[i].clone()).collect();
        by_seed.entry(key).or_default().push((seeds[i], values[i]));
    }
    Ok(by_seed
        .into_iter()
        .map(|(k, mut v)| {
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            (k, SeedValues(v.into_iter().map(|(_, x)| x).collect()))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_values_format_and_spread() {
        let v = SeedValues(vec![1.0, 3.0]);
        assert_eq!(v.fmt(), "2.00 ± 1.41");
        assert_eq!(SeedValues(vec![2.5]).fmt(), "2.50");
        assert_eq!(SeedValues(vec![]).fmt(), NOT_RUN);
        assert_eq!(SeedValues(vec![2.5]).std(), None);
    }
}
