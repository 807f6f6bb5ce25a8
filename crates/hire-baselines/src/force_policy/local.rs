//! Force Policy's local policy: network, targets, batches, and the 50 Hz executor.
//!
//! Shapes (batch `B`, history `M = history_s · history_hz`):
//! - wrench history `[B, M, 7]`: per step the 6-axis wrench (TCP frame) min–max normalized to
//!   `[−1, 1]` by the dataset's per-axis range, and a validity flag (0 before the episode);
//! - proprioception `[B, 7]`: TCP motion since contact entry (translation / `pos_scale`,
//!   rotation vector / `rot_scale`, entry TCP frame) and the gripper opening;
//! - global context `[B, cce_dim]`: the global policy's embedding latched at contact onset;
//! - outputs: pose chunk `[B, chunk, 6]` (targets relative to the measured TCP, TCP frame,
//!   scaled), `W_ref [B, 6]` (interaction frame, / force or moment scale), interaction frame
//!   `[B, 6]` (6-D rotation relative to the TCP), selection logits `[B, 6]`, gripper `[B, 1]`.
//!
//! Network: GRU over the history → `[h, proprio]` → Linear → FiLM by the context → ReLU →
//! Linear → ReLU → heads. Loss: `MSE(pose) + MSE(W) + MSE(frame) + BCE(S) + MSE(gripper)`.

use super::frame::{interaction_frame_target, rot_from_6d, rot_to_6d};
use crate::common::nets::{sigmoid, GruCell};
use crate::error::{Error, Result};
use candle_core::{Device, Module, Tensor};
use candle_nn::VarBuilder;
use hire_core::dataset::Episode;
use hire_core::{
    Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput, ExecutorOutput, HybridCommand,
    Instant, Pose, RobotState, WrenchLog,
};
use hire_isr::nn::{linear, Linear};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Sizes of the local policy (stored in its checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalConfig {
    /// Executor rate (Hz).
    pub rate_hz: f64,
    /// Wrench history window (s).
    pub history_s: f64,
    /// Sampling rate of the history (Hz).
    pub history_hz: f64,
    /// Pose targets per prediction (at the executor rate).
    pub chunk: usize,
    /// GRU hidden width.
    pub gru_hidden: usize,
    /// Head hidden width.
    pub head_hidden: usize,
    /// Width of the global context.
    pub cce_dim: usize,
    /// Parameter-initialization seed.
    pub seed: u64,
}

impl LocalConfig {
    /// History steps `M`.
    pub fn history_steps(&self) -> usize {
        ((self.history_s * self.history_hz).round() as usize).max(1)
    }

    /// Check sizes.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(pos(self.rate_hz) && pos(self.history_s) && pos(self.history_hz)) {
            return Err("rate_hz, history_s and history_hz must be positive".into());
        }
        if self.chunk == 0 || self.gru_hidden == 0 || self.head_hidden == 0 || self.cce_dim == 0 {
            return Err("chunk, gru_hidden, head_hidden and the context width must be ≥ 1".into());
        }
        if self.history_steps() > 1000 {
            return Err(format!(
                "history of {} steps: keep history_s · history_hz ≤ 1000",
                self.history_steps()
            ));
        }
        Ok(())
    }
}

/// Dataset statistics of the local policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalStats {
    /// Per-axis wrench minimum (TCP frame; N, N·m).
    pub wrench_min: [f64; 6],
    /// Per-axis wrench maximum (TCP frame; N, N·m).
    pub wrench_max: [f64; 6],
    /// Scale of pose-target and proprioceptive translations (m).
    pub pos_scale: f64,
    /// Scale of pose-target and proprioceptive rotations (rad).
    pub rot_scale: f64,
    /// Scale of reference forces (N).
    pub force_scale: f64,
    /// Scale of reference moments (N·m).
    pub moment_scale: f64,
}

/// Normalized network outputs.
#[derive(Debug, Clone)]
pub struct LocalOutputs {
    /// `[B, chunk·6]`.
    pub pose: Tensor,
    /// `[B, 6]`.
    pub w_ref: Tensor,
    /// `[B, 6]`.
    pub frame: Tensor,
    /// `[B, 6]`.
    pub s_logits: Tensor,
    /// `[B, 1]`.
    pub gripper: Tensor,
}

