//! Runtime benchmarks.
//!
//! 1. `sim_episode_1s`: one simulated second (1000 control ticks, 100 wrench ticks, 5 reasoner
//!    decisions, executor ticks in contact) of the runtime on the spring-wall world with
//!    trivial policy parts; throughput in ticks, so criterion reports time per tick. The
//!    `world_only_1s` bench steps the same world 1000 times: the difference is the runtime's
//!    own overhead per 1 kHz tick; `sim_episode_10s` amortizes the per-episode setup.
//! 2. Wall-clock jitter: a 3 s real-time episode on this machine, once with default scheduling
//!    and once under SCHED_FIFO pinned to CPU 1; prints the wake-up lateness (median, p99,
//!    max) and control-tick latency of the fixed-period loop.

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use criterion::{criterion_group, Criterion, Throughput};
use hire_core::Limits;
use hire_robot::sim::double::{SpringWall, SpringWallConfig};
use hire_robot::sim::{SimBackend, SimWorld};
use hire_robot::{run_episode, ClockMode, RuntimeConfig};
use std::hint::black_box;

fn contact_policy(limits: &Limits) -> hire_core::Policy {
    // Reasoner goes 5 mm into the wall: half the second is in contact (executor at 50 Hz).
    let reasoner = ScriptReasoner::new(|_k, obs| {
        let mut p = obs.tcp_pose;
        p.translation.z = -0.005;
        p
    });
    policy(reasoner, Some(executor_parts(RecExecutor::new())), limits)
}

fn bench_sim(c: &mut Criterion) {
    let limits = Limits::default();
    let mut cfg = RuntimeConfig::default();
    cfg.episode.max_duration_s = 1.0;
    let world_cfg = SpringWallConfig {
        start: [0.0, 0.0, 0.01],
        ..Default::default()
    };
    let mut g = c.benchmark_group("runtime");
    g.throughput(Throughput::Elements(1000));
    g.bench_function("sim_episode_1s", |b| {
        b.iter(|| {
            let mut p = contact_policy(&limits);
            let mut backend = SimBackend::new(SpringWall::new(world_cfg.clone()), limits.clone());
            let rec = run_episode(&mut p, &mut backend, &cfg, 1).unwrap();
            black_box(rec.ticks)
        })
    });
    g.finish();
    // Ten simulated seconds amortize the per-episode setup (allocation of logs and recorders).
    let mut cfg10 = cfg.clone();
    cfg10.episode.max_duration_s = 10.0;
    let mut g = c.benchmark_group("runtime");
    g.throughput(Throughput::Elements(10_000));
    g.bench_function("sim_episode_10s", |b| {
        b.iter(|| {
            let mut p = contact_policy(&limits);
            let mut backend = SimBackend::new(SpringWall::new(world_cfg.clone()), limits.clone());
            let rec = run_episode(&mut p, &mut backend, &cfg10, 1).unwrap();
            black_box(rec.ticks)
        })
    });
    g.finish();
    let mut g = c.benchmark_group("runtime");
    g.throughput(Throughput::Elements(1000));
    g.bench_function("world_only_1s", |b| {
        b.iter(|| {
            let mut w = SpringWall::new(world_cfg.clone());
            let s = w.reset(1).unwrap();
            let cmd = limits.hold(&s.tcp_pose, 1.0);
            for _ in 0..1000 {
                w.step(&cmd).unwrap();
                black_box(w.poll_wrench());
            }
            black_box(w.robot_state().t)
        })
    });
    g.finish();
}

fn wall_clock_jitter(fifo: Option<i32>, cpu: Option<usize>) {
    let limits = Limits::default();
    let mut cfg = RuntimeConfig::default();
    cfg.episode.max_duration_s = 3.0;
    cfg.episode.clock = ClockMode::Wall;
    cfg.safety.deadline_misses_to_hold = u32::MAX; // measure, do not stop
    cfg.realtime.fifo_priority = fifo;
    cfg.realtime.cpu = cpu;
    let world_cfg = SpringWallConfig {
        start: [0.0, 0.0, 0.01],
        ..Default::default()
    };
    let mut p = contact_policy(&limits);
    let mut backend = SimBackend::new(SpringWall::new(world_cfg), limits);
    let t0 = std::time::Instant::now();
    let rec = run_episode(&mut p, &mut backend, &cfg, 1).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let l = &rec.telemetry.loops;
    println!(
        "\nwall-clock loop, 1 kHz for {:.2} s ({} ticks, {wall:.2} s wall):",
        rec.duration_s, rec.ticks
    );
    for name in ["wakeup", "control", "wrench", "executor", "reasoner"] {
        if let Some(s) = l.get(name) {
            println!(
                "  {name:<9} n={:<6} median {:>8.1} µs  p99 {:>8.1} µs  max {:>8.1} µs",
                s.count, s.median_us, s.p99_us, s.max_us
            );
        }
    }
    println!(
        "  deadline misses: {} of {} ticks",
        rec.telemetry.deadline_misses, rec.ticks
    );
    for line in &rec.telemetry.scheduling {
        println!("  scheduling: {line}");
    }
}

criterion_group!(benches, bench_sim);

fn main() {
    benches();
    wall_clock_jitter(None, None);
    // The same under SCHED_FIFO, pinned (where the machine allows it; the record says).
    wall_clock_jitter(Some(80), Some(1));
    Criterion::default().configure_from_args().final_summary();
}
