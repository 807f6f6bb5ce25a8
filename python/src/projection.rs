//! The IME's constraint layer: hire-ime's manifolds (chart, embed, task frame, constraints)
//! built by name from a contact entry, and the projection that makes a raw command feasible
//! (`hire_ime::projector_for`: Clarabel's QP, checked against the exact block projection, or
//! the per-axis clamp of the `cartesian` chart).

use crate::convert::{arr1, floats, pose_arg, pose_to_array, selection, toml_table, vec6};
use crate::err;
use hire_core::config::PartConfig;
use hire_core::registry::ManifoldPlugin;
use hire_core::{
    ContactEntry, Frame, HybridCommand, ImeCommand, Instant, InteractionManifold, Limits, Wrench,
    WrenchSample,
};
use hire_ime::{projector_for, QpConfig};
use nalgebra::{DVector, Vector3};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// An interaction manifold of hire-ime, instantiated at a contact entry.
#[pyclass(module = "hire._hire")]
pub struct Manifold {
    inner: Box<dyn InteractionManifold>,
}

#[pymethods]
impl Manifold {
    /// `Manifold(type, entry_pose, params=None, trace=None)`: `type` a registered manifold
    /// (`surface`, `insertion`, `rotation`, `cartesian`), `entry_pose` the TCP pose at contact
    /// onset `[x, y, z, qx, qy, qz, qw]` (world ← tcp), `params` its `[policy.manifold]`
    /// parameters (as in configs/hire.toml; unknown keys are errors), `trace` the onset wrench
    /// samples `[N, 7]`: time (s) and `[fx, fy, fz, mx, my, mz]` in the TCP frame (N, N·m).
    #[new]
    #[pyo3(signature = (r#type, entry_pose, params=None, trace=None))]
    fn py_new(
        r#type: &str,
        entry_pose: &Bound<'_, PyAny>,
        params: Option<Bound<'_, PyDict>>,
        trace: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let pose = pose_arg(entry_pose, "entry_pose")?;
        let trace = match trace {
            None => vec![],
            Some(t) => {
                let v = floats(t, "trace")?;
                if v.len() % 7 != 0 {
                    return Err(err(format!(
                        "trace: expected rows of 7 numbers (t in s, then fx, fy, fz, mx, my, mz \
                         in N and N·m, TCP frame), got {} numbers",
                        v.len()
                    )));
                }
                v.chunks(7)
                    .map(|r| WrenchSample {
                        t: Instant::from_secs_f64(r[0]),
                        wrench: Wrench::new(
                            Frame::Tcp,
                            Vector3::new(r[1], r[2], r[3]),
                            Vector3::new(r[4], r[5], r[6]),
                        ),
                    })
                    .collect()
            }
        };
        let entry = ContactEntry {
            t: trace.last().map(|s| s.t).unwrap_or(Instant::ZERO),
            tcp_pose: pose,
            trace,
        };
        let part = PartConfig::inline(r#type, toml_table(params.as_ref(), "manifold parameter")?);
        let inner = ManifoldPlugin::build(&part, &entry).map_err(crate::err)?;
        Ok(Manifold { inner })
    }

    /// The registry name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name().to_string()
    }

    /// Dimension of δ⊥.
    #[getter]
    fn transverse_dim(&self) -> usize {
        self.inner.transverse_dim()
    }

