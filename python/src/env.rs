//! `SimEnv`: one hire-sim task stepped at the executor's 50 Hz control rate, the core of the
//! Python `gymnasium.Env` classes (`hire/__init__.py`).
//!
//! One `step(action)` executes the action — a [`BackendCommand`], the motion–force command
//! the simulated arm runs (the fields of Flexiv's `SendCartesianMotionForce`) — for
//! [`CONTROL_DT`] = 20 ms, i.e. 20 physics steps of 1 ms, after [`Limits::clamp`] (a
//! non-finite command becomes a hold at the current TCP pose, as in hire-sim's expert loop).
//! The observation then holds the task's camera views, the TCP pose and twist (world frame),
//! the gripper opening, the 100 Hz F/T samples of the step (TCP frame, the wrench the
//! environment exerts on the tool) and the causal window the ISR reads: the episode's wrench
//! log resampled by HIRE's peak-preserving resampler (25 Hz, 20 s, free-space padding before
//! the episode start: `configs/hire.toml`).

use crate::convert::{
    arr1, arr2, decision_dict, defined_metrics_dict, fixed, image_array, pose_from_slice,
    pose_to_array, selection, stages_dict, toml_table, vec6,
};
use crate::err;
use hire_core::{BackendCommand, Image, Limits, PooledHistory, Resampler, WrenchLog, WrenchSample};
use hire_isr::resample::PreStart;
use hire_isr::PeakPreserving;
use hire_sim::{Sim, SimConfig, TaskKind, View};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// Control period of one `step` (s): the executor's 50 Hz rate (docs/architecture.md#rates).
pub const CONTROL_DT: f64 = 0.02;
/// Length of the ISR's causal wrench window (s), HIRE's `window_s`.
pub const WINDOW_S: f64 = 20.0;
/// Bin rate of the ISR's resampled window (Hz), HIRE's peak-preserving resampler.
pub const HISTORY_RATE_HZ: f64 = 25.0;

/// The state of one episode.
pub(crate) struct Episode {
    pub sim: Sim,
    /// The whole 100 Hz F/T stream of the episode so far.
    pub log: WrenchLog,
    /// The samples of the last step, oldest first.
    pub last: Vec<WrenchSample>,
    /// Counts resets, so an expert bound to the env notices a new episode.
    pub episode: u64,
    /// Stages completed so far (for the reward).
    pub completed: usize,
    /// Whether the episode has terminated or been truncated.
    pub over: bool,
}

/// What one observation holds, before it becomes NumPy arrays.
pub(crate) struct Obs {
    views: Vec<Image>,
    pose: [f64; 7],
    twist: [f64; 6],
    gripper: f64,
    wrench: Vec<[f64; 6]>,
    wrench_t_rel: Vec<f64>,
    wrench_valid: Vec<bool>,
    history: PooledHistory,
}

/// One task's simulator behind the Python environment.
#[pyclass(module = "hire._hire")]
pub struct SimEnv {
    task: TaskKind,
    cfg: SimConfig,
    images: bool,
    limits: Limits,
    substeps: usize,
    samples_per_step: usize,
    resampler: PeakPreserving,
    pub(crate) inner: Mutex<Episode>,
}

impl SimEnv {
    /// Build the environment (the Rust API behind `SimEnv(...)`).
    pub fn build(task: &str, cfg: SimConfig, images: bool) -> Result<SimEnv, String> {
        let kind: TaskKind = task
            .parse()
            .map_err(|e: hire_sim::SimError| e.to_string())?;
        let sim = Sim::new(kind, 0, cfg.clone()).map_err(|e| e.to_string())?;
        let dt = sim.dt();
        let substeps = ((CONTROL_DT / dt).round() as usize).max(1);
        let samples_per_step = ((substeps as f64 * dt * cfg.sensor.rate_hz).ceil() as usize).max(1);
        let limits = sim.limits();
        Ok(SimEnv {
            task: kind,
            cfg,
            images,
            limits,
            substeps,
            samples_per_step,
            resampler: PeakPreserving::new(HISTORY_RATE_HZ).with_pre_start(PreStart::FreeSpace),
            inner: Mutex::new(Episode {
                sim,
                log: WrenchLog::default(),
                last: vec![],
                episode: 0,
                completed: 0,
                over: false,
            }),
        })
    }

