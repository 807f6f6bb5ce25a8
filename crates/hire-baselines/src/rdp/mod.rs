//! `rdp`: Reactive Diffusion Policy (Xue et al., "Reactive Diffusion Policy: Slow-Fast
//! Visual-Tactile Policy Learning for Contact-Rich Manipulation", RSS 2025), on the shared
//! data, backbone size and budget.
//!
//! # How it works
//! 1. **Asymmetric tokenizer** ([`net::Tokenizer`], the fast part, `executor_share` of the
//!    steps, trained first as an autoencoder): an encoder compresses each demonstrated action
//!    chunk (`H` = 10 relative actions, normalized) into a latent chunk (`L × D`); a GRU decoder
//!    reconstructs the actions at the fast rate (50 Hz, `T + 1` steps over the chunk's 1 s)
//!    from the latent and the wrench *measured at each step* (TCP frame, normalized), so the
//!    latent carries what the force does not explain.
//! 2. **Slow latent policy** ([`net::LatentPolicy`], the rest of the steps): the ISR-sized
//!    vision–language–state backbone (no force tokens) and a flow expert that predicts the
//!    latent chunk of the encoder (frozen), normalized by dataset latent statistics.
//! 3. At run time ([`RdpReasoner`], [`RdpExecutor`]): the slow policy decides at the
//!    runtime's reasoner rate and hands its latent chunk to the executor through the
//!    [`Cce`] (`[p (3), q (4, i j k w), gripper, z (L·D)]`, `t` = decision time); the decoder
//!    runs as an [`Activation::Always`] executor with [`ContextMode::Latest`] on *every* fast
//!    tick, one GRU step per tick with the latest wrench, its state carried, restarted when a
//!    new latent chunk arrives; its output is a motion command (`ExecutorCommand::Hybrid`, no
//!    force axes) that the runtime's controller, step limiter and `Limits` bound. The arbiter
//!    is `always-both`, so the reasoner keeps replanning.
//!
//! # Budget (the same as HIRE's)
//! Same demos, same total steps: the slow part gets `round((1 − executor_share)·steps)`
//! scheduled as HIRE's ISR (the `[train]` learning rate, warm-up, decay, clip), the fast part
//! the rest scheduled as HIRE's IME (learning rate 1e-3, warm-up a tenth of its steps).
//!
//! # What is simplified
//! - Latent *diffusion* (DDIM) is flow matching with the ISR's expert design (same budget and
//!   sampler steps as HIRE's expert), and the latent has no KL term (a small L2 penalty).
//! - The tokenizer's encoder is an MLP over the flattened chunk (RDP: a temporal 1-D CNN);
//!   the tactile/force input is the 6-axis wrench (RDP: tactile images or wrench).
//! - The slow policy runs at the runtime's reasoner period (5 Hz here; RDP ~1–2 Hz with a
//!   longer chunk) and the fast decoder at the executor rate (50 Hz; RDP 24 Hz).

pub mod net;

use crate::common::checkpoint as ckpt;
use crate::common::nets::split_steps;
use crate::common::train::{fit, Schedule};
pub use crate::common::{hybrid_parts, TrainLog};
use crate::error::{Error, Result, TensorContext};
use crate::method::{BaselineMethod, LoadRequest, LoadedPolicy, TrainRequest};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_core::{
    Activation, Cce, ContactEntry, ContextMode, Executor, ExecutorCommand, ExecutorInput,
    ExecutorOutput, HybridCommand, Instant, Observation, Pose, Reasoner, ReasonerOutput, WrenchLog,
};
use hire_isr::backbone::{ObsConfig, ObsEncoding, PrefixInputs};
use hire_isr::data::{chunk_to_actions, decision_chunk};
use hire_isr::expert::ExpertConfig;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use net::{LatentPolicy, LatentPolicyConfig, Tokenizer, TokenizerConfig, ACTION_DIM};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// `[policy.reasoner]` of `rdp` (`type = "rdp-slow"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RdpSlowParams {
    /// Backbone width.
    pub width: usize,
    /// Backbone layers.
    pub layers: usize,
    /// Backbone heads.
    pub heads: usize,
    /// View side (pixels).
    pub image_size: usize,
    /// Patch side (pixels).
    pub patch: usize,
    /// Instruction words.
    pub max_words: usize,
    /// Hashed vocabulary.
    pub vocab: usize,
    /// Actions per chunk `H` (10 Hz).
    pub chunk: usize,
    /// Euler steps of the latent flow.
    pub flow_steps: usize,
    /// Flow-expert layers.
    pub expert_layers: usize,
    /// Latent tokens `L` per chunk.
    pub latent_tokens: usize,
    /// Latent token width `D`.
    pub latent_dim: usize,
}

