//! `[policy.executor] type = "ime"`: HIRE's executor settings, typed.
//!
//! Every key deserializes itself (`deny_unknown_fields`, enums by their kebab-case names), so
//! a typo or an unknown value fails with the file and the key; [`ImeParams::validate`] checks
//! the ranges serde cannot express and names the key and the fix.
//!
//! ```
//! use hire_core::config::PartConfig;
//! use hire_ime::method::{CceMode, ImeParams};
//! let part = PartConfig::parse(
//!     "type = \"ime\"\ncce = \"zero\"\nprojection = \"manifold-qp\"\nvisual = \"small-cnn\"\n\
//!      cnn_channels = [8, 8, 8]\ngru_hidden = 16\nhistory_steps = 5\nloss_rho = 1.0\n\
//!      loss_perp = 1.0\nloss_wrench = 1.0\nloss_selection = 1.0",
//! ).unwrap();
//! let p = ImeParams::from_part(&part).unwrap();
//! assert_eq!(p.cce, CceMode::Zero);
//! assert!(p.ablation().no_cce);
//! let bad = PartConfig::parse("type = \"ime\"\ncce = \"frozen\"").unwrap();
//! assert!(ImeParams::from_part(&bad).unwrap_err().to_string().contains("cce"));
//! ```

use crate::network::{self as ime, ImeAblation, ImeNetConfig, RhoReference, VisualEncoder};
use hire_core::config::PartConfig;
use serde::Deserialize;

/// The executor type HIRE's method trains.
pub const EXECUTOR_TYPE: &str = "ime";

/// Which CCE the executor is conditioned on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CceMode {
    /// The reasoner's CCE latched at contact onset (HIRE).
    Latched,
    /// Zeros (the `no-cce` ablation).
    Zero,
}

/// How the executor's raw command is made feasible.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProjectionMode {
    /// The projection the task's manifold asks for
    /// ([`hire_core::InteractionManifold::projection`]): the QP on the interaction manifolds,
    /// box clamps on the `cartesian` chart.
    ManifoldQp,
    /// Box clamps on every manifold (the `no-manifold` ablation).
    BoxClamp,
}

/// `[policy.executor]` of a method whose executor is the IME.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImeParams {
    /// `latched` or `zero` (the `no-cce` ablation).
    pub cce: CceMode,
    /// `manifold-qp` or `box-clamp` (the `no-manifold` ablation).
    pub projection: ProjectionMode,
    /// `small-cnn`, `resnet18` or `none`.
    pub visual: VisualEncoder,
    /// Channels of the small CNN's three convolutions.
    pub cnn_channels: [usize; 3],
    /// GRU width over `H^E`.
    pub gru_hidden: usize,
    /// Ticks of `H^E` the GRU reads (50 Hz).
    pub history_steps: usize,
    /// λρ.
    pub loss_rho: f64,
    /// λ⊥.
    pub loss_perp: f64,
    /// λW.
    pub loss_wrench: f64,
    /// λS.
    pub loss_selection: f64,
    /// `false`: the `no-wrench-regulation` ablation (S forced to all-motion, W_ref zero).
    #[serde(default = "default_true")]
    pub wrench_regulation: bool,
    /// Extra free-space waits (s, each in [0, 60]) before the demonstrated approach under
    /// which each interval's CCE is also computed; every IME training sample takes one of the
    /// interval's CCEs (the demonstrated one or a delayed one) at random. Empty: the
    /// demonstrated timing only.
    #[serde(default)]
    pub cce_delays_s: Vec<f64>,
    /// Extra sampling weight of the IME's transition ticks (phase changes inside an interval,
    /// e.g. the latch's end-stop and unload): they weigh `1 + transition_boost`, the others 1.
    #[serde(default)]
    pub transition_boost: f64,
    /// Scale of the IME's progress target (m or rad, per manifold). Absent: the RMS of that
    /// target over the demonstrations, so it is O(1) whatever the manifold's units.
    #[serde(default)]
    pub rho_scale: Option<f64>,
    /// The learned release request ([`ImeNetConfig::release_head`]). Off when absent.
    #[serde(default)]
    pub release_head: bool,
    /// Trailing seconds of each released demo interval labelled "release".
    #[serde(default = "default_release_window_s")]
    pub release_window_s: f64,
    /// Consecutive release ticks before the executor asks the arbiter to hand back.
    #[serde(default = "default_release_confirm_ticks")]
    pub release_confirm_ticks: usize,
    /// What the progress target is measured from: `entry` (default) or `current`.
    #[serde(default)]
    pub rho_reference: RhoReference,
    /// Seed of the IME's initialization, CCE-variant draws and batch sampling; absent: the
    /// cell's seed (the ISR trains with the cell's seed either way).
    #[serde(default)]
    pub ime_seed: Option<u64>,
    /// Dwell augmentation ([`ImeNetConfig::dwell_ticks`]). Empty: off.
    #[serde(default)]
    pub dwell_ticks: Vec<usize>,
    /// λR of the release head's BCE.
    #[serde(default = "default_loss_release")]
    pub loss_release: f64,
    /// Weight of the release head's (rare) positive ticks in its BCE.
    #[serde(default = "default_release_pos_weight")]
    pub release_pos_weight: f64,
    /// When the episodes of a resumed IME checkpoint differ from the ones it was trained on
    /// (the expert-in-the-loop protocol adds labelled episodes every round), train the IME
    /// anew on all of them for the full step count instead of continuing the checkpoint. An
    /// interrupted call on the same episodes resumes either way. Default on: continuing
    /// under-fits the new labels (results/standard-sweep/README.md, session 10), and an IME
    /// step costs a few percent of an ISR step. `false`: continue, as the ISR does.
    #[serde(default = "default_true")]
    pub retrain_on_new_data: bool,
}