    pub(crate) fn lock(&self) -> MutexGuard<'_, Episode> {
        // A panic while stepping cannot leave the episode half-updated in a way that matters
        // more than the panic itself; keep serving the (reset-able) state.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Physics steps per control step.
    pub(crate) fn substeps(&self) -> usize {
        self.substeps
    }

    /// The env's limits.
    pub(crate) fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Start a new episode with `seed`.
    pub(crate) fn reset_inner(&self, ep: &mut Episode, seed: u64) -> Result<(), String> {
        ep.sim = Sim::new(self.task, seed, self.cfg.clone()).map_err(|e| e.to_string())?;
        ep.log = WrenchLog::default();
        ep.last.clear();
        ep.episode += 1;
        ep.completed = 0;
        ep.over = false;
        Ok(())
    }

    /// Execute `cmd` for one control period; returns (reward, terminated, truncated).
    pub(crate) fn advance(&self, ep: &mut Episode, cmd: &BackendCommand) -> (f64, bool, bool) {
        ep.last.clear();
        let state = ep.sim.robot_state();
        let bc = self
            .limits
            .clamp(cmd)
            .unwrap_or_else(|_| self.limits.hold(&state.tcp_pose, state.gripper));
        for _ in 0..self.substeps {
            ep.sim.step(&bc);
            if let Some(s) = ep.sim.poll_wrench() {
                ep.last.push(s);
                ep.log.push(s);
            }
            if ep.sim.done() {
                break;
            }
        }
        let stages = ep.sim.stage_outcomes();
        let done_stages = stages.iter().take_while(|s| s.success).count();
        let reward = done_stages.saturating_sub(ep.completed) as f64;
        ep.completed = done_stages;
        let terminated =
            (!stages.is_empty() && stages.iter().all(|s| s.success)) || ep.sim.failure().is_some();
        let truncated = !terminated && ep.sim.time().as_secs_f64() >= ep.sim.horizon_s();
        ep.over = terminated || truncated;
        (reward, terminated, truncated)
    }

    /// The observation now.
    pub(crate) fn observe(&self, ep: &Episode) -> Obs {
        let sim = &ep.sim;
        let st = sim.robot_state();
        let now = sim.time();
        let k = self.samples_per_step;
        let recent: Vec<&WrenchSample> = ep.last.iter().rev().take(k).rev().collect();
        let mut wrench = vec![[0.0; 6]; k];
        let mut wrench_t_rel = vec![0.0; k];
        let mut wrench_valid = vec![false; k];
        for (i, s) in recent.iter().enumerate() {
            let v = s.wrench.as_vector();
            wrench[i] = [v[0], v[1], v[2], v[3], v[4], v[5]];
            wrench_t_rel[i] = now.secs_until(s.t);
            wrench_valid[i] = true;
        }
        let tw = st.tcp_twist.as_vector();
        Obs {
            views: if self.images {
                sim.views().iter().map(|v| sim.render(*v)).collect()
            } else {
                vec![]
            },
            pose: pose_to_array(&st.tcp_pose),
            twist: [tw[0], tw[1], tw[2], tw[3], tw[4], tw[5]],
            gripper: st.gripper,
            wrench,
            wrench_t_rel,
            wrench_valid,
            history: self
                .resampler
                .resample(&ep.log, now, Duration::from_secs_f64(WINDOW_S)),
        }
    }

