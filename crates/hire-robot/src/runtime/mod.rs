//! The cross-rate runtime: one [`Policy`] on one [`RobotBackend`].
//!
//! # How it works
//! Every control tick `k` (1 kHz, `t = k · 1 ms`):
//! 1. read the robot state (non-finite → safe hold);
//! 2. every 10 ms poll the F/T sensor: a fresh sample goes into the episode's [`WrenchLog`]
//!    and to the [`AuthorityArbiter`]; NaN, a wrench over the limit, or no fresh sample for
//!    `stale_wrench_s` → safe hold;
//! 3. on the arbiter's ISR → IME transition: build the [`ContactEntry`] (pose + onset trace),
//!    **latch the last CCE** (once; it is held for the whole interval), instantiate the
//!    manifold, `begin` the executor and projector; the executor's first tick is the onset tick;
//! 4. on IME → ISR: close the interval and re-plan at once; the reasoner reads the *whole* log,
//!    contact trace included, and its new chunk is blended in from the last commanded pose;
//! 5. the executor ticks every 20 ms while it has authority (projected and embedded through the
//!    manifold); the reasoner decides every 200 ms while it has authority, its chunk merged into
//!    the running one by the [`ChunkBlender`];
//! 6. the [`HybridController`] turns the current hybrid command into a [`BackendCommand`]; the
//!    [`StepLimiter`] bounds the pose step by `max_twist · dt`; the [`TrackingGuard`] bounds
//!    the target's distance from the measured pose by `max_tracking_error`
//!    (`max_contact_tracking_error` while the latest F/T sample reads more than
//!    `contact_force_n`) and ramps an axis that switches from force to motion control in from
//!    the measured pose;
//!    [`hire_core::Limits::clamp`] bounds the rest (non-finite → safe hold); the backend gets
//!    it and advances one period.
//!
//! A safe hold sends [`hire_core::Limits::hold`] at the last finite *measured* pose (zero twist,
//! zero wrench, no force axes) for `hold_s`, then stops the robot (or resumes, by config). A
//! backend call that fails mid-episode (an RDK exception, a fault, a lost connection) is a hold
//! too ([`HoldCause::BackendFault`]): one hold command is sent, best effort, and the episode
//! ends with [`EndReason::BackendError`]. Every hold is recorded with its cause.
//!
//! In simulated time the reasoner runs inline (deterministic). On the wall clock the control
//! loop runs at a fixed period on the calling thread and the reasoner on its own thread: wrench
//! samples and decision requests go to it, and chunks come back, through bounded crossbeam
//! channels touched only with `try_send`/`try_recv` on the control path (no locks, no blocking).

use crate::backend::{ClockKind, ControlMode, RobotBackend, TaskStatus};
use crate::blend::{ChunkBlender, StepLimiter};
use crate::config::{ClockMode, Periods};
use crate::telemetry::{
    AuthorityInterval, DecisionRecord, EndReason, EpisodeRecord, HoldRecord, LatencyRecorder,
    Telemetry,
};
use crate::tracking::TrackingGuard;
use crate::{Error, Result, RuntimeConfig};
use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError, TrySendError};
use hire_core::{
    chart_command, hold_command, ime_to_hybrid, Action, Activation, Authority, AuthorityArbiter,
    BackendCommand, Cce, ContactEntry, ContextMode, ExecutorCommand, ExecutorInput, ExecutorParts,
    HoldCause, HybridCommand, HybridController, Image, Instant, InteractionManifold, Observation,
    Policy, Pose, Reasoner, ReasonerOutput, RobotState, WrenchLog, WrenchSample,
};
use std::time::Duration;

mod executor;
mod hold;
mod reasoner;
mod wall;
mod wrench;

use reasoner::{reasoner_worker, FromReasoner, ReasonerLink, ToReasoner};
use wall::drive_wall;
pub use wall::{SystemClock, WallClock};

/// Loops whose latency is recorded.
#[derive(Debug, Clone, Copy)]
enum Loop {
    Control = 0,
    Wrench = 1,
    Executor = 2,
    Reasoner = 3,
    Wakeup = 4,
}
/// Most F/T samples taken from a backend in one wrench tick.
const MAX_SAMPLES_PER_POLL: usize = 64;

const LOOP_NAMES: [&str; 5] = ["control", "wrench", "executor", "reasoner", "wakeup"];

