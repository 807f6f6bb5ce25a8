//! Rerun (`.rrd`) recordings of expert demos and policy rollouts (feature `rerun`).
//!
//! Everything is logged on the timeline `episode_time` (s since the episode start) under one
//! prefix per episode (`<task>/ep000`, or the cell id for rollouts):
//!
//! | entity | what |
//! |---|---|
//! | `<p>/camera/<view>/depth`, `<p>/camera/<view>/intensity` | camera views: depth (m) as a depth image, intensity (0..1) as a grayscale image |
//! | `<p>/world/tcp` | TCP pose, world ← tcp (m) as a 3-D transform with axes |
//! | `<p>/tcp/position` | TCP x, y, z (m, world) as scalars |
//! | `<p>/wrench/force`, `<p>/wrench/moment`, `<p>/wrench/force_norm` | the 100 Hz wrench stream (N, N·m, TCP frame) |
//! | `<p>/authority` | 1 while the executor has authority, 0 otherwise; with text events at onset/release |
//! | `<p>/ime/rho`, `<p>/ime/delta_perp`, `<p>/ime/w_ref`, `<p>/ime/s` | IME commands: progress ρ (m or rad; demos: ρ − ρ_entry of the expert's target), transverse δ⊥ (m), reference wrench W_ref (task frame, N, N·m), selection S (0/1 per task axis) |
//! | `<p>/events` | stage events (stage reached, decision points, stage changes) as text logs |
//!
//! Demos are recorded from the stored [`Episode`]; rollouts through wrappers around the
//! backend (state, wrench, camera renders, stage status), the reasoner (decisions) and the
//! executor (its commands), plus the episode record's authority intervals at the end.

use super::{InteropError, Result};
use hire_core::config::PartConfig;
use hire_core::dataset::{Episode, StageOutcome};
use hire_core::policy::{ExecutorCommand, ExecutorInput, ExecutorOutput, ReasonerOutput};
use hire_core::registry::ManifoldPlugin;
use hire_core::{
    BackendCommand, Cce, ContactEntry, Executor, Image, ImeCommand, Instant, Observation, Pose,
    Reasoner, RobotState, WrenchLog, WrenchSample,
};
use hire_robot::{ClockKind, ControlMode, EpisodeRecord, RobotBackend, TaskStatus};
use rerun::RecordingStream;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

const TIMELINE: &str = "episode_time";

/// An open `.rrd` file.
#[derive(Clone)]
pub struct Recorder {
    rec: RecordingStream,
    path: PathBuf,
}

