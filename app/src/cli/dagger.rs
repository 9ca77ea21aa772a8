//! `tandem dagger`: the DAgger loop closed headless (seed 002; Sirius's rounds, seed 001).
//! Round 0 records demos with the scripted expert and fits a policy on them; every round
//! after, the current policy drives under a correction protocol with the scripted corrector
//! as the human, the data is aggregated and the policy fitted again. Each round's episodes,
//! policy and evaluation on held-out seeds are kept under `DIR/round-K/`, with a summary
//! table and JSON: success, the human-labelled steps so far, the intervention ratio α (the
//! human's share of the round's steps) and the supervisor burden B = C · (L + I); under
//! robot-gated DAgger also the help requests, those not needed (the policy alone from the
//! request would still have succeeded) and the failures the monitor did not ask before.
//! The robot-gated rounds' monitor chooses its rule on rollouts of the policy it will watch
//! ([`fit_round_monitor`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tandem_episode::{DatasetDescription, EpisodeFile, EventKind};
use tandem_monitor::calibrate::Calibration;
use tandem_monitor::file::{MonitorKind, save};
use tandem_monitor::fit::{FitConfig as MonitorFitConfig, calibrate_on, fit as fit_monitor};
use tandem_policy::fit::{FitConfig, fit};
use tandem_policy::{PolicyChoice, PolicyPace};
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::SessionSpec;
use tandem_session::unassisted::policy_alone_from;
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskKind;

use super::args::{parse_members, parse_protocol, parse_task};
use super::eval::{Figures, rollouts};
use super::record::CameraChoice;

/// Options of `tandem dagger`.
#[derive(Args, Debug, Clone)]
pub struct DaggerArgs {
    /// Task: lift or door.
    #[arg(long, default_value = "lift", value_parser = parse_task)]
    pub task: TaskKind,
    /// Rounds after the demos (round 0).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(0..=100))]
    pub rounds: u32,
    /// Demos the scripted expert records in round 0.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub demos: u64,
    /// Episodes the policy drives (and the scripted human corrects) in each later round.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes_per_round: u64,
    /// The correction protocol of rounds 1 on: hg-dagger, dagger-label or robot-gated
    /// (robot-gated asks for help with a value monitor fitted on the rounds before).
    #[arg(long, default_value = "hg-dagger", value_parser = parse_protocol)]
    pub protocol: ProtocolKind,
    /// Where the rounds go (`DIR/round-K/`).
    #[arg(long)]
    pub out: PathBuf,
    /// Held-out episodes each round's policy is evaluated on (the same seeds every round).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..))]
    pub eval_episodes: u64,
    /// Seed of the first held-out episode (far from the training seeds).
    #[arg(long, default_value_t = Self::HELD_OUT_SEED)]
    pub eval_seed: u64,
    /// Seed of the first training episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parallel jobs for recording and evaluating.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub jobs: u64,
    /// Gradient steps of each fit.
    #[arg(long, default_value_t = FitConfig::default().steps)]
    pub steps: usize,
    /// How much more a human's intervention step counts than a demonstration step.
    #[arg(long, default_value_t = 1.0)]
    pub weight_interventions: f32,
    /// Networks each round fits from as many seeds, whose actions the policy averages
    /// (default: the task's, one on lift, five on door: a lift loop of ensembles strays in
    /// fewer ways and its corrections teach less, one network's door success swings with its
    /// seed; `tandem policy fit` on demos alone fits five).
    #[arg(long, value_parser = parse_members)]
    pub members: Option<usize>,
    /// Also write the summary as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Robot-gated: rollouts of each round's policy alone, on seeds of their own, that the
    /// next round's monitor chooses its ask-for-help rule on (`monitor fit --calibrate-on`);
    /// 0 calibrates it on the training episodes, cross-fitted, instead.
    #[arg(long, default_value_t = Self::CALIBRATION_EPISODES)]
    pub calibration_episodes: u64,
    /// Robot-gated: seed of the first calibration rollout (apart from the training and the
    /// held-out seeds).
    #[arg(long, default_value_t = Self::CALIBRATION_SEED)]
    pub calibration_seed: u64,
}

impl DaggerArgs {
    /// The first held-out seed by default: far from the training seeds of any loop.
    pub const HELD_OUT_SEED: u64 = 100_000;
    /// Calibration rollouts per round by default: on lift, 40 of the loop's policy alone
    /// hold a dozen of its own failures, enough for a 10 % false-alarm budget
    /// (`tandem bench monitor`'s `loop ·roll` row).
    pub const CALIBRATION_EPISODES: u64 = 40;
    /// The first calibration seed by default: between the training and the held-out seeds.
    pub const CALIBRATION_SEED: u64 = 60_000;

