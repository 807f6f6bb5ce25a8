//! An aliasing check with teeth: a cross-validated linear probe (L2-regularized logistic
//! regression) at the marked decision states of recorded episodes, on three inputs:
//!
//! - **vision + state**: every pixel of both channels (depth m, intensity) of every view, plus
//!   the proprioceptive state the policies see (TCP position m and orientation as a rotation
//!   matrix, world frame; linear m/s and angular rad/s twist; gripper opening). Near chance
//!   means the decision is aliased for any linear read-out of what the cameras and the robot
//!   state show.
//!   The robot state alone is scored too (`state_only`).
//! - **ordered history**: the 100 Hz F/T wrench (TCP frame, N and N·m) of the last
//!   [`ProbeConfig::window_s`] before the state, averaged into [`ProbeConfig::bin_s`] bins in
//!   time order (bins before the episode start are zero). The positive control: the history
//!   carries the answer.
//! - **shuffled history**: the same bins in a random order per state (seeded): what survives
//!   a shuffle. For an order-only decision ([`crate::expert::order`]) it is near chance.
//!
//! # How it works
//! 1. The states of one decision family (task prefix + class list, the key Fig. 3 uses) are
//!    collected with their label and episode.
//! 2. Folds group whole episodes (states of one episode are correlated): episode `k` of the
//!    sorted episode list goes to fold `k mod folds`.
//! 3. Per fold, the features are centred on the training states and scaled per block (one
//!    channel of one view, one part of the robot state, the whole wrench history: each
//!    block's total variance becomes 1, so sensor noise in a free-space bin is not blown up
//!    to the size of a contact force), a logistic regression is fitted by full-batch gradient descent with Nesterov
//!    momentum (step 1/L from the largest eigenvalue of the training Gram matrix), and the
//!    held-out states are predicted.
//! 4. The score is the balanced accuracy (mean per-class recall) of the pooled out-of-fold
//!    predictions: 0.5 is chance for two classes whatever the class balance.

use hire_core::dataset::{DecisionPoint, Episode, ReasonerSample};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Probe settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProbeConfig {
    /// Cross-validation folds (over episodes).
    pub folds: usize,
    /// Length of the wrench history before a state (s).
    pub window_s: f64,
    /// Width of one history bin (s).
    pub bin_s: f64,
    /// L2 penalty on the weights (on standardized features).
    pub l2: f64,
    /// Gradient-descent iterations per fit.
    pub iterations: usize,
    /// Seed of the history shuffle.
    pub seed: u64,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        ProbeConfig {
            folds: 5,
            window_s: 8.0,
            bin_s: 0.1,
            l2: 1e-3,
            iterations: 300,
            seed: 0,
        }
    }
}

/// Balanced accuracies of one decision family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeRow {
    /// Decision family (task prefix + class list).
    pub family: String,
    /// Marked states used.
    pub states: usize,
    /// Episodes they come from.
    pub episodes: usize,
    /// States per class.
    pub per_class: Vec<usize>,
    /// Images (both channels, every view) + robot state.
    pub vision_state: f64,
    /// The robot state alone (which part of `vision_state` carries a cue).
    pub state_only: f64,
    /// Ordered wrench history.
    pub ordered_history: f64,
    /// The same history bins shuffled in time.
    pub shuffled_history: f64,
}

/// The decision family of a point: its task prefix and its class list (the key of Fig. 3).
pub fn family(d: &DecisionPoint) -> String {
    let task = d.name.split('.').next().unwrap_or("");
    format!("{task}.{}", d.classes.join("-vs-"))
}

/// The blocks of [`vision_state_features`]: one per channel of every view, then position,
/// orientation, linear twist, angular twist, gripper.
pub fn vision_state_blocks(r: &ReasonerSample) -> Vec<std::ops::Range<usize>> {
    let mut out = vec![];
    let mut at = 0;
    for v in &r.obs.views {
        let px = v.width * v.height;
        for c in 0..v.channels {
            out.push(at + c * px..at + (c + 1) * px);
        }
        at += px * v.channels;
    }
    for len in [3, 9, 3, 3, 1] {
        out.push(at..at + len);
        at += len;
    }
    out
}

