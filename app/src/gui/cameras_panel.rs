//! The task cameras' newest images (the same frames the recorder writes).

use std::collections::BTreeMap;

use tandem_protocols::session::runner::SessionView;

/// One texture per camera, refreshed when a newer image arrives.
#[derive(Default)]
pub struct CamerasPanel {
    textures: BTreeMap<String, (u32, egui::TextureHandle)>,
}

impl CamerasPanel {
    /// Forgets the textures (the cameras changed with the task).
    pub fn clear(&mut self) {
        self.textures.clear();
    }

    /// Draws every camera's newest image, scaled to the panel's width.
    pub fn show(&mut self, ui: &mut egui::Ui, view: &SessionView) {
        ui.strong("Cameras");
        for (name, frame) in &view.images {
            let image = &frame.image;
            let (w, h) = (image.width as usize, image.height as usize);
            if image.encoding != "rgb8" || image.data.len() < w * h * 3 {
                continue;
            }
            let fresh = self
                .textures
                .get(name)
                .is_none_or(|(step, _)| *step != frame.step);
            if fresh {
                let color = egui::ColorImage::from_rgb([w, h], &image.data[..w * h * 3]);
                match self.textures.get_mut(name) {
                    // Written into the existing texture: a whole `set` makes the renderer
                    // allocate a new one for every image.
                    Some((step, texture)) if texture.size() == [w, h] => {
                        texture.set_partial([0, 0], color, egui::TextureOptions::LINEAR);
                        *step = frame.step;
                    }
                    Some((step, texture)) => {
                        texture.set(color, egui::TextureOptions::LINEAR);
                        *step = frame.step;
                    }
                    None => {
                        let texture = ui.ctx().load_texture(
                            format!("camera {name}"),
                            color,
                            egui::TextureOptions::LINEAR,
                        );
                        self.textures.insert(name.clone(), (frame.step, texture));
                    }
                }
            }
            if let Some((_, texture)) = self.textures.get(name) {
                ui.label(format!("{name} · {w}×{h} · step {}", frame.step));
                let width = ui.available_width();
                let size = egui::vec2(width, width * h as f32 / w.max(1) as f32);
                ui.image((texture.id(), size));
            }
        }
    }
}
