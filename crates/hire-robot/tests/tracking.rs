//! The tracking-error bound and the bumpless force → motion transfer (`TrackingGuard`), with
//! non-default limits: a stale pose target left by force control never reaches the backend,
//! and free-space motion that stays within the bound is not touched.

mod common;

use common::*;
use hire_core::{
    BackendCommand, Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput, ExecutorOutput,
    HybridCommand, Limits, Pose,
};
use hire_robot::sim::double::{SpringWall, SpringWallConfig};
use hire_robot::sim::SimBackend;
use hire_robot::{run_episode, RuntimeConfig, TrackingGuard};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use proptest::prelude::*;

const DT: f64 = 1e-3;

/// Non-default limits: the 15 N bound, other twist caps, tracking bounds of 15 mm /
/// 0.06 rad in free space and 4 mm / 0.03 rad in contact (from 0.8 N).
fn limits() -> Limits {
    Limits {
        max_twist: [0.2, 0.2, 0.2, 0.8, 0.8, 0.8],
        max_acc: [1.5, 4.0],
        max_tracking_error: [0.015, 0.06],
        max_contact_tracking_error: [0.004, 0.03],
        contact_force_n: 0.8,
        ..Limits::default()
    }
}

/// The bound the runtime applied at the `k`-th command (contact or free space).
fn bound_at(b: &Recorder<impl Sized>, k: usize, l: &Limits) -> [f64; 2] {
    if b.contact_before(k, l) {
        l.max_contact_tracking_error
    } else {
        l.max_tracking_error
    }
}

/// Time of the force → motion switch (s).
const SWITCH_S: f64 = 0.4;

/// What a trained executor did on the connector: presses 5.5 N with x, y, z force-controlled
/// (world frame) while its z pose target keeps running down, 60 mm/s from the entry pose, to
/// 12 mm below the wall; at [`SWITCH_S`] it switches every axis to motion control and keeps
/// the stale target.
struct StaleTargetExecutor {
    entry: Option<Pose>,
    wall_z: f64,
}

impl Executor for StaleTargetExecutor {
    fn activation(&self) -> hire_core::Activation {
        hire_core::Activation::Always
    }
    fn begin(&mut self, entry: &ContactEntry, _cce: &Cce) -> hire_core::Result<()> {
        self.entry = Some(entry.tcp_pose);
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let t = input.t.as_secs_f64();
        let mut pose = self.entry.unwrap_or(input.state.tcp_pose);
        pose.translation.z = (pose.translation.z - 0.06 * t).max(self.wall_z - 0.012);
        let force = t < SWITCH_S - 1e-9;
        let mut w = Vector6::zeros();
        if force {
            w[2] = -5.5;
        }
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(HybridCommand {
                pose_target: pose,
                wrench_target: w,
                force_axes: [force, force, force, false, false, false],
                frame: Isometry3::identity(),
                gripper: 1.0,
            }),
            request_release: false,
        })
    }
}

/// A soft spring wall (500 N/m at z = 0) with the TCP starting 2 mm above it. The double's
/// arm is kinematic (it reaches any motion target, whatever the wall pushes), so this world
/// checks the commands; the force is checked on hire-sim's impedance arm below.
fn wall_backend(limits: &Limits) -> Recorder<SimBackend<SpringWall>> {
    let world = SpringWall::new(SpringWallConfig {
        start: [0.0, 0.0, 0.002],
        stiffness: 500.0,
        ..Default::default()
    });
    Recorder::new(SimBackend::new(world, limits.clone()))
}

fn run_stale(limits: &Limits) -> (hire_robot::EpisodeRecord, Recorder<SimBackend<SpringWall>>) {
    let exec = StaleTargetExecutor {
        entry: None,
        wall_z: 0.0,
    };
    let mut p = policy(
        ScriptReasoner::new(hover),
        Some(executor_parts(exec)),
        limits,
    );
    let mut b = wall_backend(limits);
    let mut cfg = RuntimeConfig {
        limits: limits.clone(),
        ..Default::default()
    };
    cfg.episode.max_duration_s = 0.8;
    let rec = run_episode(&mut p, &mut b, &cfg, 1).unwrap();
    (rec, b)
}