struct ExecCtx {
    entry: ContactEntry,
    cce: Cce,
    manifold: Box<dyn InteractionManifold>,
    next_tick: u64,
}

struct ActiveHold {
    since: Instant,
    pose: Pose,
    record: usize,
}

/// The per-episode state of the cross-rate loop (see the module docs).
struct Runtime<'a> {
    cfg: &'a RuntimeConfig,
    periods: Periods,
    dt: f64,
    controller: &'a mut dyn HybridController,
    arbiter: &'a mut dyn AuthorityArbiter,
    executor: Option<&'a mut ExecutorParts>,
    activation: Option<Activation>,
    log: WrenchLog,
    /// The last finite measured state (a non-finite read leaves it as it was).
    state: RobotState,
    /// The last finite measured TCP pose (world ← tcp): where a safe hold keeps the robot.
    /// Updated whenever the measured pose is finite, even if other fields of that read are not.
    measured_pose: Pose,
    last_fresh: Instant,
    last_sample_t: Option<Instant>,
    authority: Authority,
    open_interval: Option<usize>,
    ctx: Option<ExecCtx>,
    latest: Option<ReasonerOutput>,
    blender: ChunkBlender,
    limiter: StepLimiter,
    tracking: TrackingGuard,
    exec_cmd: Option<HybridCommand>,
    gripper: f64,
    hold: Option<ActiveHold>,
    next_reason_tick: u64,
    next_wrench_tick: u64,
    in_flight: bool,
    /// The decision state (time, observed pose, ground truth) of the pending decision.
    pending_point: Option<(Instant, Pose, hire_core::dataset::DecisionPoint)>,
    decisions: Vec<DecisionRecord>,
    /// Authority changes and holds so far, counted in the order they happen within a tick.
    transitions: u64,
    /// `transitions` when the in-flight decision was requested: a decision requested before
    /// the last change or hold (even one later in the same tick) is stale.
    requested_after: u64,
    consecutive_misses: u32,
    end: Option<EndReason>,
    lat: [LatencyRecorder; 5],
    tel: Telemetry,
    holds: Vec<HoldRecord>,
    last_sent: Option<Pose>,
    task: TaskStatus,
    t: Instant,
}

fn finite_pose(p: &Pose) -> bool {
    p.translation.vector.iter().all(|x| x.is_finite())
        && p.rotation.coords.iter().all(|x| x.is_finite())
}

impl<'a> Runtime<'a> {
    fn new(
        cfg: &'a RuntimeConfig,
        controller: &'a mut dyn HybridController,
        arbiter: &'a mut dyn AuthorityArbiter,
        executor: Option<&'a mut ExecutorParts>,
        init: RobotState,
    ) -> Result<Self> {
        let exec_hz = executor.as_ref().map(|e| e.executor.rate_hz());
        let periods = cfg.periods(exec_hz)?;
        let activation = executor.as_ref().map(|e| e.executor.activation());
        let ticks = (cfg.episode.max_duration_s * cfg.rates.control_hz).ceil() as usize + 1;
        let lat = [
            LatencyRecorder::with_capacity(ticks),
            LatencyRecorder::with_capacity(ticks / periods.wrench as usize + 1),
            LatencyRecorder::with_capacity(ticks / periods.executor as usize + 1),
            LatencyRecorder::with_capacity(ticks / periods.reasoner as usize + 1),
            LatencyRecorder::with_capacity(ticks),
        ];
        let mut blender = ChunkBlender::new(cfg.blending.clone());
        blender.reset(
            Action {
                tcp_target: init.tcp_pose,
                gripper: init.gripper,
            },
            Instant::ZERO,
        );
        let mut limiter = StepLimiter::default();
        limiter.reset(Some(init.tcp_pose));
        Ok(Runtime {
            cfg,
            periods,
            dt: periods.control_us as f64 * 1e-6,
            controller,
            arbiter,
            executor,
            activation,
            log: WrenchLog::default(),
            gripper: init.gripper,
            measured_pose: init.tcp_pose,
            state: init,
            last_fresh: Instant::ZERO,
            last_sample_t: None,
            authority: Authority::Reasoner,
            open_interval: None,
            ctx: None,
            latest: None,
            blender,
            limiter,
            tracking: TrackingGuard::default(),
            exec_cmd: None,
            hold: None,
            next_reason_tick: 0,
            next_wrench_tick: 0,
            in_flight: false,
            pending_point: None,
            decisions: Vec::new(),
            transitions: 0,
            requested_after: 0,
            consecutive_misses: 0,
            end: None,
            lat,
            tel: Telemetry::default(),
            holds: Vec::new(),
            last_sent: None,
            task: TaskStatus::default(),
            t: Instant::ZERO,
        })
    }

