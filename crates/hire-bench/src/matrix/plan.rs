//! What a matrix runs: a [`Plan`] (methods, ablations of `hire`, tasks, seeds → [`Cell`]s in a
//! fixed order) and a [`ShardSpec`] `i/n` that keeps the cells at positions `p % n == i`,
//! from `--shard` or a job scheduler's environment.

use crate::cell::Cell;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which cells a matrix runs.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// Profile name; every result in an output dir must share it.
    pub profile: String,
    /// Methods, each run without ablation.
    pub methods: Vec<String>,
    /// Ablations of `hire`.
    pub ablations: Vec<String>,
    /// Tasks.
    pub tasks: Vec<String>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// The sim overlay every cell is evaluated under ([`crate::overlay`]), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overlay: Option<String>,
    /// The training protocol's name ([`crate::protocol`]); `bc` is not written.
    #[serde(default = "crate::protocol::bc_name", skip_serializing_if = "is_bc")]
    pub protocol: String,
}

fn is_bc(p: &str) -> bool {
    p == "bc"
}

impl Plan {
    /// A plan; duplicates are dropped, order is kept.
    pub fn new(
        profile: &str,
        methods: &[String],
        ablations: &[String],
        tasks: &[String],
        seeds: &[u64],
    ) -> Plan {
        fn dedup<T: PartialEq + Clone>(v: &[T]) -> Vec<T> {
            let mut out: Vec<T> = Vec::new();
            for x in v {
                if !out.contains(x) {
                    out.push(x.clone());
                }
            }
            out
        }
        Plan {
            profile: profile.into(),
            methods: dedup(methods),
            ablations: dedup(ablations),
            tasks: dedup(tasks),
            seeds: dedup(seeds),
            overlay: None,
            protocol: crate::protocol::bc_name(),
        }
    }

    /// This plan with its cells evaluated under sim overlay `overlay` and trained by
    /// `protocol` (a [`crate::protocol::Protocol::name`]).
    pub fn with_conditions(mut self, overlay: Option<&str>, protocol: &str) -> Plan {
        self.overlay = overlay.map(Into::into);
        self.protocol = protocol.into();
        self
    }

    /// All cells, in the plan's fixed order.
    pub fn cells(&self) -> Vec<Cell> {
        let mut variants: Vec<(String, Option<String>)> =
            self.methods.iter().map(|m| (m.clone(), None)).collect();
        variants.extend(
            self.ablations
                .iter()
                .map(|a| ("hire".to_string(), Some(a.clone()))),
        );
        let mut out = Vec::new();
        for (m, a) in &variants {
            for t in &self.tasks {
                for s in &self.seeds {
                    out.push(
                        Cell::new(m, a.as_deref(), t, *s).with_overlay(self.overlay.as_deref()),
                    );
                }
            }
        }
        out
    }

    /// The cells of one shard (all cells when `shard` is `None`).
    pub fn shard_cells(&self, shard: Option<ShardSpec>) -> Vec<Cell> {
        self.cells()
            .into_iter()
            .enumerate()
            .filter(|(p, _)| shard.is_none_or(|s| s.contains(*p)))
            .map(|(_, c)| c)
            .collect()
    }
}

/// Shard `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardSpec {
    /// This shard, `0..count`.
    pub index: usize,
    /// Number of shards, ≥ 1.
    pub count: usize,
}

impl std::fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl ShardSpec {
    /// A checked shard.
    pub fn new(index: usize, count: usize) -> Result<Self> {
        if count == 0 || index >= count {
            return Err(Error::Shard {
                spec: format!("{index}/{count}"),
                message: "need 0 ≤ i < n and n ≥ 1".into(),
            });
        }
        Ok(ShardSpec { index, count })
    }

    /// Parse `i/n`.
    pub fn parse(spec: &str) -> Result<Self> {
        let bad = |m: &str| Error::Shard {
            spec: spec.into(),
            message: m.into(),
        };
        let (i, n) = spec
            .split_once('/')
            .ok_or_else(|| bad("expected `i/n`, e.g. `0/4`"))?;
        let i: usize = i.trim().parse().map_err(|_| bad("i is not a number"))?;
        let n: usize = n.trim().parse().map_err(|_| bad("n is not a number"))?;
        ShardSpec::new(i, n).map_err(|_| bad("need 0 ≤ i < n and n ≥ 1"))
    }

    /// Whether the cell at `position` of the plan belongs to this shard.
    pub fn contains(&self, position: usize) -> bool {
        position % self.count == self.index
    }

    /// The shard given by a job scheduler's environment, read through `var`:
    /// Slurm job arrays (`SLURM_ARRAY_TASK_ID` minus `SLURM_ARRAY_TASK_MIN` if set, of
    /// `SLURM_ARRAY_TASK_COUNT`), or a Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`, of
    /// `count`, or `HIRE_SHARD_COUNT` when `count` is `None`). `None` when neither is set.
    pub fn from_env_with(
        var: impl Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Option<Self>> {
        let num = |name: &str| -> Result<Option<usize>> {
            match var(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| Error::Shard {
                    spec: format!("{name}={v}"),
                    message: "not a non-negative integer".into(),
                }),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let n = match count {
                Some(n) => n,
                None => num("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| Error::Shard {
                    spec: format!("SLURM_ARRAY_TASK_ID={id}"),
                    message: "SLURM_ARRAY_TASK_COUNT is not set: pass --shard-count".into(),
                })?,
            };
            let index = id.checked_sub(min).ok_or_else(|| Error::Shard {
                spec: format!("SLURM_ARRAY_TASK_ID={id}"),
                message: format!("below SLURM_ARRAY_TASK_MIN={min}"),
            })?;
            return ShardSpec::new(index, n)
                .map(Some)
                .map_err(|_| Error::Shard {
                    spec: format!("SLURM_ARRAY_TASK_ID={id} (min {min}) of {n}"),
                    message: "index out of range: use a contiguous array `--array=0-(n-1)`".into(),
                });
        }
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let n = match count {
                Some(n) => n,
                None => num("HIRE_SHARD_COUNT")?.ok_or_else(|| Error::Shard {
                    spec: format!("JOB_COMPLETION_INDEX={index}"),
                    message: "the shard count is unknown: pass --shard-count (the Job's \
                              `completions`) or set HIRE_SHARD_COUNT"
                        .into(),
                })?,
            };
            return ShardSpec::new(index, n).map(Some);
        }
        Ok(None)
    }

    /// [`ShardSpec::from_env_with`] on the process environment.
    pub fn from_env(count: Option<usize>) -> Result<Option<Self>> {
        Self::from_env_with(|k| std::env::var(k).ok(), count)
    }
}

/// The plan with the cells of both (same profile as `a`).
pub(super) fn union_plan(a: &Plan, b: &Plan) -> Plan {
    let cat = |x: &[String], y: &[String]| -> Vec<String> { x.iter().chain(y).cloned().collect() };
    let seeds: Vec<u64> = a.seeds.iter().chain(&b.seeds).copied().collect();
    Plan::new(
        &a.profile,
        &cat(&a.methods, &b.methods),
        &cat(&a.ablations, &b.ablations),
        &cat(&a.tasks, &b.tasks),
        &seeds,
    )
    .with_conditions(a.overlay.as_deref(), &a.protocol)
}
