//! Authority arbiters: who commands the robot, decided from contact evidence at 100 Hz.
//!
//! `contact-hysteresis` hands authority to the executor when the force norm stays above
//! `onset_n` for `onset_ms`, and back to the reasoner when it stays below `release_n` for
//! `release_ms` (`release_n < onset_n`), or at the next sample after the executor asks for
//! release. After an asked-for release it grants the executor again only on fresh onset
//! evidence: the force must first drop below `release_n` (contact broken) and then rise
//! above `onset_n` for `onset_ms` again.
//!
//! No chattering: a transition needs an uninterrupted run of `onset_ms` above `onset_n` or of
//! `release_ms` below `release_n`; a force oscillating around *one* threshold therefore
//! switches at most once, and any two switches are at least `min(onset_ms, release_ms)` apart.
//!
//! ```
//! use hire_core::{Authority, AuthorityArbiter, Frame, Instant, Wrench, WrenchSample};
//! use hire_ime::arbiter::{ContactHysteresis, HysteresisParams};
//! use nalgebra::Vector3;
//! let mut a = ContactHysteresis::new(HysteresisParams::default()).unwrap();
//! let s = |ms: u64, f: f64| WrenchSample { t: Instant::from_micros(ms * 1000),
//!     wrench: Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, f), Vector3::zeros()) };
//! assert_eq!(a.update(&s(0, 3.0)), Authority::Reasoner);
//! assert_eq!(a.update(&s(10, 3.0)), Authority::Reasoner);
//! assert_eq!(a.update(&s(20, 3.0)), Authority::Executor); // 20 ms above 2 N
//! ```

use crate::{Error, Result};
use hire_core::config::PartConfig;
use hire_core::{Authority, AuthorityArbiter, Instant, WrenchSample};
use serde::{Deserialize, Serialize};

/// Parameters of `contact-hysteresis` (defaults: docs/architecture.md#arbiter).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HysteresisParams {
    /// Onset threshold on ‖F‖ (N).
    pub onset_n: f64,
    /// How long ‖F‖ must stay above `onset_n` (ms).
    pub onset_ms: f64,
    /// Release threshold on ‖F‖ (N), below `onset_n`.
    pub release_n: f64,
    /// How long ‖F‖ must stay below `release_n` (ms).
    pub release_ms: f64,
}

impl Default for HysteresisParams {
    fn default() -> Self {
        HysteresisParams {
            onset_n: 2.0,
            onset_ms: 20.0,
            release_n: 0.8,
            release_ms: 150.0,
        }
    }
}

impl HysteresisParams {
    fn validate(&self) -> Result<()> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !(pos(self.onset_n) && pos(self.release_n) && self.release_n < self.onset_n) {
            return Err(Error::invalid(
                "contact-hysteresis.onset_n/release_n",
                format!(
                    "need 0 < release_n < onset_n (N), got release_n = {}, onset_n = {}",
                    self.release_n, self.onset_n
                ),
            ));
        }
        if !(nonneg(self.onset_ms) && nonneg(self.release_ms)) {
            return Err(Error::invalid(
                "contact-hysteresis.onset_ms/release_ms",
                "durations must be finite and ≥ 0 (ms)",
            ));
        }
        Ok(())
    }
}

/// The `contact-hysteresis` arbiter (see the module docs).
#[derive(Debug, Clone)]
pub struct ContactHysteresis {
    onset_n: f64,
    release_n: f64,
    onset_us: u64,
    release_us: u64,
    authority: Authority,
    /// Start of the current run above `onset_n` (reasoner) or below `release_n` (executor).
    run_start: Option<Instant>,
    last_t: Option<Instant>,
    release_requested: bool,
    /// After an asked-for release: onset is disarmed until ‖F‖ < release_n.
    armed: bool,
    transitions: u64,
}

impl ContactHysteresis {
    /// An arbiter with these thresholds, starting with the reasoner in authority.
    pub fn new(p: HysteresisParams) -> Result<Self> {
        p.validate()?;
        Ok(ContactHysteresis {
            onset_n: p.onset_n,
            release_n: p.release_n,
            onset_us: (p.onset_ms * 1e3).round() as u64,
            release_us: (p.release_ms * 1e3).round() as u64,
            authority: Authority::Reasoner,
            run_start: None,
            last_t: None,
            release_requested: false,
            armed: true,
            transitions: 0,
        })
    }

