//! HIRE as a registered method: the ISR reasoner (`[policy.reasoner] type = "isr"`) and, with
//! `[policy.executor] type = "ime"`, the IME executor on the task's manifold.
//!
//! The method is found like every baseline, by its reasoner type in the
//! [`MethodPlugin`](hire_core::method::MethodPlugin) registry; a pipeline hands it a
//! [`TrainRequest`] or a [`LoadRequest`] and never names it.
//!
//! - [`config`]: `[policy.executor]` typed ([`ImeParams`]); the reasoner, resampler and
//!   encoder parts map onto the ISR through [`hire_isr::params::isr_config`].
//! - [`train`]: the ISR, then the IME on CCEs computed by the trained ISR.
//! - [`cce`]: the CCE of each demonstrated interval, as demonstrated and delayed.
//!
//! Checkpoints: `<dir>/isr` (the ISR) and `<dir>/ime` (the IME, when the config has one).

pub mod cce;
pub mod config;
pub mod train;

pub use cce::{delayed_start, interval_cce};
pub use config::{CceMode, ImeParams, ProjectionMode};

use crate::network::{self as ime, ImeExecutor};
use crate::projection::{ManifoldProjector, QpConfig};
use candle_core::Device;
use hire_core::config::PartConfig;
use hire_core::method::{LoadRequest, LoadedPolicy, Method, Parts, TrainRequest};
use hire_core::registry::ManifoldPlugin;
use hire_core::{ContactEntry, ExecutorParts, ManifoldFactory};
use hire_isr::{IsrConfig, IsrDataset, IsrReasoner};

/// The reasoner type HIRE's method is registered under.
pub const REASONER_TYPE: &str = "isr";

/// HIRE: ISR + IME.
#[derive(Debug, Clone, Copy, Default)]
pub struct Hire;

fn part<'a>(parts: &'a Parts, key: &str) -> hire_core::Result<&'a PartConfig> {
    parts.get(key).ok_or_else(|| {
        hire_core::Error::invalid("HIRE config", format!("`[policy.{key}]` is missing"))
    })
}

/// The ISR a method's parts describe (`[policy.reasoner]`, `[policy.resampler]`,
/// `[policy.encoder]`).
pub fn isr_config(parts: &Parts, seed: u64) -> hire_core::Result<IsrConfig> {
    hire_isr::params::isr_config(
        part(parts, "reasoner")?,
        parts.get("resampler"),
        parts.get("encoder"),
        seed,
    )
}

fn manifold_factory(part: PartConfig) -> ManifoldFactory {
    Box::new(move |e: &ContactEntry| ManifoldPlugin::build(&part, e))
}

impl Method for Hire {
    fn check(&self, parts: &Parts) -> hire_core::Result<()> {
        isr_config(parts, 0)?;
        ImeParams::from_parts(parts)?;
        Ok(())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        let isr_cfg = isr_config(req.parts, req.seed)?;
        let ime_p = ImeParams::from_parts(req.parts)?;
        let (isr_steps, ime_steps) = train::split_steps(&req.budget, ime_p.is_some());
        let data = IsrDataset::new(req.episodes.to_vec());
        let norm = data.stats(&isr_cfg);
        let model = hire_isr::train::train_or_resume(&isr_cfg, req, isr_steps, &data, &norm)?;
        let Some(p) = ime_p else {
            return Ok(());
        };
        let cce_dim = model.cce_dim();
        let reasoner = IsrReasoner::new(model, req.seed)?;
        train::train_ime(&p, req, ime_steps, reasoner, cce_dim)
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        let device = Device::Cpu;
        let isr_cfg = isr_config(req.parts, req.seed)?;
        let reasoner = IsrReasoner::load(
            &req.dir.join(train::ISR_DIR),
            Some(&isr_cfg),
            &device,
            req.seed,
        )?;
        let executor = match ImeParams::from_parts(req.parts)? {
            None => None,
            Some(p) => {
                let mpart =
                    train::manifold_part(req.manifold, req.parts.get("executor"), req.task)?;
                let (model, _) = ime::train::load(&req.dir.join(train::IME_DIR), None, &device)?;
                let projector = match p.projection {
                    ProjectionMode::BoxClamp => ManifoldProjector::boxed(),
                    ProjectionMode::ManifoldQp => ManifoldProjector::new(QpConfig::default()),
                };
                Some(ExecutorParts {
                    executor: Box::new(ImeExecutor::new(
                        model,
                        manifold_factory(mpart.clone()),
                        p.ablation(),
                    )),
                    manifold: manifold_factory(mpart.clone()),
                    projector: Box::new(projector),
                })
            }
        };
        Ok(LoadedPolicy {
            reasoner: Box::new(reasoner),
            executor,
        })
    }
}

hire_core::register_method!(
    REASONER_TYPE,
    "HIRE: ISR (ordered wrench history, 5 Hz) + IME on the task's manifold (50 Hz, with [policy.executor] type = \"ime\")",
    |_| Ok(Box::new(Hire))
);
