//! Emulation of the motion–force controller the Flexiv arm runs in NRT_CARTESIAN_MOTION_FORCE.
//!
//! # How it works (each 1 ms physics step)
//! 1. **Reference shaping.** A reference pose chases `BackendCommand::pose_target` (plus the
//!    feed-forward `twist_target`) with first-order tracking (`reference_tau`), its speed capped
//!    by `max_vel` and its change of speed by `max_acc` — as the arm's interpolator does.
//! 2. **Impedance.** `F = K (x_ref − x) + D (v_ref − v)`, `τ = K_r log(R_ref Rᵀ) + D_r (ω_ref − ω)`
//!    in the world frame, acting on the floating end-effector body at the TCP.
//! 3. **Force loop.** In the force-control frame, every axis in `force_axes` drops its impedance
//!    term and regulates the wrench exerted on the environment toward `wrench_target`:
//!    `F_i = W_i + k_i ∫(W_i − W_meas,i) dt − d v_i`, the speed along the axis capped by `max_vel`.
//! 4. `hold` = stay at `pose_target` with no force axes.
//!
//! Sign: `wrench_target` is what the tool exerts **on the environment** (hire-core convention);
//! `W_meas` is the negated external wrench on the tool, so a steady press reads `−W` at the
//! sensor (the sensor reports the wrench the environment exerts on the tool).

use crate::config::ControllerConfig;
use hire_core::BackendCommand;
use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};

/// The arm controller's state: reference pose and twist, force-loop integrators, gripper.
#[derive(Debug, Clone)]
pub struct ArmController {
    cfg: ControllerConfig,
    x_ref: Vector3<f64>,
    v_ref: Vector3<f64>,
    q_ref: UnitQuaternion<f64>,
    w_ref: Vector3<f64>,
    integ: Vector6<f64>,
    /// Current gripper opening in [0, 1].
    pub gripper: f64,
}

/// Measured end-effector state the controller acts on (world frame, about the TCP).
#[derive(Debug, Clone, Copy)]
pub struct EeState {
    /// TCP pose, world ← tcp.
    pub pose: Isometry3<f64>,
    /// Linear velocity (m/s), world.
    pub v: Vector3<f64>,
    /// Angular velocity (rad/s), world.
    pub w: Vector3<f64>,
    /// External wrench the environment exerts on the tool, world frame, about the TCP (N, N·m).
    pub ext: Vector6<f64>,
}

impl ArmController {
    /// A controller at rest at `pose`.
    pub fn new(cfg: ControllerConfig, pose: &Isometry3<f64>) -> Self {
        ArmController {
            cfg,
            x_ref: pose.translation.vector,
            v_ref: Vector3::zeros(),
            q_ref: pose.rotation,
            w_ref: Vector3::zeros(),
            integ: Vector6::zeros(),
            gripper: 1.0,
        }
    }

    /// The reference pose currently tracked (world ← tcp).
    pub fn reference(&self) -> Isometry3<f64> {
        Isometry3::from_parts(self.x_ref.into(), self.q_ref)
    }

