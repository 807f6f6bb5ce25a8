//! The learned IME: targets, loss, checkpoints, gradient coverage, run-time/training
//! consistency and a short training run.

use hire_ime::network as net;

use candle_core::{DType, Device, Tensor};
use hire_core::dataset::{ContactInterval, Episode, EpisodeMeta, ExecutorSample};
use hire_core::{
    Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput, HybridCommand, Image, Instant,
    InteractionManifold, ManifoldConstraints, Pose, RobotState, WrenchLog,
};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use net::config::{ImeAblation, ImeNetConfig, ImeTrainConfig, LossWeights};
use net::dataset::ImeDataset;
use net::loss::{bce_with_logits, ime_loss, smooth_l1, ImeTargetTensors};
use net::targets::extract_target;
use std::collections::BTreeMap;

/// A plane through `origin` with normal `n = z`: ρ = height along z, δ⊥ = (x, y).
struct Plane {
    origin: Vector3<f64>,
}
impl InteractionManifold for Plane {
    fn name(&self) -> &str {
        "test-plane"
    }
    fn transverse_dim(&self) -> usize {
        2
    }
    fn chart(&self, p: &Pose) -> (f64, DVector<f64>) {
        let d = p.translation.vector - self.origin;
        (d.z, DVector::from_vec(vec![d.x, d.y]))
    }
    fn embed(&self, rho: f64, dp: &DVector<f64>) -> Pose {
        Isometry3::translation(
            self.origin.x + dp[0],
            self.origin.y + dp[1],
            self.origin.z + rho,
        )
    }
    fn task_frame(&self, _rho: f64) -> Isometry3<f64> {
        // Task frame rotated 90° about z: task x = world y.
        Isometry3::from_parts(
            Translation3::from(self.origin),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        )
    }
    fn constraints(&self) -> ManifoldConstraints {
        ManifoldConstraints {
            rho_min: -0.05,
            rho_max: 0.05,
            monotone: false,
            max_rho_rate: 0.05,
            max_delta_perp: 0.005,
            friction: None,
        }
    }
}

fn tiny_cfg() -> ImeNetConfig {
    ImeNetConfig::tiny()
}

fn factory() -> hire_core::ManifoldFactory {
    Box::new(|e: &ContactEntry| {
        Ok(Box::new(Plane {
            origin: e.tcp_pose.translation.vector,
        }) as Box<dyn InteractionManifold>)
    })
}

/// The plane manifold of a demonstrated interval, at its contact entry.
fn interval_plane(iv: &ContactInterval) -> hire_core::Result<Box<dyn InteractionManifold>> {
    Ok(Box::new(Plane {
        origin: iv.entry.tcp_pose.translation.vector,
    }))
}

/// The L1 norm of `var`'s gradient in `grads` (0 when it has none).
fn grad_l1(grads: &candle_core::backprop::GradStore, var: &candle_core::Var) -> f32 {
    hire_core::train::grad_l1(grads, var).unwrap()
}

/// A zero CCE of `n` values.
fn zero_cce(n: usize) -> Cce {
    Cce {
        t: Instant::ZERO,
        data: vec![0.0; n],
    }
}

/// One executor tick on a recorded sample (no wrench log, no chunk).
fn step_on(
    ex: &mut net::ImeExecutor,
    s: &ExecutorSample,
    entry: &ContactEntry,
) -> hire_core::Result<hire_core::ExecutorOutput> {
    ex.step(&ExecutorInput {
        t: s.state.t,
        wrist: s.wrist.as_ref(),
        state: &s.state,
        log: &WrenchLog::default(),
        entry,
        cce: &Cce::default(),
        chunk: None,
    })
}

/// A synthetic episode: one contact interval in which the expert presses with a force that
/// depends on the CCE class and moves sideways with the wrist image brightness.
fn episode(seed: u64, cfg: &ImeNetConfig) -> Episode {
    let entry_pose = Isometry3::translation(0.4, 0.1 * seed as f64, 0.2);
    let entry = ContactEntry {
        t: Instant::ZERO,
        tcp_pose: entry_pose,
        trace: vec![],
    };
    let s = cfg.image_size;
    let brightness = (seed % 3) as f32 / 2.0;
    let mut executor = Vec::new();
    for k in 0..12u64 {
        let t = Instant::from_micros(k * 20_000);
        let z = -0.0005 * k as f64;
        let pose = entry_pose * Isometry3::translation(0.0, 0.0, z);
        let mut state = RobotState::at_rest(t, pose);
        state.wrench_tcp.v[2] = -(k as f64) * 0.3;
        let mut wrench = Vector6::zeros();
        wrench[0] = 3.0 + brightness as f64; // task x (= world y) force
        let target =
            entry_pose.translation.vector + Vector3::new(0.001 * brightness as f64, 0.0, z - 0.001);
        executor.push(ExecutorSample {
            state,
            wrist: Some(Image {
                name: "wrist".into(),
                width: s,
                height: s,
                channels: 2,
                data: vec![brightness; s * s * 2],
            }),
            expert: HybridCommand {
                pose_target: Isometry3::translation(target.x, target.y, target.z),
                wrench_target: Vector6::new(0.0, -wrench[0], 0.0, 0.0, 0.0, 0.0),
                force_axes: [false, true, false, false, false, false],
                frame: Isometry3::identity(),
                gripper: 0.0,
            },
            interval: 0,
        });
    }
    Episode {
        meta: EpisodeMeta {
            task: "synthetic".into(),
            seed,
            instruction: String::new(),
            stages: vec![],
            metrics: BTreeMap::new(),
            duration_s: 0.24,
        },
        wrench: vec![],
        reasoner: vec![],
        executor,
        intervals: vec![ContactInterval {
            start: Instant::ZERO,
            end: Instant::from_micros(240_000),
            entry,
            manifold: "test-plane".into(),
            manifold_params: BTreeMap::new(),
        }],
    }
}