fn default_rate() -> f64 {
    50.0
}
fn default_enc_hidden() -> usize {
    128
}
fn default_l2() -> f64 {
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
const CHUNK_DT_S: f64 = 0.1;
const TOK: &str = "tokenizer";
const TOK_FORMAT: &str = "hire-baselines/rdp-tokenizer/1";
const SLOW: &str = "slow";
const SLOW_FORMAT: &str = "hire-baselines/rdp-slow/1";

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
    let s: RdpSlowParams = rp.params()?;
    let f: RdpFastParams = ep.params()?;
    let tok = TokenizerConfig {
        chunk: s.chunk,
        chunk_dt_s: CHUNK_DT_S,
        latent_tokens: s.latent_tokens,
        latent_dim: s.latent_dim,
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
    let slow = LatentPolicyConfig {
        obs,
        width: s.width,
        layers: s.layers,
        heads: s.heads,
        expert: ExpertConfig {
            layers: s.expert_layers,
            heads: s.heads,
            horizon: s.latent_tokens,
            flow_steps: s.flow_steps,
            chunk_dt_s: CHUNK_DT_S,
            ..ExpertConfig::default()
        },
        latent_dim: s.latent_dim,
        seed,
    };
    Ok((tok, slow))
}

/// The reasoner samples (episode, sample) with a target chunk.
fn index(episodes: &[Episode]) -> Vec<(usize, usize)> {
    episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| {
            ep.reasoner
                .iter()
                .enumerate()
                .filter(|(_, s)| !s.target.actions.is_empty())
                .map(move |(i, _)| (e, i))
        })
        .collect()
}

fn tokenizer_stats(episodes: &[Episode], items: &[(usize, usize)], h: usize) -> TokenizerStats {
    let (fs, ms) =
        crate::common::nets::wrench_scales(episodes.iter().flat_map(|e| e.wrench.iter()));
    let mut sum = [0.0; ACTION_DIM];
    let mut sq = [0.0; ACTION_DIM];
    let mut n = 0.0;
    for &(e, i) in items {
        let s = &episodes[e].reasoner[i];
        for a in chunk_to_actions(&s.obs.tcp_pose, &s.target, h).unwrap_or_default() {
            if a.iter().all(|x| x.is_finite()) {
                for k in 0..ACTION_DIM {
                    sum[k] += a[k];
                    sq[k] += a[k] * a[k];
                }
                n += 1.0;
            }
        }
    }
    let n = f64::max(n, 1.0);
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = (0..ACTION_DIM)
        .map(|k| (sq[k] / n - mean[k] * mean[k]).max(0.0).sqrt().max(1e-3))
        .collect();
    TokenizerStats {
        action_mean: mean,
        action_std: std,
        force_scale: fs,
        moment_scale: ms,
    }
}

fn norm_wrench(w: &hire_core::Wrench, st: &TokenizerStats) -> [f32; 6] {
    let v = w.as_vector();
    let mut o = [0f32; 6];
    for i in 0..6 {
        let s = if i < 3 {
            st.force_scale
        } else {
            st.moment_scale
        };
        let x = (v[i] / s) as f32;
        o[i] = if x.is_finite() {
            x.clamp(-10.0, 10.0)
        } else {
            0.0
        };
    }
    o
}

fn norm_action(a: &[f64; ACTION_DIM], st: &TokenizerStats, out: &mut Vec<f32>) {
    for (k, x) in a.iter().enumerate() {
        let v = ((x - st.action_mean[k]) / st.action_std[k]) as f32;
        out.push(if v.is_finite() { v } else { 0.0 });
    }
}

