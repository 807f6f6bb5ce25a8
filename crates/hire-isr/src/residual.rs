//! Residual flow: a deterministic chunk head, and the flow on the scaled remainder.
//!
//! With `expert.residual_scale = s > 0` ([`ExpertConfig::residual_scale`]) a chunk head `M`
//! predicts the normalized chunk `A` by MSE (`L_mean = ‖M − A‖²`), the flow models
//! `(A − sg(M)) / s` instead of `A`, and a decision is `M + s · sample`. The head is one linear
//! map of the final features of the prefix's patch tokens (its first `views × patches` tokens,
//! masked views zeroed), concatenated, so that each patch position has its own weights, as a
//! ridge read-out of the tokens has; an attention pool mixes positions and loses a sub-patch
//! offset (results/standard-sweep/README.md, session 16: the linear read-out completed 35 of
//! 60 connector cycles where the plain flow completed 20 and an attention read-out 7 of 40).
//!
//! Every model whose action expert conditions on a backbone [`Prefix`] builds one: HIRE's ISR
//! and the baselines on the same backbone, so that the action head is not what tells the
//! methods apart.

use crate::backbone::{ObsConfig, Prefix};
use crate::expert::{ExpertConfig, ACTION_DIM};
use crate::nn::{linear, Linear};
use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

/// Variable prefix of the chunk head's weights inside a model's var map.
pub const PREFIX: &str = "mean";

/// Why `scale` is not a residual-flow scale (negative or not finite), or `None` when it is one
/// (0 is the plain flow). The one check every config that sets the scale applies.
pub fn scale_error(scale: f64) -> Option<String> {
    (!scale.is_finite() || scale < 0.0)
        .then(|| format!("{scale}: must be a finite number ≥ 0 (0: no residual flow)"))
}

/// The chunk head of residual flow and its scale.
#[derive(Debug, Clone)]
pub struct ResidualFlow {
    head: Linear,
    patches: usize,
    horizon: usize,
    token_dim: usize,
    scale: f64,
}

/// What residual flow makes of a batch's normalized chunk for training.
#[derive(Debug, Clone)]
pub struct ResidualTarget {
    /// The flow's target `(A − sg(M)) / s` `[B, H, 7]`.
    pub flow_target: Tensor,
    /// `L_mean`: the head's MSE against the chunk (a scalar with gradient).
    pub mean_loss: Tensor,
}

