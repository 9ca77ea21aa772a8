//! The task's cameras: each rendered offscreen at every control step it is asked for, and
//! read back without waiting, for the camera panels and the recorder.

use std::collections::BTreeMap;

use tandem_sim::scene::Visual;
use tandem_sim::task::CameraSpec;

use crate::gpu::Gpu;
use crate::readback::{Pixels, Readback};
use crate::renderer::SceneRenderer;
use crate::target::RenderTarget;
use crate::view::Pinhole;

/// One camera's image of one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraImage {
    /// The camera's name.
    pub camera: String,
    /// What the render was tagged with (the caller's key for the step it shows).
    pub tag: u64,
    /// The image as read back.
    pub pixels: Pixels,
}

struct Camera {
    target: RenderTarget,
    readback: Readback,
}

/// A camera render or read-back that failed (the images are lost).
#[derive(Debug, thiserror::Error)]
#[error("rendering the cameras: {0}")]
pub struct RenderError(pub String);

/// Offscreen targets and readbacks of every camera, created as cameras appear.
pub struct CameraRig {
    cameras: BTreeMap<String, Camera>,
    depth: bool,
}

impl CameraRig {
    /// A rig rendering colour, and metric depth images if `depth`.
    pub fn new(depth: bool) -> Self {
        Self {
            cameras: BTreeMap::new(),
            depth,
        }
    }

    /// Renders every camera in `specs`, tagged `tag`, and submits the work; the images come
    /// out of [`Self::collect`] or [`Self::finish`].
    ///
    /// Returns images that had to be waited for because every staging buffer was busy.
    pub fn render(
        &mut self,
        gpu: &Gpu,
        renderer: &mut SceneRenderer,
        specs: &[CameraSpec],
        visuals: &[Visual],
        tag: u64,
    ) -> Result<Vec<CameraImage>, RenderError> {
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("cameras"),
            });
        let mut waited = Vec::new();
        for spec in specs {
            let camera = self.camera(gpu, renderer, spec);
            renderer.draw_camera(
                &mut encoder,
                &mut camera.target,
                &Pinhole::from_spec(spec),
                visuals,
            );
            let early = camera
                .readback
                .copy(&gpu.device, &mut encoder, &camera.target, tag);
            waited.extend(early.into_iter().map(|pixels| image(&spec.name, pixels)));
        }
        gpu.queue.submit([encoder.finish()]);
        for camera in self.cameras.values_mut() {
            camera.readback.after_submit();
        }
        self.check(gpu)?;
        Ok(waited)
    }

    /// Images whose read-back has completed, without waiting.
    pub fn collect(&mut self, gpu: &Gpu) -> Result<Vec<CameraImage>, RenderError> {
        let _ = gpu.device.poll(wgpu::PollType::Poll);
        let images = self.drain(|readback| readback.collect());
        self.check(gpu)?;
        Ok(images)
    }

    /// Waits for every pending image.
    pub fn finish(&mut self, gpu: &Gpu) -> Result<Vec<CameraImage>, RenderError> {
        let _ = gpu.device.poll(wgpu::PollType::wait_indefinitely());
        let images = self.drain(|readback| readback.collect());
        self.check(gpu)?;
        Ok(images)
    }

    /// Turns device errors and failed read-backs into an error.
    fn check(&mut self, gpu: &Gpu) -> Result<(), RenderError> {
        if let Some(error) = gpu.take_error() {
            return Err(RenderError(error));
        }
        let failed: u64 = self
            .cameras
            .values_mut()
            .map(|c| c.readback.take_failures())
            .sum();
        if failed > 0 {
            return Err(RenderError(format!("{failed} image read-backs failed")));
        }
        Ok(())
    }

    /// Times a render had to wait for a staging buffer, over all cameras.
    pub fn stalls(&self) -> u64 {
        self.cameras.values().map(|c| c.readback.stalls()).sum()
    }

    fn drain(&mut self, mut take: impl FnMut(&mut Readback) -> Vec<Pixels>) -> Vec<CameraImage> {
        let mut out = Vec::new();
        for (name, camera) in &mut self.cameras {
            out.extend(
                take(&mut camera.readback)
                    .into_iter()
                    .map(|pixels| image(name, pixels)),
            );
        }
        out.sort_by_key(|image| image.tag);
        out
    }

    /// The camera named in `spec`, (re)created if new or resized.
    fn camera(&mut self, gpu: &Gpu, renderer: &SceneRenderer, spec: &CameraSpec) -> &mut Camera {
        let depth = self.depth;
        let new = || {
            let target = renderer.create_target(spec.width, spec.height, depth);
            let readback = Readback::new(&gpu.device, &target);
            Camera { target, readback }
        };
        let camera = self.cameras.entry(spec.name.clone()).or_insert_with(&new);
        if (camera.target.width, camera.target.height) != (spec.width, spec.height) {
            *camera = new();
        }
        camera
    }
}

fn image(camera: &str, pixels: Pixels) -> CameraImage {
    CameraImage {
        camera: camera.to_string(),
        tag: pixels.tag,
        pixels,
    }
}