fn error(target: &Pose, measured: &Pose) -> (Vector3<f64>, f64) {
    (
        target.translation.vector - measured.translation.vector,
        (target.rotation * measured.rotation.inverse()).angle(),
    )
}

#[test]
fn a_stale_force_axis_target_switched_to_motion_stays_within_the_bound() {
    let limits = limits();
    assert_ne!(limits, Limits::default());
    let (rec, b) = run_stale(&limits);
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    let sent = b.commands();
    assert_eq!(sent.len(), 800);
    // Tick by tick: no command sent has a larger pose error than the bound.
    for (k, c) in sent.iter().enumerate() {
        let [bl, br] = bound_at(&b, k, &limits);
        let (d, a) = error(&c.pose_target, &b.last_finite_pose_before(k));
        assert!(d.norm() <= bl * (1.0 + 1e-9), "tick {k}: {} m", d.norm());
        assert!(a <= br, "tick {k}: {a} rad");
    }
    // The switch tick's target is the measured pose on the switched axes; then the error grows
    // at most max_twist · dt per tick.
    let ks = (1..sent.len())
        .find(|&k| sent[k - 1].force_axes[2] && !sent[k].force_axes[2])
        .expect("the executor switches to motion");
    assert_eq!(ks, 400);
    let m = b.last_finite_pose_before(ks);
    let (d, _) = error(&sent[ks].pose_target, &m);
    assert!(d.norm() < 1e-12, "switch tick: target − measured = {d:?}");
    for (k, c) in sent.iter().enumerate().skip(ks) {
        let (d, _) = error(&c.pose_target, &b.last_finite_pose_before(k));
        for i in 0..3 {
            let ramp = limits.max_twist[i] * DT * (k - ks) as f64;
            assert!(
                d[i].abs() <= ramp + 1e-12,
                "tick {k} axis {i}: {} > {ramp}",
                d[i]
            );
        }
    }
    // The step limiter's output never got far past the bound (the limiter restarts from the
    // pose sent), and the guard acted on most ticks of the press and after the switch.
    let tel = &rec.telemetry;
    assert!(tel.tracking_clamps > 200, "{tel:?}");
    let bl = limits.max_contact_tracking_error[0];
    assert!(b.contact_before(ks, &limits), "pressing at the switch");
    assert!(tel.max_tracking_error_m > bl && tel.max_tracking_error_m < 2.0 * bl);
}

// ---- end to end on hire-sim's connector scene (impedance arm, 2000 N/m) ----

/// On hire-sim: from the home pose down to 3 mm above the table (motion), then from
/// [`PRESS_S`] the trained executor's stale-target press (x, y, z force-controlled at 5.5 N, z
/// target running 60 mm/s to 12 mm below the table top), then from [`RELEASE_S`] every axis
/// motion-controlled with that target.
#[cfg(feature = "sim")]
struct TablePress {
    entry: Option<Pose>,
}

#[cfg(feature = "sim")]
const PRESS_S: f64 = 1.6;
#[cfg(feature = "sim")]
const RELEASE_S: f64 = 2.2;

#[cfg(feature = "sim")]
impl Executor for TablePress {
    fn activation(&self) -> hire_core::Activation {
        hire_core::Activation::Always
    }
    fn begin(&mut self, entry: &ContactEntry, _cce: &Cce) -> hire_core::Result<()> {
        self.entry = Some(entry.tcp_pose);
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let t = input.t.as_secs_f64();
        let mut pose = self.entry.unwrap_or(input.state.tcp_pose);
        let force = (PRESS_S - 1e-9..RELEASE_S - 1e-9).contains(&t);
        pose.translation.z = if t < PRESS_S - 1e-9 {
            0.003
        } else {
            (0.003 - 0.06 * (t - PRESS_S)).max(-0.012)
        };
        let mut w = Vector6::zeros();
        if force {
            w[2] = -5.5;
        }
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(HybridCommand {
                pose_target: pose,
                wrench_target: w,
                force_axes: [force, force, force, false, false, false],
                frame: Isometry3::identity(),
                gripper: input.state.gripper,
            }),
            request_release: false,
        })
    }
}