    /// `chart(pose) -> (rho, delta_perp)`: progress ρ (m or rad) and transverse offset δ⊥ (m).
    fn chart<'py>(
        &self,
        py: Python<'py>,
        pose: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let p = pose_arg(pose, "pose")?;
        let (rho, d) = self.inner.chart(&p);
        PyTuple::new(
            py,
            [
                rho.into_pyobject(py)?.into_any(),
                arr1(py, d.as_slice()).into_any(),
            ],
        )
    }

    /// `embed(rho, delta_perp) -> pose` `[x, y, z, qx, qy, qz, qw]`.
    fn embed(&self, rho: f64, delta_perp: &Bound<'_, PyAny>) -> PyResult<[f64; 7]> {
        let d = self.delta(delta_perp)?;
        Ok(pose_to_array(&self.inner.embed(rho, &d)))
    }

    /// `task_frame(rho) -> pose` of the task frame (world ← task): the axes of `S` and `W_ref`.
    fn task_frame(&self, rho: f64) -> [f64; 7] {
        pose_to_array(&self.inner.task_frame(rho))
    }

    /// The constraints on commands: `rho_min`, `rho_max`, `monotone`, `max_rho_rate`,
    /// `max_delta_perp` and `friction` (`None` or `{mu, normal_axis, tangential_axes}`).
    fn constraints<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.constraints();
        let d = PyDict::new(py);
        d.set_item("rho_min", c.rho_min)?;
        d.set_item("rho_max", c.rho_max)?;
        d.set_item("monotone", c.monotone)?;
        d.set_item("max_rho_rate", c.max_rho_rate)?;
        d.set_item("max_delta_perp", c.max_delta_perp)?;
        match c.friction {
            Some(f) => {
                let fd = PyDict::new(py);
                fd.set_item("mu", f.mu)?;
                fd.set_item("normal_axis", f.normal_axis)?;
                fd.set_item("tangential_axes", f.tangential_axes.to_vec())?;
                d.set_item("friction", fd)?;
            }
            None => d.set_item("friction", py.None())?,
        }
        Ok(d)
    }

    /// `"qp"` or `"box"`: which projection this manifold's commands get.
    #[getter]
    fn projection(&self) -> &'static str {
        match self.inner.projection() {
            hire_core::ProjectionKind::Qp => "qp",
            hire_core::ProjectionKind::Box => "box",
        }
    }

    /// `chart_command(pose)`: the command at `pose` (ρ, δ⊥ from the chart, no wrench): the
    /// `prev` of an interval's first projection.
    fn chart_command<'py>(
        &self,
        py: Python<'py>,
        pose: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = pose_arg(pose, "pose")?;
        command_to_dict(py, &hire_core::chart_command(self.inner.as_ref(), &p))
    }

    fn __repr__(&self) -> String {
        format!(
            "Manifold({:?}, transverse_dim={})",
            self.inner.name(),
            self.inner.transverse_dim()
        )
    }
}

impl Manifold {
    fn delta(&self, v: &Bound<'_, PyAny>) -> PyResult<DVector<f64>> {
        let d = floats(v, "delta_perp")?;
        let n = self.inner.transverse_dim();
        if d.len() != n {
            return Err(err(format!(
                "delta_perp: the {} manifold has {n} transverse dimension(s), got {} numbers",
                self.inner.name(),
                d.len()
            )));
        }
        Ok(DVector::from_vec(d))
    }
}

/// An `ImeCommand` as `{"rho", "delta_perp", "w_ref", "s"}`.
pub(crate) fn command_to_dict<'py>(
    py: Python<'py>,
    c: &ImeCommand,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("rho", c.rho)?;
    d.set_item("delta_perp", arr1(py, c.delta_perp.as_slice()))?;
    d.set_item("w_ref", arr1(py, c.w_ref.as_slice()))?;
    d.set_item("s", c.s.to_vec())?;
    Ok(d)
}

fn command_from_dict(d: &Bound<'_, PyAny>, what: &str) -> PyResult<ImeCommand> {
    let d = d.cast::<PyDict>().map_err(|_| {
        err(format!(
            "{what}: expected a dict with rho, delta_perp, w_ref, s"
        ))
    })?;
    for k in d.keys() {
        let k: String = k.extract()?;
        if !["rho", "delta_perp", "w_ref", "s"].contains(&k.as_str()) {
            return Err(err(format!(
                "{what}: unknown key `{k}` (a command has rho, delta_perp, w_ref, s)"
            )));
        }
    }
    let get = |k: &str| {
        d.get_item(k)?.ok_or_else(|| {
            err(format!(
                "{what}: missing key `{k}` (rho, delta_perp, w_ref, s)"
            ))
        })
    };
    Ok(ImeCommand {
        rho: get("rho")?
            .extract::<f64>()
            .map_err(|_| err(format!("{what} `rho`: expected a number (m or rad)")))?,
        delta_perp: DVector::from_vec(floats(
            &get("delta_perp")?,
            &format!("{what} `delta_perp`"),
        )?),
        w_ref: vec6(
            &get("w_ref")?,
            &format!("{what} `w_ref`"),
            "N, N·m, task frame",
        )?,
        s: selection(&get("s")?, &format!("{what} `s`"))?,
    })
}