    fn obs_to_py<'py>(&self, py: Python<'py>, o: Obs) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for img in o.views {
            let (h, w, ch) = (img.height, img.width, img.channels);
            d.set_item(img.name.clone(), image_array(py, img.data, None, h, w, ch)?)?;
        }
        d.set_item("tcp_pose", arr1(py, &o.pose))?;
        d.set_item("tcp_twist", arr1(py, &o.twist))?;
        d.set_item("gripper", arr1(py, &[o.gripper]))?;
        d.set_item("wrench", arr2(py, &o.wrench)?)?;
        d.set_item("wrench_t_rel", arr1(py, &o.wrench_t_rel))?;
        d.set_item("wrench_valid", flags(py, &o.wrench_valid))?;
        d.set_item("history_wrench", arr2(py, &o.history.wrench)?)?;
        d.set_item("history_t_rel", arr1(py, &o.history.t_rel))?;
        d.set_item("history_valid", flags(py, &o.history.valid))?;
        Ok(d)
    }

    fn info<'py>(&self, py: Python<'py>, ep: &Episode) -> PyResult<Bound<'py, PyDict>> {
        let sim = &ep.sim;
        let d = PyDict::new(py);
        d.set_item("t", sim.time().as_secs_f64())?;
        d.set_item("seed", sim.seed())?;
        d.set_item("stage", sim.current_stage())?;
        d.set_item("stages", stages_dict(py, &sim.stage_outcomes())?)?;
        d.set_item("metrics", defined_metrics_dict(py, &sim.metrics())?)?;
        d.set_item("failure", sim.failure())?;
        d.set_item(
            "decision",
            decision_dict(py, sim.decision_point().as_ref())?,
        )?;
        d.set_item("instruction", sim.instruction())?;
        Ok(d)
    }
}

fn flags<'py>(py: Python<'py>, v: &[bool]) -> Bound<'py, PyArray1<i8>> {
    PyArray1::from_vec(py, v.iter().map(|b| *b as i8).collect())
}

/// A `BackendCommand` from the action dict (keys as in `SimEnv.action_keys`).
pub(crate) fn command_from_dict(d: &Bound<'_, PyDict>) -> PyResult<BackendCommand> {
    let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(k)?.ok_or_else(|| {
            err(format!(
                "action: missing key `{k}` (an action has {})",
                ACTION_KEYS.join(", ")
            ))
        })
    };
    for k in d.keys() {
        let name: String = k.extract()?;
        if !ACTION_KEYS.contains(&name.as_str()) {
            return Err(err(format!(
                "action: unknown key `{name}` (an action has {})",
                ACTION_KEYS.join(", ")
            )));
        }
    }
    let pose = |k: &str| -> PyResult<hire_core::Pose> {
        let v = fixed::<7>(
            &get(k)?,
            &format!("action `{k}`"),
            "x, y, z (m), qx, qy, qz, qw",
        )?;
        Ok(pose_from_slice(&v).unwrap_or_else(hire_core::Pose::identity))
    };
    let pair = |k: &str, units: &str| fixed::<2>(&get(k)?, &format!("action `{k}`"), units);
    let gripper = fixed::<1>(&get("gripper")?, "action `gripper`", "opening in [0, 1]")?[0];
    let hold = fixed::<1>(&get("hold")?, "action `hold`", "0 or 1")?[0] != 0.0;
    Ok(BackendCommand {
        pose_target: pose("pose_target")?,
        twist_target: vec6(
            &get("twist_target")?,
            "action `twist_target`",
            "m/s, rad/s, world",
        )?,
        wrench_target: vec6(&get("wrench_target")?, "action `wrench_target`", "N, N·m")?,
        force_axes: selection(&get("force_axes")?, "action `force_axes`")?,
        force_frame: pose("force_frame")?,
        max_vel: pair("max_vel", "m/s, rad/s")?,
        max_acc: pair("max_acc", "m/s², rad/s²")?,
        gripper,
        hold,
    })
}

/// The keys of an action dict.
pub const ACTION_KEYS: [&str; 9] = [
    "pose_target",
    "twist_target",
    "wrench_target",
    "force_axes",
    "force_frame",
    "max_vel",
    "max_acc",
    "gripper",
    "hold",
];

/// A `BackendCommand` as an action dict.
pub(crate) fn command_to_dict<'py>(
    py: Python<'py>,
    c: &BackendCommand,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("pose_target", arr1(py, &pose_to_array(&c.pose_target)))?;
    d.set_item("twist_target", arr1(py, c.twist_target.as_slice()))?;
    d.set_item("wrench_target", arr1(py, c.wrench_target.as_slice()))?;
    d.set_item("force_axes", flags(py, &c.force_axes))?;
    d.set_item("force_frame", arr1(py, &pose_to_array(&c.force_frame)))?;
    d.set_item("max_vel", arr1(py, &c.max_vel))?;
    d.set_item("max_acc", arr1(py, &c.max_acc))?;
    d.set_item("gripper", arr1(py, &[c.gripper]))?;
    d.set_item("hold", c.hold as i64)?;
    Ok(d)
}

