//! Sim overlays: task geometry and randomization ranges that differ from the training
//! distribution, read from a TOML file, so generalization can be measured on layouts a policy
//! never trained on (docs/tasks.md#sim-overlays).
//!
//! A [`SceneOverlay`] has one table per task; every key is optional and defaults to today's
//! value, so the empty overlay builds exactly the scenes of the training distribution (the
//! random draws are the same, in the same order). A range `[lo, hi]` is drawn uniformly per
//! episode from the seed; `lo = hi` fixes the value. Every value is checked against the
//! documented limits ([`SceneOverlay::validate`]); an error names the file, the key and the
//! allowed range.
//!
//! ```
//! use hire_sim::overlay::SceneOverlay;
//! let o = SceneOverlay::from_toml_str(
//!     "[latch]\npivot_x = [0.015, 0.025]\ncontact_radius = 0.035\narm_length = 0.052\n",
//!     "latch-shifted.toml",
//! ).unwrap();
//! assert_eq!(o.latch.pivot_x, [0.015, 0.025]);
//! assert!(SceneOverlay::default().is_default());
//! let bad = SceneOverlay::from_toml_str("[latch]\narm_length = 0.2\n", "x.toml").unwrap_err();
//! assert!(bad.to_string().contains("latch.arm_length"));
//! ```
//!
//! Overlays apply to the training distribution ([`crate::Variation::Train`]). The unseen
//! variations of Table III keep their own draws for what they change (the transparent
//! object's shape, size and placement; the connector socket pose; the latch pivot and
//! friction torque) and take every other overlay value.

use crate::{Result, SimError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A range `[lo, hi]` drawn uniformly per episode (`lo = hi`: a fixed value).
pub type Range = [f64; 2];

/// Overlay of all three tasks (the TOML file: tables `[transparent]`, `[connector]`,
/// `[latch]`, each optional).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneOverlay {
    /// Transparent pick-and-place.
    pub transparent: TransparentOverlay,
    /// Connector mating.
    pub connector: ConnectorOverlay,
    /// Quarter-turn latch.
    pub latch: LatchOverlay,
}

/// `[transparent]`: the object on the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransparentOverlay {
    /// Cylinder radius (m); default [0.02, 0.025], limits [0.012, 0.034] (the gripper opens
    /// to 8 cm).
    pub object_radius: Range,
    /// Object height (m); default [0.05, 0.10], limits [0.03, 0.14].
    pub object_height: Range,
    /// Object placement offset along world x and y (m); default [−0.02, 0.02], limits
    /// [−0.06, 0.06].
    pub object_x: Range,
    /// See `object_x`.
    pub object_y: Range,
    /// Friction coefficient of the object; default 0.8, limits [0.3, 1.5].
    pub object_friction: f64,
}

impl Default for TransparentOverlay {
    fn default() -> Self {
        TransparentOverlay {
            object_radius: [0.02, 0.025],
            object_height: [0.05, 0.10],
            object_x: [-0.02, 0.02],
            object_y: [-0.02, 0.02],
            object_friction: 0.8,
        }
    }
}

/// `[connector]`: the socket block.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConnectorOverlay {
    /// Socket offset along world x and y (m); default [−0.003, 0.003], limits [−0.015, 0.015].
    pub socket_x: Range,
    /// See `socket_x`.
    pub socket_y: Range,
    /// Socket yaw (degrees); default [−2, 2], limits [−10, 10].
    pub socket_yaw_deg: Range,
    /// Friction coefficient of the socket walls; default 0.3, limits [0.05, 1.0].
    pub wall_friction: f64,
}

impl Default for ConnectorOverlay {
    fn default() -> Self {
        ConnectorOverlay {
            socket_x: [-0.003, 0.003],
            socket_y: [-0.003, 0.003],
            socket_yaw_deg: [-2.0, 2.0],
            wall_friction: 0.3,
        }
    }
}

