//! `tandem record`: episodes of any protocol recorded headless into a dataset folder by the
//! scripted operators, through the step engine, with a progress bar.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use indicatif::{HumanBytes, ProgressBar, ProgressStyle};
use tandem_episode::{ChunkCompression, LabelRule, WriteConfig};
use tandem_policy::PolicyPace;
use tandem_protocols::camera_feed::{CameraFeed, TestPatternFeed};
use tandem_session::headless::{Next, RecordedEpisode, record_episode};

use super::args::{Headless, VideoArgs, parse_compression, parse_speed, say};
use crate::render_feed::{CameraPacing, RenderedFeed};

/// Options of `tandem record`.
#[derive(Args, Debug)]
pub struct RecordArgs {
    /// The task, the protocol and its policy.
    #[command(flatten)]
    scenario: Headless,
    /// Episodes to record; episode i uses seed `seed + i`.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Dataset folder (created if needed).
    #[arg(long, default_value = "datasets/demo")]
    out: PathBuf,
    /// Policy steps before a takeover labelled `failure` (Sirius's pre-intervention window).
    #[arg(long, default_value_t = LabelRule::default().pre_intervention_steps)]
    pre_intervention: u32,
    /// Chunk compression: lz4, zstd or none.
    #[arg(long, default_value = "lz4", value_parser = parse_compression)]
    compression: ChunkCompression,
    /// How camera images are stored.
    #[command(flatten)]
    video: VideoArgs,
    /// Camera images of every task camera: `rendered` (the app's renderer, headless),
    /// `rendered+depth` (with depth images in metres), `test-pattern` (synthetic frames, not
    /// renders) or `none`.
    #[arg(long, default_value = "rendered", value_parser = parse_cameras)]
    cameras: CameraChoice,
    /// Pace at this multiple of real time (0 = as fast as possible).
    #[arg(long, default_value_t = 0.0, value_parser = parse_speed)]
    speed: f64,
    /// Also write a JSON report of what was recorded (for checking consumers).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Parallel jobs, each recording a contiguous range of the seeds into the dataset.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    jobs: u64,
}

/// Where `tandem record` takes its images from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraChoice {
    None,
    Rendered { depth: bool },
    TestPattern,
}

pub(super) fn parse_cameras(text: &str) -> Result<CameraChoice, String> {
    match text {
        "none" => Ok(CameraChoice::None),
        "rendered" => Ok(CameraChoice::Rendered { depth: false }),
        "rendered+depth" => Ok(CameraChoice::Rendered { depth: true }),
        "test-pattern" => Ok(CameraChoice::TestPattern),
        _ => Err(format!(
            "unknown camera source `{text}` (known: rendered, rendered+depth, test-pattern, none)"
        )),
    }
}

impl CameraChoice {
    /// The feed, or `None` for state-only recordings.
    pub(super) fn feed(self) -> anyhow::Result<Option<Box<dyn CameraFeed>>> {
        Ok(match self {
            CameraChoice::None => None,
            CameraChoice::Rendered { depth } => Some(Box::new(
                RenderedFeed::headless(depth, CameraPacing::Burst)
                    .context("starting the headless renderer")?,
            )),
            CameraChoice::TestPattern => Some(Box::new(TestPatternFeed)),
        })
    }
}

pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    crate::signals::install().context("installing the SIGTERM / SIGINT handlers")?;
    let seeds = super::jobs::seeds(args.seed, args.episodes)?;
    let mut spec = args.scenario.spec(args.seed);
    spec.dataset = args.out.clone();
    spec.write = WriteConfig {
        compression: args.compression,
        video: args.video.codec(),
        labels: LabelRule {
            pre_intervention_steps: args.pre_intervention,
        },
        ..WriteConfig::default()
    };
    if args.speed == 0.0 {
        spec.policy_pace = PolicyPace::Unpaced;
    }
    // The robot, the policy and the monitor first: one that cannot do the task leaves the
    // dataset untouched.
    let (first, notices) = spec.engine(None, None)?;
    say(&notices);
    drop(first);
    let (dataset, notices) = spec.open_dataset()?;
    say(&notices);
    let bar = ProgressBar::new(args.episodes);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes · {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let successes = std::sync::atomic::AtomicU64::new(0);
    let started = Instant::now();
    let recorded = super::jobs::run(seeds, args.jobs as usize, |range| {
        let mut spec = spec.clone();
        spec.seed = range.start;
        let (mut engine, _) = spec.engine(None, args.cameras.feed()?)?;
        let mut recorded = Vec::new();
        for seed in range {
            let episode = record_one(&mut engine, &dataset, &spec, seed, args.speed)?;
            let succeeded = successes.fetch_add(
                u64::from(episode.file.outcome.success),
                std::sync::atomic::Ordering::Relaxed,
            ) + u64::from(episode.file.outcome.success);
            bar.suspend(|| {
                println!("{}", line(&episode));
                if let Some(stalled) = &episode.summary.stalled {
                    println!("  stalled: {stalled}");
                }
            });
            if let Some(stopped) = &episode.summary.monitor_stopped {
                anyhow::bail!(
                    "{stopped}; {} is kept (a monitor_stopped event marks where), and no more episodes are recorded with it",
                    episode.file.path.display()
                );
            }
            bar.inc(1);
            bar.set_message(format!("{succeeded} succeeded"));
            let cameras: Vec<String> = engine
                .cameras()
                .map(|f| {
                    f.cameras(engine.env())
                        .into_iter()
                        .map(|c| c.name)
                        .collect()
                })
                .unwrap_or_default();
            recorded.push((episode, cameras));
        }
        Ok(recorded)
    })?;
    bar.finish_and_clear();
    let bytes: u64 = recorded.iter().map(|(e, _)| e.file.file_bytes).sum();
    println!(
        "{} episodes, {} succeeded, {} in {:.1} s → {}",
        args.episodes,
        successes.into_inner(),
        HumanBytes(bytes),
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    if let Some(path) = &args.report {
        let report: Vec<serde_json::Value> = recorded
            .iter()
            .map(|(episode, cameras)| report_entry(episode, cameras, args.scenario.protocol))
            .collect();
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Records the episode of `seed` with `engine`, paced at `speed` × real time (0: as fast as
/// possible). Once a signal asked to finish ([`crate::signals`], installed by `record`), the
/// episode being recorded is kept as `abort` (reason `closed`) and an error names it.
pub(super) fn record_one(
    engine: &mut tandem_protocols::engine::Engine,
    dataset: &tandem_session::dataset::Dataset,
    spec: &tandem_session::SessionSpec,
    seed: u64,
    speed: f64,
) -> anyhow::Result<RecordedEpisode> {
    if crate::signals::close_requested() {
        anyhow::bail!("interrupted before the episode of seed {seed}: it was not recorded");
    }
    engine
        .reset(seed)
        .with_context(|| format!("resetting to seed {seed}"))?;
    let period = Duration::from_secs_f64(f64::from(engine.env().control_period()));
    let episode_start = Instant::now();
    let episode = record_episode(engine, dataset, &spec.write, |_, record| {
        if speed > 0.0 {
            let due = period.mul_f64(f64::from(record.step + 1) / speed);
            if let Some(wait) = due.checked_sub(episode_start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        if crate::signals::close_requested() {
            Next::Stop
        } else {
            Next::Continue
        }
    })
    .with_context(|| format!("recording the episode of seed {seed}"))?;
    if episode.summary.stopped {
        anyhow::bail!(
            "interrupted: {} is kept with its {} steps, labelled abort (closed); no more episodes are recorded",
            episode.file.path.display(),
            episode.summary.steps
        );
    }
    Ok(episode)
}

/// The line `record` prints for a recorded episode.
fn line(episode: &RecordedEpisode) -> String {
    let outcome = &episode.file.outcome;
    format!(
        "{}  {:<9} {:<16} {:>4} steps  {:>2} interventions  {:>9}{}",
        episode.file.path.display(),
        outcome.termination.name(),
        outcome.failure_reason,
        outcome.num_steps,
        outcome.num_interventions,
        HumanBytes(episode.file.file_bytes).to_string(),
        match outcome.checks.get("vbt_valid") {
            Some(valid) => format!(
                "  vbt_valid {valid}{}",
                outcome
                    .checks
                    .get("near_miss_m")
                    .map(|d| format!(" · near miss {d} m"))
                    .unwrap_or_default()
            ),
            None => String::new(),
        }
    )
}

/// The report's entry of a recorded episode (what consumers check the file against).
fn report_entry(
    episode: &RecordedEpisode,
    cameras: &[String],
    protocol: tandem_protocols::protocol::ProtocolKind,
) -> serde_json::Value {
    let outcome = &episode.file.outcome;
    serde_json::json!({
        "path": episode.file.path,
        "episode_id": episode.file.path.file_stem().map(|s| s.to_string_lossy().into_owned()),
        "protocol": protocol.name(),
        "success": outcome.success,
        "termination": outcome.termination.name(),
        "failure_reason": outcome.failure_reason,
        "num_steps": outcome.num_steps,
        "num_interventions": outcome.num_interventions,
        "total_reward": outcome.total_reward,
        "checks": outcome.checks,
        "final_obs_state": episode.summary.final_obs_state,
        "stalled": episode.summary.stalled,
        "cameras": cameras,
        "images_per_camera": episode.images,
    })
}
