//! `tandem monitor fit | eval | show`: a runtime monitor fitted on a dataset folder,
//! evaluated over one, or described.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use tandem_monitor::calibrate::DEFAULT_FALSE_ALARMS;
use tandem_monitor::data::{EpisodeData, load_folder};
use tandem_monitor::eval::{Evaluation, RuleFigures, evaluate_folder, thrifty_for_budget};
use tandem_monitor::file::{MANIFEST_EXTENSION, Manifest, MonitorFile, MonitorKind, save, stem};
use tandem_monitor::fit::{FitConfig, Progress, calibrate_on as calibrate_on_rollouts, fit};
use tandem_monitor::returns::{Distance, ReturnSpec};
use tandem_protocols::protocol::robot_gated::RobotGatedParams;

/// Options of `tandem monitor`.
#[derive(Args, Debug)]
pub struct MonitorArgs {
    #[command(subcommand)]
    action: MonitorAction,
}

#[derive(Subcommand, Debug)]
enum MonitorAction {
    /// Fit a built-in monitor on a dataset folder's episodes.
    Fit {
        /// The dataset folder.
        dataset: PathBuf,
        /// value (BCVA returns), failure (Sirius's three classes) or novelty (nearest
        /// neighbours to successful states).
        #[arg(long, value_parser = parse_kind)]
        kind: MonitorKind,
        /// The manifest to write (`NAME.monitor.json`; the weights go beside it).
        #[arg(short, long)]
        out: PathBuf,
        /// BCVA's discount per step of distance.
        #[arg(long, default_value_t = ReturnSpec::default().gamma, value_parser = parse_gamma)]
        gamma: f64,
        /// BCVA's distance: time or kinematic.
        #[arg(long, default_value = "time", value_parser = parse_distance)]
        distance: Distance,
        /// Passes over the training steps.
        #[arg(long, default_value_t = FitConfig::new(MonitorKind::Value).epochs)]
        epochs: usize,
        /// Seed of the initialisation and the batches.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Networks a value or failure monitor fits, each from its own seed, whose outputs
        /// it averages: one network's held-out figures turn on its seed, five are steadier
        /// and take about 2.3 times as long to fit.
        #[arg(long, default_value_t = tandem_monitor::fit::MLP_MEMBERS, value_parser = super::args::parse_members)]
        members: usize,
        /// Read the robot's state alone, not also where the task's objects are from the tool
        /// (the objects' `/tf` frames).
        #[arg(long)]
        robot_only: bool,
        /// Store ThriftyDAgger's rule for this intervention budget instead of the kind's
        /// default: ask on the (1 − budget) quantile of the fitted monitor's novelty and
        /// risk over the dataset, return below the median risk when the actions agree.
        #[arg(long, value_parser = parse_budget)]
        budget: Option<f64>,
        /// Calibrate the rule for at most this share of false alarms on successful
        /// stretches, on cross-fitted validation parts of the episodes (or on the rollouts
        /// of `--calibrate-on`).
        #[arg(long, default_value_t = DEFAULT_FALSE_ALARMS, value_parser = parse_false_alarms, conflicts_with = "seed_thresholds")]
        false_alarms: f64,
        /// Keep the seed's default thresholds (BCVA ε = −0.15 for 2 s; Sirius K = 5 of 10,
        /// β = 0.6) instead of calibrating them.
        #[arg(long)]
        seed_thresholds: bool,
        /// Calibrate the rule on the rollouts in this dataset folder instead of the training
        /// episodes: the policy driving as it will be monitored (e.g. `tandem eval --out`),
        /// with both outcomes among them. Corrected episodes are cleaner than a policy's
        /// own rollouts, and a rule chosen on them can alarm on most of its successes.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["seed_thresholds", "budget"])]
        calibrate_on: Option<PathBuf>,
    },
    /// Evaluate a monitor over a dataset folder: confusion matrices over a threshold grid,
    /// lead times, IOU / DCI against the human's labels, ROHE.
    Eval {
        /// The dataset folder.
        dataset: PathBuf,
        /// The monitor's manifest.
        #[arg(long)]
        monitor: PathBuf,
        /// Also write the evaluation as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// What a monitor file holds.
    Show {
        /// The monitor's manifest.
        monitor: PathBuf,
    },
}

fn parse_kind(text: &str) -> Result<MonitorKind, String> {
    text.parse()
        .map_err(|_| format!("unknown monitor kind `{text}` (known: value, failure, novelty)"))
}

fn parse_false_alarms(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(share) if (0.0..1.0).contains(&share) => Ok(share),
        _ => Err(format!(
            "the false-alarm budget is a share of successful stretches in [0, 1), got `{text}`"
        )),
    }
}