fn dataset(cfg: &ImeNetConfig, n: u64) -> ImeDataset {
    let eps: Vec<Episode> = (0..n).map(|s| episode(s, cfg)).collect();
    ImeDataset::from_episodes(cfg, &eps, &interval_plane, &|ep: &Episode, _| {
        vec![(ep.meta.seed % 2) as f32; 6]
    })
    .unwrap()
}

#[test]
fn target_extraction_round_trips_through_the_chart() {
    let m = Plane {
        origin: Vector3::new(0.4, 0.0, 0.2),
    };
    let rho_entry = 0.0;
    for (rho, a, b) in [
        (0.01, 0.002, -0.001),
        (-0.02, 0.0, 0.004),
        (0.0, -0.003, 0.0),
    ] {
        let dp = DVector::from_vec(vec![a, b]);
        let mut cmd = HybridCommand::motion(m.embed(rho, &dp), 1.0);
        // Expert regulates world y with -2 N: that is task x, -2 N (task x = world y).
        cmd.force_axes[1] = true;
        cmd.wrench_target[1] = -2.0;
        let t = extract_target(&cmd, &m, rho_entry);
        assert!((t.rho_rel - rho).abs() < 1e-12);
        assert!((t.delta_perp.clone() - dp.clone()).norm() < 1e-12);
        assert_eq!(t.s, [true, false, false, false, false, false]);
        assert!((t.w_ref[0] + 2.0).abs() < 1e-9, "{:?}", t.w_ref);
        let back = t.to_command(rho_entry);
        let (r2, d2) = m.chart(&m.embed(back.rho, &back.delta_perp));
        assert!((r2 - rho).abs() < 1e-12 && (d2 - dp).norm() < 1e-12);
    }
}

#[test]
fn wrench_target_is_rotated_into_the_task_frame() {
    let m = Plane {
        origin: Vector3::zeros(),
    };
    let mut cmd = HybridCommand::motion(Pose::identity(), 1.0);
    cmd.force_axes[1] = true;
    cmd.wrench_target[1] = -2.0; // world -y
    let t = extract_target(&cmd, &m, 0.0);
    // task x = world y, so world -y 2 N = task x -2 N; task y = world -x gets nothing.
    assert!((t.w_ref[0] + 2.0).abs() < 1e-9, "{:?}", t.w_ref);
    assert!(t.w_ref[1].abs() < 1e-9);
}

