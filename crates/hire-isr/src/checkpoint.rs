//! Checkpoints: a directory with `config.toml` (model config, normalization stats, training
//! state), `model.safetensors` (parameters, keys = `vb.pp` paths) and, when saved by the
//! trainer, `optimizer.safetensors` (AdamW moments), in the training kit's layout
//! ([`hire_core::train::checkpoint`]): every file written atomically, `config.toml` last.
//!
//! Loading checks the stored config against an expected one (if given) and every tensor's
//! name and shape against the model the config builds; a mismatch names the file and what
//! failed.

use crate::expert::ExpertConfig;
use crate::model::{IsrConfig, IsrModel, NormStats};
use crate::train::TrainConfig;
use crate::{Error, Result};
use candle_core::Device;
use hire_core::train::{config_diff, AdamW, Extra, Layout};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `format` tag of checkpoints this crate writes.
pub const FORMAT: &str = "hire-isr-checkpoint/1";
/// Config file name inside a checkpoint directory.
pub const CONFIG_FILE: &str = "config.toml";
/// Parameter file name.
pub const MODEL_FILE: &str = "model.safetensors";
/// Optimizer-state file name.
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";

/// Training progress stored with a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainState {
    /// Optimizer steps taken.
    pub step: usize,
    /// The training config.
    pub config: TrainConfig,
}

/// What `config.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// [`FORMAT`].
    pub format: String,
    /// The model config.
    pub model: IsrConfig,
    /// Dataset normalization statistics.
    pub norm: NormStats,
    /// Training state, if saved by the trainer.
    pub train: Option<TrainState>,
}

pub use hire_core::train::checkpoint::toml_diff;
pub use hire_core::train::{save_tensors, write_atomic};

/// The files of an ISR checkpoint.
pub const LAYOUT: Layout<'static> = Layout {
    meta: CONFIG_FILE,
    weights: MODEL_FILE,
};

/// Save a model (and optionally training state and optimizer tensors) into directory `dir`.
pub fn save(
    dir: &Path,
    model: &IsrModel,
    train: Option<TrainState>,
    optimizer: Option<&AdamW>,
) -> Result<()> {
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        model: model.config().clone(),
        norm: model.norm().clone(),
        train,
    };
    let opts: Vec<(&str, &AdamW)> = optimizer.map(|o| (OPTIMIZER_FILE, o)).into_iter().collect();
    LAYOUT.save(dir, &crate::nn::named_vars(model.varmap()), &opts, &meta)?;
    Ok(())
}

/// Read `config.toml` of a checkpoint directory.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta> {
    let path = dir.join(CONFIG_FILE);
    let meta: CheckpointMeta = LAYOUT
        .read_meta(dir, "ISR checkpoint config")?
        .ok_or_else(|| Error::from(hire_core::train::Error::not_found(&path)))?;
    if meta.format != FORMAT {
        return Err(Error::checkpoint(
            &path,
            format!("format `{}`, this build reads `{FORMAT}`", meta.format),
        ));
    }
    Ok(meta)
}

/// Load a model from checkpoint directory `dir`. With `expected`, the stored model config
/// must equal it (the initialization `seed` and the inference noise scale excepted: they do
/// not change what the weights mean; the model takes the expected noise scale); otherwise the
/// error lists every differing key.
pub fn load(
    dir: &Path,
    expected: Option<&IsrConfig>,
    device: &Device,
) -> Result<(IsrModel, CheckpointMeta)> {
    let meta = read_meta(dir)?;
    let cfg_path = dir.join(CONFIG_FILE);
    if let Some(exp) = expected {
        let exp = &IsrConfig {
            seed: meta.model.seed,
            expert: ExpertConfig {
                noise_scale: meta.model.expert.noise_scale,
                ..exp.expert.clone()
            },
            ..exp.clone()
        };
        if exp != &meta.model {
            let d = config_diff("model", &meta.model, exp, &cfg_path)?;
            return Err(Error::checkpoint(
                &cfg_path,
                format!(
                    "model config does not match the expected one: {}",
                    d.join("; ")
                ),
            ));
        }
    }
    // Inference settings come from the expected config, the weights' meaning from the stored.
    let built = match expected {
        Some(exp) => IsrConfig {
            expert: ExpertConfig {
                noise_scale: exp.expert.noise_scale,
                ..meta.model.expert.clone()
            },
            ..meta.model.clone()
        },
        None => meta.model.clone(),
    };
    let model = IsrModel::build(&built, &meta.norm, device, &cfg_path.display().to_string())?;
    LAYOUT.load_weights(dir, &crate::nn::named_vars(model.varmap()), Extra::Reject)?;
    Ok((model, meta))
}
