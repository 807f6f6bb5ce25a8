//! Tests of `rdp`, and the fixtures shared with `force_policy`'s tests: tiny press-down
//! episodes (8 × 8 views, a 3 N contact between 1.0 and 2.5 s) and a backend wrapper that
//! checks every command against the limits.

use super::*;
use crate::method::Budget;
use hire_core::dataset::{ContactInterval, EpisodeMeta, ExecutorSample, ReasonerSample};
use hire_core::{
    Action, ActionChunk, BackendCommand, Frame, Image, Limits, RobotState, Twist, Wrench,
    WrenchSample,
};
use hire_robot::backend::{ClockKind, ControlMode, RobotBackend};

/// TCP height (m) of the fixture trajectory at time `t` (s): down at 2 cm/s, 1.5 s in contact
/// at 3 cm, then up.
fn z_at(t: f64) -> f64 {
    if t < 1.0 {
        0.05 - 0.02 * t
    } else if t < 2.5 {
        0.03
    } else {
        0.03 + 0.02 * (t - 2.5)
    }
}

fn pose_at(t: f64) -> Pose {
    Isometry3::from_parts(
        Translation3::new(0.4, 0.0, z_at(t)),
        UnitQuaternion::identity(),
    )
}

fn fz_at(t: f64, seed: u64) -> f64 {
    let noise = 0.05 * ((t * 37.0 + seed as f64).sin());
    let f = if (1.0..2.5).contains(&t) {
        3.0 * ((t - 1.0) / 0.2).min(1.0)
    } else {
        0.0
    };
    f + noise
}

fn view(name: &str, t: f64) -> Image {
    let mut img = Image::zeros(name, 8, 8, 2);
    for (i, v) in img.data.iter_mut().enumerate() {
        *v = ((i % 13) as f32 / 13.0) * z_at(t) as f32 * 10.0;
    }
    img
}

/// One tiny press-down episode (seeded noise on the wrench).
pub(crate) fn episode(seed: u64) -> Episode {
    let wrench: Vec<WrenchSample> = (0..300)
        .map(|k| {
            let t = k as f64 * 0.01;
            WrenchSample {
                t: Instant::from_secs_f64(t),
                wrench: Wrench::new(
                    Frame::Tcp,
                    Vector3::new(0.0, 0.0, fz_at(t, seed)),
                    Vector3::zeros(),
                ),
            }
        })
        .collect();
    let state_at = |t: f64| {
        let mut s = RobotState::at_rest(Instant::from_secs_f64(t), pose_at(t));
        s.wrench_tcp = Wrench::new(
            Frame::Tcp,
            Vector3::new(0.0, 0.0, fz_at(t, seed)),
            Vector3::zeros(),
        );
        s
    };
    let reasoner = (0..14)
        .map(|k| {
            let t = k as f64 * 0.2;
            let obs = Observation {
                t: Instant::from_secs_f64(t),
                views: vec![view("global", t), view("wrist", t)],
                instruction: "press the plate".into(),
                tcp_pose: pose_at(t),
                tcp_twist: Twist::zero(Frame::World),
                gripper: 1.0,
                wrench: state_at(t).wrench_tcp,
            };
            ReasonerSample {
                target: ActionChunk {
                    t0: obs.t,
                    dt: 0.1,
                    actions: (1..=10)
                        .map(|j| Action {
                            tcp_target: pose_at(t + 0.1 * j as f64),
                            gripper: 1.0,
                        })
                        .collect(),
                },
                obs,
                stage: "press".into(),
                decision: None,
                in_contact: (1.0..2.5).contains(&t),
            }
        })
        .collect();
    let frame = Isometry3::from_parts(
        Translation3::new(0.4, 0.0, 0.03),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.0, 0.0)),
    );
    let executor = (50..125)
        .map(|k| {
            let t = k as f64 * 0.02;
            ExecutorSample {
                state: state_at(t),
                wrist: None,
                expert: HybridCommand {
                    pose_target: pose_at(t + 0.02),
                    wrench_target: nalgebra::Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0),
                    force_axes: [false, false, true, false, false, false],
                    frame,
                    gripper: 1.0,
                },
                interval: 0,
            }
        })
        .collect();
    Episode {
        meta: EpisodeMeta {
            task: "latch".into(),
            seed,
            instruction: "press the plate".into(),
            stages: vec![],
            metrics: Default::default(),
            duration_s: 3.0,
        },
        wrench,
        reasoner,
        executor,
        intervals: vec![ContactInterval {
            start: Instant::from_secs_f64(1.0),
            end: Instant::from_secs_f64(2.5),
            entry: ContactEntry {
                t: Instant::from_secs_f64(1.0),
                tcp_pose: pose_at(1.0),
                trace: vec![],
            },
            manifold: "surface".into(),
            manifold_params: Default::default(),
        }],
    }
}

/// A few fixture episodes.
pub(crate) fn episodes() -> Vec<Episode> {
    (0..3).map(episode).collect()
}