#[test]
fn loss_terms_match_hand_computed_values() {
    let d = Device::Cpu;
    let p = Tensor::new(&[[0.5f32, 3.0]], &d).unwrap();
    let t = Tensor::new(&[[0.0f32, 0.0]], &d).unwrap();
    // SmoothL1: 0.5·0.25 = 0.125 and 3 − 0.5 = 2.5 → mean 1.3125.
    let v = smooth_l1(&p, &t).unwrap().to_scalar::<f32>().unwrap();
    assert!((v - 1.3125).abs() < 1e-6, "{v}");
    // BCE with logits x = 0, y = 1 → ln 2; x = 2, y = 0 → 2 + ln(1 + e^-2).
    let x = Tensor::new(&[[0.0f32, 2.0]], &d).unwrap();
    let y = Tensor::new(&[[1.0f32, 0.0]], &d).unwrap();
    let v = bce_with_logits(&x, &y).unwrap().to_scalar::<f32>().unwrap();
    let want = (2f32.ln() + 2.0 + (1.0 + (-2f32).exp()).ln()) / 2.0;
    assert!((v - want).abs() < 1e-6, "{v} vs {want}");
    // Weighted total.
    let z = |n: usize| Tensor::zeros((1, n), DType::F32, &d).unwrap();
    let out = net::ImeOutputs {
        rho: Tensor::new(&[[2.0f32]], &d).unwrap(),
        delta_perp: Some(z(2)),
        w_ref: Tensor::new(&[[1.0f32, 0.0, 0.0, 0.0, 0.0, 0.0]], &d).unwrap(),
        s_logits: z(6),
        release_logit: None,
    };
    let tgt = ImeTargetTensors {
        rho: z(1),
        delta_perp: Some(z(2)),
        w_ref: z(6),
        s: z(6),
        release: None,
    };
    let w = LossWeights {
        rho: 2.0,
        delta_perp: 1.0,
        wrench: 3.0,
        selection: 0.5,
        release: 4.0,
        release_pos_weight: 3.0,
    };
    let l = ime_loss(&out, &tgt, &w).unwrap();
    // ρ: 2 − 0.5 = 1.5; W: 1/6; S: ln 2; no release head: no release term.
    let want = 2.0 * 1.5 + 3.0 / 6.0 + 0.5 * 2f32.ln();
    let got = l.total.to_scalar::<f32>().unwrap();
    assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    // Weighted BCE: x = 0, y = 1 weighs w·ln 2; x = 0, y = 0 weighs ln 2; w = 1 is plain BCE.
    let x = Tensor::new(&[[0.0f32, 0.0]], &d).unwrap();
    let y = Tensor::new(&[[1.0f32, 0.0]], &d).unwrap();
    let v = net::loss::weighted_bce_with_logits(&x, &y, 3.0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!((v - 2.0 * 2f32.ln()).abs() < 1e-6, "{v}");
    let x = Tensor::new(&[[-1.5f32, 2.0, 0.3]], &d).unwrap();
    let y = Tensor::new(&[[1.0f32, 0.0, 1.0]], &d).unwrap();
    let a = net::loss::weighted_bce_with_logits(&x, &y, 1.0).unwrap();
    let b = bce_with_logits(&x, &y).unwrap();
    let diff = (a - b).unwrap().abs().unwrap().to_scalar::<f32>().unwrap();
    assert!(diff < 1e-6, "{diff}");
    // With the release head: logit 2 against label 1 → 3·ln(1 + e^-2) (positive weight 3),
    // weighted by λR = 4.
    let out_r = net::ImeOutputs {
        release_logit: Some(Tensor::new(&[[2.0f32]], &d).unwrap()),
        ..out.clone()
    };
    let tgt_r = ImeTargetTensors {
        release: Some(Tensor::new(&[[1.0f32]], &d).unwrap()),
        ..tgt.clone()
    };
    let l = ime_loss(&out_r, &tgt_r, &w).unwrap();
    let want_r = want + 4.0 * 3.0 * (1.0 + (-2f32).exp()).ln();
    let got = l.total.to_scalar::<f32>().unwrap();
    assert!((got - want_r).abs() < 1e-5, "{got} vs {want_r}");
    // A head without its target (or the reverse) is a config mismatch, not a silent zero.
    assert!(ime_loss(&out_r, &tgt, &w).is_err());
    assert!(ime_loss(&out, &tgt_r, &w).is_err());
}

#[test]
fn one_backward_pass_reaches_every_parameter() {
    every_parameter_gets_a_gradient(&tiny_cfg());
    every_parameter_gets_a_gradient(&ImeNetConfig {
        release_head: true,
        ..tiny_cfg()
    });
}

#[test]
fn resnet18_branch_has_its_shape_and_trains_every_parameter() {
    let cfg = ImeNetConfig {
        image_size: 32,
        visual: net::VisualEncoder::Resnet18,
        ..tiny_cfg()
    };
    let m = net::train::build(&cfg, 1, &Device::Cpu).unwrap();
    let img = Tensor::ones((3, 2, 32, 32), DType::F32, &Device::Cpu).unwrap();
    assert_eq!(m.net.visual(&img).unwrap().dims(), &[3, cfg.visual_dim]);
    // 20 convolutions (stem, 16 in the blocks, 3 projections) and as many GroupNorms.
    let n_conv = m
        .varmap
        .data()
        .lock()
        .unwrap()
        .keys()
        .filter(|k| {
            k.starts_with("resnet18.") && k.contains("conv") || k == &"resnet18.stem.weight"
        })
        .count();
    assert_eq!(n_conv, 20);
    every_parameter_gets_a_gradient(&cfg);
}

#[test]
fn keypoint_branch_has_its_shape_and_trains_every_parameter() {
    let cfg = ImeNetConfig {
        visual: net::VisualEncoder::Keypoints,
        ..tiny_cfg()
    };
    let m = net::train::build(&cfg, 1, &Device::Cpu).unwrap();
    let s = cfg.image_size;
    let img = Tensor::ones((3, 2, s, s), DType::F32, &Device::Cpu).unwrap();
    assert_eq!(m.net.visual(&img).unwrap().dims(), &[3, cfg.visual_dim]);
    let names: Vec<String> = m.varmap.data().lock().unwrap().keys().cloned().collect();
    for want in [
        "keypoints.conv0.weight",
        "keypoints.maps.weight",
        "keypoints.proj.weight",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
    }
    assert!(!names.iter().any(|n| n.starts_with("cnn.")), "{names:?}");
    every_parameter_gets_a_gradient(&cfg);
    executor_matches_training(&cfg);
}

fn every_parameter_gets_a_gradient(cfg: &ImeNetConfig) {
    let cfg = cfg.clone();
    let ds = dataset(&cfg, 4);
    let m = net::train::build(&cfg, 1, &Device::Cpu).unwrap();
    let idx: Vec<usize> = (0..ds.len()).collect();
    let (img, hist, cce, tgt) = ds.batch(&idx, &Device::Cpu).unwrap();
    let out = m.net.forward(&img, &hist, &cce).unwrap();
    let loss = ime_loss(&out, &tgt, &LossWeights::default()).unwrap();
    let grads = loss.total.backward().unwrap();
    let data = m.varmap.data().lock().unwrap();
    let mut missing = vec![];
    for (name, var) in data.iter() {
        if grad_l1(&grads, var) == 0.0 {
            missing.push(name.clone());
        }
    }
    assert!(
        data.len() >= 20,
        "expected the whole network, got {} tensors",
        data.len()
    );
    assert!(missing.is_empty(), "no gradient for {missing:?}");
}

#[test]
fn save_load_gives_identical_outputs_and_mismatch_is_explained() {
    let cfg = tiny_cfg();
    let ds = dataset(&cfg, 3);
    let dir = tempfile::tempdir().unwrap();
    let tcfg = ImeTrainConfig {
        steps: 3,
        batch_size: 4,
        checkpoint_every: 0,
        ..ImeTrainConfig::default()
    };
    let trained = net::train::train_ime(&ds, &tcfg, Some(dir.path()), false).unwrap();
    let (loaded, meta) = net::train::load(dir.path(), Some(&cfg), &Device::Cpu).unwrap();
    assert_eq!(meta.step, 3);
    let (img, hist, cce, _) = ds.batch(&[0, 1, 2], &Device::Cpu).unwrap();
    let a = trained.model.net.forward(&img, &hist, &cce).unwrap();
    let b = loaded.net.forward(&img, &hist, &cce).unwrap();
    let va: Vec<f32> = a.w_ref.flatten_all().unwrap().to_vec1().unwrap();
    let vb: Vec<f32> = b.w_ref.flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(va, vb);
    let other = ImeNetConfig {
        gru_hidden: 12,
        ..cfg.clone()
    };
    let err = net::train::load(dir.path(), Some(&other), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("gru_hidden") && err.contains("ime.toml"),
        "{err}"
    );
    std::fs::write(
        dir.path().join("ime.safetensors"),
        b"not a safetensors file",
    )
    .unwrap();
    let err = net::train::load(dir.path(), Some(&cfg), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("ime.safetensors") && err.contains("cannot load"),
        "{err}"
    );
}

#[test]
fn a_checkpoint_of_other_data_is_trained_anew_and_one_of_the_same_data_resumes() {
    let cfg = tiny_cfg();
    let ds = dataset(&cfg, 3);
    let dir = tempfile::tempdir().unwrap();
    let with = |steps: usize, data: Option<&str>| ImeTrainConfig {
        steps,
        batch_size: 4,
        checkpoint_every: 0,
        data: data.map(str::to_string),
        ..ImeTrainConfig::default()
    };
    let meta = |d: &std::path::Path| net::checkpoint::read_meta(d).unwrap();
    let first = net::train::train_ime(&ds, &with(4, Some("A")), Some(dir.path()), false).unwrap();
    assert_eq!(first.losses.len(), 4);
    assert_eq!(meta(dir.path()).data.as_deref(), Some("A"));

    // Same data, more steps: continues from step 4.
    assert!(net::train::resumes(dir.path(), Some("A")));
    let more = net::train::train_ime(&ds, &with(6, Some("A")), Some(dir.path()), false).unwrap();
    assert_eq!(more.losses.len(), 2);
    assert_eq!(meta(dir.path()).step, 6);

    // Other data: starts over, from the same initialization as a run in an empty dir.
    assert!(!net::train::resumes(dir.path(), Some("B")));
    let anew = net::train::train_ime(&ds, &with(5, Some("B")), Some(dir.path()), false).unwrap();
    let empty = tempfile::tempdir().unwrap();
    let fresh = net::train::train_ime(&ds, &with(5, Some("B")), Some(empty.path()), false).unwrap();
    assert_eq!(anew.losses, fresh.losses);
    let m = meta(dir.path());
    assert_eq!((m.step, m.data.as_deref()), (5, Some("B")));

    // No fingerprint: any checkpoint resumes (and none is not "other data").
    assert!(net::train::resumes(dir.path(), None));
    let cont = net::train::train_ime(&ds, &with(7, None), Some(dir.path()), false).unwrap();
    assert_eq!(cont.losses.len(), 2);
    assert!(!net::train::resumes(
        tempfile::tempdir().unwrap().path(),
        None
    ));
}

#[test]
fn the_data_fingerprint_changes_when_an_episode_is_added_and_only_then() {
    let cfg = tiny_cfg();
    let eps: Vec<Episode> = (0..3).map(|s| episode(s, &cfg)).collect();
    let f = hire_ime::method::train::data_fingerprint;
    assert_eq!(f(&eps), f(&eps.clone()));
    let mut more = eps.clone();
    more.push(episode(7, &cfg));
    assert_ne!(f(&eps), f(&more));
    assert_ne!(f(&eps[..2]), f(&eps));
    assert!(f(&more).starts_with("4 episodes"), "{}", f(&more));
}

#[test]
fn executor_matches_the_training_forward_on_every_tick() {
    executor_matches_training(&tiny_cfg());
    executor_matches_training(&ImeNetConfig {
        rho_reference: net::RhoReference::Current,
        ..tiny_cfg()
    });
}

#[test]
fn current_reference_makes_the_target_the_lead_over_the_measured_pose() {
    let cfg = ImeNetConfig {
        rho_reference: net::RhoReference::Current,
        ..tiny_cfg()
    };
    // The synthetic expert commands 1 mm below the measured pose at every tick: the lead is
    // −1 mm throughout, while the progress since entry grows by 0.5 mm a tick.
    let ds = dataset(&cfg, 1);
    for s in ds.samples() {
        assert!(
            (s.target[0] as f64 * cfg.rho_scale + 0.001).abs() < 1e-9,
            "{}",
            s.target[0]
        );
    }
    let entry = dataset(&tiny_cfg(), 1);
    let last = entry.samples().last().unwrap().target[0] as f64 * cfg.rho_scale;
    assert!((last - (-0.0005 * 11.0 - 0.001)).abs() < 1e-9, "{last}");
}

fn executor_matches_training(cfg: &ImeNetConfig) {
    let cfg = cfg.clone();
    let ep = episode(2, &cfg);
    let ds = dataset(&cfg, 3); // episode 2's samples are the last 12
    let m = net::train::build(&cfg, 7, &Device::Cpu).unwrap();
    // Batch forward on the prepared windows of episode 2.
    let idx: Vec<usize> = (24..36).collect();
    let (img, hist, cce, _) = ds.batch(&idx, &Device::Cpu).unwrap();
    let batch_out: Vec<f32> = m
        .net
        .forward(&img, &hist, &cce)
        .unwrap()
        .rho
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let mut ex = net::ImeExecutor::new(m, factory(), ImeAblation::default());
    let entry = ep.intervals[0].entry.clone();
    ex.begin(&entry, &zero_cce(6)).unwrap();
    // Every tick, past the first `history_steps` too: the executor's input is the training
    // window (a GRU state carried over the whole interval would drift from it there).
    assert!(ep.executor.len() > 2 * cfg.history_steps);
    for (k, s) in ep.executor.iter().enumerate() {
        let out = step_on(&mut ex, s, &entry).unwrap();
        let ExecutorCommand::Manifold(cmd) = out.command else {
            panic!("manifold command expected")
        };
        let origin = match cfg.rho_reference {
            net::RhoReference::Entry => 0.0,
            net::RhoReference::Current => s.state.tcp_pose.translation.vector.z - 0.2,
        };
        let rho_rel = (cmd.rho - origin) / cfg.rho_scale;
        assert!(
            (rho_rel as f32 - batch_out[k]).abs() < 1e-4,
            "tick {k}: {rho_rel} vs {}",
            batch_out[k]
        );
    }
}

#[test]
fn training_reduces_the_loss_and_ablations_apply() {
    let cfg = tiny_cfg();
    let ds = dataset(&cfg, 6);
    let tcfg = ImeTrainConfig {
        steps: 150,
        batch_size: 16,
        lr: 3e-3,
        warmup: 10,
        checkpoint_every: 0,
        ..ImeTrainConfig::default()
    };
    let out = net::train::train_ime(&ds, &tcfg, None, false).unwrap();
    let first: f32 = out.losses[..10].iter().sum::<f32>() / 10.0;
    let last: f32 = out.losses[out.losses.len() - 10..].iter().sum::<f32>() / 10.0;
    assert!(last < 0.5 * first, "loss {first} -> {last}");

    let mut ex = net::ImeExecutor::new(
        out.model,
        factory(),
        ImeAblation {
            no_cce: true,
            no_wrench_regulation: true,
        },
    );
    let ep = episode(1, &cfg);
    let entry = ep.intervals[0].entry.clone();
    // With no-cce, a CCE of the wrong size is ignored (replaced by zeros).
    ex.begin(
        &entry,
        &Cce {
            t: Instant::ZERO,
            data: vec![1.0; 3],
        },
    )
    .unwrap();
    let s = &ep.executor[0];
    let o = step_on(&mut ex, s, &entry).unwrap();
    let ExecutorCommand::Manifold(cmd) = o.command else {
        panic!()
    };
    assert_eq!(cmd.s, [false; 6]);
    assert_eq!(cmd.w_ref, Vector6::zeros());
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let cfg = tiny_cfg();
    let m = net::train::build(&cfg, 0, &Device::Cpu).unwrap();
    let mut ex = net::ImeExecutor::new(m, factory(), ImeAblation::default());
    let entry = ContactEntry {
        t: Instant::ZERO,
        tcp_pose: Pose::identity(),
        trace: vec![],
    };
    let err = ex
        .begin(
            &entry,
            &Cce {
                t: Instant::ZERO,
                data: vec![0.0; 5],
            },
        )
        .err()
        .unwrap();
    assert!(err.to_string().contains("cce_dim"), "{err}");
    ex.begin(&entry, &zero_cce(6)).unwrap();
    let state = RobotState::at_rest(Instant::ZERO, Pose::identity());
    let img = Image::zeros("wrist", 48, 48, 2);
    let log = WrenchLog::default();
    let err = ex
        .step(&ExecutorInput {
            t: Instant::ZERO,
            wrist: Some(&img),
            state: &state,
            log: &log,
            entry: &entry,
            cce: &Cce::default(),
            chunk: None,
        })
        .err()
        .unwrap();
    assert!(err.to_string().contains("image_size"), "{err}");
    let bad = ImeNetConfig {
        force_scale: 0.0,
        ..cfg
    };
    assert!(net::train::build(&bad, 0, &Device::Cpu).is_err());
}

mod limits_under_random_networks {
    //! Whatever an untrained network outputs (random weights, wild inputs, NaN included), the
    //! command that leaves the executor path — projection → embedding → 1 kHz controller —
    //! stays inside `Limits`.
    use super::*;
    use hire_core::{ime_to_hybrid, HybridController, Limits, Projector, Wrench};
    use hire_ime::manifolds::{Rotation, RotationParams, Turn};
    use hire_ime::{QpConfig, QpProjector, SelectionHybrid, SelectionHybridParams};
    use proptest::prelude::*;

    fn wild() -> impl Strategy<Value = f64> {
        prop_oneof![6 => -50.0f64..50.0, 1 => Just(f64::NAN), 1 => Just(f64::INFINITY), 1 => -1e9f64..1e9]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]
        #[test]
        fn untrained_command_never_exceeds_limits(
            seed in 0u64..1000,
            wrenches in prop::collection::vec(prop::array::uniform6(wild()), 6),
            pixel in -10.0f32..10.0,
            cce in prop::collection::vec(-100.0f32..100.0, 6),
        ) {
            let cfg = ImeNetConfig { transverse_dim: 1, ..tiny_cfg() };
            let model = net::train::build(&cfg, seed, &Device::Cpu).unwrap();
            let entry_pose = Isometry3::new(Vector3::new(0.45, 0.0, 0.1), Vector3::new(std::f64::consts::PI, 0.0, 0.0));
            let pivot = entry_pose.translation.vector + Vector3::new(-0.03, 0.0, 0.0);
            let rot = move |e: &ContactEntry| -> hire_core::Result<Box<dyn InteractionManifold>> {
                Rotation::new(pivot, Vector3::z(), Turn::Ccw, &e.tcp_pose, &RotationParams::default())
                    .map(|m| Box::new(m) as Box<dyn InteractionManifold>)
                    .map_err(|e| hire_core::Error::invalid("rotation", e.to_string()))
            };
            let manifold = rot(&ContactEntry { t: Instant::ZERO, tcp_pose: entry_pose, trace: vec![] }).unwrap();
            let mut ex = net::ImeExecutor::new(model, Box::new(rot), ImeAblation::default());
            let entry = ContactEntry { t: Instant::ZERO, tcp_pose: entry_pose, trace: vec![] };
            ex.begin(&entry, &Cce { t: Instant::ZERO, data: cce }).unwrap();
            let limits = Limits { max_rho_rate: 0.5, ..Limits::default() };
            let mut proj = QpProjector::new(QpConfig::default());
            proj.begin(&hire_core::chart_command(manifold.as_ref(), &entry_pose));
            let mut ctrl = SelectionHybrid::new(SelectionHybridParams::default(), limits.clone()).unwrap();
            let s = cfg.image_size;
            let img = Image { name: "wrist".into(), width: s, height: s, channels: 2, data: vec![pixel; s * s * 2] };
            let log = WrenchLog::default();
            for (k, w) in wrenches.iter().enumerate() {
                let mut state = RobotState::at_rest(Instant::from_micros(k as u64 * 20_000), entry_pose);
                state.wrench_tcp = Wrench::from_vector(hire_core::Frame::Tcp, Vector6::from(*w));
                let out = ex.step(&ExecutorInput { t: state.t, wrist: Some(&img), state: &state, log: &log, entry: &entry, cce: &Cce::default(), chunk: None }).unwrap();
                let ExecutorCommand::Manifold(raw) = out.command else { panic!("manifold command expected") };
                let p = proj.project(&raw, manifold.as_ref(), &limits, None, 0.02);
                let hybrid = ime_to_hybrid(&p.command, manifold.as_ref(), 0.0);
                for _ in 0..20 {
                    let cmd = ctrl.step(&hybrid, &state, 1e-3);
                    prop_assert!(limits.admits(&cmd), "{cmd:?}");
                }
            }
        }
    }
}

