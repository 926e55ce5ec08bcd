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

/// Each cell's results folder, relative to the results root, in the plan's order.
fn partition_dirs(plan: &Plan) -> Vec<String> {
    let dirs = plan.cells.iter().map(|c| c.config.partition_dir());
    dirs.map(|d| d.display().to_string()).collect()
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
    let dirs = partition_dirs(&plan);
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
        &with("seeds = [1, 2]", "seeds = [1, 2]\nsweeps = 1"),
        "sweeps",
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
    let dirs = partition_dirs(&plan);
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

/// A valid pipeline with learning algorithms (shielded variants too); the hyperparameter cases
/// below add sections to it.
const LEARNED: &str = r#"
name = "h"
experiment = "basic"
line = "lines/chengdu-line17.toml"
[grid]
sections = ["up-1", "down-3"]
algos = ["sac", "ddpg", "flat-out"]
variants = ["drl", "shield", "ssa"]
seeds = [1]
[budget]
episodes = 2
execution_episodes = 1
"#;

fn with_hyper(extra: &str) -> String {
    format!("{LEARNED}{extra}\n")
}

/// `LEARNED` with `lines` inserted under `[grid]` (a `[grid.sweep]` table must come after it).
fn swept(lines: &str) -> String {
    with_hyper(&format!("[grid.sweep]\n{lines}"))
}

#[test]
fn every_hyperparameter_section_rejects_bad_values_by_key() {
    let cases = [
        (
            "[sac]\nactor_lr = -1e-5",
            "sac.actor_lr",
            "positive learning rate",
        ),
        ("[sac]\nq_lr = 0.0", "sac.q_lr", "positive learning rate"),
        ("[sac]\ngamma = 1.5", "sac.gamma", "[0, 1]"),
        ("[sac]\nalpha = -0.2", "sac.alpha", "non-negative"),
        (
            "[sac]\nauto_alpha = true\nalpha_lr = 0.0",
            "sac.alpha_lr",
            "positive",
        ),
        ("[ddpg]\nhidden = [256, 0]", "ddpg.hidden[1]", "at least 1"),
        ("[ddpg]\ntau = 0.0", "ddpg.tau", "(0, 1]"),
        (
            "[ddpg]\nnoise = \"pink\"",
            "ddpg.noise",
            "unknown variant `pink`, expected `ou` or `gaussian`",
        ),
        ("[ddpg]\nou_dt = 0.0", "ddpg.ou_dt", "must be positive"),
        (
            "[training]\nbatch_size = 0",
            "training.batch_size",
            "at least 1",
        ),
        ("[training]\nt_up = 0", "training.t_up", "at least 1"),
        (
            "[training]\nbackend = \"jax\"",
            "training.backend",
            "unknown backend `jax` (one of: ndarray, tch-cpu, tch-cuda)",
        ),
        (
            "[training]\nwarmup_steps = -5",
            "training.warmup_steps",
            "negative",
        ),
        (
            "[training]\nreplay_capacity = -1",
            "training.replay_capacity",
            "at least 1",
        ),
        (
            "[training]\noverspeed_penalty = -10.0",
            "training.overspeed_penalty",
            "non-negative",
        ),
        (
            "[training]\nwarmup_max_share = 2.0",
            "training.warmup_max_share",
            "[0, 1]",
        ),
        ("[ssa]\ntree_width = 0", "ssa.tree_width", "at least 1"),
        ("[ssa]\ntree_discount = -0.1", "ssa.tree_discount", "[0, 1]"),
        (
            "[ssa]\ntree_depth = \"deep\"",
            "ssa.tree_depth",
            "unknown variant `deep`, expected `next-update` or `fixed`",
        ),
        (
            "[ssa]\ntree_depth = \"fixed\"\ntree_levels = 40",
            "ssa.tree_levels",
            "leaves per candidate",
        ),
        (
            "[ssa]\nactor_hidden = [64, -1]",
            "ssa.actor_hidden[1]",
            "at least 1",
        ),
        (
            "[ssa]\nactor_lr_factor = 0.0",
            "ssa.actor_lr_factor",
            "positive",
        ),
        (
            "[ssa]\nbest_trajectories = 0",
            "ssa.best_trajectories",
            "at least 1",
        ),
        (
            "[ssa]\nbc_batch_trajectories = 30",
            "ssa.bc_batch_trajectories",
            "1..=capacity",
        ),
        ("[ssa]\nepsilon_hat = 0.0", "ssa.epsilon_hat", "positive"),
        (
            "[ssa]\ndeploy_rule = \"always\"",
            "ssa.deploy_rule",
            "unknown variant `always`, expected `beats-actor` or `epsilon-hat`",
        ),
        (
            "[ssa]\ndemonstration = \"expert\"",
            "ssa.demonstration",
            "unknown variant `expert`, expected `none` or `optimal`",
        ),
        (
            "[ssa]\ndemonstration_copies = 21",
            "ssa.demonstration_copies",
            "more than D-hat holds (ssa.best_trajectories = 20)",
        ),
        (
            "[ssa]\ndemonstration_spread_s = 4.0\ndemonstration_copies = 5",
            "ssa.demonstration_spread_s",
            "needs ssa.demonstration = \"optimal\"",
        ),
        (
            "[ssa]\ndemonstration = \"optimal\"\ndemonstration_spread_s = 4.0",
            "ssa.demonstration_spread_s",
            "needs ssa.demonstration_copies >= 2",
        ),
        (
            "[ssa]\ndemonstration = \"optimal\"\ndemonstration_copies = 5\ndemonstration_spread_s = -1.0",
            "ssa.demonstration_spread_s",
            "-1",
        ),
        (
            "[ssa]\ndemonstration_noise = 0.1\ndemonstration_copies = 5",
            "ssa.demonstration_noise",
            "needs ssa.demonstration = \"optimal\"",
        ),
        (
            "[ssa]\ndemonstration = \"optimal\"\ndemonstration_noise = 0.1",
            "ssa.demonstration_noise",
            "needs ssa.demonstration_copies >= 2",
        ),
        (
            "[ssa]\ndemonstration = \"optimal\"\ndemonstration_copies = 5\ndemonstration_noise = 0.1\ndemonstration_spread_s = 2.0",
            "ssa.demonstration_noise",
            "choose one",
        ),
        (
            "[ssa]\ndemonstration_kept = true",
            "ssa.demonstration_kept",
            "needs ssa.demonstration = \"optimal\"",
        ),
        (
            "[ssa]\ndemonstration = \"optimal\"\ndemonstration_copies = 5\ndemonstration_expert = \"on-time-interpolated\"",
            "ssa.demonstration_expert",
            "needs ssa.demonstration_noise > 0",
        ),
        (
            "[ssa]\ndemonstration_expert = \"punctual\"",
            "ssa.demonstration_expert",
            "unknown variant `punctual`, expected one of `feedback`, `on-time`, `on-time-interpolated`",
        ),
        (
            "[shield]\naction_levels = 1",
            "shield.action_levels",
            "at least 2",
        ),
        (
            "[shield]\nreplacement = \"nearest\"",
            "shield.replacement",
            "unknown variant `nearest`, expected `closest` or `witness`",
        ),
    ];
    for (extra, key, problem) in cases {
        rejects(&with_hyper(extra), key, problem);
    }
    for section in ["shield", "ddpg", "sac", "training", "ssa"] {
        rejects(
            &with_hyper(&format!("[{section}]\ncolour = 3")),
            "colour",
            "unknown field",
        );
    }
}

#[test]
fn a_bad_shield_spec_is_a_validation_error_with_its_position() {
    rejects(
        &with_hyper("[shield]\nspec = \"G(within_limit\""),
        "shield.spec",
        "column",
    );
    rejects(
        &with_hyper("[shield]\nspec = \"G(within_limit) & G(fast)\""),
        "shield.spec",
        "fast",
    );
    rejects(
        &with_hyper("[shield]\nspec = \"G(within_limit) & F(stopped)\""),
        "shield.spec",
        "safety fragment",
    );
    let err = parse(&with_hyper(
        "[shield]\nspec = \"G(within_limit) & F(stopped)\"",
    ))
    .unwrap_err();
    assert!(err.contains("column 19"), "the position of F: {err}");
}

#[test]
fn overrides_reach_only_the_cells_that_read_them() {
    let plan = parse(&with_hyper(
        "[sac]\nactor_lr = 3e-5\n[shield]\nspec = \"G(within_limit) & G(above_floor | stopped)\"",
    ))
    .unwrap();
    assert_eq!(plan.cells.len(), 2 * (2 * 3 + 1));
    for cell in &plan.cells {
        let toml = &cell.config_toml;
        let (algo, variant) = (cell.config.algo.to_string(), cell.config.variant_name());
        assert_eq!(toml.contains("[hyper.sac]"), algo == "sac", "{toml}");
        assert_eq!(toml.contains("[hyper.ddpg]"), algo == "ddpg", "{toml}");
        assert_eq!(
            toml.contains("[hyper.training]"),
            algo != "flat-out",
            "{toml}"
        );
        let shielded = algo != "flat-out" && variant != "drl";
        assert_eq!(toml.contains("[hyper.shield]"), shielded, "{toml}");
        assert_eq!(toml.contains("[hyper.ssa]"), shielded, "{toml}");
        if algo == "sac" {
            assert!(toml.contains("actor_lr = 0.00003"), "{toml}");
            assert_eq!(cell.config.hyper.config().sac.actor_lr, 3e-5);
        }
        if shielded {
            assert!(toml.contains("G(above_floor | stopped)"), "{toml}");
        }
    }
}

#[test]
fn the_quick_pipelines_cells_only_gain_hyperparameter_sections() {
    use ssa_drl::pipeline::sections::CellHyper;
    use ssa_drl::pipeline::CellConfig;
    let plan = Plan::load(Path::new("pipelines/quick.toml")).unwrap();
    for cell in &plan.cells {
        let mut table: toml::Table = toml::from_str(&cell.config_toml).unwrap();
        let hyper = table.remove("hyper");
        assert_eq!(hyper.is_some(), cell.config.algo.learns());
        // Without `hyper`, the TOML is what a cell without hyperparameters writes.
        let before = CellConfig {
            hyper: CellHyper::default(),
            ..cell.config.clone()
        };
        let before: toml::Table = toml::from_str(&before.canonical_toml()).unwrap();
        assert_eq!(table, before);
        // And the hyperparameters are the paper's defaults.
        let c = &cell.config.hyper;
        assert_eq!(c.config().sac, ssa_drl::agents::SacConfig::default());
        assert_eq!(c.config().ddpg, ssa_drl::agents::DdpgConfig::default());
        assert_eq!(c.config().shield, ssa_drl::shield::ShieldConfig::default());
        assert!(c.partitions().is_empty());
    }
}

/// `training.backend`: the default leaves cell keys as they were; a libtorch backend needs the
/// `tch` feature, and where it is built, gives the cells new keys.
#[test]
fn the_backend_is_validated_and_only_a_non_default_one_changes_cell_keys() {
    // The learned cells' canonical TOML (fixed policies read no `[training]`).
    let keys = |extra: &str| -> Vec<String> {
        let plan = parse(&with_hyper(extra)).unwrap();
        let learned = plan.cells.iter().filter(|c| c.config.algo.learns());
        learned.map(|c| c.config_toml.clone()).collect()
    };
    assert_eq!(keys(""), keys("[training]\nbackend = \"ndarray\""));
    let tch = "[training]\nbackend = \"tch-cpu\"";
    #[cfg(not(feature = "tch"))]
    rejects(
        &with_hyper(tch),
        "training.backend",
        "`tch-cpu` needs a build with the cargo feature `tch`",
    );
    #[cfg(feature = "tch")]
    {
        let (default, on_tch) = (keys(""), keys(tch));
        assert!(!default.is_empty() && default.len() == on_tch.len());
        assert!(default.iter().zip(&on_tch).all(|(a, b)| a != b));
        assert!(on_tch.iter().all(|t| t.contains("backend = \"tch-cpu\"")));
    }
}

#[test]
fn sweeps_reject_unknown_keys_and_bad_values_by_key() {
    rejects(
        &swept("\"sac.colour\" = [1, 2]"),
        "grid.sweep.\"sac.colour\"",
        "unknown hyperparameter",
    );
    rejects(
        &swept("\"nn.width\" = [1, 2]"),
        "grid.sweep.\"nn.width\"",
        "unknown section `nn`",
    );
    rejects(
        &swept("\"sac\" = [1, 2]"),
        "grid.sweep.\"sac\"",
        "dotted key",
    );
    rejects(
        &swept("\"sac.actor_lr\" = [1e-5, -1.0]"),
        "grid.sweep.\"sac.actor_lr\"[1]",
        "sac.actor_lr: -1 must be a positive learning rate",
    );
    rejects(
        &swept("\"ssa.tree_width\" = [2, \"wide\"]"),
        "grid.sweep.\"ssa.tree_width\"[1]",
        "invalid type",
    );
    rejects(
        &swept("\"shield.spec\" = [\"G(within_limit)\", \"G(within_limit\"]"),
        "grid.sweep.\"shield.spec\"[1]",
        "shield.spec: safety spec, column",
    );
    rejects(
        &swept("\"env.dx_m\" = [10.0, -1.0]"),
        "grid.sweep.\"env.dx_m\"[1]",
        "env.dx_m",
    );
    rejects(
        &swept("\"sac.tau\" = []"),
        "grid.sweep.\"sac.tau\"",
        "empty",
    );
    rejects(
        &swept("\"sac.tau\" = 0.5"),
        "grid.sweep.\"sac.tau\"",
        "a sweep lists its values",
    );
    rejects(
        &swept("\"sac.gamma\" = [0.9, 0.90]"),
        "grid.sweep.\"sac.gamma\"[1]",
        "listed twice",
    );
    // Each value alone is fine; one combination is not (|B-hat| > N-hat).
    rejects(
        &swept(
            "\"ssa.best_trajectories\" = [5, 20]\n\"ssa.bc_batch_trajectories\" = [5, 10]\n\
             [ssa]\ndeploy_min_trajectories = 5",
        ),
        "grid.sweep",
        "the combination ssa.bc_batch_trajectories = 10, ssa.best_trajectories = 5",
    );
}

#[test]
fn sweeps_are_the_cartesian_product_with_the_grid() {
    let plan = parse(&swept(
        "\"sac.actor_lr\" = [1e-5, 3e-5]\n\"ssa.tree_width\" = [2, 3]",
    ))
    .unwrap();
    // Per section: sac drl 2 (actor_lr), sac shield 2, sac ssa 2 x 2, ddpg drl 1, ddpg shield 1,
    // ddpg ssa 2 (tree_width), flat-out 1.
    assert_eq!(plan.cells.len(), 2 * (2 + 2 + 4 + 1 + 1 + 2 + 1));
    let dirs = partition_dirs(&plan);
    let has = |d: &str| dirs.iter().any(|x| x == d);
    assert!(has("experiment=basic/algo=sac/variant=ssa/section=up-1/seed=1/sac_actor_lr=3e-05/ssa_tree_width=2"), "{dirs:#?}");
    // A cell that does not read a key shows its base value (here: the defaults).
    assert!(has("experiment=basic/algo=ddpg/variant=drl/section=up-1/seed=1/sac_actor_lr=1e-05/ssa_tree_width=3"), "{dirs:#?}");
    assert!(has("experiment=basic/algo=flat-out/variant=none/section=down-3/seed=1/sac_actor_lr=1e-05/ssa_tree_width=3"), "{dirs:#?}");
    let unique: std::collections::BTreeSet<_> = dirs.iter().collect();
    assert_eq!(unique.len(), dirs.len(), "folders are unique");
    let keys: std::collections::BTreeSet<_> = plan.cells.iter().map(|c| &c.key).collect();
    assert_eq!(keys.len(), plan.cells.len(), "keys are unique");
    let sac_ssa: Vec<_> = plan
        .cells
        .iter()
        .filter(|c| c.config.algo.to_string() == "sac" && c.config.variant_name() == "ssa")
        .collect();
    assert_eq!(sac_ssa.len(), 2 * 2 * 2);
    assert!(sac_ssa
        .iter()
        .any(|c| c.config_toml.contains("actor_lr = 0.00003")
            && c.config_toml.contains("tree_width = 2")));

    // A dotted key written bare (a nested table) names the same hyperparameter.
    let bare = parse(&swept(
        "sac.actor_lr = [1e-5, 3e-5]\nssa.tree_width = [2, 3]",
    ))
    .unwrap();
    assert_eq!(bare.cells.len(), plan.cells.len());

    // An env sweep multiplies every cell, fixed policies too.
    let plan = parse(&format!(
        "{BASE}[grid.sweep]\n\"env.coast_band\" = [0.0, 0.05]\n"
    ))
    .unwrap();
    assert_eq!(plan.cells.len(), 2 * 2 * 2 * 2);
    assert!(plan.cells[1]
        .config
        .partition_dir()
        .ends_with("seed=1/env_coast_band=0.05"));
    assert_eq!(plan.cells[1].config.env.coast_band, 0.05);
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

/// Every committed pipeline file (`pipelines/**/*.toml`) still parses; the line files and the
/// shipped step costs of `plan` are not pipelines.
#[test]
fn every_committed_pipeline_parses() {
    fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        let not_pipelines = [Path::new("pipelines/calibration/step-costs.toml")];
        for entry in std::fs::read_dir(dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() && !path.ends_with("lines") {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "toml")
                && !not_pipelines.contains(&path.as_path())
            {
                out.push(path);
            }
        }
    }
    let mut files = Vec::new();
    walk(Path::new("pipelines"), &mut files);
    files.sort();
    assert!(files.len() >= 30, "{files:?}");
    for file in &files {
        if let Err(e) = Plan::load(file) {
            panic!("{}: {e}", file.display());
        }
    }
}

/// `[ssa]`'s tables and the flat keys of before them: a problem names the key as the file wrote
/// it, with the file and the problem, whether serde finds it or the validation.
#[test]
fn ssa_tables_and_flat_aliases_name_their_keys_as_written() {
    let cases = [
        ("[ssa.tree]\nwidth = 0", "ssa.tree.width", "at least 1"),
        (
            "[ssa.tree]\ndepth = \"deep\"",
            "ssa.tree.depth",
            "unknown variant `deep`",
        ),
        ("[ssa.tree]\nwidht = 2", "ssa.tree", "unknown field `widht`"),
        (
            "[ssa.imitation]\nhidden = [64, -1]",
            "ssa.imitation.hidden[1]",
            "at least 1",
        ),
        (
            "[ssa.imitation]\nbatch_trajectories = 30",
            "ssa.imitation.batch_trajectories",
            "(capacity: ssa.imitation.capacity, N-hat)",
        ),
        (
            "[ssa.demonstration]\ncopies = 21",
            "ssa.demonstration.copies",
            "more than D-hat holds (ssa.imitation.capacity = 20)",
        ),
        (
            "[ssa.demonstration]\nkept = true",
            "ssa.demonstration.kept",
            "needs ssa.demonstration.kind = \"optimal\"",
        ),
        (
            "[ssa.demonstration]\nkind = \"expert\"",
            "ssa.demonstration.kind",
            "unknown variant `expert`",
        ),
        // The flat aliases, by serde and by the validation.
        (
            "[ssa]\ntree_width = \"wide\"",
            "ssa.tree_width",
            "invalid type",
        ),
        (
            "[ssa]\nbc_batch_trajectories = 30",
            "ssa.bc_batch_trajectories",
            "(capacity: ssa.best_trajectories, N-hat)",
        ),
        ("[ssa]\ntree_widht = 2", "ssa", "unknown field `tree_widht`"),
        // One form per file: two names for one value would be ambiguous.
        (
            "[ssa]\ntree_width = 2\n[ssa.tree]\ndiscount = 0.5",
            "ssa",
            "ssa.tree_width is a flat key and [ssa.tree] a table",
        ),
    ];
    for (extra, key, problem) in cases {
        rejects(&with_hyper(extra), key, problem);
    }
    rejects(
        &swept("\"ssa.tree.width\" = [2, 0]"),
        "grid.sweep.\"ssa.tree.width\"[1]",
        "ssa.tree.width: 0 must be at least 1",
    );
}

/// The same values written as `[ssa]`'s tables or as its flat keys are the same cells, with the
/// same keys and partitions, swept or not.
#[test]
fn ssa_tables_and_flat_keys_are_the_same_cells() {
    let cells = |extra: &str| -> Vec<(String, String)> {
        let plan = parse(&with_hyper(extra)).unwrap();
        let cells = plan.cells.iter();
        cells
            .map(|c| {
                (
                    c.key.clone(),
                    c.config.partition_dir().display().to_string(),
                )
            })
            .collect()
    };
    let nested = cells(
        "[ssa.tree]\nwidth = 2\nleaf_value = \"optimal\"\n[ssa.imitation]\ncapacity = 10\n\
         batch_trajectories = 5\ndeploy_min_trajectories = 5\n\
         [ssa.demonstration]\nkind = \"optimal\"\ncopies = 4\nnoise = 0.1\nkept = true",
    );
    let flat = cells(
        "[ssa]\ntree_width = 2\ntree_leaf_value = \"optimal\"\nbest_trajectories = 10\n\
         bc_batch_trajectories = 5\ndeploy_min_trajectories = 5\ndemonstration = \"optimal\"\n\
         demonstration_copies = 4\ndemonstration_noise = 0.1\ndemonstration_kept = true",
    );
    assert_eq!(nested, flat);
    assert_ne!(nested, cells(""));
    let swept_nested = cells("[grid.sweep]\n\"ssa.tree.width\" = [2, 3]");
    let swept_flat = cells("[grid.sweep]\n\"ssa.tree_width\" = [2, 3]");
    assert_eq!(swept_nested, swept_flat);
}
