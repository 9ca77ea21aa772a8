//! The eframe app: owns the session thread, the device hub and readers, the viewport and the
//! panels, and forwards the keyboard and the buttons to the session.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::Context as _;
use tandem_devices::Readers;
use tandem_input::hub::{DeviceKind, InputHub, Mappings};
use tandem_input::keyboard::{KEYBOARD_ID, keyboard_state};
use tandem_job::Job;
use tandem_policy::PolicyChoice;
use tandem_protocols::camera_feed::CameraFeed;
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::{Driver, ProtocolKind};
use tandem_render::Gpu;
use tandem_session::runner::{SessionRunner, SessionView};
use tandem_session::spec::ConfigureError;
use tandem_session::{Notice, Session, SessionRequest, SessionSpec, SpecError};
use tandem_sim::assets::assets_dir;
use tandem_sim::env::RobotChoice;

use super::browser::EpisodeBrowser;
use super::cameras_panel::CamerasPanel;
use super::chooser::{Chooser, ChooserAction};
use super::close_prompt::ClosePrompt;
use super::evaluation_panel::EvaluationPanel;
use super::frame_stats::FrameStats;
use super::keys::{is_key_name, key_name};
use super::monitor_fit::MonitorFit;
use super::monitor_panel::MonitorPanel;
use super::policy_fit::PolicyFit;
use super::replay::{ReplayAction, ReplayPanel};
use super::review::ReviewForm;
use super::robot_error::{RobotErrorAnswer, RobotErrorDialog};
use super::toasts::Toasts;
use super::viewport::Viewport;
use super::{GuiArgs, devices_panel, help, hud};
use crate::render_feed::{CameraPacing, RenderedFeed};

