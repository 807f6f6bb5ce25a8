//! A deterministic stand-in [`CellRunner`] that fabricates plausible-looking results from a
//! hash of the cell, for exercising the matrix, sharding, merging and reports before the real
//! pipeline exists. **Its numbers mean nothing**: every result it writes says
//! `runner = "synthetic"`, and reports built from such results carry a banner saying so.

use crate::cell::{
    Cell, CellResult, CellRunner, DecisionPrediction, EpisodeResult, Split, WrenchTrace,
};
use crate::config::Profile;
use crate::metrics;
use crate::{Error, Result};
use hire_core::dataset::StageOutcome;
use hire_core::Instant;

/// Stage names per task used by the synthetic runner (the simulator defines the real ones).
pub fn stages(task: &str) -> &'static [&'static str] {
    match task {
        "transparent" => &["pick", "place"],
        "connector" => &["contact", "acquisition", "insertion", "extraction-return"],
        "latch" => &["contact", "end-stop", "return"],
        _ => &[],
    }
}

/// Aliased decisions per task used by the synthetic runner: (name, classes).
pub fn decisions(task: &str) -> &'static [(&'static str, &'static [&'static str])] {
    match task {
        "transparent" => &[(
            "transparent.hover-before-vs-after-contact",
            &["keep-probing", "retreat-to-grasp"],
        )],
        "connector" => &[(
            "connector.pre-vs-failed-vs-partial-vs-done",
            &["approach", "retry", "push", "stop"],
        )],
        "latch" => &[("latch.start-vs-end-stop", &["turn", "return"])],
        _ => &[],
    }
}

/// A deterministic pseudo-random stream (SplitMix64) seeded from text.
struct Stream(u64);

impl Stream {
    fn new(key: &str) -> Self {
        // FNV-1a of the key, then SplitMix64.
        Stream(hire_core::hash::fnv1a(key.as_bytes()))
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The synthetic runner: results depend only on the cell and the profile's counts.
#[derive(Debug, Clone)]
pub struct SyntheticRunner {
    /// Counts (rollouts, unseen objects) come from here.
    pub profile: Profile,
}

impl SyntheticRunner {
    /// A runner for `profile`.
    pub fn new(profile: Profile) -> Self {
        SyntheticRunner { profile }
    }

    fn episode(
        &self,
        rng: &mut Stream,
        task: &str,
        skill: f64,
        seed: u64,
        split: Split,
        object: Option<String>,
    ) -> EpisodeResult {
        let mut ok = true;
        let mut t = 0u64;
        let stages = stages(task)
            .iter()
            .map(|name| {
                ok = ok && rng.unit() < skill;
                t += 2_000_000 + (rng.unit() * 3e6) as u64;
                StageOutcome {
                    name: (*name).into(),
                    success: ok,
                    t: ok.then_some(Instant(t)),
                }
            })
            .collect::<Vec<_>>();
        let mut m = std::collections::BTreeMap::new();
        if task == "latch" && stages.first().is_some_and(|s| s.success) {
            let e = 1.0 - skill;
            // Errors: (best, added at zero skill), scattered by ×(0.5..1.5), drawn in this order.
            for (key, best, worst) in [
                (metrics::LATCH_ANGULAR_RMSE_DEG, 5.0, 30.0),
                (metrics::LATCH_RADIAL_RMSE_MM, 1.0, 4.0),
                (metrics::LATCH_NORMAL_FORCE_RMSE_N, 2.0, 20.0),
                (metrics::LATCH_RADIAL_FORCE_P95_N, 1.0, 10.0),
            ] {
                m.insert(key.into(), (best + worst * e) * (0.5 + rng.unit()));
            }
            m.insert(
                metrics::LATCH_CONTACT_RETENTION_PCT.into(),
                (100.0 * skill * (0.9 + 0.1 * rng.unit())).min(100.0),
            );
        }
        EpisodeResult {
            seed,
            split,
            object,
            stages,
            metrics: m,
            duration_s: t as f64 * 1e-6,
        }
    }
}

impl CellRunner for SyntheticRunner {
    fn name(&self) -> &str {
        "synthetic"
    }

    fn run(&self, cell: &Cell) -> Result<CellResult> {
        if stages(&cell.task).is_empty() {
            return Err(Error::Cell {
                cell: cell.id(),
                message: format!("synthetic runner knows no task `{}`", cell.task),
            });
        }
        // Skill depends on the variant only, so tables show a stable ranking across seeds.
        let skill = 0.35 + 0.6 * Stream::new(&cell.variant()).unit();
        let mut rng = Stream::new(&format!("{}#{}", cell.id(), self.profile.name));
        let mut r = CellResult::empty(cell);
        for i in 0..self.profile.rollouts_per_task {
            let seed = cell.seed * 1_000_003 + i as u64;
            let ep = self.episode(&mut rng, &cell.task, skill, seed, Split::Seen, None);
            r.episodes.push(ep);
        }
        if cell.task == "transparent" {
            for o in 0..self.profile.unseen_objects {
                for i in 0..self.profile.unseen_rollouts_per_object {
                    let seed = cell.seed * 1_000_003 + 500_000 + (o * 100 + i) as u64;
                    let ep = self.episode(
                        &mut rng,
                        &cell.task,
                        skill * 0.9,
                        seed,
                        Split::Unseen,
                        Some(format!("unseen-{}", o + 1)),
                    );
                    r.episodes.push(ep);
                }
            }
        }
        for (name, classes) in decisions(&cell.task) {
            for ep in 0..self.profile.rollouts_per_task {
                for label in 0..classes.len() {
                    let predicted = if rng.unit() < skill {
                        Some(label)
                    } else if rng.unit() < 0.9 {
                        Some((label + 1) % classes.len())
                    } else {
                        None
                    };
                    r.decisions.push(DecisionPrediction {
                        decision: (*name).into(),
                        family: (*name).into(),
                        episode: Some(cell.seed * 1_000_003 + ep as u64),
                        label,
                        predicted,
                    });
                }
            }
            if cell.method == "hire" && cell.ablation.is_none() {
                for (k, class) in classes.iter().enumerate() {
                    let peak = 2.0 + 3.0 * k as f64;
                    let t_s: Vec<f64> = (0..100).map(|i| -2.0 + i as f64 * 0.02).collect();
                    let values = t_s
                        .iter()
                        .map(|t| {
                            let bump = peak * (-((t + 1.0 - 0.3 * k as f64).powi(2)) / 0.05).exp();
                            let n = 0.05 * (rng.unit() - 0.5);
                            vec![
                                0.3 * bump + n,
                                0.1 * k as f64 * bump + n,
                                bump + n,
                                0.0,
                                0.0,
                                0.01 * bump,
                            ]
                        })
                        .collect();
                    r.wrench_traces.push(WrenchTrace {
                        decision: (*name).into(),
                        class: (*class).into(),
                        frame: "tcp".into(),
                        channels: crate::cell::TCP_CHANNELS
                            .iter()
                            .map(|c| c.to_string())
                            .collect(),
                        t_s,
                        values,
                    });
                }
            }
        }
        Ok(r)
    }
}
