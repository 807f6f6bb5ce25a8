//! Tests of `force-policy` on the shared press-down fixtures ([`crate::common::fixtures`]).

use super::local::*;
use super::*;
use crate::common::fixtures::{budget, episodes, parts, spring_wall};
use hire_core::{
    Cce, ContactEntry, Executor, ExecutorCommand, ExecutorInput, Instant, Limits, Observation,
    ReasonerOutput, RobotState,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn tiny_parts() -> BTreeMap<String, PartConfig> {
    parts(&[
        (
            "reasoner",
            "type = \"force-policy-global\"\nwidth = 16\nlayers = 1\nheads = 2\nimage_size = 8\n\
             patch = 4\nmax_words = 4\nvocab = 64\nchunk = 10\nflow_steps = 3\nexpert_layers = 1",
        ),
        (
            "executor",
            "type = \"force-policy-local\"\nrate_hz = 50.0\nhistory_s = 2.0\nhistory_hz = 10.0\n\
             normalization = \"min-max\"\nframe = \"tcp\"\nchunk = 5\ngru_hidden = 16\nhead_hidden = 32",
        ),
    ])
}

fn local_cfg() -> LocalConfig {
    let (_, lp) = configs(&tiny_parts(), 1).unwrap();
    local_config(&lp, 16, 1)
}

#[test]
fn local_policy_shapes_and_every_parameter_gets_a_gradient() {
    let cfg = local_cfg();
    let eps = episodes();
    let its = items(&eps);
    assert_eq!(its.len(), 3 * 75);
    let st = stats(&eps, &its, cfg.chunk);
    assert!(st.wrench_max[2] > 2.9 && st.wrench_min[2] < 0.0, "{st:?}");
    let logs: Vec<WrenchLog> = eps.iter().map(|e| e.wrench_log()).collect();
    let cces = vec![vec![vec![0.5f32; 16]]; eps.len()];
    let ((h, p, c), t) = batch(&cfg, &st, &eps, &logs, &cces, &its[..6], &Device::Cpu).unwrap();
    assert_eq!(h.dims(), &[6, 20, HIST_FEATURES]);
    assert_eq!(p.dims(), &[6, PROPRIO]);
    assert_eq!(c.dims(), &[6, 16]);
    assert_eq!(t.pose.dims(), &[6, 30]);
    // The demonstrated selection (z regulated) and its frame are the targets.
    let s: Vec<f32> = t.s.flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(&s[..6], &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    let (vm, net) = build_local(&cfg).unwrap();
    let o = net.forward(&h, &p, &c).unwrap();
    assert_eq!(o.pose.dims(), &[6, 30]);
    assert_eq!(o.frame.dims(), &[6, 6]);
    assert_eq!(o.s_logits.dims(), &[6, 6]);
    let l = loss(&o, &t).unwrap();
    let missing =
        crate::common::train::vars_without_grad(&l, &hire_isr::nn::named_vars(&vm)).unwrap();
    assert!(missing.is_empty(), "no gradient: {missing:?}");
}

#[test]
fn history_is_min_max_normalized_causal_and_masked_before_the_stream() {
    let cfg = local_cfg();
    let eps = episodes();
    let its = items(&eps);
    let st = stats(&eps, &its, cfg.chunk);
    let log = eps[0].wrench_log();
    let h = history(&cfg, &st, &log, Instant::from_secs_f64(1.5));
    assert_eq!(h.len(), 20 * HIST_FEATURES);
    // 2 s back from 1.5 s at 10 Hz: steps 0..4 lie before the episode (step 4 is at 0 s).
    assert!(h[..4 * HIST_FEATURES].iter().all(|x| *x == 0.0));
    assert_eq!(h[4 * HIST_FEATURES + 6], 1.0);
    assert!(h.iter().all(|x| (-2.0..=2.0).contains(x)));
    // The newest step holds the contact force near the top of the range.
    assert!(h[19 * HIST_FEATURES + 2] > 0.8);
}

#[test]
fn decoded_command_follows_the_predicted_frame_and_selection() {
    let st = LocalStats {
        wrench_min: [-1.0; 6],
        wrench_max: [1.0; 6],
        pos_scale: 0.01,
        rot_scale: 0.1,
        force_scale: 5.0,
        moment_scale: 0.5,
    };
    let tcp = Isometry3::from_parts(
        Translation3::new(0.4, 0.0, 0.1),
        UnitQuaternion::from_scaled_axis(Vector3::new(3.0, 0.0, 0.0)),
    );
    let rel = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.4, 0.0));
    let f6: Vec<f32> = frame::rot_to_6d(&rel).iter().map(|x| *x as f32).collect();
    let cmd = decode(
        &st,
        &tcp,
        &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        &[0.0, 0.0, 0.6, 0.0, 0.0, 0.0],
        &f6,
        &[-1.0, -1.0, 2.0, -1.0, -1.0, -1.0],
        10.0,
    )
    .unwrap();
    assert!((cmd.frame.rotation.angle_to(&(tcp.rotation * rel))) < 1e-6);
    assert_eq!(cmd.force_axes, [false, false, true, false, false, false]);
    assert!((cmd.wrench_target[2] - 3.0).abs() < 1e-6);
    // 1 cm along the TCP z axis.
    let d = cmd.pose_target.translation.vector - tcp.translation.vector;
    assert!((d - tcp.rotation * Vector3::new(0.0, 0.0, 0.01)).norm() < 1e-9);
    assert!(cmd.gripper > 0.99);
    // Non-finite or degenerate predictions decode to nothing (the executor then holds).
    assert!(decode(&st, &tcp, &[f32::NAN; 6], &[0.0; 6], &f6, &[0.0; 6], 0.0).is_none());
    assert!(decode(&st, &tcp, &[0.0; 6], &[0.0; 6], &[0.0; 6], &[0.0; 6], 0.0).is_none());
}