/// The blocks of [`history_features`]: one, every axis and bin in its own unit (N, N·m), so
/// an axis that carries only sensor noise stays as small as it is.
pub fn history_blocks(cfg: &ProbeConfig) -> Vec<std::ops::Range<usize>> {
    let bins = (cfg.window_s / cfg.bin_s).round().max(1.0) as usize;
    std::iter::once(0..6 * bins).collect()
}

/// Images (every view in order, channel-major: all depth pixels, then all intensity pixels)
/// + the robot state of a sample.
pub fn vision_state_features(r: &ReasonerSample) -> Vec<f64> {
    let mut f: Vec<f64> = vec![];
    for v in &r.obs.views {
        for c in 0..v.channels {
            f.extend(v.data.iter().skip(c).step_by(v.channels).map(|x| *x as f64));
        }
    }
    let p = r.obs.tcp_pose.translation.vector;
    f.extend([p.x, p.y, p.z]);
    f.extend(r.obs.tcp_pose.rotation.to_rotation_matrix().matrix().iter());
    f.extend(r.obs.tcp_twist.linear().iter());
    f.extend(r.obs.tcp_twist.angular().iter());
    f.push(r.obs.gripper);
    f
}

/// The binned wrench history of `ep` before `r` ([`ProbeConfig::window_s`] in
/// [`ProbeConfig::bin_s`] bins, oldest first; axis-major: the bins of Fx, then Fy, …, Mz),
/// `shuffle` = permute the bins (the same permutation on every axis).
pub fn history_features(
    ep: &Episode,
    r: &ReasonerSample,
    cfg: &ProbeConfig,
    shuffle: Option<&mut ChaCha8Rng>,
) -> Vec<f64> {
    let bins = (cfg.window_s / cfg.bin_s).round().max(1.0) as usize;
    let t = r.obs.t.as_secs_f64();
    let t0 = t - bins as f64 * cfg.bin_s;
    let mut sum = vec![[0.0f64; 6]; bins];
    let mut n = vec![0usize; bins];
    for s in &ep.wrench {
        let ts = s.t.as_secs_f64();
        if ts <= t0 || ts > t {
            continue;
        }
        let k = (((ts - t0) / cfg.bin_s) as usize).min(bins - 1);
        let v = s.wrench.as_vector();
        for (j, x) in v.iter().enumerate() {
            sum[k][j] += x;
        }
        n[k] += 1;
    }
    let mut rows: Vec<[f64; 6]> = sum
        .iter()
        .zip(&n)
        .map(|(s, &c)| {
            let c = c.max(1) as f64;
            s.map(|x| x / c)
        })
        .collect();
    if let Some(rng) = shuffle {
        rows.shuffle(rng);
    }
    // Axis-major: all bins of Fx, then of Fy, … (the blocks of [`history_blocks`]).
    (0..6)
        .flat_map(|a| rows.iter().map(move |r| r[a]))
        .collect()
}

/// Cross-validated balanced accuracy of a logistic-regression probe on `x` (one row per
/// state) for binary labels `y`, folds over `groups` (episode ids). Features are centred and
/// scaled per block (`blocks`: ranges of feature indices measured in one unit, e.g. one
/// channel of one view, or the whole wrench history; each block's total variance on the
/// training states becomes 1). `None` with fewer than two classes or two groups.
pub fn cross_validated_balanced_accuracy(
    x: &[Vec<f64>],
    y: &[usize],
    groups: &[u64],
    blocks: &[std::ops::Range<usize>],
    cfg: &ProbeConfig,
) -> Option<f64> {
    let mut ids: Vec<u64> = groups.to_vec();
    ids.sort_unstable();
    ids.dedup();
    let folds = cfg.folds.clamp(2, ids.len().max(2));
    if ids.len() < 2 || !y.contains(&0) || !y.contains(&1) {
        return None;
    }
    let fold_of: BTreeMap<u64, usize> = ids
        .iter()
        .enumerate()
        .map(|(k, g)| (*g, k % folds))
        .collect();
    let mut pred = vec![usize::MAX; y.len()];
    for f in 0..folds {
        let train: Vec<usize> = (0..y.len()).filter(|i| fold_of[&groups[*i]] != f).collect();
        let test: Vec<usize> = (0..y.len()).filter(|i| fold_of[&groups[*i]] == f).collect();
        if test.is_empty() || train.is_empty() {
            continue;
        }
        let model = fit(x, y, &train, blocks, cfg);
        for i in test {
            pred[i] = usize::from(model.score(&x[i]) > 0.0);
        }
    }
    balanced_accuracy(y, &pred)
}

