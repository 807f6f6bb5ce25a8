//! The safety stage of the runtime: safe holds (begin, where, resume) and the sensor checks
//! that start them.

use super::*;

impl<'a> Runtime<'a> {
    pub(super) fn begin_hold(&mut self, t: Instant, cause: HoldCause, detail: impl Into<String>) {
        if self.hold.is_some() {
            return;
        }
        // The last finite *measured* pose, never a commanded one: holding at a commanded pose
        // that the robot has not reached would move it.
        let pose = self.measured_pose;
        self.transitions += 1;
        self.holds.push(HoldRecord {
            t,
            cause,
            detail: detail.into(),
            pose,
            end: None,
            resumed: false,
        });
        self.hold = Some(ActiveHold {
            since: t,
            pose,
            record: self.holds.len() - 1,
        });
    }

    pub(super) fn sensors_ok(&self, t: Instant) -> bool {
        let limit_ok = self.log.latest().is_some_and(|s| self.wrench_in_limit(s));
        self.state.is_finite()
            && t.since(self.last_fresh).as_secs_f64() <= self.cfg.safety.stale_wrench_s
            && limit_ok
    }

    pub(super) fn wrench_in_limit(&self, s: &WrenchSample) -> bool {
        let f = self.cfg.safety.wrench_limit_factor;
        (0..6).all(|i| s.wrench.v[i].abs() <= self.cfg.limits.max_wrench[i] * f)
    }

    /// A motion command to the last commanded pose.
    pub(super) fn hold_here(&self) -> HybridCommand {
        let pose = self.limiter.last().copied().unwrap_or(self.state.tcp_pose);
        HybridCommand::motion(pose, self.gripper)
    }

    pub(super) fn resume(&mut self, t: Instant, rec: usize) {
        let pose = self.hold.take().map_or(self.measured_pose, |h| h.pose);
        self.holds[rec].end = Some(t);
        self.holds[rec].resumed = true;
        self.limiter.reset(Some(pose));
        self.blender.reset(
            Action {
                tcp_target: pose,
                gripper: self.gripper,
            },
            t,
        );
        self.arbiter.reset();
        self.controller.reset();
        self.close_interval(t);
        self.authority = Authority::Reasoner;
        if self.activation != Some(Activation::Always) {
            self.ctx = None;
        }
        self.exec_cmd = None;
        self.next_reason_tick = 0;
    }
}
