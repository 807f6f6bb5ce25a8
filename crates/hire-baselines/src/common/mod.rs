//! Shared machinery of the baselines, on the training kit ([`hire_core::train`]):
//!
//! - [`backbone`]: the reasoner keys every ISR-backbone baseline shares, their mapping onto
//!   [`hire_isr::IsrConfig`], the budget as a [`hire_isr::TrainConfig`], ISR-model training
//!   with resume;
//! - [`flow`]: flow-matching helpers on the ISR's action expert, action and wrench decoding;
//! - [`train`]: [`StepTrainer`] for baselines with their own networks, and the
//!   train-or-resume loop of one network of a slow–fast baseline;
//! - [`checkpoint`]: model checkpoints and named-network checkpoints;
//! - [`flow_model`]: the start of a flow model's structure, its checkpoint load and the flow
//!   reasoner's resampling and noise (`fm-vla`, `forcevla`);
//! - [`nets`]: parts of the slow–fast baselines (`rdp`, `force-policy`): a GRU cell, wrench
//!   scales, chunk interpolation, the step split, hybrid executor parts.
//!
//! Units: wrenches N, N·m (TCP frame); actions relative to the current TCP pose (m, rad, world
//! frame) and the gripper opening (0..1); time in s.

pub mod backbone;
pub mod checkpoint;
#[cfg(test)]
pub(crate) mod fixtures;
pub mod flow;
pub mod flow_model;
pub mod nets;
pub mod train;

pub use backbone::{
    base_isr_config, force_free_prefix, load_isr_reasoner, need_samples, reasoner_and_executor,
    reasoner_part, split_params, table, table_of, train_config, train_isr_model, validated,
    BackboneParams, BACKBONE_KEYS, BACKBONE_SIZE_KEYS, ISR_DIR,
};
pub use checkpoint::{
    load_vars, optimizer_file, read_checkpoint, save_checkpoint, CheckpointMeta, CONFIG_FILE,
    MODEL_FILE,
};
pub use flow::{
    decision_inputs, decision_noise, decision_output, flow_loss, flow_noise, newest_wrench,
    normalize_wrench,
};
pub use flow_model::{load_model, FlowSampler, ModelStart};
pub use nets::{hybrid_parts, TrainLog};
pub use train::{vars_with_prefix, StepRecord, StepTrainer};
