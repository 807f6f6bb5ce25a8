//! The 100 Hz wrench stream of an episode: [`WrenchSample`] and the ring buffer [`WrenchLog`].
//!
//! ```
//! use hire_core::{Frame, Instant, Wrench, WrenchLog, WrenchSample};
//! use std::time::Duration;
//! let mut log = WrenchLog::with_capacity(4);
//! for i in 0..6u64 {
//!     log.push(WrenchSample { t: Instant::from_micros(i * 10_000), wrench: Wrench::zero(Frame::Tcp) });
//! }
//! assert_eq!(log.len(), 4); // the two oldest samples were overwritten
//! let w: Vec<_> = log.window(Instant::from_micros(40_000), Duration::from_millis(20)).map(|s| s.t.as_micros()).collect();
//! assert_eq!(w, vec![30_000, 40_000]); // (now - window, now]
//! ```

use crate::{Frame, Instant, Wrench};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::time::Duration;

/// One F/T sample: the external wrench at the TCP, expressed in [`Frame::Tcp`], at time `t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WrenchSample {
    /// When the sample was taken (episode time).
    pub t: Instant,
    /// The sensed external wrench (N, N·m), normally in [`Frame::Tcp`].
    pub wrench: Wrench,
}

impl WrenchSample {
    /// A zero wrench in the TCP frame at `t`.
    pub fn zero(t: Instant) -> Self {
        WrenchSample {
            t,
            wrench: Wrench::zero(Frame::Tcp),
        }
    }
}

/// Default capacity: 10 minutes of the 100 Hz stream.
pub const DEFAULT_WRENCH_LOG_CAPACITY: usize = 100 * 600;

/// A bounded ring buffer of wrench samples in time order.
///
/// Invariant: samples are stored with non-decreasing `t`; [`WrenchLog::push`] rejects a sample
/// older than the newest one. When full, the oldest sample is dropped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WrenchLog {
    capacity: usize,
    samples: VecDeque<WrenchSample>,
    dropped: u64,
}

impl Default for WrenchLog {
    fn default() -> Self {
        Self::with_capacity(DEFAULT_WRENCH_LOG_CAPACITY)
    }
}

impl WrenchLog {
    /// An empty log that keeps at most `capacity` samples (at least 1).
    pub fn with_capacity(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        WrenchLog {
            capacity,
            samples: VecDeque::with_capacity(capacity.min(1 << 16)),
            dropped: 0,
        }
    }

    /// Append a sample. Returns `false` (and stores nothing) if `s.t` is earlier than the newest
    /// sample, so the log stays causal and sorted.
    pub fn push(&mut self, s: WrenchSample) -> bool {
        if let Some(last) = self.samples.back() {
            if s.t < last.t {
                return false;
            }
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
            self.dropped += 1;
        }
        self.samples.push_back(s);
        true
    }

    /// Number of stored samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether no sample is stored.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The maximum number of stored samples.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// How many samples were overwritten because the log was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// The newest sample.
    pub fn latest(&self) -> Option<&WrenchSample> {
        self.samples.back()
    }

    /// The newest sample with `t <= now`.
    pub fn latest_at(&self, now: Instant) -> Option<&WrenchSample> {
        let end = self.samples.partition_point(|s| s.t <= now);
        end.checked_sub(1).and_then(|i| self.samples.get(i))
    }

    /// All stored samples, oldest first.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = &WrenchSample> + ExactSizeIterator {
        self.samples.iter()
    }

    /// The samples with `now - window < t <= now`, oldest first. Nothing after `now` is read,
    /// so a reader at `now` is causal even if the log already holds later samples.
    pub fn window(
        &self,
        now: Instant,
        window: Duration,
    ) -> impl DoubleEndedIterator<Item = &WrenchSample> + ExactSizeIterator {
        let end = self.samples.partition_point(|s| s.t <= now);
        let w = window.as_micros() as u64;
        let start = if now.0 >= w {
            let lo = now.0 - w;
            self.samples.partition_point(|s| s.t.0 <= lo)
        } else {
            0
        };
        self.samples.range(start.min(end)..end)
    }

    /// Remove every sample.
    pub fn clear(&mut self) {
        self.samples.clear();
        self.dropped = 0;
    }
}
