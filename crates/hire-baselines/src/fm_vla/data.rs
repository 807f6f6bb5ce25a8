//! The state history of a decision and the training data (ISR samples with their states).

use super::*;

/// One decision's robot state as the state history stores it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateEntry {
    /// TCP pose, world ← tcp.
    pub pose: Pose,
    /// TCP twist (world frame).
    pub twist: Twist,
    /// Gripper opening (0..1).
    pub gripper: f64,
}

impl StateEntry {
    /// The state of an observation.
    pub fn of(obs: &Observation) -> Self {
        StateEntry {
            pose: obs.tcp_pose,
            twist: obs.tcp_twist,
            gripper: obs.gripper,
        }
    }
}

/// Features `[K, 13]` of the last `k` states (oldest first, the newest is `states.last()`):
/// position relative to the newest / 0.05 m, rotation relative to the newest (axis-angle)
/// / 0.5 rad, gripper, twist (m/s, rad/s). Padded at the front with the oldest state.
pub fn state_features(states: &[StateEntry], k: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(k * STATE_DIM);
    let Some(now) = states.last() else {
        return vec![0.0; k * STATE_DIM];
    };
    let inv = now.pose.rotation.inverse();
    let n = states.len();
    for i in 0..k {
        // Entry i of k is `k - 1 - i` decisions before now.
        let back = k - 1 - i;
        let s = &states[n.saturating_sub(1 + back)];
        let dp = (s.pose.translation.vector - now.pose.translation.vector) / STATE_POS_SCALE;
        let dr = (s.pose.rotation * inv).scaled_axis() / STATE_ROT_SCALE;
        let tw = s.twist.as_vector();
        let vals = [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z, s.gripper]
            .into_iter()
            .chain(tw.iter().copied());
        out.extend(vals.map(|x| if x.is_finite() { x as f32 } else { 0.0 }));
    }
    out
}

/// Reasoner samples with their episode's earlier decision states, aligned with an
/// [`IsrDataset`]'s indices.
pub struct FmVlaData {
    pub(super) data: IsrDataset,
}

impl FmVlaData {
    /// Index the demos (the same samples [`IsrDataset::new`] keeps).
    pub fn new(episodes: &[Episode]) -> Result<Self> {
        let data = need_samples(episodes, "fm-vla")?;
        Ok(FmVlaData { data })
    }

    /// The ISR dataset.
    pub fn isr(&self) -> &IsrDataset {
        &self.data
    }

    /// State-history features `[B, K, 13]` of samples `idx`.
    pub fn states(&self, idx: &[usize], k: usize, device: &Device) -> Result<Tensor> {
        let mut v = Vec::with_capacity(idx.len() * k * STATE_DIM);
        for &i in idx {
            let (ei, si) = self.data.position(i).ok_or_else(|| {
                Error::invalid(
                    "batch",
                    format!("sample {i} out of range ({})", self.data.len()),
                )
            })?;
            let ep = &self.data.episodes()[ei];
            let lo = si.saturating_sub(k - 1);
            let states: Vec<StateEntry> = ep.reasoner[lo..=si]
                .iter()
                .map(|s| StateEntry::of(&s.obs))
                .collect();
            v.extend(state_features(&states, k));
        }
        Ok(Tensor::from_vec(v, (idx.len(), k, STATE_DIM), device)?)
    }
}