#[test]
fn cce_variants_are_drawn_per_sample_seeded_and_one_variant_is_the_plain_dataset() {
    let cfg = ImeNetConfig {
        cce_dim: 6,
        ..tiny_cfg()
    };
    let eps: Vec<Episode> = (0..3).map(|s| episode(s, &cfg)).collect();
    let manifold = interval_plane;
    let build = |seed: u64, k: usize| {
        let mut ds = ImeDataset::new(cfg.clone());
        for ep in &eps {
            ds.add_episode_with_cce_variants(
                ep,
                &manifold,
                &|_, _| (0..k).map(|v| vec![v as f32; 6]).collect(),
                seed,
            )
            .unwrap();
        }
        ds.samples().iter().map(|s| s.cce[0]).collect::<Vec<f32>>()
    };
    let a = build(3, 3);
    assert_eq!(a.len(), dataset(&cfg, 3).len(), "no sample is duplicated");
    for v in 0..3 {
        assert!(a.contains(&(v as f32)), "variant {v} never drawn: {a:?}");
    }
    assert_eq!(a, build(3, 3), "the draw is seeded");
    assert_ne!(a, build(4, 3), "another seed draws otherwise");
    // One variant: exactly what `add_episode` with that CCE gives.
    let mut plain = ImeDataset::new(cfg.clone());
    for ep in &eps {
        plain
            .add_episode(ep, &manifold, &|_, _| vec![0.0; 6])
            .unwrap();
    }
    let one = build(9, 1);
    assert_eq!(
        one,
        plain.samples().iter().map(|s| s.cce[0]).collect::<Vec<_>>()
    );
}