/// A tokenizer batch: normalized chunks `[B, H, 7]`, fast-rate wrench `[B, T+1, 6]` and
/// fast-rate targets `[B, T+1, 7]`.
fn tokenizer_batch(
    episodes: &[Episode],
    logs: &[WrenchLog],
    items: &[(usize, usize)],
    cfg: &TokenizerConfig,
    st: &TokenizerStats,
    dev: &Device,
) -> Result<(Tensor, Tensor, Tensor)> {
    let h = cfg.chunk;
    let t = cfg.chunk_steps() + 1;
    let (mut a, mut w, mut y) = (Vec::new(), Vec::new(), Vec::new());
    for &(e, i) in items {
        let s = &episodes[e].reasoner[i];
        let acts = chunk_to_actions(&s.obs.tcp_pose, &s.target, h)
            .ok_or_else(|| Error::invalid("rdp data", "empty target chunk"))?;
        for row in &acts {
            norm_action(row, st, &mut a);
        }
        for j in 0..t {
            let sec = j as f64 / cfg.rate_hz;
            let at = s.obs.t + std::time::Duration::from_secs_f64(sec);
            match logs[e].latest_at(at) {
                Some(ws) => w.extend(norm_wrench(&ws.wrench, st)),
                None => w.extend([0f32; 6]),
            }
            let r = crate::common::nets::relative_at(&acts, s.obs.gripper, cfg.chunk_dt_s, sec);
            norm_action(&r, st, &mut y);
        }
    }
    let b = items.len();
    Ok((
        Tensor::from_vec(a, (b, h, ACTION_DIM), dev)?,
        Tensor::from_vec(w, (b, t, 6), dev)?,
        Tensor::from_vec(y, (b, t, ACTION_DIM), dev)?,
    ))
}

fn build_tokenizer(cfg: &TokenizerConfig, dev: &Device) -> Result<(VarMap, Tokenizer)> {
    let vm = VarMap::new();
    let net = Tokenizer::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, dev).pp("tok"))
        .ctx("build tokenizer")?;
    hire_isr::nn::seeded_init(&vm, cfg.seed).ctx("init tokenizer")?;
    Ok((vm, net))
}

fn build_slow(cfg: &LatentPolicyConfig, dev: &Device) -> Result<(VarMap, LatentPolicy)> {
    let vm = VarMap::new();
    let net = LatentPolicy::new(
        cfg,
        VarBuilder::from_varmap(&vm, DType::F32, dev).pp("slow"),
    )
    .ctx("build latent policy")?;
    hire_isr::nn::seeded_init(&vm, cfg.seed ^ 0x51).ctx("init latent policy")?;
    Ok((vm, net))
}

/// The trainable variables of the slow policy (without the unused force-token embedding).
fn slow_vars(vm: &VarMap) -> Vec<(String, Var)> {
    hire_isr::nn::named_vars(vm)
        .into_iter()
        .filter(|(n, _)| !net::unused_without_force_tokens(n))
        .collect()
}

fn flow_noise(
    rng: &mut ChaCha8Rng,
    b: usize,
    l: usize,
    d: usize,
    dev: &Device,
) -> Result<(Tensor, Tensor)> {
    let eps: Vec<f32> = (0..b * l * d)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    let beta = Beta::new(1.5, 1.0).map_err(|e| Error::invalid("flow time", e.to_string()))?;
    let tau: Vec<f32> = (0..b)
        .map(|_| (beta.sample(rng) * 0.999 + 0.001) as f32)
        .collect();
    Ok((
        Tensor::from_vec(eps, (b, l, d), dev)?,
        Tensor::from_vec(tau, b, dev)?,
    ))
}

