//! The vision–language–state backbone: observation → prefix tokens → contextualized prefix.
//!
//! # How it works (default `small-transformer`; sizes in docs/architecture.md#default-sizes)
//! 1. [`ObsEncoding::from_observation`] turns an [`Observation`] into numbers: each configured
//!    view (`h × w × c`, default 48 × 48 × 2) → `(h/p)·(w/p)` flattened `p × p × c` patches
//!    (default 16 of 12 × 12); the instruction → up to `max_words` hashed word ids (FNV-1a of
//!    the lower-cased word, modulo `vocab`); the robot state → one vector (TCP position (m),
//!    rotation as axis-angle (rad), gripper (0..1), twist (m/s, rad/s; unless `state_twist =
//!    false`), world frame).
//! 2. The backbone embeds patches (linear + position), words (table + position) and the state
//!    (linear), with `keypoints > 0` one spatial-softmax keypoint token per view
//!    ([`crate::keypoints`]), appends the `K` force-event tokens (+ a type embedding), and runs pre-LN
//!    transformer blocks with a key mask over the whole prefix (missing views and padded words
//!    are masked), then a final LN.
//! 3. CCE = masked mean of the final prefix features (see [`crate::nn::masked_mean`]).
//!
//! A larger (pretrained) backbone implements [`Backbone`] and registers with
//! [`register_backbone!`](crate::register_backbone).

use crate::keypoints::KeypointStem;
use crate::nn::{linear, Block, LayerNorm, Linear};
use crate::{Error, Result};
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::VarBuilder;
use hire_core::config::PartConfig;
use hire_core::Observation;
use serde::{Deserialize, Serialize};

/// How observations are tokenized (shared by every backbone).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObsConfig {
    /// View names, in prefix order (missing views are masked out).
    pub views: Vec<String>,
    /// Image width and height (pixels).
    pub image_size: usize,
    /// Channels per pixel.
    pub channels: usize,
    /// Patch side (pixels); `image_size` must be a multiple.
    pub patch: usize,
    /// Maximum instruction words.
    pub max_words: usize,
    /// Hashed vocabulary size.
    pub vocab: usize,
    /// Append the current wrench to the state vector (forces × 0.1 N⁻¹, moments × 1 (N·m)⁻¹),
    /// for the `naive-force` baseline.
    pub state_wrench: bool,
    /// Include the measured TCP twist in the state vector (default). Without it the state is
    /// the pose and the gripper only, so the reasoner cannot continue the current motion from
    /// the measured velocity and must read where to go from the views.
    pub state_twist: bool,
    /// Spatial-softmax keypoints per view (0 = none): one more token per view, the expected
    /// image positions of `keypoints` learned feature maps ([`crate::keypoints`]).
    pub keypoints: usize,
}

impl Default for ObsConfig {
    fn default() -> Self {
        ObsConfig {
            views: vec!["global".into(), "wrist".into()],
            image_size: 48,
            channels: 2,
            patch: 12,
            max_words: 8,
            vocab: 1024,
            state_wrench: false,
            state_twist: true,
            keypoints: 0,
        }
    }
}

impl ObsConfig {
    /// Patches per view.
    pub fn patches_per_view(&self) -> usize {
        let n = self.image_size / self.patch.max(1);
        n * n
    }
    /// Patch tokens of all views (the prefix's first tokens).
    pub fn num_patches(&self) -> usize {
        self.views.len() * self.patches_per_view()
    }
    /// Values per patch.
    pub fn patch_dim(&self) -> usize {
        self.patch * self.patch * self.channels
    }
    /// Length of the state vector.
    pub fn state_dim(&self) -> usize {
        7 + if self.state_twist { 6 } else { 0 } + if self.state_wrench { 6 } else { 0 }
    }
    /// Check sizes.
    pub fn validate(&self) -> Result<()> {
        if self.patch == 0 || self.image_size == 0 || !self.image_size.is_multiple_of(self.patch) {
            return Err(Error::invalid(
                "obs",
                format!(
                    "image_size = {} must be a positive multiple of patch = {}",
                    self.image_size, self.patch
                ),
            ));
        }
        if self.keypoints > 0 && !self.image_size.is_multiple_of(2) {
            return Err(Error::invalid(
                "obs",
                format!(
                    "keypoints = {} need an even image_size (got {}); set keypoints = 0",
                    self.keypoints, self.image_size
                ),
            ));
        }
        if self.channels == 0 || self.vocab == 0 || self.views.is_empty() {
            return Err(Error::invalid(
                "obs",
                "channels, vocab and views must be non-empty / ≥ 1",
            ));
        }
        Ok(())
    }
}

