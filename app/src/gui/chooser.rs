//! The top bar: task, robot (built-in, or a URDF file picked in a file dialog or typed), seed,
//! reset, protocol, operator, the record button and the runtime monitor. A change is sent
//! to the session thread as a spec, built there through the same code as the command line;
//! a bad URDF or monitor is an error in the window, and the bar shows again what runs.

use std::path::{Path, PathBuf};

use egui_file::FileDialog;
use strum::IntoEnumIterator;
use tandem_episode::{VideoCodec, WriteConfig};
use tandem_monitor::calibrate::DEFAULT_FALSE_ALARMS;
use tandem_monitor::file::MonitorKind;
use tandem_policy::PolicyChoice;
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::runner::SessionView;
use tandem_session::{SessionRequest, SessionSpec, SessionState};
use tandem_sim::assets::assets_dir;
use tandem_sim::env::RobotChoice;
use tandem_sim::task::TaskKind;

use super::monitor_fit::{self, MonitorFit};
use super::policy_fit::PolicyFit;

/// What the bar asks the app to do this frame.
#[derive(Debug)]
pub enum ChooserAction {
    /// Nothing.
    None,
    /// A request for the session.
    Request(SessionRequest),
    /// The task, robot, protocol or operator changed: run what the bar shows
    /// ([`Chooser::spec`]).
    Configure,
    /// Open the file dialog on monitor manifests.
    LoadMonitor,
    /// Stop running the monitor.
    UnloadMonitor,
    /// Evaluate the loaded monitor over a dataset folder.
    EvaluateMonitor,
    /// Fit a monitor of this kind on the dataset's episodes and preview it.
    FitMonitor(MonitorKind),
    /// Fit a policy on the dataset's episodes, deploy it and open the next round.
    FitPolicy,
    /// Show or hide the key map.
    ToggleHelp,
    /// Show or hide the episode browser.
    ToggleBrowser,
}

/// The bar's state.
#[derive(Debug)]
pub struct Chooser {
    /// The chosen task.
    pub task: TaskKind,
    /// The chosen robot.
    pub robot: RobotChoice,
    /// The seed of the next reset.
    pub seed: u64,
    /// Who drives.
    pub operator: OperatorChoice,
    /// The collection protocol.
    pub protocol: ProtocolKind,
    /// The URDF path being typed (Enter loads it), or the one last picked.
    pub urdf_path: String,
    /// The "Open URDF…" file dialog while it is open.
    urdf_dialog: Option<FileDialog>,
    /// The policy chosen.
    pub policy: PolicyChoice,
    /// The policy's URL or file as typed (Enter runs it), or as last picked.
    pub policy_text: String,
    /// The "Load policy…" file dialog while it is open.
    policy_dialog: Option<FileDialog>,
    /// How the next recordings store their camera images.
    pub video: VideoCodec,
    /// The H.264 settings the Video choice returns to from raw (the command line's).
    h264: VideoCodec,
}

impl Chooser {
    /// The bar showing what `spec` chose.
    pub fn new(spec: &SessionSpec) -> Self {
        let mut chooser = Self {
            task: spec.task,
            robot: spec.robot.clone(),
            seed: spec.seed,
            operator: spec.operator,
            protocol: spec.protocol,
            urdf_path: String::new(),
            urdf_dialog: None,
            policy: spec.policy.clone(),
            policy_text: match &spec.policy {
                PolicyChoice::Scripted(_) => String::new(),
                PolicyChoice::File(path) => path.display().to_string(),
                PolicyChoice::Server(url) => url.clone(),
            },
            policy_dialog: None,
            video: spec.write.video,
            h264: match spec.write.video {
                VideoCodec::Raw => VideoCodec::default(),
                h264 => h264,
            },
        };
        chooser.follow(spec);
        chooser
    }