fn input_at<'a>(
    t: f64,
    state: &'a RobotState,
    log: &'a WrenchLog,
    entry: &'a ContactEntry,
    cce: &'a Cce,
) -> ExecutorInput<'a> {
    ExecutorInput {
        t: Instant::from_secs_f64(t),
        wrist: None,
        state,
        log,
        entry,
        cce,
        chunk: None,
    }
}

#[test]
fn train_save_load_gives_identical_outputs_resumes_and_rejects_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    let eps = episodes();
    let p = tiny_parts();
    let log = train(&p, &budget(6), 3, &eps, dir.path(), false).unwrap();
    assert_eq!((log.fast.len(), log.slow.len()), (3, 3));
    assert!(dir.path().join("global").join("model.safetensors").exists());
    assert!(dir.path().join("local.safetensors").exists());
    let meta = ckpt::read_meta::<LocalConfig, LocalStats>(dir.path(), LOCAL, LOCAL_FORMAT)
        .unwrap()
        .unwrap();
    assert_eq!(meta.step, 3);
    let log = eps[0].wrench_log();
    let s = &eps[0].executor[20];
    let entry = eps[0].intervals[0].entry.clone();
    let run = || {
        let (mut g, mut e) = load(&p, 5, dir.path()).unwrap();
        let obs: &Observation = &eps[0].reasoner[4].obs;
        let out: ReasonerOutput = g.reason(obs, &log).unwrap();
        e.begin(&entry, &out.cce).unwrap();
        let cmd = e
            .step(&input_at(
                s.state.t.as_secs_f64(),
                &s.state,
                &log,
                &entry,
                &out.cce,
            ))
            .unwrap()
            .command;
        (out, cmd)
    };
    let (o1, c1) = run();
    let (o2, c2) = run();
    assert_eq!(o1, o2);
    assert_eq!(c1, c2);
    assert_eq!(o1.cce.data.len(), 16);
    assert!(matches!(c1, ExecutorCommand::Hybrid(_)));
    let log = train(&p, &budget(10), 3, &eps, dir.path(), false).unwrap();
    assert_eq!((log.fast.len(), log.slow.len()), (2, 2));
    let meta = ckpt::read_meta::<LocalConfig, LocalStats>(dir.path(), LOCAL, LOCAL_FORMAT)
        .unwrap()
        .unwrap();
    assert_eq!(meta.step, 5);
    let mut other = tiny_parts();
    other.insert(
        "executor".into(),
        PartConfig::parse(
            "type = \"force-policy-local\"\nrate_hz = 50.0\nhistory_s = 2.0\nhistory_hz = 10.0\n\
             normalization = \"min-max\"\nframe = \"tcp\"\nchunk = 3\ngru_hidden = 16\nhead_hidden = 32",
        )
        .unwrap(),
    );
    let err = load(&other, 5, dir.path()).err().unwrap().to_string();
    assert!(
        err.contains("does not match") && err.contains("chunk"),
        "{err}"
    );
    std::fs::write(dir.path().join("local.safetensors"), b"garbage").unwrap();
    let err = load(&p, 5, dir.path()).err().unwrap().to_string();
    assert!(err.contains("local.safetensors"), "{err}");
    // Bad config values are refused before any work.
    let bad = parts(&[
        (
            "reasoner",
            "type = \"force-policy-global\"\nwidth = 16\nlayers = 1\nheads = 2\nimage_size = 8\npatch = 4\nmax_words = 4\nvocab = 64\nchunk = 10\nflow_steps = 3\nexpert_layers = 1",
        ),
        (
            "executor",
            "type = \"force-policy-local\"\nrate_hz = 50.0\nhistory_s = 2.0\nnormalization = \"z-score\"\nframe = \"tcp\"\nchunk = 5\ngru_hidden = 16",
        ),
    ]);
    let err = ForcePolicyMethod.check(&bad).err().unwrap().to_string();
    assert!(err.contains("min-max"), "{err}");
}

