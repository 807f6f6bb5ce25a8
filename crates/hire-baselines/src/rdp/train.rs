//! Building, training (tokenizer, then the slow latent policy) and loading the networks.

use super::*;

pub(super) fn build_tokenizer(cfg: &TokenizerConfig, dev: &Device) -> Result<(VarMap, Tokenizer)> {
    let vm = VarMap::new();
    let net = Tokenizer::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, dev).pp("tok"))
        .ctx("build tokenizer")?;
    hire_isr::nn::seeded_init(&vm, cfg.seed).ctx("init tokenizer")?;
    Ok((vm, net))
}

pub(super) fn build_slow(cfg: &LatentPolicyConfig, dev: &Device) -> Result<(VarMap, LatentPolicy)> {
    let vm = VarMap::new();
    let net = LatentPolicy::new(
        cfg,
        VarBuilder::from_varmap(&vm, DType::F32, dev).pp("slow"),
    )
    .ctx("build latent policy")?;
    hire_isr::nn::seeded_init(&vm, cfg.seed ^ 0x51).ctx("init latent policy")?;
    Ok((vm, net))
}

/// The trainable variables of the slow policy (without the unused force-token embedding).
pub(super) fn slow_vars(vm: &VarMap) -> Vec<(String, Var)> {
    hire_isr::nn::named_vars(vm)
        .into_iter()
        .filter(|(n, _)| !net::unused_without_force_tokens(n))
        .collect()
}

pub(super) fn flow_noise(
    rng: &mut ChaCha8Rng,
    b: usize,
    l: usize,
    d: usize,
    dev: &Device,
) -> Result<(Tensor, Tensor)> {
    let eps: Vec<f32> = (0..b * l * d)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    let beta = Beta::new(1.5, 1.0).map_err(|e| Error::invalid("flow time", e.to_string()))?;
    let tau: Vec<f32> = (0..b)
        .map(|_| (beta.sample(rng) * 0.999 + 0.001) as f32)
        .collect();
    Ok((
        Tensor::from_vec(eps, (b, l, d), dev)?,
        Tensor::from_vec(tau, b, dev)?,
    ))
}

/// Train both networks on `episodes` (tokenizer first, then the slow policy on its latents),
/// checkpointing under `dir` and resuming from what is there.
pub fn train(
    parts: &BTreeMap<String, PartConfig>,
    budget: &crate::Budget,
    seed: u64,
    episodes: &[Episode],
    dir: &Path,
    progress: bool,
) -> Result<TrainLog> {
    let (tcfg, scfg) = configs(parts, seed)?;
    let dev = Device::Cpu;
    let items = index(episodes);
    if items.is_empty() {
        return Err(Error::invalid(
            "rdp data",
            "the demonstrations have no reasoner samples with a target chunk",
        ));
    }
    let logs: Vec<WrenchLog> = episodes.iter().map(|e| e.wrench_log()).collect();
    let (slow_steps, fast_steps) = budget.split();
    let bs = budget.batch_size.max(1);
    let pick = |rng: &mut ChaCha8Rng| -> Vec<(usize, usize)> {
        (0..bs)
            .map(|_| items[rng.random_range(0..items.len())])
            .collect()
    };
    // 1. The asymmetric tokenizer, as an autoencoder.
    let (_tvm, tok) = build_tokenizer(&tcfg, &dev)?;
    let tvars = hire_isr::nn::named_vars(&_tvm);
    let (tstats, fast) = fit(
        dir,
        TOK,
        TOK_FORMAT,
        &tcfg,
        || tokenizer_stats(episodes, &items, tcfg.chunk),
        &tvars,
        &Schedule::fast(budget, fast_steps, seed ^ 0x7a, progress),
        |st, _, rng| {
            let (a, w, y) = tokenizer_batch(episodes, &logs, &pick(rng), &tcfg, st, &dev)?;
            Ok(tok.loss(&a, &w, &y).ctx("tokenizer loss")?.0)
        },
    )?;
    // 2. Latents of every sample under the trained (frozen) encoder.
    let mut lat: Vec<f32> = Vec::with_capacity(items.len() * tcfg.latent_tokens * tcfg.latent_dim);
    for chunk in items.chunks(256) {
        let (a, _, _) = tokenizer_batch(episodes, &logs, chunk, &tcfg, &tstats, &dev)?;
        lat.extend(
            tok.encode(&a)
                .ctx("encode")?
                .flatten_all()?
                .to_vec1::<f32>()?,
        );
    }
    let d = tcfg.latent_dim;
    let l = tcfg.latent_tokens;
    let lstats_fresh = || {
        let n = (lat.len() / d).max(1) as f64;
        let mut mean = vec![0.0; d];
        let mut sq = vec![0.0; d];
        for row in lat.chunks(d) {
            for k in 0..d {
                mean[k] += row[k] as f64 / n;
                sq[k] += (row[k] as f64).powi(2) / n;
            }
        }
        let std = (0..d)
            .map(|k| (sq[k] - mean[k] * mean[k]).max(0.0).sqrt().max(1e-3))
            .collect();
        LatentStats { mean, std }
    };
    // 3. The slow latent policy.
    let (svm, slow) = build_slow(&scfg, &dev)?;
    let svars = slow_vars(&svm);
    let index_of: BTreeMap<(usize, usize), usize> =
        items.iter().enumerate().map(|(k, it)| (*it, k)).collect();
    let (_, slow_losses) = fit(
        dir,
        SLOW,
        SLOW_FORMAT,
        &scfg,
        lstats_fresh,
        &svars,
        &Schedule::slow(budget, slow_steps, seed ^ 0x5e, progress),
        |ls, _, rng| {
            let batch = pick(rng);
            let mut encs = Vec::with_capacity(batch.len());
            let mut z = Vec::with_capacity(batch.len() * l * d);
            for it in &batch {
                let s = &episodes[it.0].reasoner[it.1];
                encs.push(ObsEncoding::from_observation(&s.obs, &scfg.obs)?);
                let k = index_of[it];
                for (j, v) in lat[k * l * d..(k + 1) * l * d].iter().enumerate() {
                    let m = j % d;
                    z.push(((*v as f64 - ls.mean[m]) / ls.std[m]) as f32);
                }
            }
            let er: Vec<&ObsEncoding> = encs.iter().collect();
            let inputs = PrefixInputs::from_encodings(&er, &dev)?;
            let z = Tensor::from_vec(z, (batch.len(), l, d), &dev)?;
            let (eps, tau) = flow_noise(rng, batch.len(), l, d, &dev)?;
            slow.loss(&inputs, &z, &eps, &tau).ctx("latent flow loss")
        },
    )?;
    Ok(TrainLog {
        fast,
        slow: slow_losses,
    })
}

