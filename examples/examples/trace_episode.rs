//! Trace one episode of a trained policy on the simulator: every 10 ms the TCP position,
//! sensed force, commanded pose/force and, while the executor runs, its raw command.
//!
//! `cargo run --release -p hire-examples --example trace_episode -- <method> <task> <checkpoint> <seed> [ablation]`
//!
//! `<seed>` means what it means to `hire-bench episode --seed` (and to the matrix's rollouts,
//! whose scene seeds are `cell seed + 1 000 000 + i`): the scene and the policy noise of that
//! seed, so an episode either printed can be traced. Configs are read from `HIRE_TRACE_CONFIGS`
//! (default `configs`).
//!
//! `HIRE_TRACE_ZERO_TWIST=1` feeds the policy observations with a zero TCP twist (a probe for
//! policies that copy their own velocity). `HIRE_TRACE_PRECONTACT_CCE=<N>` hands the executor,
//! at onset, the CCE of the last decision whose newest wrench was below `<N>` newtons instead
//! of the last decision's (a probe for CCEs latched after the first touch).

use anyhow::{Context, Result};
use hire_bench::config::Experiment;
use hire_core::{
    BackendCommand, Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput, ExecutorOutput,
};
use hire_robot::RobotBackend;
use std::sync::{Arc, Mutex};

type Log = Arc<Mutex<Vec<String>>>;
/// `(t, ‖F‖ of the newest wrench sample (N), CCE)` of every decision.
type Decisions = Arc<Mutex<Vec<(f64, f64, Cce)>>>;

