//! The import of a dataset that hire did not write: LeRobot frames, read through a
//! [`Mapping`], → native [`Episode`]s (steps 1–5 of the module docs of [`super`]).
//!
//! [`read_foreign`] reads the frame columns ([`Frames::read`]) and the optional high-rate
//! wrench table ([`read_stream`]), then builds each episode from its frames in time order
//! ([`EpisodeFrames`]): wrench stream → contact intervals → reasoner samples → executor
//! samples → stage outcomes.

use super::convert::{decode_png, pose_of, to_view};
use super::validate::{force_scale, torque_scale};
use super::{bad, Mapping};
use crate::interop::lerobot::manifest_for;
use crate::interop::table::{layout, Table};
use crate::interop::Result;
use hire_core::config::PartConfig;
use hire_core::dataset::{
    ContactInterval, Episode, EpisodeMeta, ExecutorSample, ReasonerSample, StageOutcome,
};
use hire_core::registry::ArbiterPlugin;
use hire_core::{
    Action, ActionChunk, Authority, ContactEntry, Frame, HybridCommand, Image, Instant,
    Observation, Pose, RobotState, Twist, Wrench, WrenchSample,
};
use hire_sim::dataset::Manifest;
use nalgebra::{Vector3, Vector6};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// A high-rate wrench table by episode: `(time (s), 6 values)` rows.
type StreamTable = BTreeMap<i64, Vec<(f64, Vec<f64>)>>;

/// PNG bytes per frame of one camera (`None` where a frame has no image).
type ImageColumn = Vec<Option<Vec<u8>>>;

/// The mapped columns of the `data/` table, one entry per frame.
struct Frames {
    ep: Vec<i64>,
    t: Vec<f64>,
    task: Vec<i64>,
    state: Vec<Vec<f64>>,
    action: Vec<Vec<f64>>,
    wrench: Vec<Vec<f64>>,
    global: Option<ImageColumn>,
    wrist: Option<ImageColumn>,
}

impl Frames {
    /// The columns `m` names, from `<dir>/data`.
    fn read(dir: &Path, m: &Mapping) -> Result<Frames> {
        let data = Table::read_dir(&dir.join("data"))?;
        let img_col = |key: &Option<String>| -> Result<Option<ImageColumn>> {
            key.as_ref().map(|k| data.image_bytes(k)).transpose()
        };
        Ok(Frames {
            ep: data.i64("episode_index")?,
            t: data
                .f64_rows("timestamp")?
                .into_iter()
                .map(|v| v.first().copied().unwrap_or(0.0))
                .collect(),
            task: if data.has("task_index") {
                data.i64("task_index")?
            } else {
                vec![0; data.rows]
            },
            state: data.f64_rows(&m.state.key)?,
            action: data.f64_rows(&m.action.key)?,
            wrench: data.f64_rows(&m.wrench.key)?,
            global: img_col(&m.cameras.global)?,
            wrist: img_col(&m.cameras.wrist)?,
        })
    }

    /// Frame rows by episode, each in time order.
    fn by_episode(&self) -> BTreeMap<i64, Vec<usize>> {
        let mut by_ep: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
        for (i, e) in self.ep.iter().enumerate() {
            by_ep.entry(*e).or_default().push(i);
        }
        for rows in by_ep.values_mut() {
            rows.sort_by(|a, b| self.t[*a].total_cmp(&self.t[*b]));
        }
        by_ep
    }
}

/// The optional high-rate wrench table of `m.wrench.stream`, by episode.
fn read_stream(dir: &Path, m: &Mapping) -> Result<Option<StreamTable>> {
    let (Some(s), Some(k)) = (&m.wrench.stream, &m.wrench.stream_key) else {
        return Ok(None);
    };
    let p = dir.join(s);
    if !p.is_dir() {
        return Err(bad(
            "wrench.stream",
            Some(s),
            format!("no table dir {}", p.display()),
        ));
    }
    let t = Table::read_dir(&p)?;
    if !t.has(k) {
        return Err(bad(
            "wrench.stream_key",
            Some(k),
            format!("the stream table {} has no column `{k}`", p.display()),
        ));
    }
    let eps = t.i64("episode_index")?;
    let ts = t.f64_rows("timestamp")?;
    let vs = t.f64_rows(k)?;
    let mut out: StreamTable = BTreeMap::new();
    for ((e, tt), v) in eps.into_iter().zip(ts).zip(vs) {
        out.entry(e)
            .or_default()
            .push((tt.first().copied().unwrap_or(0.0), v));
    }
    Ok(Some(out))
}

