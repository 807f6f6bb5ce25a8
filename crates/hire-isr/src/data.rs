//! Training data: [`Episode`]s → ISR samples → [`Batch`]es.
//!
//! Per reasoner sample at decision time `t = obs.t`:
//! - history: the configured resampler over the episode's 100 Hz stream at `t` (causal);
//! - target: the expert chunk as actions relative to `obs.tcp_pose` (Δposition m and
//!   Δrotation axis-angle rad in the world frame, gripper 0..1), padded with its last action
//!   or cut to `H`;
//! - forecast target: the same resampler over `(t, t + H_F / rate]` (mask = bins with data);
//! - next-contact target: the TCP position at the episode's next contact onset after `t`
//!   relative to `obs.tcp_pose` (world, m / `contact.scale_m`), on free-space samples with a
//!   contact ahead (mask 1), else 0 (mask 0).

use crate::backbone::{ObsEncoding, PrefixInputs};
use crate::expert::ACTION_DIM;
use crate::model::{Batch, IsrConfig, NormStats};
use crate::{Error, Result};
use candle_core::{Device, Tensor};
use hire_core::dataset::{Episode, ReasonerSample};
use hire_core::{Action, ActionChunk, HistoryTensors, Instant, Pose, Resampler, WrenchLog};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::time::Duration;

/// A chunk as `H` relative actions `[dx, dy, dz, rx, ry, rz, g]` from pose `from`.
/// `None` if the chunk is empty.
pub fn chunk_to_actions(
    from: &Pose,
    chunk: &ActionChunk,
    h: usize,
) -> Option<Vec<[f64; ACTION_DIM]>> {
    let n = chunk.actions.len();
    if n == 0 {
        return None;
    }
    let inv = from.rotation.inverse();
    Some(
        (0..h)
            .map(|i| {
                let a = &chunk.actions[i.min(n - 1)];
                let dp = a.tcp_target.translation.vector - from.translation.vector;
                let dr = (a.tcp_target.rotation * inv).scaled_axis();
                [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z, a.gripper]
            })
            .collect(),
    )
}

/// Relative actions → an absolute chunk from pose `from` starting at `t0`, `dt` s apart.
/// Non-finite actions hold the current pose; the gripper is clamped to [0, 1].
pub fn actions_to_chunk(
    from: &Pose,
    t0: Instant,
    dt: f64,
    acts: &[[f64; ACTION_DIM]],
    gripper_now: f64,
) -> ActionChunk {
    let actions = acts
        .iter()
        .map(|a| {
            if a.iter().all(|x| x.is_finite()) {
                let p = from.translation.vector + Vector3::new(a[0], a[1], a[2]);
                let r = UnitQuaternion::from_scaled_axis(Vector3::new(a[3], a[4], a[5]))
                    * from.rotation;
                Action {
                    tcp_target: Isometry3::from_parts(Translation3::from(p), r),
                    gripper: a[6].clamp(0.0, 1.0),
                }
            } else {
                Action {
                    tcp_target: *from,
                    gripper: gripper_now.clamp(0.0, 1.0),
                }
            }
        })
        .collect();
    ActionChunk { t0, dt, actions }
}

/// A reasoner's decoded relative actions → the chunk it hands the runtime, in the time base of
/// its training targets ([`ReasonerSample::target`]): from the observed TCP pose, starting at
/// the observation time (`t0 = obs.t`, action `k` commanded at `obs.t + k·dt` by
/// [`ActionChunk::sample`]), exactly as the recorded chunks ran in the demonstrations.
///
/// Every chunk-decoding policy goes through this one function: a `t0` one `dt` later would
/// replay only `decision period − dt` of the demonstrated motion per decision (at 5 Hz and
/// `dt` = 0.1 s, half speed).
pub fn decision_chunk(
    obs: &hire_core::Observation,
    dt: f64,
    acts: &[[f64; ACTION_DIM]],
) -> ActionChunk {
    actions_to_chunk(&obs.tcp_pose, obs.t, dt, acts, obs.gripper)
}

