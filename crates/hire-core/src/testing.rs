//! Test support shared by the workspace's crates (feature `testing`, for dev-dependencies):
//! corrupted copies of files, a check that a reader survives them, a ramp wrench log, the
//! largest difference of two tensors and a scripted reasoner's output.
//!
//! ```
//! # let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("numbers.json");
//! std::fs::write(&path, b"[1, 2, 3]").unwrap();
//! let read = || -> Result<Vec<u32>, String> {
//!     let text = std::fs::read(&path).map_err(|e| e.to_string())?;
//!     serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", path.display()))
//! };
//! let tally = hire_core::testing::check_reader(&path, 0..64, read);
//! assert!(tally.errors > 0);
//! ```

use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Display;
use std::ops::Range;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

/// A corrupted copy of `bytes`, drawn from `seed`: one of truncation, flipped bits, a run of
/// garbage bytes, an empty file, a duplicated tail, or an appended garbage tail.
pub fn corrupt(bytes: &[u8], seed: u64) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = bytes.len();
    let mut at = |m: usize| (rng.next_u64() % m.max(1) as u64) as usize;
    let mut out = bytes.to_vec();
    match seed % 6 {
        0 => out.truncate(at(n)),
        1 => {
            for _ in 0..1 + at(8) {
                let i = at(n);
                if let Some(b) = out.get_mut(i) {
                    *b ^= 1 << at(8);
                }
            }
        }
        2 => {
            let start = at(n);
            let len = 1 + at(64);
            let end = (start + len).min(n);
            for b in out.iter_mut().take(end).skip(start) {
                *b ^= 1 + at(255) as u8;
            }
        }
        3 => out.clear(),
        4 => {
            let from = at(n);
            out.extend_from_slice(&bytes[from..]);
        }
        _ => out.extend((0..1 + at(64)).map(|_| at(256) as u8)),
    }
    out
}

/// What [`check_reader`] saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    /// Corruptions the reader rejected with an error naming the file.
    pub errors: usize,
    /// Corruptions it read without error (a flipped bit in a float, in whitespace, ...).
    pub accepted: usize,
}

/// For each seed, write a corrupted copy of `path` ([`corrupt`]) and call `read`: it must not
/// panic, and an error must name the file (its file name appears in the message). The original
/// contents are restored afterwards. Panics (the test fails) otherwise, naming the seed.
pub fn check_reader<T, E: Display>(
    path: &Path,
    seeds: Range<u64>,
    read: impl Fn() -> Result<T, E>,
) -> Tally {
    let original = std::fs::read(path).expect("the file to corrupt exists");
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let mut tally = Tally::default();
    for seed in seeds {
        std::fs::write(path, corrupt(&original, seed)).expect("can write the corrupted copy");
        match catch_unwind(AssertUnwindSafe(&read)) {
            Err(_) => {
                std::fs::write(path, &original).ok();
                panic!(
                    "reading {} corrupted with seed {seed} panicked",
                    path.display()
                );
            }
            Ok(Ok(_)) => tally.accepted += 1,
            Ok(Err(e)) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(&name),
                    "seed {seed}: the error does not name {name}: {msg}"
                );
                tally.errors += 1;
            }
        }
    }
    std::fs::write(path, &original).expect("can restore the file");
    tally
}

/// A wrench log of `n` samples at 100 Hz from t = 0 whose sample `i` is the ramp force
/// `(i, −i, i/2)` N and moment `(0, 0, i/100)` N·m (TCP frame): every sample differs, so a
/// reordering, a shift in time or a dropped sample shows.
pub fn ramp_log(n: u64) -> crate::WrenchLog {
    let mut l = crate::WrenchLog::with_capacity(4096);
    for i in 0..n {
        let f = i as f64;
        l.push(crate::WrenchSample {
            t: crate::Instant::from_micros(i * 10_000),
            wrench: crate::Wrench::new(
                crate::Frame::Tcp,
                nalgebra::Vector3::new(f, -f, 0.5 * f),
                nalgebra::Vector3::new(0.0, 0.0, 0.01 * f),
            ),
        });
    }
    l
}

/// The largest `|a − b|` over all elements of two tensors of the same shape (a test's
/// tolerance check; panics on a shape mismatch).
pub fn max_abs_diff(a: &candle_core::Tensor, b: &candle_core::Tensor) -> f32 {
    (a - b)
        .and_then(|d| d.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>())
        .expect("tensors of the same shape")
}

/// What a scripted test reasoner returns at `obs`: a 1 s chunk of ten actions at 10 Hz from
/// `obs.t`, action `k` (1 ..= 10) commanding `target(k)` (world ← tcp) with `gripper`, and `cce`.
pub fn scripted_output(
    obs: &crate::Observation,
    gripper: f64,
    target: impl Fn(usize) -> crate::Pose,
    cce: crate::Cce,
) -> crate::ReasonerOutput {
    let actions = (1..=10)
        .map(|k| crate::Action {
            tcp_target: target(k),
            gripper,
        })
        .collect();
    crate::ReasonerOutput {
        chunk: crate::ActionChunk {
            t0: obs.t,
            dt: 0.1,
            actions,
        },
        cce,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_of_corruption_changes_the_bytes() {
        let bytes: Vec<u8> = (0..200u8).collect();
        for seed in 0..60 {
            let c = corrupt(&bytes, seed);
            assert_ne!(c, bytes, "seed {seed}");
        }
        assert_eq!(corrupt(&bytes, 3), Vec::<u8>::new());
    }
}