/// Moves down at 2 cm/s from wherever it is (a stand-in for a trained global policy).
struct Down;

impl Reasoner for Down {
    fn reason(&mut self, obs: &Observation, _: &WrenchLog) -> hire_core::Result<ReasonerOutput> {
        let target = |k| {
            let mut p = obs.tcp_pose;
            p.translation.vector.z -= 0.002 * k as f64;
            p
        };
        let cce = Cce {
            t: obs.t,
            data: vec![0.1; 16],
        };
        Ok(hire_core::testing::scripted_output(obs, 1.0, target, cce))
    }
}

#[test]
fn untrained_local_policy_runs_through_the_runtime_within_limits() {
    let limits = Limits::default();
    let cfg = local_cfg();
    let eps = episodes();
    let st = stats(&eps, &items(&eps), cfg.chunk);
    let (_, net) = build_local(&cfg).unwrap();
    let mut policy = hire_core::Policy {
        name: "force-policy".into(),
        reasoner: Box::new(Down),
        executor: Some(hybrid_parts(Box::new(LocalExecutor::new(net, st)))),
        controller: Box::new(
            hire_ime::SelectionHybrid::new(
                hire_ime::SelectionHybridParams::default(),
                limits.clone(),
            )
            .unwrap(),
        ),
        arbiter: Box::new(hire_ime::ContactHysteresis::new(Default::default()).unwrap()),
    };
    let mut backend = spring_wall(&limits);
    let mut rt = hire_robot::RuntimeConfig {
        limits: limits.clone(),
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = 2.5;
    let rec = hire_robot::run_episode(&mut policy, &mut backend, &rt, 0).unwrap();
    assert!(backend.sent > 1000);
    assert_eq!(backend.violations, 0);
    assert!(
        rec.holds
            .iter()
            .all(|h| h.cause != hire_core::HoldCause::PolicyError),
        "{:?}",
        rec.holds
    );
    // The wall at 3 cm is reached from 5 cm: the local policy took over.
    let steps: u64 = rec
        .telemetry
        .intervals
        .iter()
        .map(|i| i.executor_steps)
        .sum();
    assert!(steps > 0, "{:?}", rec.telemetry.intervals);
}

#[test]
fn nan_weights_give_a_finite_hold() {
    let cfg = local_cfg();
    let eps = episodes();
    let st = stats(&eps, &items(&eps), cfg.chunk);
    let (vm, net) = build_local(&cfg).unwrap();
    for (_, v) in hire_isr::nn::named_vars(&vm) {
        v.set(&(v.as_tensor().ones_like().unwrap() * f64::NAN).unwrap())
            .unwrap();
    }
    let mut e = LocalExecutor::new(net, st);
    let s = &eps[0].executor[10];
    let log = eps[0].wrench_log();
    let entry = eps[0].intervals[0].entry.clone();
    let cce = Cce {
        t: Instant::ZERO,
        data: vec![f32::NAN; 16],
    };
    e.begin(&entry, &cce).unwrap();
    let out = e
        .step(&input_at(
            s.state.t.as_secs_f64(),
            &s.state,
            &log,
            &entry,
            &cce,
        ))
        .unwrap();
    assert_eq!(
        out.command,
        ExecutorCommand::Hybrid(hire_core::HybridCommand::motion(
            s.state.tcp_pose,
            s.state.gripper
        ))
    );
}
