//! Experiment configs: methods (`configs/hire.toml`, `configs/baselines/*.toml`), ablation
//! overlays (`configs/ablations/*.toml`, each `extends = "../hire.toml"`) and profiles
//! (`configs/profiles/{quick,paper}.toml`).
//!
//! Files are read with [`hire_core::config::ConfigDoc`], so every error names the file that set
//! the offending key and the key path. The sections this crate owns (`[method]`, `[ablation]`,
//! `[train]`, `[policy.limits]`, `[profile]`, `[matrix]`) are typed with
//! `deny_unknown_fields`; the plugin parts under `[policy]` are only checked to name a `type`
//! here: their parameters are validated by the plugins when a policy is built.
//!
//! ```no_run
//! use hire_bench::config::Experiment;
//! let exp = Experiment::new("configs");
//! let hire = exp.method("hire", Some("no-manifold")).unwrap();
//! assert_eq!(hire.manifold("latch").unwrap().type_name, "cartesian");
//! let quick = exp.profile("quick").unwrap();
//! assert!(quick.profile.rollouts_per_task > 0);
//! ```

use crate::{Error, Result};
use hire_core::config::{ConfigDoc, PartConfig};
use hire_core::Limits;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The three simulated tasks, in the paper's order.
pub const TASKS: [&str; 3] = ["transparent", "connector", "latch"];
/// `[method]`: what a method config is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodMeta {
    /// Name; equals the file stem (`hire`, `ta-vla`, ...).
    pub name: String,
    /// Name shown in tables (`HIRE (Ours)`, `Native π0.5`, ...).
    pub display: String,
    /// One line saying what it is.
    pub summary: String,
    /// The paper it follows, if a baseline.
    #[serde(default)]
    pub reference: Option<String>,
    /// Position in tables and in `--methods all` (smaller first; the paper's order); methods
    /// without one follow, by name.
    #[serde(default)]
    pub rank: Option<u32>,
}

/// `[ablation]`: what an overlay changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationMeta {
    /// Name; equals the file stem (`no-cce`, ...).
    pub name: String,
    /// Name shown in tables and figures.
    pub display: String,
    /// What is removed or changed, and which paper question it tests.
    pub summary: String,
    /// Position in tables and in `--ablations all` (smaller first); overlays without one
    /// follow, by name.
    #[serde(default)]
    pub rank: Option<u32>,
}

/// `[train]`: the training budget, identical across methods unless a method says otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainBudget {
    /// Mini-batch size (samples).
    pub batch_size: usize,
    /// Peak learning rate (AdamW).
    pub learning_rate: f64,
    /// AdamW weight decay.
    #[serde(default)]
    pub weight_decay: f64,
    /// Linear warm-up steps.
    #[serde(default)]
    pub warmup_steps: u64,
    /// Global gradient-norm clip (0 = off).
    #[serde(default)]
    pub grad_clip: f64,
    /// Fraction of the profile's `train_steps` spent on the executor (0 for methods without one).
    #[serde(default)]
    pub executor_share: f64,
}

/// The `[policy]` part keys a method config may have, and whether each is required.
pub const POLICY_PARTS: [(&str, bool); 6] = [
    ("reasoner", true),
    ("resampler", false),
    ("encoder", false),
    ("executor", false),
    ("controller", true),
    ("arbiter", false),
];

/// A loaded method config (possibly with an ablation overlay).
#[derive(Debug, Clone)]
pub struct MethodConfig {
    /// The merged document (for plugins that read more keys).
    pub doc: ConfigDoc,
    /// `[method]`.
    pub meta: MethodMeta,
    /// `[ablation]`, when loaded from an overlay.
    pub ablation: Option<AblationMeta>,
    /// Plugin parts under `[policy]` by key (`reasoner`, `encoder`, ...).
    pub parts: BTreeMap<String, PartConfig>,
    /// `[policy.manifold.<task>]` parts by task.
    pub manifolds: BTreeMap<String, PartConfig>,
    /// `[policy.limits]`, validated.
    pub limits: Limits,
    /// `[policy.task_limits.<task>]`: per-task limits (the base limits with some keys
    /// replaced, e.g. a rotation task's `max_rho_rate` in rad/s).
    pub task_limits: BTreeMap<String, Limits>,
    /// `[train]`.
    pub train: TrainBudget,
}