impl Recorder {
    /// Create (or overwrite) the recording `path` (a file sink only: no viewer, no server).
    pub fn create(path: &Path) -> Result<Recorder> {
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).map_err(super::io_err(d))?;
        }
        let rec = rerun::RecordingStreamBuilder::new("hire")
            .save(path)
            .map_err(|e| InteropError::Record {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        Ok(Recorder {
            rec,
            path: path.to_path_buf(),
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> InteropError {
        InteropError::Record {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    fn at(&self, t: Instant) {
        self.rec.set_duration_secs(TIMELINE, t.as_secs_f64());
    }

    fn log<A: rerun::AsComponents + ?Sized>(&self, entity: &str, a: &A) -> Result<()> {
        self.rec.log(entity, a).map_err(|e| self.err(e))
    }

    fn scalars(&self, entity: &str, v: &[f64]) -> Result<()> {
        self.log(entity, &rerun::Scalars::new(v.iter().copied()))
    }

    fn text(&self, entity: &str, t: &str, level: &str) -> Result<()> {
        self.log(entity, &rerun::TextLog::new(t).with_level(level))
    }

    /// A camera view: channel 0 as depth (m) when it has 2 channels, the last as intensity.
    pub fn view(&self, p: &str, img: &Image) -> Result<()> {
        if !img.is_consistent() || img.channels == 0 {
            return Ok(());
        }
        let n = img.width * img.height;
        let ch =
            |c: usize| -> Vec<f32> { (0..n).map(|i| img.data[i * img.channels + c]).collect() };
        let res = [img.width as u32, img.height as u32];
        let base = format!("{p}/camera/{}", img.name);
        if img.channels >= 2 {
            let d = ch(0);
            let bytes: Vec<u8> = d.iter().flat_map(|x| x.to_le_bytes()).collect();
            self.log(
                &format!("{base}/depth"),
                &rerun::DepthImage::from_data_type_and_bytes(
                    bytes,
                    res,
                    rerun::ChannelDatatype::F32,
                )
                .with_meter(1.0),
            )?;
        }
        let i = ch(img.channels - 1);
        self.log(
            &format!("{base}/intensity"),
            &rerun::Image::from_elements(&i, res, rerun::ColorModel::L),
        )
    }

    /// The TCP pose (world ← tcp).
    pub fn pose(&self, p: &str, pose: &Pose) -> Result<()> {
        let t = pose.translation.vector;
        let q = pose.rotation.coords;
        self.log(
            &format!("{p}/world/tcp"),
            &rerun::Transform3D::from_translation_rotation(
                [t.x as f32, t.y as f32, t.z as f32],
                rerun::Quaternion::from_xyzw([q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32]),
            ),
        )?;
        self.scalars(&format!("{p}/tcp/position"), &[t.x, t.y, t.z])
    }

    /// One wrench sample.
    pub fn wrench(&self, p: &str, s: &WrenchSample) -> Result<()> {
        let v = s.wrench.as_vector();
        self.scalars(&format!("{p}/wrench/force"), &[v[0], v[1], v[2]])?;
        self.scalars(&format!("{p}/wrench/moment"), &[v[3], v[4], v[5]])?;
        self.scalars(&format!("{p}/wrench/force_norm"), &[s.wrench.force_norm()])
    }

    /// One IME command (ρ, δ⊥, W_ref, S).
    pub fn ime(&self, p: &str, c: &ImeCommand) -> Result<()> {
        self.scalars(&format!("{p}/ime/rho"), &[c.rho])?;
        self.scalars(&format!("{p}/ime/delta_perp"), c.delta_perp.as_slice())?;
        self.scalars(&format!("{p}/ime/w_ref"), c.w_ref.as_slice())?;
        let s: Vec<f64> = c.s.iter().map(|b| f64::from(u8::from(*b))).collect();
        self.scalars(&format!("{p}/ime/s"), &s)
    }

    fn authority(&self, p: &str, on: bool, what: &str) -> Result<()> {
        self.scalars(&format!("{p}/authority"), &[if on { 1.0 } else { 0.0 }])?;
        self.text(&format!("{p}/events"), what, "INFO")
    }

    /// Record a stored episode (an expert demo) under prefix `p`. `manifold` is the policy's
    /// manifold part for the task (e.g. `[policy.manifold.latch]` of `configs/hire.toml`),
    /// through whose chart the expert's commands become IME commands; without it the
    /// interval's manifold type with default parameters is used.
    pub fn episode(&self, p: &str, ep: &Episode, manifold: Option<&PartConfig>) -> Result<()> {
        self.rec.reset_time();
        for s in &ep.wrench {
            self.at(s.t);
            self.wrench(p, s)?;
        }
        let mut stage = String::new();
        for r in &ep.reasoner {
            self.at(r.obs.t);
            self.pose(p, &r.obs.tcp_pose)?;
            for v in &r.obs.views {
                self.view(p, v)?;
            }
            if r.stage != stage {
                stage = r.stage.clone();
                self.text(&format!("{p}/events"), &format!("stage: {stage}"), "DEBUG")?;
            }
            if let Some(d) = &r.decision {
                let class = d.classes.get(d.label).map_or("?", |s| s.as_str());
                self.text(
                    &format!("{p}/events"),
                    &format!("decision {}: {class}", d.name),
                    "DEBUG",
                )?;
            }
        }
        self.at(Instant::ZERO);
        self.authority(p, false, "start: reasoner")?;
        let mut manifolds: Vec<Option<(Box<dyn hire_core::InteractionManifold>, f64)>> = vec![];
        for iv in &ep.intervals {
            let part = manifold
                .cloned()
                .unwrap_or_else(|| PartConfig::inline(iv.manifold.as_str(), toml::Table::new()));
            match ManifoldPlugin::build(&part, &iv.entry) {
                Ok(m) => {
                    let rho0 = m.chart(&iv.entry.tcp_pose).0;
                    manifolds.push(Some((m, rho0)));
                }
                Err(e) => {
                    self.at(iv.start);
                    self.text(
                        &format!("{p}/events"),
                        &format!("no IME commands for this interval: {e}"),
                        "WARN",
                    )?;
                    manifolds.push(None);
                }
            }
        }
        for iv in &ep.intervals {
            self.at(iv.start);
            self.authority(
                p,
                true,
                &format!("executor onset ({} manifold)", iv.manifold),
            )?;
            self.at(iv.end);
            self.authority(p, false, "release: reasoner")?;
        }
        for x in &ep.executor {
            self.at(x.state.t);
            self.pose(p, &x.state.tcp_pose)?;
            if let Some(w) = &x.wrist {
                self.view(p, w)?;
            }
            if let Some(Some((m, rho0))) = manifolds.get(x.interval) {
                let t = hire_ime::network::targets::extract_target(&x.expert, m.as_ref(), *rho0);
                self.ime(
                    p,
                    &ImeCommand {
                        rho: t.rho_rel,
                        delta_perp: t.delta_perp,
                        w_ref: t.w_ref,
                        s: t.s,
                    },
                )?;
            }
        }
        self.stages(p, &ep.meta.stages)
    }

    /// Log an event for each completed stage, at the time it was reached.
    fn stages(&self, p: &str, stages: &[StageOutcome]) -> Result<()> {
        for s in stages {
            if let (true, Some(t)) = (s.success, s.t) {
                self.at(t);
                self.text(
                    &format!("{p}/events"),
                    &format!("stage {} reached", s.name),
                    "INFO",
                )?;
            }
        }
        Ok(())
    }

    /// Log what the episode record adds after a rollout: authority intervals, holds, stages.
    pub fn rollout_end(&self, p: &str, r: &EpisodeRecord) -> Result<()> {
        self.at(Instant::ZERO);
        self.authority(p, false, "start: reasoner")?;
        for iv in &r.telemetry.intervals {
            self.at(iv.start);
            self.authority(
                p,
                true,
                &format!("executor onset (CCE latched {}x)", iv.cce_latches),
            )?;
            if let Some(e) = iv.end {
                self.at(e);
                self.authority(p, false, "release: reasoner")?;
            }
        }
        for h in &r.holds {
            self.at(h.t);
            self.text(
                &format!("{p}/events"),
                &format!("safe hold: {:?} ({})", h.cause, h.detail),
                "WARN",
            )?;
        }
        self.stages(p, &r.stages)?;
        self.at(Instant::from_secs_f64(r.duration_s));
        self.text(&format!("{p}/events"), &format!("end: {:?}", r.end), "INFO")
    }

    /// Flush everything to the file.
    pub fn finish(self) -> Result<()> {
        self.rec.flush_blocking().map_err(|e| self.err(e))
    }
}

/// Shared "now" between the wrappers of one rollout (the last backend state time), and the
/// first error a wrapper hit (logging never fails the rollout itself).
#[derive(Clone)]
struct Shared {
    r: Recorder,
    p: String,
    now: Arc<Mutex<(Instant, Option<String>)>>,
}

impl Shared {
    fn now(&self) -> Instant {
        self.now.lock().map(|g| g.0).unwrap_or(Instant::ZERO)
    }
    fn set_now(&self, t: Instant) {
        if let Ok(mut g) = self.now.lock() {
            g.0 = t;
        }
    }
    fn keep(&self, r: Result<()>) {
        if let (Err(e), Ok(mut g)) = (r, self.now.lock()) {
            g.1.get_or_insert_with(|| e.to_string());
        }
    }
}

/// A backend that records what passes through it.
pub struct RecordingBackend<B> {
    inner: B,
    s: Shared,
    last_pose_t: Option<Instant>,
    reached: Vec<bool>,
}

impl<B: RobotBackend> RobotBackend for RecordingBackend<B> {
    hire_robot::forward_backend!(
        inner: name, clock, reset, send, set_mode, stop, advance, instruction, decision_point
    );
    fn state(&mut self) -> hire_robot::Result<RobotState> {
        let st = self.inner.state()?;
        self.s.set_now(st.t);
        // The pose at 50 Hz is plenty for a viewer.
        if self.last_pose_t.is_none_or(|t| st.t.0 >= t.0 + 20_000) {
            self.last_pose_t = Some(st.t);
            self.s.r.at(st.t);
            self.s.keep(self.s.r.pose(&self.s.p, &st.tcp_pose));
        }
        Ok(st)
    }
    fn poll_wrench(&mut self) -> hire_robot::Result<Option<WrenchSample>> {
        let w = self.inner.poll_wrench()?;
        if let Some(s) = &w {
            self.s.r.at(s.t);
            self.s.keep(self.s.r.wrench(&self.s.p, s));
        }
        Ok(w)
    }
    fn render(&mut self, view: &str) -> hire_robot::Result<Option<Image>> {
        let img = self.inner.render(view)?;
        if let Some(i) = &img {
            self.s.r.at(self.s.now());
            self.s.keep(self.s.r.view(&self.s.p, i));
        }
        Ok(img)
    }
    fn task_status(&mut self) -> TaskStatus {
        let st = self.inner.task_status();
        self.reached.resize(st.stages.len(), false);
        for (i, s) in st.stages.iter().enumerate() {
            if s.success && !self.reached[i] {
                self.reached[i] = true;
                self.s.r.at(s.t.unwrap_or_else(|| self.s.now()));
                self.s.keep(self.s.r.text(
                    &format!("{}/events", self.s.p),
                    &format!("stage {} reached", s.name),
                    "INFO",
                ));
            }
        }
        st
    }
}

/// A reasoner that records its decisions (the first target of each chunk).
struct RecordingReasoner {
    inner: Box<dyn Reasoner>,
    s: Shared,
}

impl Reasoner for RecordingReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        let out = self.inner.reason(obs, log)?;
        if let Some(a) = out.chunk.actions.first() {
            let t = a.tcp_target.translation.vector;
            self.s.r.at(obs.t);
            self.s.keep(
                self.s
                    .r
                    .scalars(&format!("{}/isr/next_target", self.s.p), &[t.x, t.y, t.z]),
            );
        }
        Ok(out)
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
}

/// An executor that records its commands.
struct RecordingExecutor {
    inner: Box<dyn Executor>,
    s: Shared,
}

impl Executor for RecordingExecutor {
    fn activation(&self) -> hire_core::policy::Activation {
        self.inner.activation()
    }
    fn context_mode(&self) -> hire_core::policy::ContextMode {
        self.inner.context_mode()
    }
    fn rate_hz(&self) -> f64 {
        self.inner.rate_hz()
    }
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> hire_core::Result<()> {
        self.inner.begin(entry, cce)
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let out = self.inner.step(input)?;
        self.s.r.at(input.t);
        match &out.command {
            ExecutorCommand::Manifold(c) => self.s.keep(self.s.r.ime(&self.s.p, c)),
            ExecutorCommand::Hybrid(h) => {
                let s: Vec<f64> = h
                    .force_axes
                    .iter()
                    .map(|b| f64::from(u8::from(*b)))
                    .collect();
                self.s.keep(self.s.r.scalars(
                    &format!("{}/ime/w_ref", self.s.p),
                    h.wrench_target.as_slice(),
                ));
                self.s
                    .keep(self.s.r.scalars(&format!("{}/ime/s", self.s.p), &s));
            }
        }
        Ok(out)
    }
}

/// Run one episode of `policy` on `backend` with `rt`, recording it under prefix `p`. The
/// policy's reasoner and executor are wrapped for the run (so it is taken by value).
pub fn record_rollout(
    r: &Recorder,
    p: &str,
    policy: hire_core::Policy,
    backend: Box<dyn RobotBackend>,
    rt: &hire_robot::RuntimeConfig,
    seed: u64,
) -> Result<EpisodeRecord> {
    r.rec.reset_time();
    let s = Shared {
        r: r.clone(),
        p: p.to_string(),
        now: Arc::new(Mutex::new((Instant::ZERO, None))),
    };
    let hire_core::Policy {
        name,
        reasoner,
        executor,
        controller,
        arbiter,
    } = policy;
    let mut policy = hire_core::Policy {
        name,
        reasoner: Box::new(RecordingReasoner {
            inner: reasoner,
            s: s.clone(),
        }),
        executor: executor.map(|x| hire_core::ExecutorParts {
            executor: Box::new(RecordingExecutor {
                inner: x.executor,
                s: s.clone(),
            }),
            manifold: x.manifold,
            projector: x.projector,
        }),
        controller,
        arbiter,
    };
    let mut be = RecordingBackend {
        inner: backend,
        s: s.clone(),
        last_pose_t: None,
        reached: vec![],
    };
    let rec = hire_robot::run_episode(&mut policy, &mut be, rt, seed)
        .map_err(|e| r.err(format!("rollout: {e}")))?;
    r.rollout_end(p, &rec)?;
    if let Some(e) = s.now.lock().ok().and_then(|g| g.1.clone()) {
        return Err(r.err(e));
    }
    Ok(rec)
}

/// Record the expert demos in native dataset dirs: `out` ending in `.rrd` is one file for all
/// of them, anything else a dir with one `<task>.rrd` per dataset. Returns the files written.
///
/// `manifolds` maps a task to the policy's manifold part (see [`Recorder::episode`]).
pub fn record_demos(
    dirs: &[(String, PathBuf)],
    out: &Path,
    manifolds: &std::collections::BTreeMap<String, PartConfig>,
) -> Result<Vec<PathBuf>> {
    let single = out.extension().is_some_and(|e| e == "rrd");
    let mut files = vec![];
    let mut shared: Option<Recorder> = None;
    for (task, dir) in dirs {
        let (_, eps) = hire_sim::dataset::read_dataset(dir)?;
        let r = if single {
            if shared.is_none() {
                shared = Some(Recorder::create(out)?);
                files.push(out.to_path_buf());
            }
            shared.clone().ok_or_else(|| InteropError::Record {
                path: out.to_path_buf(),
                message: "no recorder".into(),
            })?
        } else {
            let f = out.join(format!("{task}.rrd"));
            files.push(f.clone());
            Recorder::create(&f)?
        };
        for (i, ep) in eps.iter().enumerate() {
            r.episode(&format!("{task}/ep{i:03}"), ep, manifolds.get(task))?;
        }
        if !single {
            r.finish()?;
        }
    }
    if let Some(r) = shared {
        r.finish()?;
    }
    Ok(files)
}

/// Roll out every trained cell under `work/checkpoints` once (its first evaluation seed) on the
/// simulator and record them all into `out` (one prefix per cell id). Returns the cell ids.
pub fn record_trained_cells(
    exp: &crate::config::Experiment,
    profile: &crate::config::Profile,
    work: &Path,
    out: &Path,
) -> Result<Vec<String>> {
    let fail = |m: String| InteropError::Record {
        path: out.to_path_buf(),
        message: m,
    };
    let ck = work.join("checkpoints");
    let mut ids = vec![];
    for e in std::fs::read_dir(&ck).map_err(super::io_err(&ck))? {
        let e = e.map_err(super::io_err(&ck))?.path();
        if e.join(".done").exists() {
            ids.push(
                e.file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .to_string(),
            );
        }
    }
    ids.sort();
    if ids.is_empty() {
        return Err(fail(format!(
            "no trained checkpoint under {}",
            ck.display()
        )));
    }
    let r = Recorder::create(out)?;
    for id in &ids {
        let cell = crate::cell::Cell::parse_id(id).map_err(|e| fail(e.to_string()))?;
        let method = exp
            .method(&cell.method, cell.ablation.as_deref())
            .map_err(|e| fail(e.to_string()))?;
        let policy = crate::sim_pipeline::load_policy(&method, &cell.task, cell.seed, &ck.join(id))
            .map_err(|e| fail(format!("{id}: {e}")))?;
        let kind: hire_sim::TaskKind = cell.task.parse().map_err(|e| fail(format!("{e}")))?;
        let seed = cell.seed + crate::sim_pipeline::EVAL_SEED_OFFSET;
        let backend = hire_robot::sim::hire_sim_adapter::hire_sim_backend(
            kind,
            seed,
            hire_sim::SimConfig::default(),
        )
        .map_err(|e| fail(e.to_string()))?;
        let mut rt = hire_robot::RuntimeConfig {
            limits: method.limits_for(&cell.task).clone(),
            ..hire_robot::RuntimeConfig::default()
        };
        rt.episode.max_duration_s = profile.max_episode_s;
        record_rollout(&r, id, policy, Box::new(backend), &rt, seed)?;
    }
    r.finish()?;
    Ok(ids)
}
