//! Names of the task metrics the report reads from [`crate::cell::EpisodeResult::metrics`].
//! These are the keys hire-sim's latch task writes (`hire_sim::tasks::latch`), in the paper's
//! units; a real-robot evaluator writes the same keys.

/// Latch: RMSE of the TCP polar angle about the pivot against the handle angle over the
/// rotation interval (°).
pub const LATCH_ANGULAR_RMSE_DEG: &str = "latch.angular_rmse_deg";
/// Latch: RMSE of the TCP polar radius against the nominal contact radius (mm).
pub const LATCH_RADIAL_RMSE_MM: &str = "latch.radial_rmse_mm";
/// Latch: RMSE of the plate-normal force against the 3 N reference (N).
pub const LATCH_NORMAL_FORCE_RMSE_N: &str = "latch.normal_force_rmse_n";
/// Latch: 95th percentile of the radial contact force magnitude (N).
pub const LATCH_RADIAL_FORCE_P95_N: &str = "latch.radial_force_p95_n";
/// Latch: share of the rotation interval with valid plate contact (%).
pub const LATCH_CONTACT_RETENTION_PCT: &str = "latch.contact_retention_pct";

/// One column of Table II: metric key, column header, factor from the stored to the shown unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Column {
    /// Metric key.
    pub key: &'static str,
    /// Header with the shown unit.
    pub header: &'static str,
    /// Multiply the stored value by this to get the shown unit.
    pub scale: f64,
    /// `true` when smaller is better.
    pub lower_is_better: bool,
}

/// Table II's columns, in the paper's order.
pub const LATCH_PRECISION: [Column; 5] = [
    Column {
        key: LATCH_ANGULAR_RMSE_DEG,
        header: "Angular RMSE (°)",
        scale: 1.0,
        lower_is_better: true,
    },
    Column {
        key: LATCH_RADIAL_RMSE_MM,
        header: "Radial RMSE (mm)",
        scale: 1.0,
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
        key: LATCH_CONTACT_RETENTION_PCT,
        header: "Contact retention (%)",
        scale: 1.0,
        lower_is_better: false,
    },
];
