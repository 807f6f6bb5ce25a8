//! The 50 Hz IME [`Executor`]: wrist image + `H^E` + latched CCE → raw `U = (ρ, δ⊥, W_ref, S)`,
//! and, with the release head, a request to hand authority back once the network has said
//! "release" on `release_confirm_ticks` consecutive ticks.
//!
//! The runtime projects the raw command with the manifold's [`hire_core::Projector`] (the
//! Clarabel QP) and embeds it; this executor never sends anything to a robot itself.
//!
//! Every tick runs the GRU over the same input it was trained on: the last `history_steps`
//! ticks of `H^E`, from a zero state, zero-padded at the interval start. (A hidden state
//! carried across the whole interval matches training only for the first `history_steps`
//! ticks; on the latch it had drifted by the end-stop, 3 to 4 s in, and the IME never unloaded.)

use super::config::{ImeAblation, ImeNetConfig};
use super::features::{history_window, image_chw, phys_features};
use super::model::{ImeNet, PHYS_FEATURES};
use super::targets::rho_origin;
use super::train::ImeModel;
use super::NetError;
use candle_core::{Device, Tensor};
use hire_core::{
    Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput, ExecutorOutput, ImeCommand,
    InteractionManifold, ManifoldFactory, Pose, Result,
};
use nalgebra::{DVector, Vector6};
use std::collections::VecDeque;

struct Interval {
    manifold: Box<dyn InteractionManifold>,
    entry: Pose,
    rho_entry: f64,
    /// The last `history_steps` feature rows of `H^E`, oldest first.
    window: VecDeque<[f32; PHYS_FEATURES]>,
    cce: Tensor,
    /// Consecutive ticks whose release logit was > 0.
    release_run: usize,
}

/// HIRE's executor around a trained [`ImeNet`].
pub struct ImeExecutor {
    model: ImeModel,
    ablation: ImeAblation,
    manifold: ManifoldFactory,
    device: Device,
    active: Option<Interval>,
}

impl ImeExecutor {
    /// An executor over a trained model; `manifold` builds the interval's manifold from the
    /// contact entry (the same factory the runtime projects with).
    pub fn new(model: ImeModel, manifold: ManifoldFactory, ablation: ImeAblation) -> Self {
        ImeExecutor {
            model,
            ablation,
            manifold,
            device: Device::Cpu,
            active: None,
        }
    }

    /// The network config.
    pub fn config(&self) -> &ImeNetConfig {
        self.model.net.config()
    }

    /// The network.
    pub fn net(&self) -> &ImeNet {
        &self.model.net
    }

    /// One tick: the raw command, and whether the release head asks for release (it said
    /// "release" on `release_confirm_ticks` ticks in a row).
    fn tick(
        &mut self,
        input: &ExecutorInput<'_>,
    ) -> std::result::Result<(ImeCommand, bool), NetError> {
        let cfg = self.model.net.config().clone();
        let iv = self.active.as_mut().ok_or_else(|| {
            NetError::Input("IME step before begin(): no contact interval is active".into())
        })?;
        let f = phys_features(
            &cfg,
            &input.state.tcp_pose,
            &iv.entry,
            &input.state.wrench_tcp,
        );
        let t_len = cfg.history_steps.max(1);
        iv.window.push_back(f);
        while iv.window.len() > t_len {
            iv.window.pop_front();
        }
        // The training window: zero rows first at the interval start.
        let hist = Tensor::from_vec(
            history_window(iv.window.iter(), t_len),
            (1, t_len, PHYS_FEATURES),
            &self.device,
        )?;
        let state = self.model.net.gru_over(&hist)?;
        let s = cfg.image_size;
        let img = Tensor::from_vec(
            image_chw(&cfg, input.wrist)?,
            (1, cfg.image_channels, s, s),
            &self.device,
        )?;
        let v = self.model.net.visual(&img)?;
        let out = self.model.net.heads(&v, &state.h, &iv.cce)?;
        let rho = out.rho.flatten_all()?.to_vec1::<f32>()?[0] as f64;
        let dp: Vec<f32> = match &out.delta_perp {
            Some(t) => t.flatten_all()?.to_vec1()?,
            None => Vec::new(),
        };
        let w: Vec<f32> = out.w_ref.flatten_all()?.to_vec1()?;
        let sl: Vec<f32> = out.s_logits.flatten_all()?.to_vec1()?;
        let release = match &out.release_logit {
            Some(r) => {
                let logit = r.flatten_all()?.to_vec1::<f32>()?[0];
                // NaN compares false: a broken output never releases.
                if logit > 0.0 {
                    iv.release_run += 1;
                } else {
                    iv.release_run = 0;
                }
                iv.release_run >= cfg.release_confirm_ticks.max(1)
            }
            None => false,
        };
        let mut cmd = ImeCommand {
            rho: rho_origin(
                &cfg,
                iv.manifold.as_ref(),
                iv.rho_entry,
                &input.state.tcp_pose,
            ) + rho * cfg.rho_scale,
            delta_perp: DVector::from_iterator(
                dp.len(),
                dp.iter().map(|x| *x as f64 * cfg.delta_perp_scale),
            ),
            w_ref: Vector6::from_iterator((0..6).map(|i| {
                let sc = if i < 3 {
                    cfg.force_scale
                } else {
                    cfg.moment_scale
                };
                w[i] as f64 * sc
            })),
            s: std::array::from_fn(|i| sl[i] > 0.0),
        };
        if self.ablation.no_wrench_regulation {
            cmd.s = [false; 6];
            cmd.w_ref = Vector6::zeros();
        }
        Ok((cmd, release))
    }
}

impl Executor for ImeExecutor {
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> Result<()> {
        let cfg = self.model.net.config().clone();
        let manifold = (self.manifold)(entry)?;
        if manifold.transverse_dim() != cfg.transverse_dim {
            return Err(NetError::Config(format!(
                "manifold `{}` has transverse dimension {}, the IME network was built for {}",
                manifold.name(),
                manifold.transverse_dim(),
                cfg.transverse_dim
            ))
            .into());
        }
        let data = if self.ablation.no_cce {
            vec![0.0; cfg.cce_dim]
        } else if cce.data.len() == cfg.cce_dim {
            cce.data.clone()
        } else {
            return Err(NetError::Input(format!(
                "latched CCE has {} values, the IME network expects `cce_dim` = {}: use the \
                 reasoner the executor was trained with",
                cce.data.len(),
                cfg.cce_dim
            ))
            .into());
        };
        let run = || -> std::result::Result<Interval, NetError> {
            let cce = Tensor::from_vec(data, (1, cfg.cce_dim), &self.device)?;
            Ok(Interval {
                rho_entry: manifold.chart(&entry.tcp_pose).0,
                entry: entry.tcp_pose,
                manifold,
                window: VecDeque::with_capacity(cfg.history_steps.max(1) + 1),
                cce,
                release_run: 0,
            })
        };
        self.active = Some(run()?);
        Ok(())
    }

    fn step(&mut self, input: &ExecutorInput<'_>) -> Result<ExecutorOutput> {
        let (cmd, request_release) = self.tick(input)?;
        Ok(ExecutorOutput {
            command: ExecutorCommand::Manifold(cmd),
            request_release,
        })
    }
}

impl ImeExecutor {
    /// The manifold of the active interval, if any.
    pub fn manifold(&self) -> Option<&dyn InteractionManifold> {
        self.active.as_ref().map(|i| i.manifold.as_ref())
    }
}