/// The TCP position at `episode`'s first contact onset after `s.obs.t`, relative to
/// `s.obs.tcp_pose` (world, m); `None` in contact or with no contact ahead, or if not finite.
pub fn next_contact(episode: &Episode, s: &ReasonerSample) -> Option<[f64; 3]> {
    if s.in_contact {
        return None;
    }
    let c = episode.intervals.iter().find(|c| c.start > s.obs.t)?;
    let d = c.entry.tcp_pose.translation.vector - s.obs.tcp_pose.translation.vector;
    d.iter().all(|x| x.is_finite()).then(|| [d.x, d.y, d.z])
}

/// Reasoner samples of a set of episodes, with their wrench logs.
#[derive(Debug, Clone)]
pub struct IsrDataset {
    episodes: Vec<Episode>,
    logs: Vec<WrenchLog>,
    items: Vec<(usize, usize)>,
}

/// The `(episode, reasoner sample)` indices of every reasoner sample with a non-empty target
/// chunk, in episode order: the samples an [`IsrDataset`] (and the baselines' datasets) train on.
pub fn target_samples(episodes: &[Episode]) -> Vec<(usize, usize)> {
    episodes
        .iter()
        .enumerate()
        .flat_map(|(ei, e)| {
            e.reasoner
                .iter()
                .enumerate()
                .filter(|(_, s)| !s.target.actions.is_empty())
                .map(move |(si, _)| (ei, si))
        })
        .collect()
}

/// Force (N) and moment (N·m) scales of a wrench stream: the 99th percentile of |component|
/// over the finite components, floored at 0.5 N and 0.05 N·m.
pub fn wrench_scales<'a>(samples: impl Iterator<Item = &'a hire_core::WrenchSample>) -> (f64, f64) {
    let mut f = Vec::new();
    let mut m = Vec::new();
    for s in samples {
        let v = s.wrench.as_vector();
        for i in 0..3 {
            if v[i].is_finite() {
                f.push(v[i].abs());
            }
            if v[i + 3].is_finite() {
                m.push(v[i + 3].abs());
            }
        }
    }
    let p99 = |v: &mut Vec<f64>| {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        v[((v.len() - 1) as f64 * 0.99) as usize]
    };
    (p99(&mut f).max(0.5), p99(&mut m).max(0.05))
}