    /// Whether the executor currently drives the robot.
    fn executor_drives(&self) -> bool {
        match self.activation {
            None => false,
            Some(Activation::Always) => true,
            Some(Activation::InContact) => self.authority == Authority::Executor,
        }
    }

    /// Whether the reasoner is due to plan (it has authority, or the executor is `Always`).
    fn reasoner_plans(&self) -> bool {
        self.authority == Authority::Reasoner || self.activation.is_none()
    }

    fn latency(&mut self, l: Loop, since: std::time::Instant) {
        self.lat[l as usize].record(since.elapsed().as_secs_f64() * 1e6);
    }

    /// One control tick `k`.
    fn tick(
        &mut self,
        k: u64,
        backend: &mut dyn RobotBackend,
        link: &mut ReasonerLink<'_>,
    ) -> Result<()> {
        let start = std::time::Instant::now();
        let t = Instant::from_micros(k * self.periods.control_us);
        self.t = t;
        let st = backend.state()?;
        if finite_pose(&st.tcp_pose) {
            self.measured_pose = st.tcp_pose;
        }
        if st.is_finite() {
            self.state = st;
        } else {
            self.begin_hold(t, HoldCause::NonFiniteSensor, "robot state is not finite");
        }
        // Poll at every wrench period boundary crossed (the wall clock may skip ticks).
        if k >= self.next_wrench_tick {
            self.next_wrench_tick = (k / self.periods.wrench + 1) * self.periods.wrench;
            self.wrench_tick(t, backend, link)?;
        }
        self.collect_reasoner(t, link)?;
        if let Some(h) = &self.hold {
            if t.since(h.since).as_secs_f64() >= self.cfg.safety.hold_s {
                let rec = h.record;
                if self.cfg.safety.resume_after_hold && self.sensors_ok(t) {
                    self.resume(t, rec);
                } else {
                    self.holds[rec].end = Some(t);
                    backend.stop()?;
                    self.end = Some(EndReason::SafeStop {
                        cause: self.holds[rec].cause,
                    });
                    self.latency(Loop::Control, start);
                    return Ok(());
                }
            }
        }
        if self.hold.is_none()
            && self.reasoner_plans()
            && !self.in_flight
            && k >= self.next_reason_tick
        {
            self.decide(t, k, backend, link)?;
        }
        if self.hold.is_none() && self.executor_drives() {
            if let Some(next) = self.ctx.as_ref().map(|c| c.next_tick) {
                if k >= next {
                    self.executor_tick(t, k, backend)?;
                }
            }
        }
        let cmd = self.command(t);
        backend.send(&cmd)?;
        self.tel.commands_sent += 1;
        if cmd.hold {
            self.tel.hold_commands += 1;
        } else if let Some(prev) = self.last_sent {
            let step = (cmd.pose_target.translation.vector - prev.translation.vector).norm();
            self.tel.max_pose_step_m = self.tel.max_pose_step_m.max(step);
        }
        self.last_sent = Some(cmd.pose_target);
        self.task = backend.task_status();
        if self.task.done && self.end.is_none() {
            self.end = Some(EndReason::TaskDone);
        }
        self.latency(Loop::Control, start);
        Ok(())
    }

    /// A call failed mid-episode (a backend error, or the reasoner thread gone): hold at the
    /// last finite measured pose, recorded with its cause and the error, send that hold once
    /// (best effort: the backend may be gone), and end the episode with the error.
    fn fail(&mut self, backend: &mut dyn RobotBackend, e: Error) {
        let t = self.t;
        let cause = match e {
            Error::Thread(_) => HoldCause::PolicyError,
            _ => HoldCause::BackendFault,
        };
        let mut message = e.to_string();
        self.begin_hold(t, cause, message.clone());
        if let Some(h) = &self.hold {
            let (pose, rec) = (h.pose, h.record);
            match backend.send(&self.cfg.limits.hold(&pose, self.gripper)) {
                Ok(()) => {
                    self.tel.commands_sent += 1;
                    self.tel.hold_commands += 1;
                    self.last_sent = Some(pose);
                }
                Err(e2) => message.push_str(&format!("; the hold command failed too: {e2}")),
            }
            self.holds[rec].end = Some(t);
        }
        self.end = Some(EndReason::BackendError { message });
    }

