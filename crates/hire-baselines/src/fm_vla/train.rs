//! Training: VAE pretraining, then the policy with the VAE frozen; checkpoints and resume.

use super::*;

pub(super) fn vae_noise(
    rng: &mut ChaCha8Rng,
    n: usize,
    z: usize,
    device: &Device,
) -> Result<Tensor> {
    let v: Vec<f32> = (0..n * z)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    Ok(Tensor::from_vec(v, (n, z), device)?)
}

/// One VAE pretraining step's loss on samples `idx` (noise from `rng`).
pub fn vae_step_loss(
    model: &FmVlaModel,
    data: &FmVlaData,
    idx: &[usize],
    resampler: &dyn Resampler,
    rng: &mut ChaCha8Rng,
) -> Result<VaeLosses> {
    let cfg = &model.cfg;
    let batch = data
        .isr()
        .batch(idx, &cfg.isr, resampler, &model.norm, &model.device)?;
    let eps = vae_noise(
        rng,
        idx.len() * cfg.vae.segments,
        cfg.vae.latent,
        &model.device,
    )?;
    model.vae.loss(&batch.history, &model.norm, &eps)
}

/// Train an FM-VLA model: VAE pretraining, then the policy, `steps` optimizer steps in all
/// (split by `vae_share`), checkpointing into `dir` and resuming from a checkpoint there.
pub fn train_fm_vla(
    cfg: &FmVlaConfig,
    episodes: &[Episode],
    budget: &crate::method::Budget,
    steps: usize,
    seed: u64,
    progress: bool,
    dir: &Path,
) -> Result<FmVlaModel> {
    let device = Device::Cpu;
    let data = FmVlaData::new(episodes)?;
    let (model, mut prog) = if dir.join(CONFIG_FILE).exists() {
        let (m, meta) = FmVlaModel::load(dir, Some(cfg), &device)?;
        (m, meta.progress)
    } else {
        let norm = data.isr().stats(&cfg.isr);
        (FmVlaModel::new(cfg, &norm, &device)?, BTreeMap::new())
    };
    let resampler = cfg.isr.build_resampler()?;
    let (vae_steps, policy_steps) = cfg.split_steps(steps);
    // Phase 1: VAE pretraining (reconstruct the force segments).
    let mut vcfg = train_config(budget, vae_steps, seed, progress);
    vcfg.warmup_steps = (vae_steps / 10).max(1);
    let mut vt = StepTrainer::new(model.vae_vars(), vcfg, "vae")?;
    let done = prog.get("vae").copied().unwrap_or(0);
    if done > 0 {
        vt.restore(&dir.join(optimizer_file("vae")), done)?;
    }
    let bar = vt.progress_bar("FM-VLA VAE");
    while !vt.done() {
        let mut rng = vt.rng();
        let idx = vt.batch_indices(&mut rng, data.isr().len());
        let l = vae_step_loss(&model, &data, &idx, resampler.as_ref(), &mut rng)?;
        vt.apply(&l.total)?;
        bar.set_message(format!("recon {:.4} kl {:.3}", l.recon, l.kl));
        bar.inc(1);
        if vt.checkpoint_due() {
            prog.insert("vae".into(), vt.step());
            model.save(dir, prog.clone(), &[("vae", &vt)])?;
        }
    }
    bar.finish_and_clear();
    prog.insert("vae".into(), vt.step());
    // Phase 2: the policy, with the VAE frozen.
    let pcfg = train_config(budget, policy_steps, seed, progress);
    let mut pt = StepTrainer::new(model.policy_vars(), pcfg, "policy")?;
    let done = prog.get("policy").copied().unwrap_or(0);
    if done > 0 {
        pt.restore(&dir.join(optimizer_file("policy")), done)?;
    }
    let bar = pt.progress_bar("FM-VLA policy");
    let k = cfg.state_history;
    while !pt.done() {
        let mut rng = pt.rng();
        let idx = pt.batch_indices(&mut rng, data.isr().len());
        let batch = data
            .isr()
            .batch(&idx, &cfg.isr, resampler.as_ref(), &model.norm, &device)?;
        let states = data.states(&idx, k, &device)?;
        let noise = flow_noise(&mut rng, idx.len(), &cfg.isr.expert, &device)?;
        let l = model.loss(&batch, &states, &noise)?;
        pt.apply(&l.total)?;
        bar.set_message(format!("flow {:.4}", l.flow));
        bar.inc(1);
        if pt.checkpoint_due() {
            prog.insert("policy".into(), pt.step());
            model.save(dir, prog.clone(), &[("policy", &pt)])?;
        }
    }
    bar.finish_and_clear();
    prog.insert("policy".into(), pt.step());
    model.save(dir, prog, &[("policy", &pt)])?;
    Ok(model)
}
