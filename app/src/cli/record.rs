//! `tandem record`: the scripted expert's episodes recorded headless into a dataset folder,
//! with a progress bar.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tandem_protocols::camera_feed::{CameraFeed, TestPatternFeed};
use tandem_protocols::episode::{ChunkCompression, WriteConfig};
use tandem_protocols::expert_recording::record_expert_episode;
use tandem_protocols::recording::Dataset;

use crate::render_feed::{CameraPacing, RenderedFeed};
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::task::{FailureReason, TaskKind};

use super::run::{parse_failure, parse_task};

/// Options of `tandem record`.
#[derive(Args, Debug)]
pub struct RecordArgs {
    /// Task: lift or door.
    #[arg(long, default_value = "lift", value_parser = parse_task)]
    task: TaskKind,
    /// Who drives: only `expert` (the scripted expert) headless.
    #[arg(long, default_value = "expert", value_parser = ["expert"])]
    operator: String,
    /// Episodes to record; episode i uses seed `seed + i`.
    #[arg(long, default_value_t = 1)]
    episodes: u64,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Dataset folder (created if needed).
    #[arg(long, default_value = "datasets/demo")]
    out: PathBuf,
    /// Failure for the expert to produce first (e.g. missed_grasp).
    #[arg(long, value_parser = parse_failure)]
    inject: Option<FailureReason>,
    /// Noise on the expert's linear command (m/s, standard deviation).
    #[arg(long, default_value_t = 0.0)]
    noise: f32,
    /// Chunk compression: lz4, zstd or none.
    #[arg(long, default_value = "lz4")]
    compression: ChunkCompression,
    /// Camera images of every task camera: `rendered` (the app's renderer, headless),
    /// `rendered+depth` (with depth images in metres), `test-pattern` (synthetic frames, not
    /// renders) or `none`.
    #[arg(long, default_value = "rendered", value_parser = parse_cameras)]
    cameras: CameraChoice,
    /// Pace at this multiple of real time (0 = as fast as possible).
    #[arg(long, default_value_t = 0.0)]
    speed: f64,
    /// Also write a JSON report of what was recorded (for checking consumers).
    #[arg(long)]
    report: Option<PathBuf>,
}

/// Where `tandem record` takes its images from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraChoice {
    None,
    Rendered { depth: bool },
    TestPattern,
}

fn parse_cameras(text: &str) -> Result<CameraChoice, String> {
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
    fn feed(self) -> anyhow::Result<Option<Box<dyn CameraFeed>>> {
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
    let (dataset, recoveries) = Dataset::open(&args.out, args.task.name(), "demo")
        .with_context(|| format!("opening the dataset folder {}", args.out.display()))?;
    super::episodes::recover_with_report(&args.out, recoveries);
    let mut feed = args.cameras.feed()?;
    let config = WriteConfig {
        compression: args.compression,
        ..WriteConfig::default()
    };
    let bar = ProgressBar::new(args.episodes);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes · {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut report = Vec::new();
    let (mut successes, mut bytes) = (0u64, 0u64);
    let started = Instant::now();
    for i in 0..args.episodes {
        let seed = args.seed + i;
        let mut env =
            Env::new(EnvConfig::new(args.task, seed)).context("building the environment")?;
        let mut expert = Expert::new(
            &env,
            ExpertConfig {
                noise: args.noise,
                inject: args.inject,
                recover: true,
                seed,
            },
        )?;
        let mut params = std::collections::BTreeMap::new();
        params.insert("noise".to_string(), args.noise.to_string());
        params.insert(
            "inject".to_string(),
            args.inject
                .map(|f| f.name().to_string())
                .unwrap_or_default(),
        );
        if let Some(feed) = &feed {
            params.insert("camera_source".to_string(), feed.name().to_string());
        }
        let cameras = feed
            .as_ref()
            .map(|f| f.cameras(&env).into_iter().map(|c| c.name).collect())
            .unwrap_or_default();
        let info = dataset.episode_info(&env, &args.operator, "demo", params, cameras);
        let period = Duration::from_secs_f64(f64::from(env.control_period()));
        let episode_start = Instant::now();
        let speed = args.speed;
        let recorded = record_expert_episode(
            &mut env,
            &mut expert,
            &args.out,
            &info,
            &config,
            feed.as_mut().map(|f| f.as_mut() as &mut dyn CameraFeed),
            |step| {
                if speed > 0.0 {
                    let due = period.mul_f64(f64::from(step + 1) / speed);
                    if let Some(wait) = due.checked_sub(episode_start.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
            },
        )
        .with_context(|| format!("recording episode {} (seed {seed})", info.episode_id))?;
        let outcome = &recorded.file.outcome;
        successes += outcome.success as u64;
        bytes += recorded.file.file_bytes;
        bar.suspend(|| {
            println!(
                "{}  {:<9} {:<16} {:>4} steps  {:>9}",
                recorded.file.path.display(),
                outcome.termination.name(),
                outcome.failure_reason,
                outcome.num_steps,
                super::episodes::human_bytes(recorded.file.file_bytes)
            )
        });
        bar.inc(1);
        bar.set_message(format!("{successes} succeeded"));
        report.push(serde_json::json!({
            "path": recorded.file.path,
            "episode_id": info.episode_id,
            "success": outcome.success,
            "termination": outcome.termination.name(),
            "failure_reason": outcome.failure_reason,
            "num_steps": outcome.num_steps,
            "num_interventions": outcome.num_interventions,
            "total_reward": outcome.total_reward,
            "final_obs_state": recorded.final_obs_state,
            "cameras": info.cameras,
            "images_per_camera": recorded.images,
        }));
    }
    bar.finish_and_clear();
    println!(
        "{} episodes, {successes} succeeded, {} in {:.1} s → {}",
        args.episodes,
        super::episodes::human_bytes(bytes),
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