    /// One control step: the force and torque (world, about the TCP) to apply to the body.
    pub fn step(
        &mut self,
        cmd: &BackendCommand,
        s: &EeState,
        dt: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let c = &self.cfg;
        let (force_axes, wrench_target) = if cmd.hold {
            ([false; 6], Vector6::zeros())
        } else {
            (cmd.force_axes, cmd.wrench_target)
        };
        let twist_ff = if cmd.hold {
            Vector6::zeros()
        } else {
            cmd.twist_target
        };
        let vmax = cmd.max_vel[0].max(0.0);
        let wmax = cmd.max_vel[1].max(0.0);
        let amax = cmd.max_acc[0].max(0.0);
        let almax = cmd.max_acc[1].max(0.0);

        // 1. Reference shaping (translation).
        let e = cmd.pose_target.translation.vector - self.x_ref;
        let dist = e.norm();
        let mut v_des = e / c.reference_tau + twist_ff.fixed_rows::<3>(0).into_owned();
        let v_brake = (2.0 * amax * dist).sqrt();
        let cap = vmax.min(v_brake.max(dist / c.reference_tau.max(dt)).max(0.0));
        if v_des.norm() > cap {
            v_des *= cap / v_des.norm().max(1e-12);
        }
        let dv = v_des - self.v_ref;
        let dv_max = amax * dt;
        self.v_ref += if dv.norm() > dv_max {
            dv * (dv_max / dv.norm())
        } else {
            dv
        };
        self.x_ref += self.v_ref * dt;
        // Rotation.
        let er = (cmd.pose_target.rotation * self.q_ref.inverse()).scaled_axis();
        let ang = er.norm();
        let mut w_des = er / c.reference_tau + twist_ff.fixed_rows::<3>(3).into_owned();
        let wcap = wmax.min(
            (2.0 * almax * ang)
                .sqrt()
                .max(ang / c.reference_tau.max(dt)),
        );
        if w_des.norm() > wcap {
            w_des *= wcap / w_des.norm().max(1e-12);
        }
        let dw = w_des - self.w_ref;
        let dw_max = almax * dt;
        self.w_ref += if dw.norm() > dw_max {
            dw * (dw_max / dw.norm())
        } else {
            dw
        };
        self.q_ref = UnitQuaternion::from_scaled_axis(self.w_ref * dt) * self.q_ref;

        // 2. Impedance in world.
        let m = c.mass;
        let d_lin = 2.0 * c.damping_ratio * (c.stiffness_lin * m).sqrt();
        let d_rot = 2.0 * c.damping_ratio * (c.stiffness_rot * c.inertia).sqrt();
        let x = s.pose.translation.vector;
        let mut f = c.stiffness_lin * (self.x_ref - x) + d_lin * (self.v_ref - s.v);
        let rot_err = (self.q_ref * s.pose.rotation.inverse()).scaled_axis();
        let mut tau = c.stiffness_rot * rot_err + d_rot * (self.w_ref - s.w);

        // 3. Force loop in the force frame.
        if force_axes.iter().any(|a| *a) {
            let r = cmd.force_frame.rotation;
            let ri = r.inverse();
            let mut f_l = ri * f;
            let mut t_l = ri * tau;
            let v_l = ri * s.v;
            let w_l = ri * s.w;
            // Wrench exerted on the environment = − external wrench on the tool.
            let meas_f = ri * (-s.ext.fixed_rows::<3>(0).into_owned());
            let meas_m = ri * (-s.ext.fixed_rows::<3>(3).into_owned());
            for i in 0..3 {
                if force_axes[i] {
                    let err = wrench_target[i] - meas_f[i];
                    self.integ[i] = (self.integ[i] + c.force_ki * err * dt).clamp(-5.0, 5.0);
                    let mut fi = wrench_target[i] + self.integ[i] - c.force_damping * v_l[i];
                    // Velocity cap along a force axis: brake hard beyond max_vel.
                    if v_l[i].abs() > vmax {
                        fi -= 4.0 * c.force_damping * (v_l[i] - vmax * v_l[i].signum());
                    }
                    f_l[i] = fi;
                } else {
                    self.integ[i] = 0.0;
                }
                if force_axes[i + 3] {
                    let err = wrench_target[i + 3] - meas_m[i];
                    self.integ[i + 3] =
                        (self.integ[i + 3] + c.force_ki * err * dt).clamp(-0.5, 0.5);
                    let mut ti =
                        wrench_target[i + 3] + self.integ[i + 3] - c.moment_damping * w_l[i];
                    if w_l[i].abs() > wmax {
                        ti -= 4.0 * c.moment_damping * (w_l[i] - wmax * w_l[i].signum());
                    }
                    t_l[i] = ti;
                } else {
                    self.integ[i + 3] = 0.0;
                }
            }
            f = r * f_l;
            tau = r * t_l;
            // Keep the reference where the body is along force axes, so releasing a force
            // axis does not snap back to a stale reference.
            let xr_l = ri * (self.x_ref - x);
            let mut corr = Vector3::zeros();
            for i in 0..3 {
                if force_axes[i] {
                    corr[i] = -xr_l[i];
                }
            }
            self.x_ref += r * corr;
            let vr_l = ri * self.v_ref;
            let mut vcorr = Vector3::zeros();
            for i in 0..3 {
                if force_axes[i] {
                    vcorr[i] = v_l[i] - vr_l[i];
                }
            }
            self.v_ref += r * vcorr;
        } else {
            self.integ = Vector6::zeros();
        }

        // 4. Gripper.
        let g_target = if cmd.gripper.is_finite() {
            cmd.gripper.clamp(0.0, 1.0)
        } else {
            self.gripper
        };
        let dg = (g_target - self.gripper).clamp(-c.gripper_speed * dt, c.gripper_speed * dt);
        self.gripper += dg;
        (f, tau)
    }
}
