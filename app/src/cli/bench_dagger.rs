//! `tandem bench dagger`: what the DAgger rounds buy. For each task, the loop of `tandem
//! dagger` (demos, then rounds corrected by the scripted human), and behaviour cloning on
//! as many human-labelled steps of plain demos as the loop's last round was fitted on; both
//! evaluated on the same held-out seeds.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use tandem_policy::fit::FitConfig;
use tandem_protocols::protocol::ProtocolKind;
use tandem_sim::task::TaskKind;

use super::args::{parse_members, parse_protocol, parse_task};
use super::dagger::{DaggerArgs, Round, run_loop};

/// Options of `tandem bench dagger`.
#[derive(Args, Debug)]
pub struct BenchDaggerArgs {
    /// Tasks to run the loop on.
    #[arg(long, value_delimiter = ',', default_value = "lift,door", value_parser = parse_task)]
    tasks: Vec<TaskKind>,
    /// Rounds after the demos.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=100))]
    rounds: u32,
    /// Demos of round 0.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    demos: u64,
    /// Episodes the policy drives in each later round.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    episodes_per_round: u64,
    /// The correction protocol of the rounds.
    #[arg(long, default_value = "hg-dagger", value_parser = parse_protocol)]
    protocol: ProtocolKind,
    /// Held-out episodes every policy is evaluated on.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..))]
    eval_episodes: u64,
    /// Seed of the first training episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Parallel jobs for recording and evaluating.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=64))]
    jobs: u64,
    /// Gradient steps of each fit.
    #[arg(long, default_value_t = FitConfig::default().steps)]
    steps: usize,
    /// Networks each round fits from as many seeds, whose actions the policy averages
    /// (default: the task's, one on lift, five on door: a lift loop of ensembles strays in
    /// fewer ways and its corrections teach less, one network's door success swings with its
    /// seed; `tandem policy fit` on demos alone fits five).
    #[arg(long, value_parser = parse_members)]
    members: Option<usize>,
    /// Where the episodes and policies go (`DIR/TASK/dagger`, `DIR/TASK/bc`); a temporary
    /// folder, removed afterwards, when not given.
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Also write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One task's figures.
#[derive(Debug, serde::Serialize)]
struct TaskFigures {
    task: String,
    /// Networks every fit of the task fitted (the loop's and behaviour cloning's).
    members: usize,
    /// The loop's rounds.
    rounds: Vec<Round>,
    /// Plain demos behaviour cloning was given: as many labelled steps as the last round's.
    bc_demos: u64,
    /// The human-labelled steps they hold.
    bc_labelled_steps: u64,
    /// Behaviour cloning's held-out success rate.
    bc_success_rate: f64,
}

/// Runs the benchmark and prints its table.
pub fn run(args: BenchDaggerArgs) -> anyhow::Result<()> {
    let scratch = match &args.dir {
        Some(_) => None,
        None => Some(tempfile::tempdir().context("creating a scratch folder")?),
    };
    let dir = args
        .dir
        .clone()
        .or_else(|| scratch.as_ref().map(|s| s.path().to_path_buf()))
        .context("no folder for the episodes")?;
    let mut all = Vec::new();
    for &task in &args.tasks {
        let loop_args = DaggerArgs {
            task,
            rounds: args.rounds,
            demos: args.demos,
            episodes_per_round: args.episodes_per_round,
            protocol: args.protocol,
            out: dir.join(task.name()).join("dagger"),
            eval_episodes: args.eval_episodes,
            eval_seed: DaggerArgs::HELD_OUT_SEED,
            seed: args.seed,
            jobs: args.jobs,
            steps: args.steps,
            weight_interventions: 1.0,
            members: args.members,
            json: None,
            calibration_episodes: DaggerArgs::CALIBRATION_EPISODES,
            calibration_seed: DaggerArgs::CALIBRATION_SEED,
        };
        eprintln!("{}: the loop", task.name());
        let members = loop_args.members();
        let rounds = run_loop(&loop_args, true)?;
        let (Some(first), Some(last)) = (rounds.first(), rounds.last()) else {
            anyhow::bail!("{}: the loop ran no round", task.name());
        };
        // As many demos as hold the last round's labelled steps.
        let per_demo = (first.labelled_steps_so_far as f64 / args.demos as f64).max(1.0);
        let bc_demos = (last.labelled_steps_so_far as f64 / per_demo)
            .ceil()
            .max(1.0) as u64;
        eprintln!(
            "{}: behaviour cloning on {bc_demos} demos (about {} labelled steps)",
            task.name(),
            last.labelled_steps_so_far
        );
        let bc = run_loop(
            &DaggerArgs {
                rounds: 0,
                demos: bc_demos,
                out: dir.join(task.name()).join("bc"),
                ..loop_args
            },
            true,
        )?;
        let bc = bc.first().context("behaviour cloning ran no round")?;
        all.push(TaskFigures {
            task: task.name().to_string(),
            members,
            bc_demos,
            bc_labelled_steps: bc.labelled_steps_so_far,
            bc_success_rate: bc.success_rate,
            rounds,
        });
    }
    print_table(&args, &all);
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&all)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn print_table(args: &BenchDaggerArgs, all: &[TaskFigures]) {
    println!(
        "DAgger ({}, {} demos then {} rounds of {} episodes) against behaviour cloning on as many labelled steps; held-out success on {} seeds",
        args.protocol.name(),
        args.demos,
        args.rounds,
        args.episodes_per_round,
        args.eval_episodes
    );
    for task in all {
        let per_round: Vec<String> = task
            .rounds
            .iter()
            .map(|r| {
                let gated = if args.protocol == ProtocolKind::RobotGated && r.round > 0 {
                    format!(
                        ", {} help requests ({} not needed), {} missed",
                        r.help_requests, r.unneeded_requests, r.missed
                    )
                } else {
                    String::new()
                };
                format!(
                    "round {}: {:.0}% ({} labelled, α {:.2}{gated})",
                    r.round,
                    100.0 * r.success_rate,
                    r.labelled_steps_so_far,
                    r.intervention_ratio
                )
            })
            .collect();
        println!(
            "{} ({} network{} a fit)",
            task.task,
            task.members,
            if task.members == 1 { "" } else { "s" }
        );
        println!("  dagger  {}", per_round.join(" · "));
        println!(
            "  bc      {} demos ({} labelled): {:.0}%",
            task.bc_demos,
            task.bc_labelled_steps,
            100.0 * task.bc_success_rate
        );
    }
}
