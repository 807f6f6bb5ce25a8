//! The expert in the loop: a task's scripted expert *shadows* an episode that something else
//! (a trained policy through hire-robot's runtime) drives, and records at every tick what it
//! would command in the state the simulator is actually in (DAgger-style labels).
//!
//! ```
//! use hire_sim::expert::{RecordConfig, Shadow};
//! use hire_sim::testing::HysteresisArbiter;
//! use hire_sim::{Sim, SimConfig, TaskKind};
//! let mut sim = Sim::new(TaskKind::Latch, 3, SimConfig::default()).unwrap();
//! let rec = RecordConfig { images: false, ..Default::default() };
//! let mut shadow = Shadow::new(&sim, &rec, Box::new(HysteresisArbiter::default()));
//! let hold = sim.limits().hold(&sim.tcp_pose(), 0.0);
//! for _ in 0..500 {
//!     let s = sim.poll_wrench();
//!     shadow.tick(&sim, s.as_slice());           // before the step, as the expert would act
//!     sim.step(&hold);                            // the "policy" holds still
//! }
//! let ep = shadow.finish(&sim);
//! assert_eq!(ep.reasoner.len(), 3);               // 5 Hz labels at 0, 0.2, 0.4 s
//! assert_eq!(ep.meta.metrics["labels.shadow"], 1.0);
//! ```
//!
//! # How the labels behave when the policy is off the expert's plan
//! The scripts were written to act, so their state machines advance on what they observe
//! (their own arbiter's authority, fed the real wrench stream, and the simulator's truth), and
//! their free-space plans are timed paths:
//! - **Free space** (every task): the label is the plan's waypoints at `t + k·0.1 s`, absolute
//!   world poses. Paths are planned from the pose the robot is actually at when a phase
//!   begins, but they are timed: a policy that lags sees targets further along the path (or
//!   its held end), never where the expert itself would have been.
//! - **Contact** phases begin on the expert arbiter's authority, i.e. on the contact the
//!   *policy* makes (‖F‖ > 2 N for 20 ms), wherever it is.
//! - **Latch**: after onset the expert labels "press 3 N and turn" from the finger's actual
//!   polar angle (lead bounded at ≈ 3.5 mm of arc); at the end-stop (handle ≥ 89°, or > 80°
//!   against > 5 N tangential) 0.3 s more push, a 0.3 s unload ramp, then "lift" with a release
//!   request, and in free space "return via the start hover to home" from where the tool is.
//!   Contact lost for > 0.3 s during the turn is labelled "re-approach behind the arm at its
//!   current angle". These labels are sane wherever the policy is (tests/shadow.rs checks the
//!   end-stop case with a policy that keeps pressing).
//! - **Connector**: the first contact starts "insert": 6 N down while sliding from the
//!   contact point toward the true hole axis at 5 mm/s; no entry within 0.8 s (or a jam) is
//!   labelled "back off and re-aim", a lost contact "re-approach"; seated and clicked →
//!   "extract", then "return through the hover to home". Sane from any contact on the block.
//! - **Transparent** (weakest): the first contact is taken as the probe of the object top
//!   (its height sets the grasp height), and after the probe the labels follow one timed path
//!   (hover, open, descend, close, lift, carry, lower) that does not check the grasp until the
//!   place contact. A policy that touches the table first, or does not close on the object, is
//!   labelled with a wrong grasp height or a carry of nothing.
//! - The experts label with their nominal script: no approach noise (`noise = 0`) and no
//!   injected perturbation.
//! - Release requests go to the expert's own arbiter, which runs the script's phases; the
//!   policy's arbiter never sees them. With [`Shadow::following`] (what hire-bench's DAgger
//!   labeller uses) the recorded contact intervals and 50 Hz labels follow a replica of the
//!   *policy's* arbiter instead, so a policy whose executor still presses after the expert
//!   released is labelled, under its own executor authority, with the expert's contact command
//!   for that phase (latch: lift straight up, no force axes, zero wrench). Without it the
//!   intervals are the expert's and those states get only 5 Hz free-space labels, which an
//!   executor never trains on.

use super::{script_for, ExpertConfig, Labels, RecordConfig, Recorder, Script};
use crate::Sim;
use hire_core::dataset::Episode;
use hire_core::{AuthorityArbiter, WrenchSample};

/// A scripted expert labelling an episode that something else drives.
pub struct Shadow {
    script: Box<dyn Script>,
    arbiter: Box<dyn AuthorityArbiter>,
    actor: Option<Box<dyn AuthorityArbiter>>,
    recorder: Recorder,
}

impl Shadow {
    /// The expert of `sim`'s task at its current (initial) state; `arbiter` decides the
    /// expert's authority from the wrench stream (hire-bench uses the demonstrations' own,
    /// hire-ime's `contact-hysteresis`), reset here.
    pub fn new(sim: &Sim, rec: &RecordConfig, mut arbiter: Box<dyn AuthorityArbiter>) -> Self {
        let cfg = ExpertConfig {
            noise: 0.0,
            recovery_prob: 0.0,
            fault: None,
            approach_offset_prob: 0.0,
            ..ExpertConfig::default()
        };
        arbiter.reset();
        Shadow {
            script: script_for(sim, &cfg),
            arbiter,
            actor: None,
            recorder: Recorder::new(sim.task(), rec),
        }
    }

    /// Record contact intervals and contact labels under `actor`'s authority: a replica of
    /// the acting policy's arbiter (same type and parameters, reset here), fed the same F/T
    /// samples ([`Recorder::tick_with`]). It does not see the policy executor's own release
    /// requests, so for a policy that asks for release the recorded interval can end later
    /// than the policy's.
    pub fn following(mut self, mut actor: Box<dyn AuthorityArbiter>) -> Self {
        actor.reset();
        self.actor = Some(actor);
        self
    }

    /// Label one tick of `sim`, before its physics step; `samples` are the F/T samples that
    /// arrived at this tick.
    pub fn tick(&mut self, sim: &Sim, samples: &[WrenchSample]) -> Labels {
        self.recorder.tick_with(
            sim,
            samples,
            self.script.as_mut(),
            self.arbiter.as_mut(),
            self.actor
                .as_mut()
                .map(|a| a.as_mut() as &mut dyn AuthorityArbiter),
        )
    }

    /// The expert's chunk for time `t` from its current plan (what it would command in free
    /// space now, between the 5 Hz labels).
    pub fn plan_chunk(&self, t: hire_core::Instant) -> hire_core::ActionChunk {
        super::make_chunk(self.script.as_ref(), t, self.recorder.record_config())
    }

    /// The labelled episode (metric `labels.shadow` = 1 marks it as not the expert's own).
    /// Metrics that are undefined for the episode (NaN, e.g. a latch turn that never
    /// started) are left out, so the episode can be stored and read back.
    pub fn finish(self, sim: &Sim) -> Episode {
        let mut ep = self.recorder.finish(sim, self.script.as_ref());
        ep.meta.metrics.retain(|_, v| v.is_finite());
        ep.meta.metrics.insert("labels.shadow".into(), 1.0);
        ep
    }
}
