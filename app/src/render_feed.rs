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
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use foxglove::messages::RawImage;
use tandem_protocols::camera_feed::{CameraError, CameraFeed};
use tandem_protocols::episode::{CameraFrame, ImageKind};
use tandem_render::{CameraImage, CameraRig, Gpu, GpuError, RenderError, SceneRenderer};
use tandem_sim::env::Env;
use tandem_sim::scene::{self, Visual};
use tandem_sim::task::CameraSpec;

/// Steps whose renders may wait for the camera thread before a capture blocks the session.
const QUEUED_STEPS: usize = 2;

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
    stalls: Arc<AtomicU64>,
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
    /// A feed on `gpu` (the window's device, or a headless one); `depth` adds depth images.
    pub fn new(gpu: Gpu, depth: bool, pacing: CameraPacing) -> Self {
        let name = if depth { "rendered+depth" } else { "rendered" };
        let adapter = gpu.adapter.clone();
        let (jobs, job_queue) = mpsc::sync_channel(QUEUED_STEPS);
        let (output_queue, outputs) = mpsc::channel();
        let stalls = Arc::new(AtomicU64::new(0));
        let worker_stalls = stalls.clone();
        let worker = std::thread::Builder::new()
            .name("cameras".into())
            .spawn(move || {
                CameraWorker {
                    source_name: name,
                    renderer: SceneRenderer::new(&gpu.device, &gpu.queue),
                    gpu,
                    rig: CameraRig::new(depth),
                    times: BTreeMap::new(),
                    stalls: worker_stalls,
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
            stalls,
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
            problem: format!("the camera thread stopped (on {})", self.adapter),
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
                Ok(Output::Frames(ready)) => frames.extend(ready?),
                Ok(Output::Flushed) => {}
                Err(TryRecvError::Empty) => return Ok(frames),
                Err(TryRecvError::Disconnected) => return Err(self.stopped()),
            }
        }
    }

    fn flush(&mut self) -> Result<Vec<CameraFrame>, CameraError> {
        self.send(Job::Flush)?;
        let mut frames = Vec::new();
        let mut failure = None;
        loop {
            match self.outputs.recv() {
                Ok(Output::Frames(Ok(ready))) => frames.extend(ready),
                Ok(Output::Frames(Err(e))) => failure = failure.or(Some(e)),
                Ok(Output::Flushed) => break,
                Err(_) => return Err(self.stopped()),
            }
        }
        failure.map_or(Ok(frames), Err)
    }
}

impl Drop for RenderedFeed {
    fn drop(&mut self) {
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
    /// Simulation time of each step whose images are pending.
    times: BTreeMap<u32, f64>,
    stalls: Arc<AtomicU64>,
}

impl CameraWorker {
    /// Serves jobs until the feed is dropped.
    fn run(mut self, jobs: Receiver<Job>, outputs: Sender<Output>) {
        let mut next = None;
        loop {
            let Some(job) = next.take().or_else(|| jobs.recv().ok()) else {
                return;
            };
            match job {
                Job::Capture {
                    visuals,
                    specs,
                    step,
                    t,
                    spacing,
                } => {
                    self.times.insert(step, t);
                    let start = Instant::now();
                    for (index, spec) in specs.iter().enumerate() {
                        let due = start + spacing * index as u32;
                        if next.is_none()
                            && let Some(wait) = due.checked_duration_since(Instant::now())
                        {
                            next = jobs.recv_timeout(wait).ok();
                        }
                        let frames = self.render(spec, &visuals, step);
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

    /// Renders one camera and returns the images whose read-back has completed.
    fn render(
        &mut self,
        spec: &CameraSpec,
        visuals: &[Visual],
        step: u32,
    ) -> Result<Vec<CameraFrame>, CameraError> {
        let specs = std::slice::from_ref(spec);
        let mut images = self
            .rig
            .render(&self.gpu, &mut self.renderer, specs, visuals, step)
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

    fn frames(&mut self, images: Vec<CameraImage>) -> Vec<CameraFrame> {
        let mut frames = Vec::new();
        for image in images {
            let t = self.times.get(&image.step).copied().unwrap_or(0.0);
            let (width, height) = (image.pixels.width, image.pixels.height);
            if let Some(depth) = &image.pixels.depth {
                let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
                frames.push(CameraFrame {
                    camera: image.camera.clone(),
                    kind: ImageKind::Depth,
                    step: image.step,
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
                step: image.step,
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
        // Forget the times of steps long done (each camera has only a few renders in flight).
        if let Some(&last) = self.times.keys().next_back() {
            self.times.retain(|&step, _| step + 8 > last);
        }
        frames
    }
}

#[cfg(test)]
mod tests {
    use tandem_sim::env::EnvConfig;
    use tandem_sim::task::TaskKind;

    use super::*;

    /// Captures `steps` steps of the lift scene and flushes; returns every frame.
    fn record(pacing: CameraPacing, depth: bool, steps: u32) -> (Vec<CameraFrame>, Vec<String>) {
        let env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift scene");
        let mut feed = RenderedFeed::headless(depth, pacing).expect("a headless GPU");
        let mut frames = Vec::new();
        for step in 0..steps {
            frames.extend(
                feed.capture(&env, step, 0.05 * step as f64)
                    .expect("capture"),
            );
        }
        frames.extend(feed.flush().expect("flush"));
        let cameras = env.cameras().into_iter().map(|c| c.name).collect();
        (frames, cameras)
    }

    /// Every camera's image of every step comes out once, tagged with that step's time, and
    /// the camera thread's images are the scene's (not blank).
    fn check_every_image_once(pacing: CameraPacing, depth: bool) {
        let steps = 5;
        let (frames, cameras) = record(pacing, depth, steps);
        let kinds: &[ImageKind] = if depth {
            &[ImageKind::Color, ImageKind::Depth]
        } else {
            &[ImageKind::Color]
        };
        assert_eq!(frames.len(), steps as usize * cameras.len() * kinds.len());
        for step in 0..steps {
            for camera in &cameras {
                for kind in kinds {
                    let matching: Vec<&CameraFrame> = frames
                        .iter()
                        .filter(|f| f.step == step && &f.camera == camera && f.kind == *kind)
                        .collect();
                    assert_eq!(matching.len(), 1, "{camera} {kind:?} step {step}");
                    let frame = matching[0];
                    assert!((frame.t - 0.05 * step as f64).abs() < 1e-9);
                    let image = &frame.image;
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
    fn a_burst_feed_returns_every_image_of_every_step_once() {
        check_every_image_once(CameraPacing::Burst, true);
    }

    #[test]
    fn a_feed_spread_over_the_period_returns_every_image_of_every_step_once() {
        check_every_image_once(CameraPacing::SpreadOverPeriod, false);
    }
}
