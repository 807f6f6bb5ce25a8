//! `hire-bench`: the command line of `hire`.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use hire_bench::cell::Cell;
use hire_bench::config::{Experiment, ProfileConfig, TASKS};
use hire_bench::matrix::{self, MatrixOptions, Plan, ShardSpec};
use hire_bench::pipeline;
use hire_bench::synthetic::SyntheticRunner;
use std::path::PathBuf;

/// Reproduce the HIRE paper's experiments on the simulator (or a real arm).
#[derive(Parser, Debug)]
#[command(name = "hire-bench", version, about)]
struct Cli {
    #[command(flatten)]
    global: Global,
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Debug, Clone)]
struct Global {
    /// Profile: `quick` (minutes), `paper` (full counts), or a path to a profile `.toml`.
    #[arg(long, global = true, default_value = "quick")]
    profile: String,
    /// Seed (for `matrix`: run only this seed instead of the profile's seeds).
    #[arg(long, global = true)]
    seed: Option<u64>,
    /// Worker threads (cells in parallel); 0 = one per core.
    #[arg(long, global = true, default_value_t = 0)]
    jobs: usize,
    /// Output dir [default: runs/<profile>].
    #[arg(long, global = true)]
    out: Option<PathBuf>,
    /// Configs dir.
    #[arg(long, global = true, default_value = "configs")]
    configs: PathBuf,
    /// No progress bars.
    #[arg(long, global = true)]
    no_progress: bool,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate expert demonstrations for tasks (cached under <out>/work/demos).
    Demos {
        /// Tasks [default: all].
        #[arg(long, value_delimiter = ',')]
        tasks: Vec<String>,
        /// Also write a rerun recording: a `.rrd` file, or a dir of one per task (feature `rerun`).
        #[arg(long)]
        record: Option<PathBuf>,
    },
    /// Train one method (with an optional ablation) on one task.
    Train(One),
    /// Evaluate one trained method on one task.
    Eval(One),
    /// Run the experiment matrix (methods × tasks × ablations × seeds), resumable and sharded.
    Matrix(MatrixArgs),
    /// Join the output dirs of several shards into --out.
    Merge {
        /// Shard output dirs.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
    },
    /// Write the paper's tables and figures from a results dir.
    Report {
        /// Results dir [default: --out, or runs/<profile>].
        #[arg(long)]
        results: Option<PathBuf>,
        /// Where to write the report [default: <results>/report].
        #[arg(long)]
        report_dir: Option<PathBuf>,
    },
    /// List every registered plugin, grouped by trait.
    Plugins,
    /// One episode of a trained method on a backend (`sim:<task>`, `spring-wall`,
    /// `flexiv:<serial>`); prints its stage outcomes and writes the episode record.
    Episode {
        /// Backend: `sim:transparent|connector|latch`, `spring-wall` or `flexiv:<serial>`.
        #[arg(long, default_value = "sim:latch")]
        backend: String,
        /// Method (`hire` or a baseline).
        #[arg(long, default_value = "hire")]
        method: String,
        /// Ablation overlay of the method.
        #[arg(long)]
        ablation: Option<String>,
        /// Task whose manifold the executor uses [default: the sim backend's task].
        #[arg(long)]
        task: Option<String>,
        /// Checkpoint dir [default: the cell's, under <out>/work/checkpoints, from `train`].
        #[arg(long)]
        checkpoint: Option<std::path::PathBuf>,
    },
    /// Export a native demo dir to the LeRobot v3.0 layout (parquet + meta/info.json; the
    /// 100 Hz wrench stream and exact episodes in its `hire/` tables).
    ExportLerobot(hire_bench::interop::cli::ExportArgs),
    /// Import a LeRobot v3.0 dataset (exact if hire wrote it, else through --mapping) into the
    /// demo dir that `train` reads.
    ImportLerobot(hire_bench::interop::cli::ImportArgs),
    /// The quickstart: demos → train → eval → report for HIRE, one baseline and the two
    /// history ablations that Fig. 3 compares (12 cells in the `quick` profile).
    Run {
        /// Methods to run [default: hire,vision-only].
        #[arg(long, value_delimiter = ',')]
        methods: Vec<String>,
        /// Ablations of `hire` [default: shuffled-history,current-wrench; `none` for none].
        #[arg(long, value_delimiter = ',')]
        ablations: Vec<String>,
        /// Afterwards, roll out each trained cell once and record it to this `.rrd` file
        /// (feature `rerun`).
        #[arg(long)]
        record: Option<PathBuf>,
    },
}

