//! The desktop window: a 3D viewport on the live session, the camera images, the HUD, the
//! device panel and the record / review flow. The session runs on its own thread
//! ([`tandem_session::runner`]); this module only draws it and forwards input.
//!
//! - [`app`]: the eframe app, wiring everything;
//! - [`viewport`]: the 3D view (orbit, pan, zoom) drawn by the scene renderer;
//! - [`chooser`]: task, robot, seed, operator and the record button;
//! - [`hud`]: session, task status and timing figures;
//! - [`devices_panel`]: every device's live axes and buttons;
//! - [`cameras_panel`]: the task cameras' latest images;
//! - [`monitor_panel`]: the runtime monitor's file dialog and live strip chart;
//! - [`evaluation_panel`]: the loaded monitor evaluated over a dataset folder;
//! - [`browser`]: the dataset's episodes listed, relabelled, discarded and restored;
//! - [`replay`]: an episode replayed from its file, with timeline and plots;
//! - [`review`]: the label confirmation of a recorded episode;
//! - [`close_prompt`]: the question when the window is closed with an episode open;
//! - [`help`]: the key map overlay;
//! - [`toasts`]: notices drawn over the viewport, fading out;
//! - [`frame_stats`]: frame-time figures, printed headless with `--stats`.

pub mod app;
mod browser;
mod cameras_panel;
mod chooser;
mod close_prompt;
mod devices_panel;
mod evaluation_panel;
mod fit_job;
mod frame_stats;
mod help;
mod hud;
mod keys;
mod label_editor;
mod monitor_fit;
mod monitor_panel;
mod policy_fit;
mod replay;
mod review;
mod robot_error;
mod toasts;
mod viewport;

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::SessionSpec;
use tandem_sim::env::RobotChoice;
use tandem_sim::task::TaskKind;

use crate::cli::args::{PolicyArgs, VideoArgs, parse_operator, parse_protocol, parse_task};

/// Options of the window (`tandem` with no subcommand).
#[derive(Args, Clone, Debug)]
pub struct GuiArgs {
    /// Task: lift or door.
    #[arg(long, default_value = "lift", value_parser = parse_task)]
    pub task: TaskKind,
    /// Seed of the first reset.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Who drives: `human` (the devices) or `expert` (the scripted operators: the expert in
    /// demos, a scripted VBT operator, a scripted corrector of the DAgger policy).
    #[arg(long, default_value = "human", value_parser = parse_operator)]
    pub operator: OperatorChoice,
    /// Collection protocol: demo, vbt, hg-dagger, dagger-label or robot-gated.
    #[arg(long, default_value = "demo", value_parser = parse_protocol)]
    pub protocol: ProtocolKind,
    /// An episode file to open for replay (as the browser's "Replay" does).
    #[arg(long, value_name = "FILE")]
    pub replay: Option<PathBuf>,
    /// The DAgger protocols' policy.
    #[command(flatten)]
    pub policy: PolicyArgs,
    /// A runtime monitor to preview live (`NAME.monitor.json`; also loaded from the bar's
    /// "Load monitor…"): its chart beside the cameras, its samples in `/monitor`, and under
    /// robot-gated DAgger its alarms ask for help.
    #[arg(long)]
    pub monitor: Option<PathBuf>,
    /// Dataset folder recordings go to (created if needed; interrupted recordings in it are
    /// recovered at start).
    #[arg(long, default_value = "datasets/demo")]
    pub out: PathBuf,
    /// Drive this URDF instead of the task's built-in robot (with `NAME.tandem.toml` beside
    /// it, or what is inferred; `tandem robot inspect` shows which).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// The URDF's profile, when it is not `NAME.tandem.toml` beside it.
    #[arg(long, requires = "urdf")]
    pub robot_profile: Option<PathBuf>,
    /// Keyboard only: do not look for gamepads and SpaceMice.
    #[arg(long)]
    pub no_devices: bool,
    /// Do not render the task cameras.
    #[arg(long)]
    pub no_cameras: bool,
    /// How the recorded camera images are stored.
    #[command(flatten)]
    pub video: VideoArgs,
    /// Start recording an episode at launch.
    #[arg(long)]
    pub record: bool,
    /// Unattended collection: keep every episode the task ends with its suggested label and
    /// start the next at once (for the scripted expert).
    #[arg(long)]
    pub keep_all: bool,
    /// Keep the takes that R closes while recording (the rewound take goes on as an episode
    /// of its own) in the dataset; by default they go to its trash, to restore from.
    #[arg(long)]
    pub keep_rewound: bool,
    /// Quit once this many episodes have been kept (unattended collection, scripted runs).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Quit after this many frames (for measurements and scripted runs).
    #[arg(long)]
    pub frames: Option<u64>,
    /// On exit, write frame-time and control-loop figures to this JSON file.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// On exit, save a PNG screenshot of the window here.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// Window size, e.g. 1280x720.
    #[arg(long, default_value = "1280x720", value_parser = parse_size)]
    pub size: (u32, u32),
}

