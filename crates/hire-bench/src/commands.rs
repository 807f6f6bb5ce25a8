//! The subcommands of `hire-bench`, one function each: parsed arguments in, the work done
//! through the library, a summary printed. `main.rs` holds the command line itself and
//! dispatches here.

use crate::{
    expand_ablations, expand_methods, expand_tasks, load_profile, out_dir, runner_for, seed_of,
    Global, MatrixArgs, One, RunnerKind,
};
use anyhow::{bail, Context, Result};
use hire_bench::cell::Cell;
use hire_bench::config::{Experiment, TASKS};
use hire_bench::matrix::{self, MatrixOptions, Plan, ShardSpec};
use hire_bench::pipeline;
use hire_bench::synthetic::SyntheticRunner;
use std::path::PathBuf;

/// `demos`: generate (or find cached) demonstrations for the tasks, optionally recorded.
pub(crate) fn demos(
    g: &Global,
    exp: &Experiment,
    tasks: &[String],
    record: Option<&std::path::Path>,
) -> Result<()> {
    hire_bench::interop::cli::check_record(record)?;
    let p = load_profile(g, exp)?;
    let tasks = if tasks.is_empty() {
        expand_tasks(&["all".into()])
    } else {
        expand_tasks(tasks)
    };
    let runner = runner_for(g, exp, &p)?;
    let mut dirs = vec![];
    for t in tasks {
        let dir = runner.run_demos(&t, seed_of(g, &p))?;
        println!("demos for {t}: {}", dir.display());
        dirs.push((t, dir));
    }
    if let Some(r) = record {
        println!("{}", hire_bench::interop::cli::record_demos(exp, &dirs, r)?);
    }
    Ok(())
}

/// The cell of `train`/`eval`, its method config and the runner.
fn one_cell(
    g: &Global,
    exp: &Experiment,
    one: &One,
) -> Result<(
    Cell,
    hire_bench::config::MethodConfig,
    pipeline::PipelineRunner,
)> {
    let p = load_profile(g, exp)?;
    let method = exp.method(&one.method, one.ablation.as_deref())?;
    let runner = runner_for(g, exp, &p)?;
    let cell = Cell::new(
        &one.method,
        one.ablation.as_deref(),
        &one.task,
        seed_of(g, &p),
    )
    .with_overlay(runner.overlay.as_ref().map(|o| o.name.as_str()));
    Ok((cell, method, runner))
}

/// `train`: train one cell, print its checkpoint dir.
pub(crate) fn train(g: &Global, exp: &Experiment, one: &One) -> Result<()> {
    let (cell, method, runner) = one_cell(g, exp, one)?;
    let dir = runner.run_train(&cell, &method)?;
    println!("checkpoint of {}: {}", cell.id(), dir.display());
    Ok(())
}

/// `eval`: run one cell (training it if needed), print its counts.
pub(crate) fn eval(g: &Global, exp: &Experiment, one: &One) -> Result<()> {
    let (cell, _, runner) = one_cell(g, exp, one)?;
    let out = out_dir(g, &load_profile(g, exp)?);
    let mut r = hire_bench::cell::CellRunner::run(&runner, &cell)?;
    // As the matrix stores a cell: without what JSON cannot hold (undefined metrics).
    r.sanitize();
    let c = hire_bench::cell::CellRunner::conditions(&runner);
    // Beside the matrix's cells, not among them: an evaluation under other settings (another
    // configs dir, an overlay) must not pass for the matrix's own result of the cell.
    let name = match &c.sim_overlay {
        Some(o) => format!("{}.overlay-{}.json", cell.id(), o.name),
        None => format!("{}.json", cell.id()),
    };
    let path = out.join("eval").join(name);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let json = serde_json::to_vec_pretty(&r).context("cannot serialize the cell result")?;
    matrix::write_atomic(&path, &json)?;
    println!(
        "{}: {} rollouts, {} decisions (protocol {}, sim overlay {}) → {}",
        cell.id(),
        r.episodes.len(),
        r.decisions.len(),
        c.protocol,
        c.sim_overlay
            .map_or("none".to_string(), |o| format!("{} ({})", o.name, o.hash)),
        path.display()
    );
    Ok(())
}

