//! Where a result comes from: the code's commit, the configuration (hashed) and the machine.

use crate::config::{MethodConfig, Profile};
use sha2::{Digest, Sha256};
use std::path::Path;
use std::process::Command;

/// The hash of what a method config makes a policy do: its resolved `[policy]` and `[train]`
/// tables (after `extends` and any ablation overlay), canonically serialized (keys sorted),
/// SHA-256, the first 16 hex digits. Display names, summaries, ranks and comments do not enter
/// it, so relabelling a method keeps its results poolable; changing any size, plugin, limit or
/// budget changes it.
pub fn method_hash(method: &MethodConfig) -> String {
    let table = method.doc.table();
    let mut canon = toml::Table::new();
    for key in ["policy", "train"] {
        if let Some(v) = table.get(key) {
            canon.insert(key.into(), sorted(v));
        }
    }
    short_sha(&toml::to_string(&canon).unwrap_or_default())
}

/// `v` with every table's keys in sorted order (a table keeps its keys in file order, and an
/// overlay appends its new keys at the end).
fn sorted(v: &toml::Value) -> toml::Value {
    match v {
        toml::Value::Table(t) => {
            let mut keys: Vec<&String> = t.keys().collect();
            keys.sort();
            toml::Value::Table(
                keys.into_iter()
                    .map(|k| (k.clone(), sorted(&t[k])))
                    .collect(),
            )
        }
        toml::Value::Array(a) => toml::Value::Array(a.iter().map(sorted).collect()),
        other => other.clone(),
    }
}

/// The hash of a profile's counts and budgets (demos, rollouts, unseen objects, steps, episode
/// length), without its name and seed list, so that adding seeds to a profile keeps its
/// finished cells.
pub fn profile_hash(profile: &Profile) -> String {
    let mut p = profile.clone();
    p.seeds.clear();
    p.name.clear();
    short_sha(&serde_json::to_string(&p).unwrap_or_default())
}

fn short_sha(text: &str) -> String {
    let digest = Sha256::digest(text.as_bytes());
    digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
}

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

/// This process's command line ([`shell_line`] of its arguments).
pub fn command_line() -> String {
    shell_line(std::env::args_os().map(|a| a.to_string_lossy().into_owned()))
}

/// Arguments as one shell line: each single-quoted where it holds anything but letters,
/// digits and `-_./=,:+@%`, so the line can be pasted back into a shell.
pub fn shell_line(args: impl IntoIterator<Item = String>) -> String {
    args.into_iter()
        .map(|a| {
            let plain = !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c));
            if plain {
                a
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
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

    fn exp() -> crate::config::Experiment {
        crate::config::Experiment::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"))
    }

    #[test]
    fn a_command_line_quotes_only_what_the_shell_would_split_or_expand() {
        let args = [
            "hire-bench",
            "--out",
            "runs/a b",
            "--tasks",
            "latch,connector",
            "it's",
            "",
        ];
        assert_eq!(
            shell_line(args.map(String::from)),
            "hire-bench --out 'runs/a b' --tasks latch,connector 'it'\\''s' ''"
        );
    }

    #[test]
    fn the_method_hash_sees_behaviour_not_labels_or_key_order() {
        let e = exp();
        let hire = e.method("hire", None).unwrap();
        let h = method_hash(&hire);
        assert_eq!(h.len(), 16);
        assert_eq!(h, method_hash(&e.method("hire", None).unwrap()));
        // An ablation changes the policy, so the hash.
        assert_ne!(h, method_hash(&e.method("hire", Some("no-cce")).unwrap()));
        assert_ne!(h, method_hash(&e.method("vision-only", None).unwrap()));
        // A label does not; one changed number does; key order does not.
        let mut relabelled = hire.clone();
        relabelled
            .doc
            .set("method.display", toml::Value::String("x".into()), "test")
            .unwrap();
        assert_eq!(h, method_hash(&relabelled));
        let mut wider = hire.clone();
        wider
            .doc
            .set("policy.reasoner.width", toml::Value::Integer(96), "test")
            .unwrap();
        assert_ne!(h, method_hash(&wider));
        let a: toml::Value = toml::from_str("x = 1\ny = { b = 2, a = 3 }").unwrap();
        let b: toml::Value = toml::from_str("y = { a = 3, b = 2 }\nx = 1").unwrap();
        assert_eq!(
            toml::to_string(&sorted(&a)).unwrap(),
            toml::to_string(&sorted(&b)).unwrap()
        );
    }

    #[test]
    fn the_profile_hash_ignores_name_and_seeds_but_not_counts() {
        let e = exp();
        let quick = e.profile("quick").unwrap().profile;
        let mut more_seeds = quick.clone();
        more_seeds.seeds = vec![0, 1, 2];
        more_seeds.name = "renamed".into();
        assert_eq!(profile_hash(&quick), profile_hash(&more_seeds));
        let mut longer = quick.clone();
        longer.train_steps += 1;
        assert_ne!(profile_hash(&quick), profile_hash(&longer));
    }
}
