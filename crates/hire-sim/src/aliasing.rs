//! How aliased the marked decision states really are: pixel differences between paired
//! decision states that need **different** actions (label 0 vs label 1 of one decision) next to
//! pairs that need the **same** action (two label-0 states) and, for scale, a state 1 s later.
//!
//! Differences are mean absolute differences per pixel, averaged over the task's views:
//! intensity in [0, 1] and depth in m.

use hire_core::dataset::{Episode, ReasonerSample};
use serde::{Deserialize, Serialize};

/// Mean absolute image differences of one pair kind.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PixelDiff {
    /// Intensity channel (0..1).
    pub intensity: f64,
    /// Depth channel (m).
    pub depth_m: f64,
    /// Number of pairs averaged.
    pub pairs: usize,
}

/// One decision of one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AliasRow {
    /// Decision name.
    pub decision: String,
    /// Label-0 vs label-1 states (different correct actions).
    pub aliased: PixelDiff,
    /// Two label-0 states (same correct action).
    pub same_action: PixelDiff,
    /// A label-0 state vs the state 1 s later (a visibly different state, for scale).
    pub one_second_later: PixelDiff,
}

fn diff(a: &ReasonerSample, b: &ReasonerSample) -> Option<(f64, f64)> {
    let mut di = 0.0;
    let mut dd = 0.0;
    let mut n = 0.0;
    for va in &a.obs.views {
        let vb = b.obs.view(&va.name)?;
        dd += va.mean_abs_diff(vb, 0)?;
        di += va.mean_abs_diff(vb, 1)?;
        n += 1.0;
    }
    (n > 0.0).then(|| (di / n, dd / n))
}

fn acc(d: &mut PixelDiff, x: Option<(f64, f64)>) {
    if let Some((i, dep)) = x {
        let k = d.pairs as f64;
        d.intensity = (d.intensity * k + i) / (k + 1.0);
        d.depth_m = (d.depth_m * k + dep) / (k + 1.0);
        d.pairs += 1;
    }
}

/// Fraction of decision-point samples whose recorded expert chunk decodes (nearest prototype,
/// [`hire_core::dataset::DecisionPoint::decode`]) to the ground-truth label, per decision name:
/// a check that the prototypes describe what the expert actually does.
pub fn expert_decode_accuracy(episodes: &[Episode]) -> Vec<(String, usize, usize)> {
    let mut m: std::collections::BTreeMap<String, (usize, usize)> = Default::default();
    for ep in episodes {
        for r in &ep.reasoner {
            if let Some(d) = &r.decision {
                let e = m.entry(d.name.clone()).or_default();
                e.1 += 1;
                if d.decode(&r.obs.tcp_pose, &r.target) == Some(d.label) {
                    e.0 += 1;
                }
            }
        }
    }
    m.into_iter().map(|(k, (a, n))| (k, a, n)).collect()
}

/// Pixel differences over episodes recorded with images.
pub fn aliasing_report(episodes: &[Episode]) -> Vec<AliasRow> {
    let mut rows: Vec<AliasRow> = vec![];
    for ep in episodes {
        // One decision family = task prefix + class list (the connector names its label-0
        // states by situation: pre-insertion / failed-acquisition).
        let key = |d: &hire_core::dataset::DecisionPoint| {
            let prefix = d.name.split('.').next().unwrap_or("");
            if prefix == "connector" {
                format!("{prefix}.{}", d.classes.join("-vs-"))
            } else {
                d.name.clone()
            }
        };
        let mut names: Vec<String> = ep
            .reasoner
            .iter()
            .filter_map(|r| r.decision.as_ref().map(key))
            .collect();
        names.sort();
        names.dedup();
        for name in names {
            let of = |label: usize| ep.decision_samples(|d| key(d) == name && d.label == label);
            let (l0, l1) = (of(0), of(1));
            let idx = match rows.iter().position(|r| r.decision == name) {
                Some(i) => i,
                None => {
                    rows.push(AliasRow {
                        decision: name.clone(),
                        aliased: PixelDiff::default(),
                        same_action: PixelDiff::default(),
                        one_second_later: PixelDiff::default(),
                    });
                    rows.len() - 1
                }
            };
            let row = &mut rows[idx];
            // The last state before the decision and the first after it are the hardest pair.
            if let (Some(&a), Some(&b)) = (l0.last(), l1.first()) {
                acc(&mut row.aliased, diff(&ep.reasoner[a], &ep.reasoner[b]));
            }
            if l0.len() >= 2 {
                acc(
                    &mut row.same_action,
                    diff(&ep.reasoner[l0[0]], &ep.reasoner[l0[l0.len() - 1]]),
                );
            }
            if let Some(&a) = l0.last() {
                if let Some(later) = ep.reasoner.get(a + 5) {
                    acc(&mut row.one_second_later, diff(&ep.reasoner[a], later));
                }
            }
        }
    }
    rows
}

/// Per view, the number of pixels of channel `c` (0 depth in m, 1 intensity in [0, 1]) whose
/// value differs by more than `tol` between two samples; the largest count over the views.
/// `None` when the samples do not carry the same views of the same shape.
pub fn changed_pixels(a: &ReasonerSample, b: &ReasonerSample, c: usize, tol: f64) -> Option<usize> {
    let mut most = 0;
    for va in &a.obs.views {
        let vb = b.obs.view(&va.name)?;
        if (va.width, va.height, va.channels) != (vb.width, vb.height, vb.channels)
            || c >= va.channels
        {
            return None;
        }
        let n = va
            .data
            .iter()
            .zip(&vb.data)
            .skip(c)
            .step_by(va.channels)
            .filter(|(x, y)| (**x as f64 - **y as f64).abs() > tol)
            .count();
        most = most.max(n);
    }
    (a.obs.views.len() == b.obs.views.len()).then_some(most)
}