/// The table press on hire-sim: the record, the largest sensed force while pressing and
/// after the switch to motion (N).
#[cfg(feature = "sim")]
fn run_table_press(limits: &Limits) -> (hire_robot::EpisodeRecord, f64, f64) {
    use hire_robot::sim::hire_sim_adapter::hire_sim_backend;
    let kind = hire_sim::TaskKind::Connector;
    let inner = hire_sim_backend(kind, 1, hire_sim::SimConfig::default()).unwrap();
    let mut b = Recorder::new(inner);
    let mut p = policy(
        ScriptReasoner::new(hover),
        Some(executor_parts(TablePress { entry: None })),
        limits,
    );
    let mut cfg = RuntimeConfig {
        limits: limits.clone(),
        ..Default::default()
    };
    cfg.episode.max_duration_s = 2.8;
    let rec = run_episode(&mut p, &mut b, &cfg, 1).unwrap();
    let fmax = |lo: f64, hi: f64| {
        b.states
            .iter()
            .enumerate()
            .filter(|(k, _)| (lo..hi).contains(&(*k as f64 * DT)))
            .map(|(_, s)| s.wrench_tcp.force().norm())
            .fold(0.0, f64::max)
    };
    (rec, fmax(PRESS_S, RELEASE_S), fmax(RELEASE_S, 10.0))
}

#[cfg(feature = "sim")]
#[test]
fn on_hire_sim_a_stale_press_target_no_longer_overloads_after_the_switch() {
    let limits = limits();
    let (rec, press, after) = run_table_press(&limits);
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert_eq!(rec.end, hire_robot::EndReason::Timeout);
    assert!(press > 3.0, "it pressed: {press} N");
    // About 2000 N/m × 4 mm = 8 N, not 2000 N/m × 12 mm = 24 N; the task's own overload
    // criterion (true contact force > 15 N) never fired.
    assert!(after < 12.0, "{after} N sensed after the switch");
    let peak = rec.metrics["peak_force_n"];
    assert!(peak < 12.0, "true peak {peak} N");
    assert!(rec.telemetry.tracking_clamps > 0);
}

#[cfg(feature = "sim")]
#[test]
fn on_hire_sim_without_the_bound_the_stale_target_overloads() {
    // The same run with a bound no target reaches (the ramp alone does not save it): after
    // the switch the stale 12 mm presses more than 15 N, and the task ends in an overload.
    let limits = Limits {
        max_tracking_error: [1.0, 10.0],
        max_contact_tracking_error: [1.0, 10.0],
        ..limits()
    };
    let (rec, press, _) = run_table_press(&limits);
    assert!(press > 3.0 && press < 12.0, "{press} N while pressing");
    let peak = rec.metrics["peak_force_n"];
    assert!(peak > 15.0, "true peak {peak} N");
    assert_eq!(rec.end, hire_robot::EndReason::TaskDone, "the task failed");
    assert_eq!(rec.success, Some(false));
    assert!(rec.duration_s > RELEASE_S && rec.duration_s < RELEASE_S + 0.2);
}

/// A goal 1 m along world x: the step limiter moves the target at the x twist cap.
fn far_x(_k: usize, obs: &hire_core::Observation) -> Pose {
    obs.tcp_pose * Isometry3::translation(1.0, 0.0, 0.0)
}

fn free_space(limits: &Limits) -> (hire_robot::EpisodeRecord, Vec<BackendCommand>, f64) {
    let mut p = policy(ScriptReasoner::new(far_x), None, limits);
    let mut b = Recorder::new(SimBackend::new(
        SpringWall::new(SpringWallConfig::default()),
        limits.clone(),
    ));
    let mut cfg = RuntimeConfig {
        limits: limits.clone(),
        ..Default::default()
    };
    cfg.episode.max_duration_s = 0.6;
    let rec = run_episode(&mut p, &mut b, &cfg, 1).unwrap();
    let speed = b
        .states
        .windows(2)
        .map(|w| (w[1].tcp_pose.translation.x - w[0].tcp_pose.translation.x) / DT)
        .fold(0.0, f64::max);
    (rec, b.commands(), speed)
}

