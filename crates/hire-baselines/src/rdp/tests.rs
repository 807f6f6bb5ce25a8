//! Tests of `rdp` on the shared press-down fixtures ([`crate::common::fixtures`]).

use super::*;
use crate::common::fixtures::*;
use hire_core::{Limits, RobotState};

fn tiny_parts() -> BTreeMap<String, PartConfig> {
    parts(&[
        (
            "reasoner",
            "type = \"rdp-slow\"\nwidth = 16\nlayers = 1\nheads = 2\nimage_size = 8\npatch = 4\n\
             max_words = 4\nvocab = 64\nchunk = 10\nflow_steps = 3\nexpert_layers = 1\n\
             latent_tokens = 5\nlatent_dim = 4",
        ),
        (
            "executor",
            "type = \"rdp-fast\"\nrate_hz = 50.0\ngru_hidden = 16\nencoder_hidden = 32",
        ),
    ])
}

fn tiny_data() -> (Vec<Episode>, Vec<WrenchLog>, Vec<(usize, usize)>) {
    let eps = episodes();
    let logs = eps.iter().map(|e| e.wrench_log()).collect();
    let items = index(&eps);
    (eps, logs, items)
}

#[test]
fn tokenizer_shapes_and_every_parameter_gets_a_gradient() {
    let (tcfg, _) = configs(&tiny_parts(), 3).unwrap();
    let (eps, logs, items) = tiny_data();
    let st = tokenizer_stats(&eps, &items, tcfg.chunk);
    let (vm, tok) = build_tokenizer(&tcfg, &Device::Cpu).unwrap();
    let (a, w, y) = tokenizer_batch(&eps, &logs, &items[..5], &tcfg, &st, &Device::Cpu).unwrap();
    assert_eq!(a.dims(), &[5, 10, 7]);
    assert_eq!(w.dims(), &[5, tcfg.chunk_steps() + 1, 6]);
    assert_eq!(tcfg.chunk_steps(), 50);
    assert_eq!(tok.encode(&a).unwrap().dims(), &[5, 5, 4]);
    assert_eq!(
        tok.decode(&tok.encode(&a).unwrap(), &w).unwrap().dims(),
        y.dims()
    );
    let (loss, _) = tok.loss(&a, &w, &y).unwrap();
    let vars = hire_isr::nn::named_vars(&vm);
    assert!(vars.len() >= 8);
    let missing = crate::common::train::vars_without_grad(&loss, &vars).unwrap();
    assert!(missing.is_empty(), "no gradient: {missing:?}");
}

#[test]
fn latent_policy_shapes_and_every_trained_parameter_gets_a_gradient() {
    // With residual flow (the shipped configs' backbone key): its latent chunk head trains too.
    let mut parts = tiny_parts();
    let r = parts.get_mut("reasoner").unwrap();
    r.params
        .insert("residual_scale".into(), toml::Value::Float(0.5));
    let (_, scfg) = configs(&parts, 3).unwrap();
    assert_eq!(scfg.expert.residual_scale, 0.5);
    let (eps, _, items) = tiny_data();
    let (vm, slow) = build_slow(&scfg, &Device::Cpu).unwrap();
    let encs: Vec<ObsEncoding> = items[..3]
        .iter()
        .map(|(e, i)| ObsEncoding::from_observation(&eps[*e].reasoner[*i].obs, &scfg.obs).unwrap())
        .collect();
    let er: Vec<&ObsEncoding> = encs.iter().collect();
    let inputs = PrefixInputs::from_encodings(&er, &Device::Cpu).unwrap();
    let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let (eps_t, tau) = flow_noise(&mut rng, 3, 5, 4, &Device::Cpu).unwrap();
    let z = (eps_t.clone() * 0.5).unwrap();
    let (x, pooled) = slow.sample(&inputs, &eps_t).unwrap();
    assert_eq!(x.dims(), &[3, 5, 4]);
    assert_eq!(pooled.dims(), &[3, 16]);
    let loss = slow.loss(&inputs, &z, &eps_t, &tau).unwrap();
    let vars = slow_vars(&vm);
    assert!(
        vars.iter().any(|(n, _)| n.starts_with("slow.mean.")),
        "no chunk head"
    );
    // Only the force-token type embedding (no force tokens here) is left out of training.
    assert_eq!(hire_isr::nn::named_vars(&vm).len(), vars.len() + 1);
    let missing = crate::common::train::vars_without_grad(&loss, &vars).unwrap();
    assert!(missing.is_empty(), "no gradient: {missing:?}");
}

