//! Training samples of the tokenizer: normalized action chunks and the wrench stream over them.

use super::*;

/// The reasoner samples (episode, sample) with a target chunk.
pub(super) fn index(episodes: &[Episode]) -> Vec<(usize, usize)> {
    hire_isr::data::target_samples(episodes)
}

pub(super) fn tokenizer_stats(
    episodes: &[Episode],
    items: &[(usize, usize)],
    h: usize,
) -> TokenizerStats {
    let (fs, ms) = wrench_scales(episodes.iter().flat_map(|e| e.wrench.iter()));
    let samples = items.iter().map(|&(e, i)| &episodes[e].reasoner[i]);
    let (mean, std) = action_stats(samples, h);
    TokenizerStats {
        action_mean: mean,
        action_std: std,
        force_scale: fs,
        moment_scale: ms,
    }
}

pub(super) fn norm_wrench(w: &hire_core::Wrench, st: &TokenizerStats) -> [f32; 6] {
    let v = w.as_vector();
    let mut o = [0f32; 6];
    for i in 0..6 {
        let s = if i < 3 {
            st.force_scale
        } else {
            st.moment_scale
        };
        let x = (v[i] / s) as f32;
        o[i] = if x.is_finite() {
            x.clamp(-10.0, 10.0)
        } else {
            0.0
        };
    }
    o
}

pub(super) fn norm_action(a: &[f64; ACTION_DIM], st: &TokenizerStats, out: &mut Vec<f32>) {
    for (k, x) in a.iter().enumerate() {
        let v = ((x - st.action_mean[k]) / st.action_std[k]) as f32;
        out.push(if v.is_finite() { v } else { 0.0 });
    }
}

/// A tokenizer batch: normalized chunks `[B, H, 7]`, fast-rate wrench `[B, T+1, 6]` and
/// fast-rate targets `[B, T+1, 7]`.
pub(super) fn tokenizer_batch(
    episodes: &[Episode],
    logs: &[WrenchLog],
    items: &[(usize, usize)],
    cfg: &TokenizerConfig,
    st: &TokenizerStats,
    dev: &Device,
) -> Result<(Tensor, Tensor, Tensor)> {
    let h = cfg.chunk;
    let t = cfg.chunk_steps() + 1;
    let (mut a, mut w, mut y) = (Vec::new(), Vec::new(), Vec::new());
    for &(e, i) in items {
        let s = &episodes[e].reasoner[i];
        let acts = chunk_to_actions(&s.obs.tcp_pose, &s.target, h)
            .ok_or_else(|| Error::invalid("rdp data", "empty target chunk"))?;
        for row in &acts {
            norm_action(row, st, &mut a);
        }
        for j in 0..t {
            let sec = j as f64 / cfg.rate_hz;
            let at = s.obs.t + std::time::Duration::from_secs_f64(sec);
            match logs[e].latest_at(at) {
                Some(ws) => w.extend(norm_wrench(&ws.wrench, st)),
                None => w.extend([0f32; 6]),
            }
            let r = crate::common::nets::relative_at(&acts, s.obs.gripper, cfg.chunk_dt_s, sec);
            norm_action(&r, st, &mut y);
        }
    }
    let b = items.len();
    Ok((
        Tensor::from_vec(a, (b, h, ACTION_DIM), dev)?,
        Tensor::from_vec(w, (b, t, 6), dev)?,
        Tensor::from_vec(y, (b, t, ACTION_DIM), dev)?,
    ))
}
