//! The local policy's inputs (wrench history, proprioception) and training batches.

use super::*;

/// The min–max normalized wrench history at `t` (TCP frame), `[M, 7]` row-major: step `m` is
/// the newest sample at `t − (M − 1 − m) / history_hz`; steps before the stream are zero with
/// validity 0.
pub fn history(cfg: &LocalConfig, st: &LocalStats, log: &WrenchLog, t: Instant) -> Vec<f32> {
    let m = cfg.history_steps();
    let mut out = Vec::with_capacity(m * HIST_FEATURES);
    for i in 0..m {
        let back = (m - 1 - i) as f64 / cfg.history_hz;
        let at = t.as_secs_f64() - back;
        let s = if at < 0.0 {
            None
        } else {
            log.latest_at(Instant::from_secs_f64(at))
        };
        match s {
            Some(s) => {
                let v = s.wrench.as_vector();
                for k in 0..6 {
                    let span = (st.wrench_max[k] - st.wrench_min[k]).max(1e-6);
                    let x = (2.0 * (v[k] - st.wrench_min[k]) / span - 1.0) as f32;
                    out.push(if x.is_finite() {
                        x.clamp(-2.0, 2.0)
                    } else {
                        0.0
                    });
                }
                out.push(1.0);
            }
            None => out.extend([0f32; HIST_FEATURES]),
        }
    }
    out
}

/// Proprioceptive features: motion since `entry` in the entry TCP frame (scaled) and gripper.
pub fn proprio(st: &LocalStats, entry: &Pose, state: &RobotState) -> [f32; PROPRIO] {
    let rel = entry.inverse() * state.tcp_pose;
    let p = rel.translation.vector / st.pos_scale;
    let r = rel.rotation.scaled_axis() / st.rot_scale;
    let mut o = [
        p.x as f32,
        p.y as f32,
        p.z as f32,
        r.x as f32,
        r.y as f32,
        r.z as f32,
        state.gripper as f32,
    ];
    for x in &mut o {
        if !x.is_finite() {
            *x = 0.0;
        } else {
            *x = x.clamp(-100.0, 100.0);
        }
    }
    o
}

/// A pose target relative to the measured TCP (TCP frame): `[dx, dy, dz, rx, ry, rz]` (m, rad).
pub fn relative_pose(tcp: &Pose, target: &Pose) -> [f64; 6] {
    let rel = tcp.inverse() * target;
    let p = rel.translation.vector;
    let r = rel.rotation.scaled_axis();
    [p.x, p.y, p.z, r.x, r.y, r.z]
}

/// One training sample: (episode, executor sample, sample index of its chunk ends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item {
    /// Episode.
    pub ep: usize,
    /// Executor sample.
    pub i: usize,
}

/// Every executor sample of the episodes.
pub fn items(episodes: &[Episode]) -> Vec<Item> {
    episodes
        .iter()
        .enumerate()
        .flat_map(|(ep, e)| (0..e.executor.len()).map(move |i| Item { ep, i }))
        .collect()
}

