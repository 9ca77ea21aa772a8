//! `tandem bench record`: the episode writer's throughput with two 640×360 cameras at 20 Hz
//! plus state, for raw images under each chunk compression and for H.264 video, on the
//! built-in cameras' renders with and without sensor noise; the bytes per hour of robot time
//! and the video's PSNR against the frames it was given; the time to finish an episode and to
//! open it and seek to an image; a paced live run counting waits and late steps; and the time
//! to list a 10,000-episode folder.

use std::path::Path;
use std::time::{Duration, Instant};
use strum::IntoEnumIterator;

use anyhow::Context;
use foxglove::messages::RawImage;
use tandem_episode::{
    CameraFrame, ChunkCompression, EpisodeFile, EpisodeInfo, EpisodeMessage, EpisodeWriter,
    FinishedEpisode, ImageKind, Label, Listing, QueuedWriter, RobotFile, StepFrame, Termination,
    VideoCodec, WriteConfig,
};
use tandem_protocols::camera_feed::CameraFeed;
use tandem_protocols::capture;
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::test_pattern;
use tandem_session::SessionSpec;
use tandem_sim::task::CameraSpec;

/// Distinct frames per camera cycled through (generating them is not what is measured).
const FRAMES: usize = 40;
/// Control period of the recorded stream (20 Hz).
const PERIOD_S: f64 = 0.05;

/// What `tandem bench record` measures.
pub struct RecordBench<'a> {
    /// Steps per throughput run.
    pub steps: u32,
    /// Episodes in the listing folder.
    pub listing: usize,
    /// Seconds of the paced live run (0 = skip).
    pub live_seconds: u32,
    /// Scratch folder.
    pub dir: &'a Path,
}

pub fn run(bench: RecordBench) -> anyhow::Result<()> {
    println!(
        "machine: {} · build: {} · folder: {}",
        super::bench::cpu_model(),
        super::bench::build_profile(),
        bench.dir.display()
    );
    let stream = Stream::of_expert()?;
    throughput(&stream, bench.steps, bench.dir)?;
    if bench.live_seconds > 0 {
        live(&stream, bench.live_seconds, bench.dir)?;
    }
    listing(&stream, bench.listing, bench.dir)
}

/// The messages of one recorded control step, repeated with new indices; the built-in
/// cameras' renders of the expert's first steps, cycled through.
struct Stream {
    robot: RobotFile,
    cameras: Vec<CameraSpec>,
    state: StepFrame,
    /// Per camera, [`FRAMES`] rendered frames (`None`: no GPU adapter, with the reason).
    renders: Result<Vec<Vec<RawImage>>, String>,
}

impl Stream {
    /// One real step of the expert on lift through the engine: its state topics are what
    /// is repeated.
    fn of_expert() -> anyhow::Result<Self> {
        let spec = SessionSpec {
            operator: OperatorChoice::Expert,
            ..SessionSpec::default()
        };
        let (mut engine, _) = spec.engine(None, None)?;
        let record = engine
            .step(None)
            .record
            .context("the expert's first step was not taken")?;
        let env = engine.env();
        let (robot, cameras, state) = (
            capture::robot_file(env),
            env.cameras(),
            capture::step_frame(env, &record),
        );
        Ok(Self {
            renders: renders(&spec, cameras.len()),
            robot,
            cameras,
            state,
        })
    }

    /// The renders with uniform sensor noise of ±`noise` levels added (as a camera's).
    fn rendered(&self, noise: u8) -> Option<Vec<Vec<RawImage>>> {
        let mut frames = self.renders.as_ref().ok()?.clone();
        let mut state = 0x9e37_79b9u32;
        for image in frames.iter_mut().flatten() {
            if noise == 0 {
                break;
            }
            let mut data = image.data.to_vec();
            for v in &mut data {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                let d = (state % (2 * u32::from(noise) + 1)) as i32 - i32::from(noise);
                *v = (i32::from(*v) + d).clamp(0, 255) as u8;
            }
            image.data = data.into();
        }
        Some(frames)
    }