/// Per-dimension mean and std (floored at 1e-3) of the finite relative actions
/// ([`chunk_to_actions`], the first `horizon`) of the samples' target chunks.
pub fn action_stats<'a>(
    samples: impl Iterator<Item = &'a ReasonerSample>,
    horizon: usize,
) -> (Vec<f64>, Vec<f64>) {
    let mut sum = [0.0; ACTION_DIM];
    let mut sq = [0.0; ACTION_DIM];
    let mut n = 0.0;
    for s in samples {
        for a in chunk_to_actions(&s.obs.tcp_pose, &s.target, horizon).unwrap_or_default() {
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
    (mean, std)
}

impl IsrDataset {
    /// Index every reasoner sample with a non-empty target chunk.
    pub fn new(episodes: Vec<Episode>) -> Self {
        let logs = episodes.iter().map(|e| e.wrench_log()).collect();
        let items = target_samples(&episodes);
        IsrDataset {
            episodes,
            logs,
            items,
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.items.len()
    }
    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }
    /// The episodes.
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }
    /// Sample `i` with its episode's wrench log.
    pub fn sample(&self, i: usize) -> Option<(&ReasonerSample, &WrenchLog)> {
        let (e, s) = *self.items.get(i)?;
        Some((&self.episodes[e].reasoner[s], &self.logs[e]))
    }

    /// Where sample `i` is: `(episode, reasoner sample)` indices into [`IsrDataset::episodes`].
    pub fn position(&self, i: usize) -> Option<(usize, usize)> {
        self.items.get(i).copied()
    }

    /// Normalization statistics: force/moment scale = 99th percentile of |component| over all
    /// wrench samples (floors 0.5 N, 0.05 N·m); action mean/std over all target actions.
    pub fn stats(&self, cfg: &IsrConfig) -> NormStats {
        let (force_scale, moment_scale) =
            wrench_scales(self.episodes.iter().flat_map(|e| e.wrench.iter()));
        let samples = (0..self.len()).filter_map(|i| self.sample(i).map(|(s, _)| s));
        let (action_mean, action_std) = action_stats(samples, cfg.expert.horizon);
        NormStats {
            force_scale,
            moment_scale,
            action_mean,
            action_std,
        }
    }

    /// Build the batch of samples `idx`.
    pub fn batch(
        &self,
        idx: &[usize],
        cfg: &IsrConfig,
        resampler: &dyn Resampler,
        norm: &NormStats,
        device: &Device,
    ) -> Result<Batch> {
        let h = cfg.expert.horizon;
        let hf = cfg.forecast.horizon.max(1);
        let rate = resampler.rate_hz();
        let fut_window = Duration::from_secs_f64(hf as f64 / rate);
        let mut hists = Vec::with_capacity(idx.len());
        let mut encs = Vec::with_capacity(idx.len());
        let mut acts = Vec::with_capacity(idx.len() * h * ACTION_DIM);
        let mut fut = Vec::with_capacity(idx.len() * hf * 6);
        let mut fmask = Vec::with_capacity(idx.len() * hf);
        let mut contact = Vec::with_capacity(idx.len() * 3);
        let mut cmask = Vec::with_capacity(idx.len());
        let fs = 1.0 / norm.force_scale;
        let ms = 1.0 / norm.moment_scale;
        for &i in idx {
            let (s, log) = self.sample(i).ok_or_else(|| {
                Error::invalid("batch", format!("sample {i} out of range ({})", self.len()))
            })?;
            hists.push(resampler.resample(log, s.obs.t, cfg.window()));
            encs.push(ObsEncoding::from_observation(&s.obs, &cfg.obs)?);
            let a = chunk_to_actions(&s.obs.tcp_pose, &s.target, h)
                .ok_or_else(|| Error::invalid("batch", "empty target chunk"))?;
            for row in a {
                for (k, x) in row.iter().enumerate() {
                    let v = (x - norm.action_mean[k]) / norm.action_std[k];
                    acts.push(if v.is_finite() { v as f32 } else { 0.0 });
                }
            }
            let f = resampler.resample(log, s.obs.t + fut_window, fut_window);
            for j in 0..hf {
                let (w, ok) = match (f.wrench.get(j), f.valid.get(j)) {
                    (Some(w), Some(true)) => (*w, true),
                    _ => ([0.0; 6], false),
                };
                for (k, x) in w.iter().enumerate() {
                    fut.push((x * if k < 3 { fs } else { ms }) as f32);
                }
                fmask.push(if ok { 1.0f32 } else { 0.0 });
            }
            let (e, _) = self.items[i];
            match next_contact(&self.episodes[e], s) {
                Some(d) => {
                    contact.extend(d.iter().map(|x| (x / cfg.contact.scale_m) as f32));
                    cmask.push(1.0f32);
                }
                None => {
                    contact.extend([0.0f32; 3]);
                    cmask.push(0.0);
                }
            }
        }
        let b = idx.len();
        let href: Vec<_> = hists.iter().collect();
        let eref: Vec<_> = encs.iter().collect();
        Ok(Batch {
            history: HistoryTensors::from_histories(&href, device)?,
            inputs: PrefixInputs::from_encodings(&eref, device)?,
            actions: Tensor::from_vec(acts, (b, h, ACTION_DIM), device)?,
            future: Tensor::from_vec(fut, (b, hf, 6), device)?,
            future_mask: Tensor::from_vec(fmask, (b, hf), device)?,
            contact: Tensor::from_vec(contact, (b, 3), device)?,
            contact_mask: Tensor::from_vec(cmask, b, device)?,
        })
    }
}
