//! The insertion manifold: a peg or connector entering a socket along an axis.

use super::{
    check_entry_pose, mean_contact_force, unit_axis_through, validate_constraints, LinearChart,
};
use crate::fit::AxisFit;
use crate::Result;
use hire_core::{ContactEntry, InteractionManifold, ManifoldConstraints, Pose};
use nalgebra::{DVector, Isometry3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Where the insertion direction comes from when built from a contact entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AxisSource {
    /// `tool_axis` of the entry TCP frame (the plug points along it).
    #[default]
    Tool,
    /// The configured world-frame `axis`.
    Config,
    /// Opposite to the mean sensed contact force of the onset trace (face contact pushes the
    /// plug back out), falling back to the tool axis when the trace is too weak.
    Wrench,
}

/// Parameters of the `insertion` manifold (`[policy.manifold] type = "insertion"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InsertionParams {
    /// Where the insertion direction comes from.
    pub axis_source: AxisSource,
    /// Insertion direction in the world frame (used with `axis_source = "config"`).
    pub axis: [f64; 3],
    /// Insertion direction in the entry TCP frame (used with `axis_source = "tool"`).
    pub tool_axis: [f64; 3],
    /// Smallest sensed force (N) for a trace sample to count toward the wrench axis.
    pub min_contact_force: f64,
    /// Lower bound of ρ (m); negative = backed out of the entry point (extraction).
    pub rho_min: f64,
    /// Upper bound of ρ, the deepest insertion (m).
    pub rho_max: f64,
    /// Largest rate of ρ (m/s).
    pub max_rho_rate: f64,
    /// Largest lateral correction ‖δ⊥‖ (m).
    pub max_delta_perp: f64,
}

impl Default for InsertionParams {
    fn default() -> Self {
        InsertionParams {
            axis_source: AxisSource::Tool,
            axis: [0.0, 0.0, -1.0],
            tool_axis: [0.0, 0.0, 1.0],
            min_contact_force: 0.5,
            rho_min: -0.03,
            rho_max: 0.04,
            max_rho_rate: 0.03,
            max_delta_perp: 0.004,
        }
    }
}

impl InsertionParams {
    fn constraints(&self) -> ManifoldConstraints {
        ManifoldConstraints {
            rho_min: self.rho_min,
            rho_max: self.rho_max,
            monotone: false,
            max_rho_rate: self.max_rho_rate,
            max_delta_perp: self.max_delta_perp,
            friction: None,
        }
    }
}

/// An insertion axis through an entry point.
///
/// Chart: ρ = (p − p₀)·a (axial depth along the insertion direction a), δ⊥ = lateral offset
/// along the task x and y axes. Task frame at ρ: origin p₀ + ρ a, z = a (a positive `W_z`
/// pushes inward), x the tool x axis made orthogonal to a, y = z × x. Embedded poses keep the
/// entry tool orientation.
#[derive(Debug, Clone, PartialEq)]
pub struct Insertion {
    chart: LinearChart,
    constraints: ManifoldConstraints,
}

impl Insertion {
    /// An axis through `entry_point` (m, world) along `direction` (world).
    pub fn new(
        entry_point: Vector3<f64>,
        direction: Vector3<f64>,
        tool_rotation: UnitQuaternion<f64>,
        params: &InsertionParams,
    ) -> Result<Self> {
        let constraints = params.constraints();
        validate_constraints("insertion", &constraints)?;
        let a = unit_axis_through(
            &direction,
            &entry_point,
            "insertion axis",
            "insertion entry point",
        )?;
        Ok(Insertion {
            chart: LinearChart::tool_aligned(entry_point, a, a, tool_rotation),
            constraints,
        })
    }

    /// From a contact entry: entry point = entry TCP position, direction per
    /// [`InsertionParams::axis_source`].
    pub fn from_entry(entry: &ContactEntry, params: &InsertionParams) -> Result<Self> {
        check_entry_pose("insertion", &entry.tcp_pose)?;
        let tool = entry.tcp_pose.rotation * Vector3::from(params.tool_axis);
        let dir = match params.axis_source {
            AxisSource::Tool => tool,
            AxisSource::Config => Vector3::from(params.axis),
            AxisSource::Wrench => mean_contact_force(entry, params.min_contact_force)
                .map(|f| -f)
                .unwrap_or(tool),
        };
        Self::new(
            entry.tcp_pose.translation.vector,
            dir,
            entry.tcp_pose.rotation,
            params,
        )
    }

    /// From a fitted axis: the entry point is the entry position projected onto the axis.
    pub fn from_axis(axis: &AxisFit, entry_pose: &Pose, params: &InsertionParams) -> Result<Self> {
        check_entry_pose("insertion", entry_pose)?;
        let p = entry_pose.translation.vector;
        let q = axis.origin + axis.direction * (p - axis.origin).dot(&axis.direction);
        Self::new(q, axis.direction, entry_pose.rotation, params)
    }

    /// Unit insertion direction (world).
    pub fn direction(&self) -> Vector3<f64> {
        self.chart.rho_axis
    }

    /// The entry point, where ρ = 0 and δ⊥ = 0 (m, world).
    pub fn entry_point(&self) -> Vector3<f64> {
        self.chart.origin
    }
}

super::linear_chart_manifold!(Insertion, "insertion");

hire_core::register_manifold!(
    "insertion",
    "socket axis: rho = axial depth (m), delta_perp = lateral misalignment (R^2, m)",
    |part, entry| super::build_part(part, entry, Insertion::from_entry)
);
