//! Authority arbiter update latency (100 Hz loop). Prints median and p99 first, then criterion.

use criterion::Criterion;
use hire_core::AuthorityArbiter;
use hire_ime::bench_support::{arbiter_report, arbiter_workload};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let (mut a, data) = arbiter_workload(4096);
    let mut i = 0usize;
    c.bench_function("arbiter/contact-hysteresis", |b| {
        b.iter(|| {
            i = (i + 1) % data.len();
            black_box(a.update(black_box(&data[i])))
        })
    });
}

fn main() {
    for line in arbiter_report(200_000) {
        println!("{line}");
    }
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
