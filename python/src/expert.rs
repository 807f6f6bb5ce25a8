//! The scripted experts of hire-sim as a policy on a `SimEnv`, and the Rust expert episode
//! (`hire_sim::expert::run_episode`) for reference.
//!
//! # How `Expert.act(env)` turns hire-sim's expert into one env action per 20 ms step
//! hire-sim's own loop (`run_episode`) runs at 1 kHz: every F/T sample goes to the arbiter,
//! the script ticks, under reasoner authority a 10-waypoint chunk of the expert's plan is
//! made every 200 ms and interpolated, under executor authority the script's
//! `HybridCommand` is taken every 20 ms, and the controller turns the hybrid command into the
//! arm's `BackendCommand`. `act` does the same at the env's control rate: the samples of the
//! last step go to hire-ime's `contact-hysteresis` arbiter (authority switches reset the
//! controller), the script ticks once, the chunk is remade every 200 ms (and at a switch to
//! the reasoner) and sampled at the end of the coming step, the contact command is taken
//! every step. The script ticks once per physics step of the coming period (its integrators
//! advance by the 1 ms physics step, so one tick per 20 ms would run them 20× too slowly), on
//! the state at the period's start. The hybrid command becomes the action through
//! `Limits::command` (pose, wrench, force axes, frame, gripper, the limits' speed and
//! acceleration caps): the arm's own 1 kHz interpolator and force loop shape it, as they
//! shape any command a policy sends. Alternatively (`controller="selection-hybrid"`),
//! hire-ime's `selection-hybrid` controller (hire-bench's) steps once per period; on 10 seeds
//! per task that overloaded one latch episode the arm-shaped command completed.

use crate::convert::{arr1, pose_to_array, toml_table};
use crate::env::{command_to_dict, sim_config, SimEnv, CONTROL_DT};
use crate::err;
use hire_core::{
    ActionChunk, Authority, AuthorityArbiter, HybridCommand, HybridController, Instant,
};
use hire_ime::{ContactHysteresis, HysteresisParams, SelectionHybrid, SelectionHybridParams};
use hire_sim::expert::{make_chunk, run_episode, script_for, ExpertConfig, RecordConfig, Script};
use hire_sim::TaskKind;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;

/// hire-bench's expert parts: hire-ime's `contact-hysteresis` arbiter and `selection-hybrid`
/// controller with their defaults, against `limits`.
pub(crate) fn expert_parts(
    limits: &hire_core::Limits,
) -> Result<(ContactHysteresis, SelectionHybrid), String> {
    let arb = ContactHysteresis::new(HysteresisParams::default()).map_err(|e| e.to_string())?;
    let ctl = SelectionHybrid::new(SelectionHybridParams::default(), limits.clone())
        .map_err(|e| e.to_string())?;
    Ok((arb, ctl))
}

/// `ExpertConfig` from keyword arguments (`noise`, `recovery_prob`, `fault`,
/// `approach_offset_prob`); unknown keys are errors naming them.
pub(crate) fn expert_config(kw: Option<&Bound<'_, PyDict>>) -> PyResult<ExpertConfig> {
    let t = toml_table(kw, "expert setting")?;
    let text = toml::to_string(&t).map_err(|e| err(format!("expert settings: {e}")))?;
    toml::from_str::<ExpertConfig>(&text).map_err(|e| {
        err(format!(
            "expert settings: {} (keys: noise, recovery_prob, fault, approach_offset_prob)",
            e.message()
        ))
    })
}

struct State {
    /// The env episode the script was built for.
    episode: Option<u64>,
    script: Option<Box<dyn Script>>,
    arbiter: ContactHysteresis,
    controller: SelectionHybrid,
    auth: Authority,
    chunk: Option<ActionChunk>,
    hybrid: Option<HybridCommand>,
}

/// How the expert's hybrid command becomes the env's action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shaping {
    /// `Limits::command`: the hybrid command's pose, wrench, axes, frame and gripper under the
    /// limits' caps; the arm's own 1 kHz interpolator and force loop shape it.
    Arm,
    /// hire-ime's `selection-hybrid` controller stepped once per control period.
    SelectionHybrid,
}