/// Parts from `[policy.<key>]` TOML snippets.
pub(crate) fn parts(entries: &[(&str, &str)]) -> BTreeMap<String, PartConfig> {
    entries
        .iter()
        .map(|(k, text)| {
            (
                (*k).to_string(),
                PartConfig::parse(text).expect("part parses"),
            )
        })
        .collect()
}

/// A tiny budget.
pub(crate) fn budget(steps: usize) -> Budget {
    Budget {
        steps,
        batch_size: 4,
        learning_rate: 1e-3,
        weight_decay: 0.0,
        warmup_steps: 0,
        grad_clip: 1.0,
        executor_share: 0.5,
    }
}

/// A backend that checks every command against `limits` before passing it on.
pub(crate) struct Checked<B> {
    pub inner: B,
    pub limits: Limits,
    pub sent: usize,
    pub violations: usize,
}

impl<B: RobotBackend> RobotBackend for Checked<B> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn clock(&self) -> ClockKind {
        self.inner.clock()
    }
    fn reset(&mut self, seed: u64) -> hire_robot::Result<RobotState> {
        self.inner.reset(seed)
    }
    fn state(&mut self) -> hire_robot::Result<RobotState> {
        self.inner.state()
    }
    fn poll_wrench(&mut self) -> hire_robot::Result<Option<WrenchSample>> {
        self.inner.poll_wrench()
    }
    fn send(&mut self, cmd: &BackendCommand) -> hire_robot::Result<()> {
        self.sent += 1;
        let finite = cmd
            .pose_target
            .translation
            .vector
            .iter()
            .all(|x| x.is_finite());
        if !(finite && self.limits.admits(cmd)) {
            self.violations += 1;
        }
        self.inner.send(cmd)
    }
    fn set_mode(&mut self, mode: ControlMode) -> hire_robot::Result<()> {
        self.inner.set_mode(mode)
    }
    fn stop(&mut self) -> hire_robot::Result<()> {
        self.inner.stop()
    }
    fn render(&mut self, view: &str) -> hire_robot::Result<Option<Image>> {
        self.inner.render(view)
    }
    fn advance(&mut self, dt: f64) -> hire_robot::Result<()> {
        self.inner.advance(dt)
    }
}

/// A spring-wall world with 8 × 8 views, wrapped in [`Checked`].
pub(crate) fn spring_wall(limits: &Limits) -> Checked<impl RobotBackend> {
    use hire_robot::sim::double::{SpringWall, SpringWallConfig};
    let world = SpringWall::new(SpringWallConfig {
        image_px: 8,
        wall_z: 0.03,
        ..SpringWallConfig::default()
    });
    Checked {
        inner: hire_robot::sim::SimBackend::new(world, limits.clone()),
        limits: limits.clone(),
        sent: 0,
        violations: 0,
    }
}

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
    let missing = kit::vars_without_grad(&loss, &vars).unwrap();
    assert!(missing.is_empty(), "no gradient: {missing:?}");
}

#[test]
fn latent_policy_shapes_and_every_trained_parameter_gets_a_gradient() {
    let (_, scfg) = configs(&tiny_parts(), 3).unwrap();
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
    // Only the force-token type embedding (no force tokens here) is left out of training.
    assert_eq!(hire_isr::nn::named_vars(&vm).len(), vars.len() + 1);
    let missing = kit::vars_without_grad(&loss, &vars).unwrap();
    assert!(missing.is_empty(), "no gradient: {missing:?}");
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
    let mut opt = AdamW::new(vars.clone(), 0.0).unwrap();
    let sched = Schedule {
        steps: 80,
        lr: 3e-3,
        warmup: 0,
        weight_decay: 0.0,
        grad_clip: 1.0,
        seed: 0,
        progress: false,
    };
    let losses = kit::run(
        "ae",
        &vars,
        &mut opt,
        0,
        &sched,
        |_, _| Ok(tok.loss(&a, &w, &y)?.0),
        |_, _| Ok(()),
    )
    .unwrap();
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
    let meta = kit::read_meta::<LatentPolicyConfig, LatentStats>(dir.path(), SLOW, SLOW_FORMAT)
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
    let meta = kit::read_meta::<LatentPolicyConfig, LatentStats>(dir.path(), SLOW, SLOW_FORMAT)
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
fn step_split_follows_the_executor_share() {
    assert_eq!(split_steps(100, 0.3), (70, 30));
    assert_eq!(split_steps(1, 0.3), (1, 1));
    assert_eq!(split_steps(10, 0.0), (10, 1));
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
    let meta = kit::read_meta::<TokenizerConfig, TokenizerStats>(b.path(), TOK, TOK_FORMAT)
        .unwrap()
        .unwrap();
    assert_eq!(meta.step, 4);
    let (rb, vmb) = train_in(b.path(), None);
    rb.unwrap();
    assert_eq!(weights(&vma), weights(&vmb));
}
