//! Who commands the robot, and what is handed across rates: [`Authority`], [`Cce`],
//! [`ContactEntry`].

use crate::{Instant, Pose, WrenchSample};
use serde::{Deserialize, Serialize};

/// Which pathway has execution authority.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Authority {
    /// The slow reasoner's action chunks drive the robot (free space).
    #[default]
    Reasoner,
    /// The fast executor drives the robot (contact-critical interval).
    Executor,
}

/// Cross-Rate Context Embedding: the reasoner's pooled prefix features at time `t`.
///
/// Latched at contact onset and held for the executor interval. Baselines may put other
/// context here (e.g. RDP's latent chunk); its meaning belongs to the producing reasoner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Cce {
    /// When the reasoner produced it.
    pub t: Instant,
    /// The embedding values.
    pub data: Vec<f32>,
}

impl Cce {
    /// A zero embedding of dimension `dim` (the `no-cce` ablation).
    pub fn zeros(dim: usize) -> Self {
        Cce {
            t: Instant::ZERO,
            data: vec![0.0; dim],
        }
    }
}

/// The state at the start of a contact-critical interval: from it a manifold is instantiated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactEntry {
    /// Onset time (when authority passed to the executor).
    pub t: Instant,
    /// TCP pose at onset, world ← tcp.
    pub tcp_pose: Pose,
    /// The wrench samples of the onset window (TCP frame), oldest first.
    pub trace: Vec<WrenchSample>,
}
