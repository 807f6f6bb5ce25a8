//! The runtime's config: loop rates (docs/architecture.md#rates), chunk blending, safety, limits, episode.
//!
//! Every field has a default (docs/architecture.md#rates, #safety), so an empty `[runtime]` table is valid:
//!
//! ```
//! use hire_robot::{Blending, RuntimeConfig};
//! let cfg: RuntimeConfig = hire_core::toml::from_str("[blending]\nmode = \"rtc\"\nblend_s = 0.1\n").unwrap();
//! cfg.validate().unwrap();
//! assert_eq!(cfg.rates.control_hz, 1000.0);
//! assert_eq!(cfg.rates.reasoner_hz, 5.0); // replan every 0.2 s
//! assert!(matches!(cfg.blending, Blending::Rtc { blend_s, .. } if blend_s == 0.1));
//! ```

use crate::{Error, Result};
use hire_core::config::ConfigDoc;
use hire_core::{Limits, Rate};
use serde::{Deserialize, Serialize};

/// Loop rates (Hz). Each period must be a whole multiple of the control period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    /// The `HybridController` loop (1 kHz).
    pub control_hz: f64,
    /// F/T sampling, `WrenchLog` and `AuthorityArbiter::update` (100 Hz).
    pub wrench_hz: f64,
    /// Executor ticks; `None` = the executor's own `rate_hz()` (50 Hz for the IME).
    pub executor_hz: Option<f64>,
    /// Reasoner decisions (5 Hz: a new chunk every 0.2 s while it has authority).
    pub reasoner_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Rates {
            control_hz: 1000.0,
            wrench_hz: 100.0,
            executor_hz: None,
            reasoner_hz: 5.0,
        }
    }
}

/// How a new action chunk is merged into the running one at a seam.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Blending {
    /// Hard switch to the newest chunk (ablation; the step limiter still bounds every step).
    None,
    /// ACT-style temporal ensembling: the weighted mean of every chunk covering `t`, chunk `j`
    /// (0 = oldest) weighted `exp(-decay · j)`; a new chunk's weight ramps in over `ramp_s`, an
    /// ending chunk's ramps out over the last `ramp_s` of its span.
    TemporalEnsemble {
        /// Weight decay per newer chunk (≥ 0; 0 = plain mean).
        #[serde(default = "default_decay")]
        decay: f64,
        /// Ramp duration (s).
        #[serde(default = "default_ramp")]
        ramp_s: f64,
    },
    /// Real-time-chunking style: the running chunk is kept for `freeze_s` after a new one
    /// arrives (the committed prefix), then cross-faded into the new one over `blend_s` with a
    /// smoothstep. (No guided inpainting: the reasoner is not asked to match the prefix.)
    Rtc {
        /// Committed prefix (s).
        #[serde(default)]
        freeze_s: f64,
        /// Cross-fade duration (s).
        #[serde(default = "default_blend")]
        blend_s: f64,
    },
}

fn default_decay() -> f64 {
    0.5
}
fn default_ramp() -> f64 {
    0.1
}
fn default_blend() -> f64 {
    0.2
}

impl Default for Blending {
    fn default() -> Self {
        Blending::Rtc {
            freeze_s: 0.0,
            blend_s: default_blend(),
        }
    }
}

/// When the runtime holds the robot safely, and for how long.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// A wrench stream with no fresh sample for longer than this is stale (s). 0.05 s = five
    /// missed 100 Hz samples; a single dropout does not trigger a hold.
    pub stale_wrench_s: f64,
    /// Sensed wrench above `factor × Limits::max_wrench` (per axis) triggers a hold.
    pub wrench_limit_factor: f64,
    /// Consecutive missed control deadlines that trigger a hold (wall clock only).
    pub deadline_misses_to_hold: u32,
    /// A tick that starts more than this fraction of a control period late, or whose compute
    /// exceeds one period, misses its deadline.
    pub deadline_slack: f64,
    /// How long a hold lasts before the robot is stopped (s).
    pub hold_s: f64,
    /// Resume after `hold_s` if the cause has cleared (sensor fresh and finite, wrench in
    /// range) instead of stopping the episode.
    pub resume_after_hold: bool,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            stale_wrench_s: 0.05,
            wrench_limit_factor: 1.0,
            deadline_misses_to_hold: 3,
            deadline_slack: 1.0,
            hold_s: 0.5,
            resume_after_hold: false,
        }
    }
}

/// Which clock drives the loops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ClockMode {
    /// The backend's preference (`RobotBackend::clock`).
    #[default]
    Auto,
    /// Simulated time: deterministic, as fast as the CPU allows; the reasoner runs inline.
    Simulated,
    /// Wall-clock time: a fixed-period loop; the reasoner runs on its own thread.
    Wall,
}

/// One episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeConfig {
    /// Longest episode (s).
    pub max_duration_s: f64,
    /// Camera views rendered into each reasoner observation.
    pub views: Vec<String>,
    /// The view handed to the executor at each tick (`None`: none).
    pub wrist_view: Option<String>,
    /// Instruction; empty = the backend's (task's) instruction.
    pub instruction: String,
    /// Length of the onset trace put into the `ContactEntry` (s).
    pub onset_trace_s: f64,
    /// Clock selection.
    pub clock: ClockMode,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig {
            max_duration_s: 30.0,
            views: vec!["global".into(), "wrist".into()],
            wrist_view: Some("wrist".into()),
            instruction: String::new(),
            onset_trace_s: 0.2,
            clock: ClockMode::Auto,
        }
    }
}

