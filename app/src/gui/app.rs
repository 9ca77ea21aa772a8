//! The eframe app: owns the session thread, the device hub and readers, the viewport and the
//! panels, and forwards the keyboard and the buttons to the session.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::Context as _;
use tandem_input::hub::{DeviceKind, InputHub, Mappings};
use tandem_input::keyboard::{KEYBOARD_ID, keyboard_state};
use tandem_input::mapping::Mapping;
use tandem_input::readers::{Readers, gamepad};
use tandem_input::spacemouse;
use tandem_protocols::camera_feed::CameraFeed;
use tandem_protocols::episode::WriteConfig;
use tandem_protocols::recording::Dataset;
use tandem_protocols::session::runner::{RunnerRequest, SessionRunner, SessionView};
use tandem_protocols::session::{
    DEMO_PROTOCOL, ExpertOperator, Notice, Operator, Session, SessionRequest,
};
use tandem_render::Gpu;
use tandem_sim::assets::assets_dir;
use tandem_sim::env::Env;
use tandem_sim::expert::ExpertConfig;

use super::cameras_panel::CamerasPanel;
use super::chooser::{Chooser, ChooserAction, RobotChoice, build_env};
use super::close_prompt::ClosePrompt;
use super::frame_stats::FrameStats;
use super::keys::{is_key_name, key_name};
use super::review::ReviewForm;
use super::viewport::Viewport;
use super::{GuiArgs, OperatorChoice, devices_panel, help, hud};
use crate::human::HumanOperator;
use crate::render_feed::{CameraPacing, RenderedFeed};

/// Notices kept on screen.
const NOTICES_SHOWN: usize = 6;

/// The Tandem window.
pub struct TandemApp {
    args: GuiArgs,
    gpu: Gpu,
    hub: InputHub,
    _readers: Option<Readers>,
    runner: SessionRunner,
    view: SessionView,
    viewport: Viewport,
    cameras: CamerasPanel,
    chooser: Chooser,
    review: ReviewForm,
    close_prompt: ClosePrompt,
    help_open: bool,
    notices: Vec<(Instant, Notice)>,
    frames: FrameStats,
    held_keys: BTreeSet<String>,
    /// Keys pressed for a text field or the close prompt, kept from driving until released.
    keys_for_widgets: BTreeSet<String>,
    exit: ExitState,
}

/// Progress of a `--frames` run towards closing the window.
enum ExitState {
    Running,
    /// Waiting for the screenshot requested at the last frame.
    Screenshot(Arc<Mutex<Option<Arc<egui::ColorImage>>>>),
    Closing,
}

