//! Fault injection for safety tests and robustness evaluation: [`FaultyBackend`] wraps any
//! backend and corrupts its F/T stream or state in scheduled windows, and records every
//! command it forwards.
//!
//! | fault | what the runtime sees |
//! |---|---|
//! | [`FaultKind::Dropout`] | no sample (`poll_wrench` → `None`) |
//! | [`FaultKind::Stale`] | the last good sample again (frozen timestamp) |
//! | [`FaultKind::NonFinite`] | a sample with NaN force |
//! | [`FaultKind::Spike`] | the sample plus a wrench spike |
//! | [`FaultKind::NonFiniteState`] | a robot state with a NaN pose |

use crate::backend::RobotBackend;
use crate::Result;
use hire_core::{BackendCommand, Instant, RobotState, WrenchSample};
use serde::{Deserialize, Serialize};

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum FaultKind {
    /// The sensor delivers nothing.
    Dropout,
    /// The sensor repeats its last sample.
    Stale,
    /// The sensor delivers NaN.
    NonFinite,
    /// A wrench spike is added to the sample (N, N·m, TCP frame).
    Spike {
        /// The spike.
        wrench: [f64; 6],
    },
    /// The robot state has a NaN pose.
    NonFiniteState,
}

/// A fault active for backend time `from <= t < until`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// What.
    pub kind: FaultKind,
    /// Start.
    pub from: Instant,
    /// End (exclusive).
    pub until: Instant,
}

impl Fault {
    /// A sensor dropout for backend time `from <= t < until`.
    pub fn dropout(from: Instant, until: Instant) -> Self {
        Fault {
            kind: FaultKind::Dropout,
            from,
            until,
        }
    }
}

/// A backend wrapper that injects [`Fault`]s and records the commands it forwards.
pub struct FaultyBackend<B> {
    inner: B,
    faults: Vec<Fault>,
    last_good: Option<WrenchSample>,
    now: Instant,
    sent: Vec<BackendCommand>,
}

impl<B: RobotBackend> FaultyBackend<B> {
    /// Wrap `inner` with a fault schedule.
    pub fn new(inner: B, faults: Vec<Fault>) -> Self {
        FaultyBackend {
            inner,
            faults,
            last_good: None,
            now: Instant::ZERO,
            sent: Vec::new(),
        }
    }

    /// Every command forwarded to the inner backend, in order.
    pub fn sent(&self) -> &[BackendCommand] {
        &self.sent
    }

    /// The inner backend.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    fn active(&self, t: Instant) -> Option<FaultKind> {
        self.faults
            .iter()
            .find(|f| f.from <= t && t < f.until)
            .map(|f| f.kind)
    }
}

impl<B: RobotBackend> RobotBackend for FaultyBackend<B> {
    crate::forward_backend!(
        inner: name, clock, set_mode, stop, render, advance, instruction, task_status,
        decision_point
    );
    fn reset(&mut self, seed: u64) -> Result<RobotState> {
        self.last_good = None;
        self.sent.clear();
        let s = self.inner.reset(seed)?;
        self.now = s.t;
        Ok(s)
    }
    fn state(&mut self) -> Result<RobotState> {
        let mut s = self.inner.state()?;
        self.now = s.t;
        if self.active(s.t) == Some(FaultKind::NonFiniteState) {
            s.tcp_pose.translation.x = f64::NAN;
        }
        Ok(s)
    }
    fn poll_wrench(&mut self) -> Result<Option<WrenchSample>> {
        let Some(mut s) = self.inner.poll_wrench()? else {
            return Ok(None);
        };
        match self.active(s.t) {
            Some(FaultKind::Dropout) => Ok(None),
            Some(FaultKind::Stale) => Ok(self.last_good),
            Some(FaultKind::NonFinite) => {
                s.wrench.v[2] = f64::NAN;
                Ok(Some(s))
            }
            Some(FaultKind::Spike { wrench }) => {
                for (i, w) in wrench.iter().enumerate() {
                    s.wrench.v[i] += w;
                }
                Ok(Some(s))
            }
            _ => {
                self.last_good = Some(s);
                Ok(Some(s))
            }
        }
    }
    fn send(&mut self, cmd: &BackendCommand) -> Result<()> {
        self.sent.push(cmd.clone());
        self.inner.send(cmd)
    }
}
