//! Interaction manifolds: where HIRE's executor commands live.
//!
//! | manifold | ρ | δ⊥ | task frame (x, y, z) | constraints |
//! |---|---|---|---|---|
//! | [`Surface`] | normal unloading distance from the contact point (m) | tangential offset in the contact plane, R² (m) | tangents, z into the surface | friction cone ‖(W_x, W_y)‖ ≤ μ W_z |
//! | [`Insertion`] | axial depth along the socket axis (m) | lateral offset, R² (m) | laterals, z = insertion direction | — |
//! | [`Rotation`] | angle about an object-relative pivot and axis (rad), monotone | radial offset from the nominal radius, R¹ (m) | tangent (increasing ρ), radial, z into the plate | ρ may only increase |
//! | [`Cartesian`] | displacement along the entry tool z axis (m) | displacement along the entry tool x, y axes, R² (m) | the entry TCP frame | per-component box (no manifold: ablation) |
//!
//! Every manifold is built from a [`ContactEntry`] (the TCP pose at onset and the wrench trace
//! of the onset window) plus typed parameters (`[policy.manifold]` in TOML, unknown keys are
//! errors), or from plain constructors / fitted geometry ([`crate::fit`]). Orientation: the
//! pose targets keep the entry tool orientation (the rotation manifold can make the tool turn
//! with ρ, `orientation = "follow"`). Poses are world ← tcp, lengths in m, angles in rad.
//!
//! ```
//! use hire_ime::manifolds::{Surface, SurfaceParams};
//! use hire_core::InteractionManifold;
//! use nalgebra::{DVector, UnitQuaternion, Vector3};
//! let s = Surface::new(Vector3::new(0.4, 0.0, 0.1), Vector3::z(), UnitQuaternion::identity(),
//!                      &SurfaceParams::default()).unwrap();
//! let p = s.embed(0.01, &DVector::from_vec(vec![0.002, -0.001]));
//! assert!((p.translation.vector.z - 0.11).abs() < 1e-12); // 1 cm of unloading
//! let (rho, d) = s.chart(&p);
//! assert!((rho - 0.01).abs() < 1e-12 && (d[0] - 0.002).abs() < 1e-12);
//! ```

mod cartesian;
mod insertion;
mod rotation;
mod surface;

pub use cartesian::{Cartesian, CartesianParams};
pub use insertion::{AxisSource, Insertion, InsertionParams};
pub use rotation::{Rotation, RotationParams, ToolOrientation, Turn};
pub use surface::{NormalSource, Surface, SurfaceParams};

use crate::geometry::{frame_from_zx, orthogonal_to, unit};
use crate::{Error, Result};
use hire_core::config::PartConfig;
use hire_core::{ContactEntry, InteractionManifold, ManifoldConstraints, Pose};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};

/// Check the constraint numbers every manifold shares.
pub(crate) fn validate_constraints(name: &str, c: &ManifoldConstraints) -> Result<()> {
    let bad = |what: &str, msg: &str| Err(Error::invalid(format!("{name}.{what}"), msg));
    if !(c.rho_min.is_finite() && c.rho_max.is_finite() && c.rho_min < c.rho_max) {
        return bad(
            "rho_min/rho_max",
            "need finite rho_min < rho_max (m or rad)",
        );
    }
    if !(c.max_rho_rate.is_finite() && c.max_rho_rate > 0.0) {
        return bad(
            "max_rho_rate",
            "must be a finite positive rate (m/s or rad/s)",
        );
    }
    if !(c.max_delta_perp.is_finite() && c.max_delta_perp > 0.0) {
        return bad("max_delta_perp", "must be a finite positive length (m)");
    }
    if let Some(f) = &c.friction {
        if !(f.mu.is_finite() && f.mu > 0.0) {
            return bad(
                "mu",
                "the friction coefficient must be finite and > 0 (use a small value such as 0.05 for a slippery surface)",
            );
        }
    }
    Ok(())
}

/// The mean sensed force of the onset trace in the world frame (N), over samples whose force
/// norm is at least `min_force`; `None` if no sample qualifies.
pub(crate) fn mean_contact_force(entry: &ContactEntry, min_force: f64) -> Option<Vector3<f64>> {
    let r = entry.tcp_pose.rotation;
    let mut sum = Vector3::zeros();
    let mut n = 0usize;
    for s in &entry.trace {
        let f = s.wrench.force();
        if s.wrench.is_finite() && f.norm() >= min_force {
            // Trace samples are in the TCP frame; a world-frame sample is used as is.
            sum += match s.wrench.frame {
                hire_core::Frame::World => f,
                _ => r * f,
            };
            n += 1;
        }
    }
    (n > 0)
        .then(|| sum / n as f64)
        .and_then(|m| unit(&m).map(|_| m))
}

