//! `tandem record`: the scripted expert's episodes recorded headless into a dataset folder,
//! with a progress bar.

use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tandem_protocols::episode::{
    ChunkCompression, DatasetDescription, EpisodeInfo, WriteConfig, recover_folder,
};
use tandem_protocols::expert_recording::{CameraSource, record_expert_episode};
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
    /// Camera images: `none`, or `test-pattern` (synthetic frames, not renders) for every
    /// task camera.
    #[arg(long, default_value = "none", value_parser = parse_cameras)]
    cameras: CameraSource,
    /// Pace at this multiple of real time (0 = as fast as possible).
    #[arg(long, default_value_t = 0.0)]
    speed: f64,
    /// Also write a JSON report of what was recorded (for checking consumers).
    #[arg(long)]
    report: Option<PathBuf>,
}

fn parse_cameras(text: &str) -> Result<CameraSource, String> {
    match text {
        "none" => Ok(CameraSource::None),
        "test-pattern" => Ok(CameraSource::TestPattern),
        _ => Err(format!(
            "unknown camera source `{text}` (known: none, test-pattern)"
        )),
    }
}

pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the dataset folder {}", args.out.display()))?;
    super::episodes::recover_with_report(&args.out, recover_folder(&args.out)?);
    let dataset = args
        .out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    if DatasetDescription::read(&args.out)?.is_none() {
        DatasetDescription {
            name: dataset.clone(),
            task: args.task.name().into(),
            protocol: "demo".into(),
            round: 0,
            notes: String::new(),
        }
        .write(&args.out)?;
    }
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
        let start_time_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let mut params = std::collections::BTreeMap::new();
        params.insert("noise".to_string(), args.noise.to_string());
        params.insert(
            "inject".to_string(),
            args.inject
                .map(|f| f.name().to_string())
                .unwrap_or_default(),
        );
        let info = EpisodeInfo {
            episode_id: format!(
                "{}-{seed:05}-{:x}",
                args.task.name(),
                start_time_ns / 1_000_000
            ),
            dataset: dataset.clone(),
            task: args.task.name().into(),
            robot: env.description().name.clone(),
            protocol: "demo".into(),
            protocol_params: params,
            operator: args.operator.clone(),
            seed,
            control_hz: env.config().control_hz,
            cameras: match args.cameras {
                CameraSource::None => Vec::new(),
                CameraSource::TestPattern => env.cameras().into_iter().map(|c| c.name).collect(),
            },
            instruction: env.task().instruction().into(),
            start_time_ns,
            app_version: env!("CARGO_PKG_VERSION").into(),
        };
        let period = Duration::from_secs_f64(f64::from(env.control_period()));
        let episode_start = Instant::now();
        let speed = args.speed;
        let recorded = record_expert_episode(
            &mut env,
            &mut expert,
            &args.out,
            &info,
            &config,
            args.cameras,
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