/// Write the report of `results` into `dir`, printing each file written.
fn write_report(
    exp: &Experiment,
    results: &std::path::Path,
    dir: &std::path::Path,
) -> Result<hire_bench::report::Report> {
    let (report, files) = hire_bench::report::write_report(results, dir, Some(exp))?;
    for f in &files {
        println!("wrote {}", f.display());
    }
    Ok(report)
}

/// `report`: write the tables and figures of a results dir and print what they hold.
pub(crate) fn report(
    g: &Global,
    exp: &Experiment,
    results: Option<&PathBuf>,
    report_dir: Option<&PathBuf>,
) -> Result<()> {
    let results = match (results, &g.out) {
        (Some(r), _) => r.clone(),
        (None, Some(o)) => o.clone(),
        (None, None) => out_dir(g, &load_profile(g, exp)?),
    };
    let dir = report_dir
        .cloned()
        .unwrap_or_else(|| results.join("report"));
    let report = write_report(exp, &results, &dir)?;
    println!(
        "report of {} cells ({} missing), profile {}, runner {}: {} Table I entries, {} Fig. 3 bars, {} Table II rows, {} Table III rows, {} Fig. 5 traces",
        report.meta.cells,
        report.meta.missing_cells.len(),
        report.meta.profiles.join(","),
        report.meta.runners.join(","),
        report.table1.len(),
        report.fig3.len(),
        report.table2.len(),
        report.table3.len(),
        report.fig5.len()
    );
    if report.synthetic() {
        eprintln!("note: results come from the synthetic runner; the numbers mean nothing");
    }
    Ok(())
}

/// The arguments of `episode`.
pub(crate) struct EpisodeArgs<'a> {
    pub(crate) backend: &'a str,
    pub(crate) method: &'a str,
    pub(crate) ablation: Option<&'a str>,
    pub(crate) task: Option<&'a str>,
    pub(crate) checkpoint: Option<&'a PathBuf>,
}

/// `episode`: one rollout of a trained cell on a backend; prints its outcome and writes its
/// record under `<out>/episodes`.
pub(crate) fn episode(g: &Global, exp: &Experiment, a: &EpisodeArgs<'_>) -> Result<()> {
    let (backend, method, ablation) = (a.backend, a.method, a.ablation);
    let p = load_profile(g, exp)?;
    let spec = hire_robot::BackendSpec::parse(backend)?;
    let task = match (a.task, backend.strip_prefix("sim:")) {
        (Some(t), _) => t.to_string(),
        (None, Some(t)) => t.to_string(),
        (None, None) => bail!(
            "--task is needed with backend `{backend}`: which task's manifold the executor uses"
        ),
    };
    let seed = seed_of(g, &p);
    let cell = Cell::new(method, ablation, &task, seed);
    let cfg = exp.method(method, ablation)?;
    let ckpt = a.checkpoint.cloned().unwrap_or_else(|| {
        out_dir(g, &p)
            .join("work")
            .join("checkpoints")
            .join(cell.id())
    });
    if !ckpt.join(".done").exists() && a.checkpoint.is_none() {
        bail!(
            "no trained checkpoint at {}: run `hire-bench train --method {method} --task {task}` first, or pass --checkpoint",
            ckpt.display()
        );
    }
    let mut policy = hire_bench::sim_pipeline::load_policy(&cfg, &task, seed, &ckpt)?;
    let limits = cfg.limits_for(&task).clone();
    let mut be = spec.open(seed + hire_bench::sim_pipeline::EVAL_SEED_OFFSET, &limits)?;
    let mut rt = hire_robot::RuntimeConfig {
        limits,
        ..hire_robot::RuntimeConfig::default()
    };
    rt.episode.max_duration_s = p.profile.max_episode_s;
    let rec = hire_robot::run_episode(&mut policy, be.as_mut(), &rt, seed)?;
    print_episode(&rec);
    let dir = out_dir(g, &p).join("episodes");
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("{}.json", cell.id()));
    hire_robot::write_json_atomic(&path, &rec)?;
    println!("episode record: {}", path.display());
    Ok(())
}

