//! `fm-vla`'s `[policy.reasoner]` keys and the model config they build.

use super::*;

/// `[policy.reasoner]` keys of `fm-vla` beyond the shared backbone keys.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FmVlaParams {
    /// Wrench-history window (s).
    pub history_s: f64,
    /// VAE latent size per memory token.
    pub vae_latent: usize,
    /// Memory tokens = history segments.
    pub memory_tokens: usize,
    /// Decision states in the state history.
    pub state_history: usize,
    /// Fraction of the budget's steps spent pretraining the VAE.
    #[serde(default = "default_vae_share")]
    pub vae_pretrain_share: f64,
    /// VAE hidden width.
    #[serde(default = "default_vae_hidden")]
    pub vae_hidden: usize,
    /// KL weight β.
    #[serde(default = "default_kl_weight")]
    pub vae_kl_weight: f64,
}

pub(super) fn default_vae_share() -> f64 {
    0.2
}
pub(super) fn default_vae_hidden() -> usize {
    256
}
pub(super) fn default_kl_weight() -> f64 {
    0.01
}

/// The force VAE's sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VaeConfig {
    /// Segments of the history (= memory tokens).
    pub segments: usize,
    /// Bins per segment.
    pub segment_bins: usize,
    /// Latent size.
    pub latent: usize,
    /// Hidden width.
    pub hidden: usize,
    /// KL weight β.
    pub kl_weight: f64,
}

/// Everything that defines an FM-VLA model (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FmVlaConfig {
    /// Backbone, observation, expert sizes and the history resampler/window.
    pub isr: IsrConfig,
    /// The force VAE.
    pub vae: VaeConfig,
    /// Decision states in the state history.
    pub state_history: usize,
    /// Fraction of the steps that pretrain the VAE.
    pub vae_share: f64,
}

impl FmVlaConfig {
    /// From `[policy.reasoner]`.
    pub fn from_part(part: &PartConfig, seed: u64) -> hire_core::Result<Self> {
        let (bp, p): (BackboneParams, FmVlaParams) = split_params(part, &BACKBONE_KEYS)?;
        let mut isr = base_isr_config(&bp, seed);
        isr.window_s = p.history_s;
        isr.encoder = table("type = \"none\"");
        isr.forecast.lambda = 0.0;
        let isr = validated(isr, part)?;
        let bins = isr.num_bins().map_err(|e| part.error(e.to_string()))?;
        if p.memory_tokens == 0 || !bins.is_multiple_of(p.memory_tokens) {
            return Err(part.error(format!(
                "memory_tokens = {} must divide the {bins} history bins ({} s at 25 Hz)",
                p.memory_tokens, p.history_s
            )));
        }
        let cfg = FmVlaConfig {
            vae: VaeConfig {
                segments: p.memory_tokens,
                segment_bins: bins / p.memory_tokens,
                latent: p.vae_latent,
                hidden: p.vae_hidden,
                kl_weight: p.vae_kl_weight,
            },
            state_history: p.state_history,
            vae_share: p.vae_pretrain_share,
            isr,
        };
        cfg.validate().map_err(|e| part.error(e.to_string()))?;
        Ok(cfg)
    }

    /// A tiny model on [`IsrConfig::tiny`] sizes (tests): 4 s history, 4 memory tokens.
    pub fn tiny() -> Self {
        let mut isr = IsrConfig::tiny();
        isr.encoder = table("type = \"none\"");
        isr.forecast.lambda = 0.0;
        FmVlaConfig {
            vae: VaeConfig {
                segments: 4,
                segment_bins: 25,
                latent: 8,
                hidden: 64,
                kl_weight: 0.01,
            },
            state_history: 3,
            vae_share: 0.2,
            isr,
        }
    }

    /// Check sizes.
    pub fn validate(&self) -> Result<()> {
        self.isr.validate()?;
        let v = &self.vae;
        if v.segments == 0 || v.segment_bins == 0 || v.latent == 0 || v.hidden == 0 {
            return Err(Error::invalid(
                "fm-vla vae",
                "memory_tokens, segment bins, vae_latent and vae_hidden must be ≥ 1",
            ));
        }
        if self.isr.num_bins()? != v.segments * v.segment_bins {
            return Err(Error::invalid(
                "fm-vla vae",
                format!(
                    "{} segments × {} bins do not cover the {} history bins",
                    v.segments,
                    v.segment_bins,
                    self.isr.num_bins()?
                ),
            ));
        }
        if v.kl_weight.is_nan() || v.kl_weight < 0.0 {
            return Err(Error::invalid("fm-vla vae_kl_weight", "must be ≥ 0"));
        }
        if self.state_history == 0 {
            return Err(Error::invalid("fm-vla state_history", "must be ≥ 1"));
        }
        if !(self.vae_share > 0.0 && self.vae_share < 1.0) {
            return Err(Error::invalid(
                "fm-vla vae_pretrain_share",
                format!("{}: must be in (0, 1)", self.vae_share),
            ));
        }
        Ok(())
    }

    /// `(vae_steps, policy_steps)` of a budget of `steps` optimizer steps.
    pub fn split_steps(&self, steps: usize) -> (usize, usize) {
        let vae = ((steps as f64 * self.vae_share).round() as usize).max(1);
        (vae, steps.saturating_sub(vae).max(1))
    }
}
