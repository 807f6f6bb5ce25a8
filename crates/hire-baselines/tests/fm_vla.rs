//! FM-VLA: VAE reconstruction, state history, gradient coverage, checkpoints and resume.

use candle_core::Device;
use hire_baselines::common::{flow_noise, StepTrainer};
use hire_baselines::fm_vla::{
    state_features, train_fm_vla, vae_step_loss, FmVlaConfig, FmVlaData, FmVlaModel, FmVlaReasoner,
    StateEntry, STATE_DIM, STATE_POS_SCALE,
};
use hire_baselines::Budget;
use hire_core::testing::max_abs_diff;
use hire_core::{Frame, Reasoner, Twist};
use hire_isr::{synthetic, TrainConfig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn budget() -> Budget {
    Budget {
        steps: 0,
        batch_size: 4,
        learning_rate: 1e-3,
        weight_decay: 1e-4,
        warmup_steps: 1,
        grad_clip: 1.0,
        executor_share: 0.0,
    }
}

fn model(eps: &[hire_core::dataset::Episode]) -> (FmVlaModel, FmVlaData) {
    let cfg = FmVlaConfig::tiny();
    let data = FmVlaData::new(eps).unwrap();
    let m = FmVlaModel::new(&cfg, &data.isr().stats(&cfg.isr), &Device::Cpu).unwrap();
    (m, data)
}

fn nonzero_grad(grads: &candle_core::backprop::GradStore, v: &candle_core::Var) -> bool {
    hire_core::train::grad_l1(grads, v).unwrap() > 0.0
}

#[test]
fn vae_reconstruction_loss_decreases_on_a_fixed_set() {
    let eps = synthetic::episodes(3, 0);
    let (m, data) = model(&eps);
    let r = m.config().isr.build_resampler().unwrap();
    let tcfg = TrainConfig {
        steps: 60,
        batch_size: 6,
        lr: 3e-3,
        warmup_steps: 1,
        progress: false,
        ..TrainConfig::default()
    };
    let mut st = StepTrainer::new(m.vae_vars(), tcfg, "vae").unwrap();
    let idx: Vec<usize> = (0..data.isr().len()).collect();
    let mut recon = Vec::new();
    while !st.done() {
        let mut rng = ChaCha8Rng::seed_from_u64(st.step() as u64);
        let l = vae_step_loss(&m, &data, &idx, r.as_ref(), &mut rng).unwrap();
        recon.push(l.recon);
        st.apply(&l.total).unwrap();
    }
    let first: f32 = recon[..5].iter().sum::<f32>() / 5.0;
    let last: f32 = recon[recon.len() - 5..].iter().sum::<f32>() / 5.0;
    assert!(last < 0.5 * first, "recon {first} → {last}");
}

#[test]
fn gradients_reach_the_vae_in_pretraining_and_the_policy_after() {
    let eps = synthetic::episodes(6, 1);
    // With residual flow (the shipped configs' backbone key): the chunk head trains too.
    let mut cfg = FmVlaConfig::tiny();
    cfg.isr.expert.residual_scale = 0.5;
    let data = FmVlaData::new(&eps).unwrap();
    let m = FmVlaModel::new(&cfg, &data.isr().stats(&cfg.isr), &Device::Cpu).unwrap();
    let cfg = m.config().clone();
    let r = cfg.isr.build_resampler().unwrap();
    let idx: Vec<usize> = (0..data.isr().len()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    // Pretraining: every VAE parameter.
    let l = vae_step_loss(&m, &data, &idx, r.as_ref(), &mut rng).unwrap();
    let g = l.total.backward().unwrap();
    let vae = m.vae_vars();
    assert!(vae.len() == 8, "{}", vae.len());
    for (n, v) in &vae {
        assert!(nonzero_grad(&g, v), "vae parameter {n} has no gradient");
    }
    // Policy: every other parameter, and none of the frozen VAE's.
    let b = data
        .isr()
        .batch(&idx, &cfg.isr, r.as_ref(), m.norm(), &Device::Cpu)
        .unwrap();
    let states = data.states(&idx, cfg.state_history, &Device::Cpu).unwrap();
    assert_eq!(states.dims(), &[idx.len(), cfg.state_history, STATE_DIM]);
    let noise = flow_noise(&mut rng, idx.len(), &cfg.isr.expert, &Device::Cpu).unwrap();
    let l = m.loss(&b, &states, &noise).unwrap();
    let g = l.total.backward().unwrap();
    let pol = m.policy_vars();
    let missing: Vec<&String> = pol
        .iter()
        .filter(|(_, v)| !nonzero_grad(&g, v))
        .map(|(n, _)| n)
        .collect();
    assert!(missing.is_empty(), "{missing:?}");
    assert!(pol.iter().any(|(n, _)| n.starts_with("mem_proj")));
    assert!(
        pol.iter().any(|(n, _)| n.starts_with("mean.")),
        "no chunk head"
    );
    assert!(l.mean > 0.0, "{}", l.mean);
    assert!(vae.iter().all(|(_, v)| g.get(v.as_tensor()).is_none()));
    assert_eq!(
        pol.len() + vae.len() + 1,
        hire_isr::nn::named_vars(m.varmap()).len()
    );
}

#[test]
fn state_history_is_relative_and_padded_with_the_oldest_state() {
    let pose =
        |x: f64| Isometry3::from_parts(Translation3::new(x, 0.0, 0.3), UnitQuaternion::identity());
    let s = |x: f64| StateEntry {
        pose: pose(x),
        twist: Twist::zero(Frame::World),
        gripper: 0.5,
    };
    let f = state_features(&[s(0.0), s(0.01)], 3);
    assert_eq!(f.len(), 3 * STATE_DIM);
    // Entry 0 is padding (= the oldest), entry 1 the oldest, entry 2 now (zero offset).
    let dx = |i: usize| f[i * STATE_DIM];
    assert!((dx(0) as f64 + 0.01 / STATE_POS_SCALE).abs() < 1e-6);
    assert_eq!(dx(0), dx(1));
    assert_eq!(dx(2), 0.0);
    assert_eq!(f[2 * STATE_DIM + 6], 0.5);
}

#[test]
fn save_load_identical_outputs_resume_and_mismatch() {
    let eps = synthetic::episodes(3, 2);
    let cfg = FmVlaConfig::tiny();
    let a = tempfile::tempdir().unwrap();
    let straight = train_fm_vla(&cfg, &eps, &budget(), 5, 0, false, a.path()).unwrap();
    let b = tempfile::tempdir().unwrap();
    train_fm_vla(&cfg, &eps, &budget(), 3, 0, false, b.path()).unwrap();
    let resumed = train_fm_vla(&cfg, &eps, &budget(), 5, 0, false, b.path()).unwrap();
    // 5 steps = 1 VAE + 4 policy steps, the same whether interrupted after 3 or not.
    let va = hire_isr::nn::named_vars(straight.varmap());
    let vb = hire_isr::nn::named_vars(resumed.varmap());
    for ((n, x), (_, y)) in va.iter().zip(&vb) {
        let d: f32 = max_abs_diff(x.as_tensor(), y.as_tensor());
        assert!(d < 1e-6, "{n}: {d}");
    }
    let (back, meta) = FmVlaModel::load(a.path(), Some(&cfg), &Device::Cpu).unwrap();
    assert_eq!(meta.progress.get("vae"), Some(&1));
    assert_eq!(meta.progress.get("policy"), Some(&4));
    let mut r1 = FmVlaReasoner::new(straight, 7).unwrap();
    let mut r2 = FmVlaReasoner::new(back, 7).unwrap();
    let log = eps[0].wrench_log();
    for s in &eps[0].reasoner {
        let o1 = r1.reason(&s.obs, &log).unwrap();
        let o2 = r2.reason(&s.obs, &log).unwrap();
        assert_eq!(o1, o2);
        assert_eq!(o1.chunk.actions.len(), cfg.isr.expert.horizon);
    }
    let mut other = cfg.clone();
    other.state_history = 4;
    let err = FmVlaModel::load(a.path(), Some(&other), &Device::Cpu)
        .err()
        .unwrap();
    assert!(err.to_string().contains("state_history"), "{err}");
}