/// The local policy network.
#[derive(Debug, Clone)]
pub struct LocalNet {
    cfg: LocalConfig,
    gru: GruCell,
    fuse: Linear,
    film: Linear,
    hidden: Linear,
    pose: Linear,
    w: Linear,
    frame: Linear,
    s: Linear,
    grip: Linear,
}

/// Bound on normalized pose and wrench targets (in units of their 99th-percentile scale).
pub const TARGET_CLAMP: f64 = 5.0;

/// Per-step history features.
pub const HIST_FEATURES: usize = 7;
/// Proprioceptive features.
pub const PROPRIO: usize = 7;

impl LocalNet {
    /// Build under `vb`.
    pub fn new(cfg: &LocalConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let h = cfg.head_hidden;
        Ok(LocalNet {
            gru: GruCell::new(HIST_FEATURES, cfg.gru_hidden, vb.pp("gru"))?,
            fuse: linear(cfg.gru_hidden + PROPRIO, h, vb.pp("fuse"))?,
            film: linear(cfg.cce_dim, 2 * h, vb.pp("film"))?,
            hidden: linear(h, h, vb.pp("hidden"))?,
            pose: linear(h, cfg.chunk * 6, vb.pp("head_pose"))?,
            w: linear(h, 6, vb.pp("head_w"))?,
            frame: linear(h, 6, vb.pp("head_frame"))?,
            s: linear(h, 6, vb.pp("head_s"))?,
            grip: linear(h, 1, vb.pp("head_grip"))?,
            cfg: cfg.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &LocalConfig {
        &self.cfg
    }

    /// Forward: history `[B, M, 7]`, proprio `[B, 7]`, context `[B, cce_dim]`.
    pub fn forward(
        &self,
        hist: &Tensor,
        proprio: &Tensor,
        cce: &Tensor,
    ) -> candle_core::Result<LocalOutputs> {
        let (b, m, _) = hist.dims3()?;
        let mut h = Tensor::zeros((b, self.cfg.gru_hidden), hist.dtype(), hist.device())?;
        for i in 0..m {
            h = self.gru.step(&hist.narrow(1, i, 1)?.squeeze(1)?, &h)?;
        }
        let x = self.fuse.forward(&Tensor::cat(&[&h, proprio], 1)?)?;
        let n = self.cfg.head_hidden;
        let gb = self.film.forward(cce)?;
        let x = x
            .broadcast_mul(&(gb.narrow(1, 0, n)? + 1.0)?)?
            .broadcast_add(&gb.narrow(1, n, n)?)?
            .relu()?;
        let x = self.hidden.forward(&x)?.relu()?;
        Ok(LocalOutputs {
            pose: self.pose.forward(&x)?,
            w_ref: self.w.forward(&x)?,
            frame: self.frame.forward(&x)?,
            s_logits: self.s.forward(&x)?,
            gripper: self.grip.forward(&x)?,
        })
    }
}

/// Binary cross-entropy with logits, `mean(softplus(x) − x·y)` from core ops.
fn bce_logits(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    let sp = (x.relu()? + ((x.abs()? * -1.0)?.exp()? + 1.0)?.log()?)?;
    (sp - (x * y)?)?.mean_all()
}

/// The targets of one batch.
#[derive(Debug, Clone)]
pub struct LocalTargets {
    /// `[B, chunk·6]`.
    pub pose: Tensor,
    /// `[B, 6]`.
    pub w_ref: Tensor,
    /// `[B, 6]`.
    pub frame: Tensor,
    /// `[B, 6]` in {0, 1}.
    pub s: Tensor,
    /// `[B, 1]`.
    pub gripper: Tensor,
}

/// The local policy's loss (scalar).
pub fn loss(o: &LocalOutputs, t: &LocalTargets) -> candle_core::Result<Tensor> {
    let mse = |a: &Tensor, b: &Tensor| (a - b)?.sqr()?.mean_all();
    let l = (mse(&o.pose, &t.pose)? + mse(&o.w_ref, &t.w_ref)?)?;
    let l = (l + mse(&o.frame, &t.frame)?)?;
    let l = (l + bce_logits(&o.s_logits, &t.s)?)?;
    l + mse(&sigmoid(&o.gripper)?, &t.gripper)?
}

/// The min–max normalized wrench history at `t` (TCP frame), `[M, 7]` row-major: step `m` is
/// the newest sample at `t − (M − 1 − m) / history_hz`; steps before the stream are zero with
/// validity 0.
pub fn history(cfg: &LocalConfig, st: &LocalStats, log: &WrenchLog, t: Instant) -> Vec<f32> {
    let m = cfg.history_steps();
    let mut out = Vec::with_capacity(m * HIST_FEATURES);
    for i in 0..m {
        let back = (m - 1 - i) as f64 / cfg.history_hz;
        let at = t.as_secs_f64() - back;
        let s = if at < 0.0 {
            None
        } else {
            log.latest_at(Instant::from_secs_f64(at))
        };
        match s {
            Some(s) => {
                let v = s.wrench.as_vector();
                for k in 0..6 {
                    let span = (st.wrench_max[k] - st.wrench_min[k]).max(1e-6);
                    let x = (2.0 * (v[k] - st.wrench_min[k]) / span - 1.0) as f32;
                    out.push(if x.is_finite() {
                        x.clamp(-2.0, 2.0)
                    } else {
                        0.0
                    });
                }
                out.push(1.0);
            }
            None => out.extend([0f32; HIST_FEATURES]),
        }
    }
    out
}

/// Proprioceptive features: motion since `entry` in the entry TCP frame (scaled) and gripper.
pub fn proprio(st: &LocalStats, entry: &Pose, state: &RobotState) -> [f32; PROPRIO] {
    let rel = entry.inverse() * state.tcp_pose;
    let p = rel.translation.vector / st.pos_scale;
    let r = rel.rotation.scaled_axis() / st.rot_scale;
    let mut o = [
        p.x as f32,
        p.y as f32,
        p.z as f32,
        r.x as f32,
        r.y as f32,
        r.z as f32,
        state.gripper as f32,
    ];
    for x in &mut o {
        if !x.is_finite() {
            *x = 0.0;
        } else {
            *x = x.clamp(-100.0, 100.0);
        }
    }
    o
}

/// A pose target relative to the measured TCP (TCP frame): `[dx, dy, dz, rx, ry, rz]` (m, rad).
pub fn relative_pose(tcp: &Pose, target: &Pose) -> [f64; 6] {
    let rel = tcp.inverse() * target;
    let p = rel.translation.vector;
    let r = rel.rotation.scaled_axis();
    [p.x, p.y, p.z, r.x, r.y, r.z]
}

/// One training sample: (episode, executor sample, sample index of its chunk ends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item {
    /// Episode.
    pub ep: usize,
    /// Executor sample.
    pub i: usize,
}

/// Every executor sample of the episodes.
pub fn items(episodes: &[Episode]) -> Vec<Item> {
    episodes
        .iter()
        .enumerate()
        .flat_map(|(ep, e)| (0..e.executor.len()).map(move |i| Item { ep, i }))
        .collect()
}

/// Dataset statistics (min–max wrench over all executor samples' streams, target scales).
pub fn stats(episodes: &[Episode], items: &[Item], chunk: usize) -> LocalStats {
    let mut lo = [f64::INFINITY; 6];
    let mut hi = [f64::NEG_INFINITY; 6];
    for e in episodes {
        for s in &e.wrench {
            for k in 0..6 {
                let v = s.wrench.v[k];
                if v.is_finite() {
                    lo[k] = lo[k].min(v);
                    hi[k] = hi[k].max(v);
                }
            }
        }
    }
    for k in 0..6 {
        if !lo[k].is_finite() || !hi[k].is_finite() || hi[k] - lo[k] < 1e-3 {
            let c = if lo[k].is_finite() { lo[k] } else { 0.0 };
            lo[k] = c - 1.0;
            hi[k] = c + 1.0;
        }
    }
    let (mut pos, mut rot, mut f, mut m) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for it in items {
        let e = &episodes[it.ep];
        let s = &e.executor[it.i];
        for c in 0..chunk {
            let t = target_sample(e, it.i, c);
            let r = relative_pose(&s.state.tcp_pose, &e.executor[t].expert.pose_target);
            pos.extend(r[..3].iter().map(|x| x.abs()));
            rot.extend(r[3..].iter().map(|x| x.abs()));
        }
        let w = s.expert.wrench_target;
        f.extend((0..3).map(|k| w[k].abs()));
        m.extend((3..6).map(|k| w[k].abs()));
    }
    let p99 = |v: &mut Vec<f64>, floor: f64| {
        v.retain(|x| x.is_finite());
        if v.is_empty() {
            return floor;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        v[((v.len() - 1) as f64 * 0.99) as usize].max(floor)
    };
    LocalStats {
        wrench_min: lo,
        wrench_max: hi,
        pos_scale: p99(&mut pos, 1e-4),
        rot_scale: p99(&mut rot, 1e-3),
        force_scale: p99(&mut f, 0.5),
        moment_scale: p99(&mut m, 0.05),
    }
}

/// The executor sample holding the `c`-th target of sample `i`'s chunk (same interval, held at
/// its end).
fn target_sample(e: &Episode, i: usize, c: usize) -> usize {
    let iv = e.executor[i].interval;
    let mut j = i;
    for _ in 0..c {
        if j + 1 < e.executor.len() && e.executor[j + 1].interval == iv {
            j += 1;
        }
    }
    j
}

/// A training batch: inputs `(history, proprio, context)` and targets.
#[allow(clippy::type_complexity)]
pub fn batch(
    cfg: &LocalConfig,
    st: &LocalStats,
    episodes: &[Episode],
    logs: &[WrenchLog],
    cces: &[Vec<Vec<f32>>],
    batch: &[Item],
    dev: &Device,
) -> Result<((Tensor, Tensor, Tensor), LocalTargets)> {
    let b = batch.len();
    let (mut h, mut p, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let (mut tp, mut tw, mut tf, mut ts, mut tg) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for it in batch {
        let e = &episodes[it.ep];
        let s = &e.executor[it.i];
        let iv = e.intervals.get(s.interval).ok_or_else(|| {
            Error::invalid(
                "force-policy data",
                format!(
                    "executor sample {} names interval {} of {}",
                    it.i,
                    s.interval,
                    e.intervals.len()
                ),
            )
        })?;
        h.extend(history(cfg, st, &logs[it.ep], s.state.t));
        p.extend(proprio(st, &iv.entry.tcp_pose, &s.state));
        let ctx = cces[it.ep]
            .get(s.interval)
            .filter(|v| v.len() == cfg.cce_dim);
        match ctx {
            Some(v) => c.extend(v.iter().copied()),
            None => c.extend(std::iter::repeat_n(0f32, cfg.cce_dim)),
        }
        for k in 0..cfg.chunk {
            let t = target_sample(e, it.i, k);
            let r = relative_pose(&s.state.tcp_pose, &e.executor[t].expert.pose_target);
            for (j, x) in r.iter().enumerate() {
                let sc = if j < 3 { st.pos_scale } else { st.rot_scale };
                // Rare setpoint jumps (beyond 5× the 99th percentile) saturate instead of
                // dominating the loss.
                tp.push(finite((x / sc).clamp(-TARGET_CLAMP, TARGET_CLAMP)));
            }
        }
        let w = s.expert.wrench_target;
        for k in 0..6 {
            let sc = if k < 3 {
                st.force_scale
            } else {
                st.moment_scale
            };
            let on = s.expert.force_axes[k];
            tw.push(if on {
                finite((w[k] / sc).clamp(-TARGET_CLAMP, TARGET_CLAMP))
            } else {
                0.0
            });
            ts.push(if on { 1.0f32 } else { 0.0 });
        }
        let fr = interaction_frame_target(&s.expert, &s.state);
        tf.extend(rot_to_6d(&fr).iter().map(|x| *x as f32));
        tg.push(finite(s.expert.gripper.clamp(0.0, 1.0)));
    }
    let m = cfg.history_steps();
    Ok((
        (
            Tensor::from_vec(h, (b, m, HIST_FEATURES), dev)?,
            Tensor::from_vec(p, (b, PROPRIO), dev)?,
            Tensor::from_vec(c, (b, cfg.cce_dim), dev)?,
        ),
        LocalTargets {
            pose: Tensor::from_vec(tp, (b, cfg.chunk * 6), dev)?,
            w_ref: Tensor::from_vec(tw, (b, 6), dev)?,
            frame: Tensor::from_vec(tf, (b, 6), dev)?,
            s: Tensor::from_vec(ts, (b, 6), dev)?,
            gripper: Tensor::from_vec(tg, (b, 1), dev)?,
        },
    ))
}

fn finite(x: f64) -> f32 {
    if x.is_finite() {
        x as f32
    } else {
        0.0
    }
}

/// Decode one prediction into the hybrid command at the measured TCP pose `tcp`: the first
/// pose of the chunk, `W_ref` and `S` in the predicted interaction frame (origin at the TCP).
/// `None` if anything is non-finite or the frame is degenerate.
pub fn decode(
    st: &LocalStats,
    tcp: &Pose,
    pose: &[f32],
    w: &[f32],
    frame: &[f32],
    s_logits: &[f32],
    gripper: f32,
) -> Option<HybridCommand> {
    if pose.len() < 6 || w.len() < 6 || frame.len() < 6 || s_logits.len() < 6 {
        return None;
    }
    let d: Vec<f64> = pose[..6].iter().map(|x| *x as f64).collect();
    let dp = Vector3::new(d[0], d[1], d[2]) * st.pos_scale;
    let dr = Vector3::new(d[3], d[4], d[5]) * st.rot_scale;
    let target =
        tcp * Isometry3::from_parts(Translation3::from(dp), UnitQuaternion::from_scaled_axis(dr));
    let f6: [f64; 6] = std::array::from_fn(|k| frame[k] as f64);
    let rel = rot_from_6d(&f6)?;
    let frame = Isometry3::from_parts(tcp.translation, tcp.rotation * rel);
    let mut axes = [false; 6];
    let mut wt = Vector6::zeros();
    for k in 0..6 {
        axes[k] = s_logits[k] > 0.0;
        let sc = if k < 3 {
            st.force_scale
        } else {
            st.moment_scale
        };
        wt[k] = if axes[k] { w[k] as f64 * sc } else { 0.0 };
    }
    let g = 1.0 / (1.0 + (-(gripper as f64)).exp());
    let cmd = HybridCommand {
        pose_target: target,
        wrench_target: wt,
        force_axes: axes,
        frame,
        gripper: g,
    };
    let ok = cmd
        .pose_target
        .translation
        .vector
        .iter()
        .all(|x| x.is_finite())
        && cmd
            .pose_target
            .rotation
            .coords
            .iter()
            .all(|x| x.is_finite())
        && cmd.wrench_target.iter().all(|x| x.is_finite())
        && cmd.gripper.is_finite();
    ok.then_some(cmd)
}

/// The local policy as a 50 Hz [`Executor`] (in contact, context latched at onset), emitting
/// [`ExecutorCommand::Hybrid`] in the predicted interaction frame.
pub struct LocalExecutor {
    net: LocalNet,
    stats: LocalStats,
    entry: Option<Pose>,
    cce: Vec<f32>,
}

impl LocalExecutor {
    /// Wrap a trained network.
    pub fn new(net: LocalNet, stats: LocalStats) -> Self {
        LocalExecutor {
            net,
            stats,
            entry: None,
            cce: Vec::new(),
        }
    }

    fn predict(&self, input: &ExecutorInput<'_>) -> Result<Option<HybridCommand>> {
        let cfg = self.net.config();
        let dev = Device::Cpu;
        let entry = self.entry.unwrap_or(input.entry.tcp_pose);
        let h = history(cfg, &self.stats, input.log, input.t);
        let p = proprio(&self.stats, &entry, input.state);
        let c: Vec<f32> = if self.cce.len() == cfg.cce_dim {
            self.cce
                .iter()
                .map(|x| if x.is_finite() { *x } else { 0.0 })
                .collect()
        } else {
            vec![0.0; cfg.cce_dim]
        };
        let o = self.net.forward(
            &Tensor::from_vec(h, (1, cfg.history_steps(), HIST_FEATURES), &dev)?,
            &Tensor::from_vec(p.to_vec(), (1, PROPRIO), &dev)?,
            &Tensor::from_vec(c, (1, cfg.cce_dim), &dev)?,
        )?;
        let v = |t: &Tensor| -> Result<Vec<f32>> { Ok(t.flatten_all()?.to_vec1::<f32>()?) };
        let g = v(&o.gripper)?.first().copied().unwrap_or(f32::NAN);
        Ok(decode(
            &self.stats,
            &input.state.tcp_pose,
            &v(&o.pose)?,
            &v(&o.w_ref)?,
            &v(&o.frame)?,
            &v(&o.s_logits)?,
            g,
        ))
    }
}

impl Executor for LocalExecutor {
    fn rate_hz(&self) -> f64 {
        self.net.config().rate_hz
    }
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> hire_core::Result<()> {
        self.entry = Some(entry.tcp_pose);
        self.cce = cce.data.clone();
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let cmd = self
            .predict(input)?
            .unwrap_or_else(|| HybridCommand::motion(input.state.tcp_pose, input.state.gripper));
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(cmd),
            request_release: false,
        })
    }
}
