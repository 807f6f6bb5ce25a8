//! Checkpoints: a directory with `config.toml` (model config, normalization stats, training
//! state), `model.safetensors` (parameters, keys = `vb.pp` paths) and, when saved by the
//! trainer, `optimizer.safetensors` (AdamW moments). Every file is written to a temporary
//! name and renamed into place (atomic on one filesystem); `config.toml` is written last.
//!
//! Loading checks the stored config against an expected one (if given) and every tensor's
//! name and shape against the model the config builds; a mismatch names the file and what
//! failed.

use crate::model::{IsrConfig, IsrModel, NormStats};
use crate::train::TrainConfig;
use crate::{Error, Result};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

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

/// Write `bytes` to `path` atomically (temporary file in the same directory, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_path(path);
    std::fs::write(&tmp, bytes).map_err(|source| Error::Io {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn tmp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Save named tensors as safetensors, atomically.
pub fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    let tmp = tmp_path(path);
    candle_core::safetensors::save(tensors, &tmp)
        .map_err(|e| Error::checkpoint(path, format!("cannot write tensors: {e}")))?;
    std::fs::rename(&tmp, path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Save a model (and optionally training state and optimizer tensors) into directory `dir`.
pub fn save(
    dir: &Path,
    model: &IsrModel,
    train: Option<TrainState>,
    optimizer: Option<&HashMap<String, Tensor>>,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let tensors: HashMap<String, Tensor> = crate::nn::named_vars(model.varmap())
        .into_iter()
        .map(|(k, v)| (k, v.as_tensor().clone()))
        .collect();
    save_tensors(&dir.join(MODEL_FILE), &tensors)?;
    if let Some(opt) = optimizer {
        save_tensors(&dir.join(OPTIMIZER_FILE), opt)?;
    }
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        model: model.config().clone(),
        norm: model.norm().clone(),
        train,
    };
    let text = toml::to_string(&meta)
        .map_err(|e| Error::checkpoint(dir, format!("cannot serialize config: {e}")))?;
    write_atomic(&dir.join(CONFIG_FILE), text.as_bytes())
}

/// Read `config.toml` of a checkpoint directory.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
        path: path.clone(),
        source,
    })?;
    let meta: CheckpointMeta = toml::from_str(&text)
        .map_err(|e| Error::checkpoint(&path, format!("not a valid ISR checkpoint config: {e}")))?;
    if meta.format != FORMAT {
        return Err(Error::checkpoint(
            &path,
            format!("format `{}`, this build reads `{FORMAT}`", meta.format),
        ));
    }
    Ok(meta)
}

/// Differences between two TOML values, as `key: a vs b` lines.
pub fn toml_diff(prefix: &str, a: &toml::Value, b: &toml::Value, out: &mut Vec<String>) {
    match (a, b) {
        (toml::Value::Table(ta), toml::Value::Table(tb)) => {
            let mut keys: Vec<&String> = ta.keys().chain(tb.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match (ta.get(k), tb.get(k)) {
                    (Some(x), Some(y)) => toml_diff(&p, x, y, out),
                    (Some(x), None) => out.push(format!(
                        "`{p}`: checkpoint has {x}, expected config has no such key"
                    )),
                    (None, Some(y)) => {
                        out.push(format!("`{p}`: checkpoint has no such key, expected {y}"))
                    }
                    (None, None) => {}
                }
            }
        }
        _ if a != b => out.push(format!("`{prefix}`: checkpoint has {a}, expected {b}")),
        _ => {}
    }
}

/// Load a model from checkpoint directory `dir`. With `expected`, the stored model config
/// must equal it (the initialization `seed` excepted: it does not change what the weights
/// mean); otherwise the error lists every differing key.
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
            ..exp.clone()
        };
        if exp != &meta.model {
            let a = toml::Value::try_from(&meta.model)
                .map_err(|e| Error::checkpoint(&cfg_path, e.to_string()))?;
            let b = toml::Value::try_from(exp)
                .map_err(|e| Error::checkpoint(&cfg_path, e.to_string()))?;
            let mut d = Vec::new();
            toml_diff("model", &a, &b, &mut d);
            return Err(Error::checkpoint(
                &cfg_path,
                format!(
                    "model config does not match the expected one: {}",
                    d.join("; ")
                ),
            ));
        }
    }
    let model = IsrModel::build(
        &meta.model,
        &meta.norm,
        device,
        &cfg_path.display().to_string(),
    )?;
    let path = dir.join(MODEL_FILE);
    let mut file = candle_core::safetensors::load(&path, device)
        .map_err(|e| Error::checkpoint(&path, format!("cannot read tensors: {e}")))?;
    for (name, var) in crate::nn::named_vars(model.varmap()) {
        let t = file.remove(&name).ok_or_else(|| {
            Error::checkpoint(
                &path,
                format!(
                    "tensor `{name}` is missing: the file was written by a different model config"
                ),
            )
        })?;
        if t.dims() != var.dims() {
            return Err(Error::checkpoint(
                &path,
                format!(
                    "tensor `{name}` has shape {:?} in the file, the config in {} builds {:?}",
                    t.dims(),
                    cfg_path.display(),
                    var.dims()
                ),
            ));
        }
        var.set(&t.to_dtype(var.dtype())?)?;
    }
    if let Some(extra) = file.keys().min() {
        return Err(Error::checkpoint(
            &path,
            format!("unexpected tensor `{extra}` ({} extra): the file was written by a different model config", file.len()),
        ));
    }
    Ok((model, meta))
}
