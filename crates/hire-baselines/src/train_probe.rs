//! A deterministic training probe (ignored; run by hand): trains HIRE's ISR and IME and the
//! `fm-vla`, `forcevla`, `rdp` and `force-policy` baselines for a few steps on tiny sizes with
//! fixed seeds, and prints the per-step losses and a hash of every saved checkpoint tensor.
//! Two builds train bit-identically when their outputs are equal.
//!
//! `cargo test -p hire-baselines --lib train_probe -- --ignored --nocapture --test-threads 1`

use crate::common::fixtures::{episodes, parts};
use crate::method::{Budget, MethodPlugin, TrainRequest};
use candle_core::Device;
use hire_core::hash::fnv1a;
use hire_core::Limits;
use std::path::Path;

/// FNV-1a over every tensor of every `*.safetensors` under `dir` (sorted by path, then name),
/// as f32 bits, plus the names and shapes.
fn tensors_hash(dir: &Path) -> (u64, usize) {
    tensors_hash_of(dir, |_| true)
}

/// [`tensors_hash`] over the files `keep` accepts.
fn tensors_hash_of(dir: &Path, keep: impl Fn(&Path) -> bool) -> (u64, usize) {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "safetensors") && keep(&p) {
                files.push(p);
            }
        }
    }
    files.sort();
    let mut bytes = Vec::new();
    let mut n = 0;
    for f in &files {
        let map = candle_core::safetensors::load(f, &Device::Cpu).unwrap();
        let mut names: Vec<&String> = map.keys().collect();
        names.sort();
        for k in names {
            let t = &map[k];
            bytes.extend_from_slice(k.as_bytes());
            bytes.extend_from_slice(format!("{:?}", t.dims()).as_bytes());
            let v: Vec<f32> = t
                .to_dtype(candle_core::DType::F32)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            for x in v {
                bytes.extend_from_slice(&x.to_bits().to_le_bytes());
            }
            n += 1;
        }
    }
    (fnv1a(&bytes), n)
}

fn losses_line(name: &str, losses: &[f32]) {
    let bits: Vec<u8> = losses
        .iter()
        .flat_map(|l| l.to_bits().to_le_bytes())
        .collect();
    println!(
        "PROBE {name} losses n={} hash={:016x} first={:?} last={:?}",
        losses.len(),
        fnv1a(&bits),
        losses.first(),
        losses.last()
    );
}

fn ckpt_line(name: &str, dir: &Path) {
    let (h, n) = tensors_hash(dir);
    println!("PROBE {name} checkpoint tensors={n} hash={h:016x}");
}

const BACKBONE: &str = "width = 16\nlayers = 1\nheads = 2\nimage_size = 8\npatch = 4\n\
                        max_words = 4\nvocab = 64\nchunk = 10\nflow_steps = 3\nexpert_layers = 1\n";

fn budget(steps: usize, share: f64) -> Budget {
    Budget {
        steps,
        batch_size: 4,
        learning_rate: 1e-3,
        weight_decay: 1e-2,
        warmup_steps: 3,
        grad_clip: 0.5,
        executor_share: share,
    }
}

