//! Spatial-softmax keypoint tokens: one token per camera view that says *where* things are in
//! the image, to sub-pixel precision.
//!
//! The patch tokens ([`crate::backbone`]) embed each 12 × 12 patch linearly: they tell the
//! transformer what is in a patch, and its position only to the patch. Locating a socket to a
//! few millimetres, or a latch arm's angle, from 150 demonstrations then has to be learned
//! inside the patch embedding. A spatial softmax (Levine et al. 2016, "End-to-End Training of
//! Deep Visuomotor Policies"; the image encoders of robomimic and Diffusion Policy) gives that
//! position as a number instead:
//!
//! 1. the view (`C × S × S`, rebuilt from its patches) → 3 × 3 conv, stride 2, ReLU →
//!    3 × 3 conv, stride 1, ReLU → 1 × 1 conv to `K` feature maps (`S/2 × S/2`);
//! 2. per map, a softmax over its pixels and the expected pixel position under it: `K` points
//!    (x, y) in [−1, 1] (image x to the right, y down);
//! 3. the `2K` coordinates → linear → a `D`-wide token, plus a learned embedding of the view.
//!
//! A view that is missing (its patches masked) gives a masked token. `K` is the observation
//! config's `keypoints` ([`crate::backbone::ObsConfig::keypoints`]; 0 = no keypoint tokens,
//! the default).

use crate::backbone::ObsConfig;
use crate::nn::{linear, Linear};
use candle_core::{Device, Module, Result, Tensor, D};
use candle_nn::{conv2d, Conv2d, Conv2dConfig, VarBuilder};

/// Channels of the ISR stem's two 3 × 3 convolutions.
pub const STEM_CHANNELS: [usize; 2] = [16, 32];

/// A spatial softmax over a small conv stem: images `[N, C, S, S]` → `K` keypoints
/// `[N, K, 2]`, the expected (x, y) position in [−1, 1] of each of `K` learned feature maps
/// (parameters under `vb`: `conv0`, `conv1`, `maps`). Steps 1–2 of the module docs; also the
/// IME's `keypoints` visual encoder.
#[derive(Debug, Clone)]
pub struct SpatialSoftmax {
    convs: [Conv2d; 2],
    maps: Conv2d,
    /// `[(S/2)², 2]`: each feature-map pixel's (x, y) in [−1, 1].
    grid: Tensor,
}

impl SpatialSoftmax {
    /// `channels` input channels, `stem` the two convolutions' channels, `keypoints` ≥ 1 maps,
    /// images `image_size` pixels square (even).
    pub fn new(
        channels: usize,
        stem: [usize; 2],
        keypoints: usize,
        image_size: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        if keypoints == 0 || image_size < 2 || !image_size.is_multiple_of(2) {
            candle_core::bail!(
                "keypoints = {keypoints} needs ≥ 1 keypoint and an even image size (got {image_size})"
            );
        }
        let pad1 = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        let m = image_size / 2;
        let mut grid = Vec::with_capacity(m * m * 2);
        let coord = |i: usize| (2.0 * i as f32 + 1.0) / m as f32 - 1.0;
        for y in 0..m {
            for x in 0..m {
                grid.push(coord(x));
                grid.push(coord(y));
            }
        }
        Ok(SpatialSoftmax {
            convs: [
                conv2d(channels, stem[0], 3, pad1, vb.pp("conv0"))?,
                conv2d(stem[0], stem[1], 3, pad1, vb.pp("conv1"))?,
            ],
            maps: conv2d(
                stem[1],
                keypoints,
                1,
                Conv2dConfig::default(),
                vb.pp("maps"),
            )?,
            grid: Tensor::from_vec(grid, (m * m, 2), &Device::Cpu)?,
        })
    }

