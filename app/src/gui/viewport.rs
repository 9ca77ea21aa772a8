//! The 3D viewport: the scene renderer draws the session's visuals, the floor grid and the
//! TCP gizmo straight into the window's egui render pass (a paint callback), so each pixel
//! is shaded once. Left drag orbits, right or middle drag pans, the wheel zooms, V or a
//! double click resets the view.

use std::sync::Arc;

use eframe::egui_wgpu::{self, CallbackResources, CallbackTrait, RenderState, ScreenDescriptor};
use tandem_render::lines::Lines;
use tandem_render::{OrbitCamera, Pinhole, SceneRenderer, Surface, ViewBuffers, wgpu};
use tandem_session::playback::Playback;
use tandem_session::runner::SessionView;
use tandem_sim::Vector;
use tandem_sim::scene::Visual;
use tandem_sim::task::TaskKind;

/// Depth buffer the window's egui pass is given (NativeOptions::depth_buffer).
pub const WINDOW_DEPTH_BITS: u8 = 32;

/// The renderer and buffers the paint callback uses, kept in egui-wgpu's callback resources.
struct ViewportResources {
    renderer: SceneRenderer,
    buffers: ViewBuffers,
    surface: Surface,
}

/// The viewport's camera and home view.
pub struct Viewport {
    orbit: OrbitCamera,
    home: OrbitCamera,
}

/// The view each task opens on.
fn home_view(task: TaskKind) -> OrbitCamera {
    match task {
        TaskKind::Lift => OrbitCamera::looking_at(Vector::new(0.35, 0.0, 0.15), 1.9),
        TaskKind::Door => {
            let mut orbit = OrbitCamera::looking_at(Vector::new(-0.8, 0.0, 0.8), 3.6);
            orbit.yaw = 2.4;
            orbit
        }
    }
}

impl Viewport {
    /// Sets up the viewport's renderer on the window's device, for its surface format.
    pub fn new(render_state: &RenderState, task: TaskKind) -> Self {
        let mut renderer = SceneRenderer::new(&render_state.device, &render_state.queue);
        let surface = Surface {
            color: render_state.target_format,
            depth_image: false,
        };
        renderer.ensure_pipelines(surface);
        let buffers = renderer.create_view_buffers();
        render_state
            .renderer
            .write()
            .callback_resources
            .insert(ViewportResources {
                renderer,
                buffers,
                surface,
            });
        let home = home_view(task);
        Self { orbit: home, home }
    }

    /// Switches the home view to another task's (and goes there).
    pub fn set_task(&mut self, task: TaskKind) {
        self.home = home_view(task);
        self.orbit = self.home;
    }

    /// Back to the task's home view.
    pub fn reset_view(&mut self) {
        self.orbit = self.home;
    }

    /// Draws the session's scene filling the available space and handles the mouse.
    pub fn show(&mut self, ui: &mut egui::Ui, view: &SessionView) {
        let rect = self.draw(ui, view.visuals.clone(), overlay(view));
        self.show_banners(ui, rect, view);
    }

    /// Draws a replayed episode at step index `index`: the scene as its `/tf` has it, the
    /// tool's frame and its whole recorded path.
    pub fn show_replay(
        &mut self,
        ui: &mut egui::Ui,
        playback: &Playback,
        visuals: Arc<Vec<Visual>>,
        index: usize,
    ) {
        let mut lines = Lines::default();
        lines.grid(3.0, 0.25, playback.floor_z + 0.001);
        for pair in playback.tool_path().windows(2) {
            lines.segment(pair[0], pair[1], [1.0, 0.85, 0.1, 0.8]);
        }
        if let Some(tcp) = playback.tcp(index) {
            lines.axes(tcp, 0.08);
        }
        self.draw(ui, visuals, lines);
    }

