//! `rdp`'s `[policy.reasoner]` / `[policy.executor]` keys, the network configs they build and
//! the dataset statistics stored with the checkpoints.

use super::*;

/// `[policy.reasoner]` keys of `rdp` (`type = "rdp-slow"`) beside the backbone sizes
/// ([`BACKBONE_SIZE_KEYS`]; no `window_s`: the slow policy reads no wrench history).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RdpLatentParams {
    /// Latent tokens `L` per chunk.
    pub latent_tokens: usize,
    /// Latent token width `D`.
    pub latent_dim: usize,
}

pub(super) fn default_rate() -> f64 {
    50.0
}
pub(super) fn default_enc_hidden() -> usize {
    128
}
pub(super) fn default_l2() -> f64 {
    1e-3
}

/// `[policy.executor]` of `rdp` (`type = "rdp-fast"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RdpFastParams {
    /// Decoder rate (Hz): one GRU step per fast tick.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// GRU hidden width.
    pub gru_hidden: usize,
    /// Tokenizer-encoder MLP hidden width.
    #[serde(default = "default_enc_hidden")]
    pub encoder_hidden: usize,
    /// Latent L2 penalty weight.
    #[serde(default = "default_l2")]
    pub latent_l2: f64,
}

/// Spacing of chunk actions (s): 10 Hz, as the demonstrations.
pub(super) const CHUNK_DT_S: f64 = 0.1;
pub(super) const TOK: &str = "tokenizer";
pub(super) const TOK_FORMAT: &str = "hire-baselines/rdp-tokenizer/1";
pub(super) const SLOW: &str = "slow";
pub(super) const SLOW_FORMAT: &str = "hire-baselines/rdp-slow/1";

/// Normalization statistics of the tokenizer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenizerStats {
    /// Mean of each relative action value (m, rad, 1).
    pub action_mean: Vec<f64>,
    /// Std of each relative action value, floored at 1e-3.
    pub action_std: Vec<f64>,
    /// Force scale (N).
    pub force_scale: f64,
    /// Moment scale (N·m).
    pub moment_scale: f64,
}

/// Normalization statistics of the latent (per latent dimension).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentStats {
    /// Mean per latent dimension.
    pub mean: Vec<f64>,
    /// Std per latent dimension, floored at 1e-3.
    pub std: Vec<f64>,
}

/// Both networks' configs from the method's parts.
pub fn configs(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
) -> Result<(TokenizerConfig, LatentPolicyConfig)> {
    let (rp, ep) = crate::common::reasoner_and_executor(
        parts,
        "rdp",
        "rdp-fast",
        "RDP's fast decoder, the tokenizer's GRU decoder",
    )?;
    let (s, l): (BackboneParams, RdpLatentParams) = split_params(rp, BACKBONE_SIZE_KEYS)?;
    let f: RdpFastParams = ep.params()?;
    let tok = TokenizerConfig {
        chunk: s.chunk,
        chunk_dt_s: CHUNK_DT_S,
        latent_tokens: l.latent_tokens,
        latent_dim: l.latent_dim,
        encoder_hidden: f.encoder_hidden,
        gru_hidden: f.gru_hidden,
        rate_hz: f.rate_hz,
        latent_l2: f.latent_l2,
        seed,
    };
    tok.validate().map_err(|m| ep.error(m))?;
    let obs = ObsConfig {
        image_size: s.image_size,
        patch: s.patch,
        max_words: s.max_words,
        vocab: s.vocab,
        keypoints: s.keypoints,
        ..ObsConfig::default()
    };
    obs.validate().map_err(|e| rp.error(e.to_string()))?;
    if s.width == 0 || s.heads == 0 || !s.width.is_multiple_of(s.heads) {
        return Err(rp
            .error(format!(
                "width = {} must be a positive multiple of heads = {}",
                s.width, s.heads
            ))
            .into());
    }
    if s.flow_steps == 0 {
        return Err(rp.error("flow_steps must be ≥ 1").into());
    }
    if let Some(why) = hire_isr::residual::scale_error(s.residual_scale) {
        return Err(rp.error(format!("residual_scale = {why}")).into());
    }
    let slow = LatentPolicyConfig {
        obs,
        width: s.width,
        layers: s.layers,
        heads: s.heads,
        expert: ExpertConfig {
            layers: s.expert_layers,
            heads: s.heads,
            horizon: l.latent_tokens,
            flow_steps: s.flow_steps,
            chunk_dt_s: CHUNK_DT_S,
            residual_scale: s.residual_scale,
            ..ExpertConfig::default()
        },
        latent_dim: l.latent_dim,
        seed,
    };
    Ok((tok, slow))
}
