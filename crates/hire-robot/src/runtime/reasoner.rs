//! The 5 Hz stage: observations, decision requests, chunks accepted into the blender; the
//! link to the reasoner (inline in simulated time, a thread on the wall clock).

use super::*;

/// A message to the reasoner thread.
pub(super) enum ToReasoner {
    Sample(WrenchSample),
    Decide(Box<Observation>),
}

/// A decision back from the reasoner thread.
pub(super) struct FromReasoner {
    pub(super) result: std::result::Result<ReasonerOutput, String>,
    pub(super) latency_us: f64,
}

/// How the runtime reaches the reasoner.
pub(super) enum ReasonerLink<'r> {
    Inline(&'r mut dyn Reasoner),
    Thread {
        tx: Sender<ToReasoner>,
        rx: Receiver<FromReasoner>,
    },
}

impl<'a> Runtime<'a> {
    pub(super) fn observation(
        &self,
        t: Instant,
        backend: &mut dyn RobotBackend,
    ) -> Result<Observation> {
        let mut views = Vec::with_capacity(self.cfg.episode.views.len());
        for v in &self.cfg.episode.views {
            if let Some(img) = backend.render(v)? {
                views.push(img);
            }
        }
        let instruction = if self.cfg.episode.instruction.is_empty() {
            backend.instruction()
        } else {
            self.cfg.episode.instruction.clone()
        };
        Ok(Observation {
            t,
            views,
            instruction,
            tcp_pose: self.state.tcp_pose,
            tcp_twist: self.state.tcp_twist,
            gripper: self.state.gripper,
            wrench: self
                .log
                .latest()
                .map(|s| s.wrench)
                .unwrap_or(self.state.wrench_tcp),
        })
    }

    pub(super) fn decide(
        &mut self,
        t: Instant,
        k: u64,
        backend: &mut dyn RobotBackend,
        link: &mut ReasonerLink<'_>,
    ) -> Result<()> {
        let obs = self.observation(t, backend)?;
        self.pending_point = backend.decision_point().map(|p| (t, obs.tcp_pose, p));
        self.next_reason_tick = k + self.periods.reasoner;
        match link {
            ReasonerLink::Inline(r) => {
                let start = std::time::Instant::now();
                let res = r.reason(&obs, &self.log).map_err(|e| e.to_string());
                self.latency(Loop::Reasoner, start);
                self.accept(t, res);
            }
            ReasonerLink::Thread { tx, .. } => match tx.try_send(ToReasoner::Decide(Box::new(obs)))
            {
                Ok(()) => {
                    self.in_flight = true;
                    self.requested_after = self.transitions;
                }
                Err(TrySendError::Full(_)) => {}
                Err(TrySendError::Disconnected(_)) => {
                    return Err(Error::Thread("reasoner thread hung up".into()))
                }
            },
        }
        Ok(())
    }

    pub(super) fn collect_reasoner(
        &mut self,
        t: Instant,
        link: &mut ReasonerLink<'_>,
    ) -> Result<()> {
        if let ReasonerLink::Thread { rx, .. } = link {
            match rx.try_recv() {
                Ok(r) => {
                    self.in_flight = false;
                    self.lat[Loop::Reasoner as usize].record(r.latency_us);
                    if self.requested_after != self.transitions {
                        // Planned before the last onset/release/hold (a hold that began later
                        // in the tick that asked included): it has not seen the contact trace
                        // (or the hold); re-plan instead.
                        self.tel.reasoner_results_discarded += 1;
                        self.pending_point = None;
                    } else {
                        self.accept(t, r.result);
                    }
                }
                Err(TryRecvError::Empty) => {}
                Err(TryRecvError::Disconnected) => {
                    return Err(Error::Thread("reasoner thread stopped".into()))
                }
            }
        }
        Ok(())
    }

    pub(super) fn accept(&mut self, t: Instant, res: std::result::Result<ReasonerOutput, String>) {
        let out = match res {
            Ok(o) => o,
            Err(e) => {
                self.begin_hold(t, HoldCause::PolicyError, format!("reasoner: {e}"));
                return;
            }
        };
        let c = &out.chunk;
        let valid = !c.actions.is_empty()
            && c.dt.is_finite()
            && c.dt > 0.0
            && c.actions
                .iter()
                .all(|a| finite_pose(&a.tcp_target) && a.gripper.is_finite());
        if !valid {
            self.begin_hold(
                t,
                HoldCause::PolicyError,
                "reasoner returned an empty or non-finite action chunk",
            );
            return;
        }
        if let Some((t_obs, from, point)) = self.pending_point.take() {
            let predicted = point.decode(&from, &out.chunk);
            self.decisions.push(DecisionRecord {
                t: t_obs,
                point,
                predicted,
            });
        }
        if self.reasoner_plans() && self.hold.is_none() {
            self.blender.push(out.chunk.clone(), t);
            self.tel.reasoner_decisions += 1;
        } else {
            self.tel.reasoner_results_discarded += 1;
        }
        self.latest = Some(out);
    }
}

pub(super) fn reasoner_worker(
    reasoner: &mut dyn Reasoner,
    rx: Receiver<ToReasoner>,
    tx: Sender<FromReasoner>,
) {
    let mut log = WrenchLog::default();
    while let Ok(msg) = rx.recv() {
        match msg {
            ToReasoner::Sample(s) => {
                log.push(s);
            }
            ToReasoner::Decide(obs) => {
                let start = std::time::Instant::now();
                let result = reasoner.reason(&obs, &log).map_err(|e| e.to_string());
                let latency_us = start.elapsed().as_secs_f64() * 1e6;
                if tx.send(FromReasoner { result, latency_us }).is_err() {
                    break;
                }
            }
        }
    }
}