#[test]
fn transition_ticks_are_the_phase_changes_and_weighted_draws_follow_the_weights() {
    use net::dataset::{transition_ticks, TRANSITION_W_TOL_N};
    use net::targets::ImeTarget;
    use net::train::weighted_index;
    let tick = |w: f64, s: bool| ImeTarget {
        rho_rel: 0.0,
        delta_perp: DVector::zeros(1),
        w_ref: Vector6::new(0.0, 0.0, w, 0.0, 0.0, 0.0),
        s: [false, false, s, false, false, false],
    };
    // 8 pressing ticks at 3 N, an unload ramp, then a lift in pure motion.
    let mut ts: Vec<ImeTarget> = (0..8).map(|_| tick(3.0, true)).collect();
    ts.push(tick(3.0 - TRANSITION_W_TOL_N / 2.0, true)); // within the tolerance
    ts.push(tick(1.5, true));
    ts.push(tick(0.0, false));
    let tr = transition_ticks(&ts);
    assert_eq!(
        tr,
        [vec![false; 9], vec![true, true]].concat(),
        "only the unload and the lift stand out"
    );
    assert!(transition_ticks(&[]).is_empty());
    // Weighted draws: weights 1, 0, 3 → the middle one is never drawn, the last 3× the first.
    let cum = [1.0, 1.0, 4.0];
    let mut n = [0usize; 3];
    for k in 0..4000 {
        n[weighted_index(&cum, (k as f64 + 0.5) / 4000.0)] += 1;
    }
    assert_eq!(n[1], 0);
    assert_eq!(n[0], 1000);
    assert_eq!(n[2], 3000);
    assert_eq!(weighted_index(&cum, 1.0), 2, "u = 1 stays in range");
}

