//! The renderer as the recorder's camera feed: every task camera drawn offscreen at each
//! control step and read back without waiting, as `rgb8` (and optionally `32FC1` depth)
//! frames. The same feed serves the window's session and headless `tandem record`.

use foxglove::messages::RawImage;
use tandem_protocols::camera_feed::{CameraError, CameraFeed};
use tandem_protocols::episode::{CameraFrame, ImageKind};
use tandem_render::{CameraImage, CameraRig, Gpu, GpuError, RenderError, SceneRenderer};
use tandem_sim::env::Env;
use tandem_sim::scene;

/// Task cameras rendered on a GPU.
pub struct RenderedFeed {
    gpu: Gpu,
    renderer: SceneRenderer,
    rig: CameraRig,
    depth: bool,
    /// Simulation time of each step whose images are pending.
    times: std::collections::BTreeMap<u32, f64>,
}

impl RenderedFeed {
    /// A feed on `gpu` (the window's device, or a headless one); `depth` adds depth images.
    pub fn new(gpu: Gpu, depth: bool) -> Self {
        let renderer = SceneRenderer::new(&gpu.device, &gpu.queue);
        Self {
            gpu,
            renderer,
            rig: CameraRig::new(depth),
            depth,
            times: Default::default(),
        }
    }

    /// A feed on a GPU opened without a window.
    pub fn headless(depth: bool) -> Result<Self, GpuError> {
        Ok(Self::new(Gpu::headless()?, depth))
    }

    /// Times a render waited for a free staging buffer (the GPU fell behind).
    pub fn stalls(&self) -> u64 {
        self.rig.stalls()
    }

    /// The adapter it renders on.
    pub fn adapter(&self) -> &str {
        &self.gpu.adapter
    }

    fn error(&self, error: RenderError) -> CameraError {
        CameraError {
            source_name: self.name().to_string(),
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

impl CameraFeed for RenderedFeed {
    fn name(&self) -> &str {
        if self.depth {
            "rendered+depth"
        } else {
            "rendered"
        }
    }

    fn capture(&mut self, env: &Env, step: u32, t: f64) -> Result<Vec<CameraFrame>, CameraError> {
        self.times.insert(step, t);
        let visuals = scene::visuals(env);
        let specs = env.cameras();
        let mut images = self
            .rig
            .render(&self.gpu, &mut self.renderer, &specs, &visuals, step)
            .map_err(|e| self.error(e))?;
        images.extend(self.rig.collect(&self.gpu).map_err(|e| self.error(e))?);
        Ok(self.frames(images))
    }

    fn flush(&mut self) -> Result<Vec<CameraFrame>, CameraError> {
        let images = self.rig.finish(&self.gpu).map_err(|e| self.error(e))?;
        Ok(self.frames(images))
    }
}
