//! Checkpoints: a directory with a TOML metadata file (configs, step counts, statistics),
//! a safetensors file of the named parameters and, for resume, one safetensors file of AdamW
//! moments per optimizer. Every file is written atomically ([`super::atomic`]); the metadata
//! last, so a directory whose metadata exists is whole.
//!
//! Loading checks every tensor's name and shape against the variables the config builds; a
//! mismatch names the file and what failed.

use super::atomic::{commit, tmp_path, write_atomic};
use super::{AdamW, Error, Result};
use candle_core::{Device, Tensor, Var};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;

/// Save named tensors as safetensors, atomically.
pub fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    let tmp = tmp_path(path);
    if let Err(e) = candle_core::safetensors::save(tensors, &tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::checkpoint(
            path,
            format!("cannot write tensors: {e}"),
        ));
    }
    commit(&tmp, path)
}

/// Save the current values of `vars` as safetensors (keys = names), atomically.
pub fn save_vars(path: &Path, vars: &[(String, Var)]) -> Result<()> {
    let tensors: HashMap<String, Tensor> = vars
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect();
    save_tensors(path, &tensors)
}

/// What to do with tensors of a file that no variable asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Extra {
    /// An error: the file was written by a different model config.
    Reject,
    /// Ignore them (the variables are a part of what was saved).
    Ignore,
}

/// Set every variable of `vars` from the safetensors file `path`: every name present, every
/// shape equal.
pub fn load_vars(path: &Path, vars: &[(String, Var)], extra: Extra) -> Result<()> {
    let mut file = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| {
        Error::checkpoint(
            path,
            format!("cannot load tensors (missing or corrupt file): {e}"),
        )
    })?;
    for (name, var) in vars {
        let t = file.remove(name).ok_or_else(|| {
            Error::checkpoint(
                path,
                format!(
                    "tensor `{name}` is missing: the file was written by a different model config"
                ),
            )
        })?;
        if t.dims() != var.dims() {
            return Err(Error::checkpoint(
                path,
                format!(
                    "tensor `{name}` has shape {:?} in the file, the model config builds {:?}",
                    t.dims(),
                    var.dims()
                ),
            ));
        }
        var.set(&t.to_device(var.device())?.to_dtype(var.dtype())?)?;
    }
    if extra == Extra::Reject {
        if let Some(name) = file.keys().min() {
            return Err(Error::checkpoint(
                path,
                format!(
                    "unexpected tensor `{name}` ({} extra): the file was written by a different \
                     model config",
                    file.len()
                ),
            ));
        }
    }
    Ok(())
}

/// Differences between two TOML values, as `` `key`: checkpoint has a, expected b `` lines.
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

/// The keys (under `prefix`) where a stored config differs from the expected one; empty when
/// they serialize alike. `path` names the file in the error when one cannot be serialized.
pub fn config_diff<C: Serialize>(
    prefix: &str,
    stored: &C,
    expected: &C,
    path: &Path,
) -> Result<Vec<String>> {
    let value = |c: &C| {
        toml::Value::try_from(c).map_err(|e| Error::checkpoint(path, format!("config: {e}")))
    };
    let mut out = Vec::new();
    toml_diff(prefix, &value(stored)?, &value(expected)?, &mut out);
    Ok(out)
}

/// The file names of one checkpoint inside its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout<'a> {
    /// The TOML metadata file.
    pub meta: &'a str,
    /// The parameter file.
    pub weights: &'a str,
}

