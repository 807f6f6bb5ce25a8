//! The 100 Hz stage: F/T samples into the log and the arbiter, authority transitions, contact
//! intervals.

use super::*;

impl<'a> Runtime<'a> {
    pub(super) fn wrench_tick(
        &mut self,
        t: Instant,
        backend: &mut dyn RobotBackend,
        link: &mut ReasonerLink<'_>,
    ) -> Result<()> {
        let start = std::time::Instant::now();
        // Drain what arrived since the last poll (normally one sample; more after skipped ticks).
        let mut fresh = false;
        for _ in 0..MAX_SAMPLES_PER_POLL {
            let Some(s) = backend.poll_wrench()? else {
                break;
            };
            fresh |= self.on_sample(t, s, link)?;
        }
        if !fresh {
            self.tel.wrench_misses += 1;
        }
        let age = t.since(self.last_fresh).as_secs_f64();
        if age > self.cfg.safety.stale_wrench_s {
            self.begin_hold(
                t,
                HoldCause::StaleSensor,
                format!("no fresh wrench sample for {age:.3} s"),
            );
        }
        self.latency(Loop::Wrench, start);
        Ok(())
    }

    /// Handle one polled sample; returns whether it was fresh.
    pub(super) fn on_sample(
        &mut self,
        t: Instant,
        s: WrenchSample,
        link: &mut ReasonerLink<'_>,
    ) -> Result<bool> {
        if !s.wrench.is_finite() {
            self.begin_hold(
                t,
                HoldCause::NonFiniteSensor,
                format!("wrench sample at {} is not finite", s.t),
            );
            return Ok(false);
        }
        if self.last_sample_t.is_some_and(|lt| s.t <= lt) {
            // A frozen stream repeats its last timestamp: not fresh.
            return Ok(false);
        }
        self.log.push(s);
        self.last_sample_t = Some(s.t);
        self.last_fresh = t;
        self.tel.wrench_samples += 1;
        if let ReasonerLink::Thread { tx, .. } = link {
            match tx.try_send(ToReasoner::Sample(s)) {
                Ok(()) | Err(TrySendError::Full(_)) => {}
                Err(TrySendError::Disconnected(_)) => {
                    return Err(Error::Thread("reasoner thread hung up".into()))
                }
            }
        }
        if !self.wrench_in_limit(&s) {
            self.begin_hold(
                t,
                HoldCause::WrenchOverLimit,
                format!(
                    "sensed wrench {:?} exceeds the limit",
                    s.wrench.v.as_slice()
                ),
            );
        }
        if self.hold.is_none() {
            let a = self.arbiter.update(&s);
            self.on_authority(t, a);
        }
        Ok(true)
    }

    pub(super) fn close_interval(&mut self, t: Instant) {
        if let Some(i) = self.open_interval.take() {
            self.tel.intervals[i].end = Some(t);
        }
    }

    pub(super) fn on_authority(&mut self, t: Instant, new: Authority) {
        if new == self.authority {
            return;
        }
        let k = t.as_micros() / self.periods.control_us;
        self.authority = new;
        self.transitions += 1;
        match new {
            Authority::Executor => {
                let window = Duration::from_secs_f64(self.cfg.episode.onset_trace_s);
                let entry = ContactEntry {
                    t,
                    tcp_pose: self.state.tcp_pose,
                    trace: self.log.window(t, window).copied().collect(),
                };
                // The one latch of this interval.
                let cce = self
                    .latest
                    .as_ref()
                    .map(|o| o.cce.clone())
                    .unwrap_or_default();
                self.tel.intervals.push(AuthorityInterval {
                    authority: Authority::Executor,
                    start: t,
                    end: None,
                    entry_pose: entry.tcp_pose,
                    cce_t: self.latest.as_ref().map(|o| o.cce.t),
                    cce_latches: 1,
                    executor_steps: 0,
                    release_requested: false,
                });
                self.open_interval = Some(self.tel.intervals.len() - 1);
                if self.executor.is_some() {
                    self.begin_executor(t, k, entry, cce);
                }
            }
            Authority::Reasoner => {
                self.close_interval(t);
                if self.activation == Some(Activation::InContact) {
                    self.ctx = None;
                    self.exec_cmd = None;
                    self.controller.reset();
                    let pose = self.limiter.last().copied().unwrap_or(self.state.tcp_pose);
                    self.blender.reset(
                        Action {
                            tcp_target: pose,
                            gripper: self.gripper,
                        },
                        t,
                    );
                    // Re-plan now, from the full log (contact trace included).
                    self.next_reason_tick = k;
                }
            }
        }
    }
}