    /// Draws `visuals` and `overlay` filling the available space, handles the mouse, and
    /// returns where it drew.
    fn draw(&mut self, ui: &mut egui::Ui, visuals: Arc<Vec<Visual>>, overlay: Lines) -> egui::Rect {
        let size = ui.available_size();
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        if response.dragged_by(egui::PointerButton::Primary) {
            let d = response.drag_delta();
            self.orbit.orbit(d.x, d.y);
        }
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
        {
            let d = response.drag_delta();
            self.orbit.pan(d.x, d.y, rect.height());
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.orbit.zoom(scroll);
            }
        }
        if response.double_clicked() {
            self.reset_view();
        }
        let ppp = ui.ctx().pixels_per_point();
        let width = (rect.width() * ppp).round().max(1.0) as u32;
        let height = (rect.height() * ppp).round().max(1.0) as u32;
        let paint = ScenePaint {
            camera: self.orbit.pinhole(width, height),
            visuals,
            overlay,
        };
        ui.painter()
            .add(egui_wgpu::Callback::new_paint_callback(rect, paint));
        rect
    }

    /// What the operator must see over the view: the robot held still, help requested.
    fn show_banners(&self, ui: &egui::Ui, rect: egui::Rect, view: &SessionView) {
        if let Some(held) = view.held() {
            ui.painter().text(
                rect.left_top() + egui::vec2(12.0, 12.0),
                egui::Align2::LEFT_TOP,
                format!("Robot held still: {held}"),
                egui::FontId::proportional(18.0),
                egui::Color32::from_rgb(255, 190, 60),
            );
        }
        if view.protocol.help_requested {
            // Across the top of the view, where the operator looks: the robot waits.
            let banner = egui::Rect::from_min_size(rect.left_top(), egui::vec2(rect.width(), 40.0));
            // Flashing twice a second, so it is seen from the corner of an eye.
            let lit = (ui.input(|i| i.time) * 4.0) as i64 % 2 == 0;
            let colour = if lit {
                super::monitor_panel::ALARM
            } else {
                egui::Color32::from_rgb(120, 20, 20)
            };
            ui.painter().rect_filled(banner, 0.0, colour);
            ui.painter().text(
                banner.center(),
                egui::Align2::CENTER_CENTER,
                "HELP REQUESTED — the robot waits: take over",
                egui::FontId::proportional(22.0),
                egui::Color32::WHITE,
            );
        }
    }
}

/// One frame of the viewport, drawn by egui-wgpu at paint time.
struct ScenePaint {
    camera: Pinhole,
    visuals: Arc<Vec<Visual>>,
    overlay: Lines,
}

impl CallbackTrait for ScenePaint {
    fn prepare(
        &self,
        _device: &wgpu::Device,
        _queue: &wgpu::Queue,
        _screen: &ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(r) = resources.get_mut::<ViewportResources>() {
            r.renderer.prepare(
                &mut r.buffers,
                &self.camera,
                &self.visuals,
                Some(&self.overlay),
            );
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &CallbackResources,
    ) {
        if let Some(r) = resources.get::<ViewportResources>() {
            r.renderer.record(pass, &r.buffers, r.surface);
        }
    }
}

/// Grid, TCP frame, the commanded motion and the depth cues: the tool's drop line and
/// shadow on the work surface, and the line to the nearest point of the task's target (green
/// inside VBT's near-miss band while the failure is to be made).
fn overlay(view: &SessionView) -> Lines {
    let mut lines = Lines::default();
    lines.grid(3.0, 0.25, view.floor_z + 0.001);
    lines.axes(view.tcp, 0.08);
    let tcp = view.tcp.translation;
    let foot = Vector::new(tcp.x, tcp.y, view.surface_z + 0.002);
    if tcp.z > foot.z {
        lines.segment(tcp, foot, [0.9, 0.9, 0.9, 0.7]);
    }
    lines.ring(foot, 0.02, [0.05, 0.05, 0.05, 0.9]);
    lines.ring(foot, 0.01, [0.05, 0.05, 0.05, 0.9]);
    if let Some(target) = view.target {
        lines.segment(tcp, target.point, target_colour(view, target.distance));
    }
    let (linear, angular) = view.command_world;
    // 1 m/s draws as 1 m: a keyboard's 0.15 m/s is a 15 cm arrow.
    lines.arrow(view.tcp.translation, linear, [1.0, 0.85, 0.1, 1.0]);
    lines.arrow(view.tcp.translation, angular * 0.15, [0.9, 0.2, 0.9, 1.0]);
    lines
}

/// The colour of the line to the target: green inside VBT's near-miss band while the
/// failure is to be made, amber outside it, cyan otherwise.
fn target_colour(view: &SessionView, distance: f32) -> [f32; 4] {
    match view.protocol.near_miss_band {
        Some(band) if distance <= band => [0.2, 0.9, 0.3, 1.0],
        Some(_) => [1.0, 0.6, 0.1, 1.0],
        None => [0.2, 0.8, 0.9, 0.9],
    }
}