/// The outcome, stages, metrics and holds of an episode, one line each.
fn print_episode(rec: &hire_robot::EpisodeRecord) {
    println!(
        "{} on {}: {:?} after {:.2} s",
        rec.policy, rec.backend, rec.end, rec.duration_s
    );
    for s in &rec.stages {
        println!(
            "  stage {:<12} {}",
            s.name,
            if s.success { "done" } else { "not reached" }
        );
    }
    for (k, v) in &rec.metrics {
        println!("  {k} = {v:.3}");
    }
    for h in &rec.holds {
        println!("  hold at {}: {:?} ({})", h.t, h.cause, h.detail);
    }
}

/// Run `f` with the demo dir of a task under the profile's work dir (`export-lerobot` reads
/// it, `import-lerobot` writes it).
pub(crate) fn with_demo_cache(
    g: &Global,
    exp: &Experiment,
    f: impl FnOnce(&dyn Fn(&str) -> PathBuf) -> Result<String>,
) -> Result<String> {
    let p = load_profile(g, exp)?;
    let runner = runner_for(g, exp, &p)?;
    let seed = seed_of(g, &p);
    f(&|t| runner.demo_dir(t, seed))
}

/// `run`, the quickstart: HIRE, one baseline and the Fig. 3 history ablations on every task
/// of the profile, then the report (written even when some cells failed), then the optional
/// recording.
pub(crate) fn quickstart(
    g: &Global,
    exp: &Experiment,
    methods: &[String],
    ablations: &[String],
    record: Option<&std::path::Path>,
) -> Result<()> {
    hire_bench::interop::cli::check_record(record)?;
    let methods = if methods.is_empty() {
        vec!["hire".into(), "vision-only".into()]
    } else {
        methods.to_vec()
    };
    let ablations = if ablations.is_empty() {
        vec!["shuffled-history".into(), "current-wrench".into()]
    } else {
        ablations.to_vec()
    };
    let m = MatrixArgs {
        methods,
        tasks: vec![],
        ablations,
        seeds: vec![],
        shard: None,
        shard_count: None,
        runner: RunnerKind::Pipeline,
        dry_run: false,
    };
    let matrix_result = run_matrix(g, exp, &m);
    let p = load_profile(g, exp)?;
    let results = out_dir(g, &p);
    let dir = results.join("report");
    let report = write_report(exp, &results, &dir)?;
    println!(
        "quickstart report: {} cells, {} Table I entries, {} Fig. 3 bars, {} Table II rows in {}",
        report.meta.cells,
        report.table1.len(),
        report.fig3.len(),
        report.table2.len(),
        dir.display()
    );
    matrix_result?;
    if let Some(r) = record {
        let rec =
            hire_bench::interop::cli::record_cells(exp, &p.profile, &results.join("work"), r)?;
        println!("{rec}");
    }
    Ok(())
}

/// `weights pack`: copy the finished cells of `results` for `methods` × `tasks` (seed: --seed,
/// else the profile's first) into `dest`.
pub(crate) fn pack_weights(
    g: &Global,
    exp: &Experiment,
    results: &std::path::Path,
    methods: &[String],
    tasks: &[String],
    dest: &std::path::Path,
) -> Result<()> {
    let seed = match g.seed {
        Some(s) => s,
        None => seed_of(g, &load_profile(g, exp)?),
    };
    let command: Vec<String> = std::env::args().collect();
    for m in methods {
        for t in tasks {
            let cell = Cell::new(m, None, t, seed);
            let dir = hire_bench::weights::pack(results, &cell, dest, &command.join(" "))
                .with_context(|| format!("packing {}", cell.id()))?;
            println!("packed {} into {}", cell.id(), dir.display());
        }
    }
    Ok(())
}

/// `weights eval` (and the quickstart's first step): evaluate the shipped weights in `dir`
/// whose config hash matches, `rollouts` per cell, into `out`; print what was skipped and
/// write the report into `<out>/report`.
pub(crate) fn eval_weights(
    g: &Global,
    exp: &Experiment,
    dir: &std::path::Path,
    rollouts: usize,
    out: &std::path::Path,
) -> Result<()> {
    let mut opts = MatrixOptions::new(out);
    opts.jobs = g.jobs;
    opts.progress = !g.no_progress;
    let evaluator = Box::new(hire_bench::sim_pipeline::SimEvaluator { progress: false });
    let s = hire_bench::weights::eval_shipped(exp, dir, out, rollouts, evaluator, &opts)?;
    for (cell, why) in &s.skipped {
        println!("shipped weights {cell} skipped: {why}");
    }
    let Some(m) = s.matrix else {
        println!("no shipped weights to evaluate under {}", dir.display());
        return Ok(());
    };
    println!("shipped weights: {m}");
    let report = write_report(exp, out, &out.join("report"))?;
    println!(
        "shipped-weights report: {} cells, {} Table I entries in {}",
        report.meta.cells,
        report.table1.len(),
        out.join("report").display()
    );
    Ok(())
}

