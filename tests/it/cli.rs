//! The command line end to end: the binary's output, exit codes and files.

use std::fs::File;
use std::process::Command;

use parquet::file::reader::{FileReader, SerializedFileReader};

fn ssa_drl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ssa-drl"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ssa-drl-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn line_check_reports_up7_infeasible_and_the_alternative() {
    let out = ssa_drl(&["line", "check"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        text.lines()
            .filter(|l| l.starts_with("up-") || l.starts_with("down-"))
            .count(),
        16
    );
    let up7 = text.lines().find(|l| l.starts_with("up-7")).unwrap();
    assert!(
        up7.contains("105.129") && up7.contains("infeasible") && up7.contains("138.319"),
        "{up7}"
    );
    let up3 = text.lines().find(|l| l.starts_with("up-3")).unwrap();
    assert!(!up3.contains("infeasible"), "{up3}");
}

#[test]
fn line_check_rejects_a_bad_file_with_its_name_and_key() {
    let dir = temp_dir("badline");
    let path = dir.join("broken.toml");
    let text = include_str!("../../pipelines/lines/chengdu-line17.toml").replacen(
        "[1508, 3.25], [1808, 29], [2788, 0]]",
        "[1508, 3.25], [2808, 29], [2788, 0]]",
        1,
    );
    std::fs::write(&path, text).unwrap();
    let out = ssa_drl(&["line", "check", "--line", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("broken.toml") && err.contains("section up-7: gradient_permille"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "nothing is printed before the error");
}

#[test]
fn simulate_writes_one_row_per_step_with_provenance() {
    let dir = temp_dir("simulate");
    let path = dir.join("traj.parquet");
    let out = ssa_drl(&[
        "simulate",
        "--section",
        "up-3",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("overspeed_steps=0") && text.contains("stopped=true"),
        "{text}"
    );
    let reader = SerializedFileReader::new(File::open(&path).unwrap()).unwrap();
    let meta = reader.metadata().file_metadata();
    assert_eq!(meta.num_rows(), 165, "up-3 has the paper's 165 steps");
    let kv = meta.key_value_metadata().unwrap();
    let get = |k: &str| kv.iter().find(|e| e.key == k).and_then(|e| e.value.clone());
    assert_eq!(get("ssa_drl.section").as_deref(), Some("up-3"));
    assert_eq!(get("ssa_drl.policy").as_deref(), Some("flat-out"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn simulate_switching_profile_and_unknown_section() {
    let dir = temp_dir("switching");
    let path = dir.join("sw.parquet");
    let out = ssa_drl(&[
        "simulate",
        "--section",
        "down-4",
        "--policy",
        "switching:900",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    assert!(path.exists());
    let bad = ssa_drl(&[
        "simulate",
        "--section",
        "up-9",
        "--out",
        dir.join("x.parquet").to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8(bad.stderr)
        .unwrap()
        .contains("unknown section `up-9`"));
    assert!(!dir.join("x.parquet").exists(), "no output on error");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn optimal_takes_reward_weights_by_name_and_refuses_unknown_ones() {
    let out = ssa_drl(&[
        "optimal",
        "--section",
        "up-4",
        "--objective",
        "reward",
        "--reward",
        "step_speed=0",
        "--time",
        "114.144",
    ]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(out.status.success(), "{stdout}");
    // Without the mid-step term the reward is energy only: the DP uses the whole limit.
    assert!(stdout.contains("achieved=114.1"), "{stdout}");
    for (arg, named) in [
        ("bogus=1", "bogus"),
        ("step_speed=-1", "step_speed"),
        ("x", "KEY=VALUE"),
    ] {
        let out = ssa_drl(&["optimal", "--section", "up-4", "--reward", arg]);
        assert!(!out.status.success());
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert!(stderr.contains(named), "{arg}: {stderr}");
    }
}

#[test]
fn unknown_bench_topic_is_an_error() {
    let out = ssa_drl(&["bench", "warp"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    for topic in ["env", "shield", "optimal", "nn", "action", "controller"] {
        assert!(stderr.contains(topic), "{topic}: {stderr}");
    }
}

#[test]
fn shield_audit_reports_every_section_and_no_overspeed() {
    let out = ssa_drl(&[
        "shield",
        "audit",
        "--steps",
        "3200",
        "--speeds-per-state",
        "2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("up-") || l.starts_with("down-"))
        .collect();
    assert_eq!(rows.len(), 16, "{text}");
    assert!(
        text.contains("0 overspeed events (environment), 0 limit breaches (independent check)")
            && text.contains(" 0 violations in all"),
        "{text}"
    );
}

#[cfg(unix)]
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    use std::io::{BufRead, BufReader};
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    // 16 x 2 x 3 x 50 = 4,800 cells: a plan far larger than a pipe's buffer, so the binary is
    // still writing when the reader goes away.
    let dir = temp_dir("closedpipe");
    let line = std::fs::canonicalize("pipelines/lines/chengdu-line17.toml").unwrap();
    let seeds: Vec<String> = (1..=50).map(|s| s.to_string()).collect();
    let sections: Vec<String> = ["up", "down"]
        .iter()
        .flat_map(|d| (1..=8).map(move |k| format!("\"{d}-{k}\"")))
        .collect();
    let pipeline = dir.join("big.toml");
    std::fs::write(
        &pipeline,
        format!(
            "name = \"big\"\nexperiment = \"basic\"\nline = {:?}\n[grid]\nsections = [{}]\n\
             algos = [\"sac\", \"ddpg\"]\nvariants = [\"drl\", \"shield\", \"ssa\"]\nseeds = [{}]\n\
             [budget]\nepisodes = 1\nexecution_episodes = 1\n",
            line.to_str().unwrap(),
            sections.join(", "),
            seeds.join(", ")
        ),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ssa-drl"))
        .args(["plan", pipeline.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    // Read one line, then close the pipe as `head -1` does.
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("big: 4800 cells"), "{first}");
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        out.status.signal(),
        Some(13),
        "ended by SIGPIPE: {:?}",
        out.status
    );
}
