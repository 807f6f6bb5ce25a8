//! The surface manifold: light-touch probing and unloading on a locally flat surface.

use super::{
    check_entry_pose, mean_contact_force, unit_axis_through, validate_constraints, LinearChart,
};
use crate::fit::PlaneFit;
use crate::Result;
use hire_core::{ContactEntry, FrictionCone, InteractionManifold, ManifoldConstraints, Pose};
use nalgebra::{DVector, Isometry3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Where the surface normal comes from when a surface is built from a contact entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum NormalSource {
    /// The direction of the mean sensed contact force of the onset trace (the reaction of a
    /// surface points out of it), falling back to `normal` when the trace is too weak.
    #[default]
    Wrench,
    /// The configured `normal`.
    Config,
}

/// Parameters of the `surface` manifold (`[policy.manifold] type = "surface"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurfaceParams {
    /// Where the outward normal comes from.
    pub normal_source: NormalSource,
    /// Outward surface normal in the world frame (normalized; default up, a table).
    pub normal: [f64; 3],
    /// Smallest sensed force (N) for a trace sample to count toward the wrench normal.
    pub min_normal_force: f64,
    /// Lower bound of ρ (m); negative values allow pressing below the first contact.
    pub rho_min: f64,
    /// Upper bound of ρ, the largest unloading distance (m).
    pub rho_max: f64,
    /// Largest rate of ρ (m/s).
    pub max_rho_rate: f64,
    /// Largest tangential correction ‖δ⊥‖ (m).
    pub max_delta_perp: f64,
    /// Coulomb friction coefficient of the friction cone on the commanded wrench.
    pub mu: f64,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        SurfaceParams {
            normal_source: NormalSource::Wrench,
            normal: [0.0, 0.0, 1.0],
            min_normal_force: 0.5,
            rho_min: -0.005,
            rho_max: 0.03,
            max_rho_rate: 0.05,
            max_delta_perp: 0.005,
            mu: 0.5,
        }
    }
}

impl SurfaceParams {
    fn constraints(&self) -> ManifoldConstraints {
        ManifoldConstraints {
            rho_min: self.rho_min,
            rho_max: self.rho_max,
            monotone: false,
            max_rho_rate: self.max_rho_rate,
            max_delta_perp: self.max_delta_perp,
            friction: Some(FrictionCone {
                mu: self.mu,
                normal_axis: 2,
                tangential_axes: [0, 1],
            }),
        }
    }
}

/// A locally flat surface touched at a contact point.
///
/// Chart: ρ = (p − p₀)·n (unloading distance along the outward normal n), δ⊥ = the offset in
/// the contact plane along the task x and y axes. Task frame at ρ: origin p₀ + ρ n, z = −n (a
/// positive `W_z` presses into the surface), x the tool x axis projected into the plane,
/// y = z × x. Embedded poses keep the entry tool orientation.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    chart: LinearChart,
    constraints: ManifoldConstraints,
}

impl Surface {
    /// A surface through `contact_point` (m, world) with outward normal `normal` (world);
    /// `tool_rotation` is the tool orientation the pose targets keep (world ← tcp).
    pub fn new(
        contact_point: Vector3<f64>,
        normal: Vector3<f64>,
        tool_rotation: UnitQuaternion<f64>,
        params: &SurfaceParams,
    ) -> Result<Self> {
        let constraints = params.constraints();
        validate_constraints("surface", &constraints)?;
        let n = unit_axis_through(
            &normal,
            &contact_point,
            "surface.normal",
            "surface contact point",
        )?;
        Ok(Surface {
            chart: LinearChart::tool_aligned(contact_point, n, -n, tool_rotation),
            constraints,
        })
    }

    /// From a contact entry: contact point = entry TCP position, normal per
    /// [`SurfaceParams::normal_source`].
    pub fn from_entry(entry: &ContactEntry, params: &SurfaceParams) -> Result<Self> {
        check_entry_pose("surface", &entry.tcp_pose)?;
        let configured = Vector3::from(params.normal);
        let normal = match params.normal_source {
            NormalSource::Config => configured,
            NormalSource::Wrench => {
                mean_contact_force(entry, params.min_normal_force).unwrap_or(configured)
            }
        };
        Self::new(
            entry.tcp_pose.translation.vector,
            normal,
            entry.tcp_pose.rotation,
            params,
        )
    }

    /// From a fitted plane: the contact point is the entry position projected onto the plane
    /// (so ρ is the height above the fitted plane), the normal is the fitted one.
    pub fn from_plane(plane: &PlaneFit, entry_pose: &Pose, params: &SurfaceParams) -> Result<Self> {
        check_entry_pose("surface", entry_pose)?;
        let p = entry_pose.translation.vector;
        let q = p - plane.normal * (p - plane.point).dot(&plane.normal);
        Self::new(q, plane.normal, entry_pose.rotation, params)
    }

    /// Outward unit normal (world).
    pub fn normal(&self) -> Vector3<f64> {
        self.chart.rho_axis
    }

    /// The contact point, where ρ = 0 and δ⊥ = 0 (m, world).
    pub fn contact_point(&self) -> Vector3<f64> {
        self.chart.origin
    }
}

super::linear_chart_manifold!(Surface, "surface");

hire_core::register_manifold!(
    "surface",
    "contact plane: rho = normal unloading (m), delta_perp = tangential (R^2, m), friction cone",
    |part, entry| super::build_part(part, entry, Surface::from_entry)
);
