//! [`Sim`]: one task scene, the floating gripper, the emulated arm controller, the F/T sensor and
//! the cameras, stepped at 1 kHz.

use crate::camera;
use crate::config::SimConfig;
use crate::controller::{ArmController, EeState};
use crate::convert::{iso_from_g, iso_to_g, v_from_g, v_to_g};
use crate::sensor::FtSensor;
use crate::tasks::{self, SceneCtx, TaskKind, TaskScene, Truth};
use crate::Result;
use ::nalgebra::{Isometry3, Point3, Vector3, Vector6};
use hire_core::dataset::{DecisionPoint, StageOutcome};
use hire_core::{
    BackendCommand, Frame, Image, Instant, Limits, Observation, Pose, RobotState, Wrench,
    WrenchSample,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use std::collections::BTreeMap;

/// A camera of the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum View {
    /// Fixed global camera looking at the workspace.
    Global,
    /// Camera on the wrist, looking along the tool axis.
    Wrist,
}

impl View {
    /// The image name (`"global"` / `"wrist"`).
    pub fn name(self) -> &'static str {
        match self {
            View::Global => "global",
            View::Wrist => "wrist",
        }
    }
}

/// Gripper geometry (TCP frame: +z along the tool toward the work, fingers along ±x).
pub(crate) const FINGER_HALF: [f64; 3] = [0.005, 0.008, 0.02];
pub(crate) const MAX_GAP: f64 = 0.08;

/// The simulator of one task episode. See the crate docs for the stepping contract.
pub struct Sim {
    cfg: SimConfig,
    task_kind: TaskKind,
    seed: u64,
    pub(crate) world: PhysicsWorld,
    pub(crate) gripper: RigidBodyHandle,
    pub(crate) fingers: [ColliderHandle; 2],
    pub(crate) palm: ColliderHandle,
    pub(crate) scene: Box<dyn TaskScene>,
    arm: ArmController,
    sensor: FtSensor,
    twist_noise: crate::sensor::TwistNoise,
    t_us: u64,
    ext_world: Vector6<f64>,
    ext_filt: Vector6<f64>,
    last_cmd_hold: bool,
    nonfinite_cmds: u64,
    steps: u64,
}

impl std::fmt::Debug for Sim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sim")
            .field("task", &self.task_kind)
            .field("seed", &self.seed)
            .field("t", &self.time())
            .finish()
    }
}