#[test]
fn a_negative_or_non_finite_residual_scale_is_refused_naming_the_key() {
    for bad in [-1.0, f64::NAN] {
        let mut parts = tiny_parts();
        let r = parts.get_mut("reasoner").unwrap();
        r.params
            .insert("residual_scale".into(), toml::Value::Float(bad));
        let Err(err) = configs(&parts, 3) else {
            panic!("residual_scale = {bad} was accepted");
        };
        let err = err.to_string();
        assert!(err.contains("residual_scale"), "{err}");
    }
}

#[test]
fn autoencoder_reconstruction_improves_on_a_tiny_set() {
    let (tcfg, _) = configs(&tiny_parts(), 5).unwrap();
    let (eps, logs, items) = tiny_data();
    let st = tokenizer_stats(&eps, &items, tcfg.chunk);
    let (vm, tok) = build_tokenizer(&tcfg, &Device::Cpu).unwrap();
    let vars = hire_isr::nn::named_vars(&vm);
    let (a, w, y) = tokenizer_batch(&eps, &logs, &items, &tcfg, &st, &Device::Cpu).unwrap();
    let rec = |t: &Tokenizer| t.loss(&a, &w, &y).unwrap().1.to_scalar::<f32>().unwrap();
    let before = rec(&tok);
    let sched = Schedule {
        steps: 80,
        lr: 3e-3,
        warmup: 0,
        weight_decay: 0.0,
        grad_clip: 1.0,
        seed: 0,
        progress: false,
    };
    let mut stepper = sched.stepper(&vars).unwrap();
    let losses: Vec<f32> = (0..sched.steps)
        .map(|_| {
            let l = tok.loss(&a, &w, &y).unwrap().0;
            stepper.apply(&l, "ae").unwrap().loss
        })
        .collect();
    assert_eq!(losses.len(), 80);
    let after = rec(&tok);
    assert!(
        after < 0.5 * before,
        "reconstruction MSE {before} → {after}"
    );
}

fn obs_at(t: f64) -> Observation {
    let ep = episode(0);
    let k = ((t / 0.2).round() as usize).min(ep.reasoner.len() - 1);
    ep.reasoner[k].obs.clone()
}

