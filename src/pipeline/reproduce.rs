//! The paper's whole evaluation (section IV) as one sequence of pipelines sharing one results
//! tree: the basic simulation (`table4`, `tablecompare` and the basic figures), transferability
//! (`table5`), robustness (`fig:robustnessv`) and the additional-learner structures
//! (`fig:Adexp`), in that order. A profile names the four pipeline files; the cells are ordinary
//! pipeline cells (resume, shards, Ctrl-C as in `run`), and the experiment is a hive partition,
//! so one report reads the whole tree.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::spec::Plan;
use super::PipelineError;
use crate::results::write_text_atomic;

/// The state file at the top of a reproduce-all results tree.
pub const MARKER_FILE: &str = "_reproduce.toml";

/// How much of the paper's budget to spend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Profile {
    /// Every experiment at a reduced budget (all 16 section-directions, one seed, a few
    /// episodes): minutes on 2 cores; exercises the whole evaluation, trains no good policy.
    Quick,
    /// The paper's grid and budget: 5 seeds, 500 SAC / 400 DDPG training episodes, 10 execution
    /// episodes, every section-direction.
    Paper,
}

impl Profile {
    pub fn as_str(self) -> &'static str {
        match self {
            Profile::Quick => "quick",
            Profile::Paper => "paper",
        }
    }

    /// The profile's pipeline files relative to the pipelines folder, in run order.
    pub fn pipelines(self) -> [&'static str; 4] {
        match self {
            Profile::Quick => [
                "reproduce-quick/basic.toml",
                "reproduce-quick/transfer.toml",
                "reproduce-quick/robustness.toml",
                "reproduce-quick/ablation.toml",
            ],
            Profile::Paper => [
                "paper.toml",
                "transfer.toml",
                "robustness.toml",
                "ablation.toml",
            ],
        }
    }

    /// Every pipeline of the profile, validated before anything runs.
    pub fn load(self, pipelines_dir: &Path) -> Result<Vec<(PathBuf, Plan)>, PipelineError> {
        self.pipelines()
            .iter()
            .map(|file| {
                let path = pipelines_dir.join(file);
                Plan::load(&path).map(|plan| (path, plan))
            })
            .collect()
    }
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What [`MARKER_FILE`] records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Marker {
    pub profile: String,
    pub crate_version: String,
}

/// Claims `results` for `profile`: a tree another profile made is an error (its cells would be
/// mixed into this profile's tables); a tree from another crate version is a note, since its
/// cells' keys differ and they rerun. Returns that note, if any.
pub fn claim(results: &Path, profile: Profile) -> Result<Option<String>, PipelineError> {
    let path = results.join(MARKER_FILE);
    let version = super::cell::CODE_VERSION;
    let mut note = None;
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(|source| PipelineError::Io {
            file: path.clone(),
            source,
        })?;
        let found: Marker = toml::from_str(&text).map_err(|e| PipelineError::Parse {
            file: path.clone(),
            message: e.to_string().trim_end().to_string(),
        })?;
        if found.profile != profile.as_str() {
            return Err(PipelineError::Invalid {
                file: path,
                key: "profile".into(),
                problem: format!(
                    "this results folder holds profile `{}`, not `{profile}`: pass another \
                     --results or --profile {}",
                    found.profile, found.profile
                ),
            });
        }
        if found.crate_version != version {
            note = Some(format!(
                "{}: made by ssa-drl {}, this is {version}: its cells rerun",
                path.display(),
                found.crate_version
            ));
        }
    }
    let marker = Marker {
        profile: profile.as_str().into(),
        crate_version: version.into(),
    };
    std::fs::create_dir_all(results).map_err(|source| PipelineError::Io {
        file: results.to_path_buf(),
        source,
    })?;
    write_text_atomic(&path, &toml::to_string(&marker).expect("plain TOML data"))?;
    Ok(note)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipelines_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines")
    }

    #[test]
    fn both_profiles_load_one_pipeline_per_experiment_in_order() {
        for profile in [Profile::Quick, Profile::Paper] {
            let plans = profile.load(&pipelines_dir()).unwrap();
            let kinds: Vec<&str> = plans
                .iter()
                .map(|(_, p)| p.cells[0].config.experiment.as_str())
                .collect();
            assert_eq!(
                kinds,
                ["basic", "transfer", "robustness", "ablation"],
                "{profile}"
            );
        }
    }

    #[test]
    fn the_paper_profile_is_the_papers_grid() {
        let plans = Profile::Paper.load(&pipelines_dir()).unwrap();
        let basic = &plans[0].1;
        // 16 section-directions x {SAC, DDPG} x {drl, shield, ssa} x 5 seeds.
        assert_eq!(basic.cells.len(), 16 * 2 * 3 * 5);
        for cell in &basic.cells {
            let c = &cell.config;
            let episodes = if c.algo.to_string() == "ddpg" {
                400
            } else {
                500
            };
            assert_eq!((c.training_episodes, c.execution_episodes), (episodes, 10));
        }
    }

    #[test]
    fn a_tree_of_another_profile_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("ssa-drl-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(claim(&dir, Profile::Quick).unwrap(), None);
        assert_eq!(claim(&dir, Profile::Quick).unwrap(), None);
        let e = claim(&dir, Profile::Paper).unwrap_err().to_string();
        assert!(
            e.contains("_reproduce.toml") && e.contains("profile `quick`"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