/// Hash an instruction into at most `max_words` word ids (lower-cased, split on
/// non-alphanumerics, FNV-1a mod `vocab`).
pub fn hash_words(text: &str, max_words: usize, vocab: usize) -> Vec<u32> {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .take(max_words)
        .map(|w| (crate::nn::fnv1a(w.to_lowercase().as_bytes()) % vocab.max(1) as u64) as u32)
        .collect()
}

/// One observation as plain numbers (see the module docs for the layout).
#[derive(Debug, Clone, PartialEq)]
pub struct ObsEncoding {
    /// `[views · patches, patch_dim]`, row-major.
    pub patches: Vec<f32>,
    /// Per patch, 1 = present.
    pub patch_mask: Vec<f32>,
    /// `[max_words]` ids (0 where padded).
    pub words: Vec<u32>,
    /// Per word, 1 = present.
    pub word_mask: Vec<f32>,
    /// `[state_dim]`.
    pub state: Vec<f32>,
}

impl ObsEncoding {
    /// Tokenize an observation. Errors if a present view has the wrong size.
    pub fn from_observation(obs: &Observation, cfg: &ObsConfig) -> Result<Self> {
        let ppv = cfg.patches_per_view();
        let pd = cfg.patch_dim();
        let np = cfg.num_patches();
        let mut patches = vec![0f32; np * pd];
        let mut patch_mask = vec![0f32; np];
        let per_row = cfg.image_size / cfg.patch;
        for (vi, name) in cfg.views.iter().enumerate() {
            let Some(img) = obs.view(name) else { continue };
            if img.width != cfg.image_size
                || img.height != cfg.image_size
                || img.channels != cfg.channels
                || !img.is_consistent()
            {
                return Err(Error::invalid(
                    format!("view `{name}`"),
                    format!(
                        "{}×{}×{} image, the ISR config expects {s}×{s}×{c} (set obs.image_size / obs.channels)",
                        img.width, img.height, img.channels, s = cfg.image_size, c = cfg.channels
                    ),
                ));
            }
            for py in 0..per_row {
                for px in 0..per_row {
                    let pi = vi * ppv + py * per_row + px;
                    patch_mask[pi] = 1.0;
                    let dst = &mut patches[pi * pd..(pi + 1) * pd];
                    let mut k = 0;
                    for y in 0..cfg.patch {
                        let row = (py * cfg.patch + y) * img.width + px * cfg.patch;
                        let src = &img.data[row * img.channels..(row + cfg.patch) * img.channels];
                        dst[k..k + src.len()].copy_from_slice(src);
                        k += src.len();
                    }
                }
            }
        }
        let ids = hash_words(&obs.instruction, cfg.max_words, cfg.vocab);
        let mut words = vec![0u32; cfg.max_words];
        let mut word_mask = vec![0f32; cfg.max_words];
        for (i, id) in ids.iter().enumerate() {
            words[i] = *id;
            word_mask[i] = 1.0;
        }
        let p = obs.tcp_pose.translation.vector;
        let r = obs.tcp_pose.rotation.scaled_axis();
        let tw = obs.tcp_twist.as_vector();
        let twist: &[f64] = if cfg.state_twist { tw.as_slice() } else { &[] };
        let mut state: Vec<f32> = [p.x, p.y, p.z, r.x, r.y, r.z, obs.gripper]
            .iter()
            .chain(twist.iter())
            .map(|x| if x.is_finite() { *x as f32 } else { 0.0 })
            .collect();
        if cfg.state_wrench {
            let w = obs.wrench.as_vector();
            for i in 0..6 {
                let s = if i < 3 { 0.1 } else { 1.0 };
                state.push(if w[i].is_finite() {
                    (w[i] * s) as f32
                } else {
                    0.0
                });
            }
        }
        Ok(ObsEncoding {
            patches,
            patch_mask,
            words,
            word_mask,
            state,
        })
    }
}