pub(super) fn load_tokenizer(
    dir: &Path,
    cfg: &TokenizerConfig,
) -> Result<(VarMap, Tokenizer, TokenizerStats)> {
    let dev = Device::Cpu;
    let meta = ckpt::read_meta::<TokenizerConfig, TokenizerStats>(dir, TOK, TOK_FORMAT)?
        .ok_or_else(|| {
            Error::checkpoint(dir.join(format!("{TOK}.toml")), "missing: train rdp first")
        })?;
    ckpt::check_config(&meta.config, cfg, &dir.join(format!("{TOK}.toml")))?;
    let (vm, tok) = build_tokenizer(cfg, &dev)?;
    ckpt::load_weights(dir, TOK, &hire_isr::nn::named_vars(&vm))?;
    Ok((vm, tok, meta.stats))
}

/// Load the trained networks: the slow reasoner and the fast executor.
pub fn load(
    parts: &BTreeMap<String, PartConfig>,
    seed: u64,
    train_seed: Option<u64>,
    dir: &Path,
) -> Result<(RdpReasoner, RdpExecutor)> {
    // The init seed is part of the stored config; it is the training seed, which the
    // checkpoint records (the evaluation seed only seeds the flow noise).
    let stored_seed = match train_seed {
        Some(s) => s,
        None => ckpt::read_meta::<TokenizerConfig, TokenizerStats>(dir, TOK, TOK_FORMAT)?
            .map(|m| m.config.seed)
            .unwrap_or(seed),
    };
    let (tcfg, scfg) = configs(parts, stored_seed)?;
    let (_tvm, tok, tstats) = load_tokenizer(dir, &tcfg)?;
    let meta = ckpt::read_meta::<LatentPolicyConfig, LatentStats>(dir, SLOW, SLOW_FORMAT)?
        .ok_or_else(|| {
            Error::checkpoint(dir.join(format!("{SLOW}.toml")), "missing: train rdp first")
        })?;
    ckpt::check_config(&meta.config, &scfg, &dir.join(format!("{SLOW}.toml")))?;
    let (svm, slow) = build_slow(&scfg, &Device::Cpu)?;
    ckpt::load_weights(dir, SLOW, &slow_vars(&svm))?;
    let reasoner = RdpReasoner::new(slow, tok.clone(), tstats.clone(), meta.stats, seed);
    let executor = RdpExecutor::new(tok, tstats);
    Ok((reasoner, executor))
}
