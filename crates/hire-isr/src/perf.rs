//! Shared fixtures for benchmarks: a default-size observation, wrench log and training set.

use crate::data::IsrDataset;
use hire_core::dataset::Episode;
use hire_core::{Frame, Image, Instant, Observation, Wrench, WrenchLog, WrenchSample};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn image(name: &str, rng: &mut ChaCha8Rng) -> Image {
    let mut img = Image::zeros(name, 48, 48, 2);
    img.data.iter_mut().for_each(|v| *v = rng.random::<f32>());
    img
}

/// An observation with two 48 × 48 × 2 views at `t`.
pub fn observation(t: Instant, seed: u64) -> Observation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut obs = crate::synthetic::episode(0, seed).reasoner[0].obs.clone();
    obs.t = t;
    obs.views = vec![image("global", &mut rng), image("wrist", &mut rng)];
    obs
}

/// `secs` seconds of a random 100 Hz wrench stream.
pub fn wrench_log(secs: f64, seed: u64) -> WrenchLog {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut log = WrenchLog::default();
    for i in 0..(secs * 100.0) as u64 {
        let f = Vector3::new(
            rng.random::<f64>(),
            rng.random::<f64>(),
            rng.random::<f64>() * 5.0,
        );
        let m = Vector3::new(rng.random::<f64>() * 0.1, 0.0, 0.0);
        log.push(WrenchSample {
            t: Instant::from_micros(i * 10_000),
            wrench: Wrench::new(Frame::Tcp, f, m),
        });
    }
    log
}

/// A default-size training set: synthetic episodes with two 48 × 48 × 2 views and a 25 s
/// wrench stream (full 20 s windows).
pub fn default_size_dataset(episodes: usize) -> IsrDataset {
    let eps: Vec<Episode> = (0..episodes)
        .map(|i| {
            let mut e = crate::synthetic::episode(i % 3, i as u64);
            let shift = 20.0;
            let log = wrench_log(26.5, i as u64);
            e.wrench = log.iter().copied().collect();
            for s in &mut e.reasoner {
                let t = Instant::from_secs_f64(s.obs.t.as_secs_f64() + shift);
                s.obs = observation(t, i as u64);
                s.target.t0 = t;
            }
            e
        })
        .collect();
    IsrDataset::new(eps)
}
