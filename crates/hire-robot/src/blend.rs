//! Smooth chunk seams: the [`ChunkBlender`] merges each new action chunk into the running one
//! ([`Blending`]), and the [`StepLimiter`] bounds every commanded pose step by
//! `max_twist · dt`, so the commanded pose never jumps whatever the policy does.
//!
//! ```
//! use hire_core::{Action, ActionChunk, Instant, Limits};
//! use hire_robot::{Blending, ChunkBlender, StepLimiter};
//! use nalgebra::{Isometry3, Vector3};
//! let at = |x: f64| Action { tcp_target: Isometry3::translation(x, 0.0, 0.0), gripper: 1.0 };
//! let mut b = ChunkBlender::new(Blending::Rtc { freeze_s: 0.0, blend_s: 0.2 });
//! b.reset(at(0.0), Instant::ZERO);
//! // A chunk that asks for a 5 cm jump: the blend fades it in over 0.2 s.
//! b.push(ActionChunk { t0: Instant::ZERO, dt: 0.1, actions: vec![at(0.05); 10] }, Instant::ZERO);
//! let mid = b.sample(Instant::from_secs_f64(0.1)).unwrap();
//! assert!((mid.tcp_target.translation.x - 0.025).abs() < 1e-9);
//! // The limiter bounds each 1 ms step to 0.25 m/s · 1 ms.
//! let mut lim = StepLimiter::default();
//! let limits = Limits::default();
//! let p0 = lim.limit(&Isometry3::identity(), &limits, 1e-3);
//! let p1 = lim.limit(&Isometry3::translation(1.0, 0.0, 0.0), &limits, 1e-3);
//! assert!((p1.translation.vector - p0.translation.vector).norm() <= 0.25e-3 + 1e-12);
//! ```

use crate::Blending;
use hire_core::{interpolate_pose, Action, ActionChunk, Instant, Limits, Pose};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

#[derive(Debug, Clone)]
enum Source {
    Chunk(ActionChunk),
    Fixed(Action),
}

impl Source {
    fn sample(&self, t: Instant) -> Option<Action> {
        match self {
            Source::Chunk(c) => c.sample(t),
            Source::Fixed(a) => Some(a.clone()),
        }
    }
}

#[derive(Debug, Clone)]
struct Layer {
    source: Source,
    arrived: Instant,
}

/// The running trajectory of the reasoner: layers of chunks merged by a [`Blending`] rule.
#[derive(Debug, Clone)]
pub struct ChunkBlender {
    mode: Blending,
    layers: Vec<Layer>,
}

/// Most chunks kept at once (5 overlap at 5 Hz with 1 s chunks).
const MAX_LAYERS: usize = 16;

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

fn mix(a: &Action, b: &Action, w: f64) -> Action {
    Action {
        tcp_target: interpolate_pose(&a.tcp_target, &b.tcp_target, w),
        gripper: a.gripper + (b.gripper - a.gripper) * w.clamp(0.0, 1.0),
    }
}

impl ChunkBlender {
    /// An empty blender (samples `None` until [`ChunkBlender::reset`] or a push).
    pub fn new(mode: Blending) -> Self {
        ChunkBlender {
            mode,
            layers: Vec::new(),
        }
    }

    /// Forget every chunk and hold `action` (episode start, after a hold, after release).
    pub fn reset(&mut self, action: Action, t: Instant) {
        self.layers.clear();
        self.layers.push(Layer {
            source: Source::Fixed(action),
            arrived: t,
        });
    }

    /// Merge a new chunk, received at `now`.
    pub fn push(&mut self, chunk: ActionChunk, now: Instant) {
        self.prune(now);
        if self.layers.len() >= MAX_LAYERS {
            self.layers.remove(0);
        }
        self.layers.push(Layer {
            source: Source::Chunk(chunk),
            arrived: now,
        });
    }

    /// The newest chunk, if the newest layer is one.
    pub fn newest_chunk(&self) -> Option<&ActionChunk> {
        match self.layers.last().map(|l| &l.source) {
            Some(Source::Chunk(c)) => Some(c),
            _ => None,
        }
    }

    /// Number of layers currently merged.
    pub fn layers(&self) -> usize {
        self.layers.len()
    }

