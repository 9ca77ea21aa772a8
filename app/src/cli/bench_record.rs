//! `tandem bench record`: the episode writer's throughput with two 640×360 rgb8 cameras at
//! 20 Hz plus state, for each chunk compression; the time to finish an episode; the file size
//! against the payload; and the time to list a 10,000-episode folder.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use tandem_protocols::capture::{self, StepInput};
use tandem_protocols::episode::{
    ActionSource, CameraFrame, ChunkCompression, EpisodeInfo, EpisodeMessage, EpisodeWriter,
    ImageKind, Label, Listing, Recorder, Termination, WriteConfig,
};
use tandem_protocols::test_pattern;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::task::TaskKind;

/// Distinct frames per camera cycled through (generating them is not what is measured).
const FRAMES: usize = 40;

pub fn run(steps: u32, listing_episodes: usize, dir: &Path) -> anyhow::Result<()> {
    println!(
        "machine: {} · build: {} · folder: {}",
        super::bench::cpu_model(),
        super::bench::build_profile(),
        dir.display()
    );
    let env = Env::new(EnvConfig::new(TaskKind::Lift, 0))?;
    let cameras = env.cameras();
    let state = capture::step_frame(&env, step_input());
    println!(
        "{} steps of {} cameras ({}×{} rgb8) + state per run, fed as fast as possible",
        steps,
        cameras.len(),
        cameras[0].width,
        cameras[0].height
    );
    println!(
        "{:<18} {:<7} {:>8} {:>9} {:>10} {:>11} {:>7} {:>11}",
        "frames", "chunks", "MB/s", "msgs/s", "finish ms", "file/payl.", "waits", "episode MB"
    );
    for (frames_name, noise) in [
        ("render (clean)", test_pattern::RENDER_NOISE),
        ("camera (±3 noise)", test_pattern::CAMERA_NOISE),
    ] {
        let frames: Vec<Vec<_>> = cameras
            .iter()
            .map(|c| {
                (0..FRAMES)
                    .map(|i| {
                        let s = i as f32 / FRAMES as f32;
                        test_pattern::image(c, [0.5, s - 0.5, 0.1 + 0.3 * s], i as u32, noise)
                    })
                    .collect()
            })
            .collect();
        for compression in ChunkCompression::ALL {
            let work = tempfile::tempdir_in(dir).context("creating a scratch folder")?;
            let config = WriteConfig {
                compression,
                ..WriteConfig::default()
            };
            let info = info(&format!("bench-{}", compression.name()), &cameras);
            let mut recorder = Recorder::start(work.path(), &info, None, &config)?;
            let started = Instant::now();
            for i in 0..steps {
                let mut frame = state.clone();
                frame.step.step = i;
                frame.step.t = f64::from(i + 1) * 0.05;
                let t = frame.step.t;
                recorder.send(EpisodeMessage::Step(Box::new(frame)))?;
                for (c, camera) in cameras.iter().enumerate() {
                    recorder.send(EpisodeMessage::Image(Box::new(CameraFrame {
                        camera: camera.name.clone(),
                        kind: ImageKind::Color,
                        step: i,
                        t,
                        image: frames[c][i as usize % FRAMES].clone(),
                    })))?;
                }
            }
            // Throughput counts until the writer has caught up; finishing is timed from an
            // empty queue, as at the end of a live episode.
            while recorder.stats().written < recorder.stats().sent {
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
            let seconds = started.elapsed().as_secs_f64();
            let stats = recorder.stats();
            let finishing = Instant::now();
            let finished = recorder.finish(label())?;
            let finish_ms = finishing.elapsed().as_secs_f64() * 1e3;
            println!(
                "{:<18} {:<7} {:>8.0} {:>9.0} {:>10.1} {:>11.3} {:>7} {:>11.1}",
                frames_name,
                compression.name(),
                finished.payload_bytes as f64 / 1e6 / seconds,
                finished.messages as f64 / seconds,
                finish_ms,
                finished.file_bytes as f64 / finished.payload_bytes as f64,
                stats.backpressure_events,
                finished.file_bytes as f64 / 1e6
            );
        }
    }
    println!(
        "(MB/s: encoded payload per wall second; waits: messages that found the queue full, as \
         the feeder outruns the writer; real recording feeds 20 Hz)"
    );

    let folder = tempfile::tempdir_in(dir).context("creating a scratch folder")?;
    let template = {
        let mut writer = EpisodeWriter::create(
            folder.path(),
            &info("template", &[]),
            Some(&capture::robot_file(&env)),
            &WriteConfig::default(),
        )?;
        for i in 0..200 {
            let mut frame = state.clone();
            frame.step.step = i;
            frame.step.t = f64::from(i + 1) * 0.05;
            writer.write(EpisodeMessage::Step(Box::new(frame)))?;
        }
        writer.finish(&label())?
    };
    for i in 1..listing_episodes {
        std::fs::copy(
            &template.path,
            folder.path().join(format!("episode-{i:05}.mcap")),
        )
        .context("copying the listing fixture")?;
    }
    let started = Instant::now();
    let listing = Listing::read(folder.path())?;
    let seconds = started.elapsed().as_secs_f64();
    anyhow::ensure!(
        listing.episodes().count() == listing_episodes,
        "the listing read {} of {listing_episodes} episodes",
        listing.episodes().count()
    );
    println!(
        "listing {listing_episodes} episodes of 200 steps ({:.0} KB each): {:.0} ms ({:.0} µs per episode, warm page cache)",
        template.file_bytes as f64 / 1e3,
        seconds * 1e3,
        seconds * 1e6 / listing_episodes as f64
    );
    Ok(())
}

fn step_input() -> StepInput {
    StepInput {
        action: vec![0.0; 9],
        action_source: ActionSource::Policy,
        policy_action: None,
        human_action: None,
        reward: 0.0,
        phase: "bench".into(),
        intervention: false,
        done: false,
    }
}

fn info(id: &str, cameras: &[tandem_sim::task::CameraSpec]) -> EpisodeInfo {
    EpisodeInfo {
        episode_id: id.into(),
        dataset: "bench".into(),
        task: "lift".into(),
        robot: "arm7".into(),
        protocol: "demo".into(),
        protocol_params: Default::default(),
        operator: "bench".into(),
        seed: 0,
        control_hz: 20,
        cameras: cameras.iter().map(|c| c.name.clone()).collect(),
        instruction: String::new(),
        start_time_ns: 1_700_000_000_000_000_000,
        app_version: env!("CARGO_PKG_VERSION").into(),
    }
}

fn label() -> Label {
    Label {
        success: true,
        termination: Termination::Success,
        failure_reason: String::new(),
        labeler: "bench".into(),
    }
}