fn parse_budget(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(b) if b > 0.0 && b < 1.0 => Ok(b),
        _ => Err(format!(
            "the budget is a share of steps in (0, 1), got `{text}`"
        )),
    }
}

pub(super) fn parse_gamma(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(g) if g > 0.0 && g <= 1.0 => Ok(g),
        _ => Err(format!("gamma must be in (0, 1], got `{text}`")),
    }
}

fn parse_distance(text: &str) -> Result<Distance, String> {
    match text {
        "time" => Ok(Distance::Time),
        "kinematic" => Ok(Distance::Kinematic),
        _ => Err(format!(
            "unknown distance `{text}` (known: time, kinematic)"
        )),
    }
}

pub fn run(args: MonitorArgs) -> anyhow::Result<()> {
    match args.action {
        MonitorAction::Fit {
            dataset,
            kind,
            out,
            gamma,
            distance,
            epochs,
            seed,
            members,
            robot_only,
            budget,
            false_alarms,
            seed_thresholds,
            calibrate_on,
        } => {
            let episodes = load_dataset(&dataset)?;
            // Read and checked first: a folder that cannot calibrate costs no fit.
            let rollouts = calibrate_on.as_deref().map(load_dataset).transpose()?;
            if let (Some(rollouts), Some(dir), Some(first)) =
                (&rollouts, &calibrate_on, episodes.first())
            {
                check_rollouts(rollouts, &episodes, first, dir)?;
            }
            let mut config = FitConfig::new(kind);
            config.returns = ReturnSpec { gamma, distance };
            config.epochs = epochs;
            config.seed = seed;
            config.members = members;
            config.objects = !robot_only;
            config.false_alarms = (!seed_thresholds && budget.is_none() && rollouts.is_none())
                .then_some(false_alarms);
            anyhow::ensure!(
                out.to_string_lossy()
                    .ends_with(&format!(".{MANIFEST_EXTENSION}")),
                "{}: a monitor manifest is named NAME.{MANIFEST_EXTENSION}",
                out.display()
            );
            let bar = ProgressBar::new(config.epochs as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "fitting {bar:30} {pos}/{len} epochs (of every network) · {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let started = Instant::now();
            let fitted = fit(
                &episodes,
                &config,
                &stem(&out),
                &dataset.display().to_string(),
                |p| match p {
                    Progress::Epoch { done, of, loss } => {
                        bar.set_length(of as u64);
                        bar.set_position(done as u64);
                        bar.set_message(format!("loss {loss:.4}"));
                    }
                    Progress::Index => bar.set_message("building the neighbour index"),
                    Progress::Calibrating { fold, of } => {
                        bar.set_message(format!("calibrating the rule: part {fold} of {of}"))
                    }
                },
            )?;
            bar.finish_and_clear();
            let mut fitted = fitted;
            if let (Some(rollouts), Some(dir)) = (&rollouts, &calibrate_on) {
                calibrate_on_rollouts(
                    &mut fitted,
                    rollouts,
                    false_alarms,
                    &dir.display().to_string(),
                )?;
            }
            let fitting = started.elapsed();
            save(&out, &fitted.manifest, &fitted.weights)?;
            let mut manifest = fitted.manifest;
            if let Some(budget) = budget {
                let agreement = RobotGatedParams::default().return_agreement;
                manifest.rule = thrifty_for_budget(
                    &MonitorFile::load(&out)?,
                    &episodes,
                    budget,
                    f64::from(agreement),
                )?;
                manifest.write(&out)?;
            }
            println!(
                "fitted a {} monitor on {} episodes in {:.2} s → {}",
                <&str>::from(kind),
                episodes.len(),
                fitting.as_secs_f64(),
                out.display()
            );
            for (name, value) in &manifest.provenance.figures {
                println!("  {name}: {value:.4}");
            }
            println!("  rule: {:?}", manifest.rule);
            print_calibration(&manifest);
            Ok(())
        }
        MonitorAction::Eval {
            dataset,
            monitor,
            json,
        } => {
            let bar = reading_bar();
            let evaluation = evaluate_folder(&monitor, &dataset, |done, of| {
                bar.set_length(of as u64);
                bar.set_position(done as u64);
            })?;
            bar.finish_and_clear();
            print_evaluation(&evaluation);
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&evaluation)? + "\n")
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(())
        }
        MonitorAction::Show { monitor } => show(&monitor),
    }
}