impl MethodConfig {
    /// Parse and check a loaded document.
    pub fn from_doc(doc: ConfigDoc) -> Result<Self> {
        check_keys(&doc, "", &["method", "ablation", "policy", "train"])?;
        let meta: MethodMeta = doc.get("method")?;
        let ablation: Option<AblationMeta> = match doc.get_value("ablation") {
            Some(_) => Some(doc.get("ablation")?),
            None => None,
        };
        let mut allowed: Vec<&str> = POLICY_PARTS.iter().map(|(k, _)| *k).collect();
        allowed.extend(["manifold", "limits", "task_limits"]);
        check_keys(&doc, "policy", &allowed)?;
        let mut parts = BTreeMap::new();
        for (key, required) in POLICY_PARTS {
            let path = format!("policy.{key}");
            if doc.get_value(&path).is_some() || required {
                parts.insert(key.to_string(), doc.part(&path)?);
            }
        }
        let mut manifolds = BTreeMap::new();
        if let Some(v) = doc.get_value("policy.manifold") {
            let t = v.as_table().ok_or_else(|| {
                doc.site("policy.manifold")
                    .error("expected a table of `[policy.manifold.<task>]` parts")
            })?;
            for task in t.keys() {
                if !TASKS.contains(&task.as_str()) {
                    return Err(doc
                        .site(&format!("policy.manifold.{task}"))
                        .error(format!(
                            "unknown task `{task}`; tasks: {}",
                            TASKS.join(", ")
                        ))
                        .into());
                }
                manifolds.insert(task.clone(), doc.part(&format!("policy.manifold.{task}"))?);
            }
        }
        if !manifolds.is_empty() && manifolds.len() != TASKS.len() {
            return Err(doc
                .site("policy.manifold")
                .error(format!(
                    "manifolds are per task: give one for every task ({})",
                    TASKS.join(", ")
                ))
                .into());
        }
        let limits: Limits = doc.get("policy.limits")?;
        limits
            .validate()
            .map_err(|e| doc.site("policy.limits").error(e.to_string()))?;
        let mut task_limits = BTreeMap::new();
        if let Some(v) = doc.get_value("policy.task_limits") {
            let t = v.as_table().ok_or_else(|| {
                doc.site("policy.task_limits")
                    .error("expected a table of `[policy.task_limits.<task>]` overrides")
            })?;
            for (task, over) in t {
                let key = format!("policy.task_limits.{task}");
                if !TASKS.contains(&task.as_str()) {
                    return Err(doc
                        .site(&key)
                        .error(format!(
                            "unknown task `{task}`; tasks: {}",
                            TASKS.join(", ")
                        ))
                        .into());
                }
                let over = over.as_table().ok_or_else(|| {
                    doc.site(&key)
                        .error("expected a table of `hire_core::Limits` keys")
                })?;
                // The task's limits are the base limits with the override's keys replaced.
                let mut merged = match doc.get_value("policy.limits") {
                    Some(toml::Value::Table(b)) => b.clone(),
                    _ => toml::Table::new(),
                };
                for (k, v) in over {
                    merged.insert(k.clone(), v.clone());
                }
                let l: Limits = toml::Value::Table(merged)
                    .try_into()
                    .map_err(|e: toml::de::Error| doc.site(&key).error(e.message().to_string()))?;
                l.validate()
                    .map_err(|e| doc.site(&key).error(e.to_string()))?;
                task_limits.insert(task.clone(), l);
            }
        }
        let train: TrainBudget = doc.get("train")?;
        if train.batch_size == 0
            || train.learning_rate.is_nan()
            || train.learning_rate <= 0.0
            || !(0.0..=1.0).contains(&train.executor_share)
        {
            return Err(doc
                .site("train")
                .error("batch_size must be ≥ 1, learning_rate > 0, executor_share in [0, 1]")
                .into());
        }
        Ok(MethodConfig {
            doc,
            meta,
            ablation,
            parts,
            manifolds,
            limits,
            task_limits,
            train,
        })
    }

