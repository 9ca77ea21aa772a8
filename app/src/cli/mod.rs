//! Command-line interface: one module per subcommand.

pub mod args;
mod bench;
mod bench_dagger;
mod bench_monitor;
mod bench_policy;
mod bench_record;
mod dagger;
mod episode;
mod episodes;
mod eval;
mod export;
mod jobs;
mod monitor;
mod policy;
mod record;
mod robot;
mod run;

use clap::{Parser, Subcommand};

/// Tandem: collect robot demonstrations in simulation.
#[derive(Parser, Debug)]
#[command(version, about, args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Options of the window (with no subcommand).
    #[command(flatten)]
    gui: crate::gui::GuiArgs,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run one episode headless and print what happens, step by step.
    Run(run::RunArgs),
    /// Record episodes headless into a dataset folder (any protocol, scripted operators).
    Record(record::RecordArgs),
    /// Let a policy drive alone over a range of seeds: its success rate, failures, lengths.
    Eval(eval::EvalArgs),
    /// The DAgger loop headless: demos, then rounds of the policy corrected, the data
    /// aggregated and the policy fitted again, each evaluated on held-out seeds.
    Dagger(dagger::DaggerArgs),
    /// List a dataset folder's episodes, with totals.
    Episodes(episodes::EpisodesArgs),
    /// Show, recover or relabel one episode file.
    Episode(episode::EpisodeArgs),
    /// Write episodes as a dataset policy trainers read (LeRobot v3).
    Export(export::ExportArgs),
    /// Fit, evaluate or show a runtime monitor.
    Monitor(monitor::MonitorArgs),
    /// Fit a policy by behaviour cloning, show a policy file, or serve it over openpi's WebSocket protocol.
    Policy(policy::PolicyArgs),
    /// Inspect an operator's URDF (its profile, inferred or read) or check how it drives.
    Robot(robot::RobotArgs),
    /// Measure performance figures.
    Bench(bench::BenchArgs),
}

impl Cli {
    /// Whether the command line opens the window (no subcommand).
    pub fn opens_window(&self) -> bool {
        self.command.is_none()
    }
}

/// Runs the chosen subcommand, or opens the window.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        None => crate::gui::run(cli.gui),
        Some(Command::Run(args)) => run::run(args),
        Some(Command::Record(args)) => record::run(args),
        Some(Command::Eval(args)) => eval::run(args),
        Some(Command::Dagger(args)) => dagger::run(args),
        Some(Command::Episodes(args)) => episodes::run(args),
        Some(Command::Episode(args)) => episode::run(args),
        Some(Command::Export(args)) => export::run(args),
        Some(Command::Monitor(args)) => monitor::run(args),
        Some(Command::Policy(args)) => policy::run(args),
        Some(Command::Robot(args)) => robot::run(args),
        Some(Command::Bench(args)) => bench::run(args),
    }
}
