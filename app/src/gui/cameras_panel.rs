//! The task cameras' newest images (the same frames the recorder writes), drawn by
//! [`ImagePainter`] in the window's pass: egui's own textured shapes cost a software
//! rasteriser several milliseconds a frame for two previews.

use std::collections::BTreeMap;

use eframe::egui_wgpu::{self, CallbackResources, CallbackTrait, RenderState, ScreenDescriptor};
use tandem_episode::CameraFrame;
use tandem_render::{DEPTH_BUFFER_FORMAT, ImagePainter, PaintedImage, wgpu};

/// The painter and each camera's image on the GPU, kept in egui-wgpu's callback resources.
struct CameraImages {
    painter: ImagePainter,
    /// Per camera: the serial of the frame uploaded, and its texture.
    images: BTreeMap<String, (u64, Option<PaintedImage>)>,
}

/// Tells new frames from ones already uploaded.
pub struct CamerasPanel {
    /// Per camera: the step and buffer of the newest frame seen, and its serial.
    seen: BTreeMap<String, (u32, usize, u64)>,
    serial: u64,
}

impl CamerasPanel {
    /// Sets up the painter on the window's device, for its surface format.
    pub fn new(render_state: &RenderState) -> Self {
        let painter = ImagePainter::new(
            &render_state.device,
            render_state.target_format,
            Some(DEPTH_BUFFER_FORMAT),
        );
        render_state
            .renderer
            .write()
            .callback_resources
            .insert(CameraImages {
                painter,
                images: BTreeMap::new(),
            });
        Self {
            seen: BTreeMap::new(),
            serial: 0,
        }
    }

    /// Draws every camera's image (the session's newest, or a replay's at its playhead),
    /// scaled to the panel's width.
    pub fn show(&mut self, ui: &mut egui::Ui, images: &BTreeMap<String, CameraFrame>) {
        ui.strong("Cameras");
        for (name, frame) in images {
            let image = &frame.image;
            let (w, h) = (image.width as usize, image.height as usize);
            if image.encoding != "rgb8" || w == 0 || image.data.len() < w * h * 3 {
                continue;
            }
            let identity = (frame.step, image.data.as_ptr() as usize);
            let serial = match self.seen.get(name) {
                Some(&(step, data, serial)) if (step, data) == identity => serial,
                _ => {
                    self.serial += 1;
                    self.seen
                        .insert(name.clone(), (identity.0, identity.1, self.serial));
                    self.serial
                }
            };
            ui.label(format!("{name} · {w}×{h} · step {}", frame.step));
            let width = ui.available_width();
            let size = egui::vec2(width, width * h as f32 / w as f32);
            let (rect, _) = ui.allocate_exact_size(size, egui::Sense::hover());
            ui.painter().add(egui_wgpu::Callback::new_paint_callback(
                rect,
                CameraPaint {
                    name: name.clone(),
                    serial,
                    frame: frame.clone(),
                },
            ));
        }
    }
}

/// One camera image of one frame, uploaded (if new) and drawn by egui-wgpu at paint time.
struct CameraPaint {
    name: String,
    serial: u64,
    frame: CameraFrame,
}

impl CallbackTrait for CameraPaint {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(r) = resources.get_mut::<CameraImages>() {
            let (uploaded, slot) = r.images.entry(self.name.clone()).or_insert((0, None));
            if *uploaded != self.serial {
                let image = &self.frame.image;
                r.painter
                    .upload(device, queue, slot, image.width, image.height, &image.data);
                *uploaded = self.serial;
            }
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &CallbackResources,
    ) {
        if let Some(r) = resources.get::<CameraImages>()
            && let Some((_, Some(image))) = r.images.get(&self.name)
        {
            r.painter.draw(pass, image);
        }
    }
}