/// The `SimConfig` of `hire.make(task, **overlay)`: the overlay keys go to the task's table of
/// hire-sim's `SceneOverlay` (docs/tasks.md#sim-overlays); an `overlay_file` is read first.
pub(crate) fn sim_config(
    task: &str,
    overlay: Option<&Bound<'_, PyDict>>,
    overlay_file: Option<PathBuf>,
) -> PyResult<SimConfig> {
    let mut cfg = SimConfig::default();
    let mut table = match &overlay_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| err(format!("sim overlay {}: {e}", p.display())))?;
            text.parse::<toml::Table>()
                .map_err(|e| err(format!("sim overlay {}: not TOML: {e}", p.display())))?
        }
        None => toml::Table::new(),
    };
    let kw = toml_table(overlay, "sim overlay keyword")?;
    if !kw.is_empty() {
        let t = table
            .entry(task.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(t) = t {
            t.extend(kw);
        }
    }
    if !table.is_empty() {
        let name = match &overlay_file {
            Some(p) => format!("{} + hire.make keyword arguments", p.display()),
            None => "hire.make keyword arguments".to_string(),
        };
        let text = toml::to_string(&table).map_err(|e| err(format!("sim overlay: {e}")))?;
        cfg.overlay = hire_sim::SceneOverlay::from_toml_str(&text, &name).map_err(crate::err)?;
    }
    Ok(cfg)
}

#[pymethods]
impl SimEnv {
    /// `SimEnv(task, overlay=None, overlay_file=None, images=True)`: task `latch`,
    /// `connector` or `transparent`; `overlay` a dict of the task's sim-overlay keys (a number
    /// or `[lo, hi]` each); `images=False` leaves the camera views out of the observations.
    #[new]
    #[pyo3(signature = (task, overlay=None, overlay_file=None, images=true))]
    fn py_new(
        task: &str,
        overlay: Option<Bound<'_, PyDict>>,
        overlay_file: Option<PathBuf>,
        images: bool,
    ) -> PyResult<Self> {
        // Check the task name first, so a bad name is reported as such.
        task.parse::<TaskKind>().map_err(crate::err)?;
        let cfg = sim_config(task, overlay.as_ref(), overlay_file)?;
        SimEnv::build(task, cfg, images).map_err(crate::err)
    }

