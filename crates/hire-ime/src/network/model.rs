//! The IME network: wrist view → small CNN, motion–wrench history `H^E` → GRU, fusion
//! conditioned on the latched CCE by FiLM, and heads for ρ, δ⊥, W_ref and S (and, by config,
//! a release logit).
//!
//! Shapes (batch `B`, history `T`, defaults in brackets):
//! - wrist image `[B, C, S, S]` ([B, 2, 48, 48]); channels as the camera gives them.
//! - history `[B, T, 12]` ([B, 25, 12]): normalized wrench (6) then relative motion (6).
//! - CCE `[B, cce_dim]` ([B, 128]).
//! - outputs, all normalized: `rho [B, 1]`, `delta_perp [B, d⊥]`, `w_ref [B, 6]`, `s_logits [B, 6]`,
//!   `release_logit [B, 1]` (with `release_head`).
//!
//! At run time the executor reruns the GRU over the last `T` ticks every tick
//! ([`ImeNet::gru_over`]), from a zero state as in training, so run-time and training inputs
//! are the same function of the window.

use super::config::{ImeNetConfig, VisualEncoder};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::rnn::GRUState;
use candle_nn::{
    conv2d, conv2d_no_bias, group_norm, linear, Conv2d, Conv2dConfig, GroupNorm, Linear, VarBuilder,
};

/// Per-tick physical features: 6 wrench + 6 relative motion values.
pub const PHYS_FEATURES: usize = 12;

/// Normalized network outputs.
#[derive(Debug, Clone)]
pub struct ImeOutputs {
    /// `(ρ − ρ_entry) / rho_scale`, `[B, 1]`.
    pub rho: Tensor,
    /// `δ⊥ / delta_perp_scale`, `[B, d⊥]` (absent when d⊥ = 0).
    pub delta_perp: Option<Tensor>,
    /// `W_ref / (force_scale | moment_scale)`, `[B, 6]`.
    pub w_ref: Tensor,
    /// Selection logits, `[B, 6]` (S = logit > 0).
    pub s_logits: Tensor,
    /// Release logit, `[B, 1]` (release = logit > 0); only with `release_head`.
    pub release_logit: Option<Tensor>,
}

struct SmallCnn {
    convs: [Conv2d; 3],
    proj: Linear,
}

impl SmallCnn {
    fn new(cfg: &ImeNetConfig, vb: VarBuilder) -> Result<Self> {
        let c = Conv2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        let ch = cfg.channels;
        Ok(SmallCnn {
            convs: [
                conv2d(cfg.image_channels, ch[0], 3, c, vb.pp("conv0"))?,
                conv2d(ch[0], ch[1], 3, c, vb.pp("conv1"))?,
                conv2d(ch[1], ch[2], 3, c, vb.pp("conv2"))?,
            ],
            proj: linear(ch[2], cfg.visual_dim, vb.pp("proj"))?,
        })
    }

    fn forward(&self, img: &Tensor) -> Result<Tensor> {
        let mut x = img.clone();
        for c in &self.convs {
            // One fused node (im2col + matmul with its own backward): candle's conv2d backward
            // was most of the train step.
            x = match c.bias() {
                Some(b) => hire_isr::fused::conv2d_relu(&x, c.weight(), b, 2, 1)?,
                None => c.forward(&x)?.relu()?,
            };
        }
        // Global average pool over H, W.
        let x = x.mean(D::Minus1)?.mean(D::Minus1)?;
        self.proj.forward(&x)?.relu()
    }
}

/// Groups of every GroupNorm in [`Resnet18`] (Diffusion Policy uses `channels / 16`).
fn gn_groups(channels: usize) -> usize {
    (channels / 16).max(1)
}

/// A ResNet basic block: 3×3 conv–GN–ReLU–3×3 conv–GN, plus the (projected) input, ReLU.
struct BasicBlock {
    conv1: Conv2d,
    gn1: GroupNorm,
    conv2: Conv2d,
    gn2: GroupNorm,
    down: Option<(Conv2d, GroupNorm)>,
}