/// `tandem monitor show`: what a monitor file holds, and how its rule was chosen.
fn show(monitor: &Path) -> anyhow::Result<()> {
    let file = MonitorFile::load(monitor)?;
    let m = &file.manifest;
    println!("{}", monitor.display());
    println!(
        "  kind {} · {} features ({}) of {} at {} · history {} · {} Hz",
        <&str>::from(m.kind),
        m.features.width(),
        m.features.describe(),
        m.features.robot,
        m.features.task,
        m.history,
        m.control_hz
    );
    println!("  rule {:?}", m.rule);
    print_calibration(m);
    println!("  model {:?}", m.model);
    let p = &m.provenance;
    println!(
        "  fitted by {} on {} ({} episodes, hash {})",
        p.trainer, p.dataset, p.episodes, p.dataset_hash
    );
    for (name, value) in &p.figures {
        println!("  {name}: {value:.4}");
    }
    Ok(())
}

/// How the manifest's rule was chosen, and the warning a user must see before deploying it.
fn print_calibration(manifest: &Manifest) {
    match &manifest.calibration {
        Some(calibration) => {
            println!("  {}", calibration.summary());
            if let Some(warning) = calibration.warning() {
                eprintln!("warning: {warning}");
            }
        }
        None => println!("  the rule was given, not calibrated"),
    }
}

/// Refuses calibration rollouts (`dir`) of another robot or task than the training set's
/// `first` episode, or that are training episodes too (the rule would be chosen on what the
/// model learnt from), naming the file.
fn check_rollouts(
    rollouts: &[EpisodeData],
    episodes: &[EpisodeData],
    first: &EpisodeData,
    dir: &Path,
) -> anyhow::Result<()> {
    let (robot, task) = (&first.info.robot, &first.info.task);
    if let Some(other) = rollouts
        .iter()
        .find(|e| &e.info.robot != robot || &e.info.task != task)
    {
        anyhow::bail!(
            "{} (in --calibrate-on {}) is {} at {}; the training episodes are {robot} at {task}",
            other.path.display(),
            dir.display(),
            other.info.robot,
            other.info.task
        );
    }
    let training: std::collections::BTreeSet<&str> = episodes
        .iter()
        .map(|e| e.info.episode_id.as_str())
        .collect();
    if let Some(shared) = rollouts
        .iter()
        .find(|e| training.contains(e.info.episode_id.as_str()))
    {
        anyhow::bail!(
            "{} (in --calibrate-on {}) is also a training episode: calibrate on rollouts the monitor does not learn from",
            shared.path.display(),
            dir.display()
        );
    }
    Ok(())
}

/// Every episode of a dataset folder, with a progress bar.
pub(super) fn load_dataset(dir: &Path) -> anyhow::Result<Vec<EpisodeData>> {
    let bar = reading_bar();
    let episodes = load_folder(dir, |done, of| {
        bar.set_length(of as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    Ok(episodes)
}

/// The progress bar of reading a dataset's episodes.
fn reading_bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("reading {bar:30} {pos}/{len} episodes")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

fn print_figures(label: &str, f: &RuleFigures) {
    println!("{label:<14} {f}");
}

fn print_evaluation(e: &Evaluation) {
    println!(
        "{} over {} episodes ({} failures)",
        e.monitor, e.episodes, e.failures
    );
    let c = &e.at_rule.confusion;
    println!(
        "confusion at the monitor's rule: TP {} · FP {} · TN {} · FN {}",
        c.true_positives, c.false_positives, c.true_negatives, c.false_negatives
    );
    print_figures("at its rule", &e.at_rule);
    if let Some(best) = e.grid.best() {
        print_figures("best of grid", best);
        println!("  (best rule: {:?})", best.rule);
    }
    println!(
        "F1 over {} (rows) × {} (columns):",
        e.grid.row_name, e.grid.column_name
    );
    print!("{:>9}", "");
    for c in &e.grid.columns {
        print!("{c:>7.2}");
    }
    println!();
    for (r, row) in e.grid.rows.iter().zip(&e.grid.cells) {
        print!("{r:>9.3}");
        for cell in row {
            print!("{:>7.2}", cell.f1);
        }
        println!();
    }
    println!(
        "IOU {} · DCI {} · normalised ROHE {:.3}",
        e.iou
            .map(|v| format!("{v:.3}"))
            .unwrap_or_else(|| "-".into()),
        e.dci
            .map(|v| format!("{v:.1} steps"))
            .unwrap_or_else(|| "-".into()),
        e.rohe
    );
}