    fn frames(&self, noise: u8) -> Vec<Vec<RawImage>> {
        self.cameras
            .iter()
            .map(|c| {
                (0..FRAMES)
                    .map(|i| {
                        let s = i as f32 / FRAMES as f32;
                        test_pattern::image(c, [0.5, s - 0.5, 0.1 + 0.3 * s], i as u32, noise)
                    })
                    .collect()
            })
            .collect()
    }

    fn send_step(
        &self,
        recorder: &mut QueuedWriter,
        frames: &[Vec<RawImage>],
        i: u32,
    ) -> anyhow::Result<()> {
        let mut frame = self.state.clone();
        frame.step.step = i;
        frame.step.t = f64::from(i + 1) * PERIOD_S;
        let t = frame.step.t;
        recorder.send(EpisodeMessage::Step(Box::new(frame)))?;
        for (c, camera) in self.cameras.iter().enumerate() {
            recorder.send(EpisodeMessage::Image(Box::new(CameraFrame {
                camera: camera.name.clone(),
                kind: ImageKind::Color,
                step: i,
                t,
                image: frames[c][i as usize % FRAMES].clone(),
            })))?;
        }
        Ok(())
    }
}

/// [`FRAMES`] renders of each of the built-in cameras, the expert driving lift.
fn renders(spec: &SessionSpec, cameras: usize) -> Result<Vec<Vec<RawImage>>, String> {
    use crate::render_feed::{CameraPacing, RenderedFeed};
    let mut feed = RenderedFeed::headless(false, CameraPacing::Burst).map_err(|e| e.to_string())?;
    let (mut engine, _) = spec.engine(None, None).map_err(|e| e.to_string())?;
    let mut frames: Vec<Vec<RawImage>> = vec![Vec::new(); cameras];
    let mut names: Vec<String> = engine.env().cameras().into_iter().map(|c| c.name).collect();
    names.truncate(cameras);
    for step in 0..FRAMES as u32 {
        let t = engine.step(None).record.map_or(0.0, |r| r.t);
        let mut got = feed
            .capture(engine.env(), step, t)
            .map_err(|e| e.to_string())?;
        if step + 1 == FRAMES as u32 {
            got.extend(feed.flush().map_err(|e| e.to_string())?);
        }
        for frame in got {
            if frame.kind == ImageKind::Color
                && let Some(c) = names.iter().position(|n| *n == frame.camera)
            {
                frames[c].push(frame.image);
            }
        }
    }
    if frames.iter().any(Vec::is_empty) {
        return Err("the renderer returned no frame of a camera".to_string());
    }
    Ok(frames)
}

/// The worst PSNR (dB) of `camera`'s images in `finished` against the frames sent for them.
fn worst_psnr(finished: &FinishedEpisode, camera: &str, sent: &[RawImage]) -> anyhow::Result<f64> {
    let file = EpisodeFile::open(&finished.path)?;
    let mut worst = f64::INFINITY;
    file.for_each_image(camera, ImageKind::Color, |stored| {
        let original = &sent[stored.step as usize % sent.len()].data;
        worst = worst.min(tandem_episode::h264::psnr(original, &stored.image.data));
        std::ops::ControlFlow::Continue(())
    })?;
    Ok(worst)
}