#[test]
fn train_save_load_gives_identical_outputs_resumes_and_rejects_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    let eps = episodes();
    let p = tiny_parts();
    let log = train(&p, &budget(6), 7, &eps, dir.path(), false).unwrap();
    assert_eq!((log.fast.len(), log.slow.len()), (3, 3));
    for f in [
        "tokenizer.safetensors",
        "tokenizer.toml",
        "slow.safetensors",
        "slow.toml",
    ] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
    let meta = ckpt::read_meta::<LatentPolicyConfig, LatentStats>(dir.path(), SLOW, SLOW_FORMAT)
        .unwrap()
        .unwrap();
    assert_eq!(meta.step, 3);
    // Two loads give the same decisions and the same fast commands.
    let run = || {
        let (mut r, mut e) = load(&p, 11, None, dir.path()).unwrap();
        let log = eps[0].wrench_log();
        let obs = obs_at(1.2);
        let out = r.reason(&obs, &log).unwrap();
        e.begin(
            &ContactEntry {
                t: Instant::ZERO,
                tcp_pose: obs.tcp_pose,
                trace: vec![],
            },
            &Cce::default(),
        )
        .unwrap();
        let state = RobotState::at_rest(obs.t, obs.tcp_pose);
        let entry = ContactEntry {
            t: Instant::ZERO,
            tcp_pose: obs.tcp_pose,
            trace: vec![],
        };
        let mut cmds = Vec::new();
        for k in 0..5 {
            let input = ExecutorInput {
                t: obs.t + std::time::Duration::from_millis(20 * k),
                wrist: None,
                state: &state,
                log: &log,
                entry: &entry,
                cce: &out.cce,
                chunk: Some(&out.chunk),
            };
            cmds.push(e.step(&input).unwrap().command);
        }
        (out, cmds)
    };
    let (o1, c1) = run();
    let (o2, c2) = run();
    assert_eq!(o1, o2);
    assert_eq!(c1, c2);
    assert_eq!(o1.chunk.actions.len(), 10);
    assert_eq!(o1.cce.data.len(), 8 + 5 * 4);
    // The fast decoder moves the command within a chunk (one GRU step per tick).
    assert_ne!(c1[0], c1[4]);
    // Resume: a larger budget continues from the stored steps.
    let log = train(&p, &budget(10), 7, &eps, dir.path(), false).unwrap();
    assert_eq!((log.fast.len(), log.slow.len()), (2, 2));
    let meta = ckpt::read_meta::<LatentPolicyConfig, LatentStats>(dir.path(), SLOW, SLOW_FORMAT)
        .unwrap()
        .unwrap();
    assert_eq!(meta.step, 5);
    // A different network config is refused with the difference named.
    let mut other = tiny_parts();
    other.insert(
        "executor".into(),
        PartConfig::parse(
            "type = \"rdp-fast\"\nrate_hz = 50.0\ngru_hidden = 8\nencoder_hidden = 32",
        )
        .unwrap(),
    );
    let err = load(&other, 11, None, dir.path())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("does not match") && err.contains("gru_hidden"),
        "{err}"
    );
    // A corrupt weights file is refused with its path.
    std::fs::write(dir.path().join("slow.safetensors"), b"not a tensor file").unwrap();
    let err = load(&p, 11, None, dir.path()).err().unwrap().to_string();
    assert!(err.contains("slow.safetensors"), "{err}");
}

fn untrained(seed: u64) -> (RdpReasoner, RdpExecutor) {
    let (tcfg, scfg) = configs(&tiny_parts(), seed).unwrap();
    let (eps, _, items) = tiny_data();
    let st = tokenizer_stats(&eps, &items, tcfg.chunk);
    let (_, tok) = build_tokenizer(&tcfg, &Device::Cpu).unwrap();
    let (_, slow) = build_slow(&scfg, &Device::Cpu).unwrap();
    let ls = LatentStats {
        mean: vec![0.0; 4],
        std: vec![1.0; 4],
    };
    (
        RdpReasoner::new(slow, tok.clone(), st.clone(), ls, seed),
        RdpExecutor::new(tok, st),
    )
}