    /// The bar with `path` in its URDF field (a command-line URDF, even one that failed to
    /// load, so it can be corrected).
    pub fn with_urdf_path(mut self, path: Option<&Path>) -> Self {
        if let Some(path) = path {
            self.urdf_path = path.display().to_string();
        }
        self
    }

    /// Shows what `applied` runs (after a change was refused): the task, robot, protocol,
    /// operator and policy. A typed URDF path or policy stays, to be corrected.
    pub fn follow(&mut self, applied: &SessionSpec) {
        self.video = applied.write.video;
        if let VideoCodec::H264 { .. } = applied.write.video {
            self.h264 = applied.write.video;
        }
        self.task = applied.task;
        self.robot = applied.robot.clone();
        self.operator = applied.operator;
        self.protocol = applied.protocol;
        self.policy = applied.policy.clone();
        if let RobotChoice::Urdf { path, .. } = &self.robot
            && self.urdf_path.is_empty()
        {
            self.urdf_path = path.display().to_string();
        }
    }

    /// `applied` (what the session runs) with the bar's choices: the spec a change asks
    /// the session for.
    pub fn spec(&self, applied: &SessionSpec) -> SessionSpec {
        SessionSpec {
            task: self.task,
            robot: self.robot.clone(),
            seed: self.seed,
            protocol: self.protocol,
            operator: self.operator,
            policy: self.policy.clone(),
            write: WriteConfig {
                video: self.video,
                ..applied.write.clone()
            },
            ..applied.clone()
        }
    }

    /// Switches to `path` with the profile beside it (the app then builds it, and refuses
    /// it with the reason if the task needs what the robot lacks).
    fn choose_urdf(&mut self, path: PathBuf) -> ChooserAction {
        self.urdf_path = path.display().to_string();
        self.robot = RobotChoice::urdf(path);
        ChooserAction::Configure
    }

