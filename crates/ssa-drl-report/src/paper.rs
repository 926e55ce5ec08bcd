//! The paper's published results (`data/paper-results.toml`, compiled in): table4, tablecompare,
//! table5, the robustness and additional-learner statements and the claims the `paper-vs-ours`
//! tables give verdicts on, each under the `\label` it comes from. Only transcribed numbers live
//! here; what the report computes from them is in [`crate::compare`].

use std::collections::BTreeMap;
use std::sync::OnceLock;

use serde::Deserialize;

/// The data file, as shipped.
pub const PAPER_RESULTS_TOML: &str = include_str!("../data/paper-results.toml");

/// The sixteen section-directions of the paper, in its order (section number, up before down).
pub const SECTIONS: [&str; 16] = [
    "up-1", "down-1", "up-2", "down-2", "up-3", "down-3", "up-4", "down-4", "up-5", "down-5",
    "up-6", "down-6", "up-7", "down-7", "up-8", "down-8",
];

/// The basic algorithms of the paper, as the results' `algo` partition names them.
pub const ALGOS: [&str; 2] = ["sac", "ddpg"];

/// The training and execution phases, as the results' `phase` column names them.
pub const PHASES: [&str; 2] = ["training", "execution"];

/// Every claim id the report gives a verdict on ([`crate::compare`] knows these and no other).
pub const CLAIM_IDS: [&str; 11] = [
    "zero-overspeed",
    "fewer-protects",
    "max-decline",
    "least-decline",
    "shield-above-ssa-any-algo",
    "schedule-margin",
    "traction-energy",
    "transferability",
    "noise-test",
    "robustness-pcc",
    "additional-learner",
];

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperResults {
    pub format: u32,
    pub setup: Setup,
    pub table4: Table4,
    pub tablecompare: TableCompare,
    pub table5: Table5,
    pub robustness: Robustness,
    pub ablation: Ablation,
    pub claims: Vec<Claim>,
    pub notes: Notes,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setup {
    pub label: String,
    pub seeds: u32,
    pub training_episodes: BTreeMap<String, u32>,
    pub execution_episodes: u32,
    pub schedule_margin_s: f64,
    pub schedule_margin_label: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table4 {
    pub label: String,
    pub caption: String,
    pub rows: Vec<Table4Row>,
}

/// A section-direction of table4: the plan's time and recorded energy, and per algorithm the
/// SSA variant's simulated time, energy (ave ± std) and overspeed count.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table4Row {
    pub section: String,
    /// "Time(s)": the operation plan's scheduled running time.
    pub time_s: f64,
    /// "Energy(kW·h)": the recorded run's traction energy.
    pub energy_kwh: f64,
    pub sac: Table4Algo,
    pub ddpg: Table4Algo,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table4Algo {
    pub time_mean_s: f64,
    pub time_std_s: f64,
    pub energy_mean_kwh: f64,
    pub energy_std_kwh: f64,
    pub overspeed: u32,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableCompare {
    pub label: String,
    pub caption: String,
    pub formula: String,
    pub rows: Vec<TableCompareRow>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableCompareRow {
    pub section: String,
    pub phase: String,
    pub sac: ProtectPair,
    pub ddpg: ProtectPair,
}

/// Mean protect times of SSA-DRL and Shield-DRL and the published comparison (%).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtectPair {
    pub ssa: f64,
    pub shield: f64,
    pub comparison_percent: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table5 {
    pub label: String,
    pub caption: String,
    pub transferable: Vec<String>,
    pub rows: Vec<Table5Row>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table5Row {
    pub section: String,
    pub source_section: String,
    pub algo: String,
    pub time_s: f64,
    pub real_energy_kwh: f64,
    pub protect_counts: f64,
    pub noise_test: f64,
    pub maximum_step: u32,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    pub algo: String,
    pub section: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robustness {
    pub label: String,
    pub epsilon_r: Vec<f64>,
    pub delta_r: Vec<f64>,
    pub runs: Vec<Run>,
    /// Lower bounds of the PCC per quantity (`speed`, `action`, `acceleration`).
    pub pcc_above: BTreeMap<String, f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ablation {
    pub label: String,
    pub learners: Vec<String>,
    pub runs: Vec<Run>,
    /// Structures whose speed profile differs much from the others, per algorithm.
    pub differing: BTreeMap<String, u32>,
    pub differing_named: BTreeMap<String, Vec<String>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    pub id: String,
    pub label: String,
    pub quote: String,
    #[serde(default)]
    pub values: BTreeMap<String, f64>,
    #[serde(default)]
    pub exceptions: Vec<SectionPhase>,
}

#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SectionPhase {
    pub section: String,
    pub phase: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Notes {
    pub inconsistent_comparisons: Vec<Inconsistent>,
    pub shield_above_exception: String,
    pub table4_repeats: Vec<String>,
}

/// A published comparison (%) that its own row's protect times do not give.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inconsistent {
    pub section: String,
    pub phase: String,
    pub algo: String,
    pub published: f64,
    pub recomputed: f64,
}

/// What is wrong with a data file: the key and the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("paper results: {key}: {problem}")]
pub struct PaperDataError {
    pub key: String,
    pub problem: String,
}

impl PaperResults {
    /// The shipped data, parsed and checked once (a defect is a bug of this crate: the tests
    /// parse the same text).
    pub fn shipped() -> &'static PaperResults {
        static DATA: OnceLock<PaperResults> = OnceLock::new();
        DATA.get_or_init(|| {
            PaperResults::parse(PAPER_RESULTS_TOML)
                .unwrap_or_else(|e| panic!("data/paper-results.toml: {e}"))
        })
    }

    /// Parses and checks a data file: every section-direction in table4 and tablecompare (both
    /// phases), table5's sections 1-7, known claim ids only and each once, finite numbers.
    pub fn parse(text: &str) -> Result<PaperResults, PaperDataError> {
        let data: PaperResults = toml::from_str(text).map_err(|e| PaperDataError {
            key: "(file)".into(),
            problem: e.to_string(),
        })?;
        data.check()?;
        Ok(data)
    }

    fn check(&self) -> Result<(), PaperDataError> {
        let err = |key: &str, problem: String| PaperDataError {
            key: key.into(),
            problem,
        };
        if self.format != 1 {
            return Err(err(
                "format",
                format!("{} (this build reads 1)", self.format),
            ));
        }
        let t4: Vec<&str> = self
            .table4
            .rows
            .iter()
            .map(|r| r.section.as_str())
            .collect();
        if t4 != SECTIONS {
            return Err(err(
                "table4.rows",
                format!("sections {t4:?}, expected {SECTIONS:?} in that order"),
            ));
        }
        for r in &self.table4.rows {
            let nums = [
                r.time_s,
                r.energy_kwh,
                r.sac.time_mean_s,
                r.sac.time_std_s,
                r.sac.energy_mean_kwh,
                r.sac.energy_std_kwh,
                r.ddpg.time_mean_s,
                r.ddpg.time_std_s,
                r.ddpg.energy_mean_kwh,
                r.ddpg.energy_std_kwh,
            ];
            if nums.iter().any(|v| !v.is_finite() || *v < 0.0) {
                return Err(err(
                    "table4.rows",
                    format!("{}: a number is negative or not finite", r.section),
                ));
            }
        }
        let tc: Vec<(&str, &str)> = self
            .tablecompare
            .rows
            .iter()
            .map(|r| (r.section.as_str(), r.phase.as_str()))
            .collect();
        let expected: Vec<(&str, &str)> = SECTIONS
            .iter()
            .flat_map(|s| PHASES.iter().map(move |p| (*s, *p)))
            .collect();
        if tc != expected {
            return Err(err(
                "tablecompare.rows",
                format!("(section, phase) {tc:?}, expected every section, training then execution"),
            ));
        }
        for r in &self.tablecompare.rows {
            for p in [r.sac, r.ddpg] {
                if [p.ssa, p.shield, p.comparison_percent]
                    .iter()
                    .any(|v| !v.is_finite() || *v < 0.0)
                {
                    return Err(err(
                        "tablecompare.rows",
                        format!(
                            "{} {}: a number is negative or not finite",
                            r.section, r.phase
                        ),
                    ));
                }
            }
        }
        let t5: Vec<&str> = self
            .table5
            .rows
            .iter()
            .map(|r| r.section.as_str())
            .collect();
        let seven: Vec<&str> = SECTIONS
            .iter()
            .copied()
            .filter(|s| !s.ends_with("-8"))
            .collect();
        if t5 != seven {
            return Err(err(
                "table5.rows",
                format!("sections {t5:?}, expected {seven:?}"),
            ));
        }
        for r in &self.table5.rows {
            let dir = r.section.split('-').next().unwrap_or("");
            if r.source_section != format!("{dir}-8") || !ALGOS.contains(&r.algo.as_str()) {
                return Err(err(
                    "table5.rows",
                    format!(
                        "{}: source {} / algo {}: expected {dir}-8 and sac or ddpg",
                        r.section, r.source_section, r.algo
                    ),
                ));
            }
        }
        for s in &self.table5.transferable {
            if !t5.contains(&s.as_str()) {
                return Err(err(
                    "table5.transferable",
                    format!("{s} is not a row of table5"),
                ));
            }
        }
        let ids: Vec<&str> = self.claims.iter().map(|c| c.id.as_str()).collect();
        if ids != CLAIM_IDS {
            return Err(err(
                "claims",
                format!("ids {ids:?}, expected {CLAIM_IDS:?} in that order"),
            ));
        }
        for q in ["speed", "action", "acceleration"] {
            if !self.robustness.pcc_above.contains_key(q) {
                return Err(err("robustness.pcc_above", format!("no `{q}`")));
            }
        }
        for a in ALGOS {
            if !self.ablation.differing.contains_key(a) {
                return Err(err("ablation.differing", format!("no `{a}`")));
            }
        }
        Ok(())
    }

    pub fn claim(&self, id: &str) -> &Claim {
        self.claims
            .iter()
            .find(|c| c.id == id)
            .unwrap_or_else(|| panic!("claim `{id}` is checked present by `parse`"))
    }

    pub fn table4_row(&self, section: &str) -> Option<&Table4Row> {
        self.table4.rows.iter().find(|r| r.section == section)
    }

    pub fn tablecompare_row(&self, section: &str, phase: &str) -> Option<&TableCompareRow> {
        self.tablecompare
            .rows
            .iter()
            .find(|r| r.section == section && r.phase == phase)
    }

    pub fn table5_row(&self, section: &str) -> Option<&Table5Row> {
        self.table5.rows.iter().find(|r| r.section == section)
    }
}

impl Table4Row {
    pub fn algo(&self, algo: &str) -> Option<&Table4Algo> {
        match algo {
            "sac" => Some(&self.sac),
            "ddpg" => Some(&self.ddpg),
            _ => None,
        }
    }
}

impl TableCompareRow {
    pub fn algo(&self, algo: &str) -> Option<&ProtectPair> {
        match algo {
            "sac" => Some(&self.sac),
            "ddpg" => Some(&self.ddpg),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::decline_percent;

    #[test]
    fn shipped_data_is_complete() {
        let p = PaperResults::shipped();
        assert_eq!(p.table4.rows.len(), 16);
        assert_eq!(p.tablecompare.rows.len(), 32);
        assert_eq!(p.table5.rows.len(), 14);
        assert_eq!(p.claims.len(), CLAIM_IDS.len());
        // 16 section-directions x 2 algorithms in table4, x 2 phases in tablecompare.
        let cells = SECTIONS
            .iter()
            .flat_map(|s| ALGOS.iter().map(move |a| (s, a)))
            .filter(|(s, a)| p.table4_row(s).and_then(|r| r.algo(a)).is_some())
            .count();
        assert_eq!(cells, 32);
        assert_eq!(p.table4.label, "table4");
        assert_eq!(p.tablecompare.label, "tablecompare");
        assert_eq!(p.table5.label, "table5");
        assert_eq!(p.robustness.label, "fig:robustnessv");
        assert_eq!(p.ablation.label, "fig:Adexp");
        // The paper's table4 reports no overspeed at all.
        assert!(p
            .table4
            .rows
            .iter()
            .all(|r| r.sac.overspeed == 0 && r.ddpg.overspeed == 0));
        // Spot checks, one per table, read off the .tex by eye.
        let up1 = p.table4_row("up-1").unwrap();
        assert_eq!(
            (up1.time_s, up1.sac.time_mean_s, up1.sac.time_std_s),
            (86.0, 135.66, 57.9)
        );
        let d6 = p.tablecompare_row("down-6", "execution").unwrap();
        assert_eq!(
            (d6.ddpg.ssa, d6.ddpg.shield, d6.ddpg.comparison_percent),
            (18.6, 18.8, 1.06)
        );
        assert_eq!(p.table5_row("up-3").unwrap().time_s, 1146.95);
    }

    #[test]
    fn bad_files_are_rejected_with_the_key() {
        let text = PAPER_RESULTS_TOML.replacen("section = \"down-3\"", "section = \"down-9\"", 1);
        let e = PaperResults::parse(&text).unwrap_err();
        assert_eq!(e.key, "table4.rows", "{e}");
        let text = PAPER_RESULTS_TOML.replacen("id = \"noise-test\"", "id = \"noise\"", 1);
        assert_eq!(PaperResults::parse(&text).unwrap_err().key, "claims");
        let text = PAPER_RESULTS_TOML.replacen("format = 1", "format = 1\nextra = 2", 1);
        assert_eq!(PaperResults::parse(&text).unwrap_err().key, "(file)");
    }

    /// The published Comparison(%) agrees with its row's protect times within their rounding,
    /// except the cells `[notes]` lists (and those do disagree).
    #[test]
    fn published_comparisons_agree_with_their_protect_times_except_the_noted_ones() {
        let p = PaperResults::shipped();
        let mut off = Vec::new();
        for r in &p.tablecompare.rows {
            for algo in ALGOS {
                let pair = r.algo(algo).unwrap();
                // Protect times are printed to 0.01 (a few to 0.1): allow 0.05 either way.
                let range: Vec<f64> = [-0.05, 0.05]
                    .iter()
                    .flat_map(|a| [-0.05, 0.05].map(|b| (a, b)))
                    .map(|(a, b)| {
                        // Protect times are never negative: 0.00 stays at 0 or above.
                        decline_percent((pair.ssa + a).max(0.0), pair.shield + b)
                            .unwrap()
                            .abs()
                    })
                    .collect();
                let lo = range.iter().copied().fold(f64::INFINITY, f64::min) - 0.01;
                let hi = range.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.01;
                if !(lo..=hi).contains(&pair.comparison_percent) {
                    off.push((r.section.clone(), r.phase.clone(), algo.to_string()));
                }
            }
        }
        let noted: Vec<(String, String, String)> = p
            .notes
            .inconsistent_comparisons
            .iter()
            .map(|n| (n.section.clone(), n.phase.clone(), n.algo.clone()))
            .collect();
        let mut sorted_off = off.clone();
        sorted_off.sort();
        let mut sorted_noted = noted.clone();
        sorted_noted.sort();
        assert_eq!(sorted_off, sorted_noted);
        for n in &p.notes.inconsistent_comparisons {
            let pair = *p
                .tablecompare_row(&n.section, &n.phase)
                .unwrap()
                .algo(&n.algo)
                .unwrap();
            assert_eq!(pair.comparison_percent, n.published);
            let re = decline_percent(pair.ssa, pair.shield).unwrap().abs();
            assert!((re - n.recomputed).abs() < 0.006, "{n:?}: {re}");
        }
    }
}
