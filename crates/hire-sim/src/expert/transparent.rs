//! Transparent expert (being written).

use super::{ExpertConfig, Fault, Path, Script, Tick};
use crate::Sim;
use hire_core::{Action, Authority, HybridCommand};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// The Transparent expert.
pub struct TransparentExpert {
    path: Path,
}

impl TransparentExpert {
    /// A new expert for `sim`.
    pub fn new(sim: &Sim, _cfg: &ExpertConfig, _rng: &mut ChaCha8Rng) -> Self {
        TransparentExpert {
            path: Path::start(0.0, sim.tcp_pose(), 1.0).wait(1.0),
        }
    }
}

impl Script for TransparentExpert {
    fn tick(&mut self, _sim: &Sim, _auth: Authority) -> Tick {
        Tick::default()
    }
    fn plan(&self, t: f64) -> Action {
        self.path.sample(t)
    }
    fn contact(&mut self, sim: &Sim) -> HybridCommand {
        HybridCommand::motion(sim.tcp_pose(), 1.0)
    }
    fn finished(&self) -> bool {
        true
    }
    fn manifold_params(&self, _sim: &Sim) -> BTreeMap<String, f64> {
        BTreeMap::new()
    }
    fn perturbation(&self) -> Option<Fault> {
        None
    }
}
