//! Decoding the network's outputs into hybrid commands, and the local policy as an
//! [`Executor`].

use super::*;

pub(super) fn finite(x: f64) -> f32 {
    if x.is_finite() {
        x as f32
    } else {
        0.0
    }
}

/// Decode one prediction into the hybrid command at the measured TCP pose `tcp`: the first
/// pose of the chunk, `W_ref` and `S` in the predicted interaction frame (origin at the TCP).
/// `None` if anything is non-finite or the frame is degenerate.
pub fn decode(
    st: &LocalStats,
    tcp: &Pose,
    pose: &[f32],
    w: &[f32],
    frame: &[f32],
    s_logits: &[f32],
    gripper: f32,
) -> Option<HybridCommand> {
    if pose.len() < 6 || w.len() < 6 || frame.len() < 6 || s_logits.len() < 6 {
        return None;
    }
    let d: Vec<f64> = pose[..6].iter().map(|x| *x as f64).collect();
    let dp = Vector3::new(d[0], d[1], d[2]) * st.pos_scale;
    let dr = Vector3::new(d[3], d[4], d[5]) * st.rot_scale;
    let target =
        tcp * Isometry3::from_parts(Translation3::from(dp), UnitQuaternion::from_scaled_axis(dr));
    let f6: [f64; 6] = std::array::from_fn(|k| frame[k] as f64);
    let rel = rot_from_6d(&f6)?;
    let frame = Isometry3::from_parts(tcp.translation, tcp.rotation * rel);
    let mut axes = [false; 6];
    let mut wt = Vector6::zeros();
    for k in 0..6 {
        axes[k] = s_logits[k] > 0.0;
        let sc = if k < 3 {
            st.force_scale
        } else {
            st.moment_scale
        };
        wt[k] = if axes[k] { w[k] as f64 * sc } else { 0.0 };
    }
    let g = 1.0 / (1.0 + (-(gripper as f64)).exp());
    let cmd = HybridCommand {
        pose_target: target,
        wrench_target: wt,
        force_axes: axes,
        frame,
        gripper: g,
    };
    let ok = cmd
        .pose_target
        .translation
        .vector
        .iter()
        .all(|x| x.is_finite())
        && cmd
            .pose_target
            .rotation
            .coords
            .iter()
            .all(|x| x.is_finite())
        && cmd.wrench_target.iter().all(|x| x.is_finite())
        && cmd.gripper.is_finite();
    ok.then_some(cmd)
}

/// The local policy as a 50 Hz [`Executor`] (in contact, context latched at onset), emitting
/// [`ExecutorCommand::Hybrid`] in the predicted interaction frame.
pub struct LocalExecutor {
    pub(super) net: LocalNet,
    pub(super) stats: LocalStats,
    pub(super) entry: Option<Pose>,
    pub(super) cce: Vec<f32>,
}

impl LocalExecutor {
    /// Wrap a trained network.
    pub fn new(net: LocalNet, stats: LocalStats) -> Self {
        LocalExecutor {
            net,
            stats,
            entry: None,
            cce: Vec::new(),
        }
    }

    fn predict(&self, input: &ExecutorInput<'_>) -> Result<Option<HybridCommand>> {
        let cfg = self.net.config();
        let dev = Device::Cpu;
        let entry = self.entry.unwrap_or(input.entry.tcp_pose);
        let h = history(cfg, &self.stats, input.log, input.t);
        let p = proprio(&self.stats, &entry, input.state);
        let c: Vec<f32> = if self.cce.len() == cfg.cce_dim {
            self.cce
                .iter()
                .map(|x| if x.is_finite() { *x } else { 0.0 })
                .collect()
        } else {
            vec![0.0; cfg.cce_dim]
        };
        let o = self.net.forward(
            &Tensor::from_vec(h, (1, cfg.history_steps(), HIST_FEATURES), &dev)?,
            &Tensor::from_vec(p.to_vec(), (1, PROPRIO), &dev)?,
            &Tensor::from_vec(c, (1, cfg.cce_dim), &dev)?,
        )?;
        let v = |t: &Tensor| -> Result<Vec<f32>> { Ok(t.flatten_all()?.to_vec1::<f32>()?) };
        let g = v(&o.gripper)?.first().copied().unwrap_or(f32::NAN);
        Ok(decode(
            &self.stats,
            &input.state.tcp_pose,
            &v(&o.pose)?,
            &v(&o.w_ref)?,
            &v(&o.frame)?,
            &v(&o.s_logits)?,
            g,
        ))
    }
}

impl Executor for LocalExecutor {
    fn rate_hz(&self) -> f64 {
        self.net.config().rate_hz
    }
    fn begin(&mut self, entry: &ContactEntry, cce: &Cce) -> hire_core::Result<()> {
        self.entry = Some(entry.tcp_pose);
        self.cce = cce.data.clone();
        Ok(())
    }
    fn step(&mut self, input: &ExecutorInput<'_>) -> hire_core::Result<ExecutorOutput> {
        let cmd = self
            .predict(input)?
            .unwrap_or_else(|| HybridCommand::motion(input.state.tcp_pose, input.state.gripper));
        Ok(ExecutorOutput {
            command: ExecutorCommand::Hybrid(cmd),
            request_release: false,
        })
    }
}