impl Layout<'_> {
    /// Whether `dir` holds a whole checkpoint of this layout (its metadata is written last).
    pub fn exists(&self, dir: &Path) -> bool {
        dir.join(self.meta).exists()
    }

    /// Save `vars`, then each optimizer's moments under its file name, then `meta` (last),
    /// each atomically, into `dir` (created if missing).
    pub fn save<M: Serialize>(
        &self,
        dir: &Path,
        vars: &[(String, Var)],
        optimizers: &[(&str, &AdamW)],
        meta: &M,
    ) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        save_vars(&dir.join(self.weights), vars)?;
        for (file, opt) in optimizers {
            opt.save(&dir.join(file))?;
        }
        let path = dir.join(self.meta);
        let text = toml::to_string(meta)
            .map_err(|e| Error::checkpoint(&path, format!("cannot serialize: {e}")))?;
        write_atomic(&path, text.as_bytes())
    }

    /// The metadata of the checkpoint in `dir`, `None` when there is none yet; `what` says
    /// what the file should be, for the error when it is not.
    pub fn read_meta<M: DeserializeOwned>(&self, dir: &Path, what: &str) -> Result<Option<M>> {
        let path = dir.join(self.meta);
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        toml::from_str(&text)
            .map(Some)
            .map_err(|e| Error::checkpoint(&path, format!("not a valid {what}: {e}")))
    }

    /// Set `vars` from the parameter file in `dir`.
    pub fn load_weights(&self, dir: &Path, vars: &[(String, Var)], extra: Extra) -> Result<()> {
        load_vars(&dir.join(self.weights), vars, extra)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::DType;

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct Meta {
        step: usize,
        width: usize,
    }

    const L: Layout<'static> = Layout {
        meta: "m.toml",
        weights: "m.safetensors",
    };

    #[test]
    fn save_then_load_restores_every_tensor_and_checks_names_and_shapes() {
        let dev = Device::Cpu;
        let dir = tempfile::tempdir().unwrap();
        let a = Var::from_vec(vec![1.0f32, 2.0], 2, &dev).unwrap();
        let b = Var::from_vec(vec![3.0f32], 1, &dev).unwrap();
        let vars = vec![("a".to_string(), a), ("b".to_string(), b)];
        let opt = AdamW::new(vars.clone(), 0.0, super::super::DecayFilter::All).unwrap();
        assert!(!L.exists(dir.path()));
        let meta = Meta { step: 3, width: 2 };
        L.save(dir.path(), &vars, &[("m.opt.safetensors", &opt)], &meta)
            .unwrap();
        assert!(L.exists(dir.path()) && dir.path().join("m.opt.safetensors").exists());
        assert_eq!(L.read_meta::<Meta>(dir.path(), "meta").unwrap(), Some(meta));
        let a2 = Var::zeros(2, DType::F32, &dev).unwrap();
        let b2 = Var::zeros(1, DType::F32, &dev).unwrap();
        let vars2 = vec![("a".to_string(), a2.clone()), ("b".to_string(), b2)];
        L.load_weights(dir.path(), &vars2, Extra::Reject).unwrap();
        assert_eq!(a2.as_tensor().to_vec1::<f32>().unwrap(), vec![1.0, 2.0]);
        // A part of the saved variables: rejected unless extras are ignored.
        let part = &vars2[..1];
        let err = L.load_weights(dir.path(), part, Extra::Reject).unwrap_err();
        assert!(err.to_string().contains("unexpected tensor `b`"), "{err}");
        L.load_weights(dir.path(), part, Extra::Ignore).unwrap();
        let wrong = vec![("a".to_string(), Var::zeros(3, DType::F32, &dev).unwrap())];
        let err = L
            .load_weights(dir.path(), &wrong, Extra::Ignore)
            .unwrap_err();
        assert!(err.to_string().contains("has shape [2]"), "{err}");
        let missing = vec![("c".to_string(), Var::zeros(1, DType::F32, &dev).unwrap())];
        let err = L
            .load_weights(dir.path(), &missing, Extra::Ignore)
            .unwrap_err();
        assert!(err.to_string().contains("`c` is missing"), "{err}");
    }

    #[test]
    fn config_diff_names_every_differing_key() {
        let p = Path::new("x.toml");
        let d = config_diff(
            "model",
            &Meta { step: 1, width: 2 },
            &Meta { step: 1, width: 4 },
            p,
        )
        .unwrap();
        assert_eq!(
            d,
            vec!["`model.width`: checkpoint has 2, expected 4".to_string()]
        );
        let same = config_diff(
            "model",
            &Meta { step: 1, width: 2 },
            &Meta { step: 1, width: 2 },
            p,
        );
        assert!(same.unwrap().is_empty());
    }
}
