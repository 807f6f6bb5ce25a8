//! Compose a policy from parts in Rust: your own reasoner and executor, a controller you
//! register as a plugin yourself, and HIRE's arbiter, manifold and projection QP chosen by
//! name from TOML. Then run it for one episode on the simulated arm (hire-sim's transparent
//! pick-and-place scene) through the cross-rate runtime.
//!
//! The reasoner descends toward the table; at contact onset the arbiter hands authority to the
//! executor, which presses 3 N along the surface manifold's normal for half a second and asks
//! to release; the reasoner then lifts off, with the contact trace in its wrench history.
//!
//! Run: `cargo run --release -p hire-examples --example compose_policy`

use anyhow::{ensure, Result};
use hire_core::config::ConfigDoc;
use hire_core::registry::{ArbiterPlugin, ControllerPlugin, ManifoldPlugin};
use hire_core::{
    Action, ActionChunk, Authority, BackendCommand, Cce, ContactEntry, Executor, ExecutorCommand,
    ExecutorInput, ExecutorOutput, ExecutorParts, HybridCommand, HybridController, ImeCommand,
    Limits, Observation, Policy, Reasoner, ReasonerOutput, RobotState, WrenchLog,
};
use hire_ime::{QpConfig, QpProjector, SelectionHybrid, SelectionHybridParams};
use nalgebra::{Vector3, Vector6};

/// A user's controller plugin: HIRE's selection-hybrid controller at half speed.
struct Gentle(SelectionHybrid);
impl HybridController for Gentle {
    fn step(&mut self, cmd: &HybridCommand, s: &RobotState, dt: f64) -> BackendCommand {
        self.0.step(cmd, s, dt)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
}
hire_core::register_controller!(
    "user-gentle",
    "example: selection-hybrid at half speed",
    |_, limits| {
        let params = SelectionHybridParams {
            speed_scale: 0.5,
            ..SelectionHybridParams::default()
        };
        let inner = SelectionHybrid::new(params, limits.clone())
            .map_err(|e| hire_core::Error::invalid("user-gentle", e.to_string()))?;
        Ok(Box::new(Gentle(inner)))
    }
);

/// Free space: go down 3 cm per second until something is touched; after a contact, go up.
struct DescendThenLift {
    touched: bool,
}
impl Reasoner for DescendThenLift {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        // The history says whether we touched already (the view alone cannot tell).
        self.touched |= log.iter().any(|s| s.wrench.force_norm() > 2.0);
        let dz = if self.touched { 0.03 } else { -0.03 };
        let actions = (1..=10)
            .map(|k| {
                let mut p = obs.tcp_pose;
                p.translation.vector += Vector3::new(0.0, 0.0, dz * 0.1 * k as f64);
                Action {
                    tcp_target: p,
                    gripper: obs.gripper,
                }
            })
            .collect();
        Ok(ReasonerOutput {
            chunk: ActionChunk {
                t0: obs.t,
                dt: 0.1,
                actions,
            },
            cce: Cce {
                t: obs.t,
                data: vec![self.touched as u8 as f32],
            },
        })
    }
}

/// Contact: press 3 N into the surface (task z), keep the position in the plane, release after 0.5 s.
struct Press {
    ticks: u32,
}
impl Executor for Press {
    fn begin(&mut self, _entry: &ContactEntry, _cce: &Cce) -> hire_core::Result<()> {
        self.ticks = 0;
        Ok(())
    }
    fn step(&mut self, _input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        self.ticks += 1;
        let mut w = Vector6::zeros();
        w[2] = 3.0;
        let mut s = [false; 6];
        s[2] = true;
        Ok(ExecutorOutput {
            command: ExecutorCommand::Manifold(ImeCommand {
                rho: 0.0,
                delta_perp: nalgebra::DVector::zeros(2),
                w_ref: w,
                s,
            }),
            request_release: self.ticks > 25,
        })
    }
}

const PARTS: &str = r#"
[policy.arbiter]
type = "contact-hysteresis"
[policy.controller]
type = "user-gentle"
[policy.manifold]
type = "surface"
"#;

fn main() -> Result<()> {
    hire_bench::link_plugins();
    let doc = ConfigDoc::from_str(PARTS, "compose_policy.toml")?;
    let limits = Limits::default();
    let manifold_part = doc.part("policy.manifold")?;
    let policy = Policy {
        name: "composed".into(),
        reasoner: Box::new(DescendThenLift { touched: false }),
        executor: Some(ExecutorParts {
            executor: Box::new(Press { ticks: 0 }),
            manifold: Box::new(move |e: &ContactEntry| ManifoldPlugin::build(&manifold_part, e)),
            projector: Box::new(QpProjector::new(QpConfig::default())),
        }),
        controller: ControllerPlugin::build(&doc.part("policy.controller")?, &limits)?,
        arbiter: ArbiterPlugin::build(&doc.part("policy.arbiter")?)?,
    };
    let mut policy = policy;
    let spec = hire_robot::BackendSpec::parse("sim:transparent")?;
    let mut backend = spec.open(3, &limits)?;
    let mut rt = hire_robot::RuntimeConfig {
        limits,
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = 10.0;
    let rec = hire_robot::run_episode(&mut policy, backend.as_mut(), &rt, 3)?;
    println!(
        "episode: {:.2} s simulated, ended {:?}",
        rec.duration_s, rec.end
    );
    for iv in &rec.telemetry.intervals {
        println!(
            "  {:?} from {} to {} ({} executor steps, release requested: {})",
            iv.authority,
            iv.start,
            iv.end
                .map(|t| t.to_string())
                .unwrap_or_else(|| "end".into()),
            iv.executor_steps,
            iv.release_requested
        );
    }
    for (name, s) in &rec.telemetry.loops {
        println!(
            "  loop {name:<10} median {:.1} µs, p99 {:.1} µs",
            s.median_us, s.p99_us
        );
    }
    let executor = rec
        .telemetry
        .intervals
        .iter()
        .filter(|i| i.authority == Authority::Executor)
        .count();
    ensure!(
        executor >= 1,
        "the executor never got authority: no contact was made"
    );
    println!("  holds: {}", rec.holds.len());
    Ok(())
}