#[test]
fn transition_boost_weighs_only_transition_samples() {
    let cfg = tiny_cfg();
    // Episode 0 presses steadily; episode 1 unloads and lifts over its last 3 ticks.
    let steady = episode(0, &cfg);
    let mut unloads = episode(1, &cfg);
    for s in unloads.executor.iter_mut().skip(9) {
        s.expert.wrench_target = Vector6::zeros();
        s.expert.force_axes = [false; 6];
    }
    let manifold = interval_plane;
    let mut plain = ImeDataset::new(cfg.clone());
    let mut boosted = ImeDataset::new(cfg.clone()).with_transition_boost(3.0);
    for ep in [&steady, &unloads] {
        plain
            .add_episode(ep, &manifold, &|_, _| vec![0.0; 6])
            .unwrap();
        boosted
            .add_episode(ep, &manifold, &|_, _| vec![0.0; 6])
            .unwrap();
    }
    assert!(plain.uniform());
    assert!(plain.samples().iter().all(|s| s.weight == 1.0));
    assert!(!boosted.uniform());
    let w: Vec<f32> = boosted.samples().iter().map(|s| s.weight).collect();
    let want: Vec<f32> = [vec![1.0; 12], vec![1.0; 9], vec![4.0; 3]].concat();
    assert_eq!(w, want, "only the unload ticks weigh 1 + boost");
    let mut bad = plain.samples()[0].clone();
    bad.weight = f32::NAN;
    let e = plain.push(bad).unwrap_err().to_string();
    assert!(e.contains("weight"), "{e}");
}

