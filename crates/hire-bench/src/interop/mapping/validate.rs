//! Checking a [`Mapping`] against a dataset's `features` (from `meta/info.json`) before
//! anything is read: the task, the rates, each pose vector's indices, the wrench's size,
//! frame and units, and the cameras' dtype. Errors name the mapping key and the feature.

use super::{bad, Mapping, PoseKeys};
use crate::interop::{InteropError, Result};
use serde_json::Value;

/// N per unit of a force unit.
pub(super) fn force_scale(u: &str) -> Option<f64> {
    match u {
        "N" => Some(1.0),
        "kN" => Some(1e3),
        _ => None,
    }
}

/// N·m per unit of a torque unit.
pub(super) fn torque_scale(u: &str) -> Option<f64> {
    match u {
        "N*m" | "Nm" | "N·m" | "N.m" => Some(1.0),
        "N*mm" | "Nmm" | "N·mm" => Some(1e-3),
        _ => None,
    }
}

/// The length of the numeric vector feature `key` (mapping key `mk`).
fn numeric(features: &Value, mk: &str, key: &str) -> Result<usize> {
    let f = &features[key];
    if f.is_null() {
        let known: Vec<&String> = features
            .as_object()
            .map(|o| o.keys().collect())
            .unwrap_or_default();
        return Err(bad(
            mk,
            Some(key),
            format!("the dataset has no feature `{key}`; its features: {known:?}"),
        ));
    }
    let dt = f["dtype"].as_str().unwrap_or("");
    if !dt.starts_with("float") && !dt.starts_with("int") {
        return Err(bad(mk, Some(key), format!("dtype `{dt}` is not numeric")));
    }
    let shape: Vec<u64> = f["shape"]
        .as_array()
        .map(|a| a.iter().filter_map(|x| x.as_u64()).collect())
        .unwrap_or_default();
    if shape.len() != 1 {
        return Err(bad(
            mk,
            Some(key),
            format!("shape {shape:?}: expected a vector"),
        ));
    }
    Ok(shape[0] as usize)
}

/// The `[state]` or `[action]` table (`name`): indices inside the feature, quaternion order.
fn check_pose_keys(features: &Value, name: &str, p: &PoseKeys) -> Result<()> {
    let len = numeric(features, &format!("{name}.key"), &p.key)?;
    let need = |field: &str, at: Option<usize>, n: usize| -> Result<()> {
        match at {
            Some(i) if i + n > len => Err(bad(
                &format!("{name}.{field}"),
                Some(&p.key),
                format!("index {i} needs {n} values but the feature has {len}"),
            )),
            _ => Ok(()),
        }
    };
    need("position", Some(p.position), 3)?;
    need("quaternion", Some(p.quaternion), 4)?;
    need("twist", p.twist, 6)?;
    need("gripper", p.gripper, 1)?;
    if p.quaternion_order != "xyzw" && p.quaternion_order != "wxyz" {
        return Err(bad(
            &format!("{name}.quaternion_order"),
            Some(&p.key),
            format!(
                "unknown order `{}`; use `xyzw` or `wxyz`",
                p.quaternion_order
            ),
        ));
    }
    Ok(())
}

impl Mapping {
    /// Check the mapping against a dataset's `features` (from `meta/info.json`) before
    /// anything is read; errors name the mapping key and the feature.
    pub fn validate(&self, features: &Value) -> Result<()> {
        if self.task.parse::<hire_sim::TaskKind>().is_err() {
            return Err(bad(
                "task",
                None,
                format!(
                    "unknown task `{}`; tasks: transparent, connector, latch",
                    self.task
                ),
            ));
        }
        for (k, v) in [
            ("reasoner_hz", self.reasoner_hz),
            ("executor_hz", self.executor_hz),
            ("chunk_dt", self.chunk_dt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(k, None, format!("must be a positive number, got {v}")));
            }
        }
        for (name, p) in [("state", &self.state), ("action", &self.action)] {
            check_pose_keys(features, name, p)?;
        }
        self.check_wrench(features)?;
        self.check_cameras(features)
    }

    /// The `[wrench]` table: a 6-vector feature, a known frame and units, and a stream table
    /// named with its column.
    fn check_wrench(&self, features: &Value) -> Result<()> {
        let w = &self.wrench;
        let len = numeric(features, "wrench.key", &w.key).map_err(|e| match e {
            InteropError::Mapping {
                key,
                feature,
                message,
            } => InteropError::Mapping {
                key,
                feature,
                message: format!(
                    "{message}. hire needs the F/T wrench: name its feature in `[wrench] key`"
                ),
            },
            e => e,
        })?;
        if len != 6 {
            return Err(bad(
                "wrench.key",
                Some(&w.key),
                format!("{len} values; a wrench has 6 (fx fy fz mx my mz)"),
            ));
        }
        if w.frame != "tcp" && w.frame != "world" {
            return Err(bad(
                "wrench.frame",
                Some(&w.key),
                format!(
                    "unknown frame `{}`; use `tcp` (sensor/TCP frame) or `world` (robot base)",
                    w.frame
                ),
            ));
        }
        for (key, unit, scale, choices) in [
            (
                "wrench.force_unit",
                &w.force_unit,
                force_scale(&w.force_unit),
                "`N` or `kN`",
            ),
            (
                "wrench.torque_unit",
                &w.torque_unit,
                torque_scale(&w.torque_unit),
                "`N*m` or `N*mm`",
            ),
        ] {
            if scale.is_none() {
                return Err(bad(
                    key,
                    Some(&w.key),
                    format!("unknown unit `{unit}`; use {choices}"),
                ));
            }
        }
        if w.stream.is_some() != w.stream_key.is_some() {
            return Err(bad(
                "wrench.stream",
                w.stream.as_deref(),
                "`stream` and `stream_key` go together",
            ));
        }
        Ok(())
    }

    /// The `[cameras]` table: a known encoding, a size, and image (not video) features.
    fn check_cameras(&self, features: &Value) -> Result<()> {
        let c = &self.cameras;
        if c.encoding != "rgb" && c.encoding != "hire" {
            return Err(bad(
                "cameras.encoding",
                None,
                format!("unknown encoding `{}`; use `rgb` or `hire`", c.encoding),
            ));
        }
        if c.size == 0 {
            return Err(bad("cameras.size", None, "must be at least 1"));
        }
        for (mk, key) in [("cameras.global", &c.global), ("cameras.wrist", &c.wrist)] {
            let Some(key) = key else { continue };
            let f = &features[key.as_str()];
            match f["dtype"].as_str() {
                None => return Err(bad(mk, Some(key), format!("the dataset has no feature `{key}`"))),
                Some("image") => {}
                Some("video") => {
                    return Err(bad(mk, Some(key), "video-only frames: this build has no video decoder; re-encode the camera as an `image` feature (PNG frames in parquet) or leave the camera out of the mapping"))
                }
                Some(d) => return Err(bad(mk, Some(key), format!("dtype `{d}` is not an image"))),
            }
        }
        Ok(())
    }
}