/// What the robot state says about a pair of samples: |Δposition| (m), |Δorientation| (rad),
/// the larger angular and the larger linear speed of the two (rad/s, m/s), |Δgripper|.
pub fn state_gap(a: &ReasonerSample, b: &ReasonerSample) -> [f64; 5] {
    let dp = (a.obs.tcp_pose.translation.vector - b.obs.tcp_pose.translation.vector).norm();
    let dr = a.obs.tcp_pose.rotation.angle_to(&b.obs.tcp_pose.rotation);
    let w = a
        .obs
        .tcp_twist
        .angular()
        .norm()
        .max(b.obs.tcp_twist.angular().norm());
    let v = a
        .obs
        .tcp_twist
        .linear()
        .norm()
        .max(b.obs.tcp_twist.linear().norm());
    [dp, dr, w, v, (a.obs.gripper - b.obs.gripper).abs()]
}

/// How far apart two reasoner states are, as the aliasing checks measure it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateGap {
    /// Pixels per view (of the first view).
    pub pixels: usize,
    /// Pixels whose intensity differs by more than 0.1 (the most over the views).
    pub intensity: usize,
    /// Pixels whose depth differs by more than 1 cm (the most over the views).
    pub depth: usize,
    /// [`state_gap`]: |Δposition| (m), |Δorientation| (rad), the larger angular (rad/s) and
    /// linear (m/s) speed, |Δgripper|.
    pub state: [f64; 5],
}

impl std::fmt::Display for StateGap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [dp, dr, w, v, dg] = self.state;
        write!(
            f,
            "{}/{} px Δintensity > 0.1, {} px Δdepth > 1 cm, Δp {:.2} mm, Δrot {:.3}°, \
             ω {w:.4} rad/s, v {:.2} mm/s, Δgripper {dg:.4}",
            self.intensity,
            self.pixels,
            self.depth,
            dp * 1e3,
            dr.to_degrees(),
            v * 1e3
        )
    }
}

/// What the measured twist may add to a settled state's speed (linear m/s, angular rad/s):
/// four times the norm of the default sensor's twist noise (σ 2 mm/s and 0.01 rad/s per axis,
/// [`crate::SensorConfig::twist_noise`]). Decision states are settled by the true speed; the
/// observation's speed is that plus the noise.
pub const MEASURED_TWIST_ALLOWANCE: [f64; 2] = [4.0 * 1.732_1 * 0.002, 4.0 * 1.732_1 * 0.01];

/// Whether two states look alike to a policy: at most 1 % of the pixels of any view change
/// visibly in either channel (a whole-image mean would let dozens of fully changed pixels
/// through), positions within 8 mm (both at the hover, 4 mm each), orientations within 1°,
/// both settled ([`crate::tasks::DECISION_MAX_SPEED`], [`crate::tasks::DECISION_MAX_ANGULAR_SPEED`])
/// (plus [`MEASURED_TWIST_ALLOWANCE`] for the measured twist's noise) and grippers within
/// 0.01. `Err` says which bound failed; `Ok` gives the gap.
pub fn check_aliased(a: &ReasonerSample, b: &ReasonerSample) -> Result<StateGap, String> {
    let views = "the two states carry different views";
    let gap = StateGap {
        pixels: a.obs.views.first().map_or(0, |v| v.width * v.height),
        intensity: changed_pixels(a, b, 1, 0.1).ok_or(views)?,
        depth: changed_pixels(a, b, 0, 0.01).ok_or(views)?,
        state: state_gap(a, b),
    };
    let [dp, dr, w, v, dg] = gap.state;
    let fail = if gap.pixels == 0 {
        Some("recorded without images".to_string())
    } else if gap.intensity * 100 > gap.pixels || gap.depth * 100 > gap.pixels {
        Some("more than 1 % of the pixels changed".into())
    } else if dp > 0.008 {
        Some("positions more than 8 mm apart".into())
    } else if dr > 1f64.to_radians() {
        Some("orientations more than 1° apart".into())
    } else if w > crate::tasks::DECISION_MAX_ANGULAR_SPEED + MEASURED_TWIST_ALLOWANCE[1] {
        Some("turning".into())
    } else if v > crate::tasks::DECISION_MAX_SPEED + MEASURED_TWIST_ALLOWANCE[0] {
        Some("moving".into())
    } else if dg > 0.01 {
        Some("grippers apart".into())
    } else {
        None
    };
    match fail {
        Some(why) => Err(format!("{why}: {gap}")),
        None => Ok(gap),
    }
}

/// The check has teeth: `later` (a state about 1 s after `s`, when the robot is on its way)
/// differs from `s` in more than twice the pixels that an aliased pair `gap` differs in (and
/// in more than 10). Gives the changed intensity and depth pixels.
pub fn check_moved(
    s: &ReasonerSample,
    later: &ReasonerSample,
    gap: &StateGap,
) -> Result<(usize, usize), String> {
    let views = "the two states carry different views";
    let li = changed_pixels(s, later, 1, 0.1).ok_or(views)?;
    let ld = changed_pixels(s, later, 0, 0.01).ok_or(views)?;
    if li + ld > 2 * (gap.intensity + gap.depth).max(5) {
        Ok((li, ld))
    } else {
        Err(format!("+1 s changes only {li}+{ld} px"))
    }
}
