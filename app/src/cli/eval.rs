//! `tandem eval`: a policy drives alone (no human, nothing corrected) over a range of seeds;
//! the success rate, the failure reasons and the mean episode length are printed (and
//! written as JSON), the rollouts optionally recorded. `--jobs N` runs the seeds in N
//! parallel jobs with one progress bar.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tandem_policy::{PolicyChoice, PolicyPace};
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::SessionSpec;
use tandem_session::headless::{record_episode, run_episode};
use tandem_sim::env::RobotChoice;
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskKind;

use super::args::{parse_task, say};
use super::record::CameraChoice;

/// Options of `tandem eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The policy: a policy file (`NAME.policy.json`, or `NAME.onnx` with its manifest
    /// beside it) or a policy server (`ws://HOST:PORT`).
    #[arg(long, value_name = "FILE|ws://HOST:PORT")]
    policy: String,
    /// Task: lift or door.
    #[arg(long, default_value = "lift", value_parser = parse_task)]
    task: TaskKind,
    /// Drive this URDF instead of the task's built-in robot.
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// The URDF's profile, when it is not `NAME.tandem.toml` beside it.
    #[arg(long, requires = "urdf")]
    robot_profile: Option<PathBuf>,
    /// Episodes to run; episode i uses seed `seed + i`.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Seed of the first episode (held-out seeds: not those the policy was trained on).
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Parallel jobs, each running a contiguous range of the seeds.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    jobs: u64,
    /// Task camera images for a policy that reads them: `rendered`, `test-pattern` or `none`.
    #[arg(long, default_value = "none", value_parser = super::record::parse_cameras)]
    cameras: CameraChoice,
    /// Record the rollouts into this dataset folder.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the figures as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Runs the episodes of `seeds` with `spec`'s engine in `jobs` parallel jobs (recorded into
/// `dataset` if given), counting them on `bar`.
pub(super) fn rollouts(
    spec: &SessionSpec,
    seeds: std::ops::Range<u64>,
    jobs: usize,
    cameras: CameraChoice,
    dataset: Option<&tandem_session::dataset::Dataset>,
    bar: &ProgressBar,
) -> anyhow::Result<Vec<Rollout>> {
    super::jobs::run(seeds, jobs, |range| {
        let mut spec = spec.clone();
        spec.seed = range.start;
        let (mut engine, _) = spec.engine(None, cameras.feed()?)?;
        let mut rollouts = Vec::new();
        for seed in range {
            engine
                .reset(seed)
                .with_context(|| format!("resetting to seed {seed}"))?;
            let mut late_steps = 0;
            let count_late = |_: &_, record: &tandem_protocols::engine::StepRecord| {
                late_steps += u32::from(record.policy_late);
            };
            let summary = match dataset {
                Some(dataset) => {
                    record_episode(&mut engine, dataset, &spec.write, count_late)
                        .with_context(|| format!("recording the episode of seed {seed}"))?
                        .summary
                }
                None => run_episode(&mut engine, None, count_late)
                    .with_context(|| format!("running the episode of seed {seed}"))?,
            };
            bar.inc(1);
            rollouts.push(Rollout {
                seed,
                ending: summary.ending,
                steps: summary.steps,
                late_steps,
            });
        }
        Ok(rollouts)
    })
}