    /// Opens the file dialog on the typed path's folder, or on the built-in robots'.
    fn open_urdf_dialog(&mut self) {
        let typed = PathBuf::from(self.urdf_path.trim());
        let folder = typed
            .parent()
            .filter(|p| p.is_dir())
            .map(Path::to_path_buf)
            .unwrap_or_else(|| assets_dir().join("robots"));
        let folder = folder.canonicalize().unwrap_or(folder);
        let mut dialog = FileDialog::open_file()
            .title("Open URDF")
            .initial_path(folder)
            .show_new_folder(false)
            .show_rename(false)
            .show_files_filter(Box::new(|path: &Path| {
                path.extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("urdf"))
            }));
        dialog.open();
        self.urdf_dialog = Some(dialog);
    }

    /// Shows the file dialog if it is open; the file picked, once.
    fn show_urdf_dialog(&mut self, ctx: &egui::Context) -> Option<PathBuf> {
        super::show_file_dialog(&mut self.urdf_dialog, ctx)
    }

    /// Draws the bar; `locked` while an episode is recorded or reviewed.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        view: &SessionView,
        locked: bool,
        fit: &PolicyFit,
        monitor_fit: &MonitorFit,
    ) -> ChooserAction {
        let mut action = ChooserAction::None;
        // Two rows whose contents do not depend on the session's state before the controls
        // that change (the record button keeps its width), so nothing jumps between rows:
        // the session and the scene first, then who drives and what watches.
        // A button that does not fit its row goes to the next line whole, rather than
        // wrapping its label into a tall narrow column.
        ui.style_mut().wrap_mode = Some(egui::TextWrapMode::Extend);
        ui.horizontal_wrapped(|ui| {
            session_buttons(ui, view, &mut action);
            ui.separator();
            ui.add_enabled_ui(!locked, |ui| self.scene(ui, &mut action));
            ui.separator();
            ui.add_enabled_ui(!locked, |ui| self.video_choice(ui, &mut action));
        });
        ui.horizontal_wrapped(|ui| {
            ui.add_enabled_ui(!locked, |ui| self.drivers(ui, &mut action));
            ui.separator();
            monitor_buttons(ui, view, locked, monitor_fit, &mut action);
            ui.separator();
            ui.add_enabled_ui(!locked, |ui| {
                self.policy_controls(ui, view, fit, &mut action)
            });
        });
        if let Some(path) = super::show_file_dialog(&mut self.policy_dialog, ui.ctx()) {
            self.policy_text = path.display().to_string();
            if !locked {
                self.policy = PolicyChoice::File(path);
                action = ChooserAction::Configure;
            }
        }
        if let Some(path) = self.show_urdf_dialog(ui.ctx()) {
            if locked {
                // Picked while an episode is open: it waits in the field (Enter loads it).
                self.urdf_path = path.display().to_string();
            } else {
                action = self.choose_urdf(path);
            }
        }
        let editing = ui.ctx().egui_is_using_pointer() || ui.memory(|m| m.focused().is_some());
        if view.seed != self.seed && !editing {
            // Follow the session's seed (it advances with every recorded episode).
            self.seed = view.seed;
        }
        action
    }

    /// The task, robot and seed (locked while an episode is open).
    fn scene(&mut self, ui: &mut egui::Ui, action: &mut ChooserAction) {
        ui.label("Task");
        let before = self.task;
        egui::ComboBox::from_id_salt("task")
            .selected_text(self.task.name())
            .show_ui(ui, |ui| {
                for task in TaskKind::iter() {
                    ui.selectable_value(&mut self.task, task, task.name());
                }
            });
        if self.task != before {
            // A task switch starts from its built-in robot; a URDF is then opened in
            // the new scene (and refused there with the reason if it cannot do it).
            self.robot = RobotChoice::Builtin;
            *action = ChooserAction::Configure;
        }
        ui.label("Robot");
        let builtin = self.task.robot().name();
        let selected = match &self.robot {
            RobotChoice::Builtin => builtin.to_string(),
            RobotChoice::Urdf { path, .. } => file_name(path),
        };
        egui::ComboBox::from_id_salt("robot")
            .selected_text(selected)
            .show_ui(ui, |ui| {
                if ui
                    .selectable_label(self.robot == RobotChoice::Builtin, builtin)
                    .clicked()
                    && self.robot != RobotChoice::Builtin
                {
                    self.robot = RobotChoice::Builtin;
                    *action = ChooserAction::Configure;
                }
            });
        let field = ui
            .add(
                egui::TextEdit::singleline(&mut self.urdf_path)
                    .hint_text("path/to/robot.urdf")
                    .desired_width(180.0),
            )
            .on_hover_text("Enter drives this URDF in the current task (with NAME.tandem.toml beside it, or what is inferred)");
        if field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter)) {
            *action = self.choose_urdf(PathBuf::from(self.urdf_path.trim()));
        }
        if ui
            .button("Open URDF…")
            .on_hover_text("pick a URDF file to drive in the current task")
            .clicked()
        {
            self.open_urdf_dialog();
        }
        ui.separator();
        ui.label("Seed");
        ui.add(egui::DragValue::new(&mut self.seed).range(0..=u32::MAX as u64));
        if ui.button("Reset").on_hover_text("Backspace").clicked() {
            *action = ChooserAction::Request(SessionRequest::Reset(Some(self.seed)));
        }
    }

    /// The protocol and who drives (locked while an episode is open).
    fn drivers(&mut self, ui: &mut egui::Ui, action: &mut ChooserAction) {
        ui.label("Protocol");
        let before = self.protocol;
        egui::ComboBox::from_id_salt("protocol")
            .selected_text(self.protocol.label())
            .show_ui(ui, |ui| {
                for kind in ProtocolKind::iter() {
                    ui.selectable_value(&mut self.protocol, kind, kind.label());
                }
            });
        if self.protocol != before {
            *action = ChooserAction::Configure;
        }
        ui.label("Operator");
        let before = self.operator;
        egui::ComboBox::from_id_salt("operator")
            .selected_text(operator_name(self.operator, self.protocol))
            .show_ui(ui, |ui| {
                for choice in [OperatorChoice::Human, OperatorChoice::Expert] {
                    ui.selectable_value(
                        &mut self.operator,
                        choice,
                        operator_name(choice, self.protocol),
                    );
                }
            });
        if self.operator != before {
            *action = ChooserAction::Configure;
        }
    }

    /// How the next recordings store their camera images: H.264 (the default) or raw.
    fn video_choice(&mut self, ui: &mut egui::Ui, action: &mut ChooserAction) {
        let name = |v: VideoCodec| match v {
            VideoCodec::Raw => "raw",
            VideoCodec::H264 { .. } => "H.264",
        };
        let h264 = self.h264;
        let before = self.video;
        ui.label("Video");
        egui::ComboBox::from_id_salt("video")
            .selected_text(name(self.video))
            .show_ui(ui, |ui| {
                ui.selectable_value(&mut self.video, h264, "H.264")
                    .on_hover_text("camera images as H.264 video: about 0.1 GB per hour of two cameras, 39-41 dB PSNR");
                ui.selectable_value(&mut self.video, VideoCodec::Raw, "raw")
                    .on_hover_text("lossless raw images: 2.5 GB per hour of two rendered cameras, 95 GB with sensor noise");
            })
            .response
            .on_hover_text("how the next recordings store their camera images");
        if self.video != before {
            *action = ChooserAction::Configure;
        }
    }

    /// The policy of the protocols where a policy drives: a server's URL typed and Enter,
    /// a policy file picked, one fitted on the dataset (the DAgger loop's next round), or
    /// back to the scripted expert.
    fn policy_controls(
        &mut self,
        ui: &mut egui::Ui,
        view: &SessionView,
        fit: &PolicyFit,
        action: &mut ChooserAction,
    ) {
        ui.label("Policy");
        let field = ui
            .add(
                egui::TextEdit::singleline(&mut self.policy_text)
                    .hint_text("scripted expert · ws://host:port")
                    .desired_width(130.0),
            )
            .on_hover_text(
                "Enter runs this policy: a server (ws://HOST:PORT, openpi's protocol) or a policy file (NAME.policy.json)",
            );
        if field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter)) {
            let text = self.policy_text.trim();
            self.policy = if text.is_empty() {
                PolicyChoice::default()
            } else {
                PolicyChoice::named(text)
            };
            *action = ChooserAction::Configure;
        }
        if ui
            .button("Load policy…")
            .on_hover_text("pick a policy file (NAME.policy.json, or NAME.onnx with its manifest)")
            .clicked()
        {
            self.open_policy_dialog();
        }
        if fit.is_running() {
            fit.show_progress(ui);
        } else if ui
            .button("Fit policy")
            .on_hover_text(format!(
                "behaviour cloning on the dataset's episodes (demos, VBT's recoveries, the human's corrections and labels): the policy of round {} drives next",
                view.round + 1
            ))
            .clicked()
        {
            *action = ChooserAction::FitPolicy;
        }
        if self.policy.is_learned()
            && ui
                .button("Scripted policy")
                .on_hover_text("back to the task's scripted expert as the policy")
                .clicked()
        {
            self.policy = PolicyChoice::default();
            self.policy_text.clear();
            *action = ChooserAction::Configure;
        }
    }

    /// Opens the file dialog on policy files, in the typed path's folder or the working one.
    fn open_policy_dialog(&mut self) {
        let typed = PathBuf::from(self.policy_text.trim());
        let folder = typed
            .parent()
            .filter(|p| p.is_dir())
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        let folder = folder.canonicalize().unwrap_or(folder);
        let mut dialog = FileDialog::open_file()
            .title("Load policy")
            .initial_path(folder)
            .show_new_folder(false)
            .show_rename(false)
            .show_files_filter(Box::new(|path: &Path| {
                let name = path.to_string_lossy();
                name.ends_with(".policy.json") || name.ends_with(".onnx")
            }));
        dialog.open();
        self.policy_dialog = Some(dialog);
    }
}

