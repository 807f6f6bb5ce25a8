//! The trained model as a [`Reasoner`], training, and the registered `forcevla` method.

use super::*;

/// The ForceVLA model as a [`Reasoner`].
pub struct ForceVlaReasoner {
    pub(super) model: ForceVlaModel,
    pub(super) sampler: FlowSampler,
}

impl ForceVlaReasoner {
    /// Wrap a model; `seed` seeds the flow noise (reset by [`Reasoner::reset`]).
    pub fn new(model: ForceVlaModel, seed: u64) -> Result<Self> {
        Ok(ForceVlaReasoner {
            sampler: FlowSampler::new(&model.cfg.isr, seed)?,
            model,
        })
    }

    /// One decision.
    pub fn decide(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput> {
        let m = &self.model;
        self.sampler.decide(
            &m.cfg.isr,
            &m.norm,
            &m.device,
            obs,
            log,
            |hist, inputs, eps| m.act(hist, inputs, eps),
        )
    }
}

impl Reasoner for ForceVlaReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        self.decide(obs, log).map_err(Into::into)
    }
    fn reset(&mut self) {
        self.sampler.reset();
    }
}

pub(super) fn config_of(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
) -> hire_core::Result<ForceVlaConfig> {
    ForceVlaConfig::from_part(reasoner_part(parts)?, seed)
}

/// Train a ForceVLA model on `episodes` for `trainer`'s schedule, checkpointing into `dir`
/// (resuming from a checkpoint there).
pub fn train_forcevla(
    cfg: &ForceVlaConfig,
    episodes: &[hire_core::dataset::Episode],
    tcfg: hire_isr::TrainConfig,
    dir: &Path,
) -> Result<ForceVlaModel> {
    let device = Device::Cpu;
    let data = need_samples(episodes, "forcevla")?;
    let (model, step) = if dir.join(CONFIG_FILE).exists() {
        let (m, meta) = ForceVlaModel::load(dir, Some(cfg), &device)?;
        let s = meta.progress.get("policy").copied().unwrap_or(0);
        (m, s)
    } else {
        (ForceVlaModel::new(cfg, &data.stats(&cfg.isr), &device)?, 0)
    };
    let mut st = StepTrainer::new(model.trainable_vars(), tcfg, "policy")?;
    if step > 0 {
        st.restore(&dir.join(optimizer_file("policy")), step)?;
    }
    let resampler = cfg.isr.build_resampler()?;
    let bar = st.progress_bar("ForceVLA train");
    while !st.done() {
        let mut rng = st.rng();
        let idx = st.batch_indices(&mut rng, data.len());
        let batch = data.batch(&idx, &cfg.isr, resampler.as_ref(), &model.norm, &device)?;
        let noise = flow_noise(&mut rng, idx.len(), &cfg.isr.expert, &device)?;
        let l = model.loss(&batch, &noise)?;
        st.apply(&l.total)?;
        bar.set_message(format!("flow {:.4} balance {:.3}", l.flow, l.balance));
        bar.inc(1);
        if st.checkpoint_due() {
            model.save(dir, Some(&st))?;
        }
    }
    bar.finish_and_clear();
    model.save(dir, Some(&st))?;
    Ok(model)
}

/// The `forcevla` baseline (see the module docs).
pub struct ForceVlaMethod;

impl BaselineMethod for ForceVlaMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        config_of(parts, 0).map(|_| ())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        let cfg = config_of(req.parts, req.seed)?;
        let tcfg = train_config(&req.budget, req.budget.steps, req.seed, req.progress);
        train_forcevla(&cfg, req.episodes, tcfg, &req.dir.join(DIR))?;
        Ok(())
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        // The checkpoint's init seed is its training seed; `req.seed` seeds only the flow
        // noise (the evaluator loads every rollout with the rollout's own seed).
        let dir = req.dir.join(DIR);
        let trained = read_checkpoint::<ForceVlaConfig>(&dir, FORMAT, None)?;
        let cfg = config_of(req.parts, trained.model.isr.seed)?;
        let (model, _) = ForceVlaModel::load(&dir, Some(&cfg), &Device::Cpu)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(ForceVlaReasoner::new(model, req.seed)?),
            executor: None,
        })
    }
}

crate::register_method!(
    "forcevla",
    "ForceVLA: current-wrench token fused after the prefix by a 4-expert MoE, added to the action expert",
    |_| Ok(Box::new(ForceVlaMethod))
);