impl BasicBlock {
    fn new(c_in: usize, c_out: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let c3 = |stride| Conv2dConfig {
            padding: 1,
            stride,
            ..Default::default()
        };
        let down = if stride != 1 || c_in != c_out {
            let c1 = Conv2dConfig {
                stride,
                ..Default::default()
            };
            Some((
                conv2d_no_bias(c_in, c_out, 1, c1, vb.pp("down.conv"))?,
                group_norm(gn_groups(c_out), c_out, 1e-5, vb.pp("down.gn"))?,
            ))
        } else {
            None
        };
        Ok(BasicBlock {
            conv1: conv2d_no_bias(c_in, c_out, 3, c3(stride), vb.pp("conv1"))?,
            gn1: group_norm(gn_groups(c_out), c_out, 1e-5, vb.pp("gn1"))?,
            conv2: conv2d_no_bias(c_out, c_out, 3, c3(1), vb.pp("conv2"))?,
            gn2: group_norm(gn_groups(c_out), c_out, 1e-5, vb.pp("gn2"))?,
            down,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.gn1.forward(&self.conv1.forward(x)?)?.relu()?;
        let y = self.gn2.forward(&self.conv2.forward(&y)?)?;
        let skip = match &self.down {
            Some((c, g)) => g.forward(&c.forward(x)?)?,
            None => x.clone(),
        };
        (y + skip)?.relu()
    }
}

/// ResNet-18 with GroupNorm (see [`VisualEncoder::Resnet18`]).
struct Resnet18 {
    stem: Conv2d,
    stem_gn: GroupNorm,
    blocks: Vec<BasicBlock>,
    proj: Linear,
}

impl Resnet18 {
    fn new(cfg: &ImeNetConfig, vb: VarBuilder) -> Result<Self> {
        let stem = conv2d_no_bias(
            cfg.image_channels,
            64,
            7,
            Conv2dConfig {
                padding: 3,
                stride: 2,
                ..Default::default()
            },
            vb.pp("stem"),
        )?;
        let mut blocks = Vec::with_capacity(8);
        let mut c_in = 64;
        for (i, c_out) in [64usize, 128, 256, 512].into_iter().enumerate() {
            for j in 0..2 {
                let stride = if i > 0 && j == 0 { 2 } else { 1 };
                blocks.push(BasicBlock::new(
                    c_in,
                    c_out,
                    stride,
                    vb.pp(format!("layer{}.{j}", i + 1)),
                )?);
                c_in = c_out;
            }
        }
        Ok(Resnet18 {
            stem,
            stem_gn: group_norm(gn_groups(64), 64, 1e-5, vb.pp("stem_gn"))?,
            blocks,
            proj: linear(512, cfg.visual_dim, vb.pp("proj"))?,
        })
    }

    fn forward(&self, img: &Tensor) -> Result<Tensor> {
        let x = self.stem_gn.forward(&self.stem.forward(img)?)?.relu()?;
        let mut x = max_pool_3x3_s2(&x)?;
        for b in &self.blocks {
            x = b.forward(&x)?;
        }
        let x = x.mean(D::Minus1)?.mean(D::Minus1)?;
        self.proj.forward(&x)?.relu()
    }
}

/// ResNet's 3×3 max pool with stride 2 and padding 1, as the maximum of nine stride-2 views.
/// candle 0.11's `max_pool2d_with_stride` has no backward pass when the kernel differs from
/// the stride. Inputs are ≥ 0 (after a ReLU), so zero padding equals −∞ padding.
fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let (oh, ow) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
    let x = x
        .pad_with_zeros(2, 1, 2 * oh + 1 - h)?
        .pad_with_zeros(3, 1, 2 * ow + 1 - w)?;
    let mut out: Option<Tensor> = None;
    for dy in 0..3 {
        for dx in 0..3 {
            let v = x
                .narrow(2, dy, 2 * oh)?
                .narrow(3, dx, 2 * ow)?
                .contiguous()?
                .reshape((b, c, oh, 2, ow, 2))?
                .narrow(3, 0, 1)?
                .narrow(5, 0, 1)?
                .contiguous()?
                .reshape((b, c, oh, ow))?;
            out = Some(match out {
                Some(m) => m.maximum(&v)?,
                None => v,
            });
        }
    }
    out.ok_or_else(|| candle_core::Error::Msg("empty pool window".into()))
}

/// A one-layer GRU with PyTorch's (and candle's) parameter names and gate equations
/// (`weight_ih_l0 [3H, F]`, `weight_hh_l0 [3H, H]`, `bias_ih_l0`, `bias_hh_l0`; gates r, z, n),
/// run over a whole history as one fused node ([`hire_isr::fused::gru_final_state`]).
struct Gru {
    w_ih: Tensor,
    w_hh: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
    hidden: usize,
}

impl Gru {
    fn new(in_dim: usize, hidden: usize, vb: VarBuilder) -> Result<Self> {
        let w = candle_nn::init::DEFAULT_KAIMING_UNIFORM;
        let z = candle_nn::Init::Const(0.0);
        Ok(Gru {
            w_ih: vb.get_with_hints((3 * hidden, in_dim), "weight_ih_l0", w)?,
            w_hh: vb.get_with_hints((3 * hidden, hidden), "weight_hh_l0", w)?,
            b_ih: vb.get_with_hints(3 * hidden, "bias_ih_l0", z)?,
            b_hh: vb.get_with_hints(3 * hidden, "bias_hh_l0", z)?,
            hidden,
        })
    }

