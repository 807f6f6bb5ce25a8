//! The files of an output dir: one JSON result per cell under [`CELLS_DIR`], the plan in
//! [`PLAN_FILE`], each written atomically ([`write_atomic`]); reading them back, and
//! recognising a cell that is already finished.

use super::plan::{union_plan, Plan};
use super::{CELLS_DIR, PLAN_FILE};
use crate::cell::{Cell, CellResult, CellStamp};
use crate::{Error, Result};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Copy every file under `from` for which `keep(its path relative to from)` holds into the
/// same place under `to`, recursively (dirs made as needed, empty ones too); returns the
/// copied files' relative paths and sizes in bytes, sorted by path.
pub fn copy_tree(
    from: &Path,
    to: &Path,
    keep: impl Fn(&Path) -> bool,
) -> Result<Vec<(PathBuf, u64)>> {
    let mut copied = Vec::new();
    copy_under(from, to, Path::new(""), &keep, &mut copied)?;
    copied.sort();
    Ok(copied)
}

fn copy_under(
    from: &Path,
    to: &Path,
    rel: &Path,
    keep: &dyn Fn(&Path) -> bool,
    copied: &mut Vec<(PathBuf, u64)>,
) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| Error::io("cannot create", to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| Error::io("cannot list", from, e))? {
        let entry = entry.map_err(|e| Error::io("cannot list", from, e))?;
        let (src, dst, rel) = (
            entry.path(),
            to.join(entry.file_name()),
            rel.join(entry.file_name()),
        );
        if src.is_dir() {
            copy_under(&src, &dst, &rel, keep, copied)?;
        } else if keep(&rel) {
            let bytes =
                std::fs::copy(&src, &dst).map_err(|e| Error::io("cannot copy to", &dst, e))?;
            copied.push((rel, bytes));
        }
    }
    Ok(())
}

/// Write `bytes` to `path` atomically: a temporary file in the same directory, flushed and
/// synced, then renamed over `path`. Readers never see a partial file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
    let mut tmp = tempfile::Builder::new()
        .prefix(".tmp-")
        .tempfile_in(dir)
        .map_err(|e| Error::io("cannot create a temporary file in", dir, e))?;
    tmp.write_all(bytes)
        .and_then(|_| tmp.as_file().sync_all())
        .map_err(|e| Error::io("cannot write", tmp.path().to_path_buf(), e))?;
    tmp.persist(path)
        .map_err(|e| Error::io("cannot rename a temporary file to", path, e.error))?;
    Ok(())
}

/// Path of a cell's result in an output dir.
pub fn cell_path(out: &Path, cell: &Cell) -> PathBuf {
    out.join(CELLS_DIR).join(format!("{}.json", cell.id()))
}

/// Read one result file.
pub fn read_result(path: &Path) -> Result<CellResult> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read", path, e))?;
    serde_json::from_str(&text).map_err(|source| Error::Json {
        path: path.into(),
        what: "cell result",
        source,
    })
}

fn result_files(out: &Path) -> Result<Vec<PathBuf>> {
    let dir = out.join(CELLS_DIR);
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io("cannot list", &dir, e))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Every result under `<out>/cells/`, sorted by cell id. A file whose name is not its cell's
/// id is an error (it would be skipped or duplicated by reruns).
pub fn load_results(out: &Path) -> Result<Vec<CellResult>> {
    let mut v = Vec::new();
    for p in result_files(out)? {
        let r = read_result(&p)?;
        let expect = format!("{}.json", r.cell.id());
        if p.file_name().is_none_or(|n| n.to_string_lossy() != expect) {
            return Err(Error::Conflict {
                message: format!(
                    "{} holds the result of cell {}; it should be named {expect}",
                    p.display(),
                    r.cell.id()
                ),
            });
        }
        v.push(r);
    }
    v.sort_by_key(|r| r.cell.id());
    Ok(v)
}

/// Read the plan an output dir was written with, if it has one.
pub fn read_plan(out: &Path) -> Result<Option<Plan>> {
    let p = out.join(PLAN_FILE);
    if !p.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|source| Error::Json {
            path: p,
            what: "matrix plan",
            source,
        })
}

pub(super) fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let bytes = serde_json::to_vec_pretty(v).map_err(|source| Error::Json {
        path: path.into(),
        what: "JSON value",
        source,
    })?;
    write_atomic(path, &bytes)
}

/// Record the plan in `out`, refusing to mix experiments: an existing plan must have the same
/// profile. (A different selection of cells under the same profile is allowed: the plan is
/// then widened to the union.)
pub(super) fn record_plan(out: &Path, plan: &Plan) -> Result<()> {
    let merged = match read_plan(out)? {
        None => plan.clone(),
        Some(old) if old.profile != plan.profile => {
            return Err(Error::Conflict {
                message: format!(
                    "{} holds results of profile `{}`, not `{}`: use another --out",
                    out.display(),
                    old.profile,
                    plan.profile
                ),
            })
        }
        Some(old) if old.overlay != plan.overlay || old.protocol != plan.protocol => {
            return Err(Error::Conflict {
                message: format!(
                    "{} holds results under sim overlay {:?} and protocol `{}`, not {:?} and \
                     `{}`: use another --out",
                    out.display(),
                    old.overlay,
                    old.protocol,
                    plan.overlay,
                    plan.protocol
                ),
            })
        }
        Some(old) => union_plan(&old, plan),
    };
    write_json(&out.join(PLAN_FILE), &merged)
}

/// Whether `out` already holds a finished result for `cell` under `plan`'s profile and
/// protocol, made with the config and profile hashes of `stamp` (a hash that either side lacks
/// is not compared: results written before hashes were recorded stay finished).
pub(super) fn finished(out: &Path, cell: &Cell, plan: &Plan, stamp: &CellStamp) -> Result<bool> {
    let path = cell_path(out, cell);
    if !path.exists() {
        return Ok(false);
    }
    let (profile, protocol) = (&plan.profile, &plan.protocol);
    match read_result(&path) {
        Ok(r)
            if r.cell == *cell
                && r.provenance.profile == *profile
                && r.provenance.protocol == *protocol =>
        {
            let p = &r.provenance;
            for (what, old, new) in [
                ("method config", &p.config_hash, &stamp.config_hash),
                ("profile", &p.profile_hash, &stamp.profile_hash),
            ] {
                if let (Some(old), Some(new)) = (old, new) {
                    if old != new {
                        return Err(Error::Conflict {
                            message: format!(
                                "{} was produced with a {what} that hashed to {old}; it hashes \
                                 to {new} now: the finished cell measured something else. Use \
                                 another --out, or delete the file to rerun the cell",
                                path.display()
                            ),
                        });
                    }
                }
            }
            Ok(true)
        }
        Ok(r) if r.cell == *cell => Err(Error::Conflict {
            message: format!(
                "{} was produced with profile `{}` and protocol `{}`, not `{profile}` and \
                 `{protocol}`: use another --out",
                path.display(),
                r.provenance.profile,
                r.provenance.protocol
            ),
        }),
        // A foreign or unreadable file cannot be a result of this cell: run it again.
        _ => Ok(false),
    }
}
