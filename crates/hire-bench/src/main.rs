//! `hire-bench`: the command line of `hire` (its arguments and the dispatch; each
//! subcommand's work is in `commands.rs`).

mod commands;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use commands::{
    demos, episode, eval, eval_weights, pack_weights, quickstart, report, run_matrix, train,
    with_demo_cache, EpisodeArgs,
};
use hire_bench::config::{Experiment, ProfileConfig, TASKS};
use hire_bench::matrix;
use hire_bench::pipeline;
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
    /// Evaluate on the task layouts of this sim overlay (`eval`, `matrix`; keys and ranges in
    /// docs/tasks.md#sim-overlays). Training stays on the training distribution; matrix
    /// results go to <out>/overlay-<name>, reusing <out>/work.
    #[arg(long, global = true)]
    sim_overlay: Option<PathBuf>,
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
    /// Evaluate one trained method on one task; writes the result to `<out>/eval/<cell>.json`
    /// (beside the matrix's `cells/`, which it never overwrites).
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
        /// First evaluate the shipped weights (`--weights`) with this many held-out rollouts
        /// per cell (0: skip them).
        #[arg(long, default_value_t = 20)]
        shipped_rollouts: usize,
        /// The shipped weights dir.
        #[arg(long, default_value = "weights")]
        weights: PathBuf,
    },
    /// Shipped weights (`weights/`): pack finished cells, or evaluate the shipped ones.
    Weights {
        #[command(subcommand)]
        action: WeightsAction,
    },
}

#[derive(Subcommand, Debug)]
enum WeightsAction {
    /// Copy finished cells of a matrix output dir (checkpoints without optimizer state) into
    /// the weights dir, each with its manifest (hashes, commit, command).
    Pack {
        /// The matrix output dir holding the cells (`cells/`, `work/checkpoints/`).
        #[arg(long)]
        results: PathBuf,
        /// Methods, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "hire,vision-only")]
        methods: Vec<String>,
        /// Tasks, comma-separated, or `all`.
        #[arg(long, value_delimiter = ',', default_value = "all")]
        tasks: Vec<String>,
        /// Where the weights go.
        #[arg(long, default_value = "weights")]
        dest: PathBuf,
    },
    /// Evaluate every shipped checkpoint whose config hash still matches the configs on
    /// held-out seeds (results in --out [default: runs/shipped]); the others are skipped with
    /// the reason.
    Eval {
        /// The shipped weights dir.
        #[arg(long, default_value = "weights")]
        dir: PathBuf,
        /// Held-out rollouts per cell.
        #[arg(long, default_value_t = 5)]
        rollouts: usize,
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

/// The pipeline runner of the profile, working under `<out>/work`, with the profile's
/// protocol and `--sim-overlay`.
fn runner_for(g: &Global, exp: &Experiment, p: &ProfileConfig) -> Result<pipeline::PipelineRunner> {
    Ok(
        pipeline::default_runner(exp.clone(), p.profile.clone(), out_dir(g, p).join("work"))?
            .with_protocol(p.protocol.clone())
            .with_overlay(sim_overlay(g)?),
    )
}

/// `--sim-overlay`, loaded and checked.
fn sim_overlay(g: &Global) -> Result<Option<hire_bench::overlay::SimOverlay>> {
    g.sim_overlay
        .as_deref()
        .map(|p| hire_bench::overlay::SimOverlay::load(p).context("--sim-overlay"))
        .transpose()
}

/// Refuse `--sim-overlay` for a command that does not evaluate.
fn no_overlay(g: &Global, command: &str) -> Result<()> {
    if g.sim_overlay.is_some() {
        bail!(
            "`{command}` does not take --sim-overlay: an overlay changes the evaluation scenes \
             only (demos and training use the training distribution); use it with `eval` or \
             `matrix`"
        );
    }
    Ok(())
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
        Command::Demos { tasks, record } => {
            no_overlay(g, "demos")?;
            demos(g, &exp, tasks, record.as_deref())?
        }
        Command::Train(one) => {
            no_overlay(g, "train")?;
            train(g, &exp, one)?
        }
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
            no_overlay(g, "episode")?;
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
            shipped_rollouts,
            weights,
        } => {
            no_overlay(g, "run")?;
            if *shipped_rollouts > 0 {
                let out = out_dir(g, &load_profile(g, &exp)?).join("shipped");
                // The shipped weights are a preview: whatever happens to them, train on.
                if let Err(e) = eval_weights(g, &exp, weights, *shipped_rollouts, &out) {
                    eprintln!("shipped weights not evaluated: {e:#}");
                }
            }
            quickstart(g, &exp, methods, ablations, record.as_deref())?
        }
        Command::Weights { action } => match action {
            _ if g.sim_overlay.is_some() => no_overlay(g, "weights")?,
            WeightsAction::Pack {
                results,
                methods,
                tasks,
                dest,
            } => pack_weights(g, &exp, results, methods, &expand_tasks(tasks), dest)?,
            WeightsAction::Eval { dir, rollouts } => {
                let out = g
                    .out
                    .clone()
                    .unwrap_or_else(|| PathBuf::from("runs/shipped"));
                eval_weights(g, &exp, dir, *rollouts, &out)?
            }
        },
    }
    Ok(())
}