/// Record / stop, the key map and the episode browser.
fn session_buttons(ui: &mut egui::Ui, view: &SessionView, action: &mut ChooserAction) {
    let recording = matches!(view.state, SessionState::Recording { .. });
    let (label, request) = if recording {
        ("Stop recording", SessionRequest::StopRecording)
    } else {
        ("Record", SessionRequest::StartRecording)
    };
    let enabled = !matches!(view.state, SessionState::Review { .. });
    // As wide as its longest label, so the buttons after it never move.
    let button =
        egui::Button::new(egui::RichText::new(label).strong()).min_size(egui::vec2(112.0, 0.0));
    if ui
        .add_enabled(enabled, button)
        .on_hover_text("Enter: start or stop recording an episode")
        .clicked()
    {
        *action = ChooserAction::Request(request);
    }
    if ui.button("Keys (H)").clicked() {
        *action = ChooserAction::ToggleHelp;
    }
    if ui
        .button("Episodes… (B)")
        .on_hover_text("browse the dataset: sort, filter, relabel, discard to the trash and undo")
        .clicked()
    {
        *action = ChooserAction::ToggleBrowser;
    }
}

/// Load, fit, unload and evaluate the runtime monitor (locked while an episode is open).
fn monitor_buttons(
    ui: &mut egui::Ui,
    view: &SessionView,
    locked: bool,
    fit: &MonitorFit,
    action: &mut ChooserAction,
) {
    // Buttons straight in the wrapping row (a group in a child Ui would not wrap to
    // the next row as a whole).
    if ui
        .add_enabled(!locked, egui::Button::new("Load monitor…"))
        .on_hover_text(
            "pick a runtime monitor (NAME.monitor.json) to preview live; \
             under robot-gated DAgger its alarms ask for help",
        )
        .clicked()
    {
        *action = ChooserAction::LoadMonitor;
    }
    if fit.is_running() {
        fit.show_progress(ui);
    } else {
        ui.add_enabled_ui(!locked, |ui| {
            ui.menu_button("Fit monitor", |ui| {
                for (kind, what) in monitor_fit::KINDS {
                    let name: &str = kind.into();
                    if ui.button(name).on_hover_text(what).clicked() {
                        *action = ChooserAction::FitMonitor(kind);
                        ui.close();
                    }
                }
            })
            .response
            .on_hover_text(format!(
                "fit a runtime monitor on the dataset's episodes, its rule calibrated for at \
                 most {:.0} % false alarms, and preview it",
                100.0 * DEFAULT_FALSE_ALARMS
            ));
        });
    }
    if let Some(name) = &view.monitor
        && ui
            .add_enabled(!locked, egui::Button::new(format!("Unload {name}")))
            .on_hover_text("stop running this monitor")
            .clicked()
    {
        *action = ChooserAction::UnloadMonitor;
    }
    if view.monitor.is_some()
        && ui
            .add_enabled(!locked, egui::Button::new("Evaluate…"))
            .on_hover_text(
                "evaluate this monitor over a dataset folder: the F1 heatmap, \
                 lead times, IOU / DCI / ROHE",
            )
            .clicked()
    {
        *action = ChooserAction::EvaluateMonitor;
    }
}

fn operator_name(choice: OperatorChoice, protocol: ProtocolKind) -> &'static str {
    match (choice, protocol) {
        (OperatorChoice::Human, _) => "human (devices)",
        (OperatorChoice::Expert, ProtocolKind::Demo) => "scripted expert",
        (OperatorChoice::Expert, ProtocolKind::Vbt) => "scripted VBT operator",
        (OperatorChoice::Expert, _) => "scripted corrector",
    }
}

fn file_name(path: &std::path::Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}
