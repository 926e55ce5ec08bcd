//! Embeds the commit this crate is built from, and whether its build inputs differ from that
//! commit, as `SSA_DRL_GIT_COMMIT` and `SSA_DRL_GIT_DIRTY` (`true`, `false`, or `unknown` where
//! the source is not a git checkout). Results record these (`ssa_drl.git_commit`), so a run says
//! which code computed it, not which commit the checkout had moved to by the time it ran.

use std::path::Path;
use std::process::Command;

/// What the build reads: the code, the manifests, and the data files compiled in (`include_str!`).
const BUILD_INPUTS: [&str; 7] = [
    "src",
    "crates",
    "build.rs",
    "Cargo.toml",
    "Cargo.lock",
    "pipelines/lines",
    "pipelines/calibration",
];

fn git(args: &[&str]) -> Option<String> {
    // No optional locks: `git status` would otherwise refresh the index, whose new mtime
    // would rerun this script (and rebuild the crate) on the next build.
    let out = Command::new("git")
        .env("GIT_OPTIONAL_LOCKS", "0")
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    for input in BUILD_INPUTS {
        println!("cargo:rerun-if-changed={input}");
    }
    // A commit, a checkout or a staged change moves HEAD, a ref or the index (in a worktree
    // these live outside `.git/`, so ask git where).
    for name in ["HEAD", "index", "packed-refs"] {
        watch_git_path(name);
    }
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watch_git_path(&branch);
    }

    let commit = git(&["rev-parse", "HEAD"]);
    let dirty = match &commit {
        Some(_) => {
            let mut args = vec!["status", "--porcelain", "--untracked-files=no", "--"];
            args.extend(BUILD_INPUTS);
            git(&args).map_or("unknown", |s| if s.is_empty() { "false" } else { "true" })
        }
        None => "unknown",
    };
    println!(
        "cargo:rustc-env=SSA_DRL_GIT_COMMIT={}",
        commit.as_deref().unwrap_or("unknown")
    );
    println!("cargo:rustc-env=SSA_DRL_GIT_DIRTY={dirty}");
}

fn watch_git_path(name: &str) {
    if let Some(path) = git(&["rev-parse", "--git-path", name]) {
        if Path::new(&path).exists() {
            println!("cargo:rerun-if-changed={path}");
        }
    }
}
