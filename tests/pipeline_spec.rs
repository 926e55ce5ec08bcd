//! Pipeline files: every rejected spec names the file, the key and the problem; the shipped
//! pipelines validate (quick, paper).

use std::path::Path;

use ssa_drl::pipeline::Plan;

/// A valid pipeline; the cases below each break one thing in it.
const BASE: &str = r#"
name = "t"
experiment = "basic"
line = "lines/chengdu-line17.toml"
[grid]
sections = ["up-1", "down-3"]
algos = ["flat-out", "switching:900"]
seeds = [1, 2]
[budget]
episodes = 20
execution_episodes = 3
"#;

/// Where the cases pretend to live: next to the shipped line file, so `line` resolves.
const FILE: &str = "pipelines/case.toml";

fn parse(text: &str) -> Result<Plan, String> {
    Plan::parse(text, Path::new(FILE)).map_err(|e| e.to_string())
}

fn with(from: &str, to: &str) -> String {
    assert_eq!(
        BASE.matches(from).count(),
        1,
        "fixture `{from}` is not unique"
    );
    BASE.replacen(from, to, 1)
}

#[track_caller]
fn rejects(text: &str, key: &str, problem: &str) {
    let err = parse(text).expect_err("the spec must be rejected");
    assert!(err.starts_with(FILE), "no file name: {err}");
    assert!(err.contains(key), "no key `{key}`: {err}");
    assert!(err.contains(problem), "no problem `{problem}`: {err}");
}

#[test]
fn the_base_case_is_valid_and_expands_the_grid() {
    let plan = parse(BASE).unwrap();
    assert_eq!(plan.name, "t");
    assert_eq!(plan.cells.len(), 2 * 2 * 2);
    let dirs: Vec<String> = plan
        .cells
        .iter()
        .map(|c| c.config.partition_dir().display().to_string())
        .collect();
    assert_eq!(
        dirs[0],
        "experiment=basic/algo=flat-out/variant=none/section=up-1/seed=1"
    );
    assert!(plan.cells.iter().all(|c| c.config.training_episodes == 0));
    let keys: std::collections::BTreeSet<_> = plan.cells.iter().map(|c| &c.key).collect();
    assert_eq!(keys.len(), plan.cells.len(), "keys are unique per cell");
}

#[test]
fn unknown_keys_are_rejected_by_name() {
    rejects(
        &with("name = \"t\"", "name = \"t\"\ncolour = 3"),
        "colour",
        "unknown field",
    );
    rejects(
        &with("seeds = [1, 2]", "seeds = [1, 2]\nsweep = 1"),
        "sweep",
        "unknown field",
    );
    rejects(&format!("{BASE}[env]\ndx = 3.0\n"), "dx", "unknown field");
    rejects(
        &format!("{BASE}[env.reward]\nenergy = 1.0\n"),
        "energy",
        "unknown field",
    );
    rejects(
        &format!("{BASE}[budget.per_algo.flat-out]\nbudget = 1\n"),
        "budget",
        "unknown field",
    );
}

#[test]
fn missing_keys_are_named() {
    rejects(
        &with("experiment = \"basic\"\n", ""),
        "experiment",
        "missing field",
    );
    rejects(
        &with("line = \"lines/chengdu-line17.toml\"\n", ""),
        "line",
        "missing field",
    );
    rejects(&with("seeds = [1, 2]\n", ""), "seeds", "missing field");
}

#[test]
fn bad_names_and_experiment_kinds() {
    rejects(
        &with("name = \"t\"", "name = \"a/b\""),
        "name",
        "letters, digits",
    );
    rejects(
        &with("\"basic\"", "\"survey\""),
        "experiment",
        "unknown experiment kind `survey`",
    );
    // The other kinds execute trained actors: fixed policies are rejected by name.
    for kind in ["transfer", "robustness", "ablation"] {
        rejects(
            &with("\"basic\"", &format!("\"{kind}\"")),
            "grid.algos[0]",
            "`flat-out` does not learn",
        );
    }
}

