//! Configuration of the IME network and its training: sizes (defaults in docs/architecture.md#default-sizes), the
//! physical scales that normalize inputs and targets, loss weights and ablation switches.

use serde::{Deserialize, Serialize};

/// Which visual encoder reads the wrist view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VisualEncoder {
    /// Three stride-2 3×3 convolutions (`channels`), global average pool, linear to `visual_dim`.
    SmallCnn,
    /// ResNet-18 (He et al. 2016: 7×7 stem, max pool, four stages of two basic blocks, 64–512
    /// channels), with GroupNorm in place of BatchNorm as Diffusion Policy (Chi et al. 2023)
    /// does for visuomotor policies (batch-1 inference, no running statistics), randomly
    /// initialized (no ImageNet weights exist for the 2-channel depth + intensity view),
    /// global average pool, linear to `visual_dim`.
    Resnet18,
    /// Spatial-softmax keypoints (`hire_isr::keypoints::SpatialSoftmax`): two 3×3
    /// convolutions (`channels[0]`, stride 2; `channels[1]`, stride 1), a 1×1 convolution to
    /// `channels[2]` feature maps, each map's softmax-expected image position (x, y), the
    /// `2 · channels[2]` coordinates → linear + ReLU to `visual_dim`. Where things are in the
    /// wrist view, which a global average pool discards.
    Keypoints,
    /// No visual input (an ablation; the visual feature is zero).
    None,
}

/// What the progress target ρ is measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RhoReference {
    /// `ρ* − ρ(contact entry)`: progress since onset.
    #[default]
    Entry,
    /// `ρ* − ρ(measured TCP pose at the tick)`: the lead of the command over the robot. The
    /// robot's own progress is in `H^E` (its motion relative to the entry), so with `Entry`
    /// the network must reproduce it and add a lead that is a few percent of it (on the latch
    /// ≈ 0.08 rad of up to 2 rad); here the lead is the whole target.
    Current,
}

/// Sizes and scales of the IME network. All scales are SI: they map physical quantities to
/// order-one network values (`x / scale`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImeNetConfig {
    /// Wrist image side (pixels); images are square, `image_channels` deep.
    pub image_size: usize,
    /// Channels per wrist pixel (hire-sim: depth, intensity).
    pub image_channels: usize,
    /// Visual encoder kind.
    pub visual: VisualEncoder,
    /// Conv channels of the small CNN.
    pub channels: [usize; 3],
    /// Visual feature width.
    pub visual_dim: usize,
    /// GRU hidden width.
    pub gru_hidden: usize,
    /// Steps of the physical history `H^E` (0.5 s at 50 Hz = 25).
    pub history_steps: usize,
    /// Width of the CCE the fusion is conditioned on (the ISR backbone width).
    pub cce_dim: usize,
    /// Hidden width of the fused MLP and heads.
    pub head_hidden: usize,
    /// Transverse dimension of the manifold this network commands.
    pub transverse_dim: usize,
    /// Force scale (N) for wrench inputs and `W_ref` targets.
    pub force_scale: f64,
    /// Moment scale (N·m) for wrench inputs and `W_ref` targets.
    pub moment_scale: f64,
    /// Position scale (m) for relative motion inputs.
    pub position_scale: f64,
    /// Rotation scale (rad) for relative motion inputs.
    pub rotation_scale: f64,
    /// Scale of the ρ target `ρ* − ρ_ref` (m or rad, per manifold).
    pub rho_scale: f64,
    /// What `ρ_ref` is: the contact entry's chart value or the measured pose's.
    pub rho_reference: RhoReference,
    /// Scale of δ⊥ (m).
    pub delta_perp_scale: f64,
    /// A fifth head, a release logit: the executor asks the arbiter to hand authority back
    /// when it says "release" for `release_confirm_ticks` ticks in a row (`AuthorityArbiter::request_release`, docs/architecture.md#arbiter).
    /// (delete: the sentence ends on line 76; reflow the doc comment)It reads the fused features without training
    /// them (stop-gradient), so the other heads learn as without it. Off by default, so
    /// checkpoints written before it existed load unchanged; the `learned-release` variant
    /// (`configs/ablations/learned-release.toml`) turns it on.
    pub release_head: bool,
    /// The release target is 1 on the ticks of the last `release_window_s` seconds of a
    /// demonstrated interval that ended before its episode did, 0 elsewhere (s).
    pub release_window_s: f64,
    /// Consecutive ticks with release logit > 0 before the executor requests release.
    pub release_confirm_ticks: usize,
    /// Dwell augmentation (training data only; empty = off). For every released demo
    /// interval that ends in a transition run (an unload), and each `m` here, the ticks of
    /// a stretched copy are added in which the robot dwelt `m` more ticks in the state just
    /// before the transition (that `H^E` row repeated) while the expert's transition went on:
    /// dwell tick `d` takes the target of transition tick `⌊min(d, s)·(L−1)/s⌋` of `L`, with
    /// `s = min(m, history_steps)` (a window of held rows only looks the same however long
    /// the dwell, so the transition is complete when the window is full). Why: in
    /// closed loop an IME that has not started to unload stays in the pre-transition state
    /// (on the latch: pressing at the end-stop), a history no demo holds; there it should
    /// unload, not wait for a force drop that only its own unloading would cause.
    pub dwell_ticks: Vec<usize>,
}

