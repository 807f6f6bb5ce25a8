//! [`BackendSpec`]: which backend to open, from a config table or a CLI string, so that
//! `hire-bench run --backend sim:latch|flexiv:Rizon4s-123456` needs no backend-specific code.
//!
//! ```
//! use hire_robot::BackendSpec;
//! assert_eq!(BackendSpec::parse("spring-wall").unwrap(), BackendSpec::SpringWall(Default::default()));
//! assert!(matches!(BackendSpec::parse("sim:latch").unwrap(), BackendSpec::Sim { task } if task == "latch"));
//! assert!(BackendSpec::parse("teleport").unwrap_err().to_string().contains("sim:<task>"));
//! ```

use crate::backend::RobotBackend;
use crate::sim::double::{SpringWall, SpringWallConfig};
use crate::sim::SimBackend;
use crate::{Error, Result};
use hire_core::Limits;
use serde::{Deserialize, Serialize};

/// A backend to open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum BackendSpec {
    /// A hire-sim task (`transparent`, `connector`, `latch`); needs feature `sim`.
    Sim {
        /// The task name.
        task: String,
    },
    /// The spring-wall test double (always available).
    SpringWall(SpringWallConfig),
    /// A Flexiv arm (feature `flexiv`; `flexiv-test-double` opens the C model instead).
    Flexiv {
        /// Serial number, e.g. `Rizon4s-123456`.
        serial: String,
        /// Gripper device name, if any.
        #[serde(default)]
        gripper: Option<String>,
        /// RT (1 kHz streaming) instead of NRT mode.
        #[serde(default)]
        realtime: bool,
    },
}

const FORMS: &str = "expected `sim:<task>` (transparent, connector, latch), `spring-wall`, or \
                     `flexiv:<serial>` (e.g. flexiv:Rizon4s-123456)";

impl BackendSpec {
    /// From a CLI string (see [`BackendSpec`] forms).
    pub fn parse(s: &str) -> Result<Self> {
        let (kind, arg) = s.split_once(':').unwrap_or((s, ""));
        match (kind, arg) {
            ("sim", task) if !task.is_empty() => Ok(BackendSpec::Sim { task: task.into() }),
            ("sim", _) => Ok(BackendSpec::Sim {
                task: "latch".into(),
            }),
            ("spring-wall", "") => Ok(BackendSpec::SpringWall(SpringWallConfig::default())),
            ("flexiv", serial) if !serial.is_empty() => Ok(BackendSpec::Flexiv {
                serial: serial.into(),
                gripper: None,
                realtime: false,
            }),
            _ => Err(Error::config("backend", format!("`{s}`: {FORMS}"))),
        }
    }

    /// Open the backend. `limits` shape the simulated backends' hold and the Flexiv backend's
    /// last-line clamp; a hire-sim task uses its own limits.
    pub fn open(&self, seed: u64, limits: &Limits) -> Result<Box<dyn RobotBackend>> {
        match self {
            BackendSpec::SpringWall(cfg) => Ok(Box::new(SimBackend::new(
                SpringWall::new(cfg.clone()),
                limits.clone(),
            ))),
            BackendSpec::Sim { task } => open_sim(task, seed),
            BackendSpec::Flexiv {
                serial,
                gripper,
                realtime,
            } => open_flexiv(serial, gripper, *realtime, limits),
        }
    }
}

#[cfg(feature = "sim")]
fn open_sim(task: &str, seed: u64) -> Result<Box<dyn RobotBackend>> {
    let kind: hire_sim::TaskKind = serde_json::from_value(serde_json::Value::String(task.into()))
        .map_err(|_| {
        Error::config(
            "backend.task",
            format!("unknown task `{task}`: expected transparent, connector or latch"),
        )
    })?;
    let b = crate::sim::hire_sim_adapter::hire_sim_backend(kind, seed, Default::default())?;
    Ok(Box::new(b))
}

#[cfg(not(feature = "sim"))]
fn open_sim(task: &str, _seed: u64) -> Result<Box<dyn RobotBackend>> {
    Err(Error::config(
        "backend",
        format!("`sim:{task}` needs hire-robot's feature `sim` (on by default)"),
    ))
}

#[cfg(any(feature = "flexiv", feature = "flexiv-test-double"))]
fn open_flexiv(
    serial: &str,
    gripper: &Option<String>,
    realtime: bool,
    limits: &Limits,
) -> Result<Box<dyn RobotBackend>> {
    let cfg = crate::flexiv::FlexivConfig {
        serial: serial.into(),
        gripper: gripper.clone(),
        realtime,
        ..Default::default()
    };
    Ok(Box::new(crate::flexiv::FlexivBackend::connect(
        cfg,
        limits.clone(),
    )?))
}

#[cfg(not(any(feature = "flexiv", feature = "flexiv-test-double")))]
fn open_flexiv(
    serial: &str,
    _gripper: &Option<String>,
    _realtime: bool,
    _limits: &Limits,
) -> Result<Box<dyn RobotBackend>> {
    Err(Error::config(
        "backend",
        format!(
            "`flexiv:{serial}` needs hire-robot built with feature `flexiv` \
             (and FLEXIV_RDK_DIR pointing at an installed Flexiv RDK v2.x)"
        ),
    ))
}
