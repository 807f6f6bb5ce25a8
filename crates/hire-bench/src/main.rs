//! `hire-bench`: the command line of `hire`.

use anyhow::Result;
use clap::{Parser, Subcommand};

/// Reproduce the HIRE paper's experiments on the simulator (or a real arm).
#[derive(Parser, Debug)]
#[command(name = "hire-bench", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List every registered plugin, grouped by trait.
    Plugins,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Plugins => {
            hire_bench::link_plugins();
            print!("{}", hire_core::registry::listing());
        }
    }
    Ok(())
}
