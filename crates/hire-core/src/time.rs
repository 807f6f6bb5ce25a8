//! Episode time: [`Instant`] is microseconds since the start of an episode.
//!
//! ```
//! use hire_core::Instant;
//! use std::time::Duration;
//! let t = Instant::from_secs_f64(1.5);
//! assert_eq!(t.as_micros(), 1_500_000);
//! assert_eq!(t + Duration::from_millis(10), Instant::from_micros(1_510_000));
//! assert_eq!(t.saturating_sub(Duration::from_secs(2)), Instant::ZERO);
//! ```

use serde::{Deserialize, Serialize};
use std::time::Duration;

/// A point in episode time, in microseconds since the episode started (simulated or wall clock).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct Instant(pub u64);

impl Instant {
    /// The start of the episode.
    pub const ZERO: Instant = Instant(0);

    /// From microseconds since episode start.
    pub const fn from_micros(us: u64) -> Self {
        Instant(us)
    }

    /// From seconds since episode start; negative or non-finite input maps to [`Instant::ZERO`].
    pub fn from_secs_f64(s: f64) -> Self {
        if s.is_finite() && s > 0.0 {
            Instant((s * 1e6).round() as u64)
        } else {
            Instant::ZERO
        }
    }

    /// Microseconds since episode start.
    pub const fn as_micros(self) -> u64 {
        self.0
    }

    /// Seconds since episode start.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-6
    }

    /// `self - d`, clamped at the episode start.
    pub fn saturating_sub(self, d: Duration) -> Self {
        Instant(self.0.saturating_sub(d.as_micros() as u64))
    }

    /// Signed time from `self` to `other` in seconds (`other - self`).
    pub fn secs_until(self, other: Instant) -> f64 {
        (other.0 as f64 - self.0 as f64) * 1e-6
    }

    /// Elapsed duration since `earlier` (zero if `earlier` is later).
    pub fn since(self, earlier: Instant) -> Duration {
        Duration::from_micros(self.0.saturating_sub(earlier.0))
    }
}

impl std::ops::Add<Duration> for Instant {
    type Output = Instant;
    fn add(self, d: Duration) -> Instant {
        Instant(self.0.saturating_add(d.as_micros() as u64))
    }
}

impl std::ops::AddAssign<Duration> for Instant {
    fn add_assign(&mut self, d: Duration) {
        *self = *self + d;
    }
}

impl std::fmt::Display for Instant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.6} s", self.as_secs_f64())
    }
}

/// A fixed loop period given as a rate in Hz, with the period in whole microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rate {
    period_us: u64,
}

impl Rate {
    /// A rate in Hz; `hz` must be positive, finite and at most 1 MHz.
    pub fn hz(hz: f64) -> crate::Result<Self> {
        if !(hz.is_finite() && hz > 0.0 && hz <= 1e6) {
            return Err(crate::Error::invalid(
                "rate",
                format!("{hz} Hz: a rate must be a positive number of Hz, at most 1e6"),
            ));
        }
        Ok(Rate {
            period_us: (1e6 / hz).round().max(1.0) as u64,
        })
    }

    /// The period in microseconds.
    pub const fn period_us(self) -> u64 {
        self.period_us
    }

    /// The period in seconds.
    pub fn period_s(self) -> f64 {
        self.period_us as f64 * 1e-6
    }

    /// The period as a [`Duration`].
    pub fn period(self) -> Duration {
        Duration::from_micros(self.period_us)
    }

    /// Whether a tick of this rate falls at `t` (periods counted from the episode start).
    pub fn ticks_at(self, t: Instant) -> bool {
        t.0.is_multiple_of(self.period_us)
    }
}