impl TandemApp {
    /// Builds the app on the window's wgpu device: loads the device mappings, opens the
    /// dataset (recovering interrupted recordings) and starts the session thread.
    pub fn new(cc: &eframe::CreationContext<'_>, args: GuiArgs) -> anyhow::Result<Self> {
        let render_state = cc
            .wgpu_render_state
            .clone()
            .context("the window has no wgpu renderer")?;
        let info = render_state.adapter.get_info();
        super::use_flat_style(
            &cc.egui_ctx,
            info.device_type == eframe::egui_wgpu::wgpu::DeviceType::Cpu,
        );
        let gpu = Gpu::new(
            render_state.device.clone(),
            render_state.queue.clone(),
            format!("{} ({:?})", info.name, info.backend),
        );
        let mut notices = Vec::new();
        let mappings = load_mappings(&mut notices);
        let hub = InputHub::new(mappings);
        hub.publish(
            KEYBOARD_ID,
            DeviceKind::Keyboard,
            "Keyboard",
            keyboard_state(&BTreeSet::new(), &hub.mappings().keyboard),
        );
        let readers = (!args.no_devices).then(|| Readers::start(&hub));

        let (dataset, recoveries) = Dataset::open(&args.out, args.task.name(), DEMO_PROTOCOL)
            .with_context(|| format!("opening the dataset folder {}", args.out.display()))?;
        for recovery in recoveries {
            notices.push(match recovery {
                Ok(r) => Notice {
                    error: false,
                    text: format!(
                        "recovered an interrupted recording: {} ({} steps)",
                        r.path.display(),
                        r.steps
                    ),
                },
                Err(e) => Notice {
                    error: true,
                    text: format!("could not recover a recording: {e}"),
                },
            });
        }
        // A URDF given on the command line that cannot drive is an error in the window, and
        // the task's built-in robot drives meanwhile.
        let from_urdf = args.urdf.as_ref().map(|path| {
            let robot = RobotChoice::Urdf(path.clone());
            build_env(args.task, &robot, args.seed).map(|env| (robot, env))
        });
        let (robot, env) = match from_urdf {
            Some(Ok(built)) => built,
            failed_or_none => {
                if let Some(Err(text)) = failed_or_none {
                    notices.push(Notice {
                        error: true,
                        text: format!("{text}; the built-in robot drives instead"),
                    });
                }
                let env = build_env(args.task, &RobotChoice::Builtin, args.seed)
                    .map_err(anyhow::Error::msg)?;
                (RobotChoice::Builtin, env)
            }
        };
        let operator = make_operator(args.operator, &hub, &env).map_err(anyhow::Error::msg)?;
        // The cameras render on a device of their own, so their work queues beside the
        // window's frames instead of behind them.
        let cameras: Option<Box<dyn CameraFeed>> = if args.no_cameras {
            None
        } else {
            let pacing = CameraPacing::SpreadOverPeriod;
            let feed = RenderedFeed::headless(false, pacing).unwrap_or_else(|e| {
                notices.push(Notice {
                    error: false,
                    text: format!("cameras render on the window's device ({e})"),
                });
                RenderedFeed::new(gpu.clone(), false, pacing)
            });
            Some(Box::new(feed))
        };
        let mut session = Session::new(env, operator, cameras, dataset, WriteConfig::default());
        session.set_unattended(args.keep_all);
        if args.record {
            session.handle(SessionRequest::StartRecording);
        }
        let runner = SessionRunner::spawn(session, 1.0);
        let view = runner.view().clone();
        let viewport = Viewport::new(&render_state, view.task);
        let now = Instant::now();
        Ok(Self {
            chooser: Chooser::new(args.task, robot, args.seed, args.operator)
                .with_urdf_path(args.urdf.as_deref()),
            args,
            gpu,
            hub,
            _readers: readers,
            runner,
            view,
            viewport,
            cameras: CamerasPanel::new(&render_state),
            review: ReviewForm::default(),
            close_prompt: ClosePrompt::default(),
            help_open: false,
            notices: notices.into_iter().map(|n| (now, n)).collect(),
            frames: FrameStats::default(),
            held_keys: BTreeSet::new(),
            keys_for_widgets: BTreeSet::new(),
            exit: ExitState::Running,
        })
    }

    /// The session as of the last frame.
    pub fn view(&self) -> &SessionView {
        &self.view
    }

    /// The device hub (tests publish synthetic devices into it).
    pub fn hub(&self) -> &InputHub {
        &self.hub
    }

    /// Notices on screen, newest last.
    pub fn notices(&self) -> impl Iterator<Item = &Notice> {
        self.notices.iter().map(|(_, n)| n)
    }

    /// Refreshes the view from the session thread and collects notices.
    fn sync(&mut self) {
        let mut fresh = {
            let mut shared = self.runner.view();
            let notices = std::mem::take(&mut shared.notices);
            let view = shared.clone();
            (view, notices)
        };
        let now = Instant::now();
        for notice in fresh.1.drain(..) {
            self.notices.push((now, notice));
        }
        for problem in self.hub.take_problems() {
            self.notices.push((
                now,
                Notice {
                    error: true,
                    text: problem,
                },
            ));
        }
        self.view = fresh.0;
        if !self.runner.is_running() {
            self.push_error("the session thread stopped; see the log".into());
        }
    }