impl ResidualFlow {
    /// The head under `vb.pp(PREFIX)` for a backbone of `width`, or `None` when
    /// `expert.residual_scale` is 0 (the plain flow; no weights); an error when the scale is
    /// negative or not finite.
    pub fn new(
        expert: &ExpertConfig,
        obs: &ObsConfig,
        width: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Option<Self>> {
        Self::with_token_dim(expert, obs, width, ACTION_DIM, vb)
    }

    /// As [`ResidualFlow::new`] for a flow over `expert.horizon` tokens of `token_dim` values
    /// (a latent chunk, as `rdp`'s slow policy has) instead of 7-wide actions.
    pub fn with_token_dim(
        expert: &ExpertConfig,
        obs: &ObsConfig,
        width: usize,
        token_dim: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Option<Self>> {
        let scale = expert.residual_scale;
        if let Some(why) = scale_error(scale) {
            candle_core::bail!("expert.residual_scale = {why}");
        }
        if scale == 0.0 {
            return Ok(None);
        }
        let patches = obs.num_patches();
        let head = linear(patches * width, expert.horizon * token_dim, vb.pp(PREFIX))?;
        Ok(Some(ResidualFlow {
            head,
            patches,
            horizon: expert.horizon,
            token_dim,
            scale,
        }))
    }

    /// The scale `s`.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The deterministic chunk `M` `[B, H, 7]` (normalized; `[B, H, token_dim]` in general)
    /// from the prefix's patch tokens.
    pub fn mean(&self, prefix: &Prefix) -> candle_core::Result<Tensor> {
        let b = prefix.features.dim(0)?;
        let feats = prefix
            .features
            .narrow(1, 0, self.patches)?
            .broadcast_mul(&prefix.mask.narrow(1, 0, self.patches)?.unsqueeze(2)?)?
            .flatten_from(1)?;
        self.head
            .forward(&feats)?
            .reshape((b, self.horizon, self.token_dim))
    }

    /// The flow's target and the head's loss for the normalized chunk `actions` `[B, H, 7]`.
    pub fn target(&self, prefix: &Prefix, actions: &Tensor) -> candle_core::Result<ResidualTarget> {
        let m = self.mean(prefix)?;
        let mean_loss = (&m - actions)?.sqr()?.mean_all()?;
        let flow_target = ((actions - m.detach())? / self.scale)?;
        Ok(ResidualTarget {
            flow_target,
            mean_loss,
        })
    }

    /// A decision's chunk from the flow's `sample` `[B, H, 7]`: `M + s · sample`.
    pub fn compose(&self, prefix: &Prefix, sample: &Tensor) -> candle_core::Result<Tensor> {
        self.mean(prefix)? + (sample * self.scale)?
    }
}

/// The flow's target and `L_mean` under an optional residual flow: the chunk itself and no
/// head loss without one.
pub fn flow_target(
    residual: Option<&ResidualFlow>,
    prefix: &Prefix,
    actions: &Tensor,
) -> candle_core::Result<(Tensor, Option<Tensor>)> {
    match residual {
        Some(r) => {
            let t = r.target(prefix, actions)?;
            Ok((t.flow_target, Some(t.mean_loss)))
        }
        None => Ok((actions.clone(), None)),
    }
}

/// A decision's chunk under an optional residual flow (the sample itself without one).
pub fn decided(
    residual: Option<&ResidualFlow>,
    prefix: &Prefix,
    sample: Tensor,
) -> candle_core::Result<Tensor> {
    match residual {
        Some(r) => r.compose(prefix, &sample),
        None => Ok(sample),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn setup(scale: f64) -> (Option<ResidualFlow>, Prefix, Tensor, VarMap) {
        let dev = Device::Cpu;
        let obs = ObsConfig {
            views: vec!["global".into()],
            image_size: 8,
            patch: 4,
            ..ObsConfig::default()
        };
        let expert = ExpertConfig {
            horizon: 3,
            residual_scale: scale,
            ..ExpertConfig::default()
        };
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let r = ResidualFlow::new(&expert, &obs, 5, vb).unwrap();
        // Four patch tokens, then two more (state, force) that the head must not read.
        let features = crate::synthetic::randn(1, 0f32, 1.0, (2, 6, 5), &dev).unwrap();
        let mask = Tensor::new(
            &[[1f32, 1., 1., 1., 1., 1.], [1., 1., 0., 0., 1., 1.]],
            &dev,
        )
        .unwrap();
        let actions = crate::synthetic::randn(2, 0f32, 1.0, (2, 3, ACTION_DIM), &dev).unwrap();
        (r, Prefix { features, mask }, actions, vm)
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    #[test]
    fn the_flow_target_composes_back_to_the_chunk_and_the_head_reads_only_patch_tokens() {
        let (r, prefix, actions, vm) = setup(0.25);
        let r = r.expect("scale > 0 builds the head");
        assert_eq!(vm.all_vars().len(), 2); // weight and bias under `mean`
        assert_eq!(r.scale(), 0.25);
        let t = r.target(&prefix, &actions).unwrap();
        // A sample equal to the flow's target decides the chunk itself: M + s (A − M) / s = A.
        let back = r.compose(&prefix, &t.flow_target).unwrap();
        assert!(max_diff(&back, &actions) < 1e-5);
        let m = r.mean(&prefix).unwrap();
        assert_eq!(m.dims(), &[2, 3, ACTION_DIM]);
        // The target is the scaled remainder, and L_mean the head's MSE.
        let want = ((&actions - &m).unwrap() * 4.0).unwrap();
        assert!(max_diff(&t.flow_target, &want) < 1e-5);
        let mse: f32 = (&m - &actions)
            .unwrap()
            .sqr()
            .unwrap()
            .mean_all()
            .unwrap()
            .to_scalar()
            .unwrap();
        let got: f32 = t.mean_loss.to_scalar().unwrap();
        assert!((got - mse).abs() < 1e-6);
        // Tokens after the patches, and masked patches, do not move the head's chunk.
        let mut f = prefix.features.to_vec3::<f32>().unwrap();
        for row in f.iter_mut() {
            row[4] = vec![9.0; 5];
            row[5] = vec![-9.0; 5];
        }
        f[1][2] = vec![7.0; 5];
        let changed = Prefix {
            features: Tensor::new(f, &Device::Cpu).unwrap(),
            mask: prefix.mask.clone(),
        };
        assert!(max_diff(&r.mean(&changed).unwrap(), &m) < 1e-6);
        // A visible patch does.
        let mut f = prefix.features.to_vec3::<f32>().unwrap();
        f[0][1] = vec![3.0; 5];
        let seen = Prefix {
            features: Tensor::new(f, &Device::Cpu).unwrap(),
            mask: prefix.mask.clone(),
        };
        assert!(max_diff(&r.mean(&seen).unwrap(), &m) > 1e-4);
    }

    #[test]
    fn a_negative_or_non_finite_scale_is_an_error_naming_the_key() {
        for bad in [-0.5, f64::NAN, f64::INFINITY] {
            let expert = ExpertConfig {
                residual_scale: bad,
                ..ExpertConfig::default()
            };
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
            let Err(err) = ResidualFlow::new(&expert, &ObsConfig::default(), 8, vb) else {
                panic!("residual_scale = {bad} was accepted");
            };
            assert!(err.to_string().contains("residual_scale"), "{err}");
        }
    }

    #[test]
    fn scale_zero_is_the_plain_flow_with_no_weights() {
        let (r, prefix, actions, vm) = setup(0.0);
        assert!(r.is_none());
        assert!(vm.all_vars().is_empty());
        let (target, mean) = flow_target(None, &prefix, &actions).unwrap();
        assert!(mean.is_none());
        assert_eq!(max_diff(&target, &actions), 0.0);
        assert_eq!(
            max_diff(&decided(None, &prefix, actions.clone()).unwrap(), &actions),
            0.0
        );
    }
}