/// Import a dataset that hire did not write, through `m` (see the module docs).
pub fn read_foreign(dir: &Path, info: &Value, m: &Mapping) -> Result<(Manifest, Vec<Episode>)> {
    m.validate(&info["features"])?;
    let kind: hire_sim::TaskKind = m
        .task
        .parse()
        .map_err(|_| bad("task", None, format!("unknown task `{}`", m.task)))?;
    let f = Frames::read(dir, m)?;
    let tasks = read_task_names(dir);
    let by_ep = f.by_episode();
    let stream = read_stream(dir, m)?;
    let arb_part = PartConfig::inline("contact-hysteresis", toml::Table::new());
    let mut episodes = vec![];
    for (ei, rows) in &by_ep {
        let ep = EpisodeFrames {
            f: &f,
            m,
            rows,
            fs: force_scale(&m.wrench.force_unit).unwrap_or(1.0),
            ms: torque_scale(&m.wrench.torque_unit).unwrap_or(1.0),
        };
        let wrench = ep.wrench_stream(stream.as_ref().and_then(|s| s.get(ei)))?;
        let mut arb = ArbiterPlugin::build(&arb_part).map_err(|e| layout(dir, e.to_string()))?;
        let (intervals, t_end) = ep.contact_intervals(&wrench, arb.as_mut(), kind)?;
        let instruction = m.instruction.clone().unwrap_or_else(|| {
            let ti = f.task[rows[0]];
            tasks.get(ti as usize).cloned().unwrap_or_default()
        });
        let reasoner = ep.reasoner_samples(&wrench, &intervals, &instruction, t_end)?;
        let executor = ep.executor_samples(&wrench, &intervals)?;
        let t0 = f.t[rows[0]];
        episodes.push(Episode {
            meta: EpisodeMeta {
                task: m.task.clone(),
                seed: *ei as u64,
                instruction,
                stages: kind
                    .stage_names()
                    .iter()
                    .map(|n| StageOutcome {
                        name: n.to_string(),
                        success: m.successful,
                        t: m.successful.then(|| Instant::from_secs_f64(t_end.max(0.0))),
                    })
                    .collect(),
                metrics: BTreeMap::new(),
                duration_s: t_end - t0,
            },
            wrench,
            reasoner,
            executor,
            intervals,
        });
    }
    if episodes.is_empty() {
        return Err(layout(&dir.join("data"), "no frames"));
    }
    let stages = kind.stage_names().iter().map(|s| s.to_string()).collect();
    let manifest = manifest_for(&m.task, stages, &episodes);
    Ok((manifest, episodes))
}

/// The frames of one episode (`rows`, in time order) and the unit scales of the wrench.
struct EpisodeFrames<'a> {
    f: &'a Frames,
    m: &'a Mapping,
    rows: &'a [usize],
    /// N per force unit.
    fs: f64,
    /// N·m per torque unit.
    ms: f64,
}

