//! The reasoner keys every ISR-backbone baseline shares and their mapping onto
//! [`hire_isr::IsrConfig`] (the same mapping the sim pipeline uses for HIRE, so every method
//! gets the same backbone size), the training budget as a [`hire_isr::TrainConfig`], and
//! ISR-model training with resume.

use crate::error::{Error, Result};
use crate::method::{Budget, TrainRequest};
use candle_core::Device;
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_isr::{IsrConfig, IsrDataset, IsrModel, IsrReasoner, NormStats, TrainConfig};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Keys of `[policy.reasoner]` that size the shared backbone and action expert.
pub const BACKBONE_KEYS: [&str; 11] = [
    "window_s",
    "width",
    "layers",
    "heads",
    "image_size",
    "patch",
    "max_words",
    "vocab",
    "chunk",
    "flow_steps",
    "expert_layers",
];

fn default_window() -> f64 {
    20.0
}

/// The backbone and action-expert sizes every ISR-backbone baseline shares with HIRE
/// (`configs/hire.toml` `[policy.reasoner]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneParams {
    /// Causal wrench-history window the ISR data pipeline resamples (s).
    #[serde(default = "default_window")]
    pub window_s: f64,
    /// Backbone width `D`.
    pub width: usize,
    /// Backbone transformer layers.
    pub layers: usize,
    /// Backbone heads.
    pub heads: usize,
    /// Image side (pixels).
    pub image_size: usize,
    /// Patch side (pixels).
    pub patch: usize,
    /// Instruction words.
    pub max_words: usize,
    /// Hashed vocabulary.
    pub vocab: usize,
    /// Chunk length `H` (actions at 10 Hz).
    pub chunk: usize,
    /// Euler steps at inference.
    pub flow_steps: usize,
    /// Action-expert layers.
    pub expert_layers: usize,
}

/// Split a part's parameters into the shared backbone keys (`B`) and the method's own (`M`);
/// both are deserialized with `deny_unknown_fields`, so a typo names its file and key.
pub fn split_params<B: DeserializeOwned, M: DeserializeOwned>(
    part: &PartConfig,
    base_keys: &[&str],
) -> hire_core::Result<(B, M)> {
    let mut a = part.clone();
    let mut b = part.clone();
    a.params.retain(|k, _| base_keys.contains(&k));
    b.params.retain(|k, _| !base_keys.contains(&k));
    Ok((a.params()?, b.params()?))
}

/// The `[policy.reasoner]` and `[policy.executor]` parts of a two-network method whose
/// executor must be of type `executor_type`; `why` says what that executor is, for the error.
pub fn reasoner_and_executor<'a>(
    parts: &'a BTreeMap<String, PartConfig>,
    method: &str,
    executor_type: &str,
    why: &str,
) -> Result<(&'a PartConfig, &'a PartConfig)> {
    let rp = parts.get("reasoner").ok_or_else(|| {
        Error::invalid(format!("{method} config"), "`[policy.reasoner]` is missing")
    })?;
    let ep = parts.get("executor").ok_or_else(|| {
        Error::invalid(
            format!("{method} config"),
            format!("`[policy.executor] type = \"{executor_type}\"` is missing: {why}"),
        )
    })?;
    if ep.type_name != executor_type {
        return Err(ep
            .error(format!(
                "`{}`: {method}'s executor must be `{executor_type}` ({why})",
                ep.type_name
            ))
            .into());
    }
    Ok((rp, ep))
}

/// A TOML table from text (static, known-good snippets).
pub fn table(text: &str) -> toml::Table {
    text.parse().unwrap_or_default()
}

/// A part as a table with its `type` (for an [`IsrConfig`] part slot).
pub fn table_of(part: &PartConfig) -> toml::Table {
    let mut t = part.params.clone();
    t.insert("type".into(), toml::Value::String(part.type_name.clone()));
    t
}

/// The [`IsrConfig`] of the shared sizes: what `hire-bench`'s `isr_config` builds for HIRE,
/// before the method's force input is chosen (`small-transformer` backbone, default
/// observation views/channels, default resampler and encoder).
pub fn base_isr_config(p: &BackboneParams, seed: u64) -> IsrConfig {
    let mut cfg = IsrConfig {
        window_s: p.window_s,
        seed,
        ..IsrConfig::default()
    };
    cfg.backbone = table(&format!(
        "type = \"small-transformer\"\nwidth = {}\nlayers = {}\nheads = {}",
        p.width, p.layers, p.heads
    ));
    cfg.obs.image_size = p.image_size;
    cfg.obs.patch = p.patch;
    cfg.obs.max_words = p.max_words;
    cfg.obs.vocab = p.vocab;
    cfg.expert.horizon = p.chunk;
    cfg.expert.flow_steps = p.flow_steps;
    cfg.expert.layers = p.expert_layers;
    cfg
}