    /// Let time pass on the backend: `ticks` control periods.
    fn advance(&mut self, backend: &mut dyn RobotBackend, ticks: u64) -> Result<()> {
        backend.advance(ticks as f64 * self.dt)
    }

    fn command(&mut self, t: Instant) -> BackendCommand {
        let limits = &self.cfg.limits;
        if let Some(h) = &self.hold {
            self.tracking.reset();
            return limits.hold(&h.pose, self.gripper);
        }
        let hybrid = if self.executor_drives() {
            self.exec_cmd.clone().unwrap_or_else(|| self.hold_here())
        } else {
            match self.blender.sample(t) {
                Some(a) => HybridCommand::motion(a.tcp_target, a.gripper),
                None => hold_command(&self.state),
            }
        };
        if hybrid.gripper.is_finite() {
            self.gripper = hybrid.gripper.clamp(0.0, 1.0);
        }
        let mut raw = self.controller.step(&hybrid, &self.state, self.dt);
        raw.pose_target = self.limiter.limit(&raw.pose_target, limits, self.dt);
        if finite_pose(&raw.pose_target) {
            let err =
                (raw.pose_target.translation.vector - self.measured_pose.translation.vector).norm();
            self.tel.max_tracking_error_m = self.tel.max_tracking_error_m.max(err);
        }
        let contact = self
            .log
            .latest()
            .is_some_and(|s| s.wrench.force_norm() > limits.contact_force_n);
        if self
            .tracking
            .limit(&mut raw, &self.measured_pose, contact, limits, self.dt)
        {
            self.tel.tracking_clamps += 1;
            // The step limiter bounds steps from the pose actually sent.
            self.limiter.reset(Some(raw.pose_target));
        }
        match limits.clamp(&raw) {
            Ok(c) => c,
            Err(cause) => {
                self.begin_hold(t, cause, "controller produced a non-finite command");
                self.tracking.reset();
                let pose = self.hold.as_ref().map_or(self.measured_pose, |h| h.pose);
                self.cfg.limits.hold(&pose, self.gripper)
            }
        }
    }

    fn note_deadline(&mut self, t: Instant, missed: bool) {
        if missed {
            self.consecutive_misses += 1;
            self.tel.deadline_misses += 1;
            self.lat[Loop::Control as usize].miss();
            if self.consecutive_misses >= self.cfg.safety.deadline_misses_to_hold.max(1) {
                let n = self.consecutive_misses;
                self.begin_hold(
                    t,
                    HoldCause::DeadlineMiss,
                    format!("{n} consecutive control deadlines missed"),
                );
            }
        } else {
            self.consecutive_misses = 0;
        }
    }

    fn finish(
        mut self,
        policy: &str,
        backend: &mut dyn RobotBackend,
        seed: u64,
        clock: ClockKind,
        ticks: u64,
    ) -> EpisodeRecord {
        let t = self.t;
        if let Some(i) = self.open_interval.take() {
            self.tel.intervals[i].end = None;
        }
        if let Some(h) = self.hold.take() {
            if self.holds[h.record].end.is_none() {
                self.holds[h.record].end = Some(t);
            }
        }
        let end = self.end.take().unwrap_or(EndReason::Timeout);
        if let Err(e) = backend.stop() {
            // The episode is over either way; the record says why the stop failed.
            if !matches!(end, EndReason::BackendError { .. }) {
                self.holds.push(HoldRecord {
                    t,
                    cause: HoldCause::PolicyError,
                    detail: format!("stop failed: {e}"),
                    pose: self.measured_pose,
                    end: Some(t),
                    resumed: false,
                });
            }
        }
        for (i, name) in LOOP_NAMES.iter().enumerate() {
            let s = self.lat[i].stats();
            if s.count > 0 || i == Loop::Control as usize {
                self.tel.loops.insert(name.to_string(), s);
            }
        }
        EpisodeRecord {
            policy: policy.to_string(),
            backend: backend.name().to_string(),
            seed,
            clock,
            duration_s: t.as_secs_f64(),
            ticks,
            end,
            stages: self.task.stages.clone(),
            success: self.task.success,
            metrics: std::mem::take(&mut self.task.metrics),
            decisions: self.decisions,
            holds: self.holds,
            telemetry: self.tel,
            config: self.cfg.clone(),
        }
    }
}

