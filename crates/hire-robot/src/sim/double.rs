//! [`SpringWall`]: a test double of a simulated world — a first-order Cartesian arm above a
//! spring wall (the plane `z = wall_z`, free space above), with a 100 Hz F/T sensor, two tiny
//! cameras and a two-stage task (`contact`, then `retreat`).
//!
//! The arm emulates the motion–force controller: on motion axes the TCP velocity is
//! `(p_target − p)/τ + v_ff`; on force axes of the force frame it is an admittance
//! `k_f (W_target − W_exerted)`; the speed is capped by `max_vel`. The wall pushes back with
//! `k (wall_z − z)` along world +z (the *sensed* wrench is that reaction, in the TCP frame).
//! Optionally a scripted wrench trace replaces the contact model (authority tests); a scripted
//! world reports no task.
//!
//! ```
//! use hire_robot::sim::{double::SpringWall, SimWorld};
//! use hire_core::{Limits, Instant};
//! let mut w = SpringWall::new(Default::default());
//! let s0 = w.reset(7).unwrap();
//! let mut cmd = Limits::default().hold(&s0.tcp_pose, 1.0);
//! cmd.hold = false;
//! cmd.pose_target.translation.z = w.wall_z() - 0.002; // 2 mm into the wall
//! for _ in 0..2000 { w.step(&cmd).unwrap(); }
//! let f = w.robot_state().wrench_tcp.force().z;
//! assert!(f > 0.5, "the wall pushes back: {f}"); // sensed reaction along +z (TCP = world axes)
//! ```

use super::SimWorld;
use crate::backend::{StageOutcome, TaskStatus};
use crate::Result;
use hire_core::{
    BackendCommand, Frame, Image, Instant, Pose, RobotState, Twist, Wrench, WrenchSample,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A scripted sensed wrench (TCP frame) as a function of time; replaces the contact model.
pub type WrenchScript = Box<dyn Fn(Instant) -> Vector6<f64> + Send>;

/// Parameters of the [`SpringWall`] world (SI units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpringWallConfig {
    /// Nominal wall height (m).
    pub wall_z: f64,
    /// Per-episode uniform randomization of the wall height, ± (m).
    pub wall_jitter: f64,
    /// Wall stiffness (N/m).
    pub stiffness: f64,
    /// Motion tracking time constant τ (s).
    pub tau: f64,
    /// Force-axis admittance k_f (m/s per N).
    pub force_gain: f64,
    /// Start position of the TCP (m).
    pub start: [f64; 3],
    /// F/T noise standard deviation-like amplitude (N, uniform).
    pub noise_n: f64,
    /// Physics step (s).
    pub dt: f64,
    /// F/T sample period in physics steps.
    pub ft_every: u64,
    /// Camera resolution (square, pixels).
    pub image_px: usize,
}

impl Default for SpringWallConfig {
    fn default() -> Self {
        SpringWallConfig {
            wall_z: 0.0,
            wall_jitter: 0.0,
            stiffness: 2000.0,
            tau: 0.02,
            force_gain: 0.005,
            start: [0.0, 0.0, 0.05],
            noise_n: 0.0,
            dt: 1e-3,
            ft_every: 10,
            image_px: 8,
        }
    }
}

/// The first-order arm against a spring wall (see the module docs).
pub struct SpringWall {
    cfg: SpringWallConfig,
    script: Option<WrenchScript>,
    rng: ChaCha8Rng,
    wall_z: f64,
    step: u64,
    pose: Pose,
    vel: Vector3<f64>,
    gripper: f64,
    sensed_tcp: Vector6<f64>,
    pending: std::collections::VecDeque<WrenchSample>,
    contact_t: Option<Instant>,
    retreat_t: Option<Instant>,
}

