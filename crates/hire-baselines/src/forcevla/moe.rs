//! The mixture-of-experts fusion block: router, expert FFNs, the load-balancing loss.

use super::*;

/// The router's decision for a batch of tokens.
#[derive(Debug, Clone)]
pub struct Routing {
    /// Router probabilities `[.., E]` (softmax: each row sums to 1).
    pub probs: Tensor,
    /// Which experts each token goes to `[.., E]` (0/1, `k` ones per row; no gradient).
    pub selected: Tensor,
    /// Combination weights `[.., E]` (zero off the selected experts).
    pub weights: Tensor,
    /// Experts per token.
    pub top_k: usize,
}

/// A mixture-of-experts FFN: a linear router, `E` expert MLPs (`D → hidden → D`), top-`k`
/// dispatch (see the module docs for the weighting).
#[derive(Debug, Clone)]
pub struct MoeFfn {
    pub(super) gate: Linear,
    pub(super) experts: Vec<Mlp>,
    pub(super) top_k: usize,
}

impl MoeFfn {
    /// `experts` experts of width `dim` with `hidden` hidden units, `top_k` per token.
    pub fn new(
        dim: usize,
        hidden: usize,
        experts: usize,
        top_k: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        if experts == 0 || top_k == 0 || top_k > experts {
            candle_core::bail!("moe: need 1 ≤ top_k = {top_k} ≤ experts = {experts}");
        }
        Ok(MoeFfn {
            gate: linear(dim, experts, vb.pp("gate"))?,
            experts: (0..experts)
                .map(|e| Mlp::new(dim, hidden, dim, vb.pp(format!("expert{e}"))))
                .collect::<candle_core::Result<_>>()?,
            top_k,
        })
    }

    /// Number of experts.
    pub fn num_experts(&self) -> usize {
        self.experts.len()
    }

    /// Route tokens `z [.., D]`.
    pub fn route(&self, z: &Tensor) -> candle_core::Result<Routing> {
        let probs = softmax(&self.gate.forward(z)?)?;
        let e = self.experts.len();
        let dims = probs.dims().to_vec();
        let flat: Vec<f32> = probs.detach().flatten_all()?.to_vec1()?;
        let mut sel = vec![0f32; flat.len()];
        for (row, out) in flat.chunks(e).zip(sel.chunks_mut(e)) {
            let mut order: Vec<usize> = (0..e).collect();
            order.sort_by(|a, b| row[*b].total_cmp(&row[*a]).then(a.cmp(b)));
            for &i in &order[..self.top_k] {
                out[i] = 1.0;
            }
        }
        let selected = Tensor::from_vec(sel, dims.as_slice(), probs.device())?;
        let masked = (&probs * &selected)?;
        let weights = if self.top_k == 1 {
            masked
        } else {
            let s = (masked.sum_keepdim(D::Minus1)? + 1e-9)?;
            masked.broadcast_div(&s)?
        };
        Ok(Routing {
            probs,
            selected,
            weights,
            top_k: self.top_k,
        })
    }

    /// `Σ_e w_e · expert_e(z)` and the routing.
    pub fn forward(&self, z: &Tensor) -> candle_core::Result<(Tensor, Routing)> {
        let r = self.route(z)?;
        let mut out: Option<Tensor> = None;
        for (i, ex) in self.experts.iter().enumerate() {
            let w = r.weights.narrow(D::Minus1, i, 1)?;
            let y = ex.forward(z)?.broadcast_mul(&w)?;
            out = Some(match out {
                None => y,
                Some(o) => (o + y)?,
            });
        }
        let out = out.ok_or_else(|| candle_core::Error::Msg("moe: no experts".into()))?;
        Ok((out, r))
    }
}

/// Switch Transformer load-balancing loss over valid tokens: `E · Σ_e f_e P_e` with `f_e` the
/// fraction of tokens whose top choice is `e` (no gradient) and `P_e` the mean router
/// probability of `e`. Equals 1 for perfectly balanced routing. `mask [B, N]`.
pub fn load_balance_loss(r: &Routing, mask: &Tensor) -> candle_core::Result<Tensor> {
    let e = r.probs.dim(D::Minus1)?;
    let m = mask.unsqueeze(D::Minus1)?;
    let n = (mask.sum_all()? + 1e-6)?;
    let p = r.probs.broadcast_mul(&m)?.sum((0, 1))?.broadcast_div(&n)?; // [E]
    let f = (r
        .selected
        .broadcast_mul(&m)?
        .sum((0, 1))?
        .broadcast_div(&n)?
        / r.top_k as f64)?
        .detach();
    (p * f)?.sum_all()? * e as f64
}

/// The fusion block: `x + SelfAttn(LN x)`, then `x + MoE(LN x)`.
#[derive(Debug, Clone)]
pub struct FusionBlock {
    pub(super) ln1: LayerNorm,
    pub(super) attn: SelfAttention,
    pub(super) ln2: LayerNorm,
    pub(super) moe: MoeFfn,
}

impl FusionBlock {
    /// Width `dim`, `heads` heads, MoE of `experts` FFNs (`dim · ffn_mult` hidden), `top_k`.
    pub fn new(
        dim: usize,
        heads: usize,
        ffn_mult: usize,
        experts: usize,
        top_k: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(FusionBlock {
            ln1: LayerNorm::new(dim, vb.pp("ln1"))?,
            attn: SelfAttention::new(dim, heads, vb.pp("attn"))?,
            ln2: LayerNorm::new(dim, vb.pp("ln2"))?,
            moe: MoeFfn::new(dim, dim * ffn_mult, experts, top_k, vb.pp("moe"))?,
        })
    }

    /// Fuse `x [B, N, D]` with key mask `mask [B, N]`.
    pub fn forward(&self, x: &Tensor, mask: &Tensor) -> candle_core::Result<(Tensor, Routing)> {
        let km = KeyMask::new(mask)?;
        let x = (x + self.attn.forward(&self.ln1.forward(x)?, Some(&km))?)?;
        let (y, r) = self.moe.forward(&self.ln2.forward(&x)?)?;
        Ok(((x + y)?, r))
    }
}
