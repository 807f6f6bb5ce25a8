//! Where a result comes from: the code's commit and the machine.

use std::path::Path;
use std::process::Command;

/// The commit this binary was built from (`unknown` outside a git checkout).
pub const BUILD_COMMIT: &str = env!("HIRE_BUILD_COMMIT");

/// The code behind a result: the binary's build commit, and the working tree's commit when
/// that differs (`<build> (binary; tree at <tree>)`, e.g. a stale binary run in a newer tree,
/// or a dirty tree); `HIRE_GIT_COMMIT` overrides both.
pub fn code_commit(dir: &Path) -> String {
    if let Ok(c) = std::env::var("HIRE_GIT_COMMIT") {
        if !c.trim().is_empty() {
            return c.trim().to_string();
        }
    }
    describe(BUILD_COMMIT, &git_commit(dir))
}

fn describe(build: &str, tree: &str) -> String {
    match (build, tree) {
        ("unknown", t) => t.to_string(),
        (b, t) if t == b || t == "unknown" => b.to_string(),
        (b, t) => format!("{b} (binary; tree at {t})"),
    }
}

/// The `git` commit of the working tree containing `dir` (`+dirty` appended when it has
/// uncommitted changes); `HIRE_GIT_COMMIT` overrides (containers without `.git`); `unknown`
/// when neither is available.
pub fn git_commit(dir: &Path) -> String {
    if let Ok(c) = std::env::var("HIRE_GIT_COMMIT") {
        if !c.trim().is_empty() {
            return c.trim().to_string();
        }
    }
    let run = |args: &[&str]| -> Option<String> {
        let out = Command::new("git")
            .args(args)
            .current_dir(dir)
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    match run(&["rev-parse", "HEAD"]) {
        Some(head) if !head.is_empty() => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{head}+dirty")
            } else {
                head
            }
        }
        _ => "unknown".into(),
    }
}

/// This machine's host name (`unknown` if it cannot be read).
pub fn hostname() -> String {
    if let Ok(h) = std::fs::read_to_string("/proc/sys/kernel/hostname") {
        let h = h.trim();
        if !h.is_empty() {
            return h.to_string();
        }
    }
    for var in ["HOSTNAME", "COMPUTERNAME"] {
        if let Ok(h) = std::env::var(var) {
            if !h.is_empty() {
                return h;
            }
        }
    }
    Command::new("hostname")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// Logical cores available to this process.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stale_or_dirty_binary_is_named_with_its_tree() {
        assert_eq!(describe("abc", "abc"), "abc");
        assert_eq!(describe("abc", "unknown"), "abc");
        assert_eq!(describe("unknown", "def+dirty"), "def+dirty");
        assert_eq!(describe("abc", "def"), "abc (binary; tree at def)");
        assert_eq!(
            describe("abc", "abc+dirty"),
            "abc (binary; tree at abc+dirty)"
        );
        assert!(!BUILD_COMMIT.is_empty());
    }
}
