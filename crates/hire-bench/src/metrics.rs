//! Names of the task metrics the report reads from [`crate::cell::EpisodeResult::metrics`]
//! (SI units; the report converts to the paper's units). Simulators and real-robot evaluators
//! write these keys.

/// Latch: RMSE of the rotation angle against the reference progress over the rotation interval (rad).
pub const LATCH_ANGULAR_RMSE_RAD: &str = "latch.angular_rmse_rad";
/// Latch: RMSE of the radial distance to the pivot against the nominal radius (m).
pub const LATCH_RADIAL_RMSE_M: &str = "latch.radial_rmse_m";
/// Latch: RMSE of the plate-normal force against the 3 N reference (N).
pub const LATCH_NORMAL_FORCE_RMSE_N: &str = "latch.normal_force_rmse_n";
/// Latch: 95th percentile of the radial contact force magnitude (N).
pub const LATCH_RADIAL_FORCE_P95_N: &str = "latch.radial_force_p95_n";
/// Latch: fraction of the rotation interval with valid plate contact (0..=1).
pub const LATCH_CONTACT_RETENTION: &str = "latch.contact_retention";

/// One column of Table II: metric key, column header, factor from SI to the shown unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Column {
    /// Metric key in SI units.
    pub key: &'static str,
    /// Header with the shown unit.
    pub header: &'static str,
    /// Multiply the SI value by this to get the shown unit.
    pub scale: f64,
    /// `true` when smaller is better.
    pub lower_is_better: bool,
}

/// Table II's columns, in the paper's order.
pub const LATCH_PRECISION: [Column; 5] = [
    Column {
        key: LATCH_ANGULAR_RMSE_RAD,
        header: "Angular RMSE (°)",
        scale: 180.0 / std::f64::consts::PI,
        lower_is_better: true,
    },
    Column {
        key: LATCH_RADIAL_RMSE_M,
        header: "Radial RMSE (mm)",
        scale: 1000.0,
        lower_is_better: true,
    },
    Column {
        key: LATCH_NORMAL_FORCE_RMSE_N,
        header: "Normal-force RMSE vs 3 N (N)",
        scale: 1.0,
        lower_is_better: true,
    },
    Column {
        key: LATCH_RADIAL_FORCE_P95_N,
        header: "Radial-force P95 (N)",
        scale: 1.0,
        lower_is_better: true,
    },
    Column {
        key: LATCH_CONTACT_RETENTION,
        header: "Contact retention (%)",
        scale: 100.0,
        lower_is_better: false,
    },
];
