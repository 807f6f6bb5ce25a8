//! Simulator configuration: physics, the emulated arm controller, the F/T sensor, cameras.
//!
//! Every struct has a `Default` with the values described in docs/tasks.md#common-setup and deserializes from TOML/JSON
//! with unknown keys rejected.

use serde::{Deserialize, Serialize};

/// Which task family member is instantiated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Variation {
    /// The training distribution.
    #[default]
    Train,
    /// Unseen variation `i` (0..4): for the transparent task one of four unseen objects (new
    /// shape, height, placement, orientation); for the other tasks a shifted randomization.
    Unseen(u8),
}

/// Complete simulator configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics parameters.
    pub physics: PhysicsConfig,
    /// The emulated Flexiv motion–force controller.
    pub controller: ControllerConfig,
    /// The wrist F/T sensor.
    pub sensor: SensorConfig,
    /// The two cameras.
    pub camera: CameraConfig,
    /// Train distribution or an unseen variation.
    pub variation: Variation,
    /// Maximum execution horizon override (s); `None` = the task's own horizon.
    pub horizon_s: Option<f64>,
    /// Task geometry and randomization ranges ([`crate::overlay`]); the default is the
    /// training distribution and is not written out.
    #[serde(skip_serializing_if = "crate::overlay::SceneOverlay::is_default")]
    pub overlay: crate::overlay::SceneOverlay,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            physics: PhysicsConfig::default(),
            controller: ControllerConfig::default(),
            sensor: SensorConfig::default(),
            camera: CameraConfig::default(),
            variation: Variation::Train,
            horizon_s: None,
            overlay: crate::overlay::SceneOverlay::default(),
        }
    }
}

impl SimConfig {
    /// Check every value; the error names the key.
    pub fn validate(&self) -> crate::Result<()> {
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(crate::SimError::config(
                    k,
                    format!("{v}: must be finite and > 0"),
                ))
            }
        };
        let nonneg = |k: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(crate::SimError::config(
                    k,
                    format!("{v}: must be finite and ≥ 0"),
                ))
            }
        };
        pos("physics.dt", self.physics.dt)?;
        if self.physics.dt > 0.005 {
            return Err(crate::SimError::config(
                "physics.dt",
                "at most 0.005 s; contact force accuracy needs ≤ 1 ms",
            ));
        }
        pos(
            "physics.contact_frequency_hz",
            self.physics.contact_frequency_hz,
        )?;
        pos(
            "physics.contact_damping_ratio",
            self.physics.contact_damping_ratio,
        )?;
        pos(
            "physics.prediction_distance",
            self.physics.prediction_distance,
        )?;
        pos("controller.mass", self.controller.mass)?;
        pos("controller.inertia", self.controller.inertia)?;
        pos("controller.stiffness_lin", self.controller.stiffness_lin)?;
        pos("controller.stiffness_rot", self.controller.stiffness_rot)?;
        nonneg("controller.damping_ratio", self.controller.damping_ratio)?;
        nonneg("controller.force_damping", self.controller.force_damping)?;
        nonneg("controller.force_ki", self.controller.force_ki)?;
        nonneg("controller.moment_damping", self.controller.moment_damping)?;
        pos("controller.gripper_speed", self.controller.gripper_speed)?;
        pos("sensor.rate_hz", self.sensor.rate_hz)?;
        nonneg("sensor.force_noise", self.sensor.force_noise)?;
        nonneg("sensor.moment_noise", self.sensor.moment_noise)?;
        nonneg("sensor.bias_drift", self.sensor.bias_drift)?;
        nonneg("sensor.twist_noise[0]", self.sensor.twist_noise[0])?;
        nonneg("sensor.twist_noise[1]", self.sensor.twist_noise[1])?;
        for (k, p) in [
            (
                "sensor.faults.dropout_prob",
                self.sensor.faults.dropout_prob,
            ),
            ("sensor.faults.stale_prob", self.sensor.faults.stale_prob),
            ("sensor.faults.spike_prob", self.sensor.faults.spike_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(crate::SimError::config(
                    k,
                    format!("{p}: a probability in [0, 1]"),
                ));
            }
        }
        if self.camera.width == 0 || self.camera.height == 0 || self.camera.width > 512 {
            return Err(crate::SimError::config(
                "camera.width/height",
                "between 1 and 512 pixels",
            ));
        }
        pos("camera.fov_deg", self.camera.fov_deg)?;
        if let Some(h) = self.horizon_s {
            pos("horizon_s", h)?;
        }
        self.overlay.validate("sim config")?;
        Ok(())
    }
}