    fn zero_state(&self, b: usize) -> Result<GRUState> {
        Ok(GRUState {
            h: Tensor::zeros((b, self.hidden), self.w_ih.dtype(), self.w_ih.device())?,
        })
    }

    /// Input projections `[.., 3H]` of features `[.., F]`.
    fn project(&self, x: &Tensor) -> Result<Tensor> {
        hire_isr::fused::linear(x, &self.w_ih.t()?.contiguous()?, &self.b_ih)
    }

    /// One step from `state` (the same equations, primitive ops).
    fn step(&self, x: &Tensor, state: &GRUState) -> Result<GRUState> {
        let n = self.hidden;
        let xi = self.project(x)?;
        let hh = state.h.matmul(&self.w_hh.t()?)?.broadcast_add(&self.b_hh)?;
        let part = |v: &Tensor, i: usize| v.narrow(1, i * n, n);
        let r = candle_nn::ops::sigmoid(&(part(&xi, 0)? + part(&hh, 0)?)?)?;
        let z = candle_nn::ops::sigmoid(&(part(&xi, 1)? + part(&hh, 1)?)?)?;
        let c = (part(&xi, 2)? + (&r * part(&hh, 2)?)?)?.tanh()?;
        let h = ((&z * &state.h)? + ((1.0 - &z)? * c)?)?;
        Ok(GRUState { h })
    }

    fn over(&self, hist: &Tensor) -> Result<GRUState> {
        let xi = self.project(hist)?;
        Ok(GRUState {
            h: hire_isr::fused::gru_final_state(&xi, &self.w_hh, &self.b_hh)?,
        })
    }
}

/// See [`VisualEncoder::Keypoints`].
struct Keypoints {
    softmax: hire_isr::keypoints::SpatialSoftmax,
    proj: Linear,
}

impl Keypoints {
    fn new(cfg: &ImeNetConfig, vb: VarBuilder) -> Result<Self> {
        let ch = cfg.channels;
        Ok(Keypoints {
            softmax: hire_isr::keypoints::SpatialSoftmax::new(
                cfg.image_channels,
                [ch[0], ch[1]],
                ch[2],
                cfg.image_size,
                vb.clone(),
            )?,
            proj: linear(2 * ch[2], cfg.visual_dim, vb.pp("proj"))?,
        })
    }

