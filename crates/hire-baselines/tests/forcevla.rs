//! ForceVLA: MoE routing, shapes, gradient coverage, checkpoints and resume.

use candle_core::{DType, Device, Tensor, D};
use candle_nn::{VarBuilder, VarMap};
use hire_baselines::common::flow_noise;
use hire_baselines::forcevla::{
    load_balance_loss, train_forcevla, ForceVlaConfig, ForceVlaModel, ForceVlaReasoner, MoeFfn,
};
use hire_core::testing::max_abs_diff;
use hire_core::Reasoner;
use hire_isr::{synthetic, IsrDataset, TrainConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tiny_train(steps: usize) -> TrainConfig {
    TrainConfig {
        steps,
        batch_size: 4,
        warmup_steps: 1,
        checkpoint_every: 1,
        progress: false,
        lr: 1e-3,
        ..TrainConfig::default()
    }
}

fn batch(
    model: &ForceVlaModel,
    data: &IsrDataset,
    n: usize,
) -> (hire_isr::model::Batch, hire_isr::model::FlowNoise) {
    let cfg = &model.config().isr;
    let r = cfg.build_resampler().unwrap();
    let idx: Vec<usize> = (0..n).map(|i| i % data.len()).collect();
    let b = data
        .batch(&idx, cfg, r.as_ref(), model.norm(), &Device::Cpu)
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = flow_noise(&mut rng, n, &cfg.expert, &Device::Cpu).unwrap();
    (b, noise)
}

/// The values of a (reduced) routing tensor, flattened.
fn values(t: candle_core::Result<Tensor>) -> Vec<f32> {
    t.unwrap().flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn moe_routing_probabilities_and_weights() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let z = hire_isr::synthetic::randn(11, 0.0, 1.0, (2, 5, 16), &Device::Cpu).unwrap();
    for (k, sums_to_one) in [(1usize, false), (2, true), (4, true)] {
        let moe = MoeFfn::new(16, 32, 4, k, vb.pp(format!("k{k}"))).unwrap();
        hire_isr::nn::seeded_init(&vm, 5).unwrap();
        let (out, r) = moe.forward(&z).unwrap();
        assert_eq!(out.dims(), &[2, 5, 16]);
        assert_eq!(r.probs.dims(), &[2, 5, 4]);
        let psum = values(r.probs.sum(D::Minus1));
        assert!(psum.iter().all(|s| (s - 1.0).abs() < 1e-5), "{psum:?}");
        let nsel = values(r.selected.sum(D::Minus1));
        assert!(nsel.iter().all(|n| *n == k as f32), "{nsel:?}");
        let wsum = values(r.weights.sum(D::Minus1));
        if sums_to_one {
            assert!(
                wsum.iter().all(|s| (s - 1.0).abs() < 1e-5),
                "k = {k}: {wsum:?}"
            );
        } else {
            // Top-1 (Switch): the weight is the router probability of the chosen expert.
            let pmax = values(r.probs.max(D::Minus1));
            for (w, p) in wsum.iter().zip(&pmax) {
                assert!((w - p).abs() < 1e-6 && *w < 1.0);
            }
        }
        // Weights vanish off the selected experts.
        let off: f32 = ((&r.weights * (1.0 - &r.selected).unwrap()).unwrap())
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar()
            .unwrap();
        assert_eq!(off, 0.0);
        let mask = Tensor::ones((2, 5), DType::F32, &Device::Cpu).unwrap();
        let lb: f32 = load_balance_loss(&r, &mask).unwrap().to_scalar().unwrap();
        // Recompute E · Σ_i f_i P_i from the routing tensors: P_i the mean router
        // probability, f_i the fraction of the N·k selections that went to expert i.
        let probs: Vec<Vec<f32>> = r.probs.flatten_to(1).unwrap().to_vec2().unwrap();
        let sel: Vec<Vec<f32>> = r.selected.flatten_to(1).unwrap().to_vec2().unwrap();
        let n = probs.len() as f32;
        let mut expect = 0.0f32;
        for i in 0..4 {
            let p_i: f32 = probs.iter().map(|p| p[i]).sum::<f32>() / n;
            let f_i: f32 = sel.iter().map(|s| s[i]).sum::<f32>() / (n * k as f32);
            expect += f_i * p_i;
        }
        expect *= 4.0;
        assert!((lb - expect).abs() < 1e-4, "k = {k}: {lb} vs {expect}");
        // Σ f = Σ P = 1, so 0 ≤ Σ f_i P_i ≤ max P_i ≤ 1: the loss lies in [0, E]. (It is not
        // bounded below by 1 for k < E: top-k routing over few tokens can go under it.)
        assert!((0.0..=4.0 + 1e-4).contains(&lb), "k = {k}: {lb}");
        if k == 4 {
            // Every token selects every expert: f_i = 1/E, so the loss is Σ P_i = 1.
            assert!((lb - 1.0).abs() < 1e-4, "k = 4: {lb}");
        }
    }
}

#[test]
fn load_balance_loss_is_one_when_balanced_and_e_when_collapsed() {
    use hire_baselines::forcevla::Routing;
    let d = Device::Cpu;
    // 4 tokens, 4 experts, uniform probabilities, one token per expert: balanced.
    let probs = Tensor::full(0.25f32, (1, 4, 4), &d).unwrap();
    let eye = Tensor::eye(4, DType::F32, &d)
        .unwrap()
        .unsqueeze(0)
        .unwrap();
    let mask = Tensor::ones((1, 4), DType::F32, &d).unwrap();
    let r = Routing {
        probs: probs.clone(),
        selected: eye.clone(),
        weights: eye,
        top_k: 1,
    };
    let l: f32 = load_balance_loss(&r, &mask).unwrap().to_scalar().unwrap();
    assert!((l - 1.0).abs() < 1e-4, "{l}");
    // Every token to expert 0 with probability 1: collapsed, loss = E.
    let one = Tensor::new(&[[[1f32, 0.0, 0.0, 0.0]; 4]], &d).unwrap();
    let r = Routing {
        probs: one.clone(),
        selected: one.clone(),
        weights: one,
        top_k: 1,
    };
    let l: f32 = load_balance_loss(&r, &mask).unwrap().to_scalar().unwrap();
    assert!((l - 4.0).abs() < 1e-3, "{l}");
}

#[test]
fn every_parameter_gets_a_gradient() {
    let data = IsrDataset::new(synthetic::episodes(6, 0));
    // With residual flow (the shipped configs' backbone key): the chunk head trains too.
    let mut cfg = ForceVlaConfig::tiny();
    cfg.isr.expert.residual_scale = 0.5;
    let model = ForceVlaModel::new(&cfg, &data.stats(&cfg.isr), &Device::Cpu).unwrap();
    let (mut b, noise) = batch(&model, &data, 12);
    // Distinct images per sample, so the top-1 router sends tokens to every expert.
    b.inputs.patches = (&b.inputs.patches
        + hire_isr::synthetic::randn(101, 0f32, 1.0, b.inputs.patches.dims(), &Device::Cpu)
            .unwrap())
    .unwrap();
    let l = model.loss(&b, &noise).unwrap();
    assert!(l.flow.is_finite() && (0.0..=cfg.experts as f32 + 1e-4).contains(&l.balance));
    let grads = l.total.backward().unwrap();
    let vars = model.trainable_vars();
    assert_eq!(
        vars.len() + 1,
        hire_isr::nn::named_vars(model.varmap()).len()
    );
    assert!(vars.iter().any(|(n, _)| n.contains("fusion.moe.expert3")));
    assert!(
        vars.iter().any(|(n, _)| n.starts_with("mean.")),
        "no chunk head"
    );
    assert!(l.mean > 0.0, "{}", l.mean);
    let missing = hire_core::train::without_grad(&grads, &vars).unwrap();
    assert!(
        missing.is_empty(),
        "{} of {} without gradient: {missing:?}",
        missing.len(),
        vars.len()
    );
}

#[test]
fn act_shapes_save_load_identical_and_config_mismatch() {
    let data = IsrDataset::new(synthetic::episodes(3, 1));
    let cfg = ForceVlaConfig::tiny();
    let model = ForceVlaModel::new(&cfg, &data.stats(&cfg.isr), &Device::Cpu).unwrap();
    let (b, _) = batch(&model, &data, 2);
    let eps =
        hire_isr::synthetic::randn(102, 0f32, 1.0, (2, cfg.isr.expert.horizon, 7), &Device::Cpu)
            .unwrap();
    let (a, cce) = model.act(&b.history, &b.inputs, &eps).unwrap();
    assert_eq!(a.dims(), &[2, cfg.isr.expert.horizon, 7]);
    assert_eq!(cce.dims(), &[2, 32]);
    let dir = tempfile::tempdir().unwrap();
    model.save(dir.path(), None).unwrap();
    let (back, _) = ForceVlaModel::load(dir.path(), Some(&cfg), &Device::Cpu).unwrap();
    let (a2, _) = back.act(&b.history, &b.inputs, &eps).unwrap();
    let diff: f32 = max_abs_diff(&a, &a2);
    assert_eq!(diff, 0.0);
    let mut other = cfg.clone();
    other.experts = 3;
    let err = ForceVlaModel::load(dir.path(), Some(&other), &Device::Cpu)
        .err()
        .unwrap();
    assert!(err.to_string().contains("experts"), "{err}");
}

#[test]
fn training_resumes_exactly_and_the_reasoner_decides() {
    let eps = synthetic::episodes(3, 2);
    let cfg = ForceVlaConfig::tiny();
    let a = tempfile::tempdir().unwrap();
    let straight = train_forcevla(&cfg, &eps, tiny_train(4), a.path()).unwrap();
    let b = tempfile::tempdir().unwrap();
    train_forcevla(&cfg, &eps, tiny_train(2), b.path()).unwrap();
    let resumed = train_forcevla(&cfg, &eps, tiny_train(4), b.path()).unwrap();
    let va = hire_isr::nn::named_vars(straight.varmap());
    let vb = hire_isr::nn::named_vars(resumed.varmap());
    for ((n, x), (_, y)) in va.iter().zip(&vb) {
        let d: f32 = max_abs_diff(x.as_tensor(), y.as_tensor());
        assert!(d < 1e-6, "{n}: {d}");
    }
    let mut r = ForceVlaReasoner::new(resumed, 0).unwrap();
    let s = &eps[0].reasoner[0];
    let out = r.reason(&s.obs, &eps[0].wrench_log()).unwrap();
    assert_eq!(out.chunk.actions.len(), cfg.isr.expert.horizon);
    assert!(out.chunk.actions.iter().all(|x| x
        .tcp_target
        .translation
        .vector
        .iter()
        .all(|v| v.is_finite())));
    assert_eq!(out.cce.data.len(), 32);
}
