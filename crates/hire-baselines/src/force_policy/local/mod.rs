//! Force Policy's local policy: network, targets, batches, and the 50 Hz executor.
//!
//! Shapes (batch `B`, history `M = history_s · history_hz`):
//! - wrench history `[B, M, 7]`: per step the 6-axis wrench (TCP frame) min–max normalized to
//!   `[−1, 1]` by the dataset's per-axis range, and a validity flag (0 before the episode);
//! - proprioception `[B, 7]`: TCP motion since contact entry (translation / `pos_scale`,
//!   rotation vector / `rot_scale`, entry TCP frame) and the gripper opening;
//! - global context `[B, cce_dim]`: the global policy's embedding latched at contact onset;
//! - outputs: pose chunk `[B, chunk, 6]` (targets relative to the measured TCP, TCP frame,
//!   scaled), `W_ref [B, 6]` (interaction frame, / force or moment scale), interaction frame
//!   `[B, 6]` (6-D rotation relative to the TCP), selection logits `[B, 6]`, gripper `[B, 1]`.
//!
//! Network: GRU over the history → `[h, proprio]` → Linear → FiLM by the context → ReLU →
//! Linear → ReLU → heads. Loss: `MSE(pose) + MSE(W) + MSE(frame) + BCE(S) + MSE(gripper)`.

use super::frame::{interaction_frame_target, rot_from_6d, rot_to_6d};
use crate::common::nets::{sigmoid, GruCell};
use crate::error::{Error, Result};
use candle_core::{Device, Module, Tensor};
use candle_nn::VarBuilder;
use hire_core::dataset::Episode;
use hire_core::{
    Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput, ExecutorOutput, HybridCommand,
    Instant, Pose, RobotState, WrenchLog,
};
use hire_isr::nn::{linear, Linear};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

mod config;
mod data;
mod executor;
mod model;

pub use config::*;
pub use data::*;
pub use executor::*;
pub use model::*;
