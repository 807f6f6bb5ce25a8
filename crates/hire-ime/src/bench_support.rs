//! Workloads and a percentile timer shared by the benches and the `latency` example.
//!
//! Not part of the stable API: the workloads are realistic streams of executor ticks
//! (seeded), so numbers are comparable between runs.

use crate::arbiter::{ContactHysteresis, HysteresisParams};
use crate::controller::{SelectionHybrid, SelectionHybridParams};
use crate::manifolds::{
    Insertion, InsertionParams, Rotation, RotationParams, Surface, SurfaceParams, Turn,
};
use crate::projection::{BoxProjector, QpConfig, QpProjector};
use crate::Cartesian;
use hire_core::{
    chart_command, AuthorityArbiter, Frame, HybridCommand, HybridController, ImeCommand, Instant,
    InteractionManifold, Limits, ProjectionKind, Projector, RobotState, Wrench, WrenchSample,
};
use nalgebra::{DVector, Isometry3, Vector3, Vector6};
use std::hint::black_box;
use std::time::Instant as WallClock;

/// A tiny deterministic generator (xorshift64*), so the library needs no `rand` dependency.
#[derive(Debug, Clone)]
pub struct Lcg(u64);

impl Lcg {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Lcg(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [-1, 1).
    pub fn sym(&mut self) -> f64 {
        2.0 * self.next_f64() - 1.0
    }
}

/// The three QP manifolds plus the cartesian ablation, at a fixed entry pose.
pub fn manifolds() -> Vec<Box<dyn InteractionManifold>> {
    let entry = Isometry3::new(
        Vector3::new(0.4, 0.05, 0.1),
        Vector3::new(std::f64::consts::PI, 0.0, 0.0),
    );
    let p = entry.translation.vector;
    vec![
        Box::new(
            Surface::new(p, Vector3::z(), entry.rotation, &SurfaceParams::default())
                .expect("surface"),
        ),
        Box::new(
            Insertion::new(
                p,
                -Vector3::z(),
                entry.rotation,
                &InsertionParams::default(),
            )
            .expect("insertion"),
        ),
        Box::new(
            Rotation::new(
                p - Vector3::new(0.04, 0.0, 0.0),
                Vector3::z(),
                Turn::Ccw,
                &entry,
                &RotationParams::default(),
            )
            .expect("rotation"),
        ),
        Box::new(Cartesian::new(&entry, &Default::default()).expect("cartesian")),
    ]
}

/// A stream of raw executor commands for a manifold: a noisy walk in the feasible region with
/// occasional out-of-bounds values, as a network would produce.
pub fn raw_stream(m: &dyn InteractionManifold, n: usize, seed: u64) -> Vec<ImeCommand> {
    let mut r = Lcg::new(seed);
    let dim = m.transverse_dim();
    let s = match m.name() {
        "insertion" => [true, true, true, false, false, false],
        "rotation" => [true, false, true, false, false, false],
        _ => [false, false, true, false, false, false],
    };
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.02;
            let far = r.next_f64() < 0.1;
            let g = if far { 10.0 } else { 1.0 };
            ImeCommand {
                rho: 0.01 * t.min(1.0) + 0.002 * g * r.sym(),
                delta_perp: DVector::from_fn(dim, |_, _| 0.002 * g * r.sym()),
                w_ref: Vector6::new(
                    0.5 * g * r.sym(),
                    0.5 * g * r.sym(),
                    3.0 + g * r.sym(),
                    0.05 * r.sym(),
                    0.05 * r.sym(),
                    0.0,
                ),
                s,
            }
        })
        .collect()
}

