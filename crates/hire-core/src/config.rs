//! TOML configs: files, overlays, typed sections and plugin parts, with errors that name the
//! file, the key path and what was expected.
//!
//! A config names each part by `type` plus that plugin's own typed parameters:
//!
//! ```
//! use hire_core::config::ConfigDoc;
//! let base = ConfigDoc::from_str("[policy.arbiter]\ntype = \"contact-hysteresis\"\nonset_n = 2.0\n", "hire.toml").unwrap();
//! let overlay = ConfigDoc::from_str("[policy.arbiter]\nonset_n = 3.0\n", "ablation.toml").unwrap();
//! let doc = base.overlaid(&overlay);
//! let part = doc.part("policy.arbiter").unwrap();
//! assert_eq!(part.type_name, "contact-hysteresis");
//! assert_eq!(part.params.get("onset_n").and_then(|v| v.as_float()), Some(3.0));
//! assert_eq!(doc.source_of("policy.arbiter.onset_n"), "ablation.toml");
//! ```
//!
//! A file may start from another with `extends = "relative/path.toml"`: the named file is
//! loaded first and this file is laid over it. Tables merge key by key and other values
//! replace, except that a table whose `type` differs from the base table's `type` replaces the
//! base table whole: swapping a plugin (an ablation's usual move) drops the old plugin's
//! parameters instead of handing them to the new one.

use crate::{Error, Result};
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where a value came from: the file and the dotted key path inside it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigSite {
    /// The file (or a name for an in-memory config).
    pub file: String,
    /// The dotted key path, e.g. `policy.reasoner.history`.
    pub key: String,
}

impl ConfigSite {
    /// A site in `file` at `key`.
    pub fn new(file: impl Into<String>, key: impl Into<String>) -> Self {
        ConfigSite {
            file: file.into(),
            key: key.into(),
        }
    }

    /// An error at this site.
    pub fn error(&self, message: impl Into<String>) -> Error {
        Error::ConfigKey {
            file: self.file.clone(),
            key: self.key.clone(),
            message: message.into(),
        }
    }
}

/// A parsed config: the merged TOML table plus which file set each key.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigDoc {
    table: toml::Table,
    /// Leaf key path → file that set it.
    sources: BTreeMap<String, String>,
    /// The file this document was loaded from (the last overlay).
    name: String,
}

fn record_sources(
    prefix: &str,
    table: &toml::Table,
    file: &str,
    out: &mut BTreeMap<String, String>,
) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        out.insert(path.clone(), file.to_string());
        if let toml::Value::Table(t) = v {
            record_sources(&path, t, file, out);
        }
    }
}

/// Whether an overlay table swaps a plugin part for another type (then it replaces the whole
/// table: the old plugin's parameters would not fit the new one).
fn swaps_type(base: &toml::Table, over: &toml::Table) -> bool {
    matches!((base.get("type"), over.get("type")), (Some(a), Some(b)) if a != b)
}

fn merge(into: &mut toml::Table, from: &toml::Table) {
    for (k, v) in from {
        match (into.get_mut(k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) if !swaps_type(a, b) => {
                merge(a, b)
            }
            _ => {
                into.insert(k.clone(), v.clone());
            }
        }
    }
}

