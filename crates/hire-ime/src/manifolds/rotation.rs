//! The rotation manifold: turning a handle about an object-relative pivot (quarter-turn latch).

use super::{check_entry_pose, unit_axis_through, validate_constraints};
use crate::fit::CircleFit;
use crate::geometry::frame_from_zx;
use crate::{Error, Result};
use hire_core::{ContactEntry, InteractionManifold, ManifoldConstraints, Pose};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// The turning direction, seen from the side the plate normal points to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Turn {
    /// Counter-clockwise: ρ is the right-handed angle about the plate normal.
    #[default]
    Ccw,
    /// Clockwise: ρ is the right-handed angle about the negated plate normal.
    Cw,
}

/// What the tool orientation does as ρ advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ToolOrientation {
    /// Keep the entry orientation (a fingertip pushing a handle).
    #[default]
    Fixed,
    /// Turn with the handle about the axis by the angle ρ (a gripper holding a knob).
    Follow,
}

/// Parameters of the `rotation` manifold (`[policy.manifold] type = "rotation"`).
///
/// Give the pivot either in the world frame (`pivot`) or relative to the entry TCP, in the
/// entry TCP frame (`pivot_offset`), exactly one of them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotationParams {
    /// Outward normal of the plate the handle turns on (world); also the rotation axis.
    pub plate_normal: [f64; 3],
    /// Turning direction about `plate_normal`.
    pub turn: Turn,
    /// Pivot position in the world frame (m).
    pub pivot: Option<[f64; 3]>,
    /// Pivot position in the entry TCP frame (m).
    pub pivot_offset: Option<[f64; 3]>,
    /// Tool orientation along the turn.
    pub orientation: ToolOrientation,
    /// Smallest allowed nominal radius (m): the entry TCP must be this far from the axis.
    pub min_radius: f64,
    /// Lower bound of ρ (rad).
    pub rho_min: f64,
    /// Upper bound of ρ (rad); a quarter turn plus margin by default.
    pub rho_max: f64,
    /// Largest rate of ρ (rad/s).
    pub max_rho_rate: f64,
    /// Largest radial correction |δ⊥| (m); must be below the nominal radius.
    pub max_delta_perp: f64,
    /// Whether ρ may only increase.
    pub monotone: bool,
}

impl Default for RotationParams {
    fn default() -> Self {
        RotationParams {
            plate_normal: [0.0, 0.0, 1.0],
            turn: Turn::Ccw,
            pivot: None,
            pivot_offset: None,
            orientation: ToolOrientation::Fixed,
            min_radius: 0.005,
            rho_min: 0.0,
            rho_max: 1.65,
            max_rho_rate: 0.6,
            max_delta_perp: 0.003,
            monotone: true,
        }
    }
}

/// A circular path about a pivot on a plate.
///
/// With plate normal k, turn sign σ (+1 ccw, −1 cw), entry radial direction u and nominal
/// radius r₀ (distance of the entry TCP from the axis), at angle θ = σρ the radial direction is
/// `e_r = cos θ u + sin θ (k × u)`. Chart: ρ = σ·(angle of the TCP about k from u), unwrapped
/// into `(ρ_c − π, ρ_c + π]` around the middle ρ_c of the allowed range; δ⊥ = distance from
/// the axis − r₀ (m). Embedding: `c + h k + (r₀ + δ⊥) e_r` with the entry height h along k.
/// Task frame at ρ: origin on the nominal circle, x = σ (k × e_r) (direction of increasing ρ),
/// z = −k (a positive `W_z` presses into the plate), y = z × x = σ e_r (radial).
#[derive(Debug, Clone, PartialEq)]
pub struct Rotation {
    centre: Vector3<f64>,
    k: Vector3<f64>,
    sigma: f64,
    u: Vector3<f64>,
    radius: f64,
    height: f64,
    tool_rot: UnitQuaternion<f64>,
    follow: bool,
    rho_mid: f64,
    constraints: ManifoldConstraints,
}