impl Default for ImeNetConfig {
    fn default() -> Self {
        ImeNetConfig {
            image_size: 48,
            image_channels: 2,
            visual: VisualEncoder::SmallCnn,
            channels: [16, 32, 64],
            visual_dim: 64,
            gru_hidden: 64,
            history_steps: 25,
            cce_dim: 128,
            head_hidden: 128,
            transverse_dim: 2,
            force_scale: 5.0,
            moment_scale: 0.3,
            position_scale: 0.01,
            rotation_scale: 0.5,
            rho_scale: 0.01,
            rho_reference: RhoReference::Entry,
            delta_perp_scale: 0.003,
            release_head: false,
            release_window_s: 0.2,
            release_confirm_ticks: 3,
            dwell_ticks: Vec::new(),
        }
    }
}

impl ImeNetConfig {
    /// A tiny network for tests and probes: 16 × 16 images, channels 4, 8, 8, visual 8, GRU 8
    /// over 5 steps, CCE 6, heads 16; everything else default.
    pub fn tiny() -> Self {
        ImeNetConfig {
            image_size: 16,
            channels: [4, 8, 8],
            visual_dim: 8,
            gru_hidden: 8,
            history_steps: 5,
            cce_dim: 6,
            head_hidden: 16,
            ..ImeNetConfig::default()
        }
    }

    /// Check sizes and scales; the message says which field to fix.
    pub fn validate(&self) -> Result<(), String> {
        let sizes = [
            ("image_size", self.image_size),
            ("image_channels", self.image_channels),
            ("visual_dim", self.visual_dim),
            ("gru_hidden", self.gru_hidden),
            ("history_steps", self.history_steps),
            ("head_hidden", self.head_hidden),
        ];
        for (k, v) in sizes {
            if v == 0 {
                return Err(format!("`{k}` must be at least 1"));
            }
        }
        if self.visual == VisualEncoder::Resnet18 && self.image_size < 32 {
            return Err(
                "`image_size` must be at least 32 pixels for `resnet18` (stride 32)".into(),
            );
        }
        if self.image_size < 8 {
            return Err("`image_size` must be at least 8 pixels (three stride-2 convs)".into());
        }
        let scales = [
            ("force_scale", self.force_scale),
            ("moment_scale", self.moment_scale),
            ("position_scale", self.position_scale),
            ("rotation_scale", self.rotation_scale),
            ("rho_scale", self.rho_scale),
            ("delta_perp_scale", self.delta_perp_scale),
        ];
        for (k, v) in scales {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("`{k}` must be a finite positive number, got {v}"));
            }
        }
        if self.release_head {
            if !(self.release_window_s.is_finite() && self.release_window_s > 0.0) {
                return Err(format!(
                    "`release_window_s` must be a positive number of seconds, got {}",
                    self.release_window_s
                ));
            }
            if self.release_confirm_ticks == 0 {
                return Err("`release_confirm_ticks` must be at least 1".into());
            }
        }
        Ok(())
    }

    /// Width of the raw output vector: ρ (1) + δ⊥ + W_ref (6) + S logits (6) + the release
    /// logit (1, with `release_head`).
    pub fn output_dim(&self) -> usize {
        1 + self.transverse_dim + 12 + usize::from(self.release_head)
    }
}

/// Weights of `λρ SmoothL1(ρ) + λ⊥ SmoothL1(δ⊥) + λW MSE(W) + λS BCE(S)` (`+ λR BCE(R)`
/// with the release head).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossWeights {
    /// λρ.
    pub rho: f64,
    /// λ⊥.
    pub delta_perp: f64,
    /// λW.
    pub wrench: f64,
    /// λS.
    pub selection: f64,
    /// λR, the release head's BCE (used only with `release_head`).
    pub release: f64,
    /// Weight of the release head's positive ticks in its BCE. Release ticks are rare (on the
    /// latch 10 of ≈ 200 per interval), and a head fit to that prior stays below the 0.5
    /// threshold everywhere; 10 puts the threshold near even odds at that rate.
    pub release_pos_weight: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights {
            rho: 1.0,
            delta_perp: 1.0,
            wrench: 0.5,
            selection: 0.2,
            release: 0.2,
            release_pos_weight: 10.0,
        }
    }
}

/// Ablation switches of the executor (config, never code forks).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImeAblation {
    /// `no-cce`: the latched CCE is replaced by zeros (train and run time).
    pub no_cce: bool,
    /// `no-wrench-regulation`: S is forced to all-motion, W_ref to zero.
    pub no_wrench_regulation: bool,
}

/// Training hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImeTrainConfig {
    /// Optimizer steps.
    pub steps: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Peak AdamW learning rate (cosine decay to 10 % after a linear warm-up).
    pub lr: f64,
    /// Warm-up steps.
    pub warmup: usize,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Global gradient-norm clip.
    pub grad_clip: f64,
    /// Seed for initialization and batch sampling.
    pub seed: u64,
    /// Write a checkpoint every this many steps (0 = only at the end).
    pub checkpoint_every: usize,
    /// Loss weights.
    pub loss: LossWeights,
    /// A fingerprint of the training set (e.g. [`crate::method::train::data_fingerprint`]),
    /// stored in the checkpoint. A checkpoint stored with another fingerprint is not resumed:
    /// training starts over. `None`: any checkpoint in the dir is resumed.
    pub data: Option<String>,
}

impl Default for ImeTrainConfig {
    fn default() -> Self {
        ImeTrainConfig {
            steps: 2000,
            batch_size: 32,
            lr: 1e-3,
            warmup: 100,
            weight_decay: 1e-4,
            grad_clip: 1.0,
            seed: 0,
            checkpoint_every: 500,
            loss: LossWeights::default(),
            data: None,
        }
    }
}