impl Default for GuiArgs {
    fn default() -> Self {
        Self {
            task: TaskKind::Lift,
            seed: 0,
            operator: OperatorChoice::Human,
            protocol: ProtocolKind::Demo,
            replay: None,
            policy: PolicyArgs::default(),
            monitor: None,
            out: PathBuf::from("datasets/demo"),
            urdf: None,
            robot_profile: None,
            no_devices: false,
            no_cameras: false,
            video: VideoArgs::default(),
            record: false,
            keep_all: false,
            keep_rewound: false,
            episodes: None,
            frames: None,
            stats: None,
            screenshot: None,
            size: (1280, 720),
        }
    }
}

impl GuiArgs {
    /// The session the window starts with.
    pub fn spec(&self) -> SessionSpec {
        SessionSpec {
            task: self.task,
            robot: RobotChoice::from_options(self.urdf.as_deref(), self.robot_profile.as_deref()),
            seed: self.seed,
            protocol: self.protocol,
            operator: self.operator,
            policy: self.policy.choice(),
            monitor: self.monitor.clone(),
            dataset: self.out.clone(),
            write: tandem_episode::WriteConfig {
                video: self.video.codec(),
                ..tandem_episode::WriteConfig::default()
            },
            policy_pace: tandem_policy::PolicyPace::RealTime,
        }
    }
}

/// Window styling a software rasteriser can afford: no soft shadows under windows and
/// popups (the review dialog's blurred shadow cost llvmpipe about 9 ms a frame), and on a
/// software adapter (`software`) no anti-aliasing fringes around shapes either (about 1 ms a
/// frame; text is unaffected).
fn use_flat_style(ctx: &egui::Context, software: bool) {
    ctx.all_styles_mut(|style| {
        style.visuals.window_shadow = egui::Shadow::NONE;
        style.visuals.popup_shadow = egui::Shadow::NONE;
    });
    if software {
        ctx.tessellation_options_mut(|options| options.feathering = false);
    }
}

/// Shows a file dialog while it is open (and forgets it once closed); the path picked, once.
fn show_file_dialog(
    dialog: &mut Option<egui_file::FileDialog>,
    ctx: &egui::Context,
) -> Option<PathBuf> {
    let open = dialog.as_mut()?;
    open.show(ctx);
    let picked = open
        .selected()
        .then(|| open.path().map(std::path::Path::to_path_buf))
        .flatten();
    if !open.visible() {
        *dialog = None;
    }
    picked
}

/// A dialog that holds the rest of the window still without darkening it: blending a
/// backdrop over every pixel cost llvmpipe about 20 ms a frame.
fn modal(name: &str) -> egui::Modal {
    egui::Modal::new(egui::Id::unique(name)).backdrop_color(egui::Color32::TRANSPARENT)
}

fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once('x')
        .ok_or_else(|| format!("`{text}` is not WIDTHxHEIGHT"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<u32>()
            .ok()
            .filter(|&v| (64..=8192).contains(&v))
            .ok_or_else(|| format!("`{s}` is not a size between 64 and 8192"))
    };
    Ok((parse(w)?, parse(h)?))
}

/// Opens the window and runs until it is closed (or `--frames` are drawn).
pub fn run(args: GuiArgs) -> anyhow::Result<()> {
    crate::signals::install().context("installing the SIGTERM / SIGINT handlers")?;
    let (width, height) = args.size;
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("Tandem")
            .with_inner_size([width as f32, height as f32]),
        renderer: eframe::Renderer::Wgpu,
        // The viewport draws its 3D scene into egui's pass, with depth.
        depth_buffer: viewport::WINDOW_DEPTH_BITS,
        ..Default::default()
    };
    let mut failure: Option<anyhow::Error> = None;
    let result = eframe::run_native(
        "Tandem",
        options,
        Box::new(|cc| match app::TandemApp::new(cc, args) {
            Ok(app) => Ok(Box::new(app)),
            Err(e) => {
                let text = format!("{e:#}");
                failure = Some(e);
                Err(text.into())
            }
        }),
    );
    if let Some(e) = failure {
        return Err(e);
    }
    result
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("running the window (is there a display? try `xvfb-run` on a server)")
}
