//! Latency percentiles (median, p99) of the IME execution math, measured by a plain timing loop.
//!
//! Run in release: `cargo run -p hire-ime --release --example latency`. The criterion benches
//! (`cargo bench -p hire-ime`) print the same percentiles before their own statistics.

fn main() {
    let mut qp = hire_ime::QpConfig::default();
    if let Some(tol) = std::env::var("HIRE_QP_TOL")
        .ok()
        .and_then(|t| t.parse().ok())
    {
        qp.tol = tol;
    }
    for line in hire_ime::bench_support::report_with(20_000, &qp) {
        println!("{line}");
    }
}
