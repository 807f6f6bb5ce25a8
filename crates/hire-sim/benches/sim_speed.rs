//! Simulation speed per task on one core at 1 kHz physics.
//!
//! - `<task>/physics_1s`: 1000 physics steps (1 simulated second) holding the home pose —
//!   world + controller + sensor only.
//! - `<task>/expert_episode`: one full expert episode with the arbiter, 5 Hz observations
//!   rendered (two 48×48 views, one for the connector) and 10 Hz executor wrist images; divide
//!   the episode length (printed once) by the time to get simulated seconds per wall second.

use criterion::{criterion_group, criterion_main, Criterion};
use hire_core::Limits;
use hire_sim::expert::{run_episode, ExpertConfig, RecordConfig};
use hire_sim::testing::{HysteresisArbiter, PassThroughController};
use hire_sim::{Sim, SimConfig, TaskKind};

fn bench(c: &mut Criterion) {
    for task in TaskKind::ALL {
        let mut g = c.benchmark_group(task.name());
        g.sample_size(10);
        g.bench_function("physics_1s", |b| {
            let mut sim = Sim::new(task, 1, SimConfig::default()).unwrap();
            let mut cmd = Limits::default().hold(&sim.home(), 0.0);
            cmd.hold = false;
            b.iter(|| {
                for _ in 0..1000 {
                    sim.step(&cmd);
                    let _ = sim.poll_wrench();
                }
            })
        });
        let run = || {
            run_episode(
                task,
                3,
                &SimConfig::default(),
                &ExpertConfig::default(),
                &RecordConfig::default(),
                &mut HysteresisArbiter::default(),
                &mut PassThroughController::default(),
            )
            .unwrap()
        };
        let len = run().meta.duration_s;
        eprintln!("{task}: expert episode (seed 3) lasts {len:.2} s simulated");
        g.bench_function("expert_episode", |b| b.iter(run));
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