#[derive(Args, Debug)]
struct One {
    /// Method (`hire` or a baseline).
    #[arg(long, default_value = "hire")]
    method: String,
    /// Ablation of `hire`.
    #[arg(long)]
    ablation: Option<String>,
    /// Task.
    #[arg(long)]
    task: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum RunnerKind {
    /// demos → train → eval with the real parts.
    Pipeline,
    /// Deterministic fabricated results for testing the machinery (numbers mean nothing).
    Synthetic,
}

#[derive(Args, Debug)]
struct MatrixArgs {
    /// Methods, comma-separated, or `all` [default: the profile's].
    #[arg(long, value_delimiter = ',')]
    methods: Vec<String>,
    /// Tasks, comma-separated, or `all` [default: the profile's].
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Ablations of `hire`, comma-separated, `all` or `none` [default: the profile's].
    #[arg(long, value_delimiter = ',')]
    ablations: Vec<String>,
    /// Seeds, comma-separated [default: --seed, else the profile's].
    #[arg(long, value_delimiter = ',')]
    seeds: Vec<u64>,
    /// Run shard i of n (`i/n`); else from SLURM_ARRAY_TASK_ID/COUNT or JOB_COMPLETION_INDEX.
    #[arg(long)]
    shard: Option<String>,
    /// Number of shards when the index comes from JOB_COMPLETION_INDEX (Kubernetes).
    #[arg(long, env = "HIRE_SHARD_COUNT")]
    shard_count: Option<usize>,
    /// Which cell runner.
    #[arg(long, value_enum, default_value_t = RunnerKind::Pipeline)]
    runner: RunnerKind,
    /// List the cells of this shard and exit.
    #[arg(long)]
    dry_run: bool,
}

fn expand(list: &[String], all: &[&str]) -> Vec<String> {
    if list.iter().any(|x| x == "all") {
        all.iter().map(|s| s.to_string()).collect()
    } else {
        list.iter().filter(|x| *x != "none").cloned().collect()
    }
}

/// `--methods` as method names (`all`: every method with a config, in table order). The one
/// place the CLI reads the method list.
fn expand_methods(list: &[String], exp: &Experiment) -> Result<Vec<String>> {
    let all = exp.methods()?;
    Ok(expand(
        list,
        &all.iter().map(String::as_str).collect::<Vec<_>>(),
    ))
}

/// `--ablations` as ablation names (`all`: every overlay, in table order; `none` dropped). The
/// one place the CLI reads the ablation list.
fn expand_ablations(list: &[String], exp: &Experiment) -> Result<Vec<String>> {
    let all = exp.ablations()?;
    Ok(expand(
        list,
        &all.iter().map(String::as_str).collect::<Vec<_>>(),
    ))
}

/// `--tasks` as task names (`all`: every task).
fn expand_tasks(list: &[String]) -> Vec<String> {
    expand(list, &TASKS)
}

fn load_profile(g: &Global, exp: &Experiment) -> Result<ProfileConfig> {
    exp.profile(&g.profile)
        .with_context(|| format!("loading profile `{}` (from --profile)", g.profile))
}

fn out_dir(g: &Global, profile: &ProfileConfig) -> PathBuf {
    g.out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&profile.profile.name))
}

/// `--seed`, else the profile's first seed.
fn seed_of(g: &Global, p: &ProfileConfig) -> u64 {
    g.seed.unwrap_or(p.profile.seeds[0])
}

/// The pipeline runner of the profile, working under `<out>/work`.
fn runner_for(g: &Global, exp: &Experiment, p: &ProfileConfig) -> Result<pipeline::PipelineRunner> {
    Ok(pipeline::default_runner(
        exp.clone(),
        p.profile.clone(),
        out_dir(g, p).join("work"),
    )?)
}