/// Median and p99 (µs) of `f` over `n` calls after `n / 10` warm-up calls.
pub fn percentiles(n: usize, mut f: impl FnMut(usize)) -> (f64, f64) {
    for i in 0..n / 10 {
        f(i);
    }
    let mut t = Vec::with_capacity(n);
    for i in 0..n {
        let t0 = WallClock::now();
        f(i);
        t.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    t.sort_by(|a, b| a.total_cmp(b));
    (t[n / 2], t[(n * 99) / 100])
}

/// A projector for `m`, begun at the chart origin.
pub fn projector(m: &dyn InteractionManifold, config: &QpConfig) -> Box<dyn Projector> {
    let mut p: Box<dyn Projector> = if m.projection() == ProjectionKind::Box {
        Box::new(BoxProjector::new())
    } else {
        Box::new(QpProjector::new(config.clone()))
    };
    p.begin(&chart_command(
        m,
        &m.embed(0.0, &DVector::zeros(m.transverse_dim())),
    ));
    p
}

/// A 1 kHz controller workload: a moving hybrid command with z force control and a noisy
/// measured state.
pub fn controller_workload(n: usize) -> (SelectionHybrid, Vec<(HybridCommand, RobotState)>) {
    let limits = Limits::default();
    let c = SelectionHybrid::new(SelectionHybridParams::default(), limits).expect("controller");
    let mut r = Lcg::new(7);
    let data = (0..n)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let target = Isometry3::translation(0.4 + 0.01 * t.sin(), 0.0, 0.1);
            let mut cmd = HybridCommand::motion(target, 1.0);
            cmd.force_axes = [false, false, true, false, false, false];
            cmd.wrench_target = Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0);
            let mut s = RobotState::at_rest(
                Instant::from_secs_f64(t),
                Isometry3::translation(0.4, 0.0, 0.1 + 1e-4 * r.sym()),
            );
            s.wrench_tcp = Wrench::new(
                Frame::Tcp,
                Vector3::new(0.05 * r.sym(), 0.05 * r.sym(), -3.0 + 0.1 * r.sym()),
                Vector3::zeros(),
            );
            (cmd, s)
        })
        .collect();
    (c, data)
}

/// A 100 Hz arbiter workload: a force trace with contacts, releases and noise.
pub fn arbiter_workload(n: usize) -> (ContactHysteresis, Vec<WrenchSample>) {
    let a = ContactHysteresis::new(HysteresisParams::default()).expect("arbiter");
    let mut r = Lcg::new(11);
    let data = (0..n)
        .map(|k| {
            let phase = (k / 300) % 2;
            let f = if phase == 1 { 3.0 } else { 0.2 } + 0.3 * r.sym();
            WrenchSample {
                t: Instant::from_micros(k as u64 * 10_000),
                wrench: Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, f), Vector3::zeros()),
            }
        })
        .collect();
    (a, data)
}

/// Lines "name: median µs, p99 µs" for every workload, `n` calls each.
pub fn report(n: usize) -> Vec<String> {
    report_with(n, &QpConfig::default())
}

/// [`report`] with a given QP configuration.
pub fn report_with(n: usize, qp: &QpConfig) -> Vec<String> {
    let mut out = projection_report(n, qp);
    out.extend(controller_report(n));
    out.extend(arbiter_report(n));
    out
}

/// Projection percentiles per manifold (one executor tick = one projection).
pub fn projection_report(n: usize, qp: &QpConfig) -> Vec<String> {
    let limits = Limits::default();
    let mut out = Vec::new();
    for m in manifolds() {
        let raws = raw_stream(m.as_ref(), n + n / 10, 3);
        let start = chart_command(
            m.as_ref(),
            &m.embed(0.0, &DVector::zeros(m.transverse_dim())),
        );
        // Warm-up and timed projections of the raw stream, from the entry command.
        let time = |p: &mut dyn Projector| {
            p.begin(&start);
            percentiles(n, |i| {
                black_box(p.project(
                    black_box(&raws[i % raws.len()]),
                    m.as_ref(),
                    &limits,
                    None,
                    0.02,
                ));
            })
        };
        let line = if m.projection() == ProjectionKind::Box {
            let (med, p99) = time(&mut BoxProjector::new());
            format!(
                "projection/{:<10} median {med:7.2} µs  p99 {p99:7.2} µs  (n = {n}, box clamp)",
                m.name()
            )
        } else {
            let mut p = QpProjector::new(qp.clone());
            let (med, p99) = time(&mut p);
            format!(
                "projection/{:<10} median {med:7.2} µs  p99 {p99:7.2} µs  (n = {n}, failures {}, mean {:.1} IPM iterations)",
                m.name(),
                p.failures(),
                p.iterations() as f64 / p.solves().max(1) as f64
            )
        };
        out.push(line);
    }
    out
}

/// Controller step percentiles.
pub fn controller_report(n: usize) -> Vec<String> {
    let (mut c, data) = controller_workload(n + n / 10);
    let (med, p99) = percentiles(n, |i| {
        let (cmd, s) = &data[i % data.len()];
        black_box(c.step(black_box(cmd), black_box(s), 1e-3));
    });
    vec![format!(
        "controller/selection-hybrid median {med:7.3} µs  p99 {p99:7.3} µs  (n = {n})"
    )]
}

/// Arbiter update percentiles.
pub fn arbiter_report(n: usize) -> Vec<String> {
    let (mut a, data) = arbiter_workload(n + n / 10);
    let (med, p99) = percentiles(n, |i| {
        black_box(a.update(black_box(&data[i % data.len()])));
    });
    vec![format!(
        "arbiter/contact-hysteresis  median {med:7.3} µs  p99 {p99:7.3} µs  (n = {n})"
    )]
}