/// A learning pipeline of `kind` with `extra` appended (sections up-1, down-3).
fn learned(kind: &str, variants: &str, extra: &str) -> String {
    format!(
        "experiment = \"{kind}\"\nline = \"lines/chengdu-line17.toml\"\n{extra}\n[grid]\n\
         sections = [\"up-1\", \"down-3\"]\nalgos = [\"ddpg\"]\nvariants = {variants}\n\
         seeds = [1]\n[budget]\nepisodes = 2\nexecution_episodes = 1\n"
    )
}

#[test]
fn transfer_robustness_and_ablation_keys_are_validated() {
    let ssa = "[\"ssa\"]";
    // transfer: sources exist, cover every target's direction and are not targets.
    rejects(&learned("transfer", ssa, ""), "transfer.sources", "missing");
    rejects(
        &learned("transfer", ssa, "[transfer]\nsources = [\"up-9\"]"),
        "transfer.sources[0]",
        "unknown section `up-9`",
    );
    rejects(
        &learned("transfer", ssa, "[transfer]\nsources = [\"up-8\"]"),
        "grid.sections[1]",
        "no source of the down direction",
    );
    rejects(
        &learned(
            "transfer",
            ssa,
            "[transfer]\nsources = [\"up-1\", \"down-8\"]",
        ),
        "transfer.sources[0]",
        "also a target",
    );
    let plan = parse(&learned(
        "transfer",
        ssa,
        "[transfer]\nsources = [\"up-8\", \"down-8\"]",
    ))
    .unwrap();
    let dirs: Vec<String> = plan
        .cells
        .iter()
        .map(|c| c.config.partition_dir().display().to_string())
        .collect();
    assert_eq!(
        dirs,
        [
            "experiment=transfer/algo=ddpg/variant=ssa/section=up-1/seed=1/source_section=up-8",
            "experiment=transfer/algo=ddpg/variant=ssa/section=down-3/seed=1/source_section=down-8",
        ]
    );
    // robustness: the original run plus the grid (the paper's 5 x 5 by default).
    rejects(
        &learned("robustness", ssa, "[robustness]\nepsilon_r = [0.0]"),
        "robustness.epsilon_r[0]",
        "must be in (0, 1]",
    );
    rejects(
        &learned("robustness", ssa, "[robustness]\ndelta_r = [0.2, 0.2]"),
        "robustness.delta_r[1]",
        "listed twice",
    );
    let plan = parse(&learned("robustness", ssa, "")).unwrap();
    assert_eq!(plan.cells.len(), 2 * (1 + 25));
    let plan = parse(&learned(
        "robustness",
        ssa,
        "[robustness]\nepsilon_r = [0.5]\ndelta_r = [0.1, 0.3]",
    ))
    .unwrap();
    let ends: Vec<String> = plan.cells[..3]
        .iter()
        .map(|c| {
            let d = c.config.partition_dir();
            let n = d.components().count();
            d.components()
                .skip(n - 2)
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join("/")
        })
        .collect();
    assert_eq!(
        ends,
        [
            "epsilon_r=0/delta_r=0",
            "epsilon_r=0.5/delta_r=0.1",
            "epsilon_r=0.5/delta_r=0.3"
        ]
    );
    // ablation: ssa only, known structures, all seven by default.
    rejects(
        &learned("ablation", "[\"shield\"]", ""),
        "grid.variants",
        "only the `ssa` variant",
    );
    rejects(
        &learned("ablation", ssa, "").replace("seeds", "learners = [\"wide\"]\nseeds"),
        "grid.learners[0]",
        "unknown learner structure `wide`",
    );
    assert_eq!(
        parse(&learned("ablation", ssa, "")).unwrap().cells.len(),
        2 * 7
    );
    // Keys of one kind are rejected in another.
    rejects(
        &learned("ablation", ssa, "[robustness]\nepsilon_r = [0.1]"),
        "robustness",
        "only for `experiment = \"robustness\"`",
    );
    let basic_key = with("[budget]", "[transfer]\nsources = [\"up-8\"]\n[budget]");
    rejects(
        &basic_key,
        "transfer",
        "only for `experiment = \"transfer\"`",
    );
}