impl Rotation {
    /// A rotation about the axis through `pivot` (m, world) along `plate_normal` (world),
    /// starting at `entry_pose` (ρ = 0, δ⊥ = 0 there).
    pub fn new(
        pivot: Vector3<f64>,
        plate_normal: Vector3<f64>,
        turn: Turn,
        entry_pose: &Pose,
        params: &RotationParams,
    ) -> Result<Self> {
        check_entry_pose("rotation", entry_pose)?;
        let constraints = ManifoldConstraints {
            rho_min: params.rho_min,
            rho_max: params.rho_max,
            monotone: params.monotone,
            max_rho_rate: params.max_rho_rate,
            max_delta_perp: params.max_delta_perp,
            friction: None,
        };
        validate_constraints("rotation", &constraints)?;
        if params.rho_max - params.rho_min >= TAU - 1e-6 {
            return Err(Error::invalid(
                "rotation.rho_min/rho_max",
                "the range of ρ must be shorter than one full turn (2π rad)",
            ));
        }
        let k = unit_axis_through(
            &plate_normal,
            &pivot,
            "rotation.plate_normal",
            "rotation.pivot",
        )?;
        let d = entry_pose.translation.vector - pivot;
        let height = d.dot(&k);
        let w = d - k * height;
        let radius = w.norm();
        if radius.is_nan() || radius < params.min_radius.max(1e-6) {
            return Err(Error::invalid(
                "rotation.pivot",
                format!(
                    "the entry TCP is {:.2} mm from the rotation axis, below min_radius = {:.2} mm: \
                     check pivot / pivot_offset and plate_normal",
                    radius * 1e3,
                    params.min_radius * 1e3
                ),
            ));
        }
        if params.max_delta_perp >= radius {
            return Err(Error::invalid(
                "rotation.max_delta_perp",
                format!(
                    "must be below the nominal radius ({:.2} mm) so the path never crosses the axis",
                    radius * 1e3
                ),
            ));
        }
        Ok(Rotation {
            centre: pivot,
            k,
            sigma: match turn {
                Turn::Ccw => 1.0,
                Turn::Cw => -1.0,
            },
            u: w / radius,
            radius,
            height,
            tool_rot: entry_pose.rotation,
            follow: params.orientation == ToolOrientation::Follow,
            rho_mid: 0.5 * (params.rho_min + params.rho_max),
            constraints,
        })
    }

    /// From a contact entry: pivot from `pivot` (world) or `pivot_offset` (entry TCP frame).
    pub fn from_entry(entry: &ContactEntry, params: &RotationParams) -> Result<Self> {
        check_entry_pose("rotation", &entry.tcp_pose)?;
        let pivot = match (params.pivot, params.pivot_offset) {
            (Some(p), None) => Vector3::from(p),
            (None, Some(o)) => (entry.tcp_pose * nalgebra::Point3::from(Vector3::from(o))).coords,
            _ => {
                return Err(Error::invalid(
                    "rotation.pivot",
                    "give exactly one of `pivot` (world, m) or `pivot_offset` (entry TCP frame, m)",
                ))
            }
        };
        Self::new(
            pivot,
            Vector3::from(params.plate_normal),
            params.turn,
            &entry.tcp_pose,
            params,
        )
    }

    /// From a fitted circle: pivot and axis from the fit, the turn from the sign of its sweep.
    pub fn from_fit(fit: &CircleFit, entry_pose: &Pose, params: &RotationParams) -> Result<Self> {
        let turn = if fit.sweep >= 0.0 {
            Turn::Ccw
        } else {
            Turn::Cw
        };
        Self::new(fit.pivot, fit.axis, turn, entry_pose, params)
    }

    /// The pivot (a point on the rotation axis, m, world).
    pub fn pivot(&self) -> Vector3<f64> {
        self.centre
    }

    /// The plate normal = rotation axis (unit, world).
    pub fn axis(&self) -> Vector3<f64> {
        self.k
    }

    /// The nominal radius r₀ (m).
    pub fn radius(&self) -> f64 {
        self.radius
    }

    fn radial(&self, rho: f64) -> Vector3<f64> {
        let th = self.sigma * rho;
        self.u * th.cos() + self.k.cross(&self.u) * th.sin()
    }

    fn tool_rotation(&self, rho: f64) -> UnitQuaternion<f64> {
        if self.follow {
            UnitQuaternion::from_scaled_axis(self.k * (self.sigma * rho)) * self.tool_rot
        } else {
            self.tool_rot
        }
    }
}

impl InteractionManifold for Rotation {
    fn name(&self) -> &str {
        "rotation"
    }
    fn transverse_dim(&self) -> usize {
        1
    }
    fn chart(&self, pose: &Pose) -> (f64, DVector<f64>) {
        let d = pose.translation.vector - self.centre;
        let w = d - self.k * d.dot(&self.k);
        let v = self.k.cross(&self.u);
        let raw = self.sigma * w.dot(&v).atan2(w.dot(&self.u));
        // Unwrap into (rho_mid - π, rho_mid + π].
        let rho = raw - TAU * ((raw - self.rho_mid - PI) / TAU).ceil();
        (rho, DVector::from_element(1, w.norm() - self.radius))
    }
    fn embed(&self, rho: f64, delta_perp: &DVector<f64>) -> Pose {
        let dr = delta_perp.get(0).copied().unwrap_or(0.0);
        let p = self.centre + self.k * self.height + self.radial(rho) * (self.radius + dr);
        Isometry3::from_parts(Translation3::from(p), self.tool_rotation(rho))
    }
    fn task_frame(&self, rho: f64) -> Isometry3<f64> {
        let er = self.radial(rho);
        let x = self.k.cross(&er) * self.sigma;
        let z = -self.k;
        let p = self.centre + self.k * self.height + er * self.radius;
        Isometry3::from_parts(Translation3::from(p), frame_from_zx(&z, &x))
    }
    fn constraints(&self) -> ManifoldConstraints {
        self.constraints.clone()
    }
}

hire_core::register_manifold!(
    "rotation",
    "pivot + axis: rho = monotone angle (rad), delta_perp = radial offset (R^1, m)",
    |part, entry| super::build_part(part, entry, Rotation::from_entry)
);