#[test]
fn free_space_motion_at_the_twist_cap_is_not_slowed() {
    // Default bounds, the spring wall's τ = 20 ms and no feed-forward: the arm lags its target
    // by up to v·τ = 5 mm at 0.25 m/s, within the bound: every command equals the one sent
    // with no bound at all, bit for bit.
    let limits = Limits {
        max_twist: [0.25, 0.3, 0.3, 1.0, 1.0, 1.0],
        ..Limits::default()
    };
    let (rec, sent, speed) = free_space(&limits);
    let (rec_u, sent_u, _) = free_space(&unbounded(&limits));
    assert!(rec.holds.is_empty() && rec_u.holds.is_empty());
    assert_eq!(rec.telemetry.tracking_clamps, 0);
    assert!(
        rec.telemetry.max_tracking_error_m > 0.004,
        "{:?}",
        rec.telemetry
    );
    assert_eq!(sent, sent_u, "bit-identical commands within the bound");
    assert!(speed > 0.245, "the arm reached the twist cap: {speed} m/s");
}

fn unbounded(l: &Limits) -> Limits {
    Limits {
        max_tracking_error: [10.0, 10.0],
        max_contact_tracking_error: [10.0, 10.0],
        ..l.clone()
    }
}

/// On hire-sim's connector scene: 1.2 s toward a goal `goal` away from home (world), the
/// commands sent and the telemetry.
#[cfg(feature = "sim")]
fn free_space_sim(
    limits: &Limits,
    goal: Isometry3<f64>,
) -> (hire_robot::EpisodeRecord, Vec<BackendCommand>) {
    use hire_robot::sim::hire_sim_adapter::hire_sim_backend;
    let kind = hire_sim::TaskKind::Connector;
    let inner = hire_sim_backend(kind, 2, hire_sim::SimConfig::default()).unwrap();
    let mut b = Recorder::new(inner);
    let reasoner = ScriptReasoner::new(move |_k, obs: &hire_core::Observation| goal * obs.tcp_pose);
    let mut p = policy(reasoner, None, limits);
    let mut cfg = RuntimeConfig {
        limits: limits.clone(),
        ..Default::default()
    };
    cfg.episode.max_duration_s = 1.2;
    let rec = run_episode(&mut p, &mut b, &cfg, 2).unwrap();
    (rec, b.commands())
}

#[cfg(feature = "sim")]
#[test]
fn free_space_on_hire_sim_at_the_twist_caps_is_not_slowed() {
    // hire-sim's arm interpolator (τ = 50 ms, 2 m/s², 5 rad/s²) lags a step-limited target
    // by about 15 mm and 0.09 rad at the default caps: inside the default free-space bound
    // [0.025, 0.15], so the commands are bit-identical to those with no bound, translation
    // and rotation.
    let limits = Limits::default();
    for goal in [
        Isometry3::translation(0.0, 0.5, 0.0),
        Isometry3::rotation(Vector3::new(0.0, 0.0, 2.0)),
    ] {
        let (rec, sent) = free_space_sim(&limits, goal);
        let (_, sent_u) = free_space_sim(&unbounded(&limits), goal);
        assert!(rec.holds.is_empty(), "{:?}", rec.holds);
        assert_eq!(rec.telemetry.tracking_clamps, 0, "{goal:?}");
        assert_eq!(sent, sent_u, "{goal:?}: bit-identical within the bound");
    }
    // ... while the contact bound (5 mm) would have slowed it: the lag is larger than that.
    let (rec, _) = free_space_sim(&limits, Isometry3::translation(0.0, 0.5, 0.0));
    assert!(
        rec.telemetry.max_tracking_error_m > 0.01,
        "{:?}",
        rec.telemetry
    );
}

// ---- the guard on its own: random selection switches, frames and targets ----