/// `Limits` from a dict of its fields (missing fields keep hire_core's defaults).
pub(crate) fn limits_from_dict(d: Option<&Bound<'_, PyDict>>) -> PyResult<Limits> {
    let mut t = toml::Table::try_from(Limits::default()).map_err(|e| err(e.to_string()))?;
    t.extend(toml_table(d, "limits")?);
    let text = toml::to_string(&t).map_err(|e| err(e.to_string()))?;
    let l: Limits = toml::from_str(&text).map_err(|e| {
        err(format!(
            "limits: {} (keys: max_wrench, max_twist, max_delta_perp, max_rho_rate, max_acc)",
            e.message()
        ))
    })?;
    l.validate().map_err(crate::err)?;
    Ok(l)
}

/// `Limits` as a dict.
pub(crate) fn limits_to_dict<'py>(py: Python<'py>, l: &Limits) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("max_wrench", arr1(py, &l.max_wrench))?;
    d.set_item("max_twist", arr1(py, &l.max_twist))?;
    d.set_item("max_delta_perp", l.max_delta_perp)?;
    d.set_item("max_rho_rate", l.max_rho_rate)?;
    d.set_item("max_acc", arr1(py, &l.max_acc))?;
    Ok(d)
}

/// A `HybridCommand` as a dict.
pub(crate) fn hybrid_to_dict<'py>(
    py: Python<'py>,
    h: &HybridCommand,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("pose_target", arr1(py, &pose_to_array(&h.pose_target)))?;
    d.set_item("wrench_target", arr1(py, h.wrench_target.as_slice()))?;
    d.set_item("force_axes", h.force_axes.to_vec())?;
    d.set_item("frame", arr1(py, &pose_to_array(&h.frame)))?;
    d.set_item("gripper", h.gripper)?;
    Ok(d)
}

/// `project(command, manifold, limits=None, prev=None, dt=0.02, measured=None)`: the feasible
/// command closest to `command` (`{"rho", "delta_perp", "w_ref", "s"}`, chart and task frame of
/// `manifold`) under the manifold's constraints and `limits` (a dict of hire_core::Limits
/// fields; missing ones default), moving on from `prev` (the previous safe command; default:
/// the interval's start, ρ = 0 clamped into the range) over `dt` seconds. `measured` is the
/// measured TCP pose `[x, y, z, qx, qy, qz, qw]` (world): on a monotone manifold ρ may fall
/// back to its chart ρ, never below. Returns the command plus `fell_back` (the solve failed
/// and `prev` projected onto this tick's bounds came back).
#[pyfunction]
#[pyo3(signature = (command, manifold, limits=None, prev=None, dt=0.02, measured=None))]
pub fn project<'py>(
    py: Python<'py>,
    command: &Bound<'py, PyAny>,
    manifold: PyRef<'py, Manifold>,
    limits: Option<Bound<'py, PyDict>>,
    prev: Option<&Bound<'py, PyAny>>,
    dt: f64,
    measured: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let raw = command_from_dict(command, "command")?;
    let measured = measured.map(|p| pose_arg(p, "measured")).transpose()?;
    let limits = limits_from_dict(limits.as_ref())?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(err(format!(
            "dt = {dt}: must be a positive number of seconds"
        )));
    }
    let m = manifold.inner.as_ref();
    let mut proj = projector_for(m, &QpConfig::default());
    if let Some(p) = prev {
        proj.begin(&command_from_dict(p, "prev")?);
    }
    let out = py.detach(|| proj.project(&raw, m, &limits, measured.as_ref(), dt));
    let d = command_to_dict(py, &out.command)?;
    d.set_item("fell_back", out.fell_back)?;
    Ok(d)
}

/// The QP's weights (`w_rho`, `w_perp`, `w_force`, `w_moment`: the Q-norm of the design) and
/// solver settings, hire-ime's defaults.
#[pyfunction]
pub fn qp_config<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let c = QpConfig::default();
    let d = PyDict::new(py);
    d.set_item("w_rho", c.w_rho)?;
    d.set_item("w_perp", c.w_perp)?;
    d.set_item("w_force", c.w_force)?;
    d.set_item("w_moment", c.w_moment)?;
    d.set_item("tol", c.tol)?;
    d.set_item("max_iter", c.max_iter)?;
    Ok(d)
}
