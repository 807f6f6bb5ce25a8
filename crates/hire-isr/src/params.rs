//! From a method's `[policy.*]` parts to an [`IsrConfig`]: the backbone keys every ISR-backbone
//! method shares (HIRE and the baselines built on the same backbone get the same sizes from the
//! same keys), HIRE's own reasoner keys, and the resampler and encoder parts.
//!
//! ```
//! use hire_core::config::PartConfig;
//! use hire_isr::params::{isr_config, BackboneParams};
//! let reasoner = PartConfig::parse(
//!     "type = \"isr\"\nwidth = 64\nlayers = 2\nheads = 4\nimage_size = 48\npatch = 12\n\
//!      max_words = 8\nvocab = 256\nchunk = 10\nflow_steps = 4\nexpert_layers = 1\n\
//!      forecast_weight = 0.1",
//! ).unwrap();
//! let cfg = isr_config(&reasoner, None, None, 7).unwrap();
//! assert_eq!((cfg.expert.horizon, cfg.seed), (10, 7));
//! assert!((cfg.forecast.lambda - 0.1).abs() < 1e-12);
//! assert_eq!(cfg.obs.keypoints, 0); // the default: no keypoint tokens
//! let mut kp = reasoner.clone();
//! kp.params.insert("keypoints".into(), toml::Value::Integer(16));
//! assert_eq!(isr_config(&kp, None, None, 7).unwrap().obs.keypoints, 16);
//! let mut bad = reasoner.clone();
//! bad.params.insert("forecast_wieght".into(), toml::Value::Float(0.1));
//! // A typo is named with its file, and with the keys it may have meant (own and backbone).
//! let err = isr_config(&bad, None, None, 0).unwrap_err().to_string();
//! assert!(err.contains("forecast_wieght") && err.contains("`forecast_weight`"), "{err}");
//! assert!(err.contains("`expert_layers`"), "{err}");
//! ```

use crate::IsrConfig;
use hire_core::config::PartConfig;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Keys of `[policy.reasoner]` that size the shared backbone and action expert (`window_s`
/// first: [`BACKBONE_SIZE_KEYS`] are the rest).
pub const BACKBONE_KEYS: [&str; 14] = [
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
    "keypoints",
    "noise_scale",
    "residual_scale",
];

/// [`BACKBONE_KEYS`] without `window_s`: the sizes of the methods whose backbone reads no
/// wrench history (`rdp`, `force-policy`). Split with these, a `window_s` key lands among the
/// method's own keys and is refused there as unknown; [`BackboneParams::window_s`] keeps its
/// default.
pub const BACKBONE_SIZE_KEYS: &[&str] = BACKBONE_KEYS.split_at(1).1;

fn default_window() -> f64 {
    20.0
}

/// The backbone and action-expert sizes every ISR-backbone method shares with HIRE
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
    /// Spatial-softmax keypoints per camera view ([`crate::keypoints`]; 0 = none, the
    /// default).
    #[serde(default)]
    pub keypoints: usize,
    /// σ of the flow noise at inference ([`crate::expert::ExpertConfig::noise_scale`];
    /// default 1).
    #[serde(default = "default_noise_scale")]
    pub noise_scale: f64,
    /// Residual flow's scale ([`crate::residual`], [`crate::expert::ExpertConfig::residual_scale`];
    /// 0, the default, is the plain flow): shared, so that every method on the backbone has
    /// the same action head.
    #[serde(default)]
    pub residual_scale: f64,
}

fn default_noise_scale() -> f64 {
    1.0
}

/// HIRE's own `[policy.reasoner]` keys beside the backbone sizes: the forecast head, the
/// next-contact head and the state's twist.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForecastParams {
    /// Future 25 Hz samples `H_F` the head predicts.
    #[serde(default = "default_forecast_horizon")]
    pub forecast_horizon: usize,
    /// Hidden width of the head.
    #[serde(default = "default_forecast_hidden")]
    pub forecast_hidden: usize,
    /// `λ_F`; 0 disables the head.
    #[serde(default)]
    pub forecast_weight: f64,
    /// `λ_C` of the next-contact head ([`crate::model::ContactConfig`]); 0 (the default)
    /// disables it.
    #[serde(default)]
    pub contact_weight: f64,
    /// Whether the state token includes the measured TCP twist
    /// ([`crate::backbone::ObsConfig::state_twist`]; default true).
    #[serde(default = "yes")]
    pub state_twist: bool,
}

fn yes() -> bool {
    true
}

fn default_forecast_horizon() -> usize {
    10
}
fn default_forecast_hidden() -> usize {
    256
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
    let base = a.params()?;
    let own = b.params().map_err(|e| with_base_keys(e, base_keys))?;
    Ok((base, own))
}

/// An unknown key among a method's own keys: name the shared keys too, which the method's
/// own parameters do not list.
fn with_base_keys(e: hire_core::Error, base_keys: &[&str]) -> hire_core::Error {
    match e {
        hire_core::Error::ConfigKey { file, key, message }
            if message.starts_with("unknown field") =>
        {
            let keys: Vec<String> = base_keys.iter().map(|k| format!("`{k}`")).collect();
            let keys = keys.join(", ");
            let message = message.trim_end();
            let message = match message.strip_suffix(", there are no fields") {
                Some(head) => format!("{head}, expected one of {keys}"),
                None => format!("{message}, or one of the backbone keys {keys}"),
            };
            hire_core::Error::ConfigKey { file, key, message }
        }
        other => other,
    }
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

/// The [`IsrConfig`] of the shared sizes, before the method's force input is chosen
/// (`small-transformer` backbone, default observation views/channels, default resampler and
/// encoder).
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
    cfg.obs.keypoints = p.keypoints;
    cfg.expert.horizon = p.chunk;
    cfg.expert.flow_steps = p.flow_steps;
    cfg.expert.noise_scale = p.noise_scale;
    cfg.expert.residual_scale = p.residual_scale;
    cfg.expert.layers = p.expert_layers;
    cfg
}

/// HIRE's ISR from its `[policy.reasoner]` (backbone keys + [`ForecastParams`]) and, when the
/// config has them, its `[policy.resampler]` and `[policy.encoder]`; validated, an error
/// naming the reasoner part's file.
pub fn isr_config(
    reasoner: &PartConfig,
    resampler: Option<&PartConfig>,
    encoder: Option<&PartConfig>,
    seed: u64,
) -> hire_core::Result<IsrConfig> {
    let (b, p): (BackboneParams, ForecastParams) = split_params(reasoner, &BACKBONE_KEYS)?;
    let mut cfg = base_isr_config(&b, seed);
    if let Some(r) = resampler {
        cfg.resampler = table_of(r);
    }
    if let Some(e) = encoder {
        cfg.encoder = table_of(e);
    }
    cfg.forecast.horizon = p.forecast_horizon;
    cfg.forecast.hidden = p.forecast_hidden;
    cfg.forecast.lambda = p.forecast_weight;
    cfg.contact.lambda = p.contact_weight;
    cfg.obs.state_twist = p.state_twist;
    cfg.validate()
        .map_err(|e| reasoner.error(format!("gives an invalid ISR: {e}")))?;
    Ok(cfg)
}
