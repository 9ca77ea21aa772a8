//! Command-line interface: one module per subcommand.

mod bench;
mod bench_record;
mod episode;
mod episodes;
mod record;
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
    /// Record the scripted expert's episodes headless into a dataset folder.
    Record(record::RecordArgs),
    /// List a dataset folder's episodes, with totals.
    Episodes(episodes::EpisodesArgs),
    /// Show, recover or relabel one episode file.
    Episode(episode::EpisodeArgs),
    /// Measure performance figures.
    Bench(bench::BenchArgs),
}

/// Runs the chosen subcommand.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::Record(args) => record::run(args),
        Command::Episodes(args) => episodes::run(args),
        Command::Episode(args) => episode::run(args),
        Command::Bench(args) => bench::run(args),
    }
}
