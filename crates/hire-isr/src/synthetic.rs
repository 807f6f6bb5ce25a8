//! Small synthetic episodes with visual interaction-state aliasing, for tests and examples
//! until `hire-sim` datasets are available.
//!
//! Every episode looks the same to the camera (one constant `global` view), has the same
//! instruction and pose; the 100 Hz wrench stream holds noise (0.05 N) and, depending on the
//! case, two contact transients of 6 N for 0.15 s: `A` (push, +fz) and `B` (drag, +fx).
//!
//! | case | history | correct action (label) |
//! |---|---|---|
//! | 0 | no event | probe (0) |
//! | 1 | A then B | probe (0) |
//! | 2 | B then A | retreat (1) |
//!
//! So the label depends on the *order* of events: the current wrench says nothing (chance),
//! a shuffled history tells case 0 apart but not 1 from 2 (between), the ordered history
//! tells all (best). Decision samples at 5.0, 5.5 and 6.0 s; both events lie in the last 4 s.

use hire_core::dataset::{DecisionPoint, Episode, EpisodeMeta, ReasonerSample};
use hire_core::{
    Action, ActionChunk, Frame, Image, Instant, Observation, Pose, Twist, Wrench, WrenchSample,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Image side of the synthetic view (pixels); one channel.
pub const IMAGE_SIZE: usize = 24;

/// Chunk-mean z displacement of the two classes (m).
pub const PROTOTYPE_DZ: [f64; 2] = [-0.011, 0.0165];

fn home() -> Pose {
    Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.2), UnitQuaternion::identity())
}

fn view() -> Image {
    let mut img = Image::zeros("global", IMAGE_SIZE, IMAGE_SIZE, 1);
    for y in 0..IMAGE_SIZE {
        for x in 0..IMAGE_SIZE {
            img.data[y * IMAGE_SIZE + x] = ((x + 2 * y) % 7) as f32 / 7.0;
        }
    }
    img
}

/// The decision point of the synthetic task with ground truth `label`.
pub fn decision(label: usize) -> DecisionPoint {
    DecisionPoint {
        name: "synthetic.event-order".into(),
        label,
        classes: vec!["probe".into(), "retreat".into()],
        prototypes: vec![
            [0.0, 0.0, PROTOTYPE_DZ[0], 1.0],
            [0.0, 0.0, PROTOTYPE_DZ[1], 1.0],
        ],
        scale: [0.005, 0.005, 0.005, 1.0],
    }
}

/// The expert chunk for `label` from `pose` at `t`: 10 waypoints 0.1 s apart, linearly
/// descending 2 mm per step (probe) or rising 3 mm per step (retreat).
pub fn target_chunk(label: usize, pose: &Pose, t: Instant) -> ActionChunk {
    let step = if label == 0 { -0.002 } else { 0.003 };
    let actions = (0..10)
        .map(|h| {
            let mut p = *pose;
            p.translation.vector.z += step * (h + 1) as f64;
            Action {
                tcp_target: p,
                gripper: 1.0,
            }
        })
        .collect();
    ActionChunk {
        t0: t,
        dt: 0.1,
        actions,
    }
}

/// One synthetic episode of `case` (0, 1, 2), randomized by `seed`.
pub fn episode(case: usize, seed: u64) -> Episode {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(31).wrapping_add(case as u64));
    let noise = Normal::new(0.0, 0.05).unwrap_or_else(|_| unreachable!());
    let t1 = rng.random_range(2.2..3.0);
    let t2 = rng.random_range(3.5..4.5);
    let (ta, tb) = match case {
        1 => (Some(t1), Some(t2)),
        2 => (Some(t2), Some(t1)),
        _ => (None, None),
    };
    let pulse = |t: f64, at: Option<f64>| -> f64 {
        match at {
            Some(c) if (t - c).abs() < 0.075 => 6.0 * (1.0 - (t - c).abs() / 0.075),
            _ => 0.0,
        }
    };
    let mut wrench = Vec::new();
    for i in 0..=650u64 {
        let t = i as f64 * 0.01;
        let f = Vector3::new(
            noise.sample(&mut rng) + pulse(t, tb),
            noise.sample(&mut rng),
            noise.sample(&mut rng) + pulse(t, ta),
        );
        let m = Vector3::new(
            noise.sample(&mut rng) * 0.1,
            noise.sample(&mut rng) * 0.1,
            noise.sample(&mut rng) * 0.1,
        );
        wrench.push(WrenchSample {
            t: Instant::from_micros(i * 10_000),
            wrench: Wrench::new(Frame::Tcp, f, m),
        });
    }
    let label = usize::from(case == 2);
    let reasoner = [5.0, 5.5, 6.0]
        .iter()
        .map(|&ts| {
            let t = Instant::from_secs_f64(ts);
            let current = wrench
                .iter()
                .rev()
                .find(|s| s.t <= t)
                .map(|s| s.wrench)
                .unwrap_or(Wrench::zero(Frame::Tcp));
            ReasonerSample {
                obs: Observation {
                    t,
                    views: vec![view()],
                    instruction: "probe the surface then retreat".into(),
                    tcp_pose: home(),
                    tcp_twist: Twist::zero(Frame::World),
                    gripper: 1.0,
                    wrench: current,
                },
                target: target_chunk(label, &home(), t),
                stage: "approach".into(),
                decision: Some(decision(label)),
                in_contact: false,
            }
        })
        .collect();
    Episode {
        meta: EpisodeMeta {
            task: "synthetic-order".into(),
            seed,
            instruction: "probe the surface then retreat".into(),
            stages: vec![],
            metrics: Default::default(),
            duration_s: 6.5,
        },
        wrench,
        reasoner,
        executor: vec![],
        intervals: vec![],
    }
}

/// `n` episodes with cases cycling 0, 1, 2 and seeds `seed0 ..`.
pub fn episodes(n: usize, seed0: u64) -> Vec<Episode> {
    (0..n).map(|i| episode(i % 3, seed0 + i as u64)).collect()
}

/// A seeded tensor of i.i.d. normal draws (`mean`, `std`) of the given shape, for tests.
///
/// candle's `Tensor::randn` on the CPU draws from the thread RNG, so a test built on it is
/// not reproducible; this one is, for a fixed `seed`.
pub fn randn<S: Into<candle_core::Shape>>(
    seed: u64,
    mean: f32,
    std: f32,
    shape: S,
    device: &candle_core::Device,
) -> candle_core::Result<candle_core::Tensor> {
    let normal = Normal::new(mean, std).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
    seeded_tensor(seed, shape, device, |rng| normal.sample(rng))
}

/// A seeded tensor of i.i.d. uniform draws in `[lo, hi)` of the given shape, for tests.
pub fn uniform<S: Into<candle_core::Shape>>(
    seed: u64,
    lo: f32,
    hi: f32,
    shape: S,
    device: &candle_core::Device,
) -> candle_core::Result<candle_core::Tensor> {
    seeded_tensor(seed, shape, device, |rng| rng.random_range(lo..hi))
}

/// A tensor of the given shape filled, in order, by `draw` from a generator seeded by `seed`.
fn seeded_tensor<S: Into<candle_core::Shape>>(
    seed: u64,
    shape: S,
    device: &candle_core::Device,
    mut draw: impl FnMut(&mut ChaCha8Rng) -> f32,
) -> candle_core::Result<candle_core::Tensor> {
    let shape = shape.into();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let v: Vec<f32> = (0..shape.elem_count()).map(|_| draw(&mut rng)).collect();
    candle_core::Tensor::from_vec(v, shape, device)
}
