//! What every ISR-backbone baseline shares with HIRE: the reasoner keys and their mapping onto
//! [`hire_isr::IsrConfig`] ([`hire_isr::params`], the same mapping HIRE's method uses, so
//! every method gets the same backbone size), the budget as a [`hire_isr::TrainConfig`] and
//! ISR training with resume ([`hire_isr::train::train_or_resume`]), plus the baselines' own
//! part checks.

use crate::error::{Error, Result};
use crate::method::TrainRequest;
use candle_core::{DType, Device, Tensor};
use hire_core::config::PartConfig;
use hire_core::dataset::Episode;
use hire_isr::backbone::{Backbone, Prefix, PrefixInputs};
use hire_isr::{IsrConfig, IsrDataset, IsrReasoner, NormStats};
use std::collections::BTreeMap;
use std::path::Path;

pub use hire_isr::params::{
    base_isr_config, split_params, table, table_of, BackboneParams, BACKBONE_KEYS,
    BACKBONE_SIZE_KEYS,
};
pub use hire_isr::train::{budget_config as train_config, ISR_DIR};

/// The backbone prefix of `inputs` without force tokens, for the baselines that bring force
/// in elsewhere (or not at all).
pub fn force_free_prefix(
    backbone: &dyn Backbone,
    inputs: &PrefixInputs,
    train: bool,
) -> candle_core::Result<Prefix> {
    let b = inputs.state.dim(0)?;
    let none = Tensor::zeros((b, 0, backbone.width()), DType::F32, inputs.state.device())?;
    backbone.prefix(inputs, &none, train)
}

/// The `[policy.reasoner]` part of a method's config.
pub fn reasoner_part(parts: &BTreeMap<String, PartConfig>) -> hire_core::Result<&PartConfig> {
    parts
        .get("reasoner")
        .ok_or_else(|| hire_core::Error::invalid("method config", "`[policy.reasoner]` is missing"))
}

/// The `[policy.reasoner]` and `[policy.executor]` parts of a two-network method whose
/// executor must be of type `executor_type`; `why` says what that executor is, for the error.
pub fn reasoner_and_executor<'a>(
    parts: &'a BTreeMap<String, PartConfig>,
    method: &str,
    executor_type: &str,
    why: &str,
) -> Result<(&'a PartConfig, &'a PartConfig)> {
    let rp = parts.get("reasoner").ok_or_else(|| {
        Error::invalid(format!("{method} config"), "`[policy.reasoner]` is missing")
    })?;
    let ep = parts.get("executor").ok_or_else(|| {
        Error::invalid(
            format!("{method} config"),
            format!("`[policy.executor] type = \"{executor_type}\"` is missing: {why}"),
        )
    })?;
    if ep.type_name != executor_type {
        return Err(ep
            .error(format!(
                "`{}`: {method}'s executor must be `{executor_type}` ({why})",
                ep.type_name
            ))
            .into());
    }
    Ok((rp, ep))
}

/// Validate an ISR config built from `part`, naming the part's file on error.
pub fn validated(cfg: IsrConfig, part: &PartConfig) -> hire_core::Result<IsrConfig> {
    cfg.validate().map_err(|e| {
        part.error(format!(
            "`[policy.reasoner]` gives an invalid backbone/expert: {e}"
        ))
    })?;
    Ok(cfg)
}

/// Train an [`IsrModel`] of config `cfg` on the demos of `req` for `steps` steps under
/// `req.dir/isr`, resuming from a checkpoint there (whose config must equal `cfg`).
pub fn train_isr_model(
    cfg: &IsrConfig,
    req: &TrainRequest<'_>,
    steps: usize,
    data: &IsrDataset,
    norm: &NormStats,
) -> Result<()> {
    hire_isr::train::train_or_resume(cfg, req, steps, data, norm)?;
    Ok(())
}

/// Load the ISR-model reasoner from `dir/isr`, checking its config against `expected`.
pub fn load_isr_reasoner(dir: &Path, expected: &IsrConfig, seed: u64) -> Result<IsrReasoner> {
    Ok(IsrReasoner::load(
        &dir.join(ISR_DIR),
        Some(expected),
        &Device::Cpu,
        seed,
    )?)
}

/// An empty-episodes check with a message that says what to do.
pub fn need_samples(episodes: &[Episode], method: &str) -> Result<IsrDataset> {
    let data = IsrDataset::new(episodes.to_vec());
    if data.is_empty() {
        return Err(Error::invalid(
            format!("{method} training data"),
            "the demos have no reasoner sample with a target chunk: generate demos first",
        ));
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(reasoner: bool, executor: Option<&str>) -> BTreeMap<String, PartConfig> {
        let mut m = BTreeMap::new();
        if reasoner {
            m.insert(
                "reasoner".into(),
                PartConfig::parse("type = \"rdp\"").unwrap(),
            );
        }
        if let Some(t) = executor {
            m.insert(
                "executor".into(),
                PartConfig::parse(&format!("type = \"{t}\"")).unwrap(),
            );
        }
        m
    }

    #[test]
    fn reasoner_and_executor_names_what_is_missing_or_wrong() {
        let ok = parts(true, Some("rdp-fast"));
        let (r, e) = reasoner_and_executor(&ok, "rdp", "rdp-fast", "the decoder").unwrap();
        assert_eq!(
            (r.type_name.as_str(), e.type_name.as_str()),
            ("rdp", "rdp-fast")
        );
        let err = |p| {
            reasoner_and_executor(&p, "rdp", "rdp-fast", "the decoder")
                .unwrap_err()
                .to_string()
        };
        assert!(err(parts(false, Some("rdp-fast"))).contains("[policy.reasoner]"));
        let missing = err(parts(true, None));
        assert!(
            missing.contains("[policy.executor] type = \"rdp-fast\"")
                && missing.contains("the decoder"),
            "{missing}"
        );
        let wrong = err(parts(true, Some("ime")));
        assert!(
            wrong.contains("`ime`") && wrong.contains("must be `rdp-fast`"),
            "{wrong}"
        );
    }
}
