//! A user interaction manifold, `press`: ρ is the depth pressed along the entry's tool z axis
//! (m), δ⊥ the offset in the entry's tool x–y plane (m); the tool keeps its entry orientation
//! and the task frame is the entry TCP frame. (A frictionless cousin of hire-ime's `insertion`
//! with the tool axis.) Its constraints are coupled (a ball on δ⊥), so it asks for the QP
//! projection, the trait's default.
//!
//! All it takes: this file and an overlay that names it for a task
//! (`user-configs/ablations/press-manifold.toml`).

use hire_core::config::PartConfig;
use hire_core::{ContactEntry, InteractionManifold, ManifoldConstraints, Pose};
use nalgebra::{DVector, Isometry3, Vector3};

/// `[policy.manifold.<task>]` of `press`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// Deepest press (m).
    #[serde(default = "default_depth")]
    max_depth: f64,
    /// Largest rate of ρ (m/s).
    #[serde(default = "default_rate")]
    max_rate: f64,
    /// Largest lateral offset ‖δ⊥‖ (m).
    #[serde(default = "default_offset")]
    max_offset: f64,
}

fn default_depth() -> f64 {
    0.04
}
fn default_rate() -> f64 {
    0.03
}
fn default_offset() -> f64 {
    0.004
}

struct Press {
    entry: Pose,
    constraints: ManifoldConstraints,
}

impl InteractionManifold for Press {
    fn name(&self) -> &str {
        "press"
    }
    fn transverse_dim(&self) -> usize {
        2
    }
    fn chart(&self, pose: &Pose) -> (f64, DVector<f64>) {
        // The position in the entry frame: z is depth, x–y the offset.
        let local = self
            .entry
            .inverse_transform_point(&pose.translation.vector.into());
        (local.z, DVector::from_vec(vec![local.x, local.y]))
    }
    fn embed(&self, rho: f64, delta_perp: &DVector<f64>) -> Pose {
        let dx = delta_perp.get(0).copied().unwrap_or(0.0);
        let dy = delta_perp.get(1).copied().unwrap_or(0.0);
        let p = self
            .entry
            .transform_point(&Vector3::new(dx, dy, rho).into());
        Isometry3::from_parts(p.coords.into(), self.entry.rotation)
    }
    fn task_frame(&self, _rho: f64) -> Isometry3<f64> {
        self.entry
    }
    fn constraints(&self) -> ManifoldConstraints {
        self.constraints.clone()
    }
}

fn build(
    part: &PartConfig,
    entry: &ContactEntry,
) -> hire_core::Result<Box<dyn InteractionManifold>> {
    let p: Params = part.params()?;
    for (key, v) in [
        ("max_depth", p.max_depth),
        ("max_rate", p.max_rate),
        ("max_offset", p.max_offset),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(part.error(format!("`{key} = {v}`: expected a positive length or rate")));
        }
    }
    Ok(Box::new(Press {
        entry: entry.tcp_pose,
        constraints: ManifoldConstraints {
            rho_min: -p.max_depth,
            rho_max: p.max_depth,
            monotone: false,
            max_rho_rate: p.max_rate,
            max_delta_perp: p.max_offset,
            friction: None,
        },
    }))
}

hire_core::register_manifold!(
    "press",
    "user example: ρ = depth along the entry tool z (m), δ⊥ = entry tool x–y offset (m)",
    build
);
