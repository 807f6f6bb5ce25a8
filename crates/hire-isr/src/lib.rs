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
//! 6. [`synthetic`]: small aliased episodes for tests; [`perf`]: benchmark fixtures.
//!
//! Units: N, N·m (TCP frame) for wrenches; m and rad (world frame) for actions; s for time.
//! A chunk starts at `t0 = obs.t` with actions `expert.chunk_dt_s` apart: action `k` is
//! commanded at `t0 + k·dt` ([`hire_core::ActionChunk::sample`]), exactly as the recorded
//! target chunks were executed when the demonstrations ran. (The `hire-sim` expert fills
//! action `k` from its plan at `t + (k + 1)·dt`, so it runs one `dt` ahead of its plan; a
//! reasoner that shifted its chunk by that `dt` would lose `dt` of motion every decision.)
//!
//! # Quick start
//! ```no_run
//! use hire_isr::{IsrConfig, IsrDataset, IsrModel, IsrReasoner, TrainConfig, Trainer};
//! # fn episodes() -> Vec<hire_core::dataset::Episode> { vec![] }
//! let data = IsrDataset::new(episodes());            // hire_core::dataset::Episode
//! let cfg = IsrConfig::default();                     // default sizes (docs/architecture.md#default-sizes)
//! let model = IsrModel::new(&cfg, &data.stats(&cfg), &candle_core::Device::Cpu)?;
//! let mut trainer = Trainer::new(model, TrainConfig::default())?;
//! trainer.train(&data, Some(std::path::Path::new("runs/isr")))?;   // checkpoints + resume
//! let mut reasoner = IsrReasoner::load("runs/isr".as_ref(), Some(&cfg), &candle_core::Device::Cpu, 0)?;
//! let report = hire_isr::evaluate_decisions(&mut reasoner, &data)?; // balanced accuracy
//! # Ok::<(), hire_isr::Error>(())
//! ```
//!
//! # Performance notes (candle 0.11 CPU)
//! Our layers avoid candle's slow paths: weights stored `[in, out]` (a transposed-weight
//! matmul is 2–4× slower at these sizes), and LayerNorm, GELU, softmax and the causal-conv
//! im2col are fused kernels with backward passes ([`fused`]). On a shared 2-core machine set
//! `CANDLE_NUM_THREADS=1` (candle's elementwise barrier pool spins and halved training
//! throughput) and `RAYON_NUM_THREADS=1` for batch-1 decisions; the benchmark
//! (`examples/isr_perf.rs`, `bench/reference/compare.sh`) does this.

pub mod backbone;
pub mod checkpoint;
pub mod data;
pub mod encoder;
pub mod error;
pub mod expert;
pub mod fused;
pub mod keypoints;
pub mod model;
pub mod nn;
pub mod params;
pub mod perf;
pub mod reasoner;
pub mod resample;
pub mod residual;
pub mod synthetic;
pub mod train;

pub use backbone::{Backbone, BackbonePlugin, ObsConfig, SmallTransformer};
pub use data::IsrDataset;
pub use encoder::{CurrentWrench, ForcePerceiver, ForcePerceiverParams, NoHistory};
pub use error::{Error, Result};
pub use model::{contact_loss, forecast_loss, ContactConfig, IsrConfig, IsrModel, NormStats};
pub use reasoner::{evaluate_decisions, DecisionReport, IsrReasoner};
pub use resample::{Decimate, MeanPool, PeakPreserving, Shuffled};
pub use train::{TrainConfig, Trainer};

#[doc(hidden)]
pub use hire_core::__private::inventory as __inventory;

/// Referenced by `hire_bench::link_plugins` so this crate's plugin registrations are linked in.
pub fn link() {}
