//! The training protocol of a profile (`[protocol]`), applied to every method alike.
//!
//! - `kind = "bc"` (the default, and the paper's): behaviour cloning on the expert demos.
//! - `kind = "dagger"`: behaviour cloning first, then `rounds` rounds of expert-in-the-loop
//!   data (DAgger): the trained policy runs `rollouts_per_round` episodes on *training* seeds
//!   while the task's scripted expert shadows it and labels every state it visits
//!   (hire-sim's `expert::Shadow`); the labelled episodes join the demos and training resumes
//!   from the checkpoint for `steps_per_round` more steps. With probability `beta` a round's
//!   episode is driven by the expert instead of the policy (a fresh demonstration on that
//!   seed): the per-episode form of DAgger's mixture policy `β π* + (1 − β) π`.
//!
//! ```toml
//! [protocol]
//! kind = "dagger"
//! rounds = 2
//! rollouts_per_round = 4
//! steps_per_round = 100
//! beta = 0.0
//! ```
//!
//! ```
//! use hire_bench::protocol::Protocol;
//! let p: Protocol = toml::from_str("kind = \"dagger\"\nrounds = 2\nrollouts_per_round = 3\nsteps_per_round = 50\n").unwrap();
//! p.validate("quick.toml").unwrap();
//! assert_eq!(p.name(), "dagger(rounds=2, rollouts=3, steps=50, beta=0)");
//! assert_eq!(Protocol::default().name(), "bc");
//! assert_eq!(p.total_steps(150), 250);
//! ```

use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProtocolKind {
    /// Behaviour cloning on the demos (default).
    #[default]
    Bc,
    /// Behaviour cloning, then rounds of expert-labelled rollouts of the trained policy.
    Dagger,
}

/// `[protocol]` of a profile.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// `bc` or `dagger`.
    #[serde(default)]
    pub kind: ProtocolKind,
    /// DAgger rounds after the behaviour-cloning training (≥ 1).
    pub rounds: Option<usize>,
    /// Episodes labelled per round (≥ 1).
    pub rollouts_per_round: Option<usize>,
    /// Optimizer steps added per round, on demos + every labelled episode so far (≥ 1).
    pub steps_per_round: Option<u64>,
    /// Probability that a round's episode is driven by the expert, in [0, 1] (default 0).
    pub beta: Option<f64>,
}

/// The name of the default protocol.
pub fn bc_name() -> String {
    "bc".into()
}

impl Protocol {
    /// Check the table; `file` names the profile in errors.
    pub fn validate(&self, file: &str) -> Result<()> {
        let bad = |key: &str, message: String| Error::Config {
            file: file.into(),
            message: format!("`protocol.{key}`: {message}"),
        };
        match self.kind {
            ProtocolKind::Bc => {
                let set = [
                    ("rounds", self.rounds.is_some()),
                    ("rollouts_per_round", self.rollouts_per_round.is_some()),
                    ("steps_per_round", self.steps_per_round.is_some()),
                    ("beta", self.beta.is_some()),
                ];
                if let Some((k, _)) = set.iter().find(|(_, s)| *s) {
                    return Err(bad(k, "only with `kind = \"dagger\"`".into()));
                }
            }
            ProtocolKind::Dagger => {
                for (k, v) in [
                    ("rounds", self.rounds.map(|v| v as u64)),
                    (
                        "rollouts_per_round",
                        self.rollouts_per_round.map(|v| v as u64),
                    ),
                    ("steps_per_round", self.steps_per_round),
                ] {
                    match v {
                        None => return Err(bad(k, "is needed with `kind = \"dagger\"`".into())),
                        Some(0) => return Err(bad(k, "must be ≥ 1".into())),
                        Some(_) => {}
                    }
                }
                let b = self.beta();
                if !(0.0..=1.0).contains(&b) {
                    return Err(bad("beta", format!("{b}: a probability in [0, 1]")));
                }
            }
        }
        Ok(())
    }

    /// Whether this is plain behaviour cloning.
    pub fn is_bc(&self) -> bool {
        self.kind == ProtocolKind::Bc
    }

    /// DAgger rounds (0 for `bc`).
    pub fn rounds(&self) -> usize {
        if self.is_bc() {
            0
        } else {
            self.rounds.unwrap_or(0)
        }
    }

    /// Labelled episodes per round.
    pub fn rollouts_per_round(&self) -> usize {
        self.rollouts_per_round.unwrap_or(0)
    }

    /// Steps added per round.
    pub fn steps_per_round(&self) -> u64 {
        self.steps_per_round.unwrap_or(0)
    }

    /// The expert's share of the rounds' episodes.
    pub fn beta(&self) -> f64 {
        self.beta.unwrap_or(0.0)
    }

    /// Total optimizer steps after the last round, starting from `train_steps` of BC.
    pub fn total_steps(&self, train_steps: u64) -> u64 {
        train_steps + self.rounds() as u64 * self.steps_per_round()
    }

    /// The name recorded in provenance and reports: `bc`, or `dagger(rounds=…, rollouts=…,
    /// steps=…, beta=…)`.
    pub fn name(&self) -> String {
        match self.kind {
            ProtocolKind::Bc => bc_name(),
            ProtocolKind::Dagger => format!(
                "dagger(rounds={}, rollouts={}, steps={}, beta={})",
                self.rounds(),
                self.rollouts_per_round(),
                self.steps_per_round(),
                self.beta()
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn incomplete_or_misplaced_keys_are_refused_with_the_key() {
        let p: Protocol = toml::from_str("kind = \"dagger\"\nrounds = 1\n").unwrap();
        let e = p.validate("p.toml").unwrap_err().to_string();
        assert!(
            e.contains("p.toml") && e.contains("rollouts_per_round"),
            "{e}"
        );
        let p: Protocol = toml::from_str("rounds = 1\n").unwrap();
        let e = p.validate("p.toml").unwrap_err().to_string();
        assert!(e.contains("protocol.rounds"), "{e}");
        let p: Protocol = toml::from_str(
            "kind = \"dagger\"\nrounds = 1\nrollouts_per_round = 1\nsteps_per_round = 1\nbeta = 2.0\n",
        )
        .unwrap();
        assert!(p.validate("p").unwrap_err().to_string().contains("beta"));
        assert!(toml::from_str::<Protocol>("kind = \"dagger\"\nround = 1\n").is_err());
        assert!(toml::from_str::<Protocol>("kind = \"rl\"\n").is_err());
        Protocol::default().validate("p").unwrap();
        assert_eq!(Protocol::default().total_steps(150), 150);
    }
}