/// Unpaced runs: the writer's sustained rate, per storage and frame kind.
fn throughput(stream: &Stream, steps: u32, dir: &Path) -> anyhow::Result<()> {
    let c = &stream.cameras[0];
    println!(
        "throughput: {steps} steps of {} cameras ({}×{} rgb8) + state per run, fed as fast as possible",
        stream.cameras.len(),
        c.width,
        c.height
    );
    if let Err(why) = &stream.renders {
        println!("no renders ({why}): the test pattern's synthetic frames stand in");
    }
    println!(
        "{:<20} {:<11} {:>7} {:>7} {:>8} {:>10} {:>9} {:>7} {:>7} {:>10} {:>7}",
        "frames",
        "storage",
        "steps/s",
        "MB/s",
        "msgs/s",
        "finish ms",
        "seek ms",
        "waits",
        "GB/h",
        "episode MB",
        "PSNR dB"
    );
    let kinds = [
        ("render", test_pattern::RENDER_NOISE),
        ("render ±3 noise", test_pattern::CAMERA_NOISE),
    ];
    let storages: Vec<(String, ChunkCompression, VideoCodec)> = ChunkCompression::iter()
        .map(|c| (format!("raw {}", c.name()), c, VideoCodec::Raw))
        .chain([(
            "h264 lz4".to_string(),
            ChunkCompression::Lz4,
            VideoCodec::default(),
        )])
        .collect();
    for (kind, noise) in kinds {
        let (frames, frames_name) = match stream.rendered(noise) {
            Some(frames) => (frames, kind.to_string()),
            None => (stream.frames(noise), format!("pattern ±{noise}")),
        };
        for (storage, compression, video) in &storages {
            let work = tempfile::tempdir_in(dir).context("creating a scratch folder")?;
            let config = WriteConfig {
                compression: *compression,
                video: *video,
                ..WriteConfig::default()
            };
            let info = info(&format!("bench-{}", compression.name()), &stream.cameras);
            let mut recorder = QueuedWriter::start(work.path(), &info, None, &config)?;
            let started = Instant::now();
            for i in 0..steps {
                stream.send_step(&mut recorder, &frames, i)?;
            }
            // Throughput counts until the writer has caught up; finishing is timed from an
            // empty queue, as at the end of a live episode.
            while recorder.stats().written < recorder.stats().sent {
                if let Some(error) = recorder.error() {
                    return Err(error.into());
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            let seconds = started.elapsed().as_secs_f64();
            let waits = recorder.stats().backpressure_events;
            let finishing = Instant::now();
            let finished = recorder.finish(label(), Default::default())?;
            let finish_ms = finishing.elapsed().as_secs_f64() * 1e3;
            let seek_ms = open_and_seek(&finished, &stream.cameras[0].name, steps)?;
            let psnr = match video {
                VideoCodec::Raw => "lossless".to_string(),
                VideoCodec::H264 { .. } => {
                    format!(
                        "{:.1}",
                        worst_psnr(&finished, &stream.cameras[0].name, &frames[0])?
                    )
                }
            };
            let robot_hours = f64::from(steps) * PERIOD_S / 3600.0;
            println!(
                "{:<20} {:<11} {:>7.0} {:>7.0} {:>8.0} {:>10.1} {:>9.1} {:>7} {:>7.2} {:>10.1} {:>7}",
                frames_name,
                storage,
                f64::from(steps) / seconds,
                finished.payload_bytes as f64 / 1e6 / seconds,
                finished.messages as f64 / seconds,
                finish_ms,
                seek_ms,
                waits,
                finished.file_bytes as f64 / 1e9 / robot_hours,
                finished.file_bytes as f64 / 1e6,
                psnr
            );
        }
    }
    println!(
        "(steps/s: control steps the writer takes per wall second, 20 being real time; MB/s: \
         payload written per wall second, H.264 after encoding; seek: open the file and \
         read the image nearest mid-episode (H.264: decoded from its keyframe); waits: messages \
         that found the queue full because the feeder outruns the writer; GB/h: file bytes per \
         hour of robot time; PSNR: the worst frame of the first camera against the frame sent)"
    );
    encode_time(stream)?;
    Ok(())
}

/// H.264 encoding alone: milliseconds per frame of the first camera's renders.
fn encode_time(stream: &Stream) -> anyhow::Result<()> {
    use tandem_episode::h264::{H264Encoder, H264Settings};
    let frames = match stream.rendered(0) {
        Some(f) => f,
        None => stream.frames(0),
    };
    let first = &frames[0];
    let (w, h) = (first[0].width as usize, first[0].height as usize);
    let mut encoder =
        H264Encoder::new(w, h, 20, H264Settings::at(20)).map_err(|e| anyhow::anyhow!(e))?;
    let packed: Vec<Vec<u8>> = first
        .iter()
        .map(|i| tandem_episode::packed_rgb(i).map_err(|e| anyhow::anyhow!(e)))
        .collect::<Result<_, _>>()?;
    let rounds = 5;
    let started = Instant::now();
    for _ in 0..rounds {
        for frame in &packed {
            encoder.encode(frame).map_err(|e| anyhow::anyhow!(e))?;
        }
    }
    let per_frame = started.elapsed().as_secs_f64() * 1e3 / (rounds * packed.len()) as f64;
    println!(
        "h264 encode: {per_frame:.2} ms per {w}×{h} frame on one thread ({:.0} % of a core for 2 cameras at 20 Hz)",
        per_frame * 2.0 * 20.0 / 10.0
    );
    Ok(())
}

/// Opens a finished episode and reads the image nearest its middle; returns the time (ms).
fn open_and_seek(finished: &FinishedEpisode, camera: &str, steps: u32) -> anyhow::Result<f64> {
    let started = Instant::now();
    let file = EpisodeFile::open(&finished.path)?;
    let middle = f64::from(steps) * PERIOD_S / 2.0;
    let image = file.image_near(camera, ImageKind::Color, middle)?;
    anyhow::ensure!(
        image.is_some(),
        "no image near {middle} s in {}",
        finished.path.display()
    );
    Ok(started.elapsed().as_secs_f64() * 1e3)
}

/// `tandem bench seek`: an episode of at least `gigabytes` (two 640×360 cameras with camera
/// noise as raw images, lz4, a real step's state repeated) opened for replay as the browser opens it, then
/// the playhead put at `seeks` steps spread over it: each camera's image found by seeking, and the
/// scene posed from `/tf`.
pub fn seek(gigabytes: f64, seeks: usize, dir: &Path) -> anyhow::Result<()> {
    use tandem_protocols::stats::Rolling;
    use tandem_session::playback::Playback;

    let stream = Stream::of_expert()?;
    let frames = stream.frames(test_pattern::CAMERA_NOISE);
    let work = tempfile::tempdir_in(dir).context("creating a scratch folder")?;
    let info = info("bench-seek", &stream.cameras);
    // Raw images: a gigabyte of H.264 would be five hours of robot time to encode (its seeks
    // are timed in `bench record`'s table).
    let config = WriteConfig {
        video: VideoCodec::Raw,
        ..WriteConfig::default()
    };
    let mut recorder = QueuedWriter::start(work.path(), &info, None, &config)?;
    let target = (gigabytes * 1e9) as u64;
    let started = Instant::now();
    let mut steps = 0;
    // The `.part` file's size on disk, checked every 100 steps.
    let written = || -> u64 {
        std::fs::read_dir(work.path())
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| e.metadata().ok())
            .map(|m| m.len())
            .sum()
    };
    while steps % 100 != 0 || written() < target {
        stream.send_step(&mut recorder, &frames, steps)?;
        steps += 1;
    }
    let finished = recorder.finish(label(), Default::default())?;
    println!(
        "episode: {steps} steps, {:.2} GB, written in {:.1} s ({})",
        finished.file_bytes as f64 / 1e9,
        started.elapsed().as_secs_f64(),
        finished.path.display()
    );
    let opening = Instant::now();
    let playback = Playback::open(&finished.path)?;
    let open_ms = opening.elapsed().as_secs_f64() * 1e3;
    let (mut images, mut scene) = (Rolling::new(seeks), Rolling::new(seeks));
    for k in 0..seeks {
        // Golden-ratio strides: every part of the episode, in no order a cache could follow.
        let index = ((k as f64 * 0.618_033_988_75).fract() * playback.len() as f64) as usize;
        let seeking = Instant::now();
        for camera in playback.cameras() {
            let image = playback.image(camera, index)?;
            anyhow::ensure!(
                image.as_ref().map(|i| i.step) == Some(index as u32),
                "the image found for step {index} of {camera} is not that step's"
            );
        }
        images.push(seeking.elapsed().as_secs_f64() * 1e3);
        let posing = Instant::now();
        anyhow::ensure!(!playback.visuals(index).is_empty(), "nothing to draw");
        scene.push(posing.elapsed().as_secs_f64() * 1e3);
    }
    println!("open for replay (steps, /tf, events, scene): {open_ms:.0} ms");
    for (what, figures) in [
        (
            format!(
                "seek: every camera's image at a step ({} cameras)",
                playback.cameras().len()
            ),
            &images,
        ),
        ("pose the scene from /tf at that step".to_string(), &scene),
    ] {
        println!(
            "{what}: median {:.2} ms, p95 {:.2} ms, max {:.2} ms over {seeks}",
            figures.percentile(0.5),
            figures.percentile(0.95),
            figures.percentile(1.0)
        );
    }
    Ok(())
}

/// A run paced at 20 Hz, as a live session feeds the recorder: waits and late steps.
fn live(stream: &Stream, seconds: u32, dir: &Path) -> anyhow::Result<()> {
    let work = tempfile::tempdir_in(dir).context("creating a scratch folder")?;
    let frames = stream
        .rendered(test_pattern::CAMERA_NOISE)
        .unwrap_or_else(|| stream.frames(test_pattern::CAMERA_NOISE));
    let mut recorder = QueuedWriter::start(
        work.path(),
        &info("bench-live", &stream.cameras),
        None,
        &WriteConfig::default(),
    )?;
    let steps = seconds * 20;
    let period = Duration::from_secs_f64(PERIOD_S);
    let started = Instant::now();
    let (mut late, mut worst) = (0u32, Duration::ZERO);
    for i in 0..steps {
        let due = period * i;
        if let Some(wait) = due.checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
        let send_started = Instant::now();
        stream.send_step(&mut recorder, &frames, i)?;
        let took = send_started.elapsed();
        worst = worst.max(took);
        late += u32::from(started.elapsed() > due + period);
    }
    let waits = recorder.stats().backpressure_events;
    let finished = recorder.finish(label(), Default::default())?;
    println!(
        "live: {seconds} s at 20 Hz, 2 cameras with ±3 noise, the default (H.264, lz4): {waits} waits, {late} late steps, \
         longest hand-off {:.2} ms, {:.0} MB written",
        worst.as_secs_f64() * 1e3,
        finished.file_bytes as f64 / 1e6
    );
    Ok(())
}

/// Lists a folder of `count` real episodes (copies of one) through summaries and metadata.
fn listing(stream: &Stream, count: usize, dir: &Path) -> anyhow::Result<()> {
    let state = &stream.state;
    let folder = tempfile::tempdir_in(dir).context("creating a scratch folder")?;
    let template = {
        let mut writer = EpisodeWriter::create(
            folder.path(),
            &info("template", &[]),
            Some(&stream.robot),
            &WriteConfig::default(),
        )?;
        for i in 0..200 {
            let mut frame = state.clone();
            frame.step.step = i;
            frame.step.t = f64::from(i + 1) * PERIOD_S;
            writer.write(EpisodeMessage::Step(Box::new(frame)))?;
        }
        writer.finish(&label(), &Default::default())?
    };
    for i in 1..count {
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
        listing.episodes().count() == count,
        "the listing read {} of {count} episodes",
        listing.episodes().count()
    );
    println!(
        "listing: {count} episodes of 200 steps ({:.0} KB each) in {:.0} ms ({:.0} µs per episode, warm page cache)",
        template.file_bytes as f64 / 1e3,
        seconds * 1e3,
        seconds * 1e6 / count as f64
    );
    Ok(())
}

fn info(id: &str, cameras: &[CameraSpec]) -> EpisodeInfo {
    EpisodeInfo {
        episode_id: id.into(),
        dataset: "bench".into(),
        task: "lift".into(),
        robot: "arm7".into(),
        protocol: "demo".into(),
        protocol_params: Default::default(),
        round: 0,
        policy: Default::default(),
        operator: "bench".into(),
        seed: 0,
        control_hz: 20,
        cameras: cameras.iter().map(|c| c.name.clone()).collect(),
        instruction: String::new(),
        start_time_ns: 1_700_000_000_000_000_000,
        app_version: env!("CARGO_PKG_VERSION").into(),
        branch: None,
        robot_source: None,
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
