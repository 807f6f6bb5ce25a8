//! The slow latent policy as a [`Reasoner`].

use super::*;

/// The slow latent policy as a [`Reasoner`]: its chunk is the decoder's rollout with the
/// current wrench held (for the blender and decision scoring); its [`Cce`] carries the latent
/// chunk for [`RdpExecutor`].
pub struct RdpReasoner {
    pub(super) slow: LatentPolicy,
    pub(super) tok: Tokenizer,
    pub(super) tstats: TokenizerStats,
    pub(super) lstats: LatentStats,
    pub(super) seed: u64,
    pub(super) rng: ChaCha8Rng,
}

impl RdpReasoner {
    /// Wrap trained networks; `seed` seeds the flow noise (reset by [`Reasoner::reset`]).
    pub fn new(
        slow: LatentPolicy,
        tok: Tokenizer,
        tstats: TokenizerStats,
        lstats: LatentStats,
        seed: u64,
    ) -> Self {
        use rand::SeedableRng;
        RdpReasoner {
            slow,
            tok,
            tstats,
            lstats,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    fn decide(&mut self, obs: &Observation, log: &WrenchLog) -> Result<ReasonerOutput> {
        let dev = Device::Cpu;
        let cfg = self.slow.config();
        let (l, d) = (cfg.expert.horizon, cfg.latent_dim);
        let enc = ObsEncoding::from_observation(obs, &cfg.obs)?;
        let inputs = PrefixInputs::from_encodings(&[&enc], &dev)?;
        let eps: Vec<f32> = (0..l * d)
            .map(|_| self.rng.sample::<f32, _>(StandardNormal))
            .collect();
        let eps = Tensor::from_vec(eps, (1, l, d), &dev)?;
        let (zn, _) = self.slow.sample(&inputs, &eps).ctx("latent sampling")?;
        let zn: Vec<f32> = zn.flatten_all()?.to_vec1()?;
        let z: Vec<f32> = zn
            .iter()
            .enumerate()
            .map(|(j, v)| {
                let m = j % d;
                (self.lstats.mean[m] + self.lstats.std[m] * *v as f64) as f32
            })
            .collect();
        // Decode with the current wrench held over the chunk.
        let latent = Tensor::from_vec(z.clone(), (1, l, d), &dev)?;
        let w = log.latest().map(|s| s.wrench).unwrap_or(obs.wrench);
        let wn = Tensor::from_vec(norm_wrench(&w, &self.tstats).to_vec(), (1, 6), &dev)?;
        let tc = self.tok.config();
        let mut h = self.tok.start(&latent)?;
        // Action k (0-based) is commanded at k·dt after the decision (the time base of the
        // training targets, see `crate::common::nets::relative_at`): the decoder's step round(k·dt·rate).
        let at: Vec<usize> = (0..tc.chunk)
            .map(|k| (k as f64 * tc.chunk_dt_s * tc.rate_hz).round() as usize)
            .collect();
        let mut rel = Vec::with_capacity(tc.chunk);
        for j in 0..=tc.chunk_steps() {
            let (a, nh) = self.tok.step(&latent, &wn, j, &h)?;
            h = nh;
            if rel.len() < tc.chunk && at[rel.len()] <= j {
                let a = denorm_action(&a, &self.tstats)?;
                while rel.len() < tc.chunk && at[rel.len()] <= j {
                    rel.push(a);
                }
            }
        }
        while rel.len() < tc.chunk {
            let last = rel.last().copied().unwrap_or([0.0; ACTION_DIM]);
            rel.push(last);
        }
        let chunk = decision_chunk(obs, tc.chunk_dt_s, &rel);
        let p = obs.tcp_pose.translation.vector;
        let q = obs.tcp_pose.rotation.coords; // i, j, k, w
        let mut data: Vec<f32> = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, obs.gripper]
            .iter()
            .map(|x| *x as f32)
            .collect();
        data.extend(z);
        Ok(ReasonerOutput {
            chunk,
            cce: Cce { t: obs.t, data },
        })
    }
}

pub(super) fn denorm_action(a: &Tensor, st: &TokenizerStats) -> Result<[f64; ACTION_DIM]> {
    let v: Vec<f32> = a.flatten_all()?.to_vec1()?;
    Ok(std::array::from_fn(|k| {
        st.action_mean[k] + st.action_std[k] * v.get(k).copied().unwrap_or(f32::NAN) as f64
    }))
}

/// A relative action from `from` as an absolute pose (None if non-finite).
pub(super) fn absolute(from: &Pose, a: &[f64; ACTION_DIM]) -> Option<Pose> {
    if !a.iter().all(|x| x.is_finite()) {
        return None;
    }
    let p = from.translation.vector + Vector3::new(a[0], a[1], a[2]);
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(a[3], a[4], a[5])) * from.rotation;
    Some(Isometry3::from_parts(Translation3::from(p), r))
}

impl Reasoner for RdpReasoner {
    fn reason(&mut self, obs: &Observation, log: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        self.decide(obs, log).map_err(Into::into)
    }
    fn reset(&mut self) {
        use rand::SeedableRng;
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
    }
}

pub(super) struct Running {
    pub(super) t: Instant,
    pub(super) from: Pose,
    pub(super) gripper: f64,
    pub(super) latent: Tensor,
    pub(super) h: Tensor,
    pub(super) next: usize,
    pub(super) last: Option<[f64; ACTION_DIM]>,
}