    fn push_error(&mut self, text: String) {
        if self.notices.last().is_some_and(|(_, n)| n.text == text) {
            return;
        }
        self.notices
            .push((Instant::now(), Notice { error: true, text }));
    }

    /// The keyboard as a device, unless a text field has the keys. A key pressed and
    /// released within one frame is published as held for that frame (the hub keeps the
    /// press until the session reads it). Read every frame, also while the window is hidden,
    /// so a key held when the window is minimised or loses focus is released.
    fn read_keyboard(&mut self, ctx: &egui::Context) {
        // A window whose frames are not drawn (hidden, or not given frames by the compositor)
        // only runs `logic`, and egui's key state is then stale; only the raw viewport info
        // and focus are fresh. So it drives nothing if hidden, or if it had the keyboard and
        // the raw flag says it lost it. (The raw flag alone is not enough: it starts false
        // until a window manager gives focus, and a bare X server never does.)
        let away = ctx
            .input(|i| i.raw.viewport().visible() == Some(false) || (i.focused && !i.raw.focused));
        // Keys for a text field or the close prompt do not drive the robot, and go on not
        // driving it until released: the Enter that commits a field must not also record.
        let elsewhere = self.keyboard_taken(ctx);
        let down: BTreeSet<String> = if away {
            BTreeSet::new()
        } else {
            ctx.input(|i| {
                let pressed = i.events.iter().filter_map(|event| match event {
                    egui::Event::Key {
                        key, pressed: true, ..
                    } => Some(key_name(*key)),
                    _ => None,
                });
                i.keys_down
                    .iter()
                    .map(|&k| key_name(k))
                    .chain(pressed)
                    .collect()
            })
        };
        let held: BTreeSet<String> = if elsewhere {
            self.keys_for_widgets.extend(down);
            BTreeSet::new()
        } else {
            self.keys_for_widgets.retain(|k| down.contains(k));
            down.difference(&self.keys_for_widgets).cloned().collect()
        };
        if held != self.held_keys || self.frames.count() == 0 {
            let state = keyboard_state(&held, &self.hub.mappings().keyboard);
            self.hub
                .publish(KEYBOARD_ID, DeviceKind::Keyboard, "Keyboard", state);
            self.held_keys = held;
        }
    }

    /// Whether the keys are for a widget: a text field being typed in, or the close prompt.
    fn keyboard_taken(&self, ctx: &egui::Context) -> bool {
        ctx.text_edit_focused() || self.close_prompt.is_open()
    }

    /// The window's own keys: H toggles the key map, V resets the view. Read in `ui`, which
    /// runs only in drawn frames, so a key press is seen once.
    fn window_keys(&mut self, ctx: &egui::Context) {
        if self.keyboard_taken(ctx) {
            return;
        }
        let (help, view) =
            ctx.input(|i| (i.key_pressed(egui::Key::H), i.key_pressed(egui::Key::V)));
        if help {
            self.help_open = !self.help_open;
        }
        if view {
            self.viewport.reset_view();
        }
    }

    fn act_on(&mut self, action: ChooserAction) {
        match action {
            ChooserAction::None => {}
            ChooserAction::Request(request) => self.runner.request(request),
            ChooserAction::Rebuild => {
                let choice = &self.chooser;
                match build_env(choice.task, &choice.robot, choice.seed).and_then(|env| {
                    let operator = make_operator(choice.operator, &self.hub, &env)?;
                    Ok((env, operator))
                }) {
                    Ok((env, operator)) => {
                        self.chooser.built();
                        self.viewport.set_task(env.task().kind());
                        self.runner
                            .send(RunnerRequest::Replace(Box::new(env), operator));
                    }
                    Err(text) => {
                        self.chooser.build_failed();
                        self.push_error(text);
                    }
                }
            }
            ChooserAction::Operator(choice) => {
                let env = build_env(self.view.task, &self.chooser.robot, self.view.seed);
                match env.and_then(|env| make_operator(choice, &self.hub, &env)) {
                    Ok(operator) => self.runner.send(RunnerRequest::SetOperator(operator)),
                    Err(text) => self.push_error(text),
                }
            }
            ChooserAction::ToggleHelp => self.help_open = !self.help_open,
        }
    }