fn pose_near(p: &Pose, d: [f64; 3], r: [f64; 3]) -> Pose {
    Isometry3::from_parts(
        Translation3::from(p.translation.vector + Vector3::from(d)),
        UnitQuaternion::from_scaled_axis(Vector3::from(r)) * p.rotation,
    )
}

fn command(target: Pose, sel: [bool; 6], frame: UnitQuaternion<f64>, l: &Limits) -> BackendCommand {
    let mut c = l.hold(&target, 1.0);
    c.hold = false;
    c.force_axes = sel;
    c.force_frame = Isometry3::from_parts(Translation3::new(0.1, 0.0, 0.0), frame);
    c.twist_target = Vector6::new(0.1, -0.1, 0.05, 0.2, -0.3, 0.1);
    c
}

#[derive(Debug, Clone)]
struct Step {
    sel: [bool; 6],
    target: ([f64; 3], [f64; 3]),
    moved: [f64; 3],
    contact: bool,
}

fn step() -> impl Strategy<Value = Step> {
    (
        proptest::array::uniform6(proptest::bool::weighted(0.4)),
        proptest::array::uniform3(-0.03f64..0.03),
        proptest::array::uniform3(-0.3f64..0.3),
        proptest::array::uniform3(-0.0005f64..0.0005),
        proptest::bool::weighted(0.7),
    )
        .prop_map(|(sel, d, r, moved, contact)| Step {
            sel,
            target: (d, r),
            moved,
            contact,
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn the_guard_bounds_every_command_and_switches_bumplessly(
        frame in proptest::array::uniform3(-3.0f64..3.0),
        steps in proptest::collection::vec(step(), 1..60),
        small in proptest::bool::ANY,
    ) {
        let l = Limits {
            max_twist: [0.05, 0.1, 0.2, 0.5, 0.8, 1.0],
            max_tracking_error: [0.012, 0.07],
            max_contact_tracking_error: [0.006, 0.05],
            ..Limits::default()
        };
        let r = UnitQuaternion::from_scaled_axis(Vector3::from(frame));
        let mut g = TrackingGuard::default();
        let mut measured = Isometry3::translation(0.3, -0.2, 0.4);
        let mut prev: Option<[bool; 6]> = None;
        // Axis → ticks since it switched from force to motion control.
        let mut since: [Option<usize>; 6] = [None; 6];
        for (n, s) in steps.iter().enumerate() {
            measured = pose_near(&measured, s.moved, [0.0; 3]);
            // Targets either within a fraction of the bound or anywhere up to 3 cm / 0.3 rad.
            let scale = if small { 0.1 } else { 1.0 };
            let d = s.target.0.map(|x| x * scale);
            let rv = s.target.1.map(|x| x * scale);
            let raw = command(pose_near(&measured, d, rv), s.sel, r, &l);
            let mut out = raw.clone();
            let changed = g.limit(&mut out, &measured, s.contact, &l, DT);
            let bound = if s.contact { l.max_contact_tracking_error } else { l.max_tracking_error };
            for j in 0..6 {
                since[j] = match (prev, s.sel[j]) {
                    (_, true) => None,
                    (Some(p), false) if p[j] => Some(0),
                    (_, false) => since[j].map(|k| k + 1),
                };
            }
            prev = Some(s.sel);
            // 1. Never beyond the bound.
            let (e, a) = error(&out.pose_target, &measured);
            prop_assert!(e.norm() <= bound[0] * (1.0 + 1e-9), "step {n}: {}", e.norm());
            prop_assert!(a <= bound[1] * (1.0 + 1e-9), "step {n}: {a}");
            // 2. An axis that switched to motion k ticks ago is at most k · max_twist · dt
            //    from the measured pose (0 on the switch tick).
            let el = r.inverse() * e;
            let er = r.inverse() * (out.pose_target.rotation * measured.rotation.inverse()).scaled_axis();
            for j in 0..6 {
                if let Some(k) = since[j] {
                    let v = if j < 3 { el[j] } else { er[j - 3] };
                    let ramp = l.max_twist[j] * DT * k as f64;
                    prop_assert!(v.abs() <= ramp + 1e-9, "step {n} axis {j}: {v} > {ramp}");
                }
            }
            // 3. Unchanged means bit-identical; changed means something was out of bounds.
            if changed {
                prop_assert!(out != raw);
            } else {
                prop_assert_eq!(&out, &raw);
            }
            // 4. Only the pose target and the twist feed-forward may change.
            prop_assert_eq!(out.wrench_target, raw.wrench_target);
            prop_assert_eq!(out.force_axes, raw.force_axes);
            prop_assert_eq!(out.force_frame, raw.force_frame);
            prop_assert_eq!(out.max_vel, raw.max_vel);
            for i in 0..6 {
                prop_assert!(out.twist_target[i].abs() <= raw.twist_target.norm() + 1e-12);
            }
        }
    }

    #[test]
    fn a_target_within_the_bound_on_steady_axes_passes_untouched(
        d in proptest::array::uniform3(-0.002f64..0.002),
        rv in proptest::array::uniform3(-0.015f64..0.015),
        sel in proptest::array::uniform6(proptest::bool::ANY),
        frame in proptest::array::uniform3(-3.0f64..3.0),
    ) {
        // Norms ≤ 3.5 mm and 0.026 rad: inside [0.004, 0.03] for a selection held steady.
        let l = limits();
        let r = UnitQuaternion::from_scaled_axis(Vector3::from(frame));
        let measured = Isometry3::translation(0.3, -0.2, 0.4);
        let mut g = TrackingGuard::default();
        for _ in 0..3 {
            let raw = command(pose_near(&measured, d, rv), sel, r, &l);
            let mut out = raw.clone();
            prop_assert!(!g.limit(&mut out, &measured, true, &l, DT));
            prop_assert_eq!(&out, &raw);
        }
    }
}

#[test]
fn a_frame_change_counts_the_direction_not_the_axis_index() {
    // Force on world z; the next command is motion-only in a frame whose x axis is world z:
    // its x axis switched (starts at the measured pose), its z axis (world −x) did not.
    let l = limits();
    let measured = Isometry3::identity();
    let mut g = TrackingGuard::default();
    let target = Isometry3::translation(0.002, 0.0, -0.002);
    let mut c = command(
        target,
        [false, false, true, false, false, false],
        UnitQuaternion::identity(),
        &l,
    );
    assert!(!g.limit(&mut c, &measured, true, &l, DT));
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2);
    assert!((tilt * Vector3::x() - Vector3::z()).norm() < 1e-12);
    let mut c = command(target, [false; 6], tilt, &l);
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    let p = c.pose_target.translation.vector;
    assert!(p.z.abs() < 1e-12, "world z (frame x) switched: {p:?}");
    assert!(
        (p.x - 0.002).abs() < 1e-12,
        "world x (frame −z) kept: {p:?}"
    );
    // The feed-forward along the switched axis (+0.05 m/s on world z) points back from the
    // −2 mm error, not outward: kept. The rest is untouched too.
    let raw = command(target, [false; 6], tilt, &l).twist_target;
    assert!(
        (c.twist_target - raw).norm() < 1e-12,
        "{:?}",
        c.twist_target
    );
}

#[test]
fn a_hold_or_a_non_finite_command_passes_and_restarts_the_guard() {
    let l = limits();
    let measured = Isometry3::identity();
    let far = Isometry3::translation(0.0, 0.0, -0.012);
    let mut g = TrackingGuard::default();
    let mut c = command(
        far,
        [false, false, true, false, false, false],
        UnitQuaternion::identity(),
        &l,
    );
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    let mut h = l.hold(&far, 1.0);
    assert!(!g.limit(&mut h, &measured, true, &l, DT));
    assert_eq!(h, l.hold(&far, 1.0));
    let mut nan = command(far, [false; 6], UnitQuaternion::identity(), &l);
    nan.pose_target.translation.x = f64::NAN;
    let before = nan.clone();
    assert!(!g.limit(&mut nan, &measured, true, &l, DT));
    assert!(nan.pose_target.translation.x.is_nan());
    assert_eq!(nan.force_axes, before.force_axes);
    // After the restart z is no longer "switched": it gets the full bound at once.
    let mut c = command(far, [false; 6], UnitQuaternion::identity(), &l);
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    assert!((c.pose_target.translation.z + 0.004).abs() < 1e-12);
}

#[test]
fn a_target_exactly_at_the_bound_passes_untouched() {
    let l = limits(); // contact bound 4 mm
    let measured = Isometry3::identity();
    let mut g = TrackingGuard::default();
    let raw = command(
        Isometry3::translation(0.0, 0.0, -0.004),
        [false; 6],
        UnitQuaternion::identity(),
        &l,
    );
    let mut c = raw.clone();
    assert!(!g.limit(&mut c, &measured, true, &l, DT));
    assert_eq!(c, raw);
    // ... and per axis: one tick after a switch the allowance is max_twist · dt = 0.2 mm.
    let mut g = TrackingGuard::default();
    let sel = [false, false, true, false, false, false];
    let mut c = command(measured, sel, UnitQuaternion::identity(), &l);
    assert!(!g.limit(&mut c, &measured, true, &l, DT));
    let mut c = command(measured, [false; 6], UnitQuaternion::identity(), &l);
    assert!(
        !g.limit(&mut c, &measured, true, &l, DT),
        "switch tick, at the pose"
    );
    let raw = command(
        Isometry3::translation(0.0, 0.0, -0.2 * DT),
        [false; 6],
        UnitQuaternion::identity(),
        &l,
    );
    let mut c = raw.clone();
    assert!(!g.limit(&mut c, &measured, true, &l, DT));
    assert_eq!(c, raw);
}

#[test]
fn feed_forward_that_pushes_further_out_is_removed_where_the_target_was_clamped() {
    let l = limits();
    let measured = Isometry3::identity();
    let far = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, -0.012),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2),
    );
    // Norm clamp: the target is 12 mm below and 0.2 rad about x; the feed-forward pushes
    // down (outward) at 0.1 m/s and sideways at 0.05 m/s, turns about +x (outward) and +y.
    let mut g = TrackingGuard::default();
    let mut c = command(far, [false; 6], UnitQuaternion::identity(), &l);
    c.twist_target = Vector6::new(0.05, 0.0, -0.1, 0.3, 0.2, 0.0);
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    let t = c.twist_target;
    assert!(t[2].abs() < 1e-12, "outward linear part removed: {t:?}");
    assert!((t[0] - 0.05).abs() < 1e-12, "sideways part kept: {t:?}");
    assert!(t[3].abs() < 1e-12, "outward angular part removed: {t:?}");
    assert!((t[4] - 0.2).abs() < 1e-12, "other angular part kept: {t:?}");
    // Inward feed-forward (back toward the measured pose) is kept.
    let mut g = TrackingGuard::default();
    let mut c = command(far, [false; 6], UnitQuaternion::identity(), &l);
    c.twist_target = Vector6::new(0.0, 0.0, 0.1, -0.3, 0.0, 0.0);
    let inward = c.twist_target;
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    assert!(
        (c.twist_target - inward).norm() < 1e-12,
        "{:?}",
        c.twist_target
    );
    // Per-axis clamp on the switch tick: z was force-controlled, the error is 2 mm (within
    // the bound) but z's allowance is 0; its outward feed-forward goes, x's stays.
    let mut g = TrackingGuard::default();
    let sel = [false, false, true, false, false, false];
    let mut c = command(measured, sel, UnitQuaternion::identity(), &l);
    assert!(!g.limit(&mut c, &measured, true, &l, DT));
    let near = Isometry3::translation(0.0, 0.0, -0.002);
    let mut c = command(near, [false; 6], UnitQuaternion::identity(), &l);
    c.twist_target = Vector6::new(0.05, 0.0, -0.1, 0.0, 0.0, 0.0);
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    assert!(c.pose_target.translation.z.abs() < 1e-12);
    assert!(c.twist_target[2].abs() < 1e-12 && (c.twist_target[0] - 0.05).abs() < 1e-12);
    // Norm clamp only (no component beyond the bound): 3 mm down and 3 mm along −x is
    // 4.24 mm; the outward part of the feed-forward along that direction goes, the rest stays.
    let diag = Isometry3::translation(-0.003, 0.0, -0.003);
    let u = Vector3::new(-1.0, 0.0, -1.0) / 2f64.sqrt();
    let mut g = TrackingGuard::default();
    let mut c = command(diag, [false; 6], UnitQuaternion::identity(), &l);
    c.twist_target = Vector6::new(-0.1, 0.05, 0.0, 0.0, 0.0, 0.0);
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    let v = c.twist_target.fixed_rows::<3>(0).into_owned();
    assert!(v.dot(&u).abs() < 1e-12, "{v:?}");
    assert!(
        (v - Vector3::new(-0.05, 0.05, 0.05)).norm() < 1e-12,
        "{v:?}"
    );
    let mut g = TrackingGuard::default();
    let mut c = command(diag, [false; 6], UnitQuaternion::identity(), &l);
    c.twist_target = Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0);
    assert!(g.limit(&mut c, &measured, true, &l, DT));
    assert_eq!(
        c.twist_target,
        Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0),
        "inward: kept"
    );
}