/// Train both networks on `episodes` (tokenizer first, then the slow policy on its latents),
/// checkpointing under `dir` and resuming from what is there.
pub fn train(
    parts: &BTreeMap<String, PartConfig>,
    budget: &crate::Budget,
    seed: u64,
    episodes: &[Episode],
    dir: &Path,
    progress: bool,
) -> Result<TrainLog> {
    let (tcfg, scfg) = configs(parts, seed)?;
    let dev = Device::Cpu;
    let items = index(episodes);
    if items.is_empty() {
        return Err(Error::invalid(
            "rdp data",
            "the demonstrations have no reasoner samples with a target chunk",
        ));
    }
    let logs: Vec<WrenchLog> = episodes.iter().map(|e| e.wrench_log()).collect();
    let (slow_steps, fast_steps) = split_steps(budget.steps, budget.executor_share);
    let bs = budget.batch_size.max(1);
    let pick = |rng: &mut ChaCha8Rng| -> Vec<(usize, usize)> {
        (0..bs)
            .map(|_| items[rng.random_range(0..items.len())])
            .collect()
    };
    // 1. The asymmetric tokenizer, as an autoencoder.
    let (_tvm, tok) = build_tokenizer(&tcfg, &dev)?;
    let tvars = hire_isr::nn::named_vars(&_tvm);
    let (tstats, fast) = fit(
        dir,
        TOK,
        TOK_FORMAT,
        &tcfg,
        || tokenizer_stats(episodes, &items, tcfg.chunk),
        &tvars,
        &Schedule::fast(budget, fast_steps, seed ^ 0x7a, progress),
        |st, _, rng| {
            let (a, w, y) = tokenizer_batch(episodes, &logs, &pick(rng), &tcfg, st, &dev)?;
            Ok(tok.loss(&a, &w, &y).ctx("tokenizer loss")?.0)
        },
    )?;
    // 2. Latents of every sample under the trained (frozen) encoder.
    let mut lat: Vec<f32> = Vec::with_capacity(items.len() * tcfg.latent_tokens * tcfg.latent_dim);
    for chunk in items.chunks(256) {
        let (a, _, _) = tokenizer_batch(episodes, &logs, chunk, &tcfg, &tstats, &dev)?;
        lat.extend(
            tok.encode(&a)
                .ctx("encode")?
                .flatten_all()?
                .to_vec1::<f32>()?,
        );
    }
    let d = tcfg.latent_dim;
    let l = tcfg.latent_tokens;
    let lstats_fresh = || {
        let n = (lat.len() / d).max(1) as f64;
        let mut mean = vec![0.0; d];
        let mut sq = vec![0.0; d];
        for row in lat.chunks(d) {
            for k in 0..d {
                mean[k] += row[k] as f64 / n;
                sq[k] += (row[k] as f64).powi(2) / n;
            }
        }
        let std = (0..d)
            .map(|k| (sq[k] - mean[k] * mean[k]).max(0.0).sqrt().max(1e-3))
            .collect();
        LatentStats { mean, std }
    };
    // 3. The slow latent policy.
    let (svm, slow) = build_slow(&scfg, &dev)?;
    let svars = slow_vars(&svm);
    let index_of: BTreeMap<(usize, usize), usize> =
        items.iter().enumerate().map(|(k, it)| (*it, k)).collect();
    let (_, slow_losses) = fit(
        dir,
        SLOW,
        SLOW_FORMAT,
        &scfg,
        lstats_fresh,
        &svars,
        &Schedule::slow(budget, slow_steps, seed ^ 0x5e, progress),
        |ls, _, rng| {
            let batch = pick(rng);
            let mut encs = Vec::with_capacity(batch.len());
            let mut z = Vec::with_capacity(batch.len() * l * d);
            for it in &batch {
                let s = &episodes[it.0].reasoner[it.1];
                encs.push(ObsEncoding::from_observation(&s.obs, &scfg.obs)?);
                let k = index_of[it];
                for (j, v) in lat[k * l * d..(k + 1) * l * d].iter().enumerate() {
                    let m = j % d;
                    z.push(((*v as f64 - ls.mean[m]) / ls.std[m]) as f32);
                }
            }
            let er: Vec<&ObsEncoding> = encs.iter().collect();
            let inputs = PrefixInputs::from_encodings(&er, &dev)?;
            let z = Tensor::from_vec(z, (batch.len(), l, d), &dev)?;
            let (eps, tau) = flow_noise(rng, batch.len(), l, d, &dev)?;
            slow.loss(&inputs, &z, &eps, &tau).ctx("latent flow loss")
        },
    )?;
    Ok(TrainLog {
        fast,
        slow: slow_losses,
    })
}