    /// Counts the frame and, in a `--frames` run, saves the screenshot and the figures and
    /// closes the window once the count is reached.
    fn finish_frame(&mut self, ctx: &egui::Context) {
        self.frames.tick();
        let Some(limit) = self.args.frames else {
            return;
        };
        match &self.exit {
            ExitState::Running if self.frames.count() >= limit => {
                if self.args.screenshot.is_some() {
                    let slot: Arc<Mutex<Option<Arc<egui::ColorImage>>>> = Default::default();
                    let filled = slot.clone();
                    ctx.request_screenshot(move |image| {
                        if let Ok(mut s) = filled.lock() {
                            *s = Some(image);
                        }
                    });
                    self.exit = ExitState::Screenshot(slot);
                } else {
                    self.exit = ExitState::Closing;
                }
            }
            ExitState::Screenshot(slot) => {
                let image = slot.lock().ok().and_then(|mut s| s.take());
                if let Some(image) = image {
                    if let Some(path) = &self.args.screenshot
                        && let Err(e) = save_png(path, &image)
                    {
                        eprintln!("error: {e:#}");
                    }
                    self.exit = ExitState::Closing;
                }
            }
            _ => {}
        }
        if matches!(self.exit, ExitState::Closing) {
            if let Some(path) = &self.args.stats {
                let size = ctx.content_rect().size() * ctx.pixels_per_point();
                let figures = self
                    .frames
                    .report(&self.view.stats, size, &self.gpu.adapter);
                if let Err(e) = write_json(path, &figures) {
                    eprintln!("error: {e:#}");
                }
            }
            self.close_prompt.allow_close();
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }
}

impl eframe::App for TandemApp {
    fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
        visuals.panel_fill.to_normalized_gamma_f32()
    }

    /// Runs every frame, also while the window is minimised and `ui` is not called.
    fn logic(&mut self, ctx: &egui::Context, _frame: &mut eframe::Frame) {
        release_widget_focus(ctx);
        self.sync();
        self.close_prompt.intercept(ctx, &self.view);
        self.read_keyboard(ctx);
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        self.window_keys(&ctx);

        let recording_busy = self.view.has_episode_open();
        // Panels are not filled: the window's clear colour is their background, so a software
        // rasteriser shades each pixel once less.
        let unfilled = egui::Frame::side_top_panel(ui.style()).fill(egui::Color32::TRANSPARENT);
        let action = egui::Panel::top("chooser")
            .frame(unfilled)
            .show(ui, |ui| self.chooser.show(ui, &self.view, recording_busy))
            .inner;
        self.act_on(action);

        egui::Panel::bottom("notices")
            .frame(unfilled)
            .resizable(false)
            .show(ui, |ui| show_notices(ui, &self.notices));

        egui::Panel::left("hud")
            .frame(unfilled)
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    hud::show(ui, &self.view, &self.frames);
                    ui.separator();
                    devices_panel::show(ui, &self.hub, self.view.operator != "expert");
                });
            });

        if !self.view.images.is_empty() {
            egui::Panel::right("cameras")
                .frame(unfilled)
                .resizable(true)
                .default_size(340.0)
                .show(ui, |ui| self.cameras.show(ui, &self.view));
        }

        egui::CentralPanel::default()
            .frame(egui::Frame::central_panel(ui.style()).fill(egui::Color32::TRANSPARENT))
            .show(ui, |ui| {
                self.viewport.show(ui, &self.view);
            });

        // The close prompt, once up, stays above the review it asks about.
        if !self.close_prompt.is_open()
            && let Some(request) = self.review.show(&ctx, &self.view)
        {
            self.runner.request(request);
        }
        if let Some(request) = self.close_prompt.show(&ctx, &self.view) {
            self.runner.request(request);
        }
        if self.help_open {
            help::show(&ctx, &self.hub.mappings().keyboard, &mut self.help_open);
        }
        self.finish_frame(&ctx);
        ctx.request_repaint();
    }
}

