//! The per-tick recording of an expert's labels into a [`hire_core::dataset::Episode`], shared
//! by the expert's own episodes ([`super::run_episode`]) and by shadow episodes in which
//! someone else acts ([`super::Shadow`]).
//!
//! # What one 1 ms tick records ([`Recorder::tick`])
//! 1. The tick's fresh 100 Hz F/T samples go to the wrench stream and to the expert's
//!    arbiter (and, in a shadow episode, to the actor's arbiter: [`Recorder::tick_with`]); a
//!    switch of the *recorded* authority (the actor's if given, else the expert's) opens a
//!    contact interval (entry pose, the last 20 samples, the script's privileged manifold
//!    parameters) or closes it.
//! 2. The script advances ([`super::Script::tick`]) on its own arbiter's authority; a release
//!    request goes to that arbiter.
//! 3. Every 200 ms (5 Hz): a [`ReasonerSample`] with the observation, the expert's target chunk
//!    (its plan, [`RecordConfig::chunk_len`] waypoints [`RecordConfig::chunk_dt`] apart), stage,
//!    decision point and whether the recorded authority is the executor's.
//! 4. Under recorded executor authority every 20 ms (50 Hz) and at the switch: an [`ExecutorSample`]
//!    with the robot state, the wrist view on every `executor_image_stride`-th sample and the
//!    expert's [`HybridCommand`].
//!
//! The labels are what the expert *would* command in the simulator's current state; whether
//! the expert's command is then executed is the caller's business.

use super::{fault_name, make_chunk, RecordConfig, Script};
use crate::{Sim, TaskKind};
use hire_core::dataset::{ContactInterval, Episode, EpisodeMeta, ExecutorSample, ReasonerSample};
use hire_core::{ActionChunk, Authority, AuthorityArbiter, ContactEntry, HybridCommand};
use hire_core::{Instant, WrenchSample};

/// What the expert labelled at one tick.
#[derive(Debug, Clone)]
pub struct Labels {
    /// The recorded authority after this tick's samples (the actor's arbiter's if the
    /// recording follows one, else the expert's).
    pub auth: Authority,
    /// Whether the authority switched at this tick.
    pub switched: bool,
    /// The 5 Hz target chunk recorded at this tick, if any.
    pub chunk: Option<ActionChunk>,
    /// The 50 Hz contact command recorded at this tick, if any.
    pub hybrid: Option<HybridCommand>,
}

/// Accumulates an episode's wrench stream, reasoner and executor samples and contact
/// intervals, tick by tick.
pub struct Recorder {
    task: TaskKind,
    rec: RecordConfig,
    wrench: Vec<WrenchSample>,
    reasoner: Vec<ReasonerSample>,
    executor: Vec<ExecutorSample>,
    intervals: Vec<ContactInterval>,
    open_interval: Option<ContactInterval>,
    /// The recorded authority.
    auth: Authority,
    /// The expert arbiter's authority (what the script's phases run on).
    script_auth: Authority,
    exec_count: usize,
}

impl Recorder {
    /// An empty recording of a `task` episode.
    pub fn new(task: TaskKind, rec: &RecordConfig) -> Self {
        Recorder {
            task,
            rec: rec.clone(),
            wrench: Vec::new(),
            reasoner: Vec::new(),
            executor: Vec::new(),
            intervals: Vec::new(),
            open_interval: None,
            auth: Authority::Reasoner,
            script_auth: Authority::Reasoner,
            exec_count: 0,
        }
    }

    /// What is recorded.
    pub fn record_config(&self) -> &RecordConfig {
        &self.rec
    }

    /// The recorded authority (the expert arbiter's when the recording follows no actor).
    pub fn authority(&self) -> Authority {
        self.auth
    }

    /// Record one tick at `sim`'s current time, before the physics step: `samples` are the F/T
    /// samples that arrived at this tick (normally none or one). Authority, contact intervals
    /// and the script's phases all follow the expert's `arbiter` (the expert's own episodes).
    pub fn tick(
        &mut self,
        sim: &Sim,
        samples: &[WrenchSample],
        script: &mut dyn Script,
        arbiter: &mut dyn AuthorityArbiter,
    ) -> Labels {
        self.tick_with(sim, samples, script, arbiter, None)
    }