fn baseline(name: &str, entries: &[(&str, &str)], steps: usize, share: f64) {
    let ps = parts(entries);
    let method = (MethodPlugin::find(&ps["reasoner"]).unwrap().build)(&ps["reasoner"]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let eps = episodes();
    let limits = Limits::default();
    method
        .train(&TrainRequest {
            task: "latch",
            parts: &ps,
            manifold: None,
            limits: &limits,
            budget: budget(steps, share),
            seed: 11,
            episodes: &eps,
            dir: dir.path(),
            progress: false,
        })
        .unwrap();
    ckpt_line(name, dir.path());
}

#[test]
#[ignore = "a probe: prints hashes to compare between builds"]
fn train_probe_isr() {
    // HIRE's ISR (the trainer every ISR-backbone baseline also uses), with a resume midway.
    {
        let eps = episodes();
        let mut cfg = hire_isr::IsrConfig::tiny();
        cfg.obs.image_size = 8;
        cfg.obs.channels = 2;
        cfg.obs.patch = 4;
        let data = hire_isr::IsrDataset::new(eps.clone());
        let norm = data.stats(&cfg);
        let tcfg = hire_isr::TrainConfig {
            steps: 30,
            batch_size: 4,
            lr: 1e-3,
            warmup_steps: 4,
            grad_clip: 0.5,
            seed: 5,
            checkpoint_every: 10,
            progress: false,
            ..hire_isr::TrainConfig::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let model = hire_isr::IsrModel::new(&cfg, &norm, &Device::Cpu).unwrap();
        let mut t = hire_isr::Trainer::new(model, tcfg.clone()).unwrap();
        let first = t.train(&data, Some(dir.path())).unwrap();
        let losses: Vec<f32> = first.iter().map(|l| l.loss).collect();
        losses_line("isr", &losses);
        let gn: Vec<f32> = first.iter().map(|l| l.grad_norm as f32).collect();
        losses_line("isr-gradnorm", &gn);
        ckpt_line("isr", dir.path());
        let more = hire_isr::TrainConfig { steps: 40, ..tcfg };
        let mut r =
            hire_isr::Trainer::resume(dir.path(), Some(&cfg), Some(more), &Device::Cpu).unwrap();
        let rest: Vec<f32> = r
            .train(&data, Some(dir.path()))
            .unwrap()
            .iter()
            .map(|l| l.loss)
            .collect();
        losses_line("isr-resumed", &rest);
        ckpt_line("isr-resumed", dir.path());
    }
}

#[test]
#[ignore = "a probe: prints hashes to compare between builds"]
fn train_probe_ime() {
    {
        let eps = episodes();
        let cfg = hire_ime::network::ImeNetConfig::tiny();
        let manifold = |iv: &hire_core::dataset::ContactInterval| {
            hire_ime::Cartesian::from_entry(
                &iv.entry,
                &hire_ime::manifolds::CartesianParams::default(),
            )
            .map(|m| Box::new(m) as Box<dyn hire_core::InteractionManifold>)
            .map_err(hire_core::Error::from)
        };
        let ds = hire_ime::network::dataset::ImeDataset::from_episodes(
            &cfg,
            &eps,
            &manifold,
            &|ep: &hire_core::dataset::Episode, _| vec![(ep.meta.seed % 2) as f32; 6],
        )
        .unwrap();
        let tcfg = hire_ime::network::ImeTrainConfig {
            steps: 30,
            batch_size: 8,
            lr: 3e-3,
            warmup: 4,
            weight_decay: 1e-3,
            grad_clip: 0.5,
            seed: 9,
            checkpoint_every: 10,
            ..hire_ime::network::ImeTrainConfig::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let half = hire_ime::network::ImeTrainConfig {
            steps: 20,
            ..tcfg.clone()
        };
        let a = hire_ime::network::train::train_ime(&ds, &half, Some(dir.path()), false).unwrap();
        losses_line("ime", &a.losses);
        ckpt_line("ime", dir.path());
        // The weights alone (before the kit, IME checkpoints held no optimizer moments).
        let (h, n) = tensors_hash_of(dir.path(), |p| p.ends_with("ime.safetensors"));
        println!("PROBE ime weights tensors={n} hash={h:016x}");
        let b = hire_ime::network::train::train_ime(&ds, &tcfg, Some(dir.path()), false).unwrap();
        losses_line("ime-resumed", &b.losses);
        ckpt_line("ime-resumed", dir.path());
    }
}

#[test]
#[ignore = "a probe: prints hashes to compare between builds"]
fn train_probe_fm_vla() {
    let fm = format!(
        "type = \"fm-vla\"\n{BACKBONE}history_s = 4.0\nvae_latent = 4\nmemory_tokens = 4\n\
         state_history = 3\nvae_pretrain_share = 0.2\nvae_hidden = 16\nvae_kl_weight = 0.01"
    );
    baseline("fm-vla", &[("reasoner", &fm)], 30, 0.0);
}

#[test]
#[ignore = "a probe: prints hashes to compare between builds"]
fn train_probe_forcevla() {
    let fv = format!(
        "type = \"forcevla\"\n{BACKBONE}experts = 2\ntop_k = 1\nexpert_ffn_mult = 2\n\
         balance_weight = 0.01"
    );
    baseline("forcevla", &[("reasoner", &fv)], 20, 0.0);
}

#[test]
#[ignore = "a probe: prints hashes to compare between builds"]
fn train_probe_ta_vla() {
    let ta = format!(
        "type = \"ta-vla\"\n{BACKBONE}history_frames = 10\nhistory_s = 2.0\n\
         projector_hidden = 16\nfuture_wrench = true\nfuture_weight = 0.1\nfuture_frames = 5\n\
         future_hidden = 16"
    );
    baseline("ta-vla", &[("reasoner", &ta)], 20, 0.0);
}

#[test]
#[ignore = "a probe: prints hashes to compare between builds"]
fn train_probe_rdp() {
    let rdp = format!("type = \"rdp-slow\"\n{BACKBONE}latent_tokens = 5\nlatent_dim = 4");
    baseline(
        "rdp",
        &[
            ("reasoner", &rdp),
            (
                "executor",
                "type = \"rdp-fast\"\nrate_hz = 50.0\ngru_hidden = 16\nencoder_hidden = 32",
            ),
        ],
        40,
        0.5,
    );
}

#[test]
#[ignore = "a probe: prints hashes to compare between builds"]
fn train_probe_force_policy() {
    let fp = format!("type = \"force-policy-global\"\n{BACKBONE}");
    baseline(
        "force-policy",
        &[
            ("reasoner", &fp),
            (
                "executor",
                "type = \"force-policy-local\"\nrate_hz = 50.0\nhistory_s = 2.0\n\
                 history_hz = 10.0\nnormalization = \"min-max\"\nframe = \"tcp\"\nchunk = 5\n\
                 gru_hidden = 16\nhead_hidden = 32",
            ),
        ],
        40,
        0.5,
    );
}