/// hire-sim's scripted expert for the task of a `SimEnv`, acting through the env's actions.
#[pyclass(module = "hire._hire")]
pub struct Expert {
    cfg: ExpertConfig,
    controller: Shaping,
    record: RecordConfig,
    state: Mutex<State>,
}

#[pymethods]
impl Expert {
    /// `Expert(env, controller="arm", **settings)`: settings are hire-sim's `ExpertConfig`
    /// keys (`noise`, `recovery_prob`, `fault`, `approach_offset_prob`; defaults as in
    /// hire-bench's demos). `controller`: `"arm"` (the hybrid command as the arm's command,
    /// shaped by the arm's own 1 kHz interpolator and force loop) or `"selection-hybrid"`
    /// (hire-ime's controller stepped once per 20 ms).
    #[new]
    #[pyo3(signature = (env, controller="arm", **settings))]
    fn py_new(
        env: PyRef<'_, SimEnv>,
        controller: &str,
        settings: Option<Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let controller = match controller {
            "arm" => Shaping::Arm,
            "selection-hybrid" => Shaping::SelectionHybrid,
            other => {
                return Err(err(format!(
                    "controller = {other:?}: expected \"arm\" or \"selection-hybrid\""
                )))
            }
        };
        let cfg = expert_config(settings.as_ref())?;
        let (arbiter, hybrid_controller) = expert_parts(env.limits()).map_err(crate::err)?;
        Ok(Expert {
            cfg,
            controller,
            record: RecordConfig::default(),
            state: Mutex::new(State {
                episode: None,
                script: None,
                arbiter,
                controller: hybrid_controller,
                auth: Authority::Reasoner,
                chunk: None,
                hybrid: None,
            }),
        })
    }

    /// `act(env) -> action`: the expert's action for the env's next step (the env's episode
    /// is read, including the privileged truth the scripted experts use).
    fn act<'py>(&self, py: Python<'py>, env: PyRef<'py, SimEnv>) -> PyResult<Bound<'py, PyDict>> {
        let envr: &SimEnv = &env;
        let cmd = py.detach(|| {
            let ep = envr.lock();
            let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
            let st = &mut *st;
            let sim = &ep.sim;
            if st.episode != Some(ep.episode) || st.script.is_none() {
                st.script = Some(script_for(sim, &self.cfg));
                st.arbiter.reset();
                st.controller.reset();
                st.auth = Authority::Reasoner;
                st.chunk = None;
                st.episode = Some(ep.episode);
            }
            let script = st.script.as_mut().expect("built above");
            let mut switched = false;
            let mut script_auth = st.auth;
            for s in &ep.last {
                script_auth = st.arbiter.update(s);
                if script_auth != st.auth {
                    switched = true;
                    st.auth = script_auth;
                }
            }
            if switched {
                st.controller.reset();
                if st.auth == Authority::Reasoner {
                    st.chunk = None;
                }
            }
            // The scripts advance at 1 kHz (their integrators step by the physics dt): tick once
            // per physics step of the coming control period, on the state at its start.
            for _ in 0..envr.substeps() {
                if script.tick(sim, script_auth).request_release {
                    st.arbiter.request_release();
                }
            }
            let t = sim.time();
            let hybrid = match st.auth {
                Authority::Reasoner => {
                    if st.chunk.is_none() || switched || t.as_micros() % 200_000 == 0 {
                        st.chunk = Some(make_chunk(script.as_ref(), t, &self.record));
                    }
                    let next =
                        Instant::from_micros(t.as_micros() + (CONTROL_DT * 1e6).round() as u64);
                    let a = st.chunk.as_ref().and_then(|c| c.sample(next));
                    a.map(|a| HybridCommand::motion(a.tcp_target, a.gripper))
                }
                Authority::Executor => Some(script.contact(sim)),
            }
            .or_else(|| st.hybrid.clone())
            .unwrap_or_else(|| HybridCommand::motion(sim.tcp_pose(), sim.robot_state().gripper));
            st.hybrid = Some(hybrid.clone());
            let state = sim.robot_state();
            let limits = envr.limits();
            let bc = match self.controller {
                Shaping::Arm => limits.command(&hybrid),
                Shaping::SelectionHybrid => st.controller.step(&hybrid, &state, CONTROL_DT),
            };
            limits
                .clamp(&bc)
                .unwrap_or_else(|_| limits.hold(&state.tcp_pose, state.gripper))
        });
        command_to_dict(py, &cmd)
    }