fn load_tokenizer(
    dir: &Path,
    cfg: &TokenizerConfig,
) -> Result<(VarMap, Tokenizer, TokenizerStats)> {
    let dev = Device::Cpu;
    let meta = ckpt::read_meta::<TokenizerConfig, TokenizerStats>(dir, TOK, TOK_FORMAT)?
        .ok_or_else(|| {
            Error::checkpoint(dir.join(format!("{TOK}.toml")), "missing: train rdp first")
        })?;
    ckpt::check_config(&meta.config, cfg, &dir.join(format!("{TOK}.toml")))?;
    let (vm, tok) = build_tokenizer(cfg, &dev)?;
    ckpt::load_weights(dir, TOK, &hire_isr::nn::named_vars(&vm))?;
    Ok((vm, tok, meta.stats))
}

/// Load the trained networks: the slow reasoner and the fast executor.
pub fn load(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
    train_seed: Option<u64>,
    dir: &Path,
) -> Result<(RdpReasoner, RdpExecutor)> {
    // The init seed is part of the stored config; it is the training seed, which the
    // checkpoint records (the evaluation seed only seeds the flow noise).
    let stored_seed = match train_seed {
        Some(s) => s,
        None => ckpt::read_meta::<TokenizerConfig, TokenizerStats>(dir, TOK, TOK_FORMAT)?
            .map(|m| m.config.seed)
            .unwrap_or(seed),
    };
    let (tcfg, scfg) = configs(parts, stored_seed)?;
    let (_tvm, tok, tstats) = load_tokenizer(dir, &tcfg)?;
    let meta = ckpt::read_meta::<LatentPolicyConfig, LatentStats>(dir, SLOW, SLOW_FORMAT)?
        .ok_or_else(|| {
            Error::checkpoint(dir.join(format!("{SLOW}.toml")), "missing: train rdp first")
        })?;
    ckpt::check_config(&meta.config, &scfg, &dir.join(format!("{SLOW}.toml")))?;
    let (svm, slow) = build_slow(&scfg, &Device::Cpu)?;
    ckpt::load_weights(dir, SLOW, &slow_vars(&svm))?;
    let reasoner = RdpReasoner::new(slow, tok.clone(), tstats.clone(), meta.stats, seed);
    let executor = RdpExecutor::new(tok, tstats);
    Ok((reasoner, executor))
}

/// The slow latent policy as a [`Reasoner`]: its chunk is the decoder's rollout with the
/// current wrench held (for the blender and decision scoring); its [`Cce`] carries the latent
/// chunk for [`RdpExecutor`].
pub struct RdpReasoner {
    slow: LatentPolicy,
    tok: Tokenizer,
    tstats: TokenizerStats,
    lstats: LatentStats,
    seed: u64,
    rng: ChaCha8Rng,
}