impl ConfigDoc {
    /// Parse TOML text; `name` is used in error messages.
    pub fn from_str(text: &str, name: &str) -> Result<Self> {
        let table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| Error::ConfigSyntax {
                    file: name.to_string(),
                    message: e.to_string(),
                })?;
        let mut sources = BTreeMap::new();
        record_sources("", &table, name, &mut sources);
        Ok(ConfigDoc {
            table,
            sources,
            name: name.to_string(),
        })
    }

    /// Load a file, following `extends = "..."` (relative to the file) up to 8 levels deep.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Self::load_depth(path.as_ref(), 0)
    }

    fn load_depth(path: &Path, depth: usize) -> Result<Self> {
        let name = path.display().to_string();
        if depth > 8 {
            return Err(Error::ConfigKey {
                file: name,
                key: "extends".into(),
                message: "more than 8 levels of `extends`: is there a cycle?".into(),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|source| Error::ConfigIo {
            path: PathBuf::from(path),
            source,
        })?;
        let mut doc = Self::from_str(&text, &name)?;
        match doc.table.remove("extends") {
            None => Ok(doc),
            Some(toml::Value::String(base)) => {
                let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
                doc.sources.remove("extends");
                let base = Self::load_depth(&base_path, depth + 1)?;
                Ok(base.overlaid(&doc))
            }
            Some(other) => Err(Error::ConfigKey {
                file: name,
                key: "extends".into(),
                message: format!(
                    "expected a string (path of the base config), found {}",
                    other.type_str()
                ),
            }),
        }
    }

    /// This document with `overlay` laid over it (an ablation is an overlay).
    pub fn overlaid(&self, overlay: &ConfigDoc) -> ConfigDoc {
        let mut out = self.clone();
        merge(&mut out.table, &overlay.table);
        out.sources
            .extend(overlay.sources.iter().map(|(k, v)| (k.clone(), v.clone())));
        out.name = overlay.name.clone();
        out
    }

    /// Set a value at a dotted key path (creating tables on the way), as a CLI override would.
    pub fn set(&mut self, key: &str, value: toml::Value, source: &str) -> Result<()> {
        let mut parts: Vec<&str> = key.split('.').collect();
        let leaf = parts.pop().unwrap_or_default();
        let mut t = &mut self.table;
        for (i, p) in parts.iter().enumerate() {
            let entry = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            t = match entry {
                toml::Value::Table(t) => t,
                other => {
                    return Err(Error::ConfigKey {
                        file: source.to_string(),
                        key: parts[..=i].join("."),
                        message: format!("expected a table, found {}", other.type_str()),
                    })
                }
            };
        }
        t.insert(leaf.to_string(), value);
        self.sources.insert(key.to_string(), source.to_string());
        Ok(())
    }

    /// The merged table.
    pub fn table(&self) -> &toml::Table {
        &self.table
    }

    /// The name of the last file laid over this document.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The file that set `key` (or the nearest parent key), else this document's name.
    pub fn source_of(&self, key: &str) -> &str {
        let mut k = key;
        loop {
            if let Some(f) = self.sources.get(k) {
                return f;
            }
            match k.rfind('.') {
                Some(i) => k = &k[..i],
                None => return &self.name,
            }
        }
    }

    /// The site of `key` (file that set it + key).
    pub fn site(&self, key: &str) -> ConfigSite {
        ConfigSite::new(self.source_of(key), key)
    }

    /// The value at a dotted key path.
    pub fn get_value(&self, key: &str) -> Option<&toml::Value> {
        let mut parts = key.split('.');
        let first = parts.next()?;
        let mut v = self.table.get(first)?;
        for p in parts {
            v = v.as_table()?.get(p)?;
        }
        Some(v)
    }

    /// Deserialize the value at `key` into `T` (use `deny_unknown_fields` on `T`).
    /// A missing key is an error naming it.
    pub fn get<T: DeserializeOwned>(&self, key: &str) -> Result<T> {
        let v = self
            .get_value(key)
            .ok_or_else(|| self.site(key).error("missing: this key is required"))?;
        deserialize_at(v.clone(), &self.site(key), |sub| {
            self.source_of(sub).to_string()
        })
    }

    /// Like [`ConfigDoc::get`], but `T::default()` when the key is absent.
    pub fn get_or_default<T: DeserializeOwned + Default>(&self, key: &str) -> Result<T> {
        match self.get_value(key) {
            None => Ok(T::default()),
            Some(_) => self.get(key),
        }
    }

    /// The plugin part at `key`: a table with `type = "name"` and the plugin's parameters.
    pub fn part(&self, key: &str) -> Result<PartConfig> {
        let site = self.site(key);
        let v = self
            .get_value(key)
            .ok_or_else(|| site.error("missing: expected a table with `type = \"...\"`"))?;
        PartConfig::from_value(v, site, &|sub: &str| self.source_of(sub).to_string())
    }
}

/// Deserialize `value` (found at `site`) into `T`, naming the exact key path on error.
fn deserialize_at<T: DeserializeOwned>(
    value: toml::Value,
    site: &ConfigSite,
    source_of: impl Fn(&str) -> String,
) -> Result<T> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let key = if path.is_empty() || path == "." {
            site.key.clone()
        } else if site.key.is_empty() {
            path
        } else {
            format!("{}.{}", site.key, path)
        };
        let file = source_of(&key);
        Error::ConfigKey {
            file,
            key,
            message: e.into_inner().to_string(),
        }
    })
}