/// A batch of tokenized observations as tensors.
#[derive(Debug, Clone)]
pub struct PrefixInputs {
    /// `[B, NP, patch_dim]` f32.
    pub patches: Tensor,
    /// `[B, NP]` f32 (1 = present).
    pub patch_mask: Tensor,
    /// `[B, W]` u32 word ids.
    pub words: Tensor,
    /// `[B, W]` f32.
    pub word_mask: Tensor,
    /// `[B, S]` f32.
    pub state: Tensor,
}

impl PrefixInputs {
    /// Stack encodings (all from one [`ObsConfig`]).
    pub fn from_encodings(es: &[&ObsEncoding], device: &Device) -> Result<Self> {
        let b = es.len();
        let first = es
            .first()
            .ok_or_else(|| Error::invalid("batch", "empty batch"))?;
        let np = first.patch_mask.len();
        let pd = first.patches.len() / np.max(1);
        let w = first.words.len();
        let s = first.state.len();
        let cat_f = |f: &dyn Fn(&ObsEncoding) -> &Vec<f32>| -> Vec<f32> {
            es.iter().flat_map(|e| f(e).iter().copied()).collect()
        };
        let words: Vec<u32> = es.iter().flat_map(|e| e.words.iter().copied()).collect();
        let t = |v: Vec<f32>, shape: &[usize]| Tensor::from_vec(v, shape, device);
        Ok(PrefixInputs {
            patches: t(cat_f(&|e| &e.patches), &[b, np, pd])?,
            patch_mask: t(cat_f(&|e| &e.patch_mask), &[b, np])?,
            words: Tensor::from_vec(words, (b, w), device)?,
            word_mask: t(cat_f(&|e| &e.word_mask), &[b, w])?,
            state: t(cat_f(&|e| &e.state), &[b, s])?,
        })
    }
}

/// The contextualized prefix.
#[derive(Debug, Clone)]
pub struct Prefix {
    /// `[B, P, D]` final prefix features.
    pub features: Tensor,
    /// `[B, P]` f32 validity (1 = real token).
    pub mask: Tensor,
}

/// A vision–language–state backbone that contextualizes the prefix (observation tokens and
/// the force-event tokens). Implement it to plug in a larger or pretrained model.
pub trait Backbone: Send + Sync {
    /// Token width `D` (force tokens must have this width).
    fn width(&self) -> usize;
    /// Prefix from tokenized observations and force tokens `[B, K, D]` (`K` may be 0).
    fn prefix(
        &self,
        inputs: &PrefixInputs,
        force_tokens: &Tensor,
        train: bool,
    ) -> candle_core::Result<Prefix>;
}

/// What a backbone is built with.
pub struct BackboneCtx<'a> {
    /// Parameter store.
    pub vb: VarBuilder<'a>,
    /// The observation tokenization.
    pub obs: &'a ObsConfig,
}

hire_core::declare_registry! {
    /// A registered [`Backbone`].
    pub struct BackbonePlugin for "Backbone", order 10, macro "backbone (hire_isr)",
        build fn(ctx: &BackboneCtx<'_>) -> Box<dyn Backbone>;
}

/// The backbone of `part` (`[backbone]`), its parameters under `vb`'s `backbone.` prefix.
pub fn build_backbone(
    part: &PartConfig,
    obs: &ObsConfig,
    vb: &VarBuilder<'_>,
) -> hire_core::Result<Box<dyn Backbone>> {
    BackbonePlugin::build(
        part,
        &BackboneCtx {
            vb: vb.pp("backbone"),
            obs,
        },
    )
}

/// Register a [`Backbone`]: `register_backbone!("name", "summary", |part, ctx| Ok(Box::new(..)))`.
#[macro_export]
macro_rules! register_backbone {
    ($name:expr, $summary:expr, $build:expr $(,)?) => {
        $crate::__inventory::submit! {
            $crate::backbone::BackbonePlugin::new($name, $summary, $build)
        }
    };
}

/// Parameters of `small-transformer` (defaults: docs/architecture.md#default-sizes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmallTransformerParams {
    /// Width `D`.
    pub width: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Heads.
    pub heads: usize,
    /// FFN multiplier.
    pub ffn_mult: usize,
}

impl Default for SmallTransformerParams {
    fn default() -> Self {
        SmallTransformerParams {
            width: 128,
            layers: 4,
            heads: 4,
            ffn_mult: 4,
        }
    }
}

