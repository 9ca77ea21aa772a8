//! The renderer as the recorder's camera feed: every task camera drawn offscreen at each
//! control step and read back without waiting, as `rgb8` (and optionally `32FC1` depth)
//! frames. The same feed serves the window's session and headless `tandem record`.
//!
//! The renders run on a camera thread of their own, so the session thread only snapshots the
//! scene. In a window the cameras of a step are spread over the control period
//! ([`CameraPacing::SpreadOverPeriod`]): on a software rasteriser, all of them at once make
//! the window frame that overlaps them the slowest of the period.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use foxglove::messages::RawImage;
use tandem_episode::{CameraFrame, ImageKind};
use tandem_protocols::camera_feed::{CameraError, CameraFeed};
use tandem_render::{CameraImage, CameraRig, Gpu, GpuError, RenderError, SceneRenderer};
use tandem_sim::env::Env;
use tandem_sim::scene::{self, Visual};
use tandem_sim::task::CameraSpec;

/// Steps queued for the camera thread (besides the one it renders and one it has picked up
/// early) before a capture blocks the session.
const QUEUED_STEPS: usize = 2;
/// Captures whose step and time the camera thread remembers: far more than the renders
/// each camera can have in flight.
const REMEMBERED_CAPTURES: u64 = 64;

/// When the renders of a step start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraPacing {
    /// All cameras at once, as soon as the step is captured: headless recording and
    /// benchmarks, which step as fast as they can.
    Burst,
    /// Camera `i` of `n` starts `i / n` of a control period after the step, so a window
    /// shares the processor with one camera render at a time. A step that arrives early (the
    /// camera thread fell behind) or a flush ends the wait at once.
    SpreadOverPeriod,
}

/// Task cameras rendered on a GPU, on a camera thread.
pub struct RenderedFeed {
    name: &'static str,
    adapter: String,
    pacing: CameraPacing,
    /// `None` once dropping (closing the channel stops the camera thread).
    jobs: Option<SyncSender<Job>>,
    outputs: Receiver<Output>,
    /// A failure held back while the images rendered before it were handed over.
    failure: Option<CameraError>,
    stalls: Arc<AtomicU64>,
    /// Tells the camera thread to drop the work still queued.
    stop: Arc<AtomicBool>,
    worker: Option<JoinHandle<()>>,
}

/// Work for the camera thread.
enum Job {
    /// Render every camera in `specs` as the scene was at step `step` (time `t`).
    Capture {
        visuals: Vec<Visual>,
        specs: Vec<CameraSpec>,
        step: u32,
        t: f64,
        /// Between the starts of successive cameras.
        spacing: Duration,
    },
    /// Wait for every image in flight, then report [`Output::Flushed`].
    Flush,
}

/// What the camera thread hands back.
enum Output {
    Frames(Result<Vec<CameraFrame>, CameraError>),
    /// Everything asked for before the flush has been sent.
    Flushed,
}

impl RenderedFeed {
    /// A feed on `gpu` (the window's device, or a headless one) starting its camera thread;
    /// `depth` adds depth images, `pacing` says when each step's renders start.
    pub fn new(gpu: Gpu, depth: bool, pacing: CameraPacing) -> Self {
        let name = if depth { "rendered+depth" } else { "rendered" };
        let adapter = gpu.adapter.clone();
        let (jobs, job_queue) = mpsc::sync_channel(QUEUED_STEPS);
        let (output_queue, outputs) = mpsc::channel();
        let stalls = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (worker_stalls, worker_stop) = (stalls.clone(), stop.clone());
        let worker = std::thread::Builder::new()
            .name("cameras".into())
            .spawn(move || {
                CameraWorker {
                    source_name: name,
                    renderer: SceneRenderer::new(&gpu.device, &gpu.queue),
                    gpu,
                    rig: CameraRig::new(depth),
                    captures: BTreeMap::new(),
                    next_tag: 0,
                    stalls: worker_stalls,
                    stop: worker_stop,
                }
                .run(job_queue, output_queue)
            })
            .map_err(|e| tracing::error!("cannot start the camera thread: {e}"))
            .ok();
        Self {
            name,
            adapter,
            pacing,
            jobs: Some(jobs),
            outputs,
            failure: None,
            stalls,
            stop,
            worker,
        }
    }

    /// A feed on a GPU opened without a window.
    pub fn headless(depth: bool, pacing: CameraPacing) -> Result<Self, GpuError> {
        Ok(Self::new(Gpu::headless()?, depth, pacing))
    }

    /// Times a render waited for a free staging buffer (the GPU fell behind).
    pub fn stalls(&self) -> u64 {
        self.stalls.load(Ordering::Relaxed)
    }

    /// The adapter it renders on.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    fn stopped(&self) -> CameraError {
        CameraError {
            source_name: self.name.to_string(),
            problem: format!("the camera thread is not running (on {})", self.adapter),
        }
    }

    fn send(&self, job: Job) -> Result<(), CameraError> {
        match &self.jobs {
            Some(jobs) if self.worker.is_some() => jobs.send(job).map_err(|_| self.stopped()),
            _ => Err(self.stopped()),
        }
    }
}