struct TracedReasoner {
    inner: Box<dyn hire_core::Reasoner>,
    log: Log,
    decisions: Decisions,
}
impl hire_core::Reasoner for TracedReasoner {
    fn reason(
        &mut self,
        obs: &hire_core::Observation,
        wlog: &hire_core::WrenchLog,
    ) -> hire_core::Result<hire_core::ReasonerOutput> {
        let out = self.inner.reason(obs, wlog)?;
        let f = wlog.latest().map(|s| s.wrench.force_norm()).unwrap_or(0.0);
        let n = out.cce.data.iter().map(|x| x * x).sum::<f32>().sqrt();
        self.log.lock().unwrap().push(format!(
            "DECIDE t={:.2} |F|={f:.2} cce_norm={n:.3}",
            obs.t.as_secs_f64()
        ));
        self.decisions
            .lock()
            .unwrap()
            .push((obs.t.as_secs_f64(), f, out.cce.clone()));
        Ok(out)
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
}

struct TracedExec {
    inner: Box<dyn Executor>,
    log: Log,
    decisions: Decisions,
    /// `HIRE_TRACE_PRECONTACT_CCE`: latch the last CCE decided below this force (N).
    precontact_n: Option<f64>,
}
impl Executor for TracedExec {
    fn activation(&self) -> hire_core::Activation {
        self.inner.activation()
    }
    fn context_mode(&self) -> hire_core::ContextMode {
        self.inner.context_mode()
    }
    fn rate_hz(&self) -> f64 {
        self.inner.rate_hz()
    }
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> hire_core::Result<()> {
        let p = entry.tcp_pose.translation.vector;
        self.log.lock().unwrap().push(format!(
            "BEGIN t={} entry=({:.4},{:.4},{:.4}) cce_norm={:.3}",
            entry.t,
            p.x,
            p.y,
            p.z,
            cce.data.iter().map(|x| x * x).sum::<f32>().sqrt()
        ));
        if let Some(thr) = self.precontact_n {
            let d = self.decisions.lock().unwrap();
            if let Some((t, f, c)) = d.iter().rev().find(|(_, f, _)| *f < thr) {
                self.log.lock().unwrap().push(format!(
                    "  latched instead: the CCE of t={t:.2} (|F|={f:.2}, norm {:.3})",
                    c.data.iter().map(|x| x * x).sum::<f32>().sqrt()
                ));
                let c = c.clone();
                drop(d);
                return self.inner.begin(entry, &c);
            }
        }
        self.inner.begin(entry, cce)
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let out = self.inner.step(input)?;
        let s = match &out.command {
            ExecutorCommand::Manifold(c) => format!(
                "IME rho={:.4} dperp={:?} w=[{:.2},{:.2},{:.2},{:.2},{:.2},{:.2}] s={:?}",
                c.rho,
                c.delta_perp.as_slice(),
                c.w_ref[0],
                c.w_ref[1],
                c.w_ref[2],
                c.w_ref[3],
                c.w_ref[4],
                c.w_ref[5],
                c.s
            ),
            ExecutorCommand::Hybrid(h) => format!("HYB {:?}", h.pose_target.translation.vector),
        };
        self.log.lock().unwrap().push(format!(
            "  ex t={} {s}{}",
            input.t,
            if out.request_release {
                " RELEASE-REQUEST"
            } else {
                ""
            }
        ));
        Ok(out)
    }
}

struct TracedBackend {
    inner: Box<dyn RobotBackend>,
    log: Log,
    k: u64,
    last: Option<BackendCommand>,
    /// `HIRE_TRACE_ZERO_TWIST=1`: the policy's observations carry a zero TCP twist.
    zero_twist: bool,
}
impl RobotBackend for TracedBackend {
    hire_robot::forward_backend!(
        inner: name, clock, reset, poll_wrench, set_mode, stop, render, instruction, task_status,
        decision_point
    );
    fn state(&mut self) -> hire_robot::Result<hire_core::RobotState> {
        let mut st = self.inner.state()?;
        if self.zero_twist {
            // Probe: what the policy does when it cannot see its own velocity.
            st.tcp_twist = hire_core::Twist::zero(st.tcp_twist.frame);
        }
        Ok(st)
    }
    fn send(&mut self, cmd: &BackendCommand) -> hire_robot::Result<()> {
        self.last = Some(cmd.clone());
        self.inner.send(cmd)
    }
    fn advance(&mut self, dt: f64) -> hire_robot::Result<()> {
        self.k += 1;
        if self.k.is_multiple_of(10) {
            let st = self.inner.state()?;
            let p = st.tcp_pose.translation.vector;
            let f = st.wrench_tcp.force();
            let c = self.last.as_ref().map(|c| {
                let q = c.pose_target.translation.vector;
                format!(
                    "cmd=({:.4},{:.4},{:.4}) fz_ref={:.2} axes={:?}",
                    q.x, q.y, q.z, c.wrench_target[2], c.force_axes
                )
            });
            self.log.lock().unwrap().push(format!(
                "t={:.2} p=({:.4},{:.4},{:.4}) f=({:.2},{:.2},{:.2}) {}",
                self.k as f64 / 1000.0,
                p.x,
                p.y,
                p.z,
                f.x,
                f.y,
                f.z,
                c.unwrap_or_default()
            ));
        }
        self.inner.advance(dt)
    }
}

fn main() -> Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let (method, task, ckpt, seed) = (&a[1], &a[2], &a[3], a[4].parse::<u64>()?);
    let ablation = a.get(5).map(|s| s.as_str());
    hire_bench::link_plugins();
    let configs = std::env::var("HIRE_TRACE_CONFIGS").unwrap_or_else(|_| "configs".into());
    let exp = Experiment::new(configs);
    let cfg = exp.method(method, ablation)?;
    let mut policy =
        hire_bench::sim_pipeline::load_policy(&cfg, task, seed, std::path::Path::new(ckpt))?;
    let log: Log = Default::default();
    let decisions: Decisions = Default::default();
    policy.reasoner = Box::new(TracedReasoner {
        inner: policy.reasoner,
        log: log.clone(),
        decisions: decisions.clone(),
    });
    let precontact_n = std::env::var("HIRE_TRACE_PRECONTACT_CCE")
        .ok()
        .map(|v| v.parse::<f64>())
        .transpose()?;
    if let Some(ex) = policy.executor.take() {
        policy.executor = Some(hire_core::ExecutorParts {
            executor: Box::new(TracedExec {
                inner: ex.executor,
                log: log.clone(),
                decisions: decisions.clone(),
                precontact_n,
            }),
            ..ex
        });
    }
    let kind: hire_sim::TaskKind = task.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    let inner = hire_robot::sim::hire_sim_adapter::hire_sim_backend(
        kind,
        seed,
        hire_sim::SimConfig::default(),
    )
    .context("backend")?;
    let mut backend = TracedBackend {
        inner: Box::new(inner),
        log: log.clone(),
        k: 0,
        last: None,
        zero_twist: std::env::var("HIRE_TRACE_ZERO_TWIST").is_ok_and(|v| v == "1"),
    };
    let mut rt = hire_robot::RuntimeConfig {
        limits: cfg.limits_for(task).clone(),
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = 40.0;
    let rec = hire_robot::run_episode(&mut policy, &mut backend, &rt, seed)?;
    for l in log.lock().unwrap().iter() {
        println!("{l}");
    }
    println!("end {:?} stages {:?}", rec.end, rec.stages);
    Ok(())
}
