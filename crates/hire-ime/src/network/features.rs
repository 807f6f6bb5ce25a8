//! Inputs of the IME network built from robot data: the per-tick motion–wrench feature of
//! `H^E` (relative to the contact-entry pose) and the wrist image as a `[C, S, S]` array.

use super::config::ImeNetConfig;
use super::model::PHYS_FEATURES;
use super::NetError;
use hire_core::{Image, Pose, Wrench};

/// The 12 physical features of one tick, normalized:
/// `[f (3) / force_scale, m (3) / moment_scale, p_rel (3) / position_scale, r_rel (3) / rotation_scale]`
/// with `wrench` the sensed wrench in the TCP frame, `p_rel`, `r_rel` the translation (m) and
/// rotation vector (rad) of `entry⁻¹ · pose`, i.e. the TCP motion since contact entry expressed
/// in the entry TCP frame. Non-finite inputs become 0 (the projection and limits guard the
/// output; the network never sees NaN).
pub fn phys_features(
    cfg: &ImeNetConfig,
    pose: &Pose,
    entry: &Pose,
    wrench: &Wrench,
) -> [f32; PHYS_FEATURES] {
    let rel = entry.inverse() * pose;
    let p = rel.translation.vector;
    let r = rel.rotation.scaled_axis();
    let f = wrench.force();
    let m = wrench.moment();
    let mut out = [0f32; PHYS_FEATURES];
    for i in 0..3 {
        out[i] = (f[i] / cfg.force_scale) as f32;
        out[3 + i] = (m[i] / cfg.moment_scale) as f32;
        out[6 + i] = (p[i] / cfg.position_scale) as f32;
        out[9 + i] = (r[i] / cfg.rotation_scale) as f32;
    }
    for x in &mut out {
        if !x.is_finite() {
            *x = 0.0;
        }
    }
    out
}

/// The GRU input window of `H^E`: the last `t_len` rows of `rows` (oldest first), left-padded
/// with zero rows when fewer are given (the interval start), flattened to `t_len · 12` values.
/// Training windows ([`super::dataset`]) and run-time windows ([`super::ImeExecutor`]) are both
/// built here, so the network sees the same function of the history in both.
pub fn history_window<'a>(
    rows: impl ExactSizeIterator<Item = &'a [f32; PHYS_FEATURES]>,
    t_len: usize,
) -> Vec<f32> {
    let mut out = vec![0f32; t_len * PHYS_FEATURES];
    let len = rows.len();
    let n = len.min(t_len);
    let pad = t_len - n;
    for (row, f) in rows.skip(len - n).enumerate() {
        let at = (pad + row) * PHYS_FEATURES;
        out[at..at + PHYS_FEATURES].copy_from_slice(f);
    }
    out
}

/// The wrist image as `C × S × S` values (channels first), checked against the config.
/// `None` (no wrist camera) gives zeros. Non-finite pixels (depth rays that hit nothing)
/// become 0.
pub fn image_chw(cfg: &ImeNetConfig, img: Option<&Image>) -> Result<Vec<f32>, NetError> {
    let s = cfg.image_size;
    let c = cfg.image_channels;
    let Some(img) = img else {
        return Ok(vec![0.0; c * s * s]);
    };
    if img.width != s || img.height != s || img.channels != c || !img.is_consistent() {
        return Err(NetError::Input(format!(
            "wrist view `{}` is {}×{}×{} ({} values), the IME network expects {s}×{s}×{c}: \
             set `image_size`/`image_channels` in the executor config to match the camera",
            img.name,
            img.width,
            img.height,
            img.channels,
            img.data.len()
        )));
    }
    let mut out = vec![0f32; c * s * s];
    for y in 0..s {
        for x in 0..s {
            for k in 0..c {
                let v = img.data[(y * s + x) * c + k];
                out[k * s * s + y * s + x] = if v.is_finite() { v } else { 0.0 };
            }
        }
    }
    Ok(out)
}
