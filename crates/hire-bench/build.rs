//! Records the commit this binary is built from (`HIRE_BUILD_COMMIT`), so a result names the
//! code that produced it even when the working tree has moved on since the build; `+dirty`
//! when the tracked sources had uncommitted changes at build time (the binary then holds code
//! that no commit has).

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
}

fn main() {
    let mut commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    // `git status` succeeds with empty output on a clean tree (`git` above filters that out).
    let dirty = Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .is_some_and(|o| o.status.success() && !o.stdout.is_empty());
    if dirty && commit != "unknown" {
        commit.push_str("+dirty");
    }
    println!("cargo:rustc-env=HIRE_BUILD_COMMIT={commit}");
    // Rerun when HEAD moves (a commit, a checkout) and when a workspace source changes (so the
    // dirty mark follows the tree; cargo scans a listed directory recursively).
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    for d in ["crates", "examples", "Cargo.toml", "Cargo.lock"] {
        println!("cargo:rerun-if-changed={root}/{d}");
    }
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
        println!("cargo:rerun-if-changed={dir}/packed-refs");
        if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
            println!("cargo:rerun-if-changed={dir}/{r}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