    /// Whether the script has nothing left to do (hire-sim's expert loop ends its episode
    /// then).
    #[getter]
    fn finished(&self) -> bool {
        let st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.script.as_ref().is_some_and(|s| s.finished())
    }

    /// The expert's labels of the last `act`: `authority` (`reasoner` / `executor`), the
    /// current target `chunk` (poses `[H, 7]`, grippers `[H]`, `t0`, `dt`; reasoner only) and
    /// the `hybrid` command (pose, wrench, force axes, frame, gripper) it commanded.
    fn labels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let d = PyDict::new(py);
        d.set_item(
            "authority",
            match st.auth {
                Authority::Reasoner => "reasoner",
                Authority::Executor => "executor",
            },
        )?;
        match (&st.chunk, st.auth) {
            (Some(c), Authority::Reasoner) => {
                let c_d = PyDict::new(py);
                let poses: Vec<[f64; 7]> = c
                    .actions
                    .iter()
                    .map(|a| pose_to_array(&a.tcp_target))
                    .collect();
                let g: Vec<f64> = c.actions.iter().map(|a| a.gripper).collect();
                c_d.set_item("poses", crate::convert::arr2(py, &poses)?)?;
                c_d.set_item("gripper", arr1(py, &g))?;
                c_d.set_item("t0", c.t0.as_secs_f64())?;
                c_d.set_item("dt", c.dt)?;
                d.set_item("chunk", c_d)?;
            }
            _ => d.set_item("chunk", py.None())?,
        }
        match &st.hybrid {
            Some(h) => d.set_item("hybrid", crate::projection::hybrid_to_dict(py, h)?)?,
            None => d.set_item("hybrid", py.None())?,
        }
        Ok(d)
    }
}

/// `run_expert_episode(task, seed, overlay=None, overlay_file=None, **settings)`: one episode
/// of hire-sim's own 1 kHz expert loop (`hire_sim::expert::run_episode`, hire-bench's
/// arbiter and controller), without images. Returns `{"stages", "metrics", "duration_s",
/// "success"}`: the reference for the expert through the Python API.
#[pyfunction]
#[pyo3(signature = (task, seed, overlay=None, overlay_file=None, **settings))]
pub fn run_expert_episode<'py>(
    py: Python<'py>,
    task: &str,
    seed: u64,
    overlay: Option<Bound<'py, PyDict>>,
    overlay_file: Option<PathBuf>,
    settings: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind: TaskKind = task.parse().map_err(crate::err)?;
    let cfg = sim_config(task, overlay.as_ref(), overlay_file)?;
    let ecfg = expert_config(settings.as_ref())?;
    let rec = RecordConfig {
        images: false,
        executor_image_stride: 0,
        ..RecordConfig::default()
    };
    let ep = py
        .detach(|| {
            let limits = hire_core::Limits::default();
            let (mut arb, mut ctl) = expert_parts(&limits)?;
            run_episode(kind, seed, &cfg, &ecfg, &rec, &mut arb, &mut ctl)
                .map_err(|e| e.to_string())
        })
        .map_err(crate::err)?;
    let d = PyDict::new(py);
    d.set_item("stages", crate::convert::stages_dict(py, &ep.meta.stages)?)?;
    d.set_item(
        "metrics",
        crate::convert::metrics_dict(py, &ep.meta.metrics)?,
    )?;
    d.set_item("duration_s", ep.meta.duration_s)?;
    d.set_item("success", ep.meta.stages.iter().all(|s| s.success))?;
    Ok(d)
}