/// The default backbone: linear patch embedding, (with `obs.keypoints > 0`) one spatial-softmax
/// keypoint token per view, hashed word embedding, a state token, the force tokens, pre-LN
/// transformer blocks.
#[derive(Debug, Clone)]
pub struct SmallTransformer {
    width: usize,
    patch_embed: Linear,
    patch_pos: Tensor,
    word_table: Tensor,
    word_pos: Tensor,
    state_embed: Linear,
    force_type: Tensor,
    keypoints: Option<KeypointStem>,
    blocks: Vec<Block>,
    ln_f: LayerNorm,
}

impl SmallTransformer {
    /// Build under `vb`.
    pub fn new(
        p: &SmallTransformerParams,
        obs: &ObsConfig,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        if p.width == 0 || p.heads == 0 || !p.width.is_multiple_of(p.heads) {
            candle_core::bail!(
                "width = {} must be a positive multiple of heads = {}",
                p.width,
                p.heads
            );
        }
        let d = p.width;
        let np = obs.num_patches();
        let init = candle_nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        Ok(SmallTransformer {
            width: d,
            patch_embed: linear(obs.patch_dim(), d, vb.pp("patch_embed"))?,
            patch_pos: vb.get_with_hints((np, d), "patch_pos", init)?,
            word_table: vb.get_with_hints((obs.vocab, d), "word_table", init)?,
            word_pos: vb.get_with_hints((obs.max_words, d), "word_pos", init)?,
            state_embed: linear(obs.state_dim(), d, vb.pp("state_embed"))?,
            force_type: vb.get_with_hints((1, d), "force_type", init)?,
            keypoints: (obs.keypoints > 0)
                .then(|| KeypointStem::new(obs, d, vb.pp("keypoints")))
                .transpose()?,
            blocks: (0..p.layers)
                .map(|i| Block::new(d, p.heads, p.ffn_mult, vb.pp(format!("block{i}"))))
                .collect::<candle_core::Result<_>>()?,
            ln_f: LayerNorm::new(d, vb.pp("ln_f"))?,
        })
    }
}

impl Backbone for SmallTransformer {
    fn width(&self) -> usize {
        self.width
    }

    fn prefix(
        &self,
        inp: &PrefixInputs,
        force: &Tensor,
        _train: bool,
    ) -> candle_core::Result<Prefix> {
        let (b, w) = inp.words.dims2()?;
        let patches = self
            .patch_embed
            .forward(&inp.patches)?
            .broadcast_add(&self.patch_pos)?;
        let words = self
            .word_table
            .embedding(&inp.words.flatten_all()?)?
            .reshape((b, w, self.width))?
            .broadcast_add(&self.word_pos)?;
        let state = self.state_embed.forward(&inp.state)?.unsqueeze(1)?;
        let ones = Tensor::ones((b, 1), DType::F32, inp.state.device())?;
        let mut toks = vec![patches];
        let mut masks = vec![inp.patch_mask.clone()];
        if let Some(kp) = &self.keypoints {
            let (t, m) = kp.tokens(&inp.patches, &inp.patch_mask)?;
            toks.push(t);
            masks.push(m);
        }
        toks.extend([words, state]);
        masks.extend([inp.word_mask.clone(), ones]);
        let k = force.dim(1)?;
        if k > 0 {
            toks.push(force.broadcast_add(&self.force_type)?);
            masks.push(Tensor::ones((b, k), DType::F32, inp.state.device())?);
        }
        let mut x = Tensor::cat(&toks, 1)?;
        let mask = Tensor::cat(&masks, 1)?;
        let km = crate::nn::KeyMask::new(&mask)?;
        for blk in &self.blocks {
            x = blk.forward(&x, Some(&km))?;
        }
        Ok(Prefix {
            features: self.ln_f.forward(&x)?,
            mask,
        })
    }
}

register_backbone!(
    "small-transformer",
    "width-128 pre-LN transformer over patch, word, state and force tokens",
    |part: &PartConfig, ctx: &BackboneCtx<'_>| {
        let p: SmallTransformerParams = part.params()?;
        Ok(Box::new(
            SmallTransformer::new(&p, ctx.obs, ctx.vb.clone())
                .map_err(|e| part.error(format!("cannot build the backbone: {e}")))?,
        ))
    }
);