    /// The limits on `task`: `[policy.limits]` with `[policy.task_limits.<task>]` laid over it.
    pub fn limits_for(&self, task: &str) -> &Limits {
        self.task_limits.get(task).unwrap_or(&self.limits)
    }

    /// The part at `policy.<key>`, if the method has one.
    pub fn part(&self, key: &str) -> Option<&PartConfig> {
        self.parts.get(key)
    }

    /// The manifold part for `task`, if the method has manifolds.
    pub fn manifold(&self, task: &str) -> Option<&PartConfig> {
        self.manifolds.get(task)
    }

    /// The name shown in tables: the method's, or the ablation's for an overlay.
    pub fn display(&self) -> &str {
        match &self.ablation {
            Some(a) => &a.display,
            None => &self.meta.display,
        }
    }
}

/// `[profile]`: how much work one cell does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// `quick` or `paper` (equals the file stem).
    pub name: String,
    /// Expert demonstrations generated per task and seed.
    pub demos_per_task: usize,
    /// Evaluation rollouts per task and seed on the training distribution.
    pub rollouts_per_task: usize,
    /// Unseen transparent objects evaluated (Table III).
    pub unseen_objects: usize,
    /// Rollouts per unseen object.
    pub unseen_rollouts_per_object: usize,
    /// Optimizer steps per trained policy (shared by reasoner and executor, see
    /// [`TrainBudget::executor_share`]).
    pub train_steps: u64,
    /// Evaluation horizon per rollout (s, simulated time).
    pub max_episode_s: f64,
    /// Seeds of the matrix.
    pub seeds: Vec<u64>,
    /// The order-only aliased decision of every task (docs/tasks.md#order-decisions): with
    /// `"random"` the demos and the held-out decision episodes start with it, so Fig. 3 gets
    /// a `<task>.proceed-vs-tap-light-again` family that only the order of the wrench history
    /// decides. `"off"` (the default; not written out) leaves every episode as before.
    #[serde(
        default,
        skip_serializing_if = "hire_sim::expert::OrderDecision::is_off"
    )]
    pub order_decision: hire_sim::expert::OrderDecision,
    /// Held-out expert episodes whose aliased decision states Fig. 3 scores (default, and
    /// not written out: `rollouts_per_task`). A Fig. 3 profile sets it above the policy
    /// rollouts, which it does not need many of.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decision_episodes: Option<usize>,
}

impl Profile {
    /// How many held-out expert episodes Fig. 3 scores: `decision_episodes`, or
    /// `rollouts_per_task` without it (at least 1).
    pub fn decision_episode_count(&self) -> usize {
        self.decision_episodes
            .unwrap_or(self.rollouts_per_task)
            .max(1)
    }
}

/// `[matrix]`: which cells a profile runs by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatrixSelection {
    /// Methods (each with its unablated cells).
    pub methods: Vec<String>,
    /// Tasks.
    pub tasks: Vec<String>,
    /// Ablations of `hire` (each adds cells for every task and seed).
    #[serde(default)]
    pub ablations: Vec<String>,
}

/// A loaded profile file.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileConfig {
    /// `[profile]`.
    pub profile: Profile,
    /// `[matrix]`.
    pub matrix: MatrixSelection,
    /// `[protocol]` (default: behaviour cloning), see [`crate::protocol`].
    pub protocol: crate::protocol::Protocol,
    /// The file it came from.
    pub file: String,
}

