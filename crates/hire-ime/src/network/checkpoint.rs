//! IME checkpoints: `ime.safetensors` (weights) + `ime.toml` (network config, training step),
//! each written to a temporary file and renamed, so a crash never leaves a half-written file.
//! Loading checks the stored config against the expected one and names what differs.

use super::config::ImeNetConfig;
use super::NetError;
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Weights file name inside a checkpoint directory.
pub const WEIGHTS: &str = "ime.safetensors";
/// Metadata file name inside a checkpoint directory.
pub const META: &str = "ime.toml";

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
}

/// Write `bytes` to `path` atomically (temp file in the same directory + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("file"),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

fn ck_err(path: &Path, message: impl Into<String>) -> NetError {
    NetError::Checkpoint {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Save weights and metadata into `dir` (created if missing).
pub fn save(dir: &Path, varmap: &VarMap, meta: &CheckpointMeta) -> Result<(), NetError> {
    std::fs::create_dir_all(dir).map_err(|e| ck_err(dir, format!("cannot create: {e}")))?;
    let weights = dir.join(WEIGHTS);
    let tmp = dir.join(format!(".{WEIGHTS}.tmp-{}", std::process::id()));
    varmap
        .save(&tmp)
        .map_err(|e| ck_err(&weights, format!("cannot write weights: {e}")))?;
    std::fs::rename(&tmp, &weights).map_err(|e| ck_err(&weights, format!("rename: {e}")))?;
    let text = toml::to_string(meta).map_err(|e| ck_err(dir, format!("serialize: {e}")))?;
    write_atomic(&dir.join(META), text.as_bytes())
        .map_err(|e| ck_err(&dir.join(META), format!("cannot write: {e}")))
}

/// Read the metadata of a checkpoint.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, NetError> {
    let p = dir.join(META);
    let text = std::fs::read_to_string(&p).map_err(|e| ck_err(&p, format!("cannot read: {e}")))?;
    toml::from_str(&text).map_err(|e| ck_err(&p, format!("corrupt metadata: {e}")))
}

/// Load weights into `varmap` (whose variables must already exist, i.e. the network was built
/// on it), after checking that the stored config equals `expected` when given.
pub fn load(
    dir: &Path,
    varmap: &mut VarMap,
    expected: Option<&ImeNetConfig>,
) -> Result<CheckpointMeta, NetError> {
    let meta = read_meta(dir)?;
    if let Some(exp) = expected {
        if &meta.net != exp {
            let a = toml::to_string(&meta.net).unwrap_or_default();
            let b = toml::to_string(exp).unwrap_or_default();
            let diff: Vec<String> = a
                .lines()
                .zip(b.lines())
                .filter(|(x, y)| x != y)
                .map(|(x, y)| format!("checkpoint has `{x}`, config asks for `{y}`"))
                .collect();
            return Err(ck_err(
                &dir.join(META),
                format!(
                    "network config does not match: {}; train a new checkpoint or use the \
                     config it was trained with",
                    diff.join("; ")
                ),
            ));
        }
    }
    let w: PathBuf = dir.join(WEIGHTS);
    varmap
        .load(&w)
        .map_err(|e| ck_err(&w, format!("cannot load weights: {e}")))?;
    Ok(meta)
}