    fn forward(&self, img: &Tensor) -> Result<Tensor> {
        let kp = self.softmax.forward(img)?;
        self.proj.forward(&kp.flatten_from(1)?)?.relu()
    }
}

/// The visual branch.
enum Visual {
    SmallCnn(SmallCnn),
    Resnet18(Box<Resnet18>),
    Keypoints(Keypoints),
}

impl Visual {
    fn forward(&self, img: &Tensor) -> Result<Tensor> {
        match self {
            Visual::SmallCnn(c) => c.forward(img),
            Visual::Resnet18(r) => r.forward(img),
            Visual::Keypoints(k) => k.forward(img),
        }
    }
}

/// The IME network.
pub struct ImeNet {
    cfg: ImeNetConfig,
    cnn: Option<Visual>,
    gru: Gru,
    fuse: Linear,
    film: Linear,
    hidden: Linear,
    head_rho: Linear,
    head_dp: Option<Linear>,
    head_w: Linear,
    head_s: Linear,
    head_release: Option<Linear>,
}

impl ImeNet {
    /// Build from a config; parameter names follow the struct (`cnn.conv0`, `gru`, `film`, ...).
    pub fn new(cfg: &ImeNetConfig, vb: VarBuilder) -> Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let cnn = match cfg.visual {
            VisualEncoder::SmallCnn => Some(Visual::SmallCnn(SmallCnn::new(cfg, vb.pp("cnn"))?)),
            VisualEncoder::Resnet18 => Some(Visual::Resnet18(Box::new(Resnet18::new(
                cfg,
                vb.pp("resnet18"),
            )?))),
            VisualEncoder::Keypoints => {
                Some(Visual::Keypoints(Keypoints::new(cfg, vb.pp("keypoints"))?))
            }
            VisualEncoder::None => None,
        };
        let gru = Gru::new(PHYS_FEATURES, cfg.gru_hidden, vb.pp("gru"))?;
        let h = cfg.head_hidden;
        Ok(ImeNet {
            cnn,
            gru,
            fuse: linear(cfg.visual_dim + cfg.gru_hidden, h, vb.pp("fuse"))?,
            film: linear(cfg.cce_dim, 2 * h, vb.pp("film"))?,
            hidden: linear(h, h, vb.pp("hidden"))?,
            head_rho: linear(h, 1, vb.pp("head_rho"))?,
            head_dp: if cfg.transverse_dim > 0 {
                Some(linear(h, cfg.transverse_dim, vb.pp("head_dp"))?)
            } else {
                None
            },
            head_w: linear(h, 6, vb.pp("head_w"))?,
            head_s: linear(h, 6, vb.pp("head_s"))?,
            head_release: if cfg.release_head {
                Some(linear(h, 1, vb.pp("head_release"))?)
            } else {
                None
            },
            cfg: cfg.clone(),
        })
    }

    /// The config it was built with.
    pub fn config(&self) -> &ImeNetConfig {
        &self.cfg
    }

    /// Visual feature `[B, visual_dim]` from wrist images `[B, C, S, S]`.
    pub fn visual(&self, img: &Tensor) -> Result<Tensor> {
        match &self.cnn {
            Some(c) => c.forward(img),
            None => Tensor::zeros(
                (img.dim(0)?, self.cfg.visual_dim),
                img.dtype(),
                img.device(),
            ),
        }
    }

    /// A zero GRU state for a batch of `b`.
    pub fn zero_state(&self, b: usize) -> Result<GRUState> {
        self.gru.zero_state(b)
    }

    /// One GRU step with features `[B, 12]`.
    pub fn gru_step(&self, x: &Tensor, state: &GRUState) -> Result<GRUState> {
        self.gru.step(x, state)
    }

    /// Heads from a visual feature, a GRU hidden state and the CCE.
    pub fn heads(&self, visual: &Tensor, h: &Tensor, cce: &Tensor) -> Result<ImeOutputs> {
        let x = self.fuse.forward(&Tensor::cat(&[visual, h], 1)?)?;
        let gb = self.film.forward(cce)?;
        let n = self.cfg.head_hidden;
        let gamma = gb.narrow(1, 0, n)?;
        let beta = gb.narrow(1, n, n)?;
        let x = x
            .broadcast_mul(&(gamma + 1.0)?)?
            .broadcast_add(&beta)?
            .relu()?;
        let x = self.hidden.forward(&x)?.relu()?;
        Ok(ImeOutputs {
            rho: self.head_rho.forward(&x)?,
            delta_perp: self.head_dp.as_ref().map(|l| l.forward(&x)).transpose()?,
            w_ref: self.head_w.forward(&x)?,
            s_logits: self.head_s.forward(&x)?,
            // The release head reads the trunk without training it: its (rare, weighted)
            // targets do not pull the features the command heads use (they meet only in the
            // global gradient-norm clip), and an untrained network commands as one without it.
            release_logit: self
                .head_release
                .as_ref()
                .map(|l| l.forward(&x.detach()))
                .transpose()?,
        })
    }

    /// The GRU run over a history `[B, T, 12]` from a zero state: its final state.
    pub fn gru_over(&self, hist: &Tensor) -> Result<GRUState> {
        self.gru.over(hist)
    }

