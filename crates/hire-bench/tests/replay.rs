//! The chunk time base, closed loop: a reasoner that returns the demonstration's own target
//! chunks (re-anchored at the measured pose, as every learned reasoner decodes them, through
//! `hire_isr::data::decision_chunk`) must reproduce the demonstrated free-space motion in the
//! runtime. A chunk started one `dt` late loses `dt` of motion per 200 ms decision and falls
//! centimetres behind; this is the check that catches it.

use hire_core::dataset::Episode;
use hire_core::{ActionChunk, Cce, Observation, Policy, Reasoner, ReasonerOutput, WrenchLog};
use hire_isr::data::{actions_to_chunk, chunk_to_actions, decision_chunk};
use hire_sim::dataset::{generate, DatasetConfig};
use hire_sim::expert::RecordConfig;
use hire_sim::{SimConfig, TaskKind};
use std::sync::{Arc, Mutex};

/// `(t, tcp position)` at every decision, world frame (s, m).
type Seen = Arc<Mutex<Vec<(f64, nalgebra::Vector3<f64>)>>>;

/// Replays the expert's recorded chunk of the nearest recorded decision.
struct Oracle {
    demo: Episode,
    /// Start the chunk one `dt` after the decision (the old, wrong time base).
    late: bool,
    seen: Seen,
}

impl Reasoner for Oracle {
    fn reason(&mut self, obs: &Observation, _: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        let t = obs.t.as_secs_f64();
        self.seen
            .lock()
            .unwrap()
            .push((t, obs.tcp_pose.translation.vector));
        let s = self
            .demo
            .reasoner
            .iter()
            .min_by(|a, b| {
                let da = (a.obs.t.as_secs_f64() - t).abs();
                let db = (b.obs.t.as_secs_f64() - t).abs();
                da.total_cmp(&db)
            })
            .expect("the demo has reasoner samples");
        let acts = chunk_to_actions(&s.obs.tcp_pose, &s.target, s.target.actions.len())
            .expect("non-empty target");
        let chunk: ActionChunk = if self.late {
            let t0 = obs.t + std::time::Duration::from_secs_f64(s.target.dt);
            actions_to_chunk(&obs.tcp_pose, t0, s.target.dt, &acts, obs.gripper)
        } else {
            decision_chunk(obs, s.target.dt, &acts)
        };
        Ok(ReasonerOutput {
            chunk,
            cce: Cce {
                t: obs.t,
                data: vec![],
            },
        })
    }
}

/// Largest distance (m) between the replayed and the demonstrated TCP position at the
/// decisions up to `horizon_s`.
fn replay_error(task: TaskKind, late: bool, horizon_s: f64) -> f64 {
    hire_bench::link_plugins();
    let limits = hire_sim::Sim::new(task, 0, SimConfig::default())
        .unwrap()
        .limits();
    let cfg = DatasetConfig {
        episodes: 1,
        seed: 7,
        progress: false,
        record: RecordConfig {
            images: false,
            ..RecordConfig::default()
        },
        ..DatasetConfig::default()
    };
    let demo = generate(task, &cfg, &|| {
        hire_bench::sim_pipeline::expert_parts(&limits).unwrap()
    })
    .unwrap()
    .remove(0);
    let seed = hire_sim::dataset::episode_seed(cfg.seed, task, 0);
    let seen: Seen = Arc::new(Mutex::new(Vec::new()));
    let (arbiter, controller) = hire_bench::sim_pipeline::expert_parts(&limits).unwrap();
    let mut policy = Policy {
        name: "oracle".into(),
        reasoner: Box::new(Oracle {
            demo: demo.clone(),
            late,
            seen: seen.clone(),
        }),
        executor: None,
        controller,
        arbiter,
    };
    let mut backend =
        hire_robot::sim::hire_sim_adapter::hire_sim_backend(task, seed, SimConfig::default())
            .unwrap();
    let mut rt = hire_robot::RuntimeConfig {
        limits,
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = horizon_s;
    hire_robot::run_episode(&mut policy, &mut backend, &rt, seed).unwrap();
    let seen = seen.lock().unwrap();
    assert!(seen.len() >= 5, "{} decisions", seen.len());
    let mut worst: f64 = 0.0;
    for (t, p) in seen.iter() {
        let want = demo
            .reasoner
            .iter()
            .find(|s| (s.obs.t.as_secs_f64() - t).abs() < 1e-6)
            .unwrap_or_else(|| panic!("no demo decision at t = {t}"));
        assert!(!want.in_contact, "the horizon must end before contact");
        worst = worst.max((want.obs.tcp_pose.translation.vector - p).norm());
    }
    worst
}

#[test]
fn replayed_demo_chunks_reproduce_the_demonstrated_approach() {
    // The latch approach: home → hover (≈ 0.1 m at 8 cm/s) in the first 2 s.
    let on_time = replay_error(TaskKind::Latch, false, 2.0);
    let late = replay_error(TaskKind::Latch, true, 2.0);
    eprintln!(
        "replay error: {:.2} mm on time, {:.2} mm one dt late",
        on_time * 1e3,
        late * 1e3
    );
    // On time, the only gap is the runtime's first 0.1 s blend out of the start hold (≈ 3 mm
    // here, constant after the first decision); one dt late, 5-6 mm more per decision.
    assert!(
        on_time < 0.005,
        "chunks in the training time base replay the demo within {:.1} mm",
        on_time * 1e3
    );
    assert!(
        late > 0.03,
        "a chunk one dt late falls behind: {:.1} mm vs {:.1} mm",
        late * 1e3,
        on_time * 1e3
    );
}