impl RdpReasoner {
    /// Wrap trained networks; `seed` seeds the flow noise (reset by [`Reasoner::reset`]).
    pub fn new(
        slow: LatentPolicy,
        tok: Tokenizer,
        tstats: TokenizerStats,
        lstats: LatentStats,
        seed: u64,
    ) -> Self {
        use rand::SeedableRng;
        RdpReasoner {
            slow,
            tok,
            tstats,
            lstats,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    fn decide(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput> {
        let dev = Device::Cpu;
        let cfg = self.slow.config();
        let (l, d) = (cfg.expert.horizon, cfg.latent_dim);
        let enc = ObsEncoding::from_observation(obs, &cfg.obs)?;
        let inputs = PrefixInputs::from_encodings(&[&enc], &dev)?;
        let eps: Vec<f32> = (0..l * d)
            .map(|_| self.rng.sample::<f32, _>(StandardNormal))
            .collect();
        let eps = Tensor::from_vec(eps, (1, l, d), &dev)?;
        let (zn, _) = self.slow.sample(&inputs, &eps).ctx("latent sampling")?;
        let zn: Vec<f32> = zn.flatten_all()?.to_vec1()?;
        let z: Vec<f32> = zn
            .iter()
            .enumerate()
            .map(|(j, v)| {
                let m = j % d;
                (self.lstats.mean[m] + self.lstats.std[m] * *v as f64) as f32
            })
            .collect();
        // Decode with the current wrench held over the chunk.
        let latent = Tensor::from_vec(z.clone(), (1, l, d), &dev)?;
        let w = log.latest().map(|s| s.wrench).unwrap_or(obs.wrench);
        let wn = Tensor::from_vec(norm_wrench(&w, &self.tstats).to_vec(), (1, 6), &dev)?;
        let tc = self.tok.config();
        let mut h = self.tok.start(&latent)?;
        // Action k (0-based) is commanded at k·dt after the decision (the time base of the
        // training targets, see `crate::common::nets::relative_at`): the decoder's step round(k·dt·rate).
        let at: Vec<usize> = (0..tc.chunk)
            .map(|k| (k as f64 * tc.chunk_dt_s * tc.rate_hz).round() as usize)
            .collect();
        let mut rel = Vec::with_capacity(tc.chunk);
        for j in 0..=tc.chunk_steps() {
            let (a, nh) = self.tok.step(&latent, &wn, j, &h)?;
            h = nh;
            if rel.len() < tc.chunk && at[rel.len()] <= j {
                let a = denorm_action(&a, &self.tstats)?;
                while rel.len() < tc.chunk && at[rel.len()] <= j {
                    rel.push(a);
                }
            }
        }
        while rel.len() < tc.chunk {
            let last = rel.last().copied().unwrap_or([0.0; ACTION_DIM]);
            rel.push(last);
        }
        let chunk = decision_chunk(obs, tc.chunk_dt_s, &rel);
        let p = obs.tcp_pose.translation.vector;
        let q = obs.tcp_pose.rotation.coords; // i, j, k, w
        let mut data: Vec<f32> = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, obs.gripper]
            .iter()
            .map(|x| *x as f32)
            .collect();
        data.extend(z);
        Ok(ReasonerOutput {
            chunk,
            cce: Cce { t: obs.t, data },
        })
    }
}

fn denorm_action(a: &Tensor, st: &TokenizerStats) -> Result<[f64; ACTION_DIM]> {
    let v: Vec<f32> = a.flatten_all()?.to_vec1()?;
    Ok(std::array::from_fn(|k| {
        st.action_mean[k] + st.action_std[k] * v.get(k).copied().unwrap_or(f32::NAN) as f64
    }))
}

/// A relative action from `from` as an absolute pose (None if non-finite).
fn absolute(from: &Pose, a: &[f64; ACTION_DIM]) -> Option<Pose> {
    if !a.iter().all(|x| x.is_finite()) {
        return None;
    }
    let p = from.translation.vector + Vector3::new(a[0], a[1], a[2]);
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(a[3], a[4], a[5])) * from.rotation;
    Some(Isometry3::from_parts(Translation3::from(p), r))
}

impl Reasoner for RdpReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        self.decide(obs, log).map_err(Into::into)
    }
    fn reset(&mut self) {
        use rand::SeedableRng;
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
    }
}

struct Running {
    t: Instant,
    from: Pose,
    gripper: f64,
    latent: Tensor,
    h: Tensor,
    next: usize,
    last: Option<[f64; ACTION_DIM]>,
}

/// RDP's fast decoder as an [`Activation::Always`] executor reading the newest latent chunk.
pub struct RdpExecutor {
    tok: Tokenizer,
    stats: TokenizerStats,
    run: Option<Running>,
}

impl RdpExecutor {
    /// Wrap a trained tokenizer.
    pub fn new(tok: Tokenizer, stats: TokenizerStats) -> Self {
        RdpExecutor {
            tok,
            stats,
            run: None,
        }
    }