    /// Full forward over a batch: images `[B, C, S, S]`, history `[B, T, 12]` (run from a zero
    /// state), CCE `[B, cce_dim]`.
    pub fn forward(&self, img: &Tensor, hist: &Tensor, cce: &Tensor) -> Result<ImeOutputs> {
        let state = self.gru_over(hist)?;
        let v = self.visual(img)?;
        self.heads(&v, &state.h, cce)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use hire_core::testing::max_abs_diff;

    #[test]
    fn fused_gru_and_conv_match_step_by_step_and_candle_with_gradients() {
        use candle_core::{DType, Var};
        use candle_nn::VarMap;
        let d = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &d);
        let gru = Gru::new(PHYS_FEATURES, 8, vb.pp("gru")).unwrap();
        // Non-zero biases so that every term is exercised.
        for (name, v) in vm.data().lock().unwrap().iter() {
            if name.contains("bias") {
                v.set(&Tensor::randn(0f32, 0.5, v.dims(), &d).unwrap())
                    .unwrap();
            }
        }
        let hist = Var::randn(0f32, 1.0, (3, 6, PHYS_FEATURES), &d).unwrap();
        let fused = gru.over(hist.as_tensor()).unwrap().h;
        let mut state = gru.zero_state(3).unwrap();
        for i in 0..6 {
            let x = hist
                .as_tensor()
                .narrow(1, i, 1)
                .unwrap()
                .squeeze(1)
                .unwrap();
            state = gru.step(&x, &state).unwrap();
        }
        assert!(max_abs_diff(&fused, &state.h) < 1e-5);
        let probe = Tensor::randn(0f32, 1.0, (3, 8), &d).unwrap();
        let ga = (&fused * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let gb = (&state.h * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let mut vars: Vec<Tensor> = vm
            .all_vars()
            .iter()
            .map(|v| v.as_tensor().clone())
            .collect();
        vars.push(hist.as_tensor().clone());
        for v in &vars {
            let e = max_abs_diff(ga.get(v).unwrap(), gb.get(v).unwrap());
            assert!(e < 1e-4, "GRU gradient differs by {e}");
        }
        // The fused conv equals candle's conv2d + bias, gradients included (even sizes: candle's
        // own conv2d backward fails on an odd input with stride 2).
        let x = Var::randn(0f32, 1.0, (2, 3, 10, 8), &d).unwrap();
        let w = Var::randn(0f32, 1.0, (4, 3, 3, 3), &d).unwrap();
        let b = Var::randn(0f32, 1.0, 4, &d).unwrap();
        let (xt, wt, bt) = (x.as_tensor(), w.as_tensor(), b.as_tensor());
        for relu in [false, true] {
            let ya = if relu {
                hire_isr::fused::conv2d_relu(xt, wt, bt, 2, 1).unwrap()
            } else {
                hire_isr::fused::conv2d(xt, wt, bt, 2, 1).unwrap()
            };
            let yb = xt
                .conv2d(wt, 1, 2, 1, 1)
                .unwrap()
                .broadcast_add(&bt.reshape((1, 4, 1, 1)).unwrap())
                .unwrap();
            let yb = if relu { yb.relu().unwrap() } else { yb };
            assert_eq!(ya.dims(), yb.dims());
            assert!(max_abs_diff(&ya, &yb) < 1e-4, "relu {relu}");
            let probe = Tensor::randn(0f32, 1.0, ya.dims(), &d).unwrap();
            let ga = (&ya * &probe)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let gb = (&yb * &probe)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for v in [xt, wt, bt] {
                let e = max_abs_diff(ga.get(v).unwrap(), gb.get(v).unwrap());
                assert!(e < 1e-3, "conv (relu {relu}) gradient differs by {e}");
            }
        }
    }

    #[test]
    fn strided_view_pool_equals_candle_max_pool() {
        for (h, w) in [(12, 12), (7, 9), (24, 5)] {
            let n = 2 * 3 * h * w;
            let v: Vec<f32> = (0..n).map(|i| ((i * 37 % 101) as f32) / 10.0).collect();
            let x = Tensor::from_vec(v, (2, 3, h, w), &Device::Cpu).unwrap();
            let ours = max_pool_3x3_s2(&x).unwrap();
            let reference = x
                .pad_with_zeros(2, 1, 1)
                .unwrap()
                .pad_with_zeros(3, 1, 1)
                .unwrap()
                .max_pool2d_with_stride(3, 2)
                .unwrap();
            assert_eq!(ours.dims(), reference.dims(), "{h}×{w}");
            let d = max_abs_diff(&ours, &reference);
            assert_eq!(d, 0.0, "{h}×{w}");
        }
    }
}