/// One plugin part of a config: its `type` and its parameters (everything but `type`).
#[derive(Debug, Clone, PartialEq)]
pub struct PartConfig {
    /// The registered plugin name.
    pub type_name: String,
    /// The plugin's parameters.
    pub params: toml::Table,
    /// Where the part is.
    pub site: ConfigSite,
    /// Per-parameter source files (for overlays), key relative to the part.
    sources: BTreeMap<String, String>,
}

impl PartConfig {
    /// From a TOML value found at `site`.
    pub fn from_value(
        v: &toml::Value,
        site: ConfigSite,
        source_of: &dyn Fn(&str) -> String,
    ) -> Result<Self> {
        let t = v.as_table().ok_or_else(|| {
            site.error(format!(
                "expected a table with `type = \"...\"`, found {}",
                v.type_str()
            ))
        })?;
        let type_name = match t.get("type") {
            Some(toml::Value::String(s)) => s.clone(),
            Some(other) => {
                return Err(
                    ConfigSite::new(site.file.clone(), format!("{}.type", site.key)).error(
                        format!(
                            "expected a string (a registered plugin name), found {}",
                            other.type_str()
                        ),
                    ),
                )
            }
            None => {
                return Err(site.error("missing `type = \"...\"`: which plugin to build"));
            }
        };
        let mut params = t.clone();
        params.remove("type");
        let sources = params
            .keys()
            .map(|k| (k.clone(), source_of(&format!("{}.{k}", site.key))))
            .collect();
        Ok(PartConfig {
            type_name,
            params,
            site,
            sources,
        })
    }

    /// A part built in code (no file): `type` plus parameters.
    pub fn inline(type_name: &str, params: toml::Table) -> Self {
        PartConfig {
            type_name: type_name.into(),
            params,
            site: ConfigSite::new("<inline>", ""),
            sources: BTreeMap::new(),
        }
    }

    /// Parse a part from TOML text (tests, examples).
    pub fn parse(text: &str) -> Result<Self> {
        let doc = ConfigDoc::from_str(text, "<inline>")?;
        let v = toml::Value::Table(doc.table.clone());
        PartConfig::from_value(&v, ConfigSite::new("<inline>", ""), &|_| "<inline>".into())
    }

    /// Deserialize the parameters into the plugin's typed config (use `deny_unknown_fields`).
    pub fn params<T: DeserializeOwned>(&self) -> Result<T> {
        deserialize_at(toml::Value::Table(self.params.clone()), &self.site, |key| {
            let rel = key
                .strip_prefix(&self.site.key)
                .unwrap_or(key)
                .trim_start_matches('.');
            let first = rel.split('.').next().unwrap_or("");
            self.sources
                .get(first)
                .cloned()
                .unwrap_or_else(|| self.site.file.clone())
        })
    }

    /// An error at this part's site.
    pub fn error(&self, message: impl Into<String>) -> Error {
        self.site.error(message)
    }
}
