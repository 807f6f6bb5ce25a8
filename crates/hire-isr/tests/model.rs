//! Whole-model tests: forecast loss, gradient coverage, checkpoints, resume, the Reasoner.

use candle_core::{Device, Tensor};
use hire_core::{Reasoner, WrenchLog};
use hire_isr::checkpoint;
use hire_isr::data::IsrDataset;
use hire_isr::synthetic;
use hire_isr::train::{grad_norm, TrainConfig, Trainer};
use hire_isr::{forecast_loss, IsrConfig, IsrModel, IsrReasoner};

fn data(n: usize, seed: u64) -> IsrDataset {
    IsrDataset::new(synthetic::episodes(n, seed))
}

fn tiny_train(steps: usize) -> TrainConfig {
    TrainConfig {
        steps,
        batch_size: 4,
        warmup_steps: 2,
        progress: false,
        lr: 1e-3,
        ..TrainConfig::default()
    }
}

#[test]
fn forecast_loss_matches_hand_computation() {
    let d = Device::Cpu;
    // B = 1, H_F = 2: errors per step: h0 = (1, 2, 0, 0, 0, 0) → 5, h1 masked out (error 100)
    let pred = Tensor::new(
        &[[
            [1.0f32, 2.0, 0.0, 0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ]],
        &d,
    )
    .unwrap();
    let target = Tensor::zeros((1, 2, 6), candle_core::DType::F32, &d).unwrap();
    let mask = Tensor::new(&[[1.0f32, 0.0]], &d).unwrap();
    let l = forecast_loss(&pred, &target, &mask)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let expect = 5.0 / (6.0 * 1.0 + 1e-6);
    assert!((l - expect as f32).abs() < 1e-6, "{l} vs {expect}");
    // both steps valid: (5 + 100) / 12
    let mask = Tensor::new(&[[1.0f32, 1.0]], &d).unwrap();
    let l = forecast_loss(&pred, &target, &mask)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!((l - 105.0 / 12.0).abs() < 1e-5);
}

#[test]
fn one_backward_reaches_every_parameter() {
    // With and without the spatial-softmax keypoint tokens (hire_isr::keypoints).
    for keypoints in [0, 2] {
        let mut cfg = IsrConfig::tiny();
        cfg.obs.keypoints = keypoints;
        backward_reaches_every_parameter(&cfg, &[]);
    }
}

/// Every parameter but those named in `unused` gets a non-zero gradient from one backward.
fn backward_reaches_every_parameter(cfg: &IsrConfig, unused: &[&str]) {
    let ds = data(6, 0);
    let model = IsrModel::new(cfg, &ds.stats(cfg), &Device::Cpu).unwrap();
    assert!(model.has_forecast());
    let t = Trainer::new(model, tiny_train(1)).unwrap();
    let r = t.model().config().build_resampler().unwrap();
    let batch = ds
        .batch(
            &[0, 1, 2, 3, 4, 5],
            cfg,
            r.as_ref(),
            t.model().norm(),
            &Device::Cpu,
        )
        .unwrap();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let noise = t.noise(&mut rng, 6).unwrap();
    let losses = t.model().loss(&batch, &noise).unwrap();
    assert!(losses.forecast > 0.0 && losses.flow > 0.0);
    let grads = losses.total.backward().unwrap();
    let vars = hire_isr::nn::named_vars(t.model().varmap());
    assert!(vars.len() > 40, "{} parameters", vars.len());
    let mut missing = Vec::new();
    for (name, v) in &vars {
        let nz = grads
            .get(v.as_tensor())
            .map(|g| {
                g.abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    > 0.0
            })
            .unwrap_or(false);
        if !nz && !unused.contains(&name.as_str()) {
            missing.push(name.clone());
        }
    }
    assert!(missing.is_empty(), "no gradient for {missing:?}");
    assert!(grad_norm(&grads, &vars).unwrap() > 0.0);
}

#[test]
fn no_forecast_ablation_builds_no_head() {
    let mut cfg = IsrConfig::tiny();
    cfg.forecast.lambda = 0.0;
    let m = IsrModel::new(&cfg, &Default::default(), &Device::Cpu).unwrap();
    assert!(!m.has_forecast());
    assert!(hire_isr::nn::named_vars(m.varmap())
        .iter()
        .all(|(n, _)| !n.starts_with("forecast")));
}

#[test]
fn save_load_gives_identical_outputs_and_mismatch_is_explained() {
    let ds = data(3, 1);
    let cfg = IsrConfig::tiny();
    let model = IsrModel::new(&cfg, &ds.stats(&cfg), &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    checkpoint::save(dir.path(), &model, None, None).unwrap();
    assert!(!std::fs::read_dir(dir.path()).unwrap().any(|e| e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains(".tmp")));
    let (s, log) = ds.sample(0).unwrap();
    let mut a = IsrReasoner::new(model, 5).unwrap();
    let mut b = IsrReasoner::load(dir.path(), Some(&cfg), &Device::Cpu, 5).unwrap();
    let oa = a.reason(&s.obs, log).unwrap();
    let ob = b.reason(&s.obs, log).unwrap();
    assert_eq!(oa, ob, "identical chunk and CCE");
    assert_eq!(oa.chunk.actions.len(), 10);
    assert_eq!(oa.cce.data.len(), 32);

    // config mismatch: names the file and the key
    let mut other = cfg.clone();
    other.expert.layers = 2;
    let err = checkpoint::load(dir.path(), Some(&other), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("config.toml") && err.contains("expert.layers"),
        "{err}"
    );
    // tensor shape mismatch: edit the stored config so it builds another shape
    let text = std::fs::read_to_string(dir.path().join("config.toml")).unwrap();
    std::fs::write(
        dir.path().join("config.toml"),
        text.replace("width = 32", "width = 16"),
    )
    .unwrap();
    let err = checkpoint::load(dir.path(), None, &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("model.safetensors") && err.contains("shape"),
        "{err}"
    );
}

#[test]
fn resume_continues_exactly_like_an_uninterrupted_run() {
    let ds = data(6, 2);
    let cfg = IsrConfig::tiny();
    let norm = ds.stats(&cfg);
    let mut full = Trainer::new(
        IsrModel::new(&cfg, &norm, &Device::Cpu).unwrap(),
        tiny_train(4),
    )
    .unwrap();
    let logs_full = full.train(&ds, None).unwrap();
    assert_eq!(logs_full.len(), 4);

    let dir = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(
        IsrModel::new(&cfg, &norm, &Device::Cpu).unwrap(),
        tiny_train(2),
    )
    .unwrap();
    first.train(&ds, Some(dir.path())).unwrap();
    let mut resumed =
        Trainer::resume(dir.path(), Some(&cfg), Some(tiny_train(4)), &Device::Cpu).unwrap();
    assert_eq!(resumed.step(), 2);
    let logs_rest = resumed.train(&ds, None).unwrap();
    assert_eq!(logs_rest.len(), 2);
    for (a, b) in logs_full[2..].iter().zip(&logs_rest) {
        assert!((a.loss - b.loss).abs() < 1e-5, "{} vs {}", a.loss, b.loss);
    }
}

/// Train `model` for `steps` at batch 8; the logs and the mean of `loss` over the first and
/// the last `n` steps.
fn train_and_compare(
    model: IsrModel,
    ds: &IsrDataset,
    steps: usize,
    n: usize,
    loss: impl Fn(&hire_isr::train::StepLog) -> f32,
) -> (Vec<hire_isr::train::StepLog>, f32, f32) {
    let mut t = Trainer::new(
        model,
        TrainConfig {
            batch_size: 8,
            ..tiny_train(steps)
        },
    )
    .unwrap();
    let logs = t.train(ds, None).unwrap();
    let mean = |l: &[hire_isr::train::StepLog]| l.iter().map(&loss).sum::<f32>() / n as f32;
    let (first, last) = (mean(&logs[..n]), mean(&logs[steps - n..]));
    (logs, first, last)
}

#[test]
fn training_reduces_the_loss() {
    let ds = data(12, 3);
    let cfg = IsrConfig::tiny();
    let model = IsrModel::new(&cfg, &ds.stats(&cfg), &Device::Cpu).unwrap();
    let (logs, first, last) = train_and_compare(model, &ds, 60, 10, |l| l.flow);
    assert!(last < 0.7 * first, "flow loss {first} → {last}");
    assert!(logs.iter().all(|l| l.lr > 0.0 && l.grad_norm.is_finite()));
}

#[test]
fn reasoner_is_causal_and_outputs_are_finite() {
    let ds = data(3, 4);
    let cfg = IsrConfig::tiny();
    let model = IsrModel::new(&cfg, &ds.stats(&cfg), &Device::Cpu).unwrap();
    let mut r = IsrReasoner::new(model, 1).unwrap();
    let (s, log) = ds.sample(2).unwrap();
    let mut cut = WrenchLog::default();
    for w in log.iter().filter(|w| w.t <= s.obs.t) {
        cut.push(*w);
    }
    let a = r.reason(&s.obs, log).unwrap();
    r.reset();
    let b = r.reason(&s.obs, &cut).unwrap();
    assert_eq!(a, b, "samples after obs.t are never read");
    assert!(a.chunk.actions.iter().all(|x| x
        .tcp_target
        .translation
        .vector
        .iter()
        .all(|v| v.is_finite())));
    assert!(a
        .chunk
        .actions
        .iter()
        .all(|x| (0.0..=1.0).contains(&x.gripper)));
    // The chunk runs in its training target's time base: from the decision, dt apart.
    assert_eq!(a.chunk.t0, s.obs.t);
    assert_eq!(a.chunk.t0, s.target.t0);
    assert_eq!(a.chunk.dt, s.target.dt);
}

#[test]
fn default_size_model_shapes() {
    let cfg = IsrConfig::default();
    assert_eq!(cfg.num_bins().unwrap(), 500);
    let model = IsrModel::new(&cfg, &Default::default(), &Device::Cpu).unwrap();
    assert_eq!(model.encoder().num_tokens(), 8);
    assert_eq!(model.cce_dim(), 128);
    let n = hire_isr::nn::num_params(model.varmap());
    assert!(n > 500_000 && n < 5_000_000, "{n} parameters");
    let mut obs = synthetic::episode(0, 0).reasoner[0].obs.clone();
    obs.views = vec![
        hire_core::Image::zeros("global", 48, 48, 2),
        hire_core::Image::zeros("wrist", 48, 48, 2),
    ];
    let mut r = IsrReasoner::new(model, 0).unwrap();
    let out = r
        .reason(&obs, &synthetic::episode(1, 0).wrench_log())
        .unwrap();
    assert_eq!(out.chunk.actions.len(), 10);
    assert!((out.chunk.dt - 0.1).abs() < 1e-12);
    assert_eq!(out.cce.data.len(), 128);
    // a wrong image size is an error, not a panic
    obs.views[0] = hire_core::Image::zeros("global", 32, 32, 2);
    let err = r
        .reason(&obs, &WrenchLog::default())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("48"), "{err}");
}

#[test]
fn lr_schedule_warms_up_then_decays_to_the_floor() {
    let c = TrainConfig {
        steps: 110,
        warmup_steps: 10,
        lr: 1e-3,
        min_lr_ratio: 0.1,
        ..TrainConfig::default()
    };
    assert!((c.lr_at(0) - 1e-4).abs() < 1e-12);
    assert!((c.lr_at(9) - 1e-3).abs() < 1e-12);
    assert!((c.lr_at(10) - 1e-3).abs() < 1e-12);
    assert!((c.lr_at(60) - 0.55e-3).abs() < 1e-9, "{}", c.lr_at(60));
    assert!((c.lr_at(110) - 1e-4).abs() < 1e-12);
    assert!((1..110).all(|s| c.lr_at(s) > 0.0));
}

#[test]
fn gradient_clipping_bounds_the_update() {
    let ds = data(3, 5);
    let cfg = IsrConfig::tiny();
    let norm = ds.stats(&cfg);
    let mut t = Trainer::new(
        IsrModel::new(&cfg, &norm, &Device::Cpu).unwrap(),
        TrainConfig {
            grad_clip: 1e-3,
            ..tiny_train(1)
        },
    )
    .unwrap();
    let l = t.train_step(&ds).unwrap();
    assert!(l.grad_norm > 1e-3);
    assert!(
        (l.clip_scale - 1e-3 / l.grad_norm).abs() < 1e-12,
        "clipped to norm 1e-3"
    );
    let mut t = Trainer::new(
        IsrModel::new(&cfg, &norm, &Device::Cpu).unwrap(),
        TrainConfig {
            grad_clip: 1e9,
            ..tiny_train(1)
        },
    )
    .unwrap();
    assert_eq!(t.train_step(&ds).unwrap().clip_scale, 1.0);
}

#[test]
fn corrupted_checkpoint_files_give_errors_naming_the_file_never_a_panic() {
    let ds = data(3, 1);
    let cfg = IsrConfig::tiny();
    let model = IsrModel::new(&cfg, &ds.stats(&cfg), &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    checkpoint::save(dir.path(), &model, None, None).unwrap();
    let read = || checkpoint::load(dir.path(), Some(&cfg), &Device::Cpu).map_err(|e| e.to_string());
    for file in ["config.toml", "model.safetensors"] {
        let t = hire_core::testing::check_reader(&dir.path().join(file), 0..60, read);
        assert!(t.errors >= 30, "{file}: {t:?}");
    }
    assert!(read().is_ok(), "the originals are restored");
}

#[test]
fn noise_scale_is_an_inference_setting_and_zero_makes_decisions_seed_free() {
    let ds = data(3, 6);
    let cfg = IsrConfig::tiny();
    let model = IsrModel::new(&cfg, &ds.stats(&cfg), &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    checkpoint::save(dir.path(), &model, None, None).unwrap();
    let (s, log) = ds.sample(1).unwrap();
    let decide = |cfg: &IsrConfig, seed: u64| {
        let mut r = IsrReasoner::load(dir.path(), Some(cfg), &Device::Cpu, seed).unwrap();
        r.reason(&s.obs, log).unwrap()
    };
    // Trained (saved) at scale 1, it loads under scale 0, and the loaded model uses 0: two
    // noise seeds then give the same chunk, which they do not at scale 1.
    let mut zero = cfg.clone();
    zero.expert.noise_scale = 0.0;
    assert_eq!(decide(&zero, 1), decide(&zero, 2));
    assert_ne!(decide(&cfg, 1).chunk, decide(&cfg, 2).chunk);
    // A scale between: the same draws, scaled, so the chunk differs from both ends.
    let mut half = cfg.clone();
    half.expert.noise_scale = 0.5;
    let h = decide(&half, 1).chunk;
    assert_ne!(h, decide(&zero, 1).chunk);
    assert_ne!(h, decide(&cfg, 1).chunk);
    // A negative scale is refused with the key's name.
    let mut bad = cfg.clone();
    bad.expert.noise_scale = -1.0;
    let err = build_error(&bad, &ds);
    assert!(err.contains("noise_scale"), "{err}");
}

/// The error of building a model of `cfg` (which must be refused).
fn build_error(cfg: &IsrConfig, ds: &IsrDataset) -> String {
    IsrModel::new(cfg, &ds.stats(cfg), &Device::Cpu)
        .expect_err("the config is refused")
        .to_string()
}

#[test]
fn residual_flow_decides_the_chunk_head_plus_the_scaled_flow_sample() {
    let ds = data(4, 8);
    let mut cfg = IsrConfig::tiny();
    cfg.expert.residual_scale = 0.25;
    // The chunk head is built and trained (its gradient comes from its own MSE alone).
    backward_reaches_every_parameter(&cfg, &[]);
    let model = IsrModel::new(&cfg, &ds.stats(&cfg), &Device::Cpu).unwrap();
    assert!(hire_isr::nn::named_vars(model.varmap())
        .iter()
        .any(|(n, _)| n.starts_with("mean.")));
    let r = model.config().build_resampler().unwrap();
    let (s, log) = ds.sample(2).unwrap();
    let (hist, inputs) =
        hire_isr::reasoner::decision_inputs(r.as_ref(), &cfg, &s.obs, log, &Device::Cpu).unwrap();
    let eps = Tensor::randn(0f32, 1.0, (1, cfg.expert.horizon, 7), &Device::Cpu).unwrap();
    let (a, _) = model.act(&hist, &inputs, &eps).unwrap();
    let (_, prefix) = model.encode(&hist, &inputs, false).unwrap();
    let head = model.chunk_head(&prefix).unwrap().unwrap();
    let flow = model
        .expert()
        .sample(&eps, &model.expert().prefix_kv(&prefix).unwrap())
        .unwrap();
    let expect = (head + (flow * 0.25).unwrap()).unwrap();
    let err = (a - expect)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(err < 1e-5, "decision off the head + 0.25 × sample by {err}");
    // Without residual flow there is no head.
    let plain = IsrModel::new(&IsrConfig::tiny(), &ds.stats(&cfg), &Device::Cpu).unwrap();
    assert!(plain.chunk_head(&prefix).unwrap().is_none());
    // Training lowers the head's loss; a negative scale is refused with the key's name.
    let (_, first, last) = train_and_compare(model, &ds, 80, 5, |l| l.mean);
    assert!(
        first > 0.0 && last < 0.7 * first,
        "chunk head loss {first} → {last}"
    );
    let mut bad = cfg.clone();
    bad.expert.residual_scale = f64::NAN;
    let err = build_error(&bad, &ds);
    assert!(err.contains("residual_scale"), "{err}");
}

#[test]
fn without_the_twist_in_the_state_decisions_do_not_depend_on_the_measured_velocity() {
    let ds = data(3, 9);
    let (s, log) = ds.sample(1).unwrap();
    let mut moving = s.obs.clone();
    moving.tcp_twist = hire_core::Twist::new(
        hire_core::Frame::World,
        nalgebra::Vector3::new(0.1, -0.05, 0.02),
        nalgebra::Vector3::new(0.3, 0.0, -0.2),
    );
    for twist in [true, false] {
        let mut cfg = IsrConfig::tiny();
        cfg.obs.state_twist = twist;
        assert_eq!(cfg.obs.state_dim(), if twist { 13 } else { 7 });
        let model = IsrModel::new(&cfg, &ds.stats(&cfg), &Device::Cpu).unwrap();
        let mut r = IsrReasoner::new(model, 3).unwrap();
        let a = r.reason(&s.obs, log).unwrap().chunk;
        r.reset();
        let b = r.reason(&moving, log).unwrap().chunk;
        assert_eq!(a == b, !twist, "state_twist = {twist}");
    }
}
