//! The deployable controller: a finished cell exported to one file and driven by the runtime
//! reproduces the cell's execution episode bit for bit (SAC and DDPG, shield and ssa, actor and
//! mu-hat); a missed deadline falls back to the shield's replacement, never to an unchecked
//! action; a truncated, edited or mismatched file, a bad state and a policy that outputs NaN are
//! clear errors or safe refusals.

use crate::pipeline_support;

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use arrow_array::cast::AsArray;
use arrow_array::types::Float64Type;
use arrow_array::{Array, RecordBatch};
use pipeline_support::*;
use ssa_drl::controller::{Artifact, ChosenBy, Controller, PolicyKind};
use ssa_drl::pipeline::export::{export, write};

/// Learned cells at a small budget (dx 100 m), with mu-hat allowed to deploy early; trained once
/// for all tests of this file (none of them writes into the tree).
fn trained_cells() -> &'static [PathBuf] {
    static CELLS: std::sync::OnceLock<Vec<PathBuf>> = std::sync::OnceLock::new();
    // Kept: the tests share it and end in any order (a few MB at dx 100 m).
    CELLS.get_or_init(|| train(&temp_dir("controller-cells").keep()))
}

fn train(dir: &Path) -> Vec<PathBuf> {
    let pipeline = dir.join("p.toml");
    fs::write(
        &pipeline,
        format!(
            "name = \"p\"\nline = \"{LINE}\"\nexperiment = \"basic\"\n[grid]\n\
             sections = [\"up-1\", \"down-2\"]\nalgos = [\"sac\", \"ddpg\"]\n\
             variants = [\"shield\", \"ssa\"]\nseeds = [1]\n[budget]\nepisodes = 6\n\
             execution_episodes = 1\n[env]\ndx_m = 100.0\n[ssa]\ndeploy_min_trajectories = 1\n"
        ),
    )
    .unwrap();
    let results = dir.join("results");
    run_pipeline_ok(&pipeline, &results, &["--jobs", "2"]);
    let mut cells: Vec<PathBuf> = all_files(&results)
        .into_iter()
        .filter(|f| f.ends_with("model.safetensors"))
        .map(|f| results.join(f).parent().unwrap().to_path_buf())
        .collect();
    cells.sort();
    cells
}

fn column_f64(batch: &RecordBatch, name: &str) -> Vec<f64> {
    let col = batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("column {name}"));
    col.as_primitive::<Float64Type>().values().to_vec()
}

/// The execution episode's rows of a cell's steps table.
fn execution_rows(cell: &Path) -> RecordBatch {
    let batches = read_batches(&cell.join("steps.parquet"));
    let batch = arrow_select::concat::concat_batches(&batches[0].schema(), &batches).unwrap();
    let phase = batch.column_by_name("phase").unwrap();
    let phase = arrow_cast_strings(phase.as_ref());
    let episode = batch.column_by_name("episode").unwrap();
    let episode = episode
        .as_primitive::<arrow_array::types::UInt32Type>()
        .values()
        .to_vec();
    let keep: arrow_array::BooleanArray = phase
        .iter()
        .zip(&episode)
        .map(|(p, e)| Some(p == "execution" && *e == 0))
        .collect();
    arrow_select::filter::filter_record_batch(&batch, &keep).unwrap()
}

fn arrow_cast_strings(col: &dyn Array) -> Vec<String> {
    ssa_drl::results::strings(col).expect("a string column")
}