#[test]
fn release_labels_mark_the_end_of_released_intervals_only() {
    use net::dataset::release_labels;
    let t: Vec<f64> = (0..12).map(|k| k as f64 * 0.02).collect();
    let l = release_labels(&t, 0.24, 0.07, true);
    // 0.24 − 0.07 = 0.17: ticks at 0.18, 0.20, 0.22.
    assert_eq!(l.iter().filter(|b| **b).count(), 3);
    assert!(l[9] && l[10] && l[11] && !l[8]);
    assert!(release_labels(&t, 0.24, 0.07, false).iter().all(|b| !b));

    // In a dataset: the label is the last target value, 1 only on the released interval's
    // last ticks (the synthetic episode stops at its interval's end unless it runs on).
    let cfg = ImeNetConfig {
        release_head: true,
        release_window_s: 0.07,
        ..tiny_cfg()
    };
    let manifold = interval_plane;
    let mut released = episode(0, &cfg);
    released.meta.duration_s = 1.5;
    let open = episode(1, &cfg);
    let ds = ImeDataset::from_episodes(&cfg, &[released, open], &manifold, &|_, _| vec![0.0; 6])
        .unwrap();
    let labels: Vec<f32> = ds
        .samples()
        .iter()
        .map(|s| *s.target.last().unwrap())
        .collect();
    assert_eq!(ds.samples()[0].target.len(), cfg.output_dim());
    assert_eq!(
        &labels[..12],
        &[0., 0., 0., 0., 0., 0., 0., 0., 0., 1., 1., 1.]
    );
    assert!(labels[12..].iter().all(|l| *l == 0.0));
    let (_, _, _, tgt) = ds.batch(&[10, 20], &Device::Cpu).unwrap();
    let r: Vec<f32> = tgt
        .release
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(r, vec![1.0, 0.0]);
}

#[test]
fn trained_release_head_requests_release_after_confirmation_and_never_without_it() {
    let cfg = ImeNetConfig {
        release_head: true,
        release_window_s: 0.07,
        release_confirm_ticks: 2,
        ..tiny_cfg()
    };
    let manifold = interval_plane;
    // As on the latch: the expert unloads over the last ticks (the sensed force falls with
    // its reference), then the recording goes on after the release.
    let eps: Vec<Episode> = (0..6)
        .map(|s| {
            let mut e = episode(s, &cfg);
            e.meta.duration_s = 1.0;
            for x in e.executor.iter_mut().skip(8) {
                x.expert.wrench_target = Vector6::zeros();
                x.expert.force_axes = [false; 6];
                x.state.wrench_tcp.v[2] = 0.0;
            }
            e
        })
        .collect();
    let ds = ImeDataset::from_episodes(&cfg, &eps, &manifold, &|_, _| vec![0.0; 6]).unwrap();
    // A quarter of these ticks are release ticks: no positive weighting needed.
    let tcfg = ImeTrainConfig {
        steps: 600,
        batch_size: 16,
        lr: 1e-2,
        warmup: 10,
        checkpoint_every: 0,
        loss: LossWeights {
            release: 1.0,
            release_pos_weight: 1.0,
            ..LossWeights::default()
        },
        ..ImeTrainConfig::default()
    };
    let trained = net::train::train_ime(&ds, &tcfg, None, false).unwrap();
    // The head separates the last 3 ticks from the rest (teacher-forced windows).
    let idx: Vec<usize> = (0..12).collect();
    let (img, hist, cce, _) = ds.batch(&idx, &Device::Cpu).unwrap();
    let logits: Vec<f32> = trained
        .model
        .net
        .forward(&img, &hist, &cce)
        .unwrap()
        .release_logit
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert!(logits[..7].iter().all(|l| *l < 0.0), "{logits:?}");
    assert!(logits[10..].iter().all(|l| *l > 0.0), "{logits:?}");

    // Closed over the executor: the request comes once two ticks in a row say release.
    let ep = &eps[0];
    let entry = ep.intervals[0].entry.clone();
    let mut ex = net::ImeExecutor::new(trained.model, factory(), ImeAblation::default());
    ex.begin(&entry, &zero_cce(6)).unwrap();
    let mut asked = Vec::new();
    for s in &ep.executor {
        let o = step_on(&mut ex, s, &entry).unwrap();
        asked.push(o.request_release);
    }
    let first = asked.iter().position(|a| *a).expect("a release request");
    assert!(
        logits[first] > 0.0 && logits[first - 1] > 0.0,
        "{first}: {logits:?}"
    );
    assert!(asked[..first].iter().all(|a| !a));
    // A new interval starts the confirmation over.
    ex.begin(&entry, &zero_cce(6)).unwrap();
    let s = &ep.executor[11];
    let o = step_on(&mut ex, s, &entry).unwrap();
    assert!(!o.request_release, "one tick is not a confirmed release");
}

