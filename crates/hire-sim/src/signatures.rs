//! Wrench signatures of the latch (paper Fig. 5): the sensed 100 Hz wrench decomposed into
//! radial, tangential and normal components about the latch pivot.
//!
//! The pivot comes from the contact interval's privileged `manifold_params` (`pivot_x`,
//! `pivot_y`), the TCP position from the nearest executor/reasoner sample (≤ 20 ms away).

use hire_core::dataset::Episode;
use hire_core::Pose;

/// One decomposed sample: the force the environment exerts on the tool (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolarWrench {
    /// Time (s).
    pub t: f64,
    /// Along the outward radius from the pivot to the TCP (N).
    pub radial: f64,
    /// Along the direction of increasing polar angle (N).
    pub tangential: f64,
    /// Along world +z (N).
    pub normal: f64,
}

/// Decompose the episode's wrench stream during its contact intervals.
pub fn latch_polar_wrench(ep: &Episode) -> Vec<PolarWrench> {
    let mut poses: Vec<(f64, Pose)> = ep
        .executor
        .iter()
        .map(|e| (e.state.t.as_secs_f64(), e.state.tcp_pose))
        .chain(
            ep.reasoner
                .iter()
                .map(|r| (r.obs.t.as_secs_f64(), r.obs.tcp_pose)),
        )
        .collect();
    poses.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = vec![];
    for iv in &ep.intervals {
        let (Some(px), Some(py)) = (
            iv.manifold_params.get("pivot_x"),
            iv.manifold_params.get("pivot_y"),
        ) else {
            continue;
        };
        let (t0, t1) = (iv.start.as_secs_f64() - 0.3, iv.end.as_secs_f64() + 0.5);
        for s in &ep.wrench {
            let t = s.t.as_secs_f64();
            if t < t0 || t > t1 {
                continue;
            }
            let i = poses.partition_point(|p| p.0 <= t);
            let cand = [i.checked_sub(1), Some(i)];
            let Some((pt, pose)) = cand
                .iter()
                .flatten()
                .filter_map(|k| poses.get(*k))
                .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            else {
                continue;
            };
            if (pt - t).abs() > 0.021 {
                continue;
            }
            let f = pose.rotation * s.wrench.force();
            let p = pose.translation.vector;
            let (dx, dy) = (p.x - px, p.y - py);
            let r = (dx * dx + dy * dy).sqrt().max(1e-9);
            let (rx, ry) = (dx / r, dy / r);
            out.push(PolarWrench {
                t,
                radial: f.x * rx + f.y * ry,
                tangential: -f.x * ry + f.y * rx,
                normal: f.z,
            });
        }
    }
    out
}