/// Dataset statistics (min–max wrench over all executor samples' streams, target scales).
pub fn stats(episodes: &[Episode], items: &[Item], chunk: usize) -> LocalStats {
    let mut lo = [f64::INFINITY; 6];
    let mut hi = [f64::NEG_INFINITY; 6];
    for e in episodes {
        for s in &e.wrench {
            for k in 0..6 {
                let v = s.wrench.v[k];
                if v.is_finite() {
                    lo[k] = lo[k].min(v);
                    hi[k] = hi[k].max(v);
                }
            }
        }
    }
    for k in 0..6 {
        if !lo[k].is_finite() || !hi[k].is_finite() || hi[k] - lo[k] < 1e-3 {
            let c = if lo[k].is_finite() { lo[k] } else { 0.0 };
            lo[k] = c - 1.0;
            hi[k] = c + 1.0;
        }
    }
    let (mut pos, mut rot, mut f, mut m) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for it in items {
        let e = &episodes[it.ep];
        let s = &e.executor[it.i];
        for c in 0..chunk {
            let t = target_sample(e, it.i, c);
            let r = relative_pose(&s.state.tcp_pose, &e.executor[t].expert.pose_target);
            pos.extend(r[..3].iter().map(|x| x.abs()));
            rot.extend(r[3..].iter().map(|x| x.abs()));
        }
        let w = s.expert.wrench_target;
        f.extend((0..3).map(|k| w[k].abs()));
        m.extend((3..6).map(|k| w[k].abs()));
    }
    let p99 = |v: &mut Vec<f64>, floor: f64| {
        v.retain(|x| x.is_finite());
        if v.is_empty() {
            return floor;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        v[((v.len() - 1) as f64 * 0.99) as usize].max(floor)
    };
    LocalStats {
        wrench_min: lo,
        wrench_max: hi,
        pos_scale: p99(&mut pos, 1e-4),
        rot_scale: p99(&mut rot, 1e-3),
        force_scale: p99(&mut f, 0.5),
        moment_scale: p99(&mut m, 0.05),
    }
}

/// The executor sample holding the `c`-th target of sample `i`'s chunk (same interval, held at
/// its end).
pub(super) fn target_sample(e: &Episode, i: usize, c: usize) -> usize {
    let iv = e.executor[i].interval;
    let mut j = i;
    for _ in 0..c {
        if j + 1 < e.executor.len() && e.executor[j + 1].interval == iv {
            j += 1;
        }
    }
    j
}

/// A training batch: inputs `(history, proprio, context)` and targets.
#[allow(clippy::type_complexity)]
pub fn batch(
    cfg: &LocalConfig,
    st: &LocalStats,
    episodes: &[Episode],
    logs: &[WrenchLog],
    cces: &[Vec<Vec<f32>>],
    batch: &[Item],
    dev: &Device,
) -> Result<((Tensor, Tensor, Tensor), LocalTargets)> {
    let b = batch.len();
    let (mut h, mut p, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let (mut tp, mut tw, mut tf, mut ts, mut tg) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for it in batch {
        let e = &episodes[it.ep];
        let s = &e.executor[it.i];
        let iv = e.intervals.get(s.interval).ok_or_else(|| {
            Error::invalid(
                "force-policy data",
                format!(
                    "executor sample {} names interval {} of {}",
                    it.i,
                    s.interval,
                    e.intervals.len()
                ),
            )
        })?;
        h.extend(history(cfg, st, &logs[it.ep], s.state.t));
        p.extend(proprio(st, &iv.entry.tcp_pose, &s.state));
        let ctx = cces[it.ep]
            .get(s.interval)
            .filter(|v| v.len() == cfg.cce_dim);
        match ctx {
            Some(v) => c.extend(v.iter().copied()),
            None => c.extend(std::iter::repeat_n(0f32, cfg.cce_dim)),
        }
        for k in 0..cfg.chunk {
            let t = target_sample(e, it.i, k);
            let r = relative_pose(&s.state.tcp_pose, &e.executor[t].expert.pose_target);
            for (j, x) in r.iter().enumerate() {
                let sc = if j < 3 { st.pos_scale } else { st.rot_scale };
                // Rare setpoint jumps (beyond 5× the 99th percentile) saturate instead of
                // dominating the loss.
                tp.push(finite((x / sc).clamp(-TARGET_CLAMP, TARGET_CLAMP)));
            }
        }
        let w = s.expert.wrench_target;
        for k in 0..6 {
            let sc = if k < 3 {
                st.force_scale
            } else {
                st.moment_scale
            };
            let on = s.expert.force_axes[k];
            tw.push(if on {
                finite((w[k] / sc).clamp(-TARGET_CLAMP, TARGET_CLAMP))
            } else {
                0.0
            });
            ts.push(if on { 1.0f32 } else { 0.0 });
        }
        let fr = interaction_frame_target(&s.expert, &s.state);
        tf.extend(rot_to_6d(&fr).iter().map(|x| *x as f32));
        tg.push(finite(s.expert.gripper.clamp(0.0, 1.0)));
    }
    let m = cfg.history_steps();
    Ok((
        (
            Tensor::from_vec(h, (b, m, HIST_FEATURES), dev)?,
            Tensor::from_vec(p, (b, PROPRIO), dev)?,
            Tensor::from_vec(c, (b, cfg.cce_dim), dev)?,
        ),
        LocalTargets {
            pose: Tensor::from_vec(tp, (b, cfg.chunk * 6), dev)?,
            w_ref: Tensor::from_vec(tw, (b, 6), dev)?,
            frame: Tensor::from_vec(tf, (b, 6), dev)?,
            s: Tensor::from_vec(ts, (b, 6), dev)?,
            gripper: Tensor::from_vec(tg, (b, 1), dev)?,
        },
    ))
}
