//! Joining shards: the `cells/` and plans of several output dirs → one output dir, refusing
//! two different results for one cell or mixed profiles.

use super::plan::{union_plan, Plan};
use super::store::{cell_path, load_results, read_plan, read_result, write_json};
use super::{CELLS_DIR, PLAN_FILE};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What [`merge`] did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MergeSummary {
    /// Input dirs read.
    pub inputs: usize,
    /// Results copied into the output.
    pub copied: usize,
    /// Results already present with the same outcome (not copied again).
    pub identical: usize,
}

impl std::fmt::Display for MergeSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "merged {} dirs: {} cells copied, {} already present",
            self.inputs, self.copied, self.identical
        )
    }
}

/// Join the `<input>/cells/` of several output dirs (shards) into `out`. Two results for one
/// cell must have the same outcome (wall time and machine may differ), and all inputs must
/// share one profile; plans are joined into one.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<MergeSummary> {
    if inputs.is_empty() {
        return Err(Error::Invalid("merge needs at least one input dir".into()));
    }
    std::fs::create_dir_all(out.join(CELLS_DIR))
        .map_err(|e| Error::io("cannot create", out.join(CELLS_DIR), e))?;
    let mut copied = 0;
    let mut identical = 0;
    let mut plan: Option<Plan> = read_plan(out)?;
    let mut profile: Option<String> = plan.as_ref().map(|p| p.profile.clone());
    for input in inputs {
        if !input.join(CELLS_DIR).is_dir() {
            return Err(Error::Invalid(format!(
                "{} has no {CELLS_DIR}/ dir: not a matrix output",
                input.display()
            )));
        }
        if let Some(p) = read_plan(input)? {
            plan = Some(match plan {
                None => p,
                Some(old)
                    if old.profile == p.profile
                        && old.overlay == p.overlay
                        && old.protocol == p.protocol =>
                {
                    union_plan(&old, &p)
                }
                Some(old) if old.profile == p.profile => {
                    return Err(Error::Conflict {
                        message: format!(
                            "{} is under sim overlay {:?} and protocol `{}`, other inputs under \
                             {:?} and `{}`",
                            input.display(),
                            p.overlay,
                            p.protocol,
                            old.overlay,
                            old.protocol
                        ),
                    })
                }
                Some(old) => {
                    return Err(Error::Conflict {
                        message: format!(
                            "{} is profile `{}`, other inputs are `{}`",
                            input.display(),
                            p.profile,
                            old.profile
                        ),
                    })
                }
            });
        }
        for r in load_results(input)? {
            match &profile {
                None => profile = Some(r.provenance.profile.clone()),
                Some(p) if *p != r.provenance.profile => {
                    return Err(Error::Conflict {
                        message: format!(
                            "cell {} in {} is profile `{}`, expected `{p}`",
                            r.cell.id(),
                            input.display(),
                            r.provenance.profile
                        ),
                    })
                }
                _ => {}
            }
            let dst = cell_path(out, &r.cell);
            if dst.exists() {
                let old = read_result(&dst)?;
                if old.outcome() == r.outcome() {
                    identical += 1;
                    continue;
                }
                return Err(Error::Conflict {
                    message: format!(
                        "two different results for cell {}: {} and {}",
                        r.cell.id(),
                        dst.display(),
                        cell_path(input, &r.cell).display()
                    ),
                });
            }
            write_json(&dst, &r)?;
            copied += 1;
        }
    }
    if let Some(p) = plan {
        write_json(&out.join(PLAN_FILE), &p)?;
    }
    Ok(MergeSummary {
        inputs: inputs.len(),
        copied,
        identical,
    })
}