/// `[latch]`: the handle and its pivot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatchOverlay {
    /// Pivot position on the plate along world x and y (m); default [−0.01, 0.01], limits
    /// [−0.04, 0.04].
    pub pivot_x: Range,
    /// See `pivot_x`.
    pub pivot_y: Range,
    /// Start angle of the pushed arm (rad, world yaw); default [−0.4, 0.4], limits
    /// [−0.78, 0.78].
    pub start_angle: Range,
    /// Friction torque of the latch joint (N·m); default [0.02, 0.04], limits [0.005, 0.1].
    pub friction_torque: Range,
    /// Arm length from the pivot (m); default 0.045, limits [0.035, 0.06].
    pub arm_length: f64,
    /// Distance along the arm from the pivot to the finger centre in contact (m), the radius
    /// the finger pushes at; default 0.03, limits [0.022, `arm_length` − 0.010].
    pub contact_radius: f64,
}

impl Default for LatchOverlay {
    fn default() -> Self {
        LatchOverlay {
            pivot_x: [-0.01, 0.01],
            pivot_y: [-0.01, 0.01],
            start_angle: [-0.4, 0.4],
            friction_torque: [0.02, 0.04],
            arm_length: 0.045,
            contact_radius: 0.03,
        }
    }
}

/// Check a range against its limits.
fn check_range(file: &str, key: &str, r: Range, lim: Range, unit: &str) -> Result<()> {
    let ok = r.iter().all(|v| v.is_finite()) && r[0] <= r[1] && r[0] >= lim[0] && r[1] <= lim[1];
    if ok {
        Ok(())
    } else {
        Err(overlay_err(
            file,
            key,
            format!(
                "[{}, {}] is not a range [lo, hi] with lo ≤ hi inside the allowed [{}, {}] {unit}",
                r[0], r[1], lim[0], lim[1]
            ),
        ))
    }
}

fn check_value(file: &str, key: &str, v: f64, lim: Range, unit: &str) -> Result<()> {
    if v.is_finite() && v >= lim[0] && v <= lim[1] {
        Ok(())
    } else {
        Err(overlay_err(
            file,
            key,
            format!("{v} is outside the allowed [{}, {}] {unit}", lim[0], lim[1]),
        ))
    }
}

fn overlay_err(file: &str, key: &str, message: String) -> SimError {
    SimError::Overlay {
        file: file.into(),
        key: key.into(),
        message,
    }
}

