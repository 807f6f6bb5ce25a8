//! The 50 Hz stage: the executor's interval (entry, latched CCE, manifold) and its ticks,
//! projected and embedded through the manifold.

use super::*;

impl<'a> Runtime<'a> {
    pub(super) fn begin_executor(&mut self, t: Instant, k: u64, entry: ContactEntry, cce: Cce) {
        let Some(parts) = self.executor.as_deref_mut() else {
            return;
        };
        let manifold = match (parts.manifold)(&entry) {
            Ok(m) => m,
            Err(e) => {
                self.begin_hold(t, HoldCause::PolicyError, format!("manifold: {e}"));
                return;
            }
        };
        if let Err(e) = parts.executor.begin(&entry, &cce) {
            self.begin_hold(t, HoldCause::PolicyError, format!("executor begin: {e}"));
            return;
        }
        parts
            .projector
            .begin(&chart_command(manifold.as_ref(), &entry.tcp_pose));
        self.controller.reset();
        self.exec_cmd = Some(self.hold_here());
        self.ctx = Some(ExecCtx {
            entry,
            cce,
            manifold,
            next_tick: k,
        });
    }

    pub(super) fn executor_tick(
        &mut self,
        t: Instant,
        k: u64,
        backend: &mut dyn RobotBackend,
    ) -> Result<()> {
        let start = std::time::Instant::now();
        let wrist: Option<Image> = match &self.cfg.episode.wrist_view {
            Some(v) => backend.render(v)?,
            None => None,
        };
        let exec_dt = self.periods.executor as f64 * self.dt;
        let (Some(parts), Some(ctx)) = (self.executor.as_deref_mut(), self.ctx.as_mut()) else {
            return Ok(());
        };
        ctx.next_tick = k + self.periods.executor;
        let cce = match parts.executor.context_mode() {
            ContextMode::LatchedAtOnset => &ctx.cce,
            ContextMode::Latest => self.latest.as_ref().map(|o| &o.cce).unwrap_or(&ctx.cce),
        };
        let input = ExecutorInput {
            t,
            wrist: wrist.as_ref(),
            state: &self.state,
            log: &self.log,
            entry: &ctx.entry,
            cce,
            chunk: self.blender.newest_chunk(),
        };
        let out = parts.executor.step(&input);
        match out {
            Ok(out) => {
                let cmd = match out.command {
                    ExecutorCommand::Manifold(raw) => {
                        let p = parts.projector.project(
                            &raw,
                            ctx.manifold.as_ref(),
                            &self.cfg.limits,
                            Some(&self.measured_pose),
                            exec_dt,
                        );
                        if p.fell_back {
                            self.tel.projection_failures += 1;
                        }
                        ime_to_hybrid(&p.command, ctx.manifold.as_ref(), self.gripper)
                    }
                    ExecutorCommand::Hybrid(h) => h,
                };
                self.exec_cmd = Some(cmd);
                if let Some(i) = self.open_interval {
                    self.tel.intervals[i].executor_steps += 1;
                    if out.request_release {
                        self.tel.intervals[i].release_requested = true;
                    }
                }
                if out.request_release {
                    self.arbiter.request_release();
                }
            }
            Err(e) => self.begin_hold(t, HoldCause::PolicyError, format!("executor: {e}")),
        }
        self.latency(Loop::Executor, start);
        Ok(())
    }
}
