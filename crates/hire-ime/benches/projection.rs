//! Projection latency per executor tick: the Clarabel QP on surface / insertion / rotation and
//! the box clamp of the cartesian ablation. Prints median and p99 from a plain timing loop
//! first (criterion reports mean/median), then runs criterion.

use criterion::Criterion;
use hire_core::Limits;
use hire_ime::bench_support::{manifolds, projection_report, projector, raw_stream};
use hire_ime::QpConfig;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let limits = Limits::default();
    for m in manifolds() {
        let raws = raw_stream(m.as_ref(), 4096, 5);
        let mut p = projector(m.as_ref(), &QpConfig::default());
        let mut i = 0usize;
        c.bench_function(&format!("projection/{}", m.name()), |b| {
            b.iter(|| {
                i = (i + 1) % raws.len();
                black_box(p.project(black_box(&raws[i]), m.as_ref(), &limits, None, 0.02))
            })
        });
    }
}

fn main() {
    for line in projection_report(20_000, &QpConfig::default()) {
        println!("{line}");
    }
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