    /// How many times authority changed since construction or reset.
    pub fn transitions(&self) -> u64 {
        self.transitions
    }

    fn switch(&mut self, to: Authority) {
        self.authority = to;
        self.run_start = None;
        self.transitions += 1;
    }
}

impl AuthorityArbiter for ContactHysteresis {
    fn update(&mut self, s: &WrenchSample) -> Authority {
        let f = s.wrench.force_norm();
        if !f.is_finite() || self.last_t.is_some_and(|t| s.t < t) {
            // No evidence from a broken sample or a clock that went back: restart the runs.
            self.run_start = None;
            if f.is_finite() {
                self.last_t = Some(s.t);
            }
            return self.authority;
        }
        self.last_t = Some(s.t);
        if self.release_requested {
            self.release_requested = false;
            if self.authority == Authority::Executor {
                self.switch(Authority::Reasoner);
                self.armed = false;
            }
        }
        match self.authority {
            Authority::Reasoner => {
                if f < self.release_n {
                    self.armed = true;
                }
                if self.armed && f > self.onset_n {
                    let start = *self.run_start.get_or_insert(s.t);
                    if s.t.as_micros() - start.as_micros() >= self.onset_us {
                        self.switch(Authority::Executor);
                    }
                } else {
                    self.run_start = None;
                }
            }
            Authority::Executor => {
                if f < self.release_n {
                    let start = *self.run_start.get_or_insert(s.t);
                    if s.t.as_micros() - start.as_micros() >= self.release_us {
                        self.switch(Authority::Reasoner);
                    }
                } else {
                    self.run_start = None;
                }
            }
        }
        self.authority
    }

    fn authority(&self) -> Authority {
        self.authority
    }

    fn request_release(&mut self) {
        self.release_requested = true;
    }

    fn reset(&mut self) {
        self.authority = Authority::Reasoner;
        self.run_start = None;
        self.last_t = None;
        self.release_requested = false;
        self.armed = true;
        self.transitions = 0;
    }
}

/// `AuthorityArbiter` for a stateless arbiter whose authority is always the reasoner's.
macro_rules! always_reasoner_arbiter {
    ($ty:ty) => {
        impl AuthorityArbiter for $ty {
            fn update(&mut self, _: &WrenchSample) -> Authority {
                Authority::Reasoner
            }
            fn authority(&self) -> Authority {
                Authority::Reasoner
            }
            fn request_release(&mut self) {}
            fn reset(&mut self) {}
        }
    };
}

/// `always-reasoner`: single-rate policies; the reasoner always commands.
#[derive(Debug, Clone, Copy, Default)]
pub struct AlwaysReasoner;

always_reasoner_arbiter!(AlwaysReasoner);

/// `always-both`: slow + fast policies (RDP) whose fast loop runs on every tick.
///
/// Authority stays with the reasoner so it keeps replanning; the fast executor runs anyway
/// because it declares `Activation::Always` (see `hire_core::Executor::activation`).
#[derive(Debug, Clone, Copy, Default)]
pub struct AlwaysBoth;

always_reasoner_arbiter!(AlwaysBoth);

fn build_hysteresis(part: &PartConfig) -> hire_core::Result<Box<dyn AuthorityArbiter>> {
    let p: HysteresisParams = part.params()?;
    Ok(Box::new(
        ContactHysteresis::new(p).map_err(|e| part.error(e.to_string()))?,
    ))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoParams {}

fn build_always_reasoner(part: &PartConfig) -> hire_core::Result<Box<dyn AuthorityArbiter>> {
    let _: NoParams = part.params()?;
    Ok(Box::new(AlwaysReasoner))
}

fn build_always_both(part: &PartConfig) -> hire_core::Result<Box<dyn AuthorityArbiter>> {
    let _: NoParams = part.params()?;
    Ok(Box::new(AlwaysBoth))
}

hire_core::register_arbiter!(
    "contact-hysteresis",
    "executor on |F| > onset_n for onset_ms, reasoner on |F| < release_n for release_ms or on request",
    build_hysteresis
);
hire_core::register_arbiter!(
    "always-reasoner",
    "single-rate policies: the reasoner always has authority",
    build_always_reasoner
);
hire_core::register_arbiter!(
    "always-both",
    "slow+fast policies (RDP): reasoner keeps authority, an Activation::Always executor runs every tick",
    build_always_both
);