    /// The keypoints `[N, K, 2]` (x, y in [−1, 1]) of images `[N, C, S, S]`.
    pub fn forward(&self, images: &Tensor) -> Result<Tensor> {
        let x = conv(&self.convs[0], images, 2, 1, true)?;
        let x = conv(&self.convs[1], &x, 1, 1, true)?;
        let x = conv(&self.maps, &x, 1, 0, false)?;
        let (n, k, h, w) = x.dims4()?;
        let att = crate::fused::softmax(&x.reshape((n, k, h * w))?)?;
        att.broadcast_matmul(&self.grid.to_device(att.device())?)
    }
}

/// The ISR's keypoint tokens (parameters under `vb`: the [`SpatialSoftmax`]'s, `proj`,
/// `view_embed`).
#[derive(Debug, Clone)]
pub struct KeypointStem {
    softmax: SpatialSoftmax,
    proj: Linear,
    view_embed: Tensor,
    keypoints: usize,
    views: usize,
    image_size: usize,
    patch: usize,
    channels: usize,
}

/// The fused convolution (its own backward; candle's conv2d backward is slow on the CPU) with
/// the layer's weights.
fn conv(c: &Conv2d, x: &Tensor, stride: usize, padding: usize, relu: bool) -> Result<Tensor> {
    let b = c
        .bias()
        .ok_or_else(|| candle_core::Error::msg("keypoint stem: a conv without bias"))?;
    if relu {
        crate::fused::conv2d_relu(x, c.weight(), b, stride, padding)
    } else {
        crate::fused::conv2d(x, c.weight(), b, stride, padding)
    }
}

impl KeypointStem {
    /// Build for `obs` (`obs.keypoints ≥ 1`, an even `obs.image_size`) with token width `d`.
    pub fn new(obs: &ObsConfig, d: usize, vb: VarBuilder) -> Result<Self> {
        let k = obs.keypoints;
        Ok(KeypointStem {
            softmax: SpatialSoftmax::new(
                obs.channels,
                STEM_CHANNELS,
                k,
                obs.image_size,
                vb.clone(),
            )?,
            proj: linear(2 * k, d, vb.pp("proj"))?,
            view_embed: vb.get_with_hints(
                (obs.views.len(), d),
                "view_embed",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            keypoints: k,
            views: obs.views.len(),
            image_size: obs.image_size,
            patch: obs.patch,
            channels: obs.channels,
        })
    }

    /// The views as images `[B·V, C, S, S]` from the patch tensor `[B, V·(S/p)², p·p·C]`
    /// ([`crate::backbone::ObsEncoding`]'s row-major patch layout).
    pub fn images(&self, patches: &Tensor) -> Result<Tensor> {
        let b = patches.dim(0)?;
        let (s, p, c) = (self.image_size, self.patch, self.channels);
        let n = s / p;
        patches
            .reshape((b * self.views, n, n, p, p, c))?
            // (view, patch row, patch col, y, x, c) → (view, c, patch row, y, patch col, x)
            .permute((0, 5, 1, 3, 2, 4))?
            .contiguous()?
            .reshape((b * self.views, c, s, s))
    }

    /// The keypoints `[B·V, K, 2]` (x, y in [−1, 1]) of images `[B·V, C, S, S]`.
    pub fn keypoints(&self, images: &Tensor) -> Result<Tensor> {
        self.softmax.forward(images)
    }

    /// One token per view `[B, V, D]` and its mask `[B, V]` (a view is present where its first
    /// patch is), from the patches and their mask `[B, V·(S/p)²]`.
    pub fn tokens(&self, patches: &Tensor, patch_mask: &Tensor) -> Result<(Tensor, Tensor)> {
        let b = patches.dim(0)?;
        let kp = self.keypoints(&self.images(patches)?)?;
        let kp = kp.reshape((b, self.views, 2 * self.keypoints))?;
        let tok = self.proj.forward(&kp)?.broadcast_add(&self.view_embed)?;
        let ppv = patch_mask.dim(1)? / self.views.max(1);
        let mask = patch_mask
            .reshape((b, self.views, ppv))?
            .narrow(D::Minus1, 0, 1)?
            .squeeze(D::Minus1)?;
        Ok((tok, mask))
    }
}