/// Wall-clock loop settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// Busy-wait this long before each deadline instead of sleeping (µs); trades CPU for jitter.
    pub spin_us: u64,
    /// Capacity of the queue of wrench samples and requests to the reasoner thread.
    pub reasoner_queue: usize,
    /// Run the control loop under `SCHED_FIFO` at this priority (1–99, Linux; needs
    /// `CAP_SYS_NICE` or an rtprio limit). The outcome is recorded in the telemetry.
    pub fifo_priority: Option<i32>,
    /// Pin the control loop to this CPU (Linux).
    pub cpu: Option<usize>,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        RealtimeConfig {
            spin_us: 100,
            reasoner_queue: 8192,
            fifo_priority: None,
            cpu: None,
        }
    }
}

/// The whole runtime config (`[runtime]` in an experiment TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// Loop rates.
    pub rates: Rates,
    /// Chunk seam blending.
    pub blending: Blending,
    /// Safe-hold triggers.
    pub safety: SafetyConfig,
    /// Bounds on every command.
    pub limits: Limits,
    /// Episode settings.
    pub episode: EpisodeConfig,
    /// Wall-clock loop settings.
    pub realtime: RealtimeConfig,
}

/// Periods of the loops, in control ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Periods {
    /// Control period (µs).
    pub control_us: u64,
    /// Wrench period in control ticks.
    pub wrench: u64,
    /// Executor period in control ticks.
    pub executor: u64,
    /// Reasoner period in control ticks.
    pub reasoner: u64,
}

impl RuntimeConfig {
    /// Read `key` (e.g. `runtime`) of a config document; defaults when absent.
    pub fn from_doc(doc: &ConfigDoc, key: &str) -> Result<Self> {
        let cfg: RuntimeConfig = match doc.get_value(key) {
            None => RuntimeConfig::default(),
            Some(_) => doc.get(key)?,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check rates, blending and safety values before anything starts.
    pub fn validate(&self) -> Result<()> {
        self.limits.validate()?;
        self.periods(None)?;
        let pos = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::config(
                    key,
                    format!("{v}: must be a finite positive number"),
                ))
            }
        };
        let nonneg = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::config(key, format!("{v}: must be finite and ≥ 0")))
            }
        };
        match &self.blending {
            Blending::None => {}
            Blending::TemporalEnsemble { decay, ramp_s } => {
                nonneg("blending.decay", *decay)?;
                pos("blending.ramp_s", *ramp_s)?;
            }
            Blending::Rtc { freeze_s, blend_s } => {
                nonneg("blending.freeze_s", *freeze_s)?;
                pos("blending.blend_s", *blend_s)?;
            }
        }
        pos("safety.stale_wrench_s", self.safety.stale_wrench_s)?;
        pos(
            "safety.wrench_limit_factor",
            self.safety.wrench_limit_factor,
        )?;
        pos("safety.deadline_slack", self.safety.deadline_slack)?;
        nonneg("safety.hold_s", self.safety.hold_s)?;
        pos("episode.max_duration_s", self.episode.max_duration_s)?;
        nonneg("episode.onset_trace_s", self.episode.onset_trace_s)?;
        let wrench_period = 1.0 / self.rates.wrench_hz;
        if self.safety.stale_wrench_s < wrench_period {
            return Err(Error::config(
                "safety.stale_wrench_s",
                format!(
                    "{} s is shorter than one wrench period ({wrench_period} s): every sample would be stale",
                    self.safety.stale_wrench_s
                ),
            ));
        }
        if self.realtime.reasoner_queue == 0 {
            return Err(Error::config(
                "realtime.reasoner_queue",
                "must be at least 1",
            ));
        }
        Ok(())
    }

    /// The loop periods in control ticks; `executor_hz` is the executor's own rate when the
    /// config leaves it unset.
    pub fn periods(&self, executor_hz: Option<f64>) -> Result<Periods> {
        let rate = |key: &str, hz: f64| Rate::hz(hz).map_err(|e| Error::config(key, e.to_string()));
        let control = rate("rates.control_hz", self.rates.control_hz)?;
        let ticks = |key: &str, hz: f64| -> Result<u64> {
            let p = rate(key, hz)?.period_us();
            if p % control.period_us() != 0 || p < control.period_us() {
                return Err(Error::config(
                    key,
                    format!(
                        "{hz} Hz: the period ({p} µs) must be a whole multiple of the control period ({} µs)",
                        control.period_us()
                    ),
                ));
            }
            Ok(p / control.period_us())
        };
        let exec_hz = self.rates.executor_hz.or(executor_hz).unwrap_or(50.0);
        Ok(Periods {
            control_us: control.period_us(),
            wrench: ticks("rates.wrench_hz", self.rates.wrench_hz)?,
            executor: ticks("rates.executor_hz", exec_hz)?,
            reasoner: ticks("rates.reasoner_hz", self.rates.reasoner_hz)?,
        })
    }
}