impl SpringWall {
    /// A world with `cfg` (call [`SimWorld::reset`] before use).
    pub fn new(cfg: SpringWallConfig) -> Self {
        let mut w = SpringWall {
            rng: ChaCha8Rng::seed_from_u64(0),
            wall_z: cfg.wall_z,
            cfg,
            script: None,
            step: 0,
            pose: Pose::identity(),
            vel: Vector3::zeros(),
            gripper: 1.0,
            sensed_tcp: Vector6::zeros(),
            pending: Default::default(),
            contact_t: None,
            retreat_t: None,
        };
        w.reset_state();
        w
    }

    /// Replace the contact model by a scripted sensed wrench.
    pub fn with_script(mut self, script: WrenchScript) -> Self {
        self.script = Some(script);
        self
    }

    /// This episode's wall height (m).
    pub fn wall_z(&self) -> f64 {
        self.wall_z
    }

    /// Time now.
    pub fn now(&self) -> Instant {
        Instant::from_secs_f64(self.step as f64 * self.cfg.dt)
    }

    fn reset_state(&mut self) {
        let [x, y, z] = self.cfg.start;
        self.step = 0;
        self.pose = Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity());
        self.vel = Vector3::zeros();
        self.gripper = 1.0;
        self.sensed_tcp = Vector6::zeros();
        self.pending.clear();
        self.contact_t = None;
        self.retreat_t = None;
    }

    fn sense(&mut self) -> Vector6<f64> {
        let t = self.now();
        if let Some(s) = &self.script {
            return s(t);
        }
        let pen = self.wall_z - self.pose.translation.z;
        let f_world = Vector3::new(
            0.0,
            0.0,
            if pen > 0.0 {
                self.cfg.stiffness * pen
            } else {
                0.0
            },
        );
        let f_tcp = self.pose.rotation.inverse() * f_world;
        let mut w = Vector6::zeros();
        w.fixed_rows_mut::<3>(0).copy_from(&f_tcp);
        w
    }
}

impl SimWorld for SpringWall {
    fn name(&self) -> &str {
        "spring-wall"
    }