#[test]
fn untrained_policy_runs_through_the_runtime_within_limits() {
    let limits = Limits::default();
    let (r, e) = untrained(2);
    let mut policy = hire_core::Policy {
        name: "rdp".into(),
        reasoner: Box::new(r),
        executor: Some(hybrid_parts(Box::new(e))),
        controller: Box::new(
            hire_ime::SelectionHybrid::new(
                hire_ime::SelectionHybridParams::default(),
                limits.clone(),
            )
            .unwrap(),
        ),
        arbiter: Box::new(hire_ime::AlwaysBoth),
    };
    let mut backend = spring_wall(&limits);
    let mut rt = hire_robot::RuntimeConfig {
        limits: limits.clone(),
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = 1.0;
    let rec = hire_robot::run_episode(&mut policy, &mut backend, &rt, 0).unwrap();
    assert!(backend.sent >= 990, "{} commands", backend.sent);
    assert_eq!(backend.violations, 0);
    assert!(rec.holds.is_empty(), "{:?}", rec.holds);
    assert!(rec.telemetry.reasoner_decisions >= 4);
    assert!(rec
        .telemetry
        .loops
        .get("executor")
        .is_some_and(|l| l.count >= 45));
    assert!(rec.telemetry.max_pose_step_m <= limits.linear_speed_cap() * 1e-3 + 1e-9);
}

#[test]
fn nan_weights_and_bad_context_give_a_finite_hold() {
    let (_, mut e) = untrained(4);
    let pose = pose_at(0.0);
    let state = RobotState::at_rest(Instant::ZERO, pose);
    let log = WrenchLog::default();
    let entry = ContactEntry {
        t: Instant::ZERO,
        tcp_pose: pose,
        trace: vec![],
    };
    let finite = |c: &ExecutorCommand| match c {
        ExecutorCommand::Hybrid(h) => {
            h.pose_target
                .translation
                .vector
                .iter()
                .all(|x| x.is_finite())
                && h.gripper.is_finite()
        }
        ExecutorCommand::Manifold(_) => false,
    };
    // A context of the wrong length or with NaN: hold at the measured pose.
    for cce in [
        Cce {
            t: Instant::ZERO,
            data: vec![1.0; 3],
        },
        Cce {
            t: Instant::ZERO,
            data: vec![f32::NAN; 28],
        },
    ] {
        let input = ExecutorInput {
            t: Instant::ZERO,
            wrist: None,
            state: &state,
            log: &log,
            entry: &entry,
            cce: &cce,
            chunk: None,
        };
        let out = e.step(&input).unwrap();
        assert_eq!(
            out.command,
            ExecutorCommand::Hybrid(HybridCommand::motion(pose, 1.0))
        );
    }
    // NaN weights: the decoder's output is not finite, the command still is.
    let (tcfg, _) = configs(&tiny_parts(), 4).unwrap();
    let (vm, tok) = build_tokenizer(&tcfg, &Device::Cpu).unwrap();
    for (_, v) in hire_isr::nn::named_vars(&vm) {
        v.set(&(v.as_tensor().ones_like().unwrap() * f64::NAN).unwrap())
            .unwrap();
    }
    let (_, good) = untrained(4);
    let st = good.stats.clone();
    let mut bad = RdpExecutor::new(tok, st);
    let mut data = vec![0.4, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0, 1.0];
    data.extend([0.1f32; 20]);
    let cce = Cce {
        t: Instant::ZERO,
        data,
    };
    let input = ExecutorInput {
        t: Instant::ZERO,
        wrist: None,
        state: &state,
        log: &log,
        entry: &entry,
        cce: &cce,
        chunk: None,
    };
    let out = bad.step(&input).unwrap();
    assert!(finite(&out.command));
    assert_eq!(
        out.command,
        ExecutorCommand::Hybrid(HybridCommand::motion(pose, 1.0))
    );
}

#[test]
fn resumed_training_equals_uninterrupted_training() {
    let (tcfg, _) = configs(&tiny_parts(), 9).unwrap();
    let (eps, logs, items) = tiny_data();
    let sched = Schedule::fast(&budget(12), 6, 1, false);
    let weights = |vm: &VarMap| -> Vec<Vec<f32>> {
        hire_isr::nn::named_vars(vm)
            .iter()
            .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    };
    let train_in =
        |dir: &Path, fail_at: Option<usize>| -> (Result<(TokenizerStats, Vec<f32>)>, VarMap) {
            let (vm, tok) = build_tokenizer(&tcfg, &Device::Cpu).unwrap();
            let vars = hire_isr::nn::named_vars(&vm);
            let r = fit(
                dir,
                TOK,
                TOK_FORMAT,
                &tcfg,
                || tokenizer_stats(&eps, &items, tcfg.chunk),
                &vars,
                &sched,
                |st, step, rng| {
                    if Some(step) == fail_at {
                        return Err(Error::invalid("test", "simulated crash"));
                    }
                    let pick: Vec<(usize, usize)> = (0..4)
                        .map(|_| items[rng.random_range(0..items.len())])
                        .collect();
                    let (a, w, y) = tokenizer_batch(&eps, &logs, &pick, &tcfg, st, &Device::Cpu)?;
                    Ok(tok.loss(&a, &w, &y)?.0)
                },
            );
            (r, vm)
        };
    let a = tempfile::tempdir().unwrap();
    let (ra, vma) = train_in(a.path(), None);
    ra.unwrap();
    let b = tempfile::tempdir().unwrap();
    let (rb, _) = train_in(b.path(), Some(4));
    assert!(rb.is_err());
    let meta = ckpt::read_meta::<TokenizerConfig, TokenizerStats>(b.path(), TOK, TOK_FORMAT)
        .unwrap()
        .unwrap();
    assert_eq!(meta.step, 4);
    let (rb, vmb) = train_in(b.path(), None);
    rb.unwrap();
    assert_eq!(weights(&vma), weights(&vmb));
}