#[test]
fn the_release_head_leaves_the_command_heads_as_they_were() {
    let cfg = tiny_cfg();
    let with = ImeNetConfig {
        release_head: true,
        ..cfg.clone()
    };
    let ds = dataset(&cfg, 2);
    let ds_r = dataset(&with, 2);
    let idx: Vec<usize> = (0..ds.len()).collect();
    let (img, hist, cce, _) = ds.batch(&idx, &Device::Cpu).unwrap();
    let a = net::train::build(&cfg, 9, &Device::Cpu).unwrap();
    let b = net::train::build(&with, 9, &Device::Cpu).unwrap();
    let oa = a.net.forward(&img, &hist, &cce).unwrap();
    let ob = b.net.forward(&img, &hist, &cce).unwrap();
    let v = |t: &Tensor| -> Vec<f32> { t.flatten_all().unwrap().to_vec1().unwrap() };
    // Per-name initialization: the extra head changes no other parameter.
    assert_eq!(v(&oa.rho), v(&ob.rho));
    assert_eq!(v(&oa.w_ref), v(&ob.w_ref));
    assert_eq!(v(&oa.s_logits), v(&ob.s_logits));
    // Stop-gradient: the release term sends nothing into the trunk.
    let (img, hist, cce, tgt) = ds_r.batch(&idx, &Device::Cpu).unwrap();
    let out = b.net.forward(&img, &hist, &cce).unwrap();
    let only_release = LossWeights {
        rho: 0.0,
        delta_perp: 0.0,
        wrench: 0.0,
        selection: 0.0,
        release: 1.0,
        release_pos_weight: 10.0,
    };
    let l = ime_loss(&out, &tgt, &only_release).unwrap();
    let grads = l.total.backward().unwrap();
    let data = b.varmap.data().lock().unwrap();
    for (name, var) in data.iter() {
        let g = grad_l1(&grads, var);
        if name.starts_with("head_release") {
            assert!(g > 0.0, "{name} gets no gradient from its own loss");
        } else {
            assert_eq!(g, 0.0, "the release loss reaches {name}");
        }
    }
}

#[test]
fn dwell_augmentation_stretches_the_state_before_the_final_unload() {
    use net::dataset::final_transition_start;
    assert_eq!(
        final_transition_start(&[false, true, false, true, true]),
        Some(3)
    );
    assert_eq!(final_transition_start(&[true, true]), Some(0));
    assert_eq!(final_transition_start(&[true, false]), None);
    assert_eq!(final_transition_start(&[]), None);

    // history_steps = 5: the dwell of 8 completes the unload when the window fills (d = 5).
    let cfg = ImeNetConfig {
        dwell_ticks: vec![8],
        ..tiny_cfg()
    };
    // Unloads over its last 3 ticks (9, 10, 11), then the recording goes on: released.
    let mut ep = episode(1, &cfg);
    ep.meta.duration_s = 1.0;
    for s in ep.executor.iter_mut().skip(9) {
        s.expert.wrench_target = Vector6::zeros();
        s.expert.force_axes = [false; 6];
    }
    let manifold = interval_plane;
    let mut ds = ImeDataset::new(cfg.clone());
    ds.add_episode(&ep, &manifold, &|_, _| vec![0.0; 6])
        .unwrap();
    assert_eq!(ds.len(), 12 + 8);
    let plain = &ds.samples()[..12];
    let dwell = &ds.samples()[12..];
    // Dwell tick d holds tick 8's row d times after ticks 0..=8, with the target of unload
    // tick 9 + ⌊min(d, 5)·2/5⌋: from d = 5 on (held rows only) the last unload target.
    let row = |s: &net::dataset::ImeSample, i: usize| s.history[i * 12..(i + 1) * 12].to_vec();
    let t = cfg.history_steps;
    let hold = row(&plain[8], t - 1);
    for (d, s) in dwell.iter().enumerate() {
        let d = d + 1;
        for i in 0..d.min(t) {
            assert_eq!(row(s, t - 1 - i), hold, "dwell {d}, row {i}");
        }
        let j = 9 + d.min(t) * 2 / t;
        assert_eq!(s.target, plain[j].target, "dwell {d} takes unload tick {j}");
    }
    // Not released (the episode stops with the interval): no dwell samples.
    let mut open = ep.clone();
    open.meta.duration_s = 0.24;
    let mut ds = ImeDataset::new(cfg);
    ds.add_episode(&open, &manifold, &|_, _| vec![0.0; 6])
        .unwrap();
    assert_eq!(ds.len(), 12);
}

#[test]
fn corrupted_checkpoint_files_give_errors_naming_the_file_never_a_panic() {
    let cfg = tiny_cfg();
    let ds = dataset(&cfg, 3);
    let dir = tempfile::tempdir().unwrap();
    let tcfg = ImeTrainConfig {
        steps: 2,
        batch_size: 4,
        checkpoint_every: 0,
        ..ImeTrainConfig::default()
    };
    net::train::train_ime(&ds, &tcfg, Some(dir.path()), false).unwrap();
    let read = || net::train::load(dir.path(), Some(&cfg), &Device::Cpu);
    for file in ["ime.toml", "ime.safetensors"] {
        let t = hire_core::testing::check_reader(&dir.path().join(file), 0..60, read);
        assert!(t.errors >= 30, "{file}: {t:?}");
    }
    assert!(read().is_ok(), "the originals are restored");
}