/// Validate an ISR config built from `part`, naming the part's file on error.
pub fn validated(cfg: IsrConfig, part: &PartConfig) -> hire_core::Result<IsrConfig> {
    cfg.validate().map_err(|e| {
        part.error(format!(
            "`[policy.reasoner]` gives an invalid backbone/expert: {e}"
        ))
    })?;
    Ok(cfg)
}

/// The budget as an ISR [`TrainConfig`] for `steps` steps (the mapping the sim pipeline uses
/// for HIRE: a checkpoint every quarter, cosine decay to 10 %).
pub fn train_config(b: &Budget, steps: usize, seed: u64, progress: bool) -> TrainConfig {
    TrainConfig {
        steps: steps.max(1),
        batch_size: b.batch_size,
        lr: b.learning_rate,
        weight_decay: b.weight_decay,
        warmup_steps: b.warmup_steps,
        grad_clip: b.grad_clip,
        seed,
        checkpoint_every: (steps / 4).max(1),
        progress,
        ..TrainConfig::default()
    }
}

/// Sub-directory of the ISR-model checkpoint inside a method's checkpoint dir.
pub const ISR_DIR: &str = "isr";

/// Train an [`IsrModel`] of config `cfg` on the demos of `req` for `steps` steps under
/// `req.dir/isr`, resuming from a checkpoint there (whose config must equal `cfg`).
pub fn train_isr_model(
    cfg: &IsrConfig,
    req: &TrainRequest<'_>,
    steps: usize,
    data: &IsrDataset,
    norm: &NormStats,
) -> Result<()> {
    let dir = req.dir.join(ISR_DIR);
    let device = Device::Cpu;
    let tcfg = train_config(&req.budget, steps, req.seed, req.progress);
    let mut trainer = if dir.join(hire_isr::checkpoint::CONFIG_FILE).exists() {
        hire_isr::Trainer::resume(&dir, Some(cfg), Some(tcfg), &device)?
    } else {
        hire_isr::Trainer::new(IsrModel::new(cfg, norm, &device)?, tcfg)?
    };
    trainer.train(data, Some(&dir))?;
    Ok(())
}

/// Load the ISR-model reasoner from `dir/isr`, checking its config against `expected`.
pub fn load_isr_reasoner(dir: &Path, expected: &IsrConfig, seed: u64) -> Result<IsrReasoner> {
    Ok(IsrReasoner::load(
        &dir.join(ISR_DIR),
        Some(expected),
        &Device::Cpu,
        seed,
    )?)
}

/// An empty-episodes check with a message that says what to do.
pub fn need_samples(episodes: &[Episode], method: &str) -> Result<IsrDataset> {
    let data = IsrDataset::new(episodes.to_vec());
    if data.is_empty() {
        return Err(Error::invalid(
            format!("{method} training data"),
            "the demos have no reasoner sample with a target chunk: generate demos first",
        ));
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(reasoner: bool, executor: Option<&str>) -> BTreeMap<String, PartConfig> {
        let mut m = BTreeMap::new();
        if reasoner {
            m.insert(
                "reasoner".into(),
                PartConfig::parse("type = \"rdp\"").unwrap(),
            );
        }
        if let Some(t) = executor {
            m.insert(
                "executor".into(),
                PartConfig::parse(&format!("type = \"{t}\"")).unwrap(),
            );
        }
        m
    }

    #[test]
    fn reasoner_and_executor_names_what_is_missing_or_wrong() {
        let ok = parts(true, Some("rdp-fast"));
        let (r, e) = reasoner_and_executor(&ok, "rdp", "rdp-fast", "the decoder").unwrap();
        assert_eq!(
            (r.type_name.as_str(), e.type_name.as_str()),
            ("rdp", "rdp-fast")
        );
        let err = |p| {
            reasoner_and_executor(&p, "rdp", "rdp-fast", "the decoder")
                .unwrap_err()
                .to_string()
        };
        assert!(err(parts(false, Some("rdp-fast"))).contains("[policy.reasoner]"));
        let missing = err(parts(true, None));
        assert!(
            missing.contains("[policy.executor] type = \"rdp-fast\"")
                && missing.contains("the decoder"),
            "{missing}"
        );
        let wrong = err(parts(true, Some("ime")));
        assert!(
            wrong.contains("`ime`") && wrong.contains("must be `rdp-fast`"),
            "{wrong}"
        );
    }
}
