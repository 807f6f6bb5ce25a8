//! IME targets from demonstrations: the expert's hybrid command mapped through the manifold
//! chart, `(ρ*, δ⊥*)`, its reference wrench re-expressed in the manifold's task frame, `W*`,
//! and its selection mapped onto task axes, `S*`.

use super::config::{ImeNetConfig, RhoReference};
use hire_core::{HybridCommand, ImeCommand, InteractionManifold, Pose};
use nalgebra::{DVector, Matrix3, Vector6};

/// One target, in physical units, in the manifold's chart and task frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ImeTarget {
    /// ρ* − ρ_ref (m or rad; `ρ_ref` per [`rho_origin`]).
    pub rho_rel: f64,
    /// δ⊥* (m).
    pub delta_perp: DVector<f64>,
    /// W* in the task frame at ρ* (N, N·m).
    pub w_ref: Vector6<f64>,
    /// S* in the task frame.
    pub s: [bool; 6],
}

/// The chart value `ρ_ref` that the ρ target and command are relative to at a tick with
/// measured TCP pose `tcp_pose` (world frame): `rho_entry` (the contact entry's chart value)
/// or the chart value of `tcp_pose`, per [`ImeNetConfig::rho_reference`].
pub fn rho_origin(
    cfg: &ImeNetConfig,
    manifold: &dyn InteractionManifold,
    rho_entry: f64,
    tcp_pose: &Pose,
) -> f64 {
    match cfg.rho_reference {
        RhoReference::Entry => rho_entry,
        RhoReference::Current => manifold.chart(tcp_pose).0,
    }
}

/// Map an expert command through `manifold`, ρ relative to `rho_entry` (the chart value of
/// the contact-entry pose, or the tick's [`rho_origin`]).
///
/// The wrench is rotated from the expert's force frame into the task frame at ρ* (both are
/// taken about the TCP, so no moment shift). A task axis is selected when the expert's selected
/// axes, rotated into the task frame, cover it by more than one half
/// (`Σ_i |R_ji| s_i > 0.5`) — exact for axis-aligned frames, the usual case.
pub fn extract_target(
    expert: &HybridCommand,
    manifold: &dyn InteractionManifold,
    rho_entry: f64,
) -> ImeTarget {
    let (rho, delta_perp) = manifold.chart(&expert.pose_target);
    let task = manifold.task_frame(rho);
    let r: Matrix3<f64> = (task.rotation.inverse() * expert.frame.rotation)
        .to_rotation_matrix()
        .into_inner();
    let mut w = Vector6::zeros();
    let f = expert.wrench_target.fixed_rows::<3>(0).into_owned();
    let m = expert.wrench_target.fixed_rows::<3>(3).into_owned();
    w.fixed_rows_mut::<3>(0).copy_from(&(r * f));
    w.fixed_rows_mut::<3>(3).copy_from(&(r * m));
    let mut s = [false; 6];
    for block in 0..2 {
        for j in 0..3 {
            let cover: f64 = (0..3)
                .map(|i| {
                    if expert.force_axes[3 * block + i] {
                        r[(j, i)].abs()
                    } else {
                        0.0
                    }
                })
                .sum();
            s[3 * block + j] = cover > 0.5;
        }
    }
    for i in 0..6 {
        if !s[i] {
            w[i] = 0.0;
        }
    }
    ImeTarget {
        rho_rel: rho - rho_entry,
        delta_perp,
        w_ref: w,
        s,
    }
}

impl ImeTarget {
    /// The command this target stands for.
    pub fn to_command(&self, rho_entry: f64) -> ImeCommand {
        ImeCommand {
            rho: rho_entry + self.rho_rel,
            delta_perp: self.delta_perp.clone(),
            w_ref: self.w_ref,
            s: self.s,
        }
    }
}