    /// Task name.
    #[getter]
    fn task(&self) -> &'static str {
        self.task.name()
    }

    /// Stage names in task order.
    #[getter]
    fn stage_names(&self) -> Vec<&'static str> {
        self.task.stage_names().to_vec()
    }

    /// The camera views in the observations (`[]` with `images=False`).
    #[getter]
    fn views(&self) -> Vec<&'static str> {
        if !self.images {
            return vec![];
        }
        self.lock().sim.views().iter().map(|v| v.name()).collect()
    }

    /// Image shape `(height, width, channels)`; channel 0 depth (m), 1 intensity [0, 1].
    #[getter]
    fn image_shape(&self) -> (usize, usize, usize) {
        let c = &self.cfg.camera;
        (c.height, c.width, 2)
    }

    /// Depth of a ray that hits nothing (m).
    #[getter]
    fn camera_far(&self) -> f64 {
        self.cfg.camera.far
    }

    /// Control period of one step (s).
    #[getter]
    fn control_dt(&self) -> f64 {
        self.substeps as f64 * self.lock().sim.dt()
    }

    /// Physics steps per control step.
    #[getter]
    #[pyo3(name = "substeps")]
    fn py_substeps(&self) -> usize {
        self.substeps
    }

    /// F/T samples per step (rows of `wrench`).
    #[getter]
    fn samples_per_step(&self) -> usize {
        self.samples_per_step
    }

    /// F/T sample rate (Hz).
    #[getter]
    fn sensor_rate_hz(&self) -> f64 {
        self.cfg.sensor.rate_hz
    }

    /// Bins of the ISR window (rows of `history_wrench`).
    #[getter]
    fn history_bins(&self) -> usize {
        hire_isr::resample::num_bins(Duration::from_secs_f64(WINDOW_S), HISTORY_RATE_HZ)
    }

    /// The episode horizon (s).
    #[getter]
    fn horizon_s(&self) -> f64 {
        self.lock().sim.horizon_s()
    }

    /// The instruction.
    #[getter]
    fn instruction(&self) -> String {
        self.lock().sim.instruction()
    }

    /// The TCP home pose `[x, y, z, qx, qy, qz, qw]`.
    #[getter]
    fn home(&self) -> [f64; 7] {
        pose_to_array(&self.lock().sim.home())
    }

    /// The command limits (hire_core::Limits) as a dict.
    #[getter]
    fn limits_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        crate::projection::limits_to_dict(py, &self.limits)
    }

    /// Simulated time (s).
    #[getter]
    fn time(&self) -> f64 {
        self.lock().sim.time().as_secs_f64()
    }

    /// `reset(seed) -> (obs, info)`: a new episode randomized by `seed`.
    fn reset<'py>(&self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyTuple>> {
        let (obs, ep_ok) = py.detach(|| {
            let mut ep = self.lock();
            let r = self.reset_inner(&mut ep, seed);
            (r.as_ref().ok().map(|_| self.observe(&ep)), r)
        });
        ep_ok.map_err(crate::err)?;
        let obs = obs.ok_or_else(|| err("reset failed"))?;
        let o = self.obs_to_py(py, obs)?;
        let info = self.info(py, &self.lock())?;
        PyTuple::new(py, [o.into_any(), info.into_any()])
    }

    /// `step(action) -> (obs, reward, terminated, truncated, info)`. The reward is the number
    /// of task stages completed during the step.
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: &Bound<'py, PyDict>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let cmd = command_from_dict(action)?;
        let out = py.detach(|| {
            let mut ep = self.lock();
            if ep.over {
                return Err("the episode is over (terminated or truncated): call reset() first");
            }
            let r = self.advance(&mut ep, &cmd);
            Ok((r, self.observe(&ep)))
        });
        let ((reward, terminated, truncated), obs) = out.map_err(crate::err)?;
        let o = self.obs_to_py(py, obs)?;
        let info = self.info(py, &self.lock())?;
        PyTuple::new(
            py,
            [
                o.into_any(),
                reward.into_pyobject(py)?.into_any(),
                pyo3::types::PyBool::new(py, terminated)
                    .to_owned()
                    .into_any(),
                pyo3::types::PyBool::new(py, truncated)
                    .to_owned()
                    .into_any(),
                info.into_any(),
            ],
        )
    }

    /// Both camera views now (whatever the task observes), `{"global": [H, W, 2], "wrist":
    /// [H, W, 2]}` float32, for rendering.
    fn render_views<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let imgs = py.detach(|| {
            let ep = self.lock();
            [View::Global, View::Wrist].map(|v| ep.sim.render(v))
        });
        let d = PyDict::new(py);
        for img in imgs {
            let (h, w, c) = (img.height, img.width, img.channels);
            d.set_item(img.name.clone(), image_array(py, img.data, None, h, w, c)?)?;
        }
        Ok(d)
    }

    /// A safe hold at the current TCP pose, as an action dict (the "do nothing" action).
    fn hold_action<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let st = self.lock().sim.robot_state();
        command_to_dict(py, &self.limits.hold(&st.tcp_pose, st.gripper))
    }

    /// The keys of an action dict.
    #[getter]
    fn action_keys<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        PyList::new(py, ACTION_KEYS)
    }

    /// `bench_steps(n, seed)`: run `n` steps of a hold action (reset with `seed` first, and
    /// again whenever an episode ends) entirely in Rust, building every observation as `step`
    /// does but without converting it to NumPy; returns the wall-clock seconds. The
    /// reference for the Python API's overhead (same binary, same build).
    fn bench_steps(&self, py: Python<'_>, n: usize, seed: u64) -> PyResult<f64> {
        py.detach(|| {
            let mut ep = self.lock();
            self.reset_inner(&mut ep, seed)?;
            let start = std::time::Instant::now();
            for _ in 0..n {
                if ep.over {
                    self.reset_inner(&mut ep, seed)?;
                }
                let st = ep.sim.robot_state();
                let cmd = self.limits.hold(&st.tcp_pose, st.gripper);
                self.advance(&mut ep, &cmd);
                let obs = self.observe(&ep);
                std::hint::black_box(&obs.history);
                std::hint::black_box(&obs.views);
            }
            Ok(start.elapsed().as_secs_f64())
        })
        .map_err(|e: String| err(e))
    }
}
