//! IME checkpoints: `ime.safetensors` (weights), `ime.toml` (network config, training step)
//! and `ime.optimizer.safetensors` (AdamW moments, for resume), in the training kit's layout
//! ([`hire_core::train::checkpoint`]): each written atomically, `ime.toml` last. Loading checks
//! the stored config against the expected one and names what differs.

use super::config::ImeNetConfig;
use super::NetError;
use candle_nn::VarMap;
use hire_core::train::{config_diff, named_vars, Extra, Layout};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Weights file name inside a checkpoint directory.
pub const WEIGHTS: &str = "ime.safetensors";
/// Metadata file name inside a checkpoint directory.
pub const META: &str = "ime.toml";
/// Optimizer-state file name inside a checkpoint directory.
pub const OPTIMIZER: &str = "ime.optimizer.safetensors";
/// The files of an IME checkpoint.
pub const LAYOUT: Layout<'static> = Layout {
    meta: META,
    weights: WEIGHTS,
};

/// What is stored beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// Format version (bump on incompatible change).
    pub format: u32,
    /// Optimizer steps done.
    pub step: usize,
    /// The network config the weights belong to.
    pub net: ImeNetConfig,
    /// Fingerprint of the training set ([`super::ImeTrainConfig::data`]); absent in
    /// checkpoints written without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<String>,
}

fn ck_err(path: &Path, message: impl Into<String>) -> NetError {
    NetError::Checkpoint {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Save weights and metadata into `dir` (created if missing).
pub fn save(dir: &Path, varmap: &VarMap, meta: &CheckpointMeta) -> Result<(), NetError> {
    Ok(LAYOUT.save(dir, &named_vars(varmap), &[], meta)?)
}

/// Read the metadata of a checkpoint.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, NetError> {
    LAYOUT
        .read_meta(dir, "IME checkpoint metadata")?
        .ok_or_else(|| ck_err(&dir.join(META), "cannot read: the file does not exist"))
}

/// Load weights into `varmap` (whose variables must already exist, i.e. the network was built
/// on it), after checking that the stored config equals `expected` when given.
pub fn load(
    dir: &Path,
    varmap: &mut VarMap,
    expected: Option<&ImeNetConfig>,
) -> Result<CheckpointMeta, NetError> {
    let meta = read_meta(dir)?;
    let path = dir.join(META);
    if let Some(exp) = expected {
        if &meta.net != exp {
            let diff = config_diff("net", &meta.net, exp, &path)?;
            return Err(ck_err(
                &path,
                format!(
                    "network config does not match: {}; train a new checkpoint or use the \
                     config it was trained with",
                    diff.join("; ")
                ),
            ));
        }
    }
    LAYOUT.load_weights(dir, &named_vars(varmap), Extra::Reject)?;
    Ok(meta)
}
