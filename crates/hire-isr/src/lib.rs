//! `hire-isr`: HIRE's Interaction-State Reasoner (ISR) on candle — the slow (5 Hz),
//! history-conditioned pathway that turns camera views, the instruction, the robot state and
//! the *ordered* wrench history into a flow-matching action chunk and a Cross-Rate Context
//! Embedding (CCE).
//!
//! # How it works
//! 1. [`resample`]: the causal window (20 s) of the 100 Hz wrench stream → 25 Hz bins by
//!    peak-preserving pooling (`peak-preserving`; also `mean`, `decimate`, and the
//!    `shuffled` ablation), with a validity mask.
//! 2. [`encoder`]: separate force/moment normalization, log-spaced sinusoidal time encoding,
//!    causal temporal convolution, Force Perceiver (K = 8 masked cross-attention queries,
//!    FFN(LN), `W_O`) → K force-event tokens (`force-perceiver`; also `current-wrench`, `none`).
//! 3. [`backbone`]: patch, word and state tokens plus the force tokens → a transformer
//!    prefix ([`backbone::Backbone`] trait, default `small-transformer`); CCE = masked mean.
//! 4. [`expert`]: π0-style flow-matching action expert over the prefix keys/values (computed
//!    once per decision), 10 Euler steps → H = 10 actions of 7 values.
//! 5. [`model`]: the loss `L_flow + λ_F L_forecast` with the future-wrench forecast head;
//!    [`train`]: AdamW, schedule, clipping, checkpoints ([`checkpoint`]) with resume;
//!    [`reasoner`]: the [`hire_core::Reasoner`] implementation and decision evaluation.
//!
//! Units: N, N·m (TCP frame) for wrenches; m and rad (world frame) for actions; s for time.

pub mod backbone;
pub mod checkpoint;
pub mod data;
pub mod encoder;
pub mod error;
pub mod expert;
pub mod fused;
pub mod model;
pub mod nn;
pub mod perf;
pub mod reasoner;
pub mod resample;
pub mod synthetic;
pub mod train;

pub use backbone::{Backbone, BackbonePlugin, ObsConfig, SmallTransformer};
pub use data::IsrDataset;
pub use encoder::{CurrentWrench, ForcePerceiver, ForcePerceiverParams, NoHistory};
pub use error::{Error, Result};
pub use model::{forecast_loss, IsrConfig, IsrModel, NormStats};
pub use reasoner::{evaluate_decisions, DecisionReport, IsrReasoner};
pub use resample::{Decimate, MeanPool, PeakPreserving, Shuffled};
pub use train::{TrainConfig, Trainer};

#[doc(hidden)]
pub use hire_core::__private::inventory as __inventory;

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
