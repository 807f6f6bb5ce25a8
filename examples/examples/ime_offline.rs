//! How far a trained IME's commands land from the expert's on demonstrations, teacher-forced
//! (the demo's own states and wrenches feed `H^E`): per contact interval, the mean predicted
//! and target reference wrench along the task normal (N, task frame) and the progress error
//! (rad or m), over the first 0.2 s after onset and over the whole interval, and when the
//! executor first asked for release (with the release head) against the interval's length.
//!
//! `cargo run --release -p hire-examples --example ime_offline -- <method> <task> <checkpoint> <demo-dir> [ablation] [episodes]`
//!
//! Every executor tick is given the newest wrist view recorded at or before it (demos store
//! one view every few ticks), as the runtime gives a view on every tick.
//!
//! Probes: `IME_OFFLINE_WRENCH_SCALE=k` scales the sensed wrench the network sees (does the
//! reference copy the measured force?); `IME_OFFLINE_ZERO_CCE=1` gives it a zero CCE;
//! `IME_OFFLINE_CCE_SHIFT=k` gives interval `j` of episode `e` the CCE of episode `e + k`'s
//! first interval (is the CCE read as a task context or as an episode key?);
//! `IME_OFFLINE_TICKS=1` prints every tick (time since onset, W_n and ρ − ρ_entry predicted
//! and target, the sensed force); `IME_OFFLINE_NO_IMAGE=1` gives it no wrist view; `IME_OFFLINE_CCE_DELAY=d` computes the CCE
//! as if the episode had waited `d` s in free space at its start
//! (`hire_bench::perturb::delayed_start`, as IME training does for `cce_delays_s`).

use anyhow::{Context, Result};
use hire_bench::config::Experiment;
use hire_core::{ExecutorCommand, ExecutorInput};
use hire_ime::network::targets::extract_target;

/// A numeric probe setting from the environment, `default` when unset.
fn env_num<T: std::str::FromStr>(name: &str, default: T) -> Result<T>
where
    T::Err: std::error::Error + Send + Sync + 'static,
{
    match std::env::var(name) {
        Ok(v) => v.parse().with_context(|| format!("{name} = {v:?}")),
        Err(_) => Ok(default),
    }
}

/// Whether the probe flag `name` is set to `1`.
fn env_flag(name: &str) -> bool {
    std::env::var(name).is_ok_and(|v| v == "1")
}

