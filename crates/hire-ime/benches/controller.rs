//! Hybrid controller step latency (1 kHz loop). Prints median and p99 first, then criterion.

use criterion::Criterion;
use hire_core::HybridController;
use hire_ime::bench_support::{controller_report, controller_workload};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let (mut ctl, data) = controller_workload(4096);
    let mut i = 0usize;
    c.bench_function("controller/selection-hybrid", |b| {
        b.iter(|| {
            i = (i + 1) % data.len();
            let (cmd, s) = &data[i];
            black_box(ctl.step(black_box(cmd), black_box(s), 1e-3))
        })
    });
}

fn main() {
    for line in controller_report(200_000) {
        println!("{line}");
    }
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
