//! Minimal implementations of the policy-side traits, for tests, benches and dataset generation
//! without `hire-ime`: a contact-hysteresis [`AuthorityArbiter`] and a pass-through
//! [`HybridController`].

use hire_core::{
    Authority, AuthorityArbiter, BackendCommand, HybridCommand, HybridController, Limits,
    RobotState, WrenchSample,
};

/// Contact hysteresis on ‖F‖ (the defaults of hire-ime's `contact-hysteresis`: docs/architecture.md#arbiter): onset when ‖F‖ > `onset_n` for
/// `onset_s`, release when ‖F‖ < `release_n` for `release_s`, or on request.
#[derive(Debug, Clone)]
pub struct HysteresisArbiter {
    /// Onset threshold (N).
    pub onset_n: f64,
    /// Onset dwell (s).
    pub onset_s: f64,
    /// Release threshold (N).
    pub release_n: f64,
    /// Release dwell (s).
    pub release_s: f64,
    auth: Authority,
    since: Option<hire_core::Instant>,
    release_requested: bool,
    need_fresh: bool,
}

impl Default for HysteresisArbiter {
    fn default() -> Self {
        HysteresisArbiter {
            onset_n: 2.0,
            onset_s: 0.02,
            release_n: 0.8,
            release_s: 0.15,
            auth: Authority::Reasoner,
            since: None,
            release_requested: false,
            need_fresh: false,
        }
    }
}

impl AuthorityArbiter for HysteresisArbiter {
    fn update(&mut self, s: &WrenchSample) -> Authority {
        let f = s.wrench.force_norm();
        if !f.is_finite() {
            return self.auth;
        }
        match self.auth {
            Authority::Reasoner => {
                if self.need_fresh {
                    if f < self.release_n {
                        self.need_fresh = false;
                    }
                    self.since = None;
                } else if f > self.onset_n {
                    let t0 = *self.since.get_or_insert(s.t);
                    if t0.secs_until(s.t) >= self.onset_s - 1e-9 {
                        self.auth = Authority::Executor;
                        self.since = None;
                    }
                } else {
                    self.since = None;
                }
            }
            Authority::Executor => {
                if self.release_requested {
                    self.release_requested = false;
                    self.auth = Authority::Reasoner;
                    self.since = None;
                    self.need_fresh = f >= self.release_n;
                } else if f < self.release_n {
                    let t0 = *self.since.get_or_insert(s.t);
                    if t0.secs_until(s.t) >= self.release_s - 1e-9 {
                        self.auth = Authority::Reasoner;
                        self.since = None;
                    }
                } else {
                    self.since = None;
                }
            }
        }
        self.auth
    }
    fn authority(&self) -> Authority {
        self.auth
    }
    fn request_release(&mut self) {
        if self.auth == Authority::Executor {
            self.release_requested = true;
        }
    }
    fn reset(&mut self) {
        *self = HysteresisArbiter {
            onset_n: self.onset_n,
            onset_s: self.onset_s,
            release_n: self.release_n,
            release_s: self.release_s,
            ..Default::default()
        };
    }
}

/// Copies the hybrid command into a backend command with the limits' caps, then
/// [`Limits::clamp`]s it; a non-finite command becomes [`Limits::hold`] at the measured pose.
#[derive(Debug, Clone, Default)]
pub struct PassThroughController {
    /// The limits applied.
    pub limits: Limits,
}

impl HybridController for PassThroughController {
    fn step(&mut self, cmd: &HybridCommand, state: &RobotState, _dt: f64) -> BackendCommand {
        let bc = self.limits.command(cmd);
        self.limits
            .clamp(&bc)
            .unwrap_or_else(|_| self.limits.hold(&state.tcp_pose, state.gripper))
    }
    fn reset(&mut self) {}
}

/// The dataset generator's policy-side parts for tests: a default [`HysteresisArbiter`] and
/// [`PassThroughController`] (pass `&parts` as the factory).
pub fn parts() -> (Box<dyn AuthorityArbiter>, Box<dyn HybridController>) {
    (
        Box::new(HysteresisArbiter::default()),
        Box::new(PassThroughController::default()),
    )
}

/// A dataset config for tests: `episodes` episodes from `seed`, generated on one thread
/// without a progress bar; everything else default.
pub fn dataset_config(episodes: usize, seed: u64) -> crate::dataset::DatasetConfig {
    crate::dataset::DatasetConfig {
        episodes,
        seed,
        progress: false,
        threads: Some(1),
        ..Default::default()
    }
}

/// One expert episode of `task` from `seed` on `sim` with `expert`, under this module's
/// arbiter and controller, recording no images (the episode of a test).
pub fn expert_episode(
    task: crate::TaskKind,
    seed: u64,
    sim: &crate::SimConfig,
    expert: &crate::expert::ExpertConfig,
) -> crate::Result<hire_core::dataset::Episode> {
    crate::expert::run_episode(
        task,
        seed,
        sim,
        expert,
        &crate::expert::RecordConfig {
            images: false,
            ..Default::default()
        },
        &mut HysteresisArbiter::default(),
        &mut PassThroughController::default(),
    )
}

/// [`dataset_config`] with the order decision ([`crate::expert::order`]) staged in every
/// episode, its class drawn per episode, and no executor images.
pub fn order_dataset_config(episodes: usize, seed: u64) -> crate::dataset::DatasetConfig {
    crate::dataset::DatasetConfig {
        expert: crate::expert::ExpertConfig {
            order_decision: crate::expert::OrderDecision::Random,
            ..Default::default()
        },
        record: crate::expert::RecordConfig {
            executor_image_stride: 0,
            ..Default::default()
        },
        ..dataset_config(episodes, seed)
    }
}