#[test]
fn a_non_finite_input_passes_through_and_restarts_the_guard() {
    let l = limits();
    let measured = Isometry3::identity();
    let far = Isometry3::translation(0.0, 0.0, -0.012);
    let z_force = [false, false, true, false, false, false];
    let bad_frame = |q: nalgebra::Quaternion<f64>| {
        let mut c = command(far, z_force, UnitQuaternion::identity(), &l);
        c.force_frame.rotation = UnitQuaternion::new_unchecked(q);
        c
    };
    let mut nan_target = command(far, z_force, UnitQuaternion::identity(), &l);
    nan_target.pose_target.translation.x = f64::NAN;
    let mut nan_rotation = command(far, z_force, UnitQuaternion::identity(), &l);
    nan_rotation.pose_target.rotation =
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    let cases = [
        ("target translation", nan_target, measured),
        ("target rotation", nan_rotation, measured),
        (
            "frame NaN",
            bad_frame(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0)),
            measured,
        ),
        (
            "frame zero",
            bad_frame(nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0)),
            measured,
        ),
        (
            "measured",
            command(far, z_force, UnitQuaternion::identity(), &l),
            Isometry3::translation(f64::NAN, 0.0, 0.0),
        ),
    ];
    for (what, bad, m) in cases {
        let mut g = TrackingGuard::default();
        // z force-controlled, then the bad command (with z force-controlled too), then z
        // motion-controlled: the bad command restarted the guard, so z is not "switched" and
        // gets the full bound at once instead of starting at the measured pose.
        let mut c = command(far, z_force, UnitQuaternion::identity(), &l);
        assert!(g.limit(&mut c, &measured, true, &l, DT));
        let mut b = bad.clone();
        assert!(!g.limit(&mut b, &m, true, &l, DT), "{what}");
        assert_eq!(format!("{b:?}"), format!("{bad:?}"), "{what}: untouched");
        let mut c = command(far, [false; 6], UnitQuaternion::identity(), &l);
        assert!(g.limit(&mut c, &measured, true, &l, DT));
        let z = c.pose_target.translation.z;
        assert!((z + 0.004).abs() < 1e-12, "{what}: {z}");
    }
}

#[test]
fn an_unusable_dt_does_not_grow_the_allowance() {
    let l = limits();
    let measured = Isometry3::identity();
    let far = Isometry3::translation(0.0, 0.0, -0.012);
    for dt in [f64::NAN, f64::INFINITY, -1.0, 0.0] {
        let mut g = TrackingGuard::default();
        let z_force = [false, false, true, false, false, false];
        let mut c = command(far, z_force, UnitQuaternion::identity(), &l);
        g.limit(&mut c, &measured, true, &l, DT);
        for _ in 0..3 {
            let mut c = command(far, [false; 6], UnitQuaternion::identity(), &l);
            assert!(g.limit(&mut c, &measured, true, &l, dt));
            let z = c.pose_target.translation.z;
            assert!(z.abs() < 1e-12, "dt {dt}: {z}");
        }
    }
}
