//! Conversions between hire's Rust types and Python / NumPy values.
//!
//! Poses cross as 7 numbers `[x, y, z, qx, qy, qz, qw]`: the translation (m) and a unit
//! quaternion, scalar last (as `scipy.spatial.transform.Rotation.from_quat`). Six-vectors are
//! `[x, y, z, rx, ry, rz]` (hire_core::frames): a wrench `[fx, fy, fz, mx, my, mz]` (N, N·m), a
//! twist `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s).

use crate::err;
use hire_core::Pose;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector6};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::BTreeMap;

/// `[x, y, z, qx, qy, qz, qw]` of a pose.
pub fn pose_to_array(p: &Pose) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.quaternion().coords; // [i, j, k, w]
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

/// A pose from `[x, y, z, qx, qy, qz, qw]` (the quaternion is normalized). `None` when the
/// length is not 7; a non-finite or zero quaternion gives a non-finite pose.
pub fn pose_from_slice(v: &[f64]) -> Option<Pose> {
    if v.len() != 7 {
        return None;
    }
    let q = Quaternion::new(v[6], v[3], v[4], v[5]);
    let n = q.norm();
    let rot = if n.is_finite() && n > 1e-12 {
        UnitQuaternion::from_quaternion(q)
    } else {
        UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, f64::NAN, f64::NAN, f64::NAN))
    };
    Some(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        rot,
    ))
}

/// A pose argument: 7 finite numbers with a non-zero quaternion, or an error naming `what`.
pub fn pose_arg(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Pose> {
    let v = floats(obj, what)?;
    let p = pose_from_slice(&v).ok_or_else(|| {
        err(format!(
            "{what}: expected 7 numbers [x, y, z, qx, qy, qz, qw] (m, unit quaternion, scalar \
             last), got {}",
            v.len()
        ))
    })?;
    let finite = p.translation.vector.iter().all(|x| x.is_finite())
        && p.rotation.coords.iter().all(|x| x.is_finite());
    if !finite {
        return Err(err(format!(
            "{what}: the pose must be finite with a non-zero quaternion, got {v:?}"
        )));
    }
    Ok(p)
}

/// Numbers from a NumPy array, a sequence or a scalar (any numeric dtype), flattened.
pub fn floats(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    if let Ok(x) = obj.extract::<f64>() {
        return Ok(vec![x]);
    }
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj, "float64"))
        .and_then(|a| a.call_method0("ravel"))
        .map_err(|e| {
            err(format!(
                "{what}: expected numbers, got an object NumPy cannot convert ({e})"
            ))
        })?;
    let a = arr
        .cast_into::<PyArray1<f64>>()
        .map_err(|e| err(format!("{what}: expected numbers ({e})")))?;
    let ro = a.readonly();
    Ok(ro
        .as_slice()
        .map(|s| s.to_vec())
        .unwrap_or_else(|_| ro.to_vec().unwrap_or_default()))
}

/// Exactly `N` numbers, or an error naming `what` and the expected length and units.
pub fn fixed<const N: usize>(
    obj: &Bound<'_, PyAny>,
    what: &str,
    units: &str,
) -> PyResult<[f64; N]> {
    let v = floats(obj, what)?;
    v.as_slice().try_into().map_err(|_| {
        err(format!(
            "{what}: expected {N} numbers ({units}), got {}",
            v.len()
        ))
    })
}

/// A 6-vector argument.
pub fn vec6(obj: &Bound<'_, PyAny>, what: &str, units: &str) -> PyResult<Vector6<f64>> {
    Ok(Vector6::from(fixed::<6>(obj, what, units)?))
}

/// A selection of 6 axes (`True` / non-zero = wrench-regulated).
pub fn selection(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<[bool; 6]> {
    let v = fixed::<6>(
        obj,
        what,
        "one flag per axis [x, y, z, rx, ry, rz], 1 = force",
    )?;
    Ok(v.map(|x| x != 0.0))
}

/// A 1-D float64 NumPy array.
pub fn arr1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// A 2-D float64 NumPy array from rows of `N` values.
pub fn arr2<'py, const N: usize>(
    py: Python<'py>,
    rows: &[[f64; N]],
) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([rows.len(), N])?
        .into_any())
}