fn main() -> std::process::ExitCode {
    // candle's elementwise pool spins at barriers: with cells running in parallel, one candle
    // thread per cell is faster (measured: a default-size ISR step 0.87 s vs 1.9 s). A value the
    // user set is kept.
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let g = &cli.global;
    let exp = Experiment::new(&g.configs);
    match &cli.command {
        Command::Plugins => {
            hire_bench::link_plugins();
            print!("{}", hire_core::registry::listing());
        }
        Command::Demos { tasks, record } => demos(g, &exp, tasks, record.as_deref())?,
        Command::Train(one) => train(g, &exp, one)?,
        Command::Eval(one) => eval(g, &exp, one)?,
        Command::Matrix(m) => run_matrix(g, &exp, m)?,
        Command::Merge { inputs } => {
            let Some(out) = &g.out else {
                bail!("merge needs --out <DIR>: where the merged results go");
            };
            let s = matrix::merge(inputs, out)?;
            println!("{s} into {}", out.display());
        }
        Command::Report {
            results,
            report_dir,
        } => report(g, &exp, results.as_ref(), report_dir.as_ref())?,
        Command::Episode {
            backend,
            method,
            ablation,
            task,
            checkpoint,
        } => {
            let one = EpisodeArgs {
                backend,
                method,
                ablation: ablation.as_deref(),
                task: task.as_deref(),
                checkpoint: checkpoint.as_ref(),
            };
            episode(g, &exp, &one)?
        }
        Command::ExportLerobot(a) => {
            println!("{}", with_demo_cache(g, &exp, |cache| a.run(cache))?)
        }
        Command::ImportLerobot(a) => {
            println!("{}", with_demo_cache(g, &exp, |cache| a.run(cache))?)
        }
        Command::Run {
            methods,
            ablations,
            record,
        } => quickstart(g, &exp, methods, ablations, record.as_deref())?,
    }
    Ok(())
}

/// `demos`: generate (or find cached) demonstrations for the tasks, optionally recorded.
fn demos(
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
    let cell = Cell::new(
        &one.method,
        one.ablation.as_deref(),
        &one.task,
        seed_of(g, &p),
    );
    let runner = runner_for(g, exp, &p)?;
    Ok((cell, method, runner))
}

/// `train`: train one cell, print its checkpoint dir.
fn train(g: &Global, exp: &Experiment, one: &One) -> Result<()> {
    let (cell, method, runner) = one_cell(g, exp, one)?;
    let dir = runner.run_train(&cell, &method)?;
    println!("checkpoint of {}: {}", cell.id(), dir.display());
    Ok(())
}

/// `eval`: run one cell (training it if needed), print its counts.
fn eval(g: &Global, exp: &Experiment, one: &One) -> Result<()> {
    let (cell, _, runner) = one_cell(g, exp, one)?;
    let r = hire_bench::cell::CellRunner::run(&runner, &cell)?;
    println!(
        "{}: {} rollouts, {} decisions",
        cell.id(),
        r.episodes.len(),
        r.decisions.len()
    );
    Ok(())
}

/// `report`: write the tables and figures of a results dir and print what they hold.
fn report(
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
    let (report, files) = hire_bench::report::write_report(&results, &dir, Some(exp))?;
    for f in &files {
        println!("wrote {}", f.display());
    }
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
struct EpisodeArgs<'a> {
    backend: &'a str,
    method: &'a str,
    ablation: Option<&'a str>,
    task: Option<&'a str>,
    checkpoint: Option<&'a PathBuf>,
}

/// `episode`: one rollout of a trained cell on a backend; prints its outcome and writes its
/// record under `<out>/episodes`.
fn episode(g: &Global, exp: &Experiment, a: &EpisodeArgs<'_>) -> Result<()> {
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
fn with_demo_cache(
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
fn quickstart(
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
    let (report, files) = hire_bench::report::write_report(&results, &dir, Some(exp))?;
    for f in &files {
        println!("wrote {}", f.display());
    }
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

fn run_matrix(g: &Global, exp: &Experiment, m: &MatrixArgs) -> Result<()> {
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
    let plan = Plan::new(&p.profile.name, &methods, &ablations, &tasks, &seeds);
    let shard = match &m.shard {
        Some(s) => Some(ShardSpec::parse(s)?),
        None => ShardSpec::from_env(m.shard_count)?,
    };
    let out = out_dir(g, &p);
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
            eprintln!("note: the synthetic runner fabricates results to test the machinery; they mean nothing");
            matrix::run_matrix(&plan, &SyntheticRunner::new(p.profile.clone()), &opts)?
        }
        RunnerKind::Pipeline => {
            let runner =
                pipeline::default_runner(exp.clone(), p.profile.clone(), out.join("work"))?;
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