/// Run one episode of `policy` on `backend` and return its record.
///
/// The clock is `cfg.episode.clock` (`auto` = the backend's own): simulated time runs the
/// reasoner inline and is deterministic for a deterministic backend and policy; wall time runs
/// the control loop at a fixed period on this thread and the reasoner on its own thread.
///
/// Errors: an invalid config or a backend that fails to reset or enter its mode. A backend
/// failure during the episode is a [`HoldCause::BackendFault`] hold (one hold command at the
/// last measured pose, best effort) and ends it with [`EndReason::BackendError`] in the record.
pub fn run_episode(
    policy: &mut Policy,
    backend: &mut dyn RobotBackend,
    cfg: &RuntimeConfig,
    seed: u64,
) -> Result<EpisodeRecord> {
    run_episode_with_clock(policy, backend, cfg, seed, &mut SystemClock::new())
}

/// [`run_episode`] with the wall-clock loop on `wall_clock` (used only when the episode runs on the
/// wall clock): a scripted [`WallClock`] tests the loop's waits, deadline accounting and
/// catch-up without real time.
pub fn run_episode_with_clock(
    policy: &mut Policy,
    backend: &mut dyn RobotBackend,
    cfg: &RuntimeConfig,
    seed: u64,
    wall_clock: &mut dyn WallClock,
) -> Result<EpisodeRecord> {
    cfg.validate()?;
    let clock = match cfg.episode.clock {
        ClockMode::Auto => backend.clock(),
        ClockMode::Simulated => ClockKind::Simulated,
        ClockMode::Wall => ClockKind::Wall,
    };
    let init = backend.reset(seed)?;
    if !init.is_finite() {
        return Err(Error::backend(
            backend.name(),
            "initial robot state is not finite",
        ));
    }
    backend.set_mode(ControlMode::MotionForce { realtime: false })?;
    let Policy {
        name,
        reasoner,
        executor,
        controller,
        arbiter,
    } = policy;
    reasoner.reset();
    controller.reset();
    arbiter.reset();
    let mut rt = Runtime::new(
        cfg,
        controller.as_mut(),
        arbiter.as_mut(),
        executor.as_mut(),
        init.clone(),
    )?;
    if rt.activation == Some(Activation::Always) {
        let entry = ContactEntry {
            t: Instant::ZERO,
            tcp_pose: init.tcp_pose,
            trace: Vec::new(),
        };
        rt.begin_executor(Instant::ZERO, 0, entry, Cce::default());
    }
    let max_ticks = (cfg.episode.max_duration_s * cfg.rates.control_hz).round() as u64;
    match clock {
        ClockKind::Simulated => {
            let mut link = ReasonerLink::Inline(reasoner.as_mut());
            let mut k = 0;
            while k < max_ticks {
                let r = rt
                    .tick(k, backend, &mut link)
                    .and_then(|_| rt.advance(backend, 1));
                if let Err(e) = r {
                    rt.fail(backend, e);
                }
                k += 1;
                if rt.end.is_some() {
                    break;
                }
            }
            Ok(rt.finish(name, backend, seed, clock, k))
        }
        ClockKind::Wall => {
            let (tx, wrx) = bounded::<ToReasoner>(cfg.realtime.reasoner_queue);
            let (wtx, rx) = bounded::<FromReasoner>(2);
            let reasoner: &mut dyn Reasoner = reasoner.as_mut();
            let ticks = std::thread::scope(|s| {
                let worker = s.spawn(move || reasoner_worker(reasoner, wrx, wtx));
                let mut link = ReasonerLink::Thread { tx, rx };
                let ticks = drive_wall(&mut rt, backend, &mut link, cfg, max_ticks, wall_clock);
                drop(link);
                if worker.join().is_err() && rt.end.is_none() {
                    rt.end = Some(EndReason::BackendError {
                        message: "reasoner thread panicked".into(),
                    });
                }
                ticks
            });
            Ok(rt.finish(name, backend, seed, clock, ticks))
        }
    }
}