fn main() -> Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() >= 5,
        "usage: ime_offline <method> <task> <checkpoint> <demo-dir> [ablation] [episodes]"
    );
    hire_bench::link_plugins();
    let exp = Experiment::new("configs");
    let ablation = a.get(5).map(|s| s.as_str()).filter(|s| *s != "none");
    let cfg = exp.method(&a[1], ablation)?;
    let wrench_scale: f64 = env_num("IME_OFFLINE_WRENCH_SCALE", 1.0)?;
    let zero_cce = env_flag("IME_OFFLINE_ZERO_CCE");
    let cce_shift: usize = env_num("IME_OFFLINE_CCE_SHIFT", 0)?;
    let ticks = env_flag("IME_OFFLINE_TICKS");
    let no_image = env_flag("IME_OFFLINE_NO_IMAGE");
    let delay: f64 = env_num("IME_OFFLINE_CCE_DELAY", 0.0)?;
    let n_eps: usize = a.get(6).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let mut policy =
        hire_bench::sim_pipeline::load_policy(&cfg, &a[2], 0, std::path::Path::new(&a[3]))?;
    let mut parts = policy
        .executor
        .take()
        .context("the method has no executor")?;
    let net_meta =
        hire_ime::network::checkpoint::read_meta(&std::path::Path::new(&a[3]).join("ime"))?;
    let parts_cfg = &net_meta.net;
    let (_, eps) = hire_sim::dataset::read_dataset(std::path::Path::new(&a[4]))
        .with_context(|| format!("demos {}", a[4]))?;
    println!("episode interval | ticks | W_n pred / target, first 0.2 s (N) | W_n pred / target, all (N) | |Δρ| mean | first release request (time since onset) of the interval's length");
    for (e, ep) in eps.iter().take(n_eps).enumerate() {
        let log = ep.wrench_log();
        for (j, iv) in ep.intervals.iter().enumerate() {
            let (src, src_iv) = if cce_shift > 0 {
                let k = (e + cce_shift) % eps.len();
                (&eps[k], &eps[k].intervals[0])
            } else {
                (ep, iv)
            };
            let Some(sample) = src.reasoner.iter().rev().find(|s| s.obs.t <= src_iv.start) else {
                continue;
            };
            policy.reasoner.reset();
            let (obs, wlog) = hire_bench::perturb::delayed_start(
                &sample.obs,
                &src.wrench_log(),
                delay,
                src.intervals.first().map(|iv| iv.start),
            );
            let mut cce = policy.reasoner.reason(&obs, &wlog)?.cce;
            if zero_cce {
                cce.data.iter_mut().for_each(|x| *x = 0.0);
            }
            let manifold = (parts.manifold)(&iv.entry)?;
            let rho_entry = manifold.chart(&iv.entry.tcp_pose).0;
            parts.executor.begin(&iv.entry, &cce)?;
            let mut wrist = None;
            let (mut early, mut all, mut drho) = (Vec::new(), Vec::new(), Vec::new());
            let mut released_at: Option<f64> = None;
            for s in ep.executor.iter().filter(|s| s.interval == j) {
                if s.wrist.is_some() && !no_image {
                    wrist = s.wrist.clone();
                }
                let mut state = s.state.clone();
                state.wrench_tcp = hire_core::Wrench::from_vector(
                    state.wrench_tcp.frame,
                    state.wrench_tcp.as_vector() * wrench_scale,
                );
                let input = ExecutorInput {
                    t: s.state.t,
                    wrist: wrist.as_ref(),
                    state: &state,
                    log: &log,
                    entry: &iv.entry,
                    cce: &cce,
                    chunk: None,
                };
                let out = parts.executor.step(&input)?;
                let since = s.state.t.as_secs_f64() - iv.start.as_secs_f64();
                if out.request_release && released_at.is_none() {
                    released_at = Some(since);
                }
                let ExecutorCommand::Manifold(c) = out.command else {
                    continue;
                };
                let origin = hire_ime::network::targets::rho_origin(
                    parts_cfg,
                    manifold.as_ref(),
                    rho_entry,
                    &s.state.tcp_pose,
                );
                let tgt = extract_target(&s.expert, manifold.as_ref(), origin);
                let pair = (c.w_ref[2], tgt.w_ref[2]);
                if ticks {
                    let f = s.state.wrench_tcp.force();
                    println!(
                        "  t+{:.2} W_n {:.2}/{:.2} rho {:.3}/{:.3} S_n {}/{} f=({:.1},{:.1},{:.1}){}",
                        since,
                        c.w_ref[2],
                        tgt.w_ref[2],
                        c.rho - rho_entry,
                        origin + tgt.rho_rel - rho_entry,
                        c.s[2] as u8,
                        tgt.s[2] as u8,
                        f.x,
                        f.y,
                        f.z,
                        if out.request_release { " release" } else { "" }
                    );
                }
                if s.state.t.as_secs_f64() - iv.start.as_secs_f64() < 0.2 {
                    early.push(pair);
                }
                all.push(pair);
                drho.push((c.rho - (origin + tgt.rho_rel)).abs());
            }
            let mean = |v: &[(f64, f64)], k: usize| {
                v.iter()
                    .map(|p| if k == 0 { p.0 } else { p.1 })
                    .sum::<f64>()
                    / v.len().max(1) as f64
            };
            let norm = cce.data.iter().map(|x| x * x).sum::<f32>().sqrt();
            println!(
                "{e} {j} | cce {norm:.2} | {} | {:.2} / {:.2} | {:.2} / {:.2} | {:.4} | release asked at {} of {:.2} s",
                all.len(),
                mean(&early, 0),
                mean(&early, 1),
                mean(&all, 0),
                mean(&all, 1),
                drho.iter().sum::<f64>() / drho.len().max(1) as f64,
                released_at.map_or("never".to_string(), |t| format!("{t:.2} s")),
                iv.end.as_secs_f64() - iv.start.as_secs_f64()
            );
        }
    }
    Ok(())
}