impl CameraFeed for RenderedFeed {
    fn name(&self) -> &str {
        self.name
    }

    fn capture(&mut self, env: &Env, step: u32, t: f64) -> Result<Vec<CameraFrame>, CameraError> {
        if let Some(failure) = self.failure.take() {
            return Err(failure);
        }
        let specs = env.cameras();
        let spacing = match self.pacing {
            CameraPacing::Burst => Duration::ZERO,
            CameraPacing::SpreadOverPeriod => {
                Duration::from_secs_f32(env.control_period()) / specs.len().max(1) as u32
            }
        };
        self.send(Job::Capture {
            visuals: scene::visuals(env),
            specs,
            step,
            t,
            spacing,
        })?;
        let mut frames = Vec::new();
        loop {
            match self.outputs.try_recv() {
                Ok(output) => self.take(output, &mut frames),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    self.take(Output::Frames(Err(self.stopped())), &mut frames);
                    break;
                }
            }
        }
        self.hand_over(frames)
    }

    fn flush(&mut self) -> Result<Vec<CameraFrame>, CameraError> {
        if let Some(failure) = self.failure.take() {
            return Err(failure);
        }
        self.send(Job::Flush)?;
        let mut frames = Vec::new();
        loop {
            match self.outputs.recv() {
                Ok(Output::Flushed) => break,
                Ok(output) => self.take(output, &mut frames),
                Err(_) => {
                    self.take(Output::Frames(Err(self.stopped())), &mut frames);
                    break;
                }
            }
        }
        self.hand_over(frames)
    }
}

impl RenderedFeed {
    /// Adds a camera-thread output to `frames`, keeping the first failure.
    fn take(&mut self, output: Output, frames: &mut Vec<CameraFrame>) {
        match output {
            Output::Frames(Ok(ready)) => frames.extend(ready),
            Output::Frames(Err(e)) => {
                self.failure.get_or_insert(e);
            }
            // Answers a flush, which waits for it itself.
            Output::Flushed => {}
        }
    }

    /// The images if there are any (a failure waits for the next call, so they are
    /// recorded first), else the failure if there was one.
    fn hand_over(&mut self, frames: Vec<CameraFrame>) -> Result<Vec<CameraFrame>, CameraError> {
        match self.failure.take() {
            Some(failure) if frames.is_empty() => Err(failure),
            failure => {
                self.failure = failure;
                Ok(frames)
            }
        }
    }
}

impl Drop for RenderedFeed {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.jobs = None;
        if let Some(worker) = self.worker.take()
            && worker.join().is_err()
        {
            tracing::error!("the camera thread panicked");
        }
    }
}

/// The camera thread's state: the renderer and each camera's targets and read-backs.
struct CameraWorker {
    source_name: &'static str,
    gpu: Gpu,
    renderer: SceneRenderer,
    rig: CameraRig,
    /// Step and simulation time of the recent captures, by the tag their renders carry
    /// (steps start again at 0 each episode; tags never repeat).
    captures: BTreeMap<u64, (u32, f64)>,
    next_tag: u64,
    stalls: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

impl CameraWorker {
    /// Serves jobs until the feed is dropped.
    fn run(mut self, jobs: Receiver<Job>, outputs: Sender<Output>) {
        let mut next = None;
        loop {
            let Some(job) = next.take().or_else(|| jobs.recv().ok()) else {
                return;
            };
            if self.stop.load(Ordering::Relaxed) {
                return;
            }
            match job {
                Job::Capture {
                    visuals,
                    specs,
                    step,
                    t,
                    spacing,
                } => {
                    let tag = self.next_tag;
                    self.next_tag += 1;
                    self.captures.insert(tag, (step, t));
                    self.captures
                        .retain(|&old, _| old + REMEMBERED_CAPTURES > tag);
                    let start = Instant::now();
                    // Spread: one camera per submission. At once: all in one submission.
                    let batch = if spacing.is_zero() {
                        specs.len().max(1)
                    } else {
                        1
                    };
                    for (index, cameras) in specs.chunks(batch).enumerate() {
                        let due = start + spacing * index as u32;
                        if next.is_none()
                            && let Some(wait) = due.checked_duration_since(Instant::now())
                        {
                            next = jobs.recv_timeout(wait).ok();
                        }
                        let frames = self.render(cameras, &visuals, tag);
                        if outputs.send(Output::Frames(frames)).is_err() {
                            return;
                        }
                    }
                }
                Job::Flush => {
                    let frames = self
                        .rig
                        .finish(&self.gpu)
                        .map(|images| self.frames(images))
                        .map_err(|e| self.error(e));
                    if outputs.send(Output::Frames(frames)).is_err()
                        || outputs.send(Output::Flushed).is_err()
                    {
                        return;
                    }
                }
            }
        }
    }

    /// Renders `specs` in one submission and returns the images whose read-back has
    /// completed.
    fn render(
        &mut self,
        specs: &[CameraSpec],
        visuals: &[Visual],
        tag: u64,
    ) -> Result<Vec<CameraFrame>, CameraError> {
        let mut images = self
            .rig
            .render(&self.gpu, &mut self.renderer, specs, visuals, tag)
            .map_err(|e| self.error(e))?;
        images.extend(self.rig.collect(&self.gpu).map_err(|e| self.error(e))?);
        self.stalls.store(self.rig.stalls(), Ordering::Relaxed);
        Ok(self.frames(images))
    }