/// The operator for a choice: the devices, or the task's expert.
pub fn make_operator(
    choice: OperatorChoice,
    hub: &InputHub,
    env: &Env,
) -> Result<Box<dyn Operator>, String> {
    Ok(match choice {
        OperatorChoice::Human => Box::new(HumanOperator::new(hub.clone())),
        OperatorChoice::Expert => Box::new(
            ExpertOperator::new(
                env,
                ExpertConfig {
                    seed: env.config().seed,
                    ..ExpertConfig::default()
                },
            )
            .map_err(|e| e.to_string())?,
        ),
    })
}

/// The mappings of `assets/devices/`; a file that cannot be used gives a notice and an empty
/// mapping for its device kind (that kind then drives nothing).
fn load_mappings(notices: &mut Vec<Notice>) -> Mappings {
    let dir = assets_dir().join("devices");
    let mut load = |file: &str, name: &str| match Mapping::load(&dir.join(file)) {
        Ok(mapping) => mapping,
        Err(e) => {
            notices.push(Notice {
                error: true,
                text: format!("{e}; the {name} drives nothing"),
            });
            Mapping {
                name: format!("{name} (mapping failed to load)"),
                require_deadman: false,
                limits: Default::default(),
                axes: Vec::new(),
                buttons: Vec::new(),
            }
        }
    };
    let keyboard = load("keyboard.toml", "keyboard");
    let gamepad = load("gamepad.toml", "gamepad");
    let spacemouse = load("spacemouse.toml", "SpaceMouse");
    let mut check = |file: &str, mapping: &Mapping, known: fn(&str) -> bool| {
        let unknown: Vec<&str> = mapping.input_names().filter(|n| !known(n)).collect();
        if !unknown.is_empty() {
            notices.push(Notice {
                error: true,
                text: format!(
                    "{}: the device has no input named {}; those do nothing",
                    dir.join(file).display(),
                    unknown.join(", ")
                ),
            });
        }
    };
    check("keyboard.toml", &keyboard, is_key_name);
    check("gamepad.toml", &gamepad, gamepad::is_input_name);
    check("spacemouse.toml", &spacemouse, spacemouse::is_input_name);
    Mappings {
        keyboard,
        gamepad,
        spacemouse,
    }
}

/// Tab and the arrow keys drive the robot, but egui also moves keyboard focus with them: a
/// button given focus that way loses it before the widgets of the next frame run, so Space
/// and Enter stay the gripper and record keys rather than pressing it. Text fields keep it.
fn release_widget_focus(ctx: &egui::Context) {
    if !ctx.text_edit_focused()
        && let Some(id) = ctx.memory(|m| m.focused())
    {
        ctx.memory_mut(|m| m.surrender_focus(id));
    }
}

fn show_notices(ui: &mut egui::Ui, notices: &[(Instant, Notice)]) {
    if notices.is_empty() {
        ui.weak("Press H for the key map. Enter starts and stops recording.");
        return;
    }
    let start = notices.len().saturating_sub(NOTICES_SHOWN);
    for (at, notice) in &notices[start..] {
        let age = at.elapsed().as_secs();
        let text = format!("{}  ({age} s ago)", notice.text);
        if notice.error {
            ui.colored_label(ui.visuals().error_fg_color, text);
        } else {
            ui.label(text);
        }
    }
}

fn save_png(path: &Path, image: &egui::ColorImage) -> anyhow::Result<()> {
    let [w, h] = image.size;
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
    image::save_buffer(path, &bytes, w as u32, h as u32, image::ColorType::Rgba8)
        .with_context(|| format!("saving the screenshot {}", path.display()))
}

fn write_json(path: &Path, value: &serde_json::Value) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}
