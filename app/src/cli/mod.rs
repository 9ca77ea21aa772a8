//! Command-line interface: one module per subcommand.

mod bench;
mod run;

use clap::{Parser, Subcommand};

/// Tandem: collect robot demonstrations in simulation.
#[derive(Parser, Debug)]
#[command(version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run one episode headless and print what happens, step by step.
    Run(run::RunArgs),
    /// Measure performance figures.
    Bench(bench::BenchArgs),
}

/// Runs the chosen subcommand.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::Bench(args) => bench::run(args),
    }
}