#[test]
fn the_line_file_must_exist_and_be_valid() {
    rejects(
        &with("lines/chengdu-line17.toml", "lines/nowhere.toml"),
        "line",
        "cannot read",
    );
}

#[test]
fn sections_must_exist_and_not_repeat() {
    rejects(
        &with("[\"up-1\", \"down-3\"]", "[]"),
        "grid.sections",
        "the grid is empty",
    );
    rejects(
        &with("[\"up-1\", \"down-3\"]", "[\"up-1\", \"up-9\"]"),
        "grid.sections[1]",
        "unknown section `up-9`",
    );
    rejects(
        &with("[\"up-1\", \"down-3\"]", "[\"up-1\", \"up-1\"]"),
        "grid.sections[1]",
        "listed twice",
    );
}

#[test]
fn algorithms_must_be_known_valid_and_available() {
    let algos = "[\"flat-out\", \"switching:900\"]";
    rejects(&with(algos, "[]"), "grid.algos", "the grid is empty");
    rejects(
        &with(algos, "[\"ppo\"]"),
        "grid.algos[0]",
        "unknown algorithm `ppo`",
    );
    rejects(&with(algos, "[\"constant:3\"]"), "grid.algos[0]", "[-1, 1]");
    rejects(
        &with(algos, "[\"switching:x\"]"),
        "grid.algos[0]",
        "not a number",
    );
    rejects(
        &with(algos, "[\"flat-out\", \"flat-out\"]"),
        "grid.algos[1]",
        "listed twice",
    );
    // Every algorithm of the grammar has a runner now: optimal, sac and ddpg validate.
    parse(&with(algos, "[\"flat-out\", \"optimal\"]")).unwrap();
    for algo in ["sac", "ddpg"] {
        let text = with(algos, &format!("[\"{algo}\"]")).replacen(
            "seeds = [1, 2]",
            "variants = [\"ssa\"]\nseeds = [1, 2]",
            1,
        );
        let plan = parse(&text).unwrap();
        assert!(plan.cells.iter().all(|c| c.config.algo.to_string() == algo));
    }
}

#[test]
fn variants_belong_to_learning_algorithms() {
    let sac = with(
        "[\"flat-out\", \"switching:900\"]",
        "[\"flat-out\", \"sac\"]",
    );
    rejects(&sac, "grid.variants", "missing: sac and ddpg need variants");
    let variants = |v: &str| sac.replacen("seeds =", &format!("variants = {v}\nseeds ="), 1);
    rejects(&variants("[]"), "grid.variants", "the grid is empty");
    rejects(
        &variants("[\"drl\", \"ppo\"]"),
        "grid.variants[1]",
        "unknown variant `ppo`",
    );
    rejects(
        &variants("[\"drl\", \"drl\"]"),
        "grid.variants[1]",
        "listed twice",
    );
    rejects(
        &with("seeds =", "variants = [\"drl\"]\nseeds ="),
        "grid.variants",
        "only the learning algorithms",
    );
}

#[test]
fn seeds_are_non_negative_and_distinct() {
    rejects(&with("[1, 2]", "[]"), "grid.seeds", "the grid is empty");
    rejects(
        &with("[1, 2]", "[1, -2]"),
        "grid.seeds[1]",
        "must not be negative",
    );
    rejects(&with("[1, 2]", "[2, 2]"), "grid.seeds[1]", "listed twice");
}