/// A float32 image array `[H, W, C]` (or a stack `[M, H, W, C]` with `lead = Some(M)`).
pub fn image_array<'py>(
    py: Python<'py>,
    data: Vec<f32>,
    lead: Option<usize>,
    h: usize,
    w: usize,
    c: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let a = PyArray1::from_vec(py, data);
    Ok(match lead {
        Some(m) => a.reshape([m, h, w, c])?.into_any(),
        None => a.reshape([h, w, c])?.into_any(),
    })
}

/// A `{name: value}` dict of metrics.
pub fn metrics_dict<'py>(
    py: Python<'py>,
    m: &BTreeMap<String, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in m {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// The metrics defined so far (hire-sim reports a metric that has no data yet, e.g. the
/// latch's rotation RMSE before the handle moved, as NaN; those are left out).
pub fn defined_metrics_dict<'py>(
    py: Python<'py>,
    m: &BTreeMap<String, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in m.iter().filter(|(_, v)| !v.is_nan()) {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// Stage outcomes as `{name: {"success": bool, "t": seconds or None}}` (task order kept).
pub fn stages_dict<'py>(
    py: Python<'py>,
    stages: &[hire_core::dataset::StageOutcome],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for s in stages {
        let e = PyDict::new(py);
        e.set_item("success", s.success)?;
        e.set_item("t", s.t.map(|t| t.as_secs_f64()))?;
        d.set_item(&s.name, e)?;
    }
    Ok(d)
}

/// An aliased decision point as a dict (`None` when there is none).
pub fn decision_dict<'py>(
    py: Python<'py>,
    dp: Option<&hire_core::dataset::DecisionPoint>,
) -> PyResult<Bound<'py, PyAny>> {
    let Some(dp) = dp else {
        return Ok(py.None().into_bound(py));
    };
    let d = PyDict::new(py);
    d.set_item("name", &dp.name)?;
    d.set_item("label", dp.label)?;
    d.set_item("label_name", dp.classes.get(dp.label))?;
    d.set_item("classes", PyList::new(py, &dp.classes)?)?;
    d.set_item("prototypes", arr2(py, &dp.prototypes)?)?;
    d.set_item("scale", arr1(py, &dp.scale))?;
    Ok(d.into_any())
}

/// A table of numbers (`{key: float or [lo, hi]}`) as TOML values, for the typed Rust configs
/// (which reject unknown keys and name them).
pub fn toml_table(d: Option<&Bound<'_, PyDict>>, what: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    let Some(d) = d else {
        return Ok(t);
    };
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| err(format!("{what}: keys must be strings, got {k}")))?;
        t.insert(key.clone(), toml_value(&v, &format!("{what} `{key}`"))?);
    }
    Ok(t)
}

fn toml_value(v: &Bound<'_, PyAny>, what: &str) -> PyResult<toml::Value> {
    if let Ok(b) = v.extract::<bool>() {
        return Ok(toml::Value::Boolean(b));
    }
    if let Ok(i) = v.extract::<i64>() {
        if v.is_instance_of::<pyo3::types::PyInt>() {
            return Ok(toml::Value::Integer(i));
        }
    }
    if let Ok(x) = v.extract::<f64>() {
        return Ok(toml::Value::Float(x));
    }
    if let Ok(s) = v.extract::<String>() {
        return Ok(toml::Value::String(s));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(toml_table(Some(d), what)?));
    }
    if let Ok(items) = v.try_iter() {
        let mut out = vec![];
        for it in items {
            out.push(toml_value(&it?, what)?);
        }
        return Ok(toml::Value::Array(out));
    }
    Err(err(format!(
        "{what}: expected a number, a string, a bool, a list or a dict, got {}",
        v.get_type().name()?
    )))
}