fn default_true() -> bool {
    true
}
fn default_release_window_s() -> f64 {
    ImeNetConfig::default().release_window_s
}
fn default_release_confirm_ticks() -> usize {
    ImeNetConfig::default().release_confirm_ticks
}
fn default_loss_release() -> f64 {
    ime::LossWeights::default().release
}
fn default_release_pos_weight() -> f64 {
    ime::LossWeights::default().release_pos_weight
}

impl ImeParams {
    /// Parse and validate `part` (`type = "ime"`): an error names the part's file and key.
    pub fn from_part(part: &PartConfig) -> hire_core::Result<Self> {
        let p: ImeParams = part.params()?;
        p.validate(part)?;
        Ok(p)
    }

    /// The IME settings of a method's parts: `None` without `[policy.executor]`; an error for
    /// an executor of another type (HIRE's method trains only the IME).
    pub fn from_parts(parts: &hire_core::method::Parts) -> hire_core::Result<Option<Self>> {
        match parts.get("executor") {
            None => Ok(None),
            Some(part) if part.type_name == EXECUTOR_TYPE => Self::from_part(part).map(Some),
            Some(part) => Err(part.error(format!(
                "`type = \"{}\"`: a reasoner of type `isr` (HIRE) trains the executor \
                 `type = \"{EXECUTOR_TYPE}\"`; remove `[policy.executor]` for a reasoner-only \
                 method",
                part.type_name
            ))),
        }
    }

    /// The ranges serde does not check, each error naming its key and the fix.
    pub fn validate(&self, part: &PartConfig) -> hire_core::Result<()> {
        if let Some(d) = self
            .cce_delays_s
            .iter()
            .find(|d| !(d.is_finite() && (0.0..=60.0).contains(*d)))
        {
            return Err(part.error(format!(
                "`cce_delays_s` holds {d}: expected seconds in [0, 60], e.g. cce_delays_s = \
                 [1.0, 2.0, 4.0]"
            )));
        }
        if let Some(s) = self.rho_scale.filter(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(part.error(format!(
                "`rho_scale = {s}`: expected a positive scale (m or rad), or leave it out to \
                 take the demonstrations' RMS"
            )));
        }
        for (key, v) in [
            ("loss_release", self.loss_release),
            ("release_pos_weight", self.release_pos_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(part.error(format!("`{key} = {v}`: expected a finite number ≥ 0")));
            }
        }
        if !(self.transition_boost.is_finite() && self.transition_boost >= 0.0) {
            return Err(part.error(format!(
                "`transition_boost = {}`: expected a number ≥ 0 (0 = uniform sampling)",
                self.transition_boost
            )));
        }
        // Sizes and release settings, before hours of ISR training (the manifold's transverse
        // dimension and the CCE width are only known then; any will do here).
        self.net_config(2, 128)
            .validate()
            .map_err(|e| part.error(e.to_string()))
    }

    /// The network config for a manifold with `transverse_dim` and a CCE of `cce_dim`; the
    /// progress scale is the default until the trainer sets it from the data.
    pub fn net_config(&self, transverse_dim: usize, cce_dim: usize) -> ImeNetConfig {
        ImeNetConfig {
            visual: self.visual,
            channels: self.cnn_channels,
            gru_hidden: self.gru_hidden,
            history_steps: self.history_steps,
            cce_dim,
            transverse_dim,
            rho_reference: self.rho_reference,
            dwell_ticks: self.dwell_ticks.clone(),
            release_head: self.release_head,
            release_window_s: self.release_window_s,
            release_confirm_ticks: self.release_confirm_ticks,
            ..ImeNetConfig::default()
        }
    }

    /// The executor's ablation switches.
    pub fn ablation(&self) -> ImeAblation {
        ImeAblation {
            no_cce: self.cce == CceMode::Zero,
            no_wrench_regulation: !self.wrench_regulation,
        }
    }

    /// The loss weights.
    pub fn loss_weights(&self) -> ime::LossWeights {
        ime::LossWeights {
            rho: self.loss_rho,
            delta_perp: self.loss_perp,
            wrench: self.loss_wrench,
            selection: self.loss_selection,
            release: self.loss_release,
            release_pos_weight: self.release_pos_weight,
        }
    }
}
