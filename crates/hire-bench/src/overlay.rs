//! `--sim-overlay FILE.toml`: evaluate trained policies on task layouts they never trained on.
//!
//! The file is a [`hire_sim::SceneOverlay`] (keys and ranges: docs/tasks.md#sim-overlays); its
//! stem names it. An overlay changes the *evaluation* distribution only: the rollouts and the
//! held-out decision episodes of a cell run on the overlaid scenes, while demos and training
//! stay on the training distribution, so an overlay run reuses the checkpoints of the plain
//! run. Overlay cells carry the name in their id (`<variant>__<task>__s<seed>__<name>`), their
//! provenance records name and hash, and an output dir holds one overlay (or none) only.
//!
//! ```
//! # let dir = tempfile::tempdir().unwrap();
//! # let path = dir.path().join("latch-wide.toml");
//! std::fs::write(&path, "[latch]\narm_length = 0.05\n").unwrap();
//! let o = hire_bench::overlay::SimOverlay::load(&path).unwrap();
//! assert_eq!(o.name, "latch-wide");
//! assert_eq!(o.stamp().hash, o.scene.hash());
//! ```

use crate::{Error, Result};
use hire_sim::SceneOverlay;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A loaded, validated overlay file.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOverlay {
    /// The file stem (letters, digits, `-`, `_`): the cell id suffix and results dir name.
    pub name: String,
    /// The file it came from.
    pub file: String,
    /// The parsed overlay.
    pub scene: SceneOverlay,
}

/// What a cell's provenance records of its overlay.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OverlayStamp {
    /// The overlay's name (file stem).
    pub name: String,
    /// [`SceneOverlay::hash`] of its values.
    pub hash: String,
}

/// Whether `name` can be an overlay name (and so part of a cell id and a dir name).
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl SimOverlay {
    /// Read and validate `path`; errors name the file, the key and the allowed range.
    pub fn load(path: &Path) -> Result<SimOverlay> {
        let file = path.display().to_string();
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        if !valid_name(&name) {
            return Err(Error::Config {
                file,
                message: format!(
                    "the overlay's name is its file stem `{name}`, which must be letters, digits, \
                     `-` or `_` (it becomes part of cell ids): rename the file"
                ),
            });
        }
        let scene = SceneOverlay::from_file(path).map_err(|e| Error::Config {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Ok(SimOverlay { name, file, scene })
    }

    /// The provenance record.
    pub fn stamp(&self) -> OverlayStamp {
        OverlayStamp {
            name: self.name.clone(),
            hash: self.scene.hash(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_file_name_or_value_is_refused_with_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("two words.toml");
        std::fs::write(&p, "").unwrap();
        let e = SimOverlay::load(&p).unwrap_err().to_string();
        assert!(e.contains("two words"), "{e}");
        let p = d.path().join("far.toml");
        std::fs::write(&p, "[connector]\nsocket_yaw_deg = [0.0, 20.0]\n").unwrap();
        let e = SimOverlay::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("far.toml") && e.contains("connector.socket_yaw_deg"),
            "{e}"
        );
        assert!(valid_name("latch-shifted_2") && !valid_name("a/b"));
    }
}