    /// Parse a latent-chunk context: `(decision pose, gripper, latent [1, L, D])`.
    fn parse(&self, cce: &Cce) -> Option<(Pose, f64, Tensor)> {
        let c = self.tok.config();
        let n = c.latent_tokens * c.latent_dim;
        if cce.data.len() != 8 + n || !cce.data.iter().all(|x| x.is_finite()) {
            return None;
        }
        let d: Vec<f64> = cce.data[..8].iter().map(|x| *x as f64).collect();
        let q = UnitQuaternion::try_new(Quaternion::new(d[6], d[3], d[4], d[5]), 1e-9)?;
        let from = Isometry3::from_parts(Translation3::new(d[0], d[1], d[2]), q);
        let latent = Tensor::from_vec(
            cce.data[8..].to_vec(),
            (1, c.latent_tokens, c.latent_dim),
            &Device::Cpu,
        )
        .ok()?;
        Some((from, d[7], latent))
    }

    fn tick(&mut self, input: &ExecutorInput<'_>) -> Result<Option<Pose>> {
        let Some(run) = self.run.as_mut() else {
            return Ok(None);
        };
        let c = self.tok.config().clone();
        let w = input
            .log
            .latest_at(input.t)
            .map(|s| s.wrench)
            .unwrap_or(input.state.wrench_tcp);
        let wn = Tensor::from_vec(norm_wrench(&w, &self.stats).to_vec(), (1, 6), &Device::Cpu)?;
        let due = ((run.t.secs_until(input.t).max(0.0) * c.rate_hz).round() as usize)
            .min(c.chunk_steps());
        while run.next <= due {
            let (a, h) = self.tok.step(&run.latent, &wn, run.next, &run.h)?;
            run.h = h;
            run.next += 1;
            let a = denorm_action(&a, &self.stats)?;
            run.last = a.iter().all(|x| x.is_finite()).then_some(a);
        }
        Ok(run.last.and_then(|a| {
            run.gripper = a[6];
            absolute(&run.from, &a)
        }))
    }
}

impl Executor for RdpExecutor {
    fn activation(&self) -> Activation {
        Activation::Always
    }
    fn context_mode(&self) -> ContextMode {
        ContextMode::Latest
    }
    fn rate_hz(&self) -> f64 {
        self.tok.config().rate_hz
    }
    fn begin(&mut self, _entry: &ContactEntry, _cce: &Cce) -> hire_core::Result<()> {
        self.run = None;
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        // A new latent chunk restarts the decoder from its initial state.
        if self.run.as_ref().map(|r| r.t) != Some(input.cce.t) || self.run.is_none() {
            self.run = match self.parse(input.cce) {
                Some((from, gripper, latent)) => {
                    let h = self.tok.start(&latent).map_err(Error::from)?;
                    Some(Running {
                        t: input.cce.t,
                        from,
                        gripper,
                        latent,
                        h,
                        next: 0,
                        last: None,
                    })
                }
                None => None,
            };
        }
        let gripper_now = input.state.gripper;
        let pose = self.tick(input)?;
        let command = match pose {
            Some(p) => {
                let g = self.run.as_ref().map(|r| r.gripper).unwrap_or(gripper_now);
                HybridCommand::motion(
                    p,
                    if g.is_finite() {
                        g.clamp(0.0, 1.0)
                    } else {
                        gripper_now
                    },
                )
            }
            // No latent yet, or a non-finite output: follow the reasoner's chunk, else hold.
            None => match input.chunk.and_then(|c| c.sample(input.t)) {
                Some(a) => HybridCommand::motion(a.tcp_target, a.gripper),
                None => HybridCommand::motion(input.state.tcp_pose, gripper_now),
            },
        };
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(command),
            request_release: false,
        })
    }
}

/// The registered `rdp` method (`[policy.reasoner] type = "rdp-slow"`).
pub struct RdpMethod;

impl BaselineMethod for RdpMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        configs(parts, 0).map(|_| ()).map_err(Into::into)
    }
    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        train(
            req.parts,
            &req.budget,
            req.seed,
            req.episodes,
            req.dir,
            req.progress,
        )
        .map(|_| ())
        .map_err(Into::into)
    }
    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let (r, e) = load(req.parts, req.seed, None, req.dir)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(r),
            executor: Some(hybrid_parts(Box::new(e))),
        })
    }
}

crate::register_method!(
    "rdp-slow",
    "RDP: slow latent chunk policy + fast GRU decoder of the latent conditioned on the latest wrench, every fast tick",
    |_part| Ok(Box::new(RdpMethod))
);

#[cfg(test)]
pub(crate) mod tests;