impl ProfileConfig {
    /// Parse and check a loaded document.
    pub fn from_doc(doc: &ConfigDoc) -> Result<Self> {
        check_keys(doc, "", &["profile", "matrix", "protocol"])?;
        let profile: Profile = doc.get("profile")?;
        let matrix: MatrixSelection = doc.get("matrix")?;
        let protocol: crate::protocol::Protocol = doc.get_or_default("protocol")?;
        protocol.validate(doc.source_of("protocol"))?;
        let bad = |key: &str, msg: String| -> Error { doc.site(key).error(msg).into() };
        if profile.seeds.is_empty() {
            return Err(bad("profile.seeds", "at least one seed is needed".into()));
        }
        if profile.rollouts_per_task == 0 || profile.demos_per_task == 0 {
            return Err(bad(
                "profile",
                "demos_per_task and rollouts_per_task must be ≥ 1".into(),
            ));
        }
        if profile.decision_episodes == Some(0) {
            return Err(bad(
                "profile.decision_episodes",
                "must be ≥ 1 (leave it out to use rollouts_per_task)".into(),
            ));
        }
        if profile.max_episode_s.is_nan() || profile.max_episode_s <= 0.0 {
            return Err(bad("profile.max_episode_s", "must be > 0 s".into()));
        }
        for t in &matrix.tasks {
            if !TASKS.contains(&t.as_str()) {
                return Err(bad(
                    "matrix.tasks",
                    format!("unknown task `{t}`; tasks: {}", TASKS.join(", ")),
                ));
            }
        }
        Ok(ProfileConfig {
            profile,
            matrix,
            protocol,
            file: doc.name().to_string(),
        })
    }
}

/// Reject keys of the table at `prefix` (`""` = top level) that are not in `allowed`.
fn check_keys(doc: &ConfigDoc, prefix: &str, allowed: &[&str]) -> Result<()> {
    let table = if prefix.is_empty() {
        Some(doc.table())
    } else {
        doc.get_value(prefix).and_then(|v| v.as_table())
    };
    if let Some(t) = table {
        for k in t.keys() {
            if !allowed.contains(&k.as_str()) {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                return Err(doc
                    .site(&key)
                    .error(format!(
                        "unknown key; expected one of: {}",
                        allowed.join(", ")
                    ))
                    .into());
            }
        }
    }
    Ok(())
}

/// The configs directory: finds and loads method, ablation and profile files.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The directory (usually `configs/`).
    pub dir: PathBuf,
}