impl Sim {
    /// Build task `task` randomized by `seed`.
    pub fn new(task: TaskKind, seed: u64, config: SimConfig) -> Result<Sim> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_0F5C_E4E5);
        let scene = tasks::build(task, &mut rng, config.variation, &config.overlay);
        let sensor_rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xF7);
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        {
            let ip = &mut world.integration_parameters;
            ip.dt = config.physics.dt as f32;
            let soft = SpringCoefficients::new(
                config.physics.contact_frequency_hz as f32,
                config.physics.contact_damping_ratio as f32,
            );
            ip.contact_softness = soft;
            ip.static_contact_softness = soft;
            ip.normalized_prediction_distance = config.physics.prediction_distance as f32;
            ip.num_solver_iterations = config.physics.solver_iterations.max(1);
            // Contact recycling reuses contact points while a pair drifts less than 5 cm
            // (× length_unit): far too coarse for millimetre clearances — stale contacts jam the
            // plug and keep touching flags alive. Always recompute.
            ip.contact_recycling = false;
        }
        let home = scene.home();
        let c = &config.controller;
        let gripper = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(iso_to_g(&home))
                .gravity_scale(0.0)
                .can_sleep(false)
                .gyroscopic_forces_enabled(false)
                .linear_damping(0.0)
                .angular_damping(0.0)
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    c.mass as f32,
                    Vector::splat(c.inertia as f32),
                )),
        );
        let geom = scene.gripper_geom();
        let mut fingers = [ColliderHandle::invalid(); 2];
        for (i, s) in [-1.0, 1.0].into_iter().enumerate() {
            let h = world.insert_collider(
                ColliderBuilder::cuboid(
                    FINGER_HALF[0] as f32,
                    FINGER_HALF[1] as f32,
                    FINGER_HALF[2] as f32,
                )
                .density(0.0)
                .friction(0.8)
                .user_data(camera::material::encode(0.85, false))
                .position(iso_to_g(&finger_pose(
                    s,
                    geom.initial_gap,
                    geom.tool_length,
                ))),
                Some(gripper),
            );
            fingers[i] = h;
        }
        let palm = world.insert_collider(
            ColliderBuilder::cuboid(0.05, 0.015, 0.012)
                .density(0.0)
                .user_data(camera::material::encode(0.6, false))
                .position(iso_to_g(&Isometry3::translation(
                    0.0,
                    0.0,
                    -geom.tool_length - 2.0 * FINGER_HALF[2] - 0.012,
                ))),
            Some(gripper),
        );
        let mut sim = Sim {
            arm: ArmController::new(config.controller.clone(), &home),
            sensor: FtSensor::new(config.sensor.clone(), sensor_rng),
            twist_noise: crate::sensor::TwistNoise::new(
                config.sensor.twist_noise,
                ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ 0x7715),
            ),
            cfg: config,
            task_kind: task,
            seed,
            world,
            gripper,
            fingers,
            palm,
            scene,
            t_us: 0,
            ext_world: Vector6::zeros(),
            ext_filt: Vector6::zeros(),
            last_cmd_hold: false,
            nonfinite_cmds: 0,
            steps: 0,
        };
        sim.arm.gripper = geom.initial_gap / MAX_GAP;
        let mut scene = std::mem::replace(&mut sim.scene, tasks::placeholder());
        scene.build(&mut sim.world, gripper);
        sim.scene = scene;
        // One settling step so the broad phase (ray casts, contacts) is built at t = 0; the
        // clock stays at zero.
        sim.world.step();
        Ok(sim)
    }

    /// Start a new episode of the same task with another seed (rebuilds the scene).
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        *self = Sim::new(self.task_kind, seed, self.cfg.clone())?;
        Ok(())
    }

    /// The task.
    pub fn task(&self) -> TaskKind {
        self.task_kind
    }

    /// The seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Simulated time since the episode start.
    pub fn time(&self) -> Instant {
        Instant::from_micros(self.t_us)
    }

    /// Physics step (s).
    pub fn dt(&self) -> f64 {
        self.cfg.physics.dt
    }

    /// The natural-language instruction of the episode.
    pub fn instruction(&self) -> String {
        self.scene.instruction()
    }

    /// The views this task's policy observes (the connector task: wrist only).
    pub fn views(&self) -> &'static [View] {
        self.scene.views()
    }

    /// The home pose of the TCP (world ← tcp).
    pub fn home(&self) -> Pose {
        self.scene.home()
    }

    /// Default limits for commands in this task.
    pub fn limits(&self) -> Limits {
        Limits::default()
    }

    /// The TCP pose, world ← tcp.
    pub fn tcp_pose(&self) -> Pose {
        iso_from_g(self.world.bodies[self.gripper].position())
    }

    /// The pose the arm's interpolator currently tracks (world ← tcp).
    pub fn reference_pose(&self) -> Pose {
        self.arm.reference()
    }

    /// Exact (noise-free) external wrench on the tool over the last step, TCP frame, about the
    /// TCP (N, N·m): what the environment exerts on the tool.
    pub fn true_wrench_tcp(&self) -> Wrench {
        let r = self.tcp_pose().rotation.inverse();
        Wrench::new(
            Frame::Tcp,
            r * self.ext_world.fixed_rows::<3>(0).into_owned(),
            r * self.ext_world.fixed_rows::<3>(3).into_owned(),
        )
    }

    /// Exact external wrench on the tool over the last step, world frame, about the TCP.
    pub fn true_wrench_world(&self) -> Wrench {
        Wrench::from_vector(Frame::World, self.ext_world)
    }

    /// The sum of contact-pair normal impulses on the gripper's colliders over the last step
    /// divided by dt (world frame, N): an independent check of the sensor's force channel
    /// (friction impulses are not included).
    pub fn contact_normal_force_world(&self) -> Vector3<f64> {
        let mut f = Vector3::zeros();
        let body = &self.world.bodies[self.gripper];
        for &ch in body.colliders() {
            for pair in self.world.contact_pairs_with(ch) {
                let imp = v_from_g(pair.total_impulse());
                // total_impulse pushes collider2 away from collider1... sign by which side is ours.
                let ours_first = pair.collider1 == ch;
                f += if ours_first { -imp } else { imp };
            }
        }
        f / self.dt()
    }

    /// The measured robot state (the wrench is the latest F/T sample, noisy).
    pub fn robot_state(&self) -> RobotState {
        let b = &self.world.bodies[self.gripper];
        RobotState {
            t: self.time(),
            tcp_pose: self.tcp_pose(),
            tcp_twist: self
                .twist_noise
                .measure(v_from_g(b.linvel()), v_from_g(b.angvel())),
            wrench_tcp: self
                .sensor
                .latest()
                .map(|s| s.wrench)
                .unwrap_or(Wrench::zero(Frame::Tcp)),
            gripper: self.gripper_opening(),
        }
    }

    /// Gripper opening in [0, 1] as the fingers are (a held object stops them).
    pub fn gripper_opening(&self) -> f64 {
        let stop = self.scene.finger_stop().map(|g| g / MAX_GAP).unwrap_or(0.0);
        self.arm.gripper.max(stop).min(1.0)
    }

    /// The new 100 Hz F/T sample produced by the last step, if any (once).
    pub fn poll_wrench(&mut self) -> Option<WrenchSample> {
        self.sensor.poll()
    }

    /// The latest delivered F/T sample.
    pub fn latest_wrench(&self) -> Option<WrenchSample> {
        self.sensor.latest()
    }

    /// Injected sensor faults so far: `[dropouts, stale, spikes]`.
    pub fn sensor_fault_counts(&self) -> [u64; 3] {
        self.sensor.fault_counts
    }

    /// One 1 ms physics step executing `cmd` (the emulated arm clamps nothing itself: clamp
    /// with [`Limits::clamp`] before; a non-finite command becomes a hold at the reference).
    pub fn step(&mut self, cmd: &BackendCommand) {
        let dt = self.dt();
        let finite = Limits {
            max_wrench: [f64::MAX; 6],
            max_twist: [f64::MAX; 6],
            max_delta_perp: f64::MAX,
            max_rho_rate: f64::MAX,
            max_acc: [f64::MAX; 2],
            max_tracking_error: [f64::MAX; 2],
            max_contact_tracking_error: [f64::MAX; 2],
            contact_force_n: f64::MAX,
        }
        .clamp(cmd);
        let cmd = match finite {
            Ok(c) => c,
            Err(_) => {
                self.nonfinite_cmds += 1;
                Limits::default().hold(&self.arm.reference(), self.arm.gripper)
            }
        };
        self.last_cmd_hold = cmd.hold;
        let (pose, v0, w0) = {
            let b = &self.world.bodies[self.gripper];
            (
                iso_from_g(b.position()),
                v_from_g(b.linvel()),
                v_from_g(b.angvel()),
            )
        };
        let st = EeState {
            pose,
            v: v0,
            w: w0,
            ext: self.ext_filt,
        };
        let (f, tau) = self.arm.step(&cmd, &st, dt);
        // Environment "field" wrench (e.g. the connector's seating detent): acts on the tool,
        // so it is part of what the sensor measures.
        let ctx = self.scene_ctx();
        let env = self.scene.env_wrench(&ctx, &self.world);
        // Finger positions from the gripper opening (held objects stop them).
        let geom = self.scene.gripper_geom();
        let mut gap = self.arm.gripper * MAX_GAP;
        if let Some(min_gap) = self.scene.finger_stop() {
            gap = gap.max(min_gap);
        }
        for (i, s) in [-1.0, 1.0].into_iter().enumerate() {
            if let Some(c) = self.world.colliders.get_mut(self.fingers[i]) {
                c.set_position_wrt_parent(iso_to_g(&finger_pose(s, gap, geom.tool_length)));
            }
        }
        {
            let b = &mut self.world.bodies[self.gripper];
            b.reset_forces(true);
            b.reset_torques(true);
            b.add_force(v_to_g(&(f + env.fixed_rows::<3>(0))), true);
            b.add_torque(v_to_g(&(tau + env.fixed_rows::<3>(3))), true);
        }
        self.world.step();
        self.twist_noise.step();
        self.t_us += (dt * 1e6).round() as u64;
        self.steps += 1;
        let (v1, w1) = {
            let b = &self.world.bodies[self.gripper];
            (v_from_g(b.linvel()), v_from_g(b.angvel()))
        };
        let m = self.cfg.controller.mass;
        let inertia = self.cfg.controller.inertia;
        let fe = m * (v1 - v0) / dt - f;
        let te = inertia * (w1 - w0) / dt - tau;
        self.ext_world.fixed_rows_mut::<3>(0).copy_from(&fe);
        self.ext_world.fixed_rows_mut::<3>(3).copy_from(&te);
        let a = dt / (0.005 + dt);
        self.ext_filt += a * (self.ext_world - self.ext_filt);
        let tcp = self.true_wrench_tcp();
        self.sensor.feed(self.time(), tcp.as_vector());
        let ctx = self.scene_ctx();
        let mut scene = std::mem::replace(&mut self.scene, tasks::placeholder());
        scene.update(&ctx, &mut self.world, self.gripper);
        self.scene = scene;
    }

    pub(crate) fn scene_ctx(&self) -> SceneCtx {
        let b = &self.world.bodies[self.gripper];
        SceneCtx {
            t: self.time(),
            tcp: iso_from_g(b.position()),
            v: v_from_g(b.linvel()),
            w: v_from_g(b.angvel()),
            ext_world: self.ext_filt,
            ext_raw: self.ext_world,
            gripper: self.arm.gripper,
            hold: self.last_cmd_hold,
        }
    }

    /// The pose of a camera, world ← camera (OpenCV axes: z forward, x right, y down).
    pub fn camera_pose(&self, view: View) -> Pose {
        self.camera_setup(view).0
    }

    fn camera_setup(&self, view: View) -> (Pose, Vec<ColliderHandle>) {
        match view {
            View::Global => (self.scene.global_camera(), vec![]),
            View::Wrist => {
                let tcp = self.tcp_pose();
                let tl = self.scene.gripper_geom().tool_length;
                let eye = Point3::new(0.0, -0.05, -tl - 0.075);
                let target = Point3::new(0.0, 0.0, 0.06);
                let cam_in_tcp = look_at(&eye, &target, &Vector3::new(0.0, -1.0, 0.0));
                (tcp * cam_in_tcp, vec![self.palm])
            }
        }
    }

    /// Render one view (48×48×2 by default: depth (m), intensity).
    pub fn render(&self, view: View) -> Image {
        let (pose, exclude) = self.camera_setup(view);
        let key = match view {
            View::Global => 0x0061_06a1,
            View::Wrist => 0x0003_2157,
        };
        camera::render(
            &self.world,
            view.name(),
            &pose,
            &self.cfg.camera,
            &exclude,
            key,
        )
    }

    /// What a policy observes now: the task's views, instruction, state and latest wrench.
    pub fn observation(&self) -> Observation {
        let st = self.robot_state();
        Observation {
            t: self.time(),
            views: self.views().iter().map(|v| self.render(*v)).collect(),
            instruction: self.instruction(),
            tcp_pose: st.tcp_pose,
            tcp_twist: st.tcp_twist,
            gripper: st.gripper,
            wrench: st.wrench_tcp,
        }
    }

    /// [`Sim::observation`] without rendering (empty `views`).
    pub fn observation_without_images(&self) -> Observation {
        let st = self.robot_state();
        Observation {
            t: self.time(),
            views: vec![],
            instruction: self.instruction(),
            tcp_pose: st.tcp_pose,
            tcp_twist: st.tcp_twist,
            gripper: st.gripper,
            wrench: st.wrench_tcp,
        }
    }

    /// Stage outcomes so far, in task order.
    pub fn stage_outcomes(&self) -> Vec<StageOutcome> {
        self.scene.stages()
    }

    /// Name of the stage the task is in (the first incomplete one, or `done`).
    pub fn current_stage(&self) -> String {
        self.scene
            .stages()
            .into_iter()
            .find(|s| !s.success)
            .map(|s| s.name)
            .unwrap_or_else(|| "done".into())
    }

    /// Task metrics so far (e.g. the latch precision metrics), SI units or % as named. A
    /// metric the episode has not defined (a task holds it as NaN: the transparent object's
    /// release height before any release) is absent, so every value is finite and an
    /// episode's JSON reads back (serde writes NaN as `null`, which does not read as a number).
    pub fn metrics(&self) -> BTreeMap<String, f64> {
        let mut m = self.scene.metrics();
        m.retain(|_, v| v.is_finite());
        m.insert("nonfinite_commands".into(), self.nonfinite_cmds as f64);
        m
    }

    /// Whether the episode is over: task finished, failed, or past its horizon.
    pub fn done(&self) -> bool {
        self.scene.finished()
            || self.scene.failed().is_some()
            || self.time().as_secs_f64() >= self.horizon_s()
    }

    /// Why the task failed, if it did (e.g. `overload`).
    pub fn failure(&self) -> Option<String> {
        self.scene.failed()
    }

    /// Maximum execution horizon (s).
    pub fn horizon_s(&self) -> f64 {
        self.cfg.horizon_s.unwrap_or_else(|| self.scene.horizon_s())
    }

    /// If the current state is one of the task's aliased decision states, its ground truth.
    pub fn decision_point(&self) -> Option<DecisionPoint> {
        self.scene.decision_point(&self.scene_ctx())
    }

    /// Privileged ground truth for experts and tests (never give it to a policy).
    pub fn truth(&self) -> Truth {
        self.scene.truth(&self.world)
    }

    /// Height (world z, m) of the first surface below `(x, y)` seen from 1 m up, ignoring the
    /// gripper and everything it holds (a probe for tests and experts).
    pub fn surface_height(&self, x: f64, y: f64) -> Option<f64> {
        let ray = Ray::new(
            Vector::new(x as f32, y as f32, 1.0),
            Vector::new(0.0, 0.0, -1.0),
        );
        let filter = QueryFilter::default().exclude_rigid_body(self.gripper);
        self.world
            .query_pipeline_with_filter(filter)
            .cast_ray(&ray, 2.0, true)
            .map(|(_, t)| 1.0 - t as f64)
    }

    /// Active contacts of the gripper's colliders: `(own collider index, other collider
    /// raw index, world normal, impulse)` (for debugging scenes).
    pub fn gripper_contacts(&self) -> Vec<(usize, u32, [f64; 3], f64)> {
        let mut out = vec![];
        let body = &self.world.bodies[self.gripper];
        for (k, &ch) in body.colliders().iter().enumerate() {
            for pair in self.world.contact_pairs_with(ch) {
                if !pair.has_any_active_contact() {
                    continue;
                }
                let other = if pair.collider1 == ch {
                    pair.collider2
                } else {
                    pair.collider1
                };
                for m in pair.manifolds() {
                    let n = v_from_g(m.data.normal);
                    let imp: f64 = m.points.iter().map(|p| p.data.impulse as f64).sum();
                    out.push((k, other.into_raw_parts().0, [n.x, n.y, n.z], imp));
                }
            }
        }
        out
    }

    /// World AABBs `(raw index, min, max)` of every collider (for debugging scenes).
    pub fn collider_aabbs(&self) -> Vec<(u32, [f64; 3], [f64; 3])> {
        self.world
            .colliders
            .iter()
            .map(|(h, c)| {
                let a = c.compute_aabb();
                let (mn, mx) = (v_from_g(a.mins), v_from_g(a.maxs));
                (h.into_raw_parts().0, [mn.x, mn.y, mn.z], [mx.x, mx.y, mx.z])
            })
            .collect()
    }

    /// Number of physics steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
}

/// World ← finger-centre pose in the TCP frame for finger side `s` (±1).
fn finger_pose(s: f64, gap: f64, tool_length: f64) -> Isometry3<f64> {
    Isometry3::translation(
        s * (gap / 2.0 + FINGER_HALF[0]),
        0.0,
        -tool_length - FINGER_HALF[2],
    )
}

/// Camera pose (OpenCV axes: z forward, y down) at `eye` looking at `target`, `up` = image up.
pub fn look_at(eye: &Point3<f64>, target: &Point3<f64>, up: &Vector3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let mut y = -up + z * up.dot(&z);
    if y.norm() < 1e-9 {
        y = z.cross(&Vector3::x());
    }
    let y = y.normalize();
    let x = y.cross(&z);
    let m = ::nalgebra::Matrix3::from_columns(&[x, y, z]);
    let r = ::nalgebra::UnitQuaternion::from_matrix(&m);
    Isometry3::from_parts(eye.coords.into(), r)
}