    /// Networks each round fits: `--members`, or the task's
    /// ([`tandem_policy::fit::loop_members`]).
    pub fn members(&self) -> usize {
        self.members
            .unwrap_or_else(|| tandem_policy::fit::loop_members(self.task))
    }

    /// The calibration rollouts' seeds, refused where they meet the training or the
    /// held-out seeds (a rule chosen on the episodes it is judged on would flatter it).
    fn calibration_seeds(&self) -> anyhow::Result<std::ops::Range<u64>> {
        let calibration = super::jobs::seeds(self.calibration_seed, self.calibration_episodes)?;
        let training_end = self
            .seed
            .saturating_add(self.demos)
            .saturating_add(u64::from(self.rounds).saturating_mul(self.episodes_per_round));
        let held_out_end = self.eval_seed.saturating_add(self.eval_episodes);
        let meets = |start: u64, end: u64| calibration.start < end && start < calibration.end;
        anyhow::ensure!(
            !meets(self.seed, training_end) && !meets(self.eval_seed, held_out_end),
            "the calibration seeds {}..{} meet the training seeds {}..{training_end} or the held-out seeds {}..{held_out_end}: choose another --calibration-seed",
            calibration.start,
            calibration.end,
            self.seed,
            self.eval_seed,
        );
        Ok(calibration)
    }
}

/// What one round gave.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Round {
    /// The round (0: the demos).
    pub round: u32,
    /// Episodes recorded in it.
    pub episodes: usize,
    /// Of them, how many succeeded (with the human's help).
    pub successes_with_help: usize,
    /// Steps the human drove or labelled in it.
    pub human_steps: u64,
    /// All steps recorded in it.
    pub steps: u64,
    /// α: the human's share of the round's steps.
    pub intervention_ratio: f64,
    /// Takeovers in it (context switches, C).
    pub takeovers: u64,
    /// The seed's supervisor burden B = C · (L + I), L one second of steps, I the human's
    /// steps per takeover: C·L + the human's steps.
    pub supervisor_burden: f64,
    /// Robot-gated: takeovers that answered a help request.
    pub asked: u64,
    /// Robot-gated: failures and takeovers the monitor did not ask before.
    pub missed: u64,
    /// Robot-gated: help requests the robot made.
    pub help_requests: u64,
    /// Robot-gated: help requests after which the policy alone would still have succeeded
    /// (the episode replayed to the request, then the policy driving without help,
    /// [`tandem_session::unassisted`]): the monitor's false alarms on the policy's own
    /// rollouts.
    pub unneeded_requests: u64,
    /// Human-labelled steps the round's policy was fitted on (all rounds so far).
    pub labelled_steps_so_far: u64,
    /// The round's policy on the held-out seeds: its success rate.
    pub success_rate: f64,
    /// Its mean episode length there.
    pub mean_steps: f64,
    /// The policy file.
    pub policy: PathBuf,
}