impl Experiment {
    /// Configs under `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Experiment { dir: dir.into() }
    }

    /// Path of a method's config: `hire.toml` or `baselines/<method>.toml`.
    pub fn method_path(&self, method: &str) -> PathBuf {
        if method == "hire" {
            self.dir.join("hire.toml")
        } else {
            self.dir.join("baselines").join(format!("{method}.toml"))
        }
    }

    /// Path of an ablation overlay.
    pub fn ablation_path(&self, ablation: &str) -> PathBuf {
        self.dir.join("ablations").join(format!("{ablation}.toml"))
    }

    /// Path of a profile: a name (`quick`) maps to `profiles/<name>.toml`; a path ending in
    /// `.toml` is used as it is.
    pub fn profile_path(&self, profile: &str) -> PathBuf {
        if profile.ends_with(".toml") {
            PathBuf::from(profile)
        } else {
            self.dir.join("profiles").join(format!("{profile}.toml"))
        }
    }

    /// Load `method`, with `ablation` laid over it (ablations apply to `hire` only).
    pub fn method(&self, method: &str, ablation: Option<&str>) -> Result<MethodConfig> {
        let path = match ablation {
            None => self.method_path(method),
            Some(a) if method == "hire" => self.ablation_path(a),
            Some(a) => {
                return Err(Error::Invalid(format!(
                    "ablation `{a}` applies to `hire` only, not to `{method}`"
                )))
            }
        };
        if !path.exists() {
            let what = if ablation.is_some() {
                "ablation"
            } else {
                "method"
            };
            return Err(Error::Invalid(format!(
                "no {what} config {}; known: {}",
                path.display(),
                self.known(ablation.is_some()).join(", ")
            )));
        }
        let cfg = MethodConfig::from_doc(ConfigDoc::load(&path)?)?;
        let file = path.display().to_string();
        let stem = file_stem(&path);
        match (ablation, &cfg.ablation) {
            (Some(_), None) => Err(Error::Config {
                file,
                message: "an ablation overlay needs an `[ablation]` section".into(),
            }),
            (Some(_), Some(a)) if a.name != stem => Err(Error::Config {
                file,
                message: format!("ablation.name = `{}` but the file is `{stem}.toml`", a.name),
            }),
            (None, _) if cfg.meta.name != stem => Err(Error::Config {
                file,
                message: format!(
                    "method.name = `{}` but the file is `{stem}.toml`",
                    cfg.meta.name
                ),
            }),
            (None, Some(_)) => Err(Error::Config {
                file,
                message: "a method config must not have an `[ablation]` section".into(),
            }),
            _ => Ok(cfg),
        }
    }

    /// Load a profile by name or path.
    pub fn profile(&self, profile: &str) -> Result<ProfileConfig> {
        let path = self.profile_path(profile);
        let doc = ConfigDoc::load(&path)?;
        ProfileConfig::from_doc(&doc)
    }

    /// Every method with a config file (`hire.toml`, `baselines/*.toml`), in table order:
    /// by `[method] rank`, then by name. The configs directory is the list.
    pub fn methods(&self) -> Result<Vec<String>> {
        self.ranked(false)
    }

    /// Every ablation or variant overlay (`ablations/*.toml`), in table order: by
    /// `[ablation] rank`, then by name.
    pub fn ablations(&self) -> Result<Vec<String>> {
        self.ranked(true)
    }

    fn ranked(&self, ablations: bool) -> Result<Vec<String>> {
        let mut out = Vec::new();
        for name in self.known(ablations) {
            let cfg = if ablations {
                self.method("hire", Some(&name))?
            } else {
                self.method(&name, None)?
            };
            let rank = if ablations {
                cfg.ablation.as_ref().and_then(|a| a.rank)
            } else {
                cfg.meta.rank
            };
            out.push((rank.unwrap_or(u32::MAX), name));
        }
        out.sort();
        Ok(out.into_iter().map(|(_, n)| n).collect())
    }

    /// Method (or ablation) names that have a config file, sorted by name.
    pub fn known(&self, ablations: bool) -> Vec<String> {
        let dir = if ablations {
            self.dir.join("ablations")
        } else {
            self.dir.join("baselines")
        };
        let mut out: Vec<String> = list_toml(&dir).iter().map(|p| file_stem(p)).collect();
        if !ablations && self.dir.join("hire.toml").exists() {
            out.push("hire".into());
        }
        out.sort();
        out
    }

    /// Every `.toml` file under the configs directory (recursively), sorted.
    pub fn all_files(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        walk_toml(&self.dir, &mut out);
        out.sort();
        out
    }
}

fn file_stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn list_toml(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    out.sort();
    out
}

fn walk_toml(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            walk_toml(&p, out);
        } else if p.extension().is_some_and(|e| e == "toml") {
            out.push(p);
        }
    }
}

/// Check the parts of `cfg` that have a registry in `hire-core` against the linked plugins:
/// resampler, arbiter and controller are built from their parameters (so bad parameters are
/// caught, naming file and key); history encoder and manifolds are looked up by name (building
/// them needs a parameter store or a contact entry). Call [`crate::link_plugins`] first.
/// Parts without a core registry (`reasoner`, `executor`) are left to their crates.
/// Returns `key = type` for each part checked.
pub fn check_plugins(cfg: &MethodConfig) -> Result<Vec<String>> {
    use hire_core::registry::{
        ArbiterPlugin, ControllerPlugin, HistoryEncoderPlugin, ManifoldPlugin, ResamplerPlugin,
    };
    let mut done = Vec::new();
    let mut note = |key: &str, part: &PartConfig| done.push(format!("{key} = {}", part.type_name));
    if let Some(p) = cfg.part("resampler") {
        ResamplerPlugin::build(p)?;
        note("resampler", p);
    }
    if let Some(p) = cfg.part("encoder") {
        HistoryEncoderPlugin::find(p)?;
        note("encoder", p);
    }
    if let Some(p) = cfg.part("arbiter") {
        ArbiterPlugin::build(p)?;
        note("arbiter", p);
    }
    if let Some(p) = cfg.part("controller") {
        ControllerPlugin::build(p, &cfg.limits)?;
        note("controller", p);
    }
    for (task, p) in &cfg.manifolds {
        ManifoldPlugin::find(p)?;
        note(&format!("manifold.{task}"), p);
    }
    Ok(done)
}
