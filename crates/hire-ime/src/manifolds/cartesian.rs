//! The `cartesian` manifold: the "no manifold" ablation, plain TCP deltas from the entry pose.

use super::{check_entry_pose, validate_constraints, LinearChart};
use crate::Result;
use hire_core::{ContactEntry, InteractionManifold, ManifoldConstraints, Pose};
use nalgebra::{DVector, Isometry3, Vector3};
use serde::{Deserialize, Serialize};

/// Parameters of the `cartesian` manifold (`[policy.manifold] type = "cartesian"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartesianParams {
    /// Lower bound of the displacement along the entry tool z axis (m).
    pub rho_min: f64,
    /// Upper bound of the displacement along the entry tool z axis (m).
    pub rho_max: f64,
    /// Largest rate of ρ (m/s).
    pub max_rho_rate: f64,
    /// Per-component bound on the x/y displacement (m): a box, not a disc.
    pub max_delta_perp: f64,
}

impl Default for CartesianParams {
    fn default() -> Self {
        CartesianParams {
            rho_min: -0.05,
            rho_max: 0.05,
            max_rho_rate: 0.05,
            max_delta_perp: 0.05,
        }
    }
}

/// Plain Cartesian deltas of the TCP position in the entry TCP frame: the no-manifold ablation.
///
/// Chart: `(δx, δy, ρ) = R₀ᵀ (p − p₀)`, i.e. ρ is the displacement along the entry tool z
/// (approach) axis and δ⊥ ∈ R² the displacement along the entry tool x and y axes, all in m.
/// The orientation is held at the entry orientation. Task frame: the entry TCP frame moved
/// by ρ along its z axis. No geometry is assumed, no fitting, no friction cone; commands are
/// made feasible by per-axis box clamping ([`crate::projection::BoxProjector`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Cartesian {
    chart: LinearChart,
    constraints: ManifoldConstraints,
}

impl Cartesian {
    /// Deltas from `entry_pose` (world ← tcp).
    pub fn new(entry_pose: &Pose, params: &CartesianParams) -> Result<Self> {
        check_entry_pose("cartesian", entry_pose)?;
        let constraints = ManifoldConstraints {
            rho_min: params.rho_min,
            rho_max: params.rho_max,
            monotone: false,
            max_rho_rate: params.max_rho_rate,
            max_delta_perp: params.max_delta_perp,
            friction: None,
        };
        validate_constraints("cartesian", &constraints)?;
        let r = entry_pose.rotation;
        Ok(Cartesian {
            chart: LinearChart {
                origin: entry_pose.translation.vector,
                rho_axis: r * Vector3::z(),
                lateral: [r * Vector3::x(), r * Vector3::y()],
                task_rot: r,
                tool_rot: r,
            },
            constraints,
        })
    }

    /// From a contact entry (uses only the entry pose).
    pub fn from_entry(entry: &ContactEntry, params: &CartesianParams) -> Result<Self> {
        Self::new(&entry.tcp_pose, params)
    }
}

// Every constraint of this chart is a box: per-axis clamps are its exact projection.
super::linear_chart_manifold!(Cartesian, "cartesian", hire_core::ProjectionKind::Box);

hire_core::register_manifold!(
    "cartesian",
    "no-manifold ablation: rho = entry tool-z delta, delta_perp = tool-x/y deltas (R^2, m), box clamp",
    |part, entry| super::build_part(part, entry, Cartesian::from_entry)
);