/// Physics parameters (rapier3d).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Time step (s); 1 ms = 1 kHz.
    pub dt: f64,
    /// Contact constraint natural frequency (Hz); 500 for force-accurate contact.
    pub contact_frequency_hz: f64,
    /// Contact constraint damping ratio.
    pub contact_damping_ratio: f64,
    /// Normalized speculative contact distance (× length_unit 1 m). Must stay well below the
    /// connector clearance (0.5 mm): a speculative contact across the gap picks the plug's
    /// bottom-face normal at the wall's top edge and jams the plug.
    pub prediction_distance: f64,
    /// Solver iterations.
    pub solver_iterations: usize,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            dt: 0.001,
            contact_frequency_hz: 500.0,
            contact_damping_ratio: 10.0,
            prediction_distance: 0.0002,
            solver_iterations: 4,
        }
    }
}

/// The emulated NRT_CARTESIAN_MOTION_FORCE controller: an impedance on the motion axes toward a
/// rate-limited reference, an explicit force loop on the force axes, velocity/acceleration caps.
///
/// The gripper is a floating rigid body of `mass` (kg) and isotropic `inertia` (kg·m²) whose
/// centre of mass is the TCP; gravity is compensated (as the arm does for its payload).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Apparent mass of the end effector (kg).
    pub mass: f64,
    /// Apparent isotropic rotational inertia (kg·m²).
    pub inertia: f64,
    /// Translational Cartesian stiffness (N/m).
    pub stiffness_lin: f64,
    /// Rotational stiffness (N·m/rad).
    pub stiffness_rot: f64,
    /// Damping ratio of the impedance (1 = critical).
    pub damping_ratio: f64,
    /// Velocity damping on force-controlled linear axes (N·s/m).
    pub force_damping: f64,
    /// Integral gain of the force loop (1/s).
    pub force_ki: f64,
    /// Velocity damping on force-controlled rotational axes (N·m·s/rad).
    pub moment_damping: f64,
    /// Time constant of the reference-pose tracking (s).
    pub reference_tau: f64,
    /// Gripper opening speed (opening fraction per s).
    pub gripper_speed: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            mass: 1.0,
            inertia: 0.01,
            stiffness_lin: 2000.0,
            stiffness_rot: 30.0,
            damping_ratio: 1.0,
            force_damping: 200.0,
            force_ki: 4.0,
            moment_damping: 0.4,
            reference_tau: 0.05,
            gripper_speed: 2.0,
        }
    }
}

/// The 6-axis F/T sensor at the wrist.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Output rate (Hz).
    pub rate_hz: f64,
    /// Gaussian force noise σ (N).
    pub force_noise: f64,
    /// Gaussian moment noise σ (N·m).
    pub moment_noise: f64,
    /// Bias random-walk intensity (N/√s on forces; moments get 1/20 of it in N·m/√s).
    pub bias_drift: f64,
    /// White noise σ of the measured TCP twist, per axis: linear (m/s) and angular (rad/s),
    /// as a robot's velocity estimate from differentiated joint encoders carries. Without it
    /// the twist of a settled state (below 1 mm/s) still tells where the arm came from,
    /// which a linear probe reads at the aliased decision states (docs/tasks.md). Settings
    /// written before it existed read as noise-free.
    #[serde(default)]
    pub twist_noise: [f64; 2],
    /// Fault injection.
    pub faults: SensorFaults,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            rate_hz: 100.0,
            force_noise: 0.05,
            moment_noise: 0.003,
            bias_drift: 0.01,
            twist_noise: [0.002, 0.01],
            faults: SensorFaults::default(),
        }
    }
}

/// Per-sample fault probabilities (reliability tests); all zero by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorFaults {
    /// A sample is lost (`poll_wrench` returns `None` at that tick).
    pub dropout_prob: f64,
    /// A sample repeats the previous one (same time stamp and values).
    pub stale_prob: f64,
    /// A sample carries a spike of `spike_magnitude` on one random force axis.
    pub spike_prob: f64,
    /// Spike size (N).
    pub spike_magnitude: f64,
}

/// The two ray-cast cameras.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Vertical field of view (degrees).
    pub fov_deg: f64,
    /// Far clip (m); misses read this depth.
    pub far: f64,
    /// σ of the depth noise that transparent surfaces add where rays pass through them (m).
    pub transparent_depth_noise: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 48,
            height: 48,
            fov_deg: 60.0,
            far: 1.5,
            transparent_depth_noise: 0.01,
        }
    }
}