/// The unit `axis` of a manifold through `point`, or an error naming `axis_key` (a zero or
/// non-finite axis) or `point_key` (a non-finite point).
pub(crate) fn unit_axis_through(
    axis: &Vector3<f64>,
    point: &Vector3<f64>,
    axis_key: &str,
    point_key: &str,
) -> Result<Vector3<f64>> {
    let a =
        unit(axis).ok_or_else(|| Error::invalid(axis_key, "must be a finite non-zero vector"))?;
    if !point.iter().all(|x| x.is_finite()) {
        return Err(Error::invalid(point_key, "must be finite"));
    }
    Ok(a)
}

/// Check that the entry pose is finite.
pub(crate) fn check_entry_pose(name: &str, pose: &Pose) -> Result<()> {
    let ok = pose.translation.vector.iter().all(|x| x.is_finite())
        && pose.rotation.coords.iter().all(|x| x.is_finite());
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            format!("{name} contact entry"),
            "the entry TCP pose is not finite",
        ))
    }
}

/// Builds a registered manifold from its part config: parses the parameters as `P` and
/// constructs with `from_entry`, reporting a construction error against the part (file, key).
pub(crate) fn build_part<P, M>(
    part: &PartConfig,
    entry: &ContactEntry,
    from_entry: fn(&ContactEntry, &P) -> Result<M>,
) -> hire_core::Result<Box<dyn InteractionManifold>>
where
    P: serde::de::DeserializeOwned,
    M: InteractionManifold + 'static,
{
    let p: P = part.params()?;
    Ok(Box::new(
        from_entry(entry, &p).map_err(|e| part.error(e.to_string()))?,
    ))
}

/// `InteractionManifold` for a type with fields `chart: LinearChart` and
/// `constraints: ManifoldConstraints` (δ⊥ ∈ R²).
macro_rules! linear_chart_manifold {
    ($ty:ty, $name:expr) => {
        super::linear_chart_manifold!($ty, $name, hire_core::ProjectionKind::Qp);
    };
    ($ty:ty, $name:expr, $projection:expr) => {
        impl InteractionManifold for $ty {
            fn name(&self) -> &str {
                $name
            }
            fn transverse_dim(&self) -> usize {
                2
            }
            fn chart(&self, pose: &Pose) -> (f64, DVector<f64>) {
                self.chart.chart(pose)
            }
            fn embed(&self, rho: f64, delta_perp: &DVector<f64>) -> Pose {
                self.chart.embed(rho, delta_perp)
            }
            fn task_frame(&self, rho: f64) -> Isometry3<f64> {
                self.chart.task_frame(rho)
            }
            fn constraints(&self) -> ManifoldConstraints {
                self.constraints.clone()
            }
            fn projection(&self) -> hire_core::ProjectionKind {
                $projection
            }
        }
    };
}
pub(crate) use linear_chart_manifold;

/// A flat chart: ρ along one unit axis, δ⊥ along two orthogonal unit axes, fixed orientation.
/// Shared by [`Surface`], [`Insertion`] and [`Cartesian`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LinearChart {
    /// Point where ρ = 0 and δ⊥ = 0 (m, world).
    pub origin: Vector3<f64>,
    /// Unit axis of ρ (world).
    pub rho_axis: Vector3<f64>,
    /// Unit axes of δ⊥ (world), orthogonal to `rho_axis` and to each other.
    pub lateral: [Vector3<f64>; 2],
    /// world ← task rotation.
    pub task_rot: UnitQuaternion<f64>,
    /// Tool orientation kept by every embedded pose (world ← tcp).
    pub tool_rot: UnitQuaternion<f64>,
}

impl LinearChart {
    /// The chart through `origin` with ρ along the unit `rho_axis` and the task frame's z
    /// along the unit `task_z` (±`rho_axis`): task x = the x axis of `tool_rot` made
    /// orthogonal to z, y = z × x, δ⊥ along the task x and y; embedded poses keep `tool_rot`.
    pub fn tool_aligned(
        origin: Vector3<f64>,
        rho_axis: Vector3<f64>,
        task_z: Vector3<f64>,
        tool_rot: UnitQuaternion<f64>,
    ) -> Self {
        let x = orthogonal_to(&task_z, &(tool_rot * Vector3::x()));
        LinearChart {
            origin,
            rho_axis,
            lateral: [x, task_z.cross(&x)],
            task_rot: frame_from_zx(&task_z, &x),
            tool_rot,
        }
    }

    pub fn chart(&self, pose: &Pose) -> (f64, DVector<f64>) {
        let d = pose.translation.vector - self.origin;
        (
            d.dot(&self.rho_axis),
            DVector::from_vec(vec![d.dot(&self.lateral[0]), d.dot(&self.lateral[1])]),
        )
    }

    pub fn embed(&self, rho: f64, delta_perp: &DVector<f64>) -> Pose {
        let g = |i: usize| delta_perp.get(i).copied().unwrap_or(0.0);
        let p = self.origin + self.rho_axis * rho + self.lateral[0] * g(0) + self.lateral[1] * g(1);
        Isometry3::from_parts(Translation3::from(p), self.tool_rot)
    }

    pub fn task_frame(&self, rho: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.origin + self.rho_axis * rho),
            self.task_rot,
        )
    }
}