pub(crate) fn run_matrix(g: &Global, exp: &Experiment, m: &MatrixArgs) -> Result<()> {
    let p = load_profile(g, exp)?;
    let methods = if m.methods.is_empty() {
        p.matrix.methods.clone()
    } else {
        expand_methods(&m.methods, exp)?
    };
    let tasks = if m.tasks.is_empty() {
        p.matrix.tasks.clone()
    } else {
        expand_tasks(&m.tasks)
    };
    let ablations = if m.ablations.is_empty() {
        p.matrix.ablations.clone()
    } else {
        expand_ablations(&m.ablations, exp)?
    };
    let seeds = if !m.seeds.is_empty() {
        m.seeds.clone()
    } else if let Some(s) = g.seed {
        vec![s]
    } else {
        p.profile.seeds.clone()
    };
    for t in &tasks {
        if !TASKS.contains(&t.as_str()) {
            bail!("unknown task `{t}`; tasks: {}", TASKS.join(", "));
        }
    }
    // Validate every config, and its parts against the linked plugins, before anything starts.
    hire_bench::link_plugins();
    for mth in &methods {
        let cfg = exp
            .method(mth, None)
            .with_context(|| format!("method `{mth}`"))?;
        hire_bench::config::check_plugins(&cfg).with_context(|| format!("method `{mth}`"))?;
    }
    for a in &ablations {
        let cfg = exp
            .method("hire", Some(a))
            .with_context(|| format!("ablation `{a}`"))?;
        hire_bench::config::check_plugins(&cfg).with_context(|| format!("ablation `{a}`"))?;
    }
    let overlay = crate::sim_overlay(g)?;
    let plan = Plan::new(&p.profile.name, &methods, &ablations, &tasks, &seeds).with_conditions(
        overlay.as_ref().map(|o| o.name.as_str()),
        &p.protocol.name(),
    );
    let shard = match &m.shard {
        Some(s) => Some(ShardSpec::parse(s)?),
        None => ShardSpec::from_env(m.shard_count)?,
    };
    // Overlay results go beside the plain run's, which keeps the demos and checkpoints.
    let base = out_dir(g, &p);
    let out = match &overlay {
        Some(o) => base.join(format!("overlay-{}", o.name)),
        None => base.clone(),
    };
    if m.dry_run {
        for c in plan.shard_cells(shard) {
            println!("{}", c.id());
        }
        return Ok(());
    }
    let mut opts = MatrixOptions::new(&out);
    opts.jobs = g.jobs;
    opts.shard = shard;
    opts.progress = !g.no_progress;
    let summary = match m.runner {
        RunnerKind::Synthetic => {
            if overlay.is_some() || !p.protocol.is_bc() {
                bail!("the synthetic runner fabricates results: --sim-overlay and a `[protocol]` other than bc need `--runner pipeline`");
            }
            eprintln!("note: the synthetic runner fabricates results to test the machinery; they mean nothing");
            matrix::run_matrix(&plan, &SyntheticRunner::new(p.profile.clone()), &opts)?
        }
        RunnerKind::Pipeline => {
            let runner =
                pipeline::default_runner(exp.clone(), p.profile.clone(), base.join("work"))?
                    .with_protocol(p.protocol.clone())
                    .with_overlay(overlay);
            matrix::run_matrix(&plan, &runner, &opts)?
        }
    };
    let shard_txt = shard.map_or(String::new(), |s| format!(" (shard {s})"));
    println!(
        "matrix{shard_txt}: {summary}; results in {}",
        out.join(matrix::CELLS_DIR).display()
    );
    if !summary.failed.is_empty() {
        bail!(
            "{} cells failed (errors in {}); rerun the same command to retry only the missing cells",
            summary.failed.len(),
            out.join(matrix::FAILED_DIR).display()
        );
    }
    Ok(())
}