fn bits(xs: &[f64]) -> Vec<u64> {
    xs.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn a_driven_controller_reproduces_its_cells_execution_episode_bit_for_bit() {
    let dir = temp_dir("controller-same");
    let cells = trained_cells();
    assert_eq!(cells.len(), 8, "{cells:?}");
    let mut kinds = Vec::new();
    let mut chosen = Vec::new();
    for cell in cells {
        let artifact = export(cell, None).unwrap();
        kinds.push(artifact.policy_kind);
        let file = dir.join("c.controller");
        write(&artifact, &file).unwrap();
        // A generous deadline: the study's tree never gave up.
        let mut controller = Controller::load(&file)
            .unwrap()
            .with_deadline(Duration::from_secs(60));
        let driven = controller.drive().unwrap();
        let rows = execution_rows(cell);
        assert_eq!(driven.len(), rows.num_rows(), "{}", cell.display());
        let field = |f: fn(&ssa_drl::controller::DrivenStep) -> f64| -> Vec<u64> {
            driven.iter().map(|s| f(s).to_bits()).collect()
        };
        for (name, ours) in [
            ("action", field(|s| s.decision.executed)),
            ("proposed_action", field(|s| s.decision.proposed)),
            ("x_start_m", field(|s| s.state.env.loc_m)),
            ("v_start_mps", field(|s| s.state.env.vel_mps)),
            ("v_end_mps", field(|s| s.checked.step.next.vel_mps)),
            ("time_end_s", field(|s| s.checked.step.next.time_s)),
            ("reward", field(|s| s.checked.step.reward.total)),
            (
                "energy_traction_kwh",
                field(|s| s.checked.step.energy_traction_kwh),
            ),
        ] {
            assert_eq!(
                ours,
                bits(&column_f64(&rows, name)),
                "{name} differs: {}",
                cell.display()
            );
        }
        assert!(driven.iter().all(|s| !s.checked.step.overspeed));
        chosen.extend(driven.iter().map(|s| s.decision.chosen_by));
        assert!(driven
            .iter()
            .all(|s| s.decision.chosen_by != ChosenBy::DeadlineFallback));
    }
    // Every kind of policy, and protected steps of both kinds, were reproduced.
    for kind in [
        PolicyKind::DdpgActor,
        PolicyKind::SacPolicy,
        PolicyKind::MuHat,
    ] {
        assert!(kinds.contains(&kind), "{kinds:?}");
    }
    for by in [ChosenBy::Tree, ChosenBy::Shield, ChosenBy::Policy] {
        assert!(chosen.contains(&by), "no step chosen by {by:?}");
    }
    eprintln!("exported policies: {kinds:?}");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_missed_deadline_takes_the_shields_replacement_and_stays_safe() {
    let dir = temp_dir("controller-deadline");
    let cells = trained_cells();
    let mut fallbacks = 0;
    for cell in cells
        .iter()
        .filter(|c| c.to_string_lossy().contains("variant=ssa"))
    {
        let artifact = export(cell, None).unwrap();
        let mut controller = Controller::new(artifact)
            .unwrap()
            .with_deadline(Duration::ZERO);
        let driven = controller.drive().unwrap();
        for s in &driven {
            assert!(!s.checked.step.overspeed);
            assert!(controller.shield().is_safe(&s.state, s.decision.executed));
            assert_ne!(
                s.decision.chosen_by,
                ChosenBy::Tree,
                "no tree finishes by time 0"
            );
        }
        fallbacks += driven
            .iter()
            .filter(|s| s.decision.chosen_by == ChosenBy::DeadlineFallback)
            .count();
    }
    assert!(fallbacks > 0, "some step was protected and fell back");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn truncated_edited_or_mismatched_files_and_bad_states_are_refused() {
    let dir = temp_dir("controller-bad");
    let cells = trained_cells();
    let ssa = cells
        .iter()
        .find(|c| c.to_string_lossy().contains("variant=ssa"))
        .unwrap();
    let artifact = export(ssa, None).unwrap();
    let file = dir.join("c.controller");
    write(&artifact, &file).unwrap();
    let bytes = fs::read(&file).unwrap();
    let load_err = |b: &[u8]| -> String {
        let f = dir.join("bad.controller");
        fs::write(&f, b).unwrap();
        match Controller::load(&f) {
            Ok(_) => panic!("a bad file was accepted"),
            Err(e) => e.to_string(),
        }
    };
    let e = load_err(&bytes[..bytes.len() - 100]);
    assert!(
        e.contains("bad.controller") && e.contains("truncated"),
        "{e}"
    );
    // One weight's byte changed: the digest refuses it.
    let mut edited = bytes.clone();
    let n = edited.len();
    edited[n - 3] ^= 0x40;
    let e = load_err(&edited);
    assert!(e.contains("digest"), "{e}");
    // A file made for another spec (its digest intact): the stored W is not that spec's.
    let mut other = artifact.clone();
    other.shield.spec = "G(above_floor | stopped) & G(within_limit)".into();
    let e = load_err(&other.to_bytes().unwrap());
    assert!(e.contains("monitor table"), "{e}");
    // ... or another section of the line.
    let mut moved = artifact.clone();
    moved.section = if moved.section == "up-1" {
        "up-2"
    } else {
        "up-1"
    }
    .into();
    let e = load_err(&moved.to_bytes().unwrap());
    assert!(e.contains("W has") || e.contains("normalisation"), "{e}");
    assert!(Artifact::from_bytes(b"not a file").is_err());
    let e = Controller::load(&dir.join("absent"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("cannot read"), "{e}");

    // States that are not the section's are errors, not actions.
    let mut controller = Controller::new(artifact.clone()).unwrap();
    let s0 = controller.initial_state();
    for (state, what) in [
        (
            {
                let mut s = s0;
                s.env.vel_mps = f64::NAN;
                s
            },
            "finite",
        ),
        (
            {
                let mut s = s0;
                s.env.time_s = -1.0;
                s
            },
            "negative",
        ),
        (
            {
                let mut s = s0;
                s.env.done = true;
                s
            },
            "past",
        ),
        (
            {
                let mut s = s0;
                s.q.0 = 999;
                s
            },
            "monitor state",
        ),
    ] {
        let e = controller.act(&state).unwrap_err().to_string();
        assert!(e.contains(what), "{what}: {e}");
    }

    // A policy that outputs NaN is replaced like an unsafe action.
    let mut broken = artifact;
    for layer in &mut broken.policy.layers {
        layer.b.fill(f32::NAN);
    }
    let mut controller = Controller::new(broken).unwrap();
    let d = controller.act(&s0).unwrap();
    assert!(d.proposed.is_nan());
    assert_eq!(d.chosen_by, ChosenBy::Shield);
    assert!(d.reason.unwrap().contains("finite"));
    assert!(controller.shield().is_safe(&s0, d.executed));
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_cli_exports_and_drives_with_a_trajectory_and_refuses_an_unfinished_cell() {
    let dir = temp_dir("controller-cli");
    let cells = trained_cells();
    let file = dir.join("c.controller");
    let out = run_ok(&[
        "export",
        cells[0].to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
    ]);
    assert!(stdout(&out).contains("wrote"), "{}", stdout(&out));
    let traj = dir.join("drive.parquet");
    let out = run_ok(&[
        "drive",
        file.to_str().unwrap(),
        "--out",
        traj.to_str().unwrap(),
    ]);
    let text = stdout(&out);
    assert!(text.contains("overspeed steps 0"), "{text}");
    let rows = execution_rows_of_drive(&traj);
    assert_eq!(rows, execution_rows(&cells[0]).num_rows());
    // A copy of the cell whose state file says it is still running.
    let copy = dir.join("cell");
    fs::create_dir_all(&copy).unwrap();
    for f in all_files(&cells[0]) {
        fs::copy(cells[0].join(&f), copy.join(&f)).unwrap();
    }
    let state = copy.join("_cell.toml");
    let done = fs::read_to_string(&state).unwrap();
    fs::write(
        &state,
        done.replace("status = \"done\"", "status = \"running\""),
    )
    .unwrap();
    let failed = ssa_drl()
        .args([
            "export",
            copy.to_str().unwrap(),
            "--out",
            file.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!failed.status.success());
    let e = String::from_utf8_lossy(&failed.stderr);
    assert!(e.contains("_cell.toml") && e.contains("finished"), "{e}");
    fs::remove_dir_all(&dir).unwrap();
}

fn execution_rows_of_drive(path: &Path) -> usize {
    read_batches(path).iter().map(RecordBatch::num_rows).sum()
}

/// A cell whose searching tree values its leaves by the DP (`ssa.tree_leaf_value = "optimal"`,
/// ours) trains and executes, but is not exported: a controller file carries no DP to value
/// the leaves with, and a controller without it would drive another policy than the cell's.
#[test]
fn a_cell_with_the_dp_at_the_trees_leaves_runs_but_is_not_exported() {
    let dir = temp_dir("controller-leaf");
    let pipeline = dir.join("p.toml");
    fs::write(
        &pipeline,
        format!(
            "name = \"p\"\nline = \"{LINE}\"\nexperiment = \"basic\"\n[grid]\n\
             sections = [\"up-1\"]\nalgos = [\"ddpg\"]\nvariants = [\"ssa\"]\nseeds = [1]\n\
             [budget]\nepisodes = 6\nexecution_episodes = 1\n[env]\ndx_m = 100.0\n\
             [ssa]\ntree_leaf_value = \"optimal\"\ntree_discount = 1.0\n"
        ),
    )
    .unwrap();
    let results = dir.join("results");
    run_pipeline_ok(&pipeline, &results, &["--jobs", "1"]);
    let cell = all_files(&results)
        .into_iter()
        .find(|f| f.ends_with("_SUCCESS"))
        .map(|f| results.join(f).parent().unwrap().to_path_buf())
        .expect("the cell finished");
    let failed = ssa_drl()
        .args([
            "export",
            cell.to_str().unwrap(),
            "--out",
            dir.join("c.controller").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!failed.status.success());
    let e = String::from_utf8_lossy(&failed.stderr);
    assert!(
        e.contains("_cell.toml") && e.contains("ssa.tree_leaf_value"),
        "{e}"
    );
    fs::remove_dir_all(&dir).unwrap();
}
