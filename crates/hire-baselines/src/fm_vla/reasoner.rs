//! The trained model as a [`Reasoner`], and the registered `fm-vla` method.

use super::*;

/// The FM-VLA model as a [`Reasoner`]; keeps the states of its previous decisions.
pub struct FmVlaReasoner {
    pub(super) model: FmVlaModel,
    pub(super) sampler: FlowSampler,
    pub(super) states: VecDeque<StateEntry>,
}

impl FmVlaReasoner {
    /// Wrap a model; `seed` seeds the flow noise (reset by [`Reasoner::reset`]).
    pub fn new(model: FmVlaModel, seed: u64) -> Result<Self> {
        Ok(FmVlaReasoner {
            sampler: FlowSampler::new(&model.cfg.isr, seed)?,
            model,
            states: VecDeque::new(),
        })
    }

    /// One decision (appends the observation's state to the history first).
    pub fn decide(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput> {
        let k = self.model.cfg.state_history;
        self.states.push_back(StateEntry::of(obs));
        while self.states.len() > k {
            self.states.pop_front();
        }
        let m = &self.model;
        let st: Vec<StateEntry> = self.states.iter().copied().collect();
        let states = Tensor::from_vec(state_features(&st, k), (1, k, STATE_DIM), &m.device)?;
        self.sampler.decide(
            &m.cfg.isr,
            &m.norm,
            &m.device,
            obs,
            log,
            |hist, inputs, eps| m.act(hist, inputs, &states, eps),
        )
    }
}

impl Reasoner for FmVlaReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        self.decide(obs, log).map_err(Into::into)
    }
    fn reset(&mut self) {
        self.sampler.reset();
        self.states.clear();
    }
}

pub(super) fn config_of(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
) -> hire_core::Result<FmVlaConfig> {
    FmVlaConfig::from_part(reasoner_part(parts)?, seed)
}

/// The `fm-vla` baseline (see the module docs).
pub struct FmVlaMethod;

impl BaselineMethod for FmVlaMethod {
    fn check(&self, parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<()> {
        config_of(parts, 0).map(|_| ())
    }

    fn train(&self, req: &TrainRequest<'_>) -> hire_core::Result<()> {
        let cfg = config_of(req.parts, req.seed)?;
        train_fm_vla(
            &cfg,
            req.episodes,
            &req.budget,
            req.budget.steps,
            req.seed,
            req.progress,
            &req.dir.join(DIR),
        )?;
        Ok(())
    }

    fn load(&self, req: &LoadRequest<'_>) -> hire_core::Result<LoadedPolicy> {
        // The checkpoint's init seed is its training seed; `req.seed` seeds only the flow
        // noise (the evaluator loads every rollout with the rollout's own seed).
        let dir = req.dir.join(DIR);
        let trained = read_checkpoint::<FmVlaConfig>(&dir, FORMAT, None)?;
        let cfg = config_of(req.parts, trained.model.isr.seed)?;
        let (model, _) = FmVlaModel::load(&dir, Some(&cfg), &Device::Cpu)?;
        Ok(LoadedPolicy {
            reasoner: Box::new(FmVlaReasoner::new(model, req.seed)?),
            executor: None,
        })
    }
}

crate::register_method!(
    "fm-vla",
    "FM-VLA: pretrained force VAE memory latents + state history as action-expert tokens",
    |_| Ok(Box::new(FmVlaMethod))
);