impl EpisodeFrames<'_> {
    /// The state pose of frame `i`.
    fn pose_at(&self, i: usize) -> Pose {
        pose_of(&self.f.state[i], &self.m.state)
    }

    /// The latest frame at or before `t` (the first one before the episode starts).
    fn frame_at(&self, t: f64) -> usize {
        let k = self.rows.partition_point(|r| self.f.t[*r] <= t + 1e-9);
        self.rows[k.saturating_sub(1)]
    }

    /// The frame nearest `t`.
    fn nearest(&self, t: f64) -> usize {
        let f = self.f;
        *self
            .rows
            .iter()
            .min_by(|a, b| (f.t[**a] - t).abs().total_cmp(&(f.t[**b] - t).abs()))
            .unwrap_or(&self.rows[0])
    }

    /// A mapped wrench row in N, N·m and the TCP frame (world rows rotated by the pose of
    /// frame `at`).
    fn to_tcp(&self, v: &[f64], at: usize) -> Result<Wrench> {
        let (m, fs, ms) = (self.m, self.fs, self.ms);
        if v.len() != 6 {
            return Err(bad(
                "wrench.key",
                Some(&m.wrench.key),
                format!("a row has {} values, expected 6", v.len()),
            ));
        }
        let w = Vector6::new(
            v[0] * fs,
            v[1] * fs,
            v[2] * fs,
            v[3] * ms,
            v[4] * ms,
            v[5] * ms,
        );
        Ok(if m.wrench.frame == "world" {
            // world -> tcp: rotate both parts by the inverse orientation (no lever arm).
            let r = self.pose_at(at).rotation.inverse();
            let f3 = r * Vector3::new(w[0], w[1], w[2]);
            let m3 = r * Vector3::new(w[3], w[4], w[5]);
            Wrench::new(Frame::Tcp, f3, m3)
        } else {
            Wrench::from_vector(Frame::Tcp, w)
        })
    }

    /// 1. The wrench stream: the episode's rows of the stream table in time order, else one
    ///    sample per frame.
    fn wrench_stream(&self, stream: Option<&Vec<(f64, Vec<f64>)>>) -> Result<Vec<WrenchSample>> {
        let mut wrench = vec![];
        match stream {
            Some(st) => {
                let mut st = st.clone();
                st.sort_by(|a, b| a.0.total_cmp(&b.0));
                for (t, v) in &st {
                    wrench.push(WrenchSample {
                        t: Instant::from_secs_f64(t.max(0.0)),
                        wrench: self.to_tcp(v, self.frame_at(*t))?,
                    });
                }
            }
            None => {
                for r in self.rows {
                    wrench.push(WrenchSample {
                        t: Instant::from_secs_f64(self.f.t[*r].max(0.0)),
                        wrench: self.to_tcp(&self.f.wrench[*r], *r)?,
                    });
                }
            }
        }
        Ok(wrench)
    }

    /// 2. Contact intervals where the arbiter hands authority to the executor, the last one
    ///    closed at the episode's end; also returns that end (s).
    fn contact_intervals(
        &self,
        wrench: &[WrenchSample],
        arb: &mut dyn hire_core::AuthorityArbiter,
        kind: hire_sim::TaskKind,
    ) -> Result<(Vec<ContactInterval>, f64)> {
        let mut intervals: Vec<ContactInterval> = vec![];
        let mut open: Option<usize> = None;
        for (k, s) in wrench.iter().enumerate() {
            let a = arb.update(s);
            match (a, open) {
                (Authority::Executor, None) => {
                    open = Some(intervals.len());
                    let lo = s.t.0.saturating_sub(50_000);
                    intervals.push(ContactInterval {
                        start: s.t,
                        end: s.t,
                        entry: ContactEntry {
                            t: s.t,
                            tcp_pose: self.pose_at(self.frame_at(s.t.as_secs_f64())),
                            trace: wrench[..=k]
                                .iter()
                                .filter(|x| x.t.0 > lo)
                                .copied()
                                .collect(),
                        },
                        manifold: kind.manifold().into(),
                        manifold_params: BTreeMap::new(),
                    });
                }
                (Authority::Reasoner, Some(j)) => {
                    intervals[j].end = s.t;
                    open = None;
                }
                _ => {}
            }
        }
        let rows = self.rows;
        let t_end = self.f.t[*rows.last().unwrap_or(&rows[0])]
            .max(wrench.last().map_or(0.0, |s| s.t.as_secs_f64()));
        if let Some(j) = open {
            intervals[j].end = Instant::from_secs_f64(t_end);
        }
        Ok((intervals, t_end))
    }

    /// The robot state at frame `i`, time `t`, with the latest sensed wrench.
    fn state_of(&self, wrench: &[WrenchSample], i: usize, t: Instant) -> RobotState {
        let s = &self.f.state[i];
        let m = self.m;
        let k = wrench.partition_point(|s| s.t <= t);
        let latest = wrench
            .get(k.saturating_sub(1))
            .map_or(Wrench::zero(Frame::Tcp), |s| s.wrench);
        RobotState {
            t,
            tcp_pose: self.pose_at(i),
            tcp_twist: m.state.twist.map_or(Twist::zero(Frame::World), |k| {
                Twist::new(
                    Frame::World,
                    Vector3::new(s[k], s[k + 1], s[k + 2]),
                    Vector3::new(s[k + 3], s[k + 4], s[k + 5]),
                )
            }),
            wrench_tcp: latest,
            gripper: m.state.gripper.map_or(1.0, |k| s[k]),
        }
    }

    /// The recorded action of frame `i`.
    fn action_at(&self, i: usize) -> Action {
        let a = &self.f.action[i];
        Action {
            tcp_target: pose_of(a, &self.m.action),
            gripper: self.m.action.gripper.map_or(1.0, |k| a[k]),
        }
    }

    /// The view `name` (`global` or `wrist`) of frame `i`, decoded and resampled.
    fn view(&self, name: &str, i: usize) -> Result<Option<Image>> {
        let (col, key) = if name == "global" {
            (&self.f.global, &self.m.cameras.global)
        } else {
            (&self.f.wrist, &self.m.cameras.wrist)
        };
        let (Some(col), Some(key)) = (col, key) else {
            return Ok(None);
        };
        let Some(bytes) = &col[i] else {
            return Ok(None);
        };
        let (w, h, rgb) = decode_png(bytes).map_err(|e| {
            bad(if name == "global" { "cameras.global" } else { "cameras.wrist" }, Some(key), format!("frame {i}: cannot decode the image as PNG ({e}); only PNG image features are read"))
        })?;
        Ok(Some(to_view(name, w, h, &rgb, &self.m.cameras)))
    }

    /// 3. Reasoner samples at `reasoner_hz`: the nearest frame per tick (repeats skipped),
    ///    with the recorded actions at `t + k·chunk_dt` as the target chunk.
    fn reasoner_samples(
        &self,
        wrench: &[WrenchSample],
        intervals: &[ContactInterval],
        instruction: &str,
        t_end: f64,
    ) -> Result<Vec<ReasonerSample>> {
        let (f, m) = (self.f, self.m);
        let in_contact = |t: Instant| intervals.iter().position(|iv| iv.start <= t && t < iv.end);
        let mut reasoner = vec![];
        let period = 1.0 / m.reasoner_hz;
        let t0 = f.t[self.rows[0]];
        let mut k = 0usize;
        while t0 + k as f64 * period <= t_end + 1e-9 {
            let tt = t0 + k as f64 * period;
            k += 1;
            let i = self.nearest(tt);
            let t = Instant::from_secs_f64(f.t[i].max(0.0));
            if reasoner
                .last()
                .is_some_and(|r: &ReasonerSample| r.obs.t == t)
            {
                continue;
            }
            let st = self.state_of(wrench, i, t);
            let mut views = vec![];
            views.extend(self.view("global", i)?);
            views.extend(self.view("wrist", i)?);
            let actions = (1..=m.chunk_len.max(1))
                .map(|j| self.action_at(self.frame_at(f.t[i] + j as f64 * m.chunk_dt)))
                .collect();
            reasoner.push(ReasonerSample {
                obs: Observation {
                    t,
                    views,
                    instruction: instruction.to_string(),
                    tcp_pose: st.tcp_pose,
                    tcp_twist: st.tcp_twist,
                    gripper: st.gripper,
                    wrench: st.wrench_tcp,
                },
                target: ActionChunk {
                    t0: t,
                    dt: m.chunk_dt,
                    actions,
                },
                stage: String::new(),
                decision: None,
                in_contact: in_contact(t).is_some(),
            });
        }
        Ok(reasoner)
    }

    /// 4. Executor samples at `executor_hz` inside each contact interval: the latest frame's
    ///    state, the action pose with the exerted wrench as `W_ref` on the axes where it is
    ///    above 1 N / 0.1 N·m, the wrist view every 5th sample.
    fn executor_samples(
        &self,
        wrench: &[WrenchSample],
        intervals: &[ContactInterval],
    ) -> Result<Vec<ExecutorSample>> {
        let mut executor = vec![];
        let step = 1.0 / self.m.executor_hz;
        for (j, iv) in intervals.iter().enumerate() {
            let (a, b) = (iv.start.as_secs_f64(), iv.end.as_secs_f64());
            let mut n = 0usize;
            while a + n as f64 * step < b {
                let t = Instant::from_secs_f64(a + n as f64 * step);
                let i = self.frame_at(t.as_secs_f64());
                let st = self.state_of(wrench, i, t);
                let act = self.action_at(i);
                // The exerted wrench (world axes) is minus the sensed one, rotated out of the TCP frame.
                let r = st.tcp_pose.rotation;
                let sensed = st.wrench_tcp.as_vector();
                let fw = r * Vector3::new(-sensed[0], -sensed[1], -sensed[2]);
                let mw = r * Vector3::new(-sensed[3], -sensed[4], -sensed[5]);
                let w = Vector6::new(fw.x, fw.y, fw.z, mw.x, mw.y, mw.z);
                let mut axes = [false; 6];
                for (q, ax) in axes.iter_mut().enumerate() {
                    *ax = w[q].abs() > if q < 3 { 1.0 } else { 0.1 };
                }
                let wrist = if n.is_multiple_of(5) {
                    self.view("wrist", i)?
                } else {
                    None
                };
                executor.push(ExecutorSample {
                    state: st,
                    wrist,
                    expert: HybridCommand {
                        pose_target: act.tcp_target,
                        wrench_target: Vector6::from_fn(|q, _| if axes[q] { w[q] } else { 0.0 }),
                        force_axes: axes,
                        frame: nalgebra::Isometry3::identity(),
                        gripper: act.gripper,
                    },
                    interval: j,
                });
                n += 1;
            }
        }
        Ok(executor)
    }
}

/// Task strings by `task_index` from `meta/tasks.parquet` (empty if unreadable).
fn read_task_names(dir: &Path) -> Vec<String> {
    let Ok(t) = Table::read(&dir.join("meta/tasks.parquet")) else {
        return vec![];
    };
    let (Ok(idx), Ok(names)) = (
        t.i64("task_index"),
        t.str("task").or_else(|_| t.str("__index_level_0__")),
    ) else {
        return vec![];
    };
    let mut out = vec![String::new(); idx.iter().map(|i| *i as usize + 1).max().unwrap_or(0)];
    for (i, n) in idx.into_iter().zip(names) {
        if let Some(s) = out.get_mut(i as usize) {
            *s = n;
        }
    }
    out
}