/// How far R rewinds the world (s).
const REWIND_SECONDS: f32 = 2.0;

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
    monitor: MonitorPanel,
    /// A change of the bar being built on the session thread, until it answers.
    configuring: Option<Job<Result<(), ConfigureError>>>,
    evaluation: EvaluationPanel,
    policy_fit: PolicyFit,
    /// "Fit monitor" in the bar.
    monitor_fit: MonitorFit,
    browser: EpisodeBrowser,
    /// An episode being replayed (the live session runs on behind it, undriven).
    replay: Option<ReplayPanel>,
    /// An episode being read for replay, on a thread of its own (a 1 GB file takes a
    /// second or two).
    replay_opening: Option<(PathBuf, Job<Result<ReplayPanel, String>>)>,
    /// The replay was opened from the episode browser, which comes back when it closes.
    replay_from_browser: bool,
    chooser: Chooser,
    review: ReviewForm,
    close_prompt: ClosePrompt,
    /// A robot that failed to load, until the operator answers.
    robot_error: Option<RobotErrorDialog>,
    help_open: bool,
    notices: Toasts,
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
        let (mappings, problems) = Mappings::load(&assets_dir().join("devices"), is_key_name);
        let mut notices: Vec<Notice> = problems
            .into_iter()
            .map(|e| Notice {
                error: true,
                text: e.to_string(),
            })
            .collect();
        let hub = InputHub::new(mappings);
        hub.publish(
            KEYBOARD_ID,
            DeviceKind::Keyboard,
            "Keyboard",
            keyboard_state(&BTreeSet::new(), &hub.mappings().keyboard),
        );
        let readers = (!args.no_devices).then(|| Readers::start(&hub));
        let mut spec = args.spec();
        let (mut session, said, robot_error) = build_session(&mut spec, &hub)?;
        notices.extend(said);
        session.set_cameras(camera_feed(&args, &gpu, &mut notices))?;
        session.set_unattended(args.keep_all);
        session.set_episode_limit(args.episodes);
        session.set_keep_rewound(args.keep_rewound);
        if args.record && robot_error.is_none() {
            session.handle(SessionRequest::StartRecording);
        }
        let runner = SessionRunner::spawn(session, 1.0).context("starting the session thread")?;
        let browser = EpisodeBrowser::new(&args.out);
        let view = runner.view().clone();
        let viewport = Viewport::new(&render_state, view.task);
        let replay_path = args.replay.clone();
        let mut app = Self {
            chooser: Chooser::new(&spec).with_urdf_path(args.urdf.as_deref()),
            args,
            gpu,
            hub,
            _readers: readers,
            runner,
            view,
            viewport,
            cameras: CamerasPanel::new(&render_state),
            monitor: MonitorPanel::default(),
            configuring: None,
            evaluation: EvaluationPanel::default(),
            policy_fit: PolicyFit::default(),
            monitor_fit: MonitorFit::default(),
            browser,
            replay: None,
            replay_opening: None,
            replay_from_browser: false,
            review: ReviewForm::default(),
            close_prompt: ClosePrompt::default(),
            robot_error: robot_error.map(RobotErrorDialog::at_launch),
            help_open: false,
            notices: notices.into_iter().collect(),
            frames: FrameStats::default(),
            held_keys: BTreeSet::new(),
            keys_for_widgets: BTreeSet::new(),
            exit: ExitState::Running,
        };
        if let Some(path) = replay_path {
            app.open_replay(&path);
        }
        Ok(app)
    }

    /// The episode being replayed, if one is.
    pub fn replay(&self) -> Option<&ReplayPanel> {
        self.replay.as_ref()
    }

    /// Starts reading the episode at `path` for replay (not while an episode is being
    /// recorded: the keys that would drive it are the player's).
    pub fn open_replay(&mut self, path: &Path) {
        if self.view.has_episode_open() {
            self.notices
                .error("finish the episode being recorded before replaying another".into());
            return;
        }
        let file = path.to_path_buf();
        let reading = Job::spawn("reading the episode for replay", move || {
            ReplayPanel::open(&file).map_err(|e| e.to_string())
        });
        self.replay_opening = Some((path.to_path_buf(), reading));
    }

    /// Whether an episode is being read for replay.
    pub fn replay_opening(&self) -> bool {
        self.replay_opening.is_some()
    }

    /// Shows the episode read for replay, once it is.
    fn take_opened_replay(&mut self) {
        let Some(opened) = self.replay_opening.as_mut().and_then(|(_, job)| job.poll()) else {
            return;
        };
        if self.replay_opening.take().is_none() {
            return;
        }
        let opened = opened.unwrap_or_else(|lost| Err(lost.to_string()));
        if self.view.has_episode_open() {
            self.notices
                .error("a recording started while the episode was read; not replaying it".into());
            return;
        }
        match opened {
            Ok(replay) => {
                if let Ok(task) = replay.playback().info().task.parse() {
                    self.viewport.set_task(task);
                }
                // The replay's bar says its keys; closing it goes back to the browser it was
                // opened from.
                self.replay_from_browser = self.browser.open;
                self.browser.open = false;
                self.replay = Some(replay);
            }
            Err(e) => self.notices.error(e),
        }
    }

    /// Back to the live session.
    fn close_replay(&mut self) {
        if self.replay.take().is_some() {
            self.viewport.set_task(self.view.task);
            if std::mem::take(&mut self.replay_from_browser) {
                self.browser.open = true;
            }
        }
    }

    /// The session as of the last frame.
    pub fn view(&self) -> &SessionView {
        &self.view
    }

    /// The device hub (tests publish synthetic devices into it).
    pub fn hub(&self) -> &InputHub {
        &self.hub
    }

    /// Every notice said, newest last (on screen or faded).
    pub fn notices(&self) -> impl Iterator<Item = &Notice> {
        self.notices.iter()
    }

    /// Refreshes the view from the session thread and collects notices.
    fn sync(&mut self) {
        let (view, notices) = {
            let mut shared = self.runner.view();
            let notices = std::mem::take(&mut shared.notices);
            (shared.clone(), notices)
        };
        self.notices.extend(notices);
        for problem in self.hub.take_problems() {
            self.notices.error(problem);
        }
        let task_before = self.view.task;
        self.view = view;
        if self.view.task != task_before && self.replay.is_none() {
            self.viewport.set_task(self.view.task);
        }
        self.take_configured();
        self.take_fitted_policy();
        self.take_fitted_monitor();
        if !self.runner.is_running() {
            self.notices
                .error("the session thread stopped; see the log".into());
        }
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
        self.dialog_has_keys(ctx) || self.replay.is_some()
    }

    /// Whether a text field, the close prompt or the robot error dialog has the keys.
    fn dialog_has_keys(&self, ctx: &egui::Context) -> bool {
        ctx.text_edit_focused() || self.close_prompt.is_open() || self.robot_error.is_some()
    }

    /// The window's own keys: H toggles the key map, V resets the view, B the episode
    /// browser, R rewinds the world two seconds (while recording, the take goes on as an
    /// episode of its own); a replay's keys while one is open. Read in
    /// `ui`, which runs only in drawn frames, so a key press is seen once.
    fn window_keys(&mut self, ctx: &egui::Context) {
        if self.dialog_has_keys(ctx) {
            return;
        }
        let (help, view, browser, rewind) = ctx.input(|i| {
            (
                i.key_pressed(egui::Key::H),
                i.key_pressed(egui::Key::V),
                i.key_pressed(egui::Key::B),
                i.key_pressed(egui::Key::R),
            )
        });
        if let Some(replay) = &mut self.replay {
            if replay.keys(ctx) == ReplayAction::Close {
                self.close_replay();
            }
        } else if rewind {
            self.runner.request(SessionRequest::Rewind(REWIND_SECONDS));
        }
        if help {
            self.help_open = !self.help_open;
        }
        if browser {
            self.browser.toggle();
        }
        if view {
            self.viewport.reset_view();
        }
    }

    /// Asks the session thread to run what the bar now shows (with `monitor`, unless
    /// `None`: the monitor the session runs); the answer is taken by
    /// [`Self::take_configured`].
    fn configure(&mut self, monitor: Option<Option<PathBuf>>) {
        let Some(applied) = &self.view.spec else {
            self.notices
                .error("this session was not built from a spec; it cannot be changed".into());
            return;
        };
        let mut spec = self.chooser.spec(applied);
        if let Some(monitor) = monitor {
            spec.monitor = monitor;
        }
        self.configuring = Some(self.runner.configure(spec));
    }

    /// What the session thread answered to the last change: a robot that cannot be driven
    /// opens its dialog; any other refusal is an error notice; either way the bar shows
    /// again what the session runs.
    fn take_configured(&mut self) {
        let Some(outcome) = self.configuring.as_mut().and_then(Job::poll) else {
            return;
        };
        self.configuring = None;
        let failure = match outcome {
            Ok(Ok(())) => return,
            Ok(Err(e)) => e,
            Err(lost) => {
                self.notices.error(lost.to_string());
                return;
            }
        };
        if let Some(applied) = &self.view.spec {
            self.chooser.follow(applied);
        }
        match failure {
            ConfigureError::Build(SpecError::Robot(e)) => {
                self.robot_error = Some(RobotErrorDialog::on_switch(format!("{e:#}")));
            }
            other => self.notices.error(format!("{other:#}")),
        }
    }

    /// A policy fitted from the bar, once no episode is open: the dataset moves on to its
    /// next round and the policy drives it (under HG-DAgger if the protocol ran none).
    fn take_fitted_policy(&mut self) {
        let Some(fitted) = finished_fit(&self.view, || self.policy_fit.poll(), &mut self.notices)
        else {
            return;
        };
        self.runner.request(SessionRequest::NextRound);
        self.chooser.policy_text = fitted.path.display().to_string();
        self.chooser.policy = PolicyChoice::File(fitted.path.clone());
        let protocol = if self.chooser.protocol.needs_policy() {
            self.chooser.protocol
        } else {
            ProtocolKind::HgDagger
        };
        self.chooser.protocol = protocol;
        self.configure(None);
        self.notices.info(format!(
            "fitted {} on {} expert steps of {} episodes; it drives round {} under {}",
            fitted.path.display(),
            fitted.steps,
            fitted.episodes,
            self.view.round + 1,
            protocol.label()
        ));
    }

    /// A monitor fitted from the bar, once no episode is open: it is previewed (and asks for
    /// help under robot-gated DAgger), and how its rule was calibrated is said, with a
    /// warning when it could not be.
    fn take_fitted_monitor(&mut self) {
        let Some(fitted) = finished_fit(&self.view, || self.monitor_fit.poll(), &mut self.notices)
        else {
            return;
        };
        let calibration = fitted.calibration.as_ref();
        self.notices.info(format!(
            "fitted {} on {} episodes; {}",
            fitted.path.display(),
            fitted.episodes,
            calibration.map_or_else(|| "its rule was given".to_string(), |c| c.summary())
        ));
        if let Some(warning) = calibration.and_then(|c| c.warning()) {
            self.notices.error(warning);
        }
        self.configure(Some(Some(fitted.path)));
    }

    /// The chooser's bar at the top, and what it asks for; `locked` while an episode is open.
    /// Returns the window's area below it, where the floating windows stay (they never cover
    /// the bar's buttons).
    fn top_bar(&mut self, ui: &mut egui::Ui, frame: egui::Frame, locked: bool) -> egui::Rect {
        let (chooser, view) = (&mut self.chooser, &self.view);
        let (fit, monitor_fit) = (&self.policy_fit, &self.monitor_fit);
        let bar = egui::Panel::top("chooser")
            .frame(frame)
            .show(ui, |ui| chooser.show(ui, view, locked, fit, monitor_fit));
        self.act_on(bar.inner);
        ui.ctx().content_rect().with_min_y(bar.response.rect.max.y)
    }

    fn act_on(&mut self, action: ChooserAction) {
        match action {
            ChooserAction::None => {}
            ChooserAction::Request(request) => self.runner.request(request),
            ChooserAction::Configure => self.configure(None),
            ChooserAction::LoadMonitor => {
                // The last monitor's folder, else the dataset folder (`tandem monitor fit`
                // writes beside the episodes it is pointed at), else the working directory.
                let folder = self
                    .view
                    .monitor_file
                    .as_ref()
                    .and_then(|m| m.path.parent().map(Path::to_path_buf))
                    .into_iter()
                    .chain([self.args.out.clone()])
                    .find(|p| p.is_dir())
                    .unwrap_or_else(|| PathBuf::from("."));
                let folder = folder.canonicalize().unwrap_or(folder);
                self.monitor.open_dialog(&folder);
            }
            ChooserAction::UnloadMonitor => self.configure(Some(None)),
            ChooserAction::EvaluateMonitor => {
                if let Some(monitor) = &self.view.monitor_file {
                    let folder = Some(self.args.out.clone())
                        .filter(|p| p.is_dir())
                        .unwrap_or_else(|| PathBuf::from("."));
                    let folder = folder.canonicalize().unwrap_or(folder);
                    self.evaluation.open_dialog(&monitor.path, &folder);
                }
            }
            ChooserAction::FitPolicy => {
                self.policy_fit
                    .start(&self.view.dataset, self.view.round, self.view.task);
            }
            ChooserAction::FitMonitor(kind) => {
                self.monitor_fit
                    .start(&self.view.dataset, kind, self.view.round)
            }
            ChooserAction::ToggleHelp => self.help_open = !self.help_open,
            ChooserAction::ToggleBrowser => self.browser.toggle(),
        }
    }

    /// The robot error dialog, if up, and what its answer does.
    fn show_robot_error(&mut self, ctx: &egui::Context) {
        let Some(dialog) = &self.robot_error else {
            return;
        };
        let builtin = self.view.task.robot().name();
        let current = match self.view.spec.as_ref().map(|s| &s.robot) {
            Some(RobotChoice::Urdf { path, .. }) => path.display().to_string(),
            _ => builtin.to_string(),
        };
        match dialog.show(ctx, builtin, &current) {
            None => {}
            Some(RobotErrorAnswer::UseBuiltin) => {
                self.robot_error = None;
                if self.args.record {
                    self.runner.request(SessionRequest::StartRecording);
                }
            }
            Some(RobotErrorAnswer::KeepCurrent) => self.robot_error = None,
            Some(RobotErrorAnswer::Quit) => {
                self.robot_error = None;
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
    }

    /// Counts the frame and, in a `--frames` or `--episodes` run, saves the screenshot and
    /// the figures and closes the window once the count is reached.
    fn finish_frame(&mut self, ctx: &egui::Context) {
        self.frames.tick();
        let frames_done = self
            .args
            .frames
            .is_some_and(|limit| self.frames.count() >= limit);
        let episodes_done = self
            .args
            .episodes
            .is_some_and(|limit| self.view.saved.len() >= limit);
        match &self.exit {
            ExitState::Running if frames_done || episodes_done => {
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
        if crate::signals::close_requested() && !matches!(self.exit, ExitState::Closing) {
            // A clean close: the session finishes the open take as it shuts down.
            self.exit = ExitState::Closing;
            self.close_prompt.allow_close();
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
        self.close_prompt.intercept(ctx, &self.view);
        self.read_keyboard(ctx);
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        self.window_keys(&ctx);

        let recording_busy = self.view.has_episode_open();
        if recording_busy && self.replay.is_some() {
            // Recording started from the bar: the keys drive the robot again.
            self.close_replay();
        }
        self.take_opened_replay();
        if let Some(replay) = &mut self.replay {
            replay.update(&ctx);
        }
        // Panels are not filled: the window's clear colour is their background, so a software
        // rasteriser shades each pixel once less.
        let unfilled = egui::Frame::side_top_panel(ui.style()).fill(egui::Color32::TRANSPARENT);
        let below_bar = self.top_bar(ui, unfilled, recording_busy);

        if let Some(replay) = &mut self.replay {
            let action = egui::Panel::bottom("replay")
                .frame(unfilled)
                .resizable(true)
                .default_size(380.0)
                .show(ui, |ui| replay.controls(ui))
                .inner;
            if action == ReplayAction::Close {
                self.close_replay();
            }
        }

        egui::Panel::left("hud")
            .frame(unfilled)
            .resizable(true)
            .default_size(320.0)
            .size_range(260.0..=520.0)
            .show(ui, |ui| {
                // The scroll bar takes a column of its own instead of floating over the
                // figures; a line wider than the panel scrolls rather than widening it for
                // good (the panel keeps the width it was given).
                ui.spacing_mut().scroll = egui::style::ScrollStyle::solid();
                egui::ScrollArea::both().show(ui, |ui| {
                    if let Some(replay) = &self.replay {
                        replay.details(ui);
                        return;
                    }
                    hud::show(ui, &self.view, &self.frames, self.hub.mappings());
                    ui.separator();
                    let devices_drive = self.chooser.operator == OperatorChoice::Human
                        && self.view.protocol.driver == Driver::Human;
                    devices_panel::show(ui, &self.hub, devices_drive);
                });
            });

        if let Some(path) = self.monitor.show_dialog(&ctx) {
            if recording_busy {
                self.notices
                    .error("a monitor is loaded between episodes, not into an open one".into());
            } else {
                self.configure(Some(Some(path)));
            }
        }
        if let Some(replay) = &self.replay {
            if !replay.images().is_empty() {
                egui::Panel::right("cameras")
                    .frame(unfilled)
                    .resizable(true)
                    .default_size(340.0)
                    .show(ui, |ui| self.cameras.show(ui, replay.images()));
            }
        } else if !self.view.images.is_empty() || self.view.monitor.is_some() {
            egui::Panel::right("cameras")
                .frame(unfilled)
                .resizable(true)
                .default_size(340.0)
                .show(ui, |ui| {
                    if !self.view.images.is_empty() {
                        self.cameras.show(ui, &self.view.images);
                    }
                    self.monitor.show(ui, &self.view);
                });
        }

        let busy = self
            .replay_opening
            .as_ref()
            .map(|(path, _)| format!("reading {} for replay…", path.display()));
        egui::CentralPanel::default()
            .frame(egui::Frame::central_panel(ui.style()).fill(egui::Color32::TRANSPARENT))
            .show(ui, |ui| {
                match &self.replay {
                    Some(replay) => self.viewport.show_replay(
                        ui,
                        replay.playback(),
                        replay.visuals(),
                        replay.index(),
                    ),
                    None => self.viewport.show(ui, &self.view),
                }
                self.notices.show(
                    ui,
                    busy.as_deref(),
                    "Press H for the key map. Enter starts and stops recording.",
                );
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
        self.evaluation.show(&ctx, below_bar);
        self.browser.show(
            &ctx,
            below_bar,
            self.view.saved.len(),
            self.view.task,
            &self.view.operator,
        );
        if let Some(path) = self.browser.take_replay_request() {
            self.open_replay(&path);
        }
        self.show_robot_error(&ctx);
        if self.help_open {
            help::show(&ctx, below_bar, self.hub.mappings(), &mut self.help_open);
        }
        self.finish_frame(&ctx);
        ctx.request_repaint();
    }
}

/// A fit's result to act on, taken only between episodes (`poll` is the fit's, called once no
/// episode is open, so a result waits in its job until then); a fit that failed is said in
/// an error notice.
fn finished_fit<T>(
    view: &SessionView,
    poll: impl FnOnce() -> Option<Result<T, String>>,
    notices: &mut Toasts,
) -> Option<T> {
    if view.has_episode_open() {
        return None;
    }
    match poll()? {
        Ok(fitted) => Some(fitted),
        Err(e) => {
            notices.error(e);
            None
        }
    }
}

/// The session of `spec` for the window. A robot that cannot be driven is replaced by the
/// task's built-in one, and its error returned for the dialog; a monitor that does not load
/// or fit is left out, with a notice saying why. `spec` is left as what was built.
fn build_session(
    spec: &mut SessionSpec,
    hub: &InputHub,
) -> anyhow::Result<(Session, Vec<Notice>, Option<String>)> {
    let mut notices = Vec::new();
    let mut robot_error = None;
    loop {
        match spec.build(Some(hub), None) {
            Ok((session, said)) => {
                notices.extend(said);
                return Ok((session, notices, robot_error));
            }
            Err(SpecError::Robot(e)) if spec.robot != RobotChoice::Builtin => {
                robot_error = Some(e.to_string());
                spec.robot = RobotChoice::Builtin;
            }
            Err(SpecError::Monitor(e)) if spec.monitor.is_some() => {
                notices.push(Notice {
                    error: true,
                    text: format!("{e}; running without a monitor"),
                });
                spec.monitor = None;
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// The task cameras' feed (none with `--no-cameras`): rendered on a device of their own, so
/// their work queues beside the window's frames instead of behind them, or on the window's
/// when no second device can be had (said in a notice).
fn camera_feed(
    args: &GuiArgs,
    gpu: &Gpu,
    notices: &mut Vec<Notice>,
) -> Option<Box<dyn CameraFeed>> {
    if args.no_cameras {
        return None;
    }
    let pacing = CameraPacing::SpreadOverPeriod;
    let feed = RenderedFeed::headless(false, pacing).unwrap_or_else(|e| {
        notices.push(Notice {
            error: false,
            text: format!("cameras render on the window's device ({e})"),
        });
        RenderedFeed::new(gpu.clone(), false, pacing)
    });
    Some(Box::new(feed))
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