    fn reset(&mut self, seed: u64) -> Result<RobotState> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        let j = self.cfg.wall_jitter;
        self.wall_z = self.cfg.wall_z
            + if j > 0.0 {
                self.rng.random_range(-j..=j)
            } else {
                0.0
            };
        self.reset_state();
        Ok(self.robot_state())
    }

    fn dt(&self) -> f64 {
        self.cfg.dt
    }

    fn step(&mut self, cmd: &BackendCommand) -> Result<()> {
        let dt = self.cfg.dt;
        let p = self.pose.translation.vector;
        let target = cmd.pose_target.translation.vector;
        let mut v = (target - p) / self.cfg.tau;
        if !cmd.hold {
            v += cmd.twist_target.fixed_rows::<3>(0).into_owned();
            // Force axes of the force frame: admittance on (target − exerted).
            let rf = cmd.force_frame.rotation;
            let sensed_world = self.pose.rotation * self.sensed_tcp.fixed_rows::<3>(0).into_owned();
            let exerted_f = rf.inverse() * (-sensed_world);
            for i in 0..3 {
                if cmd.force_axes[i] {
                    let e = rf * Vector3::ith(i, 1.0);
                    let along = v.dot(&e);
                    let want = self.cfg.force_gain * (cmd.wrench_target[i] - exerted_f[i]);
                    v += e * (want - along);
                }
            }
        }
        let cap = cmd.max_vel[0].max(0.0);
        if v.norm() > cap {
            v *= cap / v.norm();
        }
        if !v.iter().all(|x| x.is_finite()) {
            v = Vector3::zeros();
        }
        self.vel = v;
        self.pose.translation.vector = p + v * dt;
        let rot = self.pose.rotation.try_slerp(
            &cmd.pose_target.rotation,
            (dt / self.cfg.tau).min(1.0),
            1e-9,
        );
        if let Some(r) = rot {
            self.pose.rotation = r;
        }
        if cmd.gripper.is_finite() {
            self.gripper += (cmd.gripper - self.gripper) * (dt / 0.05).min(1.0);
        }
        self.step += 1;
        self.sensed_tcp = self.sense();
        let t = self.now();
        let fz = self.sensed_tcp.fixed_rows::<3>(0).norm();
        if self.contact_t.is_none() && fz > 1.0 {
            self.contact_t = Some(t);
        }
        if self.contact_t.is_some()
            && self.retreat_t.is_none()
            && self.pose.translation.z > self.wall_z + 0.02
        {
            self.retreat_t = Some(t);
        }
        if self.step.is_multiple_of(self.cfg.ft_every.max(1)) {
            let mut w = self.sensed_tcp;
            if self.cfg.noise_n > 0.0 {
                let a = self.cfg.noise_n;
                for i in 0..3 {
                    w[i] += self.rng.random_range(-a..=a);
                }
            }
            if self.pending.len() >= 64 {
                self.pending.pop_front();
            }
            self.pending.push_back(WrenchSample {
                t,
                wrench: Wrench::from_vector(Frame::Tcp, w),
            });
        }
        Ok(())
    }

    fn robot_state(&self) -> RobotState {
        RobotState {
            t: self.now(),
            tcp_pose: self.pose,
            tcp_twist: Twist::new(Frame::World, self.vel, Vector3::zeros()),
            wrench_tcp: Wrench::from_vector(Frame::Tcp, self.sensed_tcp),
            gripper: self.gripper,
        }
    }

    fn poll_wrench(&mut self) -> Option<WrenchSample> {
        self.pending.pop_front()
    }

    fn render(&mut self, view: &str) -> Result<Option<Image>> {
        if view != "global" && view != "wrist" {
            return Ok(None);
        }
        let n = self.cfg.image_px;
        let mut img = Image::zeros(view, n, n, 2);
        let h = (self.pose.translation.z - self.wall_z) as f32;
        let contact = self.sensed_tcp.fixed_rows::<3>(0).norm() > 1.0;
        for y in 0..n {
            for x in 0..n {
                let i = (y * n + x) * 2;
                img.data[i] = h + 0.001 * (x + y) as f32;
                img.data[i + 1] = if contact { 1.0 } else { 0.0 };
            }
        }
        Ok(Some(img))
    }

    fn instruction(&self) -> String {
        "touch the wall, then retreat".into()
    }

    /// Hovering 0–15 mm above the wall out of contact is an aliased state: the views look the
    /// same before the first contact (keep probing: go down) and after it (retreat: go up).
    fn decision_point(&self) -> Option<hire_core::dataset::DecisionPoint> {
        let h = self.pose.translation.z - self.wall_z;
        let touching = self.sensed_tcp.fixed_rows::<3>(0).norm() > 0.5;
        if self.script.is_some() || touching || !(0.0..0.015).contains(&h) {
            return None;
        }
        Some(hire_core::dataset::DecisionPoint {
            name: "spring-wall.hover-before-vs-after-contact".into(),
            label: usize::from(self.contact_t.is_some()),
            classes: vec!["keep-probing".into(), "retreat".into()],
            prototypes: vec![[0.0, 0.0, -0.01, 1.0], [0.0, 0.0, 0.02, 1.0]],
            scale: [0.01, 0.01, 0.01, 1.0],
        })
    }

    fn task_status(&self) -> TaskStatus {
        if self.script.is_some() {
            // A scripted wrench trace is not a task.
            return TaskStatus::default();
        }
        let stage = |name: &str, t: Option<Instant>| StageOutcome {
            name: name.into(),
            success: t.is_some(),
            t,
        };
        let done = self.retreat_t.is_some();
        TaskStatus {
            stages: vec![
                stage("contact", self.contact_t),
                stage("retreat", self.retreat_t),
            ],
            done,
            success: done.then_some(true),
            metrics: Default::default(),
        }
    }
}
