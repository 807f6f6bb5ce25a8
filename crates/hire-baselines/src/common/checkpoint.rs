//! Checkpoints of the baselines, in the training kit's layout ([`hire_core::train::checkpoint`]):
//! every file written atomically, the metadata last, every tensor checked on load.
//!
//! - A model checkpoint: `config.toml` ([`CheckpointMeta`]: model config, normalization,
//!   steps per training phase), `model.safetensors`, `optimizer-<phase>.safetensors`.
//! - A named network of a slow–fast baseline: `<name>.toml` ([`Meta`]: format, step, config,
//!   dataset statistics), `<name>.safetensors`, `<name>.optimizer.safetensors`.

use super::train::StepTrainer;
use crate::error::{Error, Result};
use candle_core::Var;
use candle_nn::VarMap;
use hire_core::train::{config_diff, named_vars, AdamW, Extra, Layout};
use hire_isr::NormStats;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Config file of a baseline checkpoint.
pub const CONFIG_FILE: &str = "config.toml";
/// Parameter file of a baseline checkpoint.
pub const MODEL_FILE: &str = "model.safetensors";
/// The files of a baseline model checkpoint.
const LAYOUT: Layout<'static> = Layout {
    meta: CONFIG_FILE,
    weights: MODEL_FILE,
};

/// The optimizer-state file of training phase `phase`.
pub fn optimizer_file(phase: &str) -> String {
    format!("optimizer-{phase}.safetensors")
}

/// What a baseline checkpoint's `config.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta<C> {
    /// Format tag, `hire-baselines/<method>/<version>`.
    pub format: String,
    /// The model config.
    pub model: C,
    /// Dataset normalization statistics.
    pub norm: NormStats,
    /// Steps taken per training phase (e.g. `vae`, `policy`).
    #[serde(default)]
    pub progress: BTreeMap<String, usize>,
}

/// Save parameters, optimizer states and `config.toml` (last) into `dir`, each atomically.
pub fn save_checkpoint<C: Serialize>(
    dir: &Path,
    meta: &CheckpointMeta<C>,
    varmap: &VarMap,
    optimizers: &[(&str, &StepTrainer)],
) -> Result<()> {
    let files: Vec<String> = optimizers.iter().map(|(p, _)| optimizer_file(p)).collect();
    let opts: Vec<(&str, &AdamW)> = files
        .iter()
        .zip(optimizers)
        .map(|(f, (_, t))| (f.as_str(), t.optimizer()))
        .collect();
    LAYOUT.save(dir, &named_vars(varmap), &opts, meta)?;
    Ok(())
}

/// Read `config.toml` of a baseline checkpoint, checking its format tag and (if given) that
/// its model config equals `expected`; a mismatch lists every differing key.
pub fn read_checkpoint<C: Serialize + DeserializeOwned + PartialEq>(
    dir: &Path,
    format: &str,
    expected: Option<&C>,
) -> Result<CheckpointMeta<C>> {
    let path = dir.join(CONFIG_FILE);
    let meta: CheckpointMeta<C> = LAYOUT
        .read_meta(dir, &format!("`{format}` checkpoint config"))?
        .ok_or_else(|| Error::from(hire_core::train::Error::not_found(&path)))?;
    if meta.format != format {
        return Err(Error::checkpoint(
            &path,
            format!("format `{}`, this method reads `{format}`", meta.format),
        ));
    }
    if let Some(exp) = expected {
        if exp != &meta.model {
            let d = config_diff("model", &meta.model, exp, &path)?;
            return Err(Error::checkpoint(
                &path,
                format!(
                    "model config does not match the method config: {} (delete the checkpoint dir to retrain)",
                    d.join("; ")
                ),
            ));
        }
    }
    Ok(meta)
}

/// Set every variable of `varmap` from `dir/model.safetensors`, checking names and shapes.
pub fn load_vars(varmap: &VarMap, dir: &Path) -> Result<()> {
    Ok(LAYOUT.load_weights(dir, &named_vars(varmap), Extra::Reject)?)
}

/// What a named network's `<name>.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Meta<C, S> {
    /// Format tag (`hire-baselines/<net>/1`).
    pub format: String,
    /// Optimizer steps taken.
    pub step: usize,
    /// The network config (must match on load/resume).
    pub config: C,
    /// Dataset statistics the network was trained with.
    pub stats: S,
}

/// The metadata file of network `name` under `dir`.
pub(crate) fn meta_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.toml"))
}

fn optimizer_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.optimizer.safetensors"))
}

/// Save network `name`'s weights (and optimizer moments), then its metadata, under `dir`.
pub(crate) fn save<C: Serialize, S: Serialize>(
    dir: &Path,
    name: &str,
    vars: &[(String, Var)],
    opt: Option<&AdamW>,
    meta: &Meta<C, S>,
) -> Result<()> {
    let (m, w, o) = (
        format!("{name}.toml"),
        format!("{name}.safetensors"),
        format!("{name}.optimizer.safetensors"),
    );
    let layout = Layout {
        meta: &m,
        weights: &w,
    };
    let opts: Vec<(&str, &AdamW)> = opt.map(|x| (o.as_str(), x)).into_iter().collect();
    layout.save(dir, vars, &opts, meta)?;
    Ok(())
}

/// The metadata of network `name` under `dir`, `None` if there is none yet.
pub(crate) fn read_meta<C: DeserializeOwned, S: DeserializeOwned>(
    dir: &Path,
    name: &str,
    format: &str,
) -> Result<Option<Meta<C, S>>> {
    let (m, w) = (format!("{name}.toml"), format!("{name}.safetensors"));
    let layout = Layout {
        meta: &m,
        weights: &w,
    };
    let Some(meta) =
        layout.read_meta::<Meta<C, S>>(dir, "checkpoint metadata (corrupt or foreign)")?
    else {
        return Ok(None);
    };
    if meta.format != format {
        return Err(Error::checkpoint(
            meta_path(dir, name),
            format!("format `{}`, this build reads `{format}`", meta.format),
        ));
    }
    Ok(Some(meta))
}

/// Error unless the stored config equals the expected one; the message lists what differs.
pub(crate) fn check_config<C: Serialize + PartialEq>(
    stored: &C,
    expected: &C,
    path: &Path,
) -> Result<()> {
    if stored == expected {
        return Ok(());
    }
    let diff = config_diff("config", stored, expected, path)?;
    Err(Error::checkpoint(
        path,
        format!(
            "network config does not match: {}; delete the checkpoint to retrain, or use the \
             config it was trained with",
            if diff.is_empty() {
                "the sizes differ".to_string()
            } else {
                diff.join("; ")
            }
        ),
    ))
}

/// Load the weights of network `name` into `vars` (every name present, every shape equal).
pub(crate) fn load_weights(dir: &Path, name: &str, vars: &[(String, Var)]) -> Result<()> {
    let path = dir.join(format!("{name}.safetensors"));
    Ok(hire_core::train::load_vars(&path, vars, Extra::Ignore)?)
}

/// Restore the optimizer moments of network `name`.
pub(crate) fn load_optimizer(dir: &Path, name: &str, opt: &mut AdamW) -> Result<()> {
    Ok(opt.load(&optimizer_path(dir, name))?)
}