pub fn run(args: DaggerArgs) -> anyhow::Result<()> {
    let rounds = run_loop(&args, true)?;
    print_table(&rounds);
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&rounds)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Runs the loop; its rounds (`verbose`: a line per step of the loop on stderr).
pub fn run_loop(args: &DaggerArgs, verbose: bool) -> anyhow::Result<Vec<Round>> {
    anyhow::ensure!(
        args.protocol.needs_policy(),
        "the {} protocol runs no policy: the loop corrects one under hg-dagger, dagger-label or robot-gated",
        args.protocol.name()
    );
    let say = |text: String| {
        if verbose {
            eprintln!("{text}");
        }
    };
    if args.protocol == ProtocolKind::RobotGated && args.calibration_episodes > 0 {
        args.calibration_seeds()?;
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut folders = Vec::new();
    let mut rounds = Vec::new();
    let mut next_seed = args.seed;
    let mut monitor: Option<PathBuf> = None;
    let mut policy: Option<PathBuf> = None;
    for round in 0..=args.rounds {
        let started = Instant::now();
        let dir = args.out.join(format!("round-{round}"));
        let episodes_dir = dir.join("episodes");
        let (protocol, count) = if round == 0 {
            (ProtocolKind::Demo, args.demos)
        } else {
            (args.protocol, args.episodes_per_round)
        };
        let spec = SessionSpec {
            task: args.task,
            protocol,
            operator: OperatorChoice::Expert,
            policy: match &policy {
                Some(path) if round > 0 => PolicyChoice::File(path.clone()),
                _ => PolicyChoice::default(),
            },
            monitor: monitor
                .clone()
                .filter(|_| protocol == ProtocolKind::RobotGated),
            dataset: episodes_dir.clone(),
            seed: next_seed,
            policy_pace: PolicyPace::Unpaced,
            ..SessionSpec::default()
        };
        std::fs::create_dir_all(&episodes_dir)
            .with_context(|| format!("creating {}", episodes_dir.display()))?;
        DatasetDescription {
            name: format!("round-{round}"),
            task: args.task.name().into(),
            protocol: protocol.name().into(),
            round,
            notes: "tandem dagger".into(),
        }
        .write(&episodes_dir)?;
        let seeds = super::jobs::seeds(next_seed, count)?;
        next_seed = seeds.end;
        let recorded = record(&spec, seeds, args.jobs as usize)?;
        folders.push(episodes_dir.clone());
        let mut stats = RoundStats::of(&recorded, &spec)?;
        say(format!(
            "round {round}: recorded {} {} episodes ({} succeeded) in {:.1} s",
            recorded.len(),
            protocol.name(),
            stats.successes,
            started.elapsed().as_secs_f64()
        ));

        // Fit on everything so far.
        let mut episodes = Vec::new();
        for folder in &folders {
            episodes.extend(super::monitor::load_dataset(folder)?);
        }
        let config = FitConfig {
            steps: args.steps,
            weight_interventions: args.weight_interventions,
            members: args.members(),
            seed: u64::from(round),
            ..FitConfig::default()
        };
        let names: Vec<String> = folders.iter().map(|f| f.display().to_string()).collect();
        let fitted = fit(&episodes, &config, "policy", &names, |_| {})?;
        let path = dir.join("policy.policy.json");
        fitted.save(&path)?;
        let labelled = fitted
            .manifest
            .provenance
            .figures
            .get("training_steps")
            .copied()
            .unwrap_or(0.0) as u64;
        policy = Some(path.clone());
        if args.protocol == ProtocolKind::RobotGated {
            let manifest = dir.join("monitor.monitor.json");
            let watched = (round < args.rounds).then_some(path.as_path());
            let how = fit_round_monitor(args, &episodes, &names, watched, round, &manifest)?;
            say(format!(
                "round {round}: fitted the next round's monitor, {how}"
            ));
            monitor = Some(manifest);
        }

        // Evaluate on the held-out seeds.
        let figures = evaluate(args, &path)?;
        stats.labelled_so_far = labelled;
        let row = stats.round(round, &figures, path);
        say(format!(
            "round {round}: fitted on {labelled} human-labelled steps; held-out success {:.0} %",
            100.0 * row.success_rate
        ));
        std::fs::write(
            dir.join("round.json"),
            serde_json::to_string_pretty(&row)? + "\n",
        )?;
        rounds.push(row);
    }
    Ok(rounds)
}

/// Robot-gated: the value monitor the next round asks for help with, fitted on the rounds so
/// far (`episodes`, from the folders `names`) and written to `manifest`. Its rule is chosen
/// on rollouts of round `round`'s `policy` alone, recorded into `round-K/calibration/`: the policy
/// it will watch, not the corrected training episodes, which are cleaner than its own
/// rollouts (a rule cross-fitted on them alarmed on 58 % of the lift loop's successes,
/// `tandem bench monitor`). Rollouts holding fewer than two failed or two successful
/// stretches (a policy that rarely fails), `--calibration-episodes 0`, or the last round
/// (`policy` `None`: no round deploys its monitor) leave it cross-fitted. Returns what was
/// done, for the log.
fn fit_round_monitor(
    args: &DaggerArgs,
    episodes: &[tandem_monitor::data::EpisodeData],
    names: &[String],
    policy: Option<&Path>,
    round: u32,
    manifest: &Path,
) -> anyhow::Result<String> {
    let cross_fitted = |config: &MonitorFitConfig| -> anyhow::Result<()> {
        let fitted = fit_monitor(episodes, config, "monitor", &names.join(","), |_| {})?;
        Ok(save(manifest, &fitted.manifest, &fitted.weights)?)
    };
    let config = MonitorFitConfig::new(MonitorKind::Value);
    let Some(policy) = policy.filter(|_| args.calibration_episodes > 0) else {
        cross_fitted(&config)?;
        return Ok("its rule cross-fitted on the training episodes".into());
    };
    let folder = args.out.join(format!("round-{round}")).join("calibration");
    let spec = SessionSpec {
        task: args.task,
        protocol: ProtocolKind::Demo,
        operator: OperatorChoice::Expert,
        policy: PolicyChoice::File(policy.to_path_buf()),
        dataset: folder.clone(),
        policy_pace: PolicyPace::Unpaced,
        ..SessionSpec::default()
    };
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    DatasetDescription {
        name: format!("round-{round} calibration"),
        task: args.task.name().into(),
        protocol: ProtocolKind::Demo.name().into(),
        round,
        notes: "tandem dagger: the round's policy alone, for its monitor's rule".into(),
    }
    .write(&folder)?;
    // The files of this round's policy only (a folder reused from an earlier run may hold
    // another policy's).
    let files = record(&spec, args.calibration_seeds()?, args.jobs as usize)?;
    let rollouts = tandem_monitor::data::load(&files, |_| {})?;
    let budget = config
        .false_alarms
        .unwrap_or(tandem_monitor::calibrate::DEFAULT_FALSE_ALARMS);
    let mut uncalibrated = config.clone();
    uncalibrated.false_alarms = None;
    let mut fitted = fit_monitor(episodes, &uncalibrated, "monitor", &names.join(","), |_| {})?;
    calibrate_on(
        &mut fitted,
        &rollouts,
        budget,
        &folder.display().to_string(),
    )?;
    if let Some(Calibration::Uncalibrated { reason }) = &fitted.manifest.calibration {
        cross_fitted(&config)?;
        return Ok(format!(
            "{reason}: its rule cross-fitted on the training episodes instead"
        ));
    }
    save(manifest, &fitted.manifest, &fitted.weights)?;
    let silent = match &fitted.manifest.calibration {
        Some(Calibration::Calibrated {
            recall_1s_ahead, ..
        }) if *recall_1s_ahead == 0.0 => {
            "; within the false-alarm budget it flags none of the policy's failures there, so the robot will not ask for help"
        }
        _ => "",
    };
    Ok(format!(
        "its rule chosen on {} rollouts of the round's policy in {}{silent}",
        rollouts.len(),
        folder.display()
    ))
}

/// `policy` driving alone on the loop's held-out seeds.
pub fn evaluate(args: &DaggerArgs, policy: &Path) -> anyhow::Result<Figures> {
    let spec = SessionSpec {
        task: args.task,
        protocol: ProtocolKind::Demo,
        operator: OperatorChoice::Expert,
        policy: PolicyChoice::File(policy.to_path_buf()),
        policy_pace: PolicyPace::Unpaced,
        ..SessionSpec::default()
    };
    let bar = ProgressBar::new(args.eval_episodes);
    bar.set_style(
        ProgressStyle::with_template("evaluating {bar:30} {pos}/{len} episodes")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let seeds = super::jobs::seeds(args.eval_seed, args.eval_episodes)?;
    let rollouts = rollouts(
        &spec,
        seeds,
        args.jobs as usize,
        CameraChoice::None,
        None,
        &bar,
    )?;
    bar.finish_and_clear();
    Ok(Figures::of(&rollouts))
}

/// Records the episodes of `seeds` with `spec` in `jobs` parallel jobs; their files.
fn record(
    spec: &SessionSpec,
    seeds: std::ops::Range<u64>,
    jobs: usize,
) -> anyhow::Result<Vec<PathBuf>> {
    let (dataset, _) = spec.open_dataset()?;
    super::jobs::run(seeds, jobs, |range| {
        let mut spec = spec.clone();
        spec.seed = range.start;
        let (mut engine, _) = spec.engine(None, None)?;
        range
            .map(|seed| {
                Ok(
                    super::record::record_one(&mut engine, &dataset, &spec, seed, 0.0)?
                        .file
                        .path,
                )
            })
            .collect()
    })
}

/// What a round's recorded episodes say of the human's part.
#[derive(Default)]
struct RoundStats {
    episodes: usize,
    successes: usize,
    human_steps: u64,
    steps: u64,
    takeovers: u64,
    asked: u64,
    missed: u64,
    help_requests: u64,
    unneeded: u64,
    labelled_so_far: u64,
    control_hz: u32,
}

impl RoundStats {
    /// What `files`, recorded with `spec`, say; a help request is judged needed or not by
    /// running `spec`'s policy alone from it.
    fn of(files: &[PathBuf], spec: &SessionSpec) -> anyhow::Result<Self> {
        let mut stats = Self {
            control_hz: 20,
            ..Self::default()
        };
        for path in files {
            let file = EpisodeFile::open(path)?;
            stats.control_hz = file.info.control_hz;
            stats.episodes += 1;
            stats.successes += usize::from(file.outcome.success);
            let steps = file.steps()?;
            stats.steps += steps.len() as u64;
            stats.human_steps += steps
                .iter()
                .filter(|s| {
                    s.intervention
                        || (file.info.protocol == "dagger_label" && s.human_action.is_some())
                })
                .count() as u64;
            let events = file.events()?;
            let mut asked_at: Option<u32> = None;
            for event in &events {
                match event.kind {
                    EventKind::HelpRequest => {
                        asked_at = Some(event.step);
                        stats.help_requests += 1;
                        let alone = policy_alone_from(spec, path, event.step).with_context(|| {
                            format!(
                                "running the policy alone from the help request at step {} of {}",
                                event.step,
                                path.display()
                            )
                        })?;
                        stats.unneeded += u64::from(alone.ending == Ending::Success);
                    }
                    EventKind::Takeover => {
                        stats.takeovers += 1;
                        if asked_at.take().is_some() {
                            stats.asked += 1;
                        } else if file.info.protocol == "robot_gated" {
                            stats.missed += 1;
                        }
                    }
                    EventKind::Failure
                        if file.info.protocol == "robot_gated"
                            && !event.message.starts_with("far miss") =>
                    {
                        stats.missed += 1;
                    }
                    _ => {}
                }
            }
        }
        Ok(stats)
    }

    fn round(&self, round: u32, figures: &Figures, policy: PathBuf) -> Round {
        let latency = f64::from(self.control_hz);
        Round {
            round,
            episodes: self.episodes,
            successes_with_help: self.successes,
            human_steps: self.human_steps,
            steps: self.steps,
            intervention_ratio: self.human_steps as f64 / self.steps.max(1) as f64,
            takeovers: self.takeovers,
            supervisor_burden: self.takeovers as f64 * latency + self.human_steps as f64,
            asked: self.asked,
            missed: self.missed,
            help_requests: self.help_requests,
            unneeded_requests: self.unneeded,
            labelled_steps_so_far: self.labelled_so_far,
            success_rate: figures.success_rate,
            mean_steps: figures.mean_steps,
            policy,
        }
    }
}

/// The rounds as a table.
pub fn print_table(rounds: &[Round]) {
    println!(
        "{:>5} {:>9} {:>10} {:>8} {:>8} {:>10} {:>9} {:>7} {:>7} {:>8} {:>10} {:>8}",
        "round",
        "episodes",
        "succeeded",
        "human",
        "alpha",
        "burden B",
        "labelled",
        "asked",
        "missed",
        "unneeded",
        "held-out",
        "length"
    );
    for r in rounds {
        println!(
            "{:>5} {:>9} {:>10} {:>8} {:>8.3} {:>10.0} {:>9} {:>7} {:>7} {:>8} {:>9.0}% {:>8.1}",
            r.round,
            r.episodes,
            r.successes_with_help,
            r.human_steps,
            r.intervention_ratio,
            r.supervisor_burden,
            r.labelled_steps_so_far,
            r.asked,
            r.missed,
            r.unneeded_requests,
            100.0 * r.success_rate,
            r.mean_steps
        );
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::DaggerArgs;

    /// `tandem dagger`'s options alone.
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: DaggerArgs,
    }

    fn members(line: &[&str]) -> usize {
        let argv = ["dagger", "--out", "runs"].iter().chain(line);
        Cli::try_parse_from(argv)
            .expect("the options parse")
            .args
            .members()
    }

    /// Without `--members` a loop fits the task's networks a round: one on lift, five on
    /// door; `--members` overrides either.
    #[test]
    fn a_loop_fits_the_tasks_networks_unless_told_how_many() {
        assert_eq!(members(&["--task", "lift"]), 1);
        assert_eq!(members(&["--task", "door"]), 5);
        assert_eq!(members(&["--task", "door", "--members", "2"]), 2);
        assert_eq!(members(&["--task", "lift", "--members", "3"]), 3);
    }
}