    fn error(&self, error: RenderError) -> CameraError {
        CameraError {
            source_name: self.source_name.to_string(),
            problem: format!("{error} (on {})", self.gpu.adapter),
        }
    }

    /// The recorder's frames of `images`, with the step and time of their captures.
    fn frames(&self, images: Vec<CameraImage>) -> Vec<CameraFrame> {
        let mut frames = Vec::new();
        for image in images {
            let Some(&(step, t)) = self.captures.get(&image.tag) else {
                // Cannot happen while captures are remembered far longer than renders last.
                tracing::error!("{}: an image of a forgotten capture dropped", image.camera);
                continue;
            };
            let (width, height) = (image.pixels.width, image.pixels.height);
            if let Some(depth) = &image.pixels.depth {
                let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
                frames.push(CameraFrame {
                    camera: image.camera.clone(),
                    kind: ImageKind::Depth,
                    step,
                    t,
                    image: RawImage {
                        timestamp: None,
                        frame_id: image.camera.clone(),
                        width,
                        height,
                        encoding: "32FC1".into(),
                        step: width * 4,
                        data: bytes.into(),
                    },
                });
            }
            frames.push(CameraFrame {
                camera: image.camera.clone(),
                kind: ImageKind::Color,
                step,
                t,
                image: RawImage {
                    timestamp: None,
                    frame_id: image.camera,
                    width,
                    height,
                    encoding: "rgb8".into(),
                    step: width * 3,
                    data: image.pixels.rgb.into(),
                },
            });
        }
        frames
    }
}

#[cfg(test)]
mod tests {
    use tandem_sim::env::EnvConfig;
    use tandem_sim::task::TaskKind;

    use super::*;

    /// Captures the lift scene at each `(step, t)`, pausing `pause` after each, then flushes;
    /// returns every frame and the scene's cameras.
    fn record(
        pacing: CameraPacing,
        depth: bool,
        captures: &[(u32, f64)],
        pause: Duration,
    ) -> (Vec<CameraFrame>, Vec<String>) {
        let env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift scene");
        let mut feed = RenderedFeed::headless(depth, pacing).expect("a headless GPU");
        let mut frames = Vec::new();
        for &(step, t) in captures {
            frames.extend(feed.capture(&env, step, t).expect("capture"));
            std::thread::sleep(pause);
        }
        frames.extend(feed.flush().expect("flush"));
        let cameras = env.cameras().into_iter().map(|c| c.name).collect();
        (frames, cameras)
    }

    /// Every camera's image of every capture comes out once, tagged with that capture's step
    /// and time, and shows the scene (not a flat image).
    fn check_every_image_once(
        frames: &[CameraFrame],
        cameras: &[String],
        captures: &[(u32, f64)],
        depth: bool,
    ) {
        let kinds: &[ImageKind] = if depth {
            &[ImageKind::Color, ImageKind::Depth]
        } else {
            &[ImageKind::Color]
        };
        assert_eq!(frames.len(), captures.len() * cameras.len() * kinds.len());
        for &(step, t) in captures {
            for camera in cameras {
                for kind in kinds {
                    let matching: Vec<&CameraFrame> = frames
                        .iter()
                        .filter(|f| {
                            (f.step, f.t) == (step, t) && &f.camera == camera && f.kind == *kind
                        })
                        .collect();
                    assert_eq!(matching.len(), 1, "{camera} {kind:?} step {step} at {t} s");
                    let image = &matching[0].image;
                    let channels = if *kind == ImageKind::Depth { 4 } else { 3 };
                    assert_eq!(
                        image.data.len() as u32,
                        image.width * image.height * channels
                    );
                    assert!(image.data.iter().any(|&b| b != image.data[0]), "flat image");
                }
            }
        }
    }

    #[test]
    fn images_keep_their_step_and_time_across_episodes_on_one_feed() {
        // A 12-step episode, then a new one whose steps start again at 0, with no flush
        // between (as `tandem record --episodes N` runs).
        let first = (0..12).map(|step| (step, 0.05 * f64::from(step)));
        let second = (0..4).map(|step| (step, 100.0 + 0.05 * f64::from(step)));
        let captures: Vec<(u32, f64)> = first.chain(second).collect();
        let (frames, cameras) = record(CameraPacing::Burst, true, &captures, Duration::ZERO);
        check_every_image_once(&frames, &cameras, &captures, true);
    }

    #[test]
    fn a_feed_spread_over_the_period_returns_every_image_of_every_step_once() {
        // Captures a control period apart, so the camera thread waits between cameras.
        let captures: Vec<(u32, f64)> = (0..3).map(|s| (s, 0.05 * f64::from(s))).collect();
        let period = Duration::from_millis(50);
        let (frames, cameras) = record(CameraPacing::SpreadOverPeriod, false, &captures, period);
        check_every_image_once(&frames, &cameras, &captures, false);
    }
}