#[test]
fn budgets_are_positive_counts() {
    rejects(
        &with("execution_episodes = 3", "execution_episodes = -1"),
        "budget.execution_episodes",
        "-1 must be at least 1",
    );
    rejects(
        &with("execution_episodes = 3", "execution_episodes = 0"),
        "budget.execution_episodes",
        "0 must be at least 1",
    );
    let sac = with("[\"flat-out\", \"switching:900\"]", "[\"sac\"]").replacen(
        "seeds =",
        "variants = [\"drl\"]\nseeds =",
        1,
    );
    rejects(
        &sac.replacen("episodes = 20", "episodes = -5", 1),
        "budget.episodes",
        "-5 must be at least 1",
    );
    rejects(
        &sac.replacen("episodes = 20\n", "", 1),
        "budget.episodes",
        "`sac` trains and needs a number of training episodes",
    );
    rejects(
        &format!("{BASE}[budget.per_algo.ddpg]\nepisodes = 400\n"),
        "budget.per_algo.ddpg",
        "not in grid.algos",
    );
    rejects(
        &format!("{BASE}[budget.per_algo.flat-out]\nepisodes = 4\n"),
        "budget.per_algo.flat-out.episodes",
        "does not train",
    );
    rejects(
        &format!("{BASE}[budget.per_algo.flat-out]\nexecution_episodes = -4\n"),
        "budget.per_algo.flat-out.execution_episodes",
        "-4 must be at least 1",
    );
    let plan = parse(&format!(
        "{BASE}[budget.per_algo.\"switching:900\"]\nexecution_episodes = 7\n"
    ))
    .unwrap();
    let sw = plan
        .cells
        .iter()
        .find(|c| c.config.algo.to_string() == "switching:900");
    assert_eq!(sw.unwrap().config.execution_episodes, 7);
}

#[test]
fn env_overrides_are_checked_against_every_section() {
    rejects(
        &format!("{BASE}[env]\ndx_m = -1.0\n"),
        "env.dx_m",
        "must be positive",
    );
    rejects(
        &format!("{BASE}[env]\ncoast_band = 1.5\n"),
        "env.coast_band",
        "[0, 1)",
    );
    rejects(
        &format!("{BASE}[env.reward]\ntraction_energy = -3.0\n"),
        "env.reward.traction_energy",
        "non-negative",
    );
    rejects(
        &format!("{BASE}[env]\nmax_steps = 0\n"),
        "env.max_steps",
        "at least 1",
    );
    let plan = parse(&format!("{BASE}[env]\ncoast_band = 0.05\n")).unwrap();
    assert!(plan.cells.iter().all(|c| c.config.env.coast_band == 0.05));
    assert!(plan.cells[0].config_toml.contains("coast_band = 0.05"));
}

#[test]
fn quick_pipeline_is_valid() {
    let plan = Plan::load(Path::new("pipelines/quick.toml")).unwrap();
    assert_eq!(plan.name, "quick");
    assert_eq!(plan.cells.len(), 2 * (2 * 3 + 2));
}

#[test]
fn paper_pipeline_is_the_full_grid() {
    let plan = Plan::load(Path::new("pipelines/paper.toml")).unwrap();
    // 16 section-directions x {SAC, DDPG} x {drl, shield, ssa} x 5 seeds.
    assert_eq!(plan.cells.len(), 16 * 2 * 3 * 5);
    for c in &plan.cells {
        let want = if c.config.algo.to_string() == "ddpg" {
            400
        } else {
            500
        };
        assert_eq!(c.config.training_episodes, want);
        assert_eq!(c.config.execution_episodes, 10);
    }
}

#[test]
fn evidence_pipeline_is_valid() {
    let plan = Plan::load(Path::new("pipelines/evidence.toml")).unwrap();
    assert_eq!(plan.cells.len(), 2 * 2 * 3 * 3);
}

#[test]
fn experiment_pipelines_are_the_papers_grids() {
    let transfer = Plan::load(Path::new("pipelines/transfer.toml")).unwrap();
    assert_eq!(transfer.cells.len(), 14 * 2);
    for c in &transfer.cells {
        let source = c.config.params.source_section.as_deref().unwrap();
        let dir = c.config.section.split('-').next().unwrap();
        assert_eq!(source, format!("{dir}-8"));
    }
    let robustness = Plan::load(Path::new("pipelines/robustness.toml")).unwrap();
    assert_eq!(robustness.cells.len(), 2 * 2 * (1 + 25));
    let ablation = Plan::load(Path::new("pipelines/ablation.toml")).unwrap();
    assert_eq!(ablation.cells.len(), 2 * 2 * 7);
    for plan in [&transfer, &robustness, &ablation] {
        assert!(plan.cells.iter().all(|c| c.config.execution_episodes == 10));
    }
}
