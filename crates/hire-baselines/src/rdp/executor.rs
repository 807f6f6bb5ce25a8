//! The fast decoder as an [`Executor`] reading the newest latent chunk every tick.

use super::*;

/// RDP's fast decoder as an [`Activation::Always`] executor reading the newest latent chunk.
pub struct RdpExecutor {
    pub(super) tok: Tokenizer,
    pub(super) stats: TokenizerStats,
    pub(super) run: Option<Running>,
}

impl RdpExecutor {
    /// Wrap a trained tokenizer.
    pub fn new(tok: Tokenizer, stats: TokenizerStats) -> Self {
        RdpExecutor {
            tok,
            stats,
            run: None,
        }
    }

    /// Parse a latent-chunk context: `(decision pose, gripper, latent [1, L, D])`.
    fn parse(&self, cce: &Cce) -> Option<(Pose, f64, Tensor)> {
        let c = self.tok.config();
        let n = c.latent_tokens * c.latent_dim;
        if cce.data.len() != 8 + n || !cce.data.iter().all(|x| x.is_finite()) {
            return None;
        }
        let d: Vec<f64> = cce.data[..8].iter().map(|x| *x as f64).collect();
        let q = UnitQuaternion::try_new(Quaternion::new(d[6], d[3], d[4], d[5]), 1e-9)?;
        let from = Isometry3::from_parts(Translation3::new(d[0], d[1], d[2]), q);
        let latent = Tensor::from_vec(
            cce.data[8..].to_vec(),
            (1, c.latent_tokens, c.latent_dim),
            &Device::Cpu,
        )
        .ok()?;
        Some((from, d[7], latent))
    }

    fn tick(&mut self, input: &ExecutorInput<'_>) -> Result<Option<Pose>> {
        let Some(run) = self.run.as_mut() else {
            return Ok(None);
        };
        let c = self.tok.config().clone();
        let w = input
            .log
            .latest_at(input.t)
            .map(|s| s.wrench)
            .unwrap_or(input.state.wrench_tcp);
        let wn = Tensor::from_vec(norm_wrench(&w, &self.stats).to_vec(), (1, 6), &Device::Cpu)?;
        let due = ((run.t.secs_until(input.t).max(0.0) * c.rate_hz).round() as usize)
            .min(c.chunk_steps());
        while run.next <= due {
            let (a, h) = self.tok.step(&run.latent, &wn, run.next, &run.h)?;
            run.h = h;
            run.next += 1;
            let a = denorm_action(&a, &self.stats)?;
            run.last = a.iter().all(|x| x.is_finite()).then_some(a);
        }
        Ok(run.last.and_then(|a| {
            run.gripper = a[6];
            absolute(&run.from, &a)
        }))
    }
}

impl Executor for RdpExecutor {
    fn activation(&self) -> Activation {
        Activation::Always
    }
    fn context_mode(&self) -> ContextMode {
        ContextMode::Latest
    }
    fn rate_hz(&self) -> f64 {
        self.tok.config().rate_hz
    }
    fn begin(&mut self, _entry: &ContactEntry, _cce: &Cce) -> hire_core::Result<()> {
        self.run = None;
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        // A new latent chunk restarts the decoder from its initial state.
        if self.run.as_ref().map(|r| r.t) != Some(input.cce.t) || self.run.is_none() {
            self.run = match self.parse(input.cce) {
                Some((from, gripper, latent)) => {
                    let h = self.tok.start(&latent).map_err(Error::from)?;
                    Some(Running {
                        t: input.cce.t,
                        from,
                        gripper,
                        latent,
                        h,
                        next: 0,
                        last: None,
                    })
                }
                None => None,
            };
        }
        let gripper_now = input.state.gripper;
        let pose = self.tick(input)?;
        let command = match pose {
            Some(p) => {
                let g = self.run.as_ref().map(|r| r.gripper).unwrap_or(gripper_now);
                HybridCommand::motion(
                    p,
                    if g.is_finite() {
                        g.clamp(0.0, 1.0)
                    } else {
                        gripper_now
                    },
                )
            }
            // No latent yet, or a non-finite output: follow the reasoner's chunk, else hold.
            None => match input.chunk.and_then(|c| c.sample(input.t)) {
                Some(a) => HybridCommand::motion(a.tcp_target, a.gripper),
                None => HybridCommand::motion(input.state.tcp_pose, gripper_now),
            },
        };
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(command),
            request_release: false,
        })
    }
}