    fn prune(&mut self, now: Instant) {
        match self.mode {
            Blending::None => {
                let n = self.layers.len();
                if n > 1 {
                    self.layers.drain(..n - 1);
                }
            }
            Blending::Rtc { freeze_s, blend_s } => {
                // Drop everything below the newest layer whose cross-fade is complete.
                if let Some(i) = self
                    .layers
                    .iter()
                    .rposition(|l| l.arrived.secs_until(now) >= freeze_s + blend_s)
                {
                    self.layers.drain(..i);
                }
            }
            Blending::TemporalEnsemble { ramp_s, .. } => {
                let ends: Vec<Option<Instant>> = (0..self.layers.len())
                    .map(|j| self.end_of(j, ramp_s))
                    .collect();
                let mut j = 0;
                self.layers.retain(|_| {
                    let keep = ends[j].is_none_or(|e| e > now);
                    j += 1;
                    keep
                });
            }
        }
    }

    /// When a (non-newest) layer stops counting in temporal ensembling: a chunk at its last
    /// action, a fixed hold once the next layer has ramped in. The newest layer never ends.
    fn end_of(&self, j: usize, ramp_s: f64) -> Option<Instant> {
        let next = self.layers.get(j + 1)?;
        match &self.layers[j].source {
            Source::Chunk(c) => Some(c.t_end()),
            Source::Fixed(_) => Some(next.arrived + std::time::Duration::from_secs_f64(ramp_s)),
        }
    }

    /// The blended action at `t`.
    pub fn sample(&self, t: Instant) -> Option<Action> {
        let first = self.layers.first()?;
        let mut out = first.source.sample(t)?;
        match self.mode {
            Blending::None => self.layers.last()?.source.sample(t),
            Blending::Rtc { freeze_s, blend_s } => {
                for l in &self.layers[1..] {
                    let a = l.source.sample(t)?;
                    let w = smoothstep((l.arrived.secs_until(t) - freeze_s) / blend_s);
                    out = mix(&out, &a, w);
                }
                Some(out)
            }
            Blending::TemporalEnsemble { decay, ramp_s } => {
                let mut acc = 0.0;
                for (j, l) in self.layers.iter().enumerate() {
                    let a = l.source.sample(t)?;
                    let mut w = (-decay * j as f64).exp();
                    if j > 0 {
                        w *= (l.arrived.secs_until(t) / ramp_s).clamp(0.0, 1.0);
                    }
                    if let Some(end) = self.end_of(j, ramp_s) {
                        w *= (t.secs_until(end) / ramp_s).clamp(0.0, 1.0);
                    }
                    if w <= 0.0 {
                        continue;
                    }
                    if acc == 0.0 {
                        out = a;
                    } else {
                        out = mix(&out, &a, w / (acc + w));
                    }
                    acc += w;
                }
                Some(out)
            }
        }
    }
}

/// Bounds each commanded pose step: translation by `max_twist[0..3] · dt` per axis, rotation by
/// `max_twist[3..6] · dt` per axis of the rotation vector (both scaled uniformly, so the path
/// keeps its direction). Non-finite targets pass through unchanged so that `Limits::clamp`
/// turns them into a safe hold.
#[derive(Debug, Clone, Default)]
pub struct StepLimiter {
    last: Option<Pose>,
}

impl StepLimiter {
    /// Restart from `pose` (no step bound on the next call).
    pub fn reset(&mut self, pose: Option<Pose>) {
        self.last = pose;
    }

    /// The last limited pose.
    pub fn last(&self) -> Option<&Pose> {
        self.last.as_ref()
    }

    /// Limit the step from the previous output to `target`.
    pub fn limit(&mut self, target: &Pose, limits: &Limits, dt: f64) -> Pose {
        let finite = target.translation.vector.iter().all(|x| x.is_finite())
            && target.rotation.coords.iter().all(|x| x.is_finite());
        if !finite {
            return *target;
        }
        let Some(prev) = self.last else {
            self.last = Some(*target);
            return *target;
        };
        let scale = |d: &Vector3<f64>, caps: &[f64]| {
            (0..3)
                .map(|i| {
                    let cap = caps[i] * dt;
                    if d[i].abs() > cap {
                        cap / d[i].abs()
                    } else {
                        1.0
                    }
                })
                .fold(1.0, f64::min)
        };
        let dp = target.translation.vector - prev.translation.vector;
        let p = prev.translation.vector + dp * scale(&dp, &limits.max_twist[..3]);
        let dq = target.rotation * prev.rotation.inverse();
        let rv = dq.scaled_axis();
        let r = UnitQuaternion::from_scaled_axis(rv * scale(&rv, &limits.max_twist[3..]))
            * prev.rotation;
        let out = Pose::from_parts(Translation3::from(p), r);
        self.last = Some(out);
        out
    }
}
