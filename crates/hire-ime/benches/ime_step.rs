//! The full 50 Hz executor step at the default size: IME network tick (one GRU step, wrist
//! CNN, FiLM heads) + Clarabel projection + embedding + one controller step. Prints median and
//! p99 from a plain timing loop, then runs criterion. Target (docs/architecture.md#performance): p99 < 2 ms on
//! one core (run with `RAYON_NUM_THREADS=1` to pin candle to one thread).

use candle_core::Device;
use criterion::Criterion;
use hire_core::{
    chart_command, ime_to_hybrid, Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput,
    Frame, HybridController, Image, Instant, InteractionManifold, Limits, Projector, RobotState,
    Wrench, WrenchLog,
};
use hire_ime::manifolds::{Rotation, RotationParams, Turn};
use hire_ime::network::{train, ImeAblation, ImeExecutor, ImeNetConfig, VisualEncoder};
use hire_ime::{QpConfig, QpProjector, SelectionHybrid, SelectionHybridParams};
use nalgebra::{Isometry3, Vector3};
use std::hint::black_box;

struct Setup {
    ex: ImeExecutor,
    manifold: Box<dyn InteractionManifold>,
    proj: QpProjector,
    ctrl: SelectionHybrid,
    limits: Limits,
    entry: ContactEntry,
    img: Image,
    log: WrenchLog,
    k: u64,
}

fn setup(visual: VisualEncoder) -> Setup {
    let cfg = ImeNetConfig {
        transverse_dim: 1,
        visual,
        ..ImeNetConfig::default()
    };
    let model = train::build(&cfg, 0, &Device::Cpu).expect("model");
    let entry_pose = Isometry3::new(
        Vector3::new(0.45, 0.0, 0.1),
        Vector3::new(std::f64::consts::PI, 0.0, 0.0),
    );
    let pivot = entry_pose.translation.vector + Vector3::new(-0.03, 0.0, 0.0);
    let rot = move |e: &ContactEntry| -> hire_core::Result<Box<dyn InteractionManifold>> {
        Rotation::new(
            pivot,
            Vector3::z(),
            Turn::Ccw,
            &e.tcp_pose,
            &RotationParams::default(),
        )
        .map(|m| Box::new(m) as Box<dyn InteractionManifold>)
        .map_err(|e| hire_core::Error::invalid("rotation", e.to_string()))
    };
    let entry = ContactEntry {
        t: Instant::ZERO,
        tcp_pose: entry_pose,
        trace: vec![],
    };
    let manifold = rot(&entry).expect("manifold");
    let mut ex = ImeExecutor::new(model, Box::new(rot), ImeAblation::default());
    ex.begin(
        &entry,
        &Cce {
            t: Instant::ZERO,
            data: vec![0.1; 128],
        },
    )
    .expect("begin");
    let limits = Limits {
        max_rho_rate: 0.5,
        ..Limits::default()
    };
    let mut proj = QpProjector::new(QpConfig::default());
    proj.begin(&chart_command(manifold.as_ref(), &entry_pose));
    Setup {
        ex,
        manifold,
        proj,
        ctrl: SelectionHybrid::new(SelectionHybridParams::default(), limits.clone())
            .expect("controller"),
        limits,
        entry,
        img: Image::zeros("wrist", 48, 48, 2),
        log: WrenchLog::default(),
        k: 0,
    }
}

fn tick(s: &mut Setup) -> hire_core::BackendCommand {
    s.k += 1;
    let mut state = RobotState::at_rest(Instant::from_micros(s.k * 20_000), s.entry.tcp_pose);
    state.wrench_tcp = Wrench::new(
        Frame::Tcp,
        Vector3::new(0.1, 0.2, -3.0 + 0.01 * (s.k % 7) as f64),
        Vector3::zeros(),
    );
    let out =
        s.ex.step(&ExecutorInput {
            t: state.t,
            wrist: Some(&s.img),
            state: &state,
            log: &s.log,
            entry: &s.entry,
            cce: &Cce::default(),
            chunk: None,
        })
        .expect("step");
    let ExecutorCommand::Manifold(raw) = out.command else {
        unreachable!("the IME returns manifold commands")
    };
    let p = s
        .proj
        .project(&raw, s.manifold.as_ref(), &s.limits, None, 0.02);
    let hybrid = ime_to_hybrid(&p.command, s.manifold.as_ref(), 0.0);
    s.ctrl.step(&hybrid, &state, 1e-3)
}

fn measure(name: &str, s: &mut Setup) {
    for _ in 0..200 {
        black_box(tick(s));
    }
    let mut t: Vec<f64> = (0..3000)
        .map(|_| {
            let t0 = std::time::Instant::now();
            black_box(tick(s));
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    println!(
        "ime_step {name} (network + QP + embed + controller): median {:.1} µs, p99 {:.1} µs, max {:.1} µs ({} threads)",
        t[t.len() / 2],
        t[t.len() * 99 / 100],
        t[t.len() - 1],
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into())
    );
}

fn main() {
    let mut s = setup(VisualEncoder::SmallCnn);
    measure("small-cnn", &mut s);
    let mut r = setup(VisualEncoder::Resnet18);
    measure("resnet18", &mut r);
    let mut c = Criterion::default().configure_from_args();
    c.bench_function("ime_step/rotation-default", |b| {
        b.iter(|| black_box(tick(&mut s)))
    });
    c.bench_function("ime_step/rotation-resnet18", |b| {
        b.iter(|| black_box(tick(&mut r)))
    });
    c.final_summary();
}