    /// [`Recorder::tick`] for an episode that someone else acts in: the script's phases follow
    /// the expert's `arbiter` (which gets the script's release requests), while the recorded
    /// authority — contact intervals, the 50 Hz contact labels, `in_contact` — follows
    /// `actor`, a replica of the acting policy's arbiter fed the same samples. So while the
    /// policy's executor still has authority after the expert would have released (a policy
    /// that keeps pressing at the latch end-stop), its states get the expert's contact command
    /// for that phase (there: lift out of contact) instead of 5 Hz free-space labels that the
    /// policy's executor never trains on. With `actor = None` this is [`Recorder::tick`].
    pub fn tick_with(
        &mut self,
        sim: &Sim,
        samples: &[WrenchSample],
        script: &mut dyn Script,
        arbiter: &mut dyn AuthorityArbiter,
        mut actor: Option<&mut dyn AuthorityArbiter>,
    ) -> Labels {
        let t = sim.time();
        let tus = t.as_micros();
        let mut switched = false;
        for s in samples {
            self.wrench.push(*s);
            self.script_auth = arbiter.update(s);
            let a = match actor.as_deref_mut() {
                Some(p) => p.update(s),
                None => self.script_auth,
            };
            if a != self.auth {
                switched = true;
                self.auth = a;
                self.on_switch(sim, t, script);
            }
        }
        let tick = script.tick(sim, self.script_auth);
        if tick.request_release {
            arbiter.request_release();
        }
        let mut chunk = None;
        if tus.is_multiple_of(200_000) {
            let target = make_chunk(script, t, &self.rec);
            let obs = if self.rec.images {
                sim.observation()
            } else {
                let mut o = sim.observation_without_images();
                o.views.clear();
                o
            };
            self.reasoner.push(ReasonerSample {
                obs,
                target: target.clone(),
                stage: sim.current_stage(),
                decision: script.decision_point(sim).or_else(|| sim.decision_point()),
                in_contact: self.auth == Authority::Executor,
            });
            chunk = Some(target);
        }
        let mut hybrid = None;
        if self.auth == Authority::Executor && (tus.is_multiple_of(20_000) || switched) {
            let h = script.contact(sim);
            let rec = &self.rec;
            let wrist = (rec.images
                && rec.executor_image_stride > 0
                && self.exec_count.is_multiple_of(rec.executor_image_stride))
            .then(|| sim.render(crate::View::Wrist));
            self.exec_count += 1;
            self.executor.push(ExecutorSample {
                state: sim.robot_state(),
                wrist,
                expert: h.clone(),
                interval: self.intervals.len(),
            });
            hybrid = Some(h);
        }
        Labels {
            auth: self.auth,
            switched,
            chunk,
            hybrid,
        }
    }

    fn on_switch(&mut self, sim: &Sim, t: Instant, script: &dyn Script) {
        match self.auth {
            Authority::Executor => {
                let trace: Vec<WrenchSample> =
                    self.wrench.iter().rev().take(20).rev().cloned().collect();
                self.open_interval = Some(ContactInterval {
                    start: t,
                    end: t,
                    entry: ContactEntry {
                        t,
                        tcp_pose: sim.tcp_pose(),
                        trace,
                    },
                    manifold: self.task.manifold().into(),
                    manifold_params: script.manifold_params(sim),
                });
            }
            Authority::Reasoner => {
                if let Some(mut iv) = self.open_interval.take() {
                    iv.end = t;
                    self.intervals.push(iv);
                }
            }
        }
    }

    /// Close the recording at `sim`'s current time: the open interval ends now; the metadata
    /// holds the stage outcomes, the task metrics, a failure, the script's perturbation and the
    /// sensor dropouts.
    pub fn finish(mut self, sim: &Sim, script: &dyn Script) -> Episode {
        if let Some(mut iv) = self.open_interval.take() {
            iv.end = sim.time();
            self.intervals.push(iv);
        }
        let mut metrics = sim.metrics();
        if let Some(f) = sim.failure() {
            metrics.insert(format!("failure.{f}"), 1.0);
        }
        if let Some(p) = script.perturbation() {
            metrics.insert(format!("perturbation.{}", fault_name(p)), 1.0);
        }
        let faults = sim.sensor_fault_counts();
        metrics.insert("sensor.dropouts".into(), faults[0] as f64);
        Episode {
            meta: EpisodeMeta {
                task: self.task.name().into(),
                seed: sim.seed(),
                instruction: sim.instruction(),
                stages: sim.stage_outcomes(),
                metrics,
                duration_s: sim.time().as_secs_f64(),
            },
            wrench: self.wrench,
            reasoner: self.reasoner,
            executor: self.executor,
            intervals: self.intervals,
        }
    }
}