/// How one rollout went.
pub(super) struct Rollout {
    seed: u64,
    ending: Ending,
    /// Control steps taken.
    pub(super) steps: u32,
    late_steps: u32,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let seeds = super::jobs::seeds(args.seed, args.episodes)?;
    let spec = SessionSpec {
        task: args.task,
        robot: RobotChoice::from_options(args.urdf.as_deref(), args.robot_profile.as_deref()),
        seed: args.seed,
        protocol: ProtocolKind::Demo,
        operator: OperatorChoice::Expert,
        policy: PolicyChoice::named(&args.policy),
        dataset: args.out.clone().unwrap_or_default(),
        policy_pace: PolicyPace::Unpaced,
        ..SessionSpec::default()
    };
    // Built once here: a policy that does not fit is refused before any job starts.
    let (first, notices) = spec.engine(None, None)?;
    say(&notices);
    let policy = first.policy_description();
    drop(first);
    let dataset = match &args.out {
        Some(_) => {
            let (dataset, notices) = spec.open_dataset()?;
            say(&notices);
            Some(dataset)
        }
        None => None,
    };
    let bar = ProgressBar::new(args.episodes);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes · {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let rollouts = rollouts(
        &spec,
        seeds,
        args.jobs as usize,
        args.cameras,
        dataset.as_ref(),
        &bar,
    )?;
    bar.finish_and_clear();
    let figures = Figures::of(&rollouts);
    println!(
        "{} · policy {} · {} episodes from seed {} · {} job(s) · {:.1} s",
        args.task.name(),
        args.policy,
        rollouts.len(),
        args.seed,
        args.jobs,
        started.elapsed().as_secs_f64()
    );
    println!(
        "success {}/{} ({:.1} %) · mean length {:.1} steps · late steps {:.1} %",
        figures.successes,
        rollouts.len(),
        100.0 * figures.success_rate,
        figures.mean_steps,
        100.0 * figures.late_share
    );
    if !figures.failures.is_empty() {
        let reasons: Vec<String> = figures
            .failures
            .iter()
            .map(|(reason, n)| format!("{reason} {n}"))
            .collect();
        println!("failures: {}", reasons.join(", "));
    }
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "task": args.task.name(),
            "policy": policy,
            "episodes": rollouts.len(),
            "first_seed": args.seed,
            "jobs": args.jobs,
            "successes": figures.successes,
            "success_rate": figures.success_rate,
            "mean_steps": figures.mean_steps,
            "late_step_share": figures.late_share,
            "failures": figures.failures,
            "seconds": started.elapsed().as_secs_f64(),
            "rollouts": rollouts.iter().map(|r| serde_json::json!({
                "seed": r.seed,
                "termination": ending_name(r.ending).0,
                "failure_reason": ending_name(r.ending).1,
                "steps": r.steps,
                "late_steps": r.late_steps,
            })).collect::<Vec<_>>(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The evaluation's figures.
pub(super) struct Figures {
    successes: usize,
    pub(super) success_rate: f64,
    pub(super) mean_steps: f64,
    late_share: f64,
    /// How many rollouts ended for each reason other than success.
    failures: BTreeMap<String, usize>,
}

impl Figures {
    /// The figures of `rollouts`.
    pub(super) fn of(rollouts: &[Rollout]) -> Self {
        let n = rollouts.len().max(1) as f64;
        let successes = rollouts
            .iter()
            .filter(|r| r.ending == Ending::Success)
            .count();
        let steps: u64 = rollouts.iter().map(|r| u64::from(r.steps)).sum();
        let late: u64 = rollouts.iter().map(|r| u64::from(r.late_steps)).sum();
        let mut failures = BTreeMap::new();
        for r in rollouts.iter().filter(|r| r.ending != Ending::Success) {
            let (termination, reason) = ending_name(r.ending);
            let key = if reason.is_empty() {
                termination
            } else {
                reason
            };
            *failures.entry(key.to_string()).or_insert(0) += 1;
        }
        Self {
            successes,
            success_rate: successes as f64 / n,
            mean_steps: steps as f64 / n,
            late_share: late as f64 / steps.max(1) as f64,
            failures,
        }
    }
}

/// An ending's termination and failure reason, as episode files name them.
fn ending_name(ending: Ending) -> (&'static str, &'static str) {
    match ending {
        Ending::Success => ("success", ""),
        Ending::Failure(reason) => ("failure", reason.name()),
        Ending::Timeout => ("timeout", ""),
    }
}
