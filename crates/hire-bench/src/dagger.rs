//! The `dagger` protocol's rounds ([`crate::protocol`]), for any method: the generic pipeline
//! trains, labels and resumes through its [`crate::pipeline::Trainer`] and
//! [`crate::pipeline::Labeller`] and never names a method.
//!
//! # How it works
//! 1. Round 0 is the cell's behaviour-cloning checkpoint (`<work>/checkpoints/<cell>/`, the
//!    same one a `bc` run trains and reuses).
//! 2. Round r ≥ 1: the previous round's policy runs `rollouts_per_round` episodes on training
//!    seeds ([`rollout_seeds`]) with the task's expert shadowing it; the labelled episodes go
//!    to `<work>/dagger/<cell>/<key>/labels-<r>/` (a dataset dir like the demos').
//! 3. The previous round's checkpoint is copied to `<key>/round-<r>/` and training resumes
//!    there on the demos plus every labelled episode of rounds 1..r, up to `train_steps +
//!    r · steps_per_round` steps: each method continues from its periodic checkpoint as after
//!    an interruption (the learning-rate schedule spans the new total).
//! 4. The last round's checkpoint is the cell's policy.
//!
//! `<key>` names rollouts, steps and β (not the number of rounds), so a run with more rounds
//! reuses the rounds of a shorter one. Every step is cached and resumes like the rest of the
//! pipeline.

use crate::cell::Cell;
use crate::config::{MethodConfig, Profile};
use crate::pipeline::{LabelRequest, PipelineRunner};
use crate::protocol::Protocol;
use crate::sim_pipeline::EVAL_SEED_OFFSET;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Marks a round's checkpoint dir as seeded with the previous round's checkpoint.
const SEEDED: &str = ".seeded";

/// The training seeds of round `round` (≥ 1) of `cell`: the continuation of the demo stream
/// (`hire_sim::dataset::episode_seed(cell seed, task, demos_per_task + k)`), so the rollouts
/// meet new scenes of the training distribution. Never an evaluation seed (`cell seed +
/// 1 000 000 + i`, unseen objects `+ 2 000 000 + …`): such a seed is an error.
pub fn rollout_seeds(
    profile: &Profile,
    protocol: &Protocol,
    cell: &Cell,
    round: usize,
) -> Result<Vec<u64>> {
    let kind: hire_sim::TaskKind = cell
        .task
        .parse()
        .map_err(|e: hire_sim::SimError| Error::Invalid(e.to_string()))?;
    let n = protocol.rollouts_per_round();
    let first = profile.demos_per_task + round.saturating_sub(1) * n;
    let eval = (cell.seed + EVAL_SEED_OFFSET)..(cell.seed + 3 * EVAL_SEED_OFFSET);
    (first..first + n)
        .map(|k| {
            let s = hire_sim::dataset::episode_seed(cell.seed, kind, k);
            if eval.contains(&s) {
                Err(Error::Invalid(format!(
                    "training rollout seed {s} of round {round} falls among the evaluation seeds"
                )))
            } else {
                Ok(s)
            }
        })
        .collect()
}

/// The dir of a cell's rounds under `protocol` (see the module docs).
pub fn rounds_dir(work: &Path, cell: &Cell, protocol: &Protocol) -> PathBuf {
    work.join("dagger")
        .join(cell.training_cell().id())
        .join(format!(
            "n{}-s{}-b{}",
            protocol.rollouts_per_round(),
            protocol.steps_per_round(),
            protocol.beta()
        ))
}

/// Copy a round's checkpoint dir without its cache markers.
fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    crate::matrix::copy_tree(from, to, |rel| {
        !rel.file_name().is_some_and(|n| n == ".done" || n == SEEDED)
    })?;
    Ok(())
}

/// Run (or resume) the rounds of `cell` after its behaviour-cloning checkpoint `bc`; returns
/// the final checkpoint dir.
pub(crate) fn run_rounds(
    runner: &PipelineRunner,
    cell: &Cell,
    method: &MethodConfig,
    bc: &Path,
) -> Result<PathBuf> {
    let labeller = runner.labeller.as_ref().ok_or_else(|| Error::Missing {
        step: "train",
        part: "an expert labeller for the `dagger` protocol",
        detail: "set `PipelineRunner::labeller` (the sim pipeline's is `shadow::SimLabeller`)"
            .into(),
    })?;
    let p = &runner.protocol;
    let demos = runner.run_demos(&cell.task, cell.seed)?;
    let root = rounds_dir(&runner.work, cell, p);
    let mut prev = bc.to_path_buf();
    let mut labelled: Vec<PathBuf> = Vec::new();
    for r in 1..=p.rounds() {
        let labels = root.join(format!("labels-{r}"));
        let seeds = rollout_seeds(&runner.profile, p, cell, r)?;
        let mix_seed = hire_core::hash::fnv1a(
            format!("dagger-beta/{}/{}/{r}", cell.task, cell.seed).as_bytes(),
        );
        runner.cached(&labels, false, |d| {
            labeller.label(&LabelRequest {
                method,
                task: &cell.task,
                seed: cell.seed,
                checkpoint: &prev,
                profile: &runner.profile,
                seeds: &seeds,
                beta: p.beta(),
                mix_seed,
                dir: d,
            })
        })?;
        labelled.push(labels);
        let ckpt = root.join(format!("round-{r}"));
        let steps = runner.profile.train_steps + r as u64 * p.steps_per_round();
        runner.cached(&ckpt, true, |d| {
            if !d.join(SEEDED).exists() {
                std::fs::remove_dir_all(d).map_err(|e| Error::io("cannot clear", d, e))?;
                copy_dir(&prev, d)?;
                std::fs::write(d.join(SEEDED), b"")
                    .map_err(|e| Error::io("cannot write", d.join(SEEDED), e))?;
            }
            runner
                .trainer
                .train_aggregated(method, &cell.task, cell.seed, steps, &demos, &labelled, d)
        })?;
        prev = ckpt;
    }
    Ok(prev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rollout_seeds_continue_the_demo_stream_and_differ_per_round() {
        let profile = Profile {
            name: "t".into(),
            demos_per_task: 3,
            rollouts_per_task: 1,
            unseen_objects: 0,
            unseen_rollouts_per_object: 0,
            train_steps: 1,
            max_episode_s: 1.0,
            seeds: vec![0],
            order_decision: Default::default(),
            decision_episodes: None,
        };
        let p: Protocol = toml::from_str(
            "kind = \"dagger\"\nrounds = 2\nrollouts_per_round = 2\nsteps_per_round = 1\n",
        )
        .unwrap();
        let cell = Cell::new("hire", None, "latch", 4);
        let r1 = rollout_seeds(&profile, &p, &cell, 1).unwrap();
        let r2 = rollout_seeds(&profile, &p, &cell, 2).unwrap();
        let demo = |i| hire_sim::dataset::episode_seed(4, hire_sim::TaskKind::Latch, i);
        assert_eq!(r1, vec![demo(3), demo(4)]);
        assert_eq!(r2, vec![demo(5), demo(6)]);
        for s in r1.iter().chain(&r2) {
            assert!(!(4 + EVAL_SEED_OFFSET..4 + 3 * EVAL_SEED_OFFSET).contains(s));
        }
    }
}