/// Mean per-class recall over the states with a prediction (`usize::MAX` = none).
pub fn balanced_accuracy(y: &[usize], pred: &[usize]) -> Option<f64> {
    let mut recall = vec![];
    for c in 0..2 {
        let of: Vec<usize> = (0..y.len())
            .filter(|i| y[*i] == c && pred[*i] != usize::MAX)
            .collect();
        if of.is_empty() {
            return None;
        }
        recall.push(of.iter().filter(|i| pred[**i] == c).count() as f64 / of.len() as f64);
    }
    Some(recall.iter().sum::<f64>() / recall.len() as f64)
}

struct Model {
    mean: Vec<f64>,
    inv_std: Vec<f64>,
    w: Vec<f64>,
    b: f64,
}

impl Model {
    fn score(&self, x: &[f64]) -> f64 {
        let mut s = self.b;
        for (j, xj) in x.iter().enumerate() {
            if self.inv_std[j] != 0.0 {
                s += self.w[j] * (xj - self.mean[j]) * self.inv_std[j];
            }
        }
        s
    }
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// L2-regularized logistic regression on the rows `idx` of `x`, centred per feature and
/// scaled per block (`blocks`, ranges of feature indices):
/// Nesterov-accelerated gradient descent with the step 1/L, L = λ_max(ZᵀZ/n)/4 + l2 (the
/// largest eigenvalue by power iteration).
fn fit(
    x: &[Vec<f64>],
    y: &[usize],
    idx: &[usize],
    blocks: &[std::ops::Range<usize>],
    cfg: &ProbeConfig,
) -> Model {
    let d = x[idx[0]].len();
    let n = idx.len() as f64;
    let mut mean = vec![0.0; d];
    for &i in idx {
        for (m, v) in mean.iter_mut().zip(&x[i]) {
            *m += v / n;
        }
    }
    let mut var = vec![0.0; d];
    for &i in idx {
        for j in 0..d {
            var[j] += (x[i][j] - mean[j]).powi(2) / n;
        }
    }
    // One scale per block: its features' total variance becomes 1, so relative magnitudes
    // within a block (a force in one bin against sensor noise in another) are kept.
    let mut inv_std = vec![0.0; d];
    for b in blocks {
        let r = b.start.min(d)..b.end.min(d);
        let total: f64 = var[r.clone()].iter().sum();
        if total > 1e-18 {
            let k = 1.0 / total.sqrt();
            for j in r {
                inv_std[j] = k;
            }
        }
    }
    let z: Vec<Vec<f64>> = idx
        .iter()
        .map(|&i| (0..d).map(|j| (x[i][j] - mean[j]) * inv_std[j]).collect())
        .collect();
    let t: Vec<f64> = idx.iter().map(|&i| y[i] as f64).collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
    // λ_max of ZᵀZ/n (with the bias column), by power iteration on Z Zᵀ/n (n × n).
    let mut v = vec![1.0; z.len()];
    let mut lam: f64 = 1.0;
    for _ in 0..30 {
        let u: Vec<f64> = z
            .iter()
            .map(|zi| {
                z.iter()
                    .zip(&v)
                    .map(|(zk, vk)| (dot(zi, zk) + 1.0) * vk)
                    .sum::<f64>()
                    / n
            })
            .collect();
        let norm = dot(&u, &u).sqrt();
        if norm <= 1e-300 {
            break;
        }
        lam = norm / dot(&v, &v).sqrt();
        v = u.iter().map(|x| x / norm).collect();
    }
    let lr = 1.0 / (0.25 * lam.max(1e-9) * 1.05 + cfg.l2);
    let (mut w, mut b) = (vec![0.0; d], 0.0);
    let (mut w_prev, mut b_prev) = (w.clone(), b);
    for k in 0..cfg.iterations {
        let mom = k as f64 / (k as f64 + 3.0);
        let wl: Vec<f64> = w
            .iter()
            .zip(&w_prev)
            .map(|(a, p)| a + mom * (a - p))
            .collect();
        let bl = b + mom * (b - b_prev);
        let mut gw: Vec<f64> = wl.iter().map(|v| cfg.l2 * v).collect();
        let mut gb = 0.0;
        for (zi, ti) in z.iter().zip(&t) {
            let e = (sigmoid(bl + dot(zi, &wl)) - ti) / n;
            gb += e;
            for (g, a) in gw.iter_mut().zip(zi) {
                *g += e * a;
            }
        }
        w_prev = std::mem::replace(
            &mut w,
            wl.iter().zip(&gw).map(|(a, g)| a - lr * g).collect(),
        );
        b_prev = b;
        b = bl - lr * gb;
    }
    Model {
        mean,
        inv_std,
        w,
        b,
    }
}

/// The decision states of `episodes` by [`family`]: for each family, the `(episode, reasoner
/// sample)` indices of its samples with a two-class decision and at least one view, in episode
/// then sample order (families of more than two classes have none, and are left out).
pub fn states_by_family(episodes: &[Episode]) -> BTreeMap<String, Vec<(usize, usize)>> {
    let mut by_family: BTreeMap<String, Vec<(usize, usize)>> = BTreeMap::new();
    for (e, ep) in episodes.iter().enumerate() {
        for (i, r) in ep.reasoner.iter().enumerate() {
            if let Some(d) = &r.decision {
                if d.classes.len() == 2 && !r.obs.views.is_empty() {
                    by_family.entry(family(d)).or_default().push((e, i));
                }
            }
        }
    }
    by_family
}

/// The probe on every decision family of `episodes` with both classes in at least two
/// episodes' states (families of more than two classes are skipped).
pub fn probe_report(episodes: &[Episode], cfg: &ProbeConfig) -> Vec<ProbeRow> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5A0F_F1E5);
    let mut rows = vec![];
    for (fam, states) in states_by_family(episodes) {
        let y: Vec<usize> = states
            .iter()
            .map(|(e, i)| {
                episodes[*e].reasoner[*i]
                    .decision
                    .as_ref()
                    .map_or(0, |d| d.label)
            })
            .collect();
        let groups: Vec<u64> = states.iter().map(|(e, _)| *e as u64).collect();
        let vis: Vec<Vec<f64>> = states
            .iter()
            .map(|(e, i)| vision_state_features(&episodes[*e].reasoner[*i]))
            .collect();
        if vis.iter().any(|v| v.len() != vis[0].len()) {
            continue;
        }
        let hist: Vec<Vec<f64>> = states
            .iter()
            .map(|(e, i)| history_features(&episodes[*e], &episodes[*e].reasoner[*i], cfg, None))
            .collect();
        let shuf: Vec<Vec<f64>> = states
            .iter()
            .map(|(e, i)| {
                history_features(
                    &episodes[*e],
                    &episodes[*e].reasoner[*i],
                    cfg,
                    Some(&mut rng),
                )
            })
            .collect();
        let vb = vision_state_blocks(&episodes[states[0].0].reasoner[states[0].1]);
        let n_px = vb.len().saturating_sub(5);
        let px_end = vb.get(n_px).map_or(0, |b| b.start);
        let state: Vec<Vec<f64>> = vis.iter().map(|v| v[px_end..].to_vec()).collect();
        let sb: Vec<std::ops::Range<usize>> = vb[n_px..]
            .iter()
            .map(|b| b.start - px_end..b.end - px_end)
            .collect();
        let hb = history_blocks(cfg);
        let score = |x: &[Vec<f64>], b: &[std::ops::Range<usize>]| {
            cross_validated_balanced_accuracy(x, &y, &groups, b, cfg).unwrap_or(f64::NAN)
        };
        let mut eps: Vec<u64> = groups.clone();
        eps.sort_unstable();
        eps.dedup();
        rows.push(ProbeRow {
            family: fam,
            states: y.len(),
            episodes: eps.len(),
            per_class: (0..2)
                .map(|c| y.iter().filter(|l| **l == c).count())
                .collect(),
            vision_state: score(&vis, &vb),
            state_only: score(&state, &sb),
            ordered_history: score(&hist, &hb),
            shuffled_history: score(&shuf, &hb),
        });
    }
    rows
}