impl SceneOverlay {
    /// Parse and validate an overlay; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<SceneOverlay> {
        let o: SceneOverlay = hire_core::toml::from_str(text).map_err(|e| {
            let key = e
                .span()
                .and_then(|s| text.get(s))
                .map_or_else(|| "?".to_string(), |k| k.trim().to_string());
            overlay_err(
                file,
                &key,
                format!(
                    "{}; keys: [transparent] object_radius, object_height, object_x, object_y, \
                     object_friction; [connector] socket_x, socket_y, socket_yaw_deg, \
                     wall_friction; [latch] pivot_x, pivot_y, start_angle, friction_torque, \
                     arm_length, contact_radius",
                    e.message()
                ),
            )
        })?;
        o.validate(file)?;
        Ok(o)
    }

    /// Read, parse and validate an overlay file.
    pub fn from_file(path: &Path) -> Result<SceneOverlay> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Check every value against its documented limits; errors name `file` and the key.
    pub fn validate(&self, file: &str) -> Result<()> {
        let t = &self.transparent;
        check_range(
            file,
            "transparent.object_radius",
            t.object_radius,
            [0.012, 0.034],
            "m",
        )?;
        check_range(
            file,
            "transparent.object_height",
            t.object_height,
            [0.03, 0.14],
            "m",
        )?;
        check_range(file, "transparent.object_x", t.object_x, [-0.06, 0.06], "m")?;
        check_range(file, "transparent.object_y", t.object_y, [-0.06, 0.06], "m")?;
        check_value(
            file,
            "transparent.object_friction",
            t.object_friction,
            [0.3, 1.5],
            "",
        )?;
        let c = &self.connector;
        check_range(file, "connector.socket_x", c.socket_x, [-0.015, 0.015], "m")?;
        check_range(file, "connector.socket_y", c.socket_y, [-0.015, 0.015], "m")?;
        check_range(
            file,
            "connector.socket_yaw_deg",
            c.socket_yaw_deg,
            [-10.0, 10.0],
            "degrees",
        )?;
        check_value(
            file,
            "connector.wall_friction",
            c.wall_friction,
            [0.05, 1.0],
            "",
        )?;
        let l = &self.latch;
        check_range(file, "latch.pivot_x", l.pivot_x, [-0.04, 0.04], "m")?;
        check_range(file, "latch.pivot_y", l.pivot_y, [-0.04, 0.04], "m")?;
        check_range(
            file,
            "latch.start_angle",
            l.start_angle,
            [-0.78, 0.78],
            "rad",
        )?;
        check_range(
            file,
            "latch.friction_torque",
            l.friction_torque,
            [0.005, 0.1],
            "N·m",
        )?;
        check_value(file, "latch.arm_length", l.arm_length, [0.035, 0.06], "m")?;
        check_value(
            file,
            "latch.contact_radius",
            l.contact_radius,
            [0.022, l.arm_length - 0.010],
            "m (the upper limit is arm_length − 0.010)",
        )?;
        Ok(())
    }

    /// Whether this is the empty overlay (the training distribution).
    pub fn is_default(&self) -> bool {
        *self == SceneOverlay::default()
    }

    /// A stable hash of the values (hex), for provenance: equal overlays, equal hashes,
    /// whatever the file's formatting.
    pub fn hash(&self) -> String {
        let json = serde_json::to_string(self).unwrap_or_default();
        format!("{:016x}", hire_core::hash::fnv1a(json.as_bytes()))
    }
}

/// Draw from `r` (uniform on `[lo, hi)`); a fixed range `lo = hi` still consumes one draw so
/// the later draws of the episode stay where they were.
pub(crate) fn draw(rng: &mut rand_chacha::ChaCha8Rng, r: Range) -> f64 {
    use rand::Rng;
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        let _: u64 = rng.random();
        r[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_and_out_of_range_values_name_file_and_key() {
        let e = SceneOverlay::from_toml_str("[latch]\narm_lenght = 0.05\n", "o.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("o.toml") && e.contains("arm_lenght"), "{e}");
        let e = SceneOverlay::from_toml_str("[connector]\nsocket_x = [0.0, 0.03]\n", "o.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("connector.socket_x") && e.contains("[-0.015, 0.015]"),
            "{e}"
        );
        let e = SceneOverlay::from_toml_str("[transparent]\nobject_height = [0.1, 0.05]\n", "o")
            .unwrap_err()
            .to_string();
        assert!(e.contains("transparent.object_height"), "{e}");
        let e = SceneOverlay::from_toml_str(
            "[latch]\narm_length = 0.04\ncontact_radius = 0.035\n",
            "o",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("latch.contact_radius"), "{e}");
        let e = SceneOverlay::from_toml_str("[wheel]\nx = 1\n", "o")
            .unwrap_err()
            .to_string();
        assert!(e.contains("wheel"), "{e}");
    }

    #[test]
    fn the_empty_file_is_the_default_and_hashes_ignore_formatting() {
        let o = SceneOverlay::from_toml_str("", "empty.toml").unwrap();
        assert!(o.is_default());
        let a = SceneOverlay::from_toml_str("[latch]\narm_length = 0.05\n", "a").unwrap();
        let b = SceneOverlay::from_toml_str("[latch]\n  arm_length=0.050 # longer\n", "b").unwrap();
        assert_eq!(a.hash(), b.hash());
        assert_ne!(a.hash(), o.hash());
        SceneOverlay::default().validate("default").unwrap();
    }
}
