//! An episode replayed in the window (the browser's "Replay", or a double click on its id):
//! the viewport shows the scene as the file's `/tf` has it, the cameras panel the recorded
//! images at the playhead, the left panel the step's record, and the bottom panel the
//! transport, a timeline of phases, interventions and events, and plots of the episode that
//! share the playhead. Keys: Space plays / pauses, ← / → step a frame (with Shift a second),
//! ↑ / ↓ change the speed, N / P jump to the next / previous event, Home / End, Esc closes.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;

use egui_plot::{Legend, Line, LineStyle, Plot, PlotPoints, VLine};
use tandem_command::Action;
use tandem_episode::{CameraFrame, EventKind, ImageKind};
use tandem_session::playback::{ImageReader, Playback, Playhead};
use tandem_session::verify::ReplayError;
use tandem_sim::scene::Visual;

use super::monitor_panel::{ALARM, output_series};

/// Height of the timeline strip (points).
const TIMELINE_HEIGHT: f32 = 40.0;
/// Height of each plot (points).
const PLOT_HEIGHT: f32 = 92.0;
/// Plots with more series than this name them in a caption, not a legend over the data.
const LEGEND_SERIES: usize = 4;

/// The plots a replay can show under its timeline.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, strum::EnumIter, strum::IntoStaticStr,
)]
pub enum PlotKind {
    /// The tool's linear command: executed, and the policy's and the human's when recorded.
    Actions,
    /// Reward per step and the return so far.
    Reward,
    /// Gripper opening and its command.
    Gripper,
    /// Joint positions.
    Joints,
    /// The monitor's value, failure probability and novelty.
    Monitor,
}

/// One plotted series: name, points (t, y), colour, dashed or not.
struct Series {
    name: String,
    points: Vec<[f64; 2]>,
    colour: egui::Color32,
    style: LineStyle,
}

/// What the operator asked of the replay this frame.
#[derive(Debug, PartialEq, Eq)]
pub enum ReplayAction {
    /// Nothing.
    None,
    /// Close the replay and go back to the live session.
    Close,
}

/// An open replay: the file, the playhead, the images at the playhead, the plots' data.
pub struct ReplayPanel {
    playback: Playback,
    head: Playhead,
    /// The scene at `visuals.0` (built once per step shown).
    visuals: (usize, Arc<Vec<Visual>>),
    /// The step index whose images were last asked for, and the images shown.
    images: (Option<usize>, BTreeMap<String, CameraFrame>),
    reader: ImageReader,
    image_error: Option<String>,
    plots: BTreeMap<PlotKind, Vec<Series>>,
    shown_plots: BTreeSet<PlotKind>,
}

impl ReplayPanel {
    /// Opens the episode at `path` for replay, at its first step, paused.
    pub fn open(path: &Path) -> Result<Self, ReplayError> {
        let playback = Playback::open(path)?;
        let plots = plot_data(&playback);
        let mut shown_plots: BTreeSet<PlotKind> = [PlotKind::Actions, PlotKind::Gripper].into();
        if plots.contains_key(&PlotKind::Monitor) {
            shown_plots.insert(PlotKind::Monitor);
        }
        let visuals = (0, Arc::new(playback.visuals(0)));
        let reader = playback
            .image_reader()
            .map_err(|e| ReplayError::NotReplayable {
                path: playback.path().to_path_buf(),
                why: format!("cannot start the thread that reads its images: {e}"),
            })?;
        Ok(Self {
            reader,
            playback,
            head: Playhead::default(),
            visuals,
            images: (None, BTreeMap::new()),
            image_error: None,
            plots,
            shown_plots,
        })
    }

    /// The episode being replayed.
    pub fn playback(&self) -> &Playback {
        &self.playback
    }

    /// The step index at the playhead.
    pub fn index(&self) -> usize {
        self.head.index
    }

    /// Moves the playhead to step index `index` (as a click on the timeline does).
    pub fn seek(&mut self, index: usize) {
        self.head.seek(index, self.playback.len());
    }

    /// The replay's keys; Esc asks to close.
    pub fn keys(&mut self, ctx: &egui::Context) -> ReplayAction {
        let len = self.playback.len();
        let hz = self.playback.info().control_hz.max(1) as i64;
        let (shift, keys) = ctx.input(|i| {
            use egui::Key;
            let pressed = [
                Key::Space,
                Key::ArrowLeft,
                Key::ArrowRight,
                Key::ArrowUp,
                Key::ArrowDown,
                Key::N,
                Key::P,
                Key::Home,
                Key::End,
                Key::Escape,
            ]
            .map(|k| i.key_pressed(k));
            (i.modifiers.shift, pressed)
        });
        let [
            space,
            left,
            right,
            up,
            down,
            next,
            previous,
            home,
            end,
            escape,
        ] = keys;
        let stride = if shift { hz } else { 1 };
        if space {
            self.head.toggle(len);
        }
        if left {
            self.head.step_by(-stride, len);
        }
        if right {
            self.head.step_by(stride, len);
        }
        if up {
            self.head.faster();
        }
        if down {
            self.head.slower();
        }
        if next {
            self.jump(true);
        }
        if previous {
            self.jump(false);
        }
        if home {
            self.head.seek(0, len);
        }
        if end {
            self.head.seek(len, len);
        }
        if escape {
            ReplayAction::Close
        } else {
            ReplayAction::None
        }
    }

    /// To the next (or previous) marker on the timeline.
    fn jump(&mut self, forward: bool) {
        let index = self.head.index;
        let marker = if forward {
            self.playback.next_marker(index)
        } else {
            self.playback.previous_marker(index)
        };
        if let Some(at) = marker.map(|m| m.index) {
            self.head.seek(at, self.playback.len());
        }
    }

    /// Advances a playing replay by the frame's time, and brings the scene and the images
    /// to the playhead.
    pub fn update(&mut self, ctx: &egui::Context) {
        let dt = ctx.input(|i| f64::from(i.stable_dt).min(0.1));
        let hz = self.playback.info().control_hz;
        self.head.advance(dt, hz, self.playback.len());
        let index = self.head.index;
        if self.visuals.0 != index {
            self.visuals = (index, Arc::new(self.playback.visuals(index)));
        }
        if self.images.0 != Some(index) {
            self.images.0 = Some(index);
            self.reader.request(index);
        }
        if let Some(read) = self.reader.take() {
            self.image_error = None;
            for (camera, image) in read.images {
                match image {
                    Ok(Some(stored)) => {
                        let frame = CameraFrame {
                            camera: camera.clone(),
                            kind: ImageKind::Color,
                            step: stored.step,
                            t: stored.t,
                            image: stored.image,
                        };
                        self.images.1.insert(camera, frame);
                    }
                    Ok(None) => {
                        self.images.1.remove(&camera);
                    }
                    Err(e) => {
                        // Not the last image shown as if it were this step's.
                        self.images.1.remove(&camera);
                        self.image_error = Some(e);
                    }
                }
            }
        }
    }

    /// The scene at the playhead.
    pub fn visuals(&self) -> Arc<Vec<Visual>> {
        self.visuals.1.clone()
    }

    /// The recorded camera images at the playhead.
    pub fn images(&self) -> &BTreeMap<String, CameraFrame> {
        &self.images.1
    }

    /// The left panel: the episode and the step record at the playhead.
    pub fn details(&self, ui: &mut egui::Ui) {
        let info = self.playback.info();
        ui.heading("Replay");
        ui.label(
            self.playback
                .path()
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        );
        ui.weak(format!(
            "{} · {} · {} · {} · seed {}",
            info.task, info.robot, info.protocol, info.operator, info.seed
        ));
        if let Some(e) = &self.image_error {
            ui.colored_label(ui.visuals().error_fg_color, e);
        }
        ui.separator();
        let Some(step) = self.playback.steps.get(self.head.index) else {
            ui.weak("no steps");
            return;
        };
        egui::Grid::new("replay step")
            .num_columns(2)
            .show(ui, |ui| {
                let mut row = |name: &str, value: String| {
                    ui.label(name);
                    ui.monospace(value);
                    ui.end_row();
                };
                row("step", format!("{}", step.step));
                row("time", format!("{:.2} s", step.t));
                row("phase", step.phase.clone());
                row("driver", format!("{:?}", step.action_source).to_lowercase());
                row(
                    "intervention",
                    if step.intervention { "yes" } else { "no" }.into(),
                );
                row("reward", format!("{:+.3}", step.reward));
                if let Some(a) = Action::from_slice(&step.action) {
                    let [vx, vy, vz] = a.linear;
                    let [wx, wy, wz] = a.angular;
                    row(
                        "action",
                        format!(
                            "v {vx:+.2} {vy:+.2} {vz:+.2}\nω {wx:+.2} {wy:+.2} {wz:+.2}\ngrip {:.3}",
                            a.gripper
                        ),
                    );
                }
                if let Some(label) = self.playback.labels.iter().find(|l| l.step == step.step) {
                    row("label", format!("{:?}", label.class).to_lowercase());
                }
                if let Some(sample) = self.playback.monitor.iter().find(|s| s.step == step.step) {
                    let value = [
                        sample.value.map(|v| format!("V {v:.2}")),
                        sample
                            .failure_probability
                            .map(|p| format!("P(fail) {p:.2}")),
                        sample.novelty.map(|n| format!("novelty {n:.2}")),
                    ]
                    .into_iter()
                    .flatten()
                    .collect::<Vec<_>>()
                    .join("\n");
                    row(
                        "monitor",
                        format!("{value}{}", if sample.alarm { "\nALARM" } else { "" }),
                    );
                }
            });
        ui.separator();
        ui.weak(
            "Space play / pause · Left / Right a frame (with Shift a second) · Up / Down \
             speed · N / P next / previous event · Home / End · Esc closes",
        );
    }

    /// The bottom panel: transport, timeline and plots.
    pub fn controls(&mut self, ui: &mut egui::Ui) -> ReplayAction {
        let len = self.playback.len();
        let mut action = ReplayAction::None;
        ui.horizontal(|ui| {
            if ui.button("⏮").on_hover_text("previous event (P)").clicked() {
                self.jump(false);
            }
            if ui
                .button("◀")
                .on_hover_text("one frame back (Left)")
                .clicked()
            {
                self.head.step_by(-1, len);
            }
            let play = if self.head.playing {
                "⏸ Pause"
            } else {
                "▶ Play"
            };
            if ui.button(play).on_hover_text("Space").clicked() {
                self.head.toggle(len);
            }
            if ui
                .button("▶")
                .on_hover_text("one frame on (Right)")
                .clicked()
            {
                self.head.step_by(1, len);
            }
            if ui.button("⏭").on_hover_text("next event (N)").clicked() {
                self.jump(true);
            }
            if ui.button("−").on_hover_text("slower (Down)").clicked() {
                self.head.slower();
            }
            ui.monospace(format!("{}×", self.head.speed()));
            if ui.button("+").on_hover_text("faster (Up)").clicked() {
                self.head.faster();
            }
            // The recorded step numbers, as the details panel and the file show them.
            let steps = &self.playback.steps;
            match (steps.get(self.head.index), steps.last()) {
                (Some(now), Some(last)) => {
                    ui.monospace(format!(
                        "step {} / {} · {:.2} s of {:.2} s",
                        now.step, last.step, now.t, last.t
                    ));
                }
                _ => {
                    ui.monospace("no steps");
                }
            }
            ui.separator();
            for kind in <PlotKind as strum::IntoEnumIterator>::iter() {
                if !self.plots.contains_key(&kind) {
                    continue;
                }
                let mut on = self.shown_plots.contains(&kind);
                if ui.toggle_value(&mut on, <&str>::from(kind)).changed() {
                    if on {
                        self.shown_plots.insert(kind);
                    } else {
                        self.shown_plots.remove(&kind);
                    }
                }
            }
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                if ui.button("Close replay").on_hover_text("Esc").clicked() {
                    action = ReplayAction::Close;
                }
            });
        });
        self.timeline(ui);
        egui::ScrollArea::vertical().show(ui, |ui| {
            let shown: Vec<PlotKind> = self.shown_plots.iter().copied().collect();
            for kind in shown {
                self.plot(ui, kind);
            }
        });
        action
    }

    /// Phases (top row, one colour each), interventions (orange, below), markers (ticks
    /// coloured by kind) and the playhead; a click or a drag seeks.
    fn timeline(&mut self, ui: &mut egui::Ui) {
        let len = self.playback.len().max(1);
        let width = ui.available_width();
        let (rect, response) = ui.allocate_exact_size(
            egui::vec2(width, TIMELINE_HEIGHT),
            egui::Sense::click_and_drag(),
        );
        let x_of = |index: usize| rect.left() + rect.width() * index as f32 / len as f32;
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 2.0, ui.visuals().extreme_bg_color);
        let phase_row =
            egui::Rect::from_min_max(rect.left_top(), egui::pos2(rect.right(), rect.top() + 18.0));
        let mut names: Vec<&str> = Vec::new();
        for span in &self.playback.phases {
            if !names.contains(&span.label.as_str()) {
                names.push(&span.label);
            }
            let colour = phase_colour(names.iter().position(|n| *n == span.label).unwrap_or(0));
            let r = egui::Rect::from_min_max(
                egui::pos2(x_of(span.start as usize), phase_row.top()),
                egui::pos2(x_of(span.end as usize + 1), phase_row.bottom()),
            );
            painter.rect_filled(r, 0.0, colour);
            if r.width() > 60.0 {
                painter.text(
                    r.left_center() + egui::vec2(4.0, 0.0),
                    egui::Align2::LEFT_CENTER,
                    &span.label,
                    egui::FontId::proportional(11.0),
                    egui::Color32::BLACK,
                );
            }
        }
        let intervention_row = egui::Rect::from_min_max(
            egui::pos2(rect.left(), rect.top() + 20.0),
            egui::pos2(rect.right(), rect.top() + 28.0),
        );
        for span in &self.playback.interventions {
            painter.rect_filled(
                egui::Rect::from_min_max(
                    egui::pos2(x_of(span.start as usize), intervention_row.top()),
                    egui::pos2(x_of(span.end as usize + 1), intervention_row.bottom()),
                ),
                0.0,
                INTERVENTION,
            );
        }
        let mut hovered_marker = None;
        let pointer = response.hover_pos();
        for marker in &self.playback.markers {
            let x = x_of(marker.index);
            let colour = marker_colour(marker.kind);
            painter.line_segment(
                [egui::pos2(x, rect.top()), egui::pos2(x, rect.bottom())],
                egui::Stroke::new(2.0, colour),
            );
            painter.add(egui::Shape::convex_polygon(
                vec![
                    egui::pos2(x - 5.0, rect.bottom()),
                    egui::pos2(x + 5.0, rect.bottom()),
                    egui::pos2(x, rect.bottom() - 8.0),
                ],
                colour,
                egui::Stroke::NONE,
            ));
            if pointer.is_some_and(|p| (p.x - x).abs() <= 5.0) {
                hovered_marker = Some(marker);
            }
        }
        let x = x_of(self.head.index);
        painter.line_segment(
            [egui::pos2(x, rect.top()), egui::pos2(x, rect.bottom())],
            egui::Stroke::new(2.0, ui.visuals().strong_text_color()),
        );
        if let Some(marker) = hovered_marker {
            let text = format!(
                "{}{}",
                EventKind::describe(marker.kind),
                if marker.message.is_empty() {
                    String::new()
                } else {
                    format!(": {}", marker.message)
                }
            );
            response.clone().on_hover_text_at_pointer(text);
        }
        if (response.clicked() || response.dragged())
            && let Some(p) = response.interact_pointer_pos()
        {
            let fraction = ((p.x - rect.left()) / rect.width()).clamp(0.0, 1.0);
            self.head
                .seek((fraction * len as f32) as usize, self.playback.len());
        }
    }

    /// One plot, its cursor at the playhead; a click seeks to the time clicked.
    fn plot(&mut self, ui: &mut egui::Ui, kind: PlotKind) {
        let Some(series) = self.plots.get(&kind) else {
            return;
        };
        let cursor = self
            .playback
            .steps
            .get(self.head.index)
            .map_or(0.0, |s| s.t);
        let alarms: Vec<f64> = self
            .playback
            .markers
            .iter()
            .filter(|m| m.kind == EventKind::Alarm)
            .filter_map(|m| self.playback.steps.get(m.index).map(|s| s.t))
            .collect();
        let cursor_colour = ui.visuals().strong_text_color();
        let mut plot = Plot::new(("replay plot", kind as u8)).height(PLOT_HEIGHT);
        if series.len() <= LEGEND_SERIES {
            plot = plot.legend(
                Legend::default()
                    .position(egui_plot::Corner::LeftTop)
                    .background_alpha(0.6),
            );
        } else {
            ui.weak(caption(kind));
        }
        let response = plot
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .show(ui, |plot| {
                for s in series {
                    plot.line(
                        Line::new(s.name.clone(), PlotPoints::from(s.points.clone()))
                            .color(s.colour)
                            .style(s.style),
                    );
                }
                if kind == PlotKind::Monitor {
                    for &t in &alarms {
                        plot.vline(VLine::new("alarm", t).color(ALARM));
                    }
                }
                // Unnamed, so the legend leaves it out.
                plot.vline(VLine::new("", cursor).color(cursor_colour));
                if plot.response().clicked() {
                    plot.pointer_coordinate()
                } else {
                    None
                }
            });
        if let Some(clicked) = response.inner {
            let index = self.playback.steps.partition_point(|s| s.t < clicked.x);
            self.seek(index);
        }
    }
}

/// What a plot's lines are, when there are too many for a legend.
fn caption(kind: PlotKind) -> &'static str {
    match kind {
        PlotKind::Actions => {
            "tool velocity command (m/s): x red, y green, z blue; solid executed, dashed the \
             policy's, dotted the human's"
        }
        PlotKind::Joints => "joint positions (rad or m), one colour per joint in URDF order",
        _ => "",
    }
}

/// Colour of an intervention span.
const INTERVENTION: egui::Color32 = egui::Color32::from_rgb(240, 140, 40);

/// A phase's colour, by its order of first appearance.
fn phase_colour(n: usize) -> egui::Color32 {
    const PALETTE: [egui::Color32; 6] = [
        egui::Color32::from_rgb(120, 170, 230),
        egui::Color32::from_rgb(230, 150, 150),
        egui::Color32::from_rgb(150, 210, 150),
        egui::Color32::from_rgb(220, 200, 120),
        egui::Color32::from_rgb(190, 160, 220),
        egui::Color32::from_rgb(150, 200, 200),
    ];
    PALETTE[n % PALETTE.len()]
}

/// A marker's colour, by what it marks.
fn marker_colour(kind: EventKind) -> egui::Color32 {
    match kind {
        EventKind::Failure => egui::Color32::from_rgb(200, 40, 40),
        EventKind::Alarm => ALARM,
        EventKind::Takeover => INTERVENTION,
        EventKind::HandBack => egui::Color32::from_rgb(90, 190, 90),
        EventKind::HelpRequest => egui::Color32::from_rgb(255, 210, 40),
        EventKind::Rewind => egui::Color32::from_rgb(90, 200, 230),
        EventKind::PolicyLost | EventKind::PolicyError | EventKind::MonitorStopped => {
            egui::Color32::from_rgb(200, 80, 160)
        }
        EventKind::PolicyBack => egui::Color32::from_rgb(160, 120, 220),
        _ => egui::Color32::GRAY,
    }
}

/// The series of every plot the episode has data for.
fn plot_data(playback: &Playback) -> BTreeMap<PlotKind, Vec<Series>> {
    let steps = &playback.steps;
    let mut plots = BTreeMap::new();
    let axes = [
        ("x", egui::Color32::from_rgb(230, 80, 80)),
        ("y", egui::Color32::from_rgb(80, 190, 80)),
        ("z", egui::Color32::from_rgb(90, 130, 240)),
    ];
    let mut actions = Vec::new();
    for (axis, (name, colour)) in axes.iter().enumerate() {
        type Recorded = fn(&tandem_episode::Step) -> Option<&Vec<f32>>;
        let sources: [(&str, LineStyle, Recorded); 3] = [
            ("", LineStyle::Solid, |s| Some(&s.action)),
            (" policy", LineStyle::dashed_loose(), |s| {
                s.policy_action.as_ref()
            }),
            (" human", LineStyle::dotted_dense(), |s| {
                s.human_action.as_ref()
            }),
        ];
        for (source, style, get) in sources {
            let points: Vec<[f64; 2]> = steps
                .iter()
                .filter_map(|s| Some([s.t, f64::from(*get(s)?.get(axis)?)]))
                .collect();
            if !points.is_empty() {
                actions.push(Series {
                    name: format!("v{name}{source}"),
                    points,
                    colour: *colour,
                    style,
                });
            }
        }
    }
    plots.insert(PlotKind::Actions, actions);
    let mut total = 0.0;
    let returns: Vec<[f64; 2]> = steps
        .iter()
        .map(|s| {
            total += f64::from(s.reward);
            [s.t, total]
        })
        .collect();
    plots.insert(
        PlotKind::Reward,
        vec![
            Series {
                name: "reward".into(),
                points: steps.iter().map(|s| [s.t, f64::from(s.reward)]).collect(),
                colour: egui::Color32::from_rgb(220, 180, 60),
                style: LineStyle::Solid,
            },
            Series {
                name: "return so far".into(),
                points: returns,
                colour: egui::Color32::from_rgb(120, 170, 230),
                style: LineStyle::Solid,
            },
        ],
    );
    let t = |i: usize| steps.get(i).map_or(0.0, |s| s.t);
    plots.insert(
        PlotKind::Gripper,
        vec![
            Series {
                name: "opening (m)".into(),
                points: playback
                    .gripper_widths()
                    .into_iter()
                    .map(|(i, w)| [t(i), f64::from(w)])
                    .collect(),
                colour: egui::Color32::from_rgb(120, 200, 120),
                style: LineStyle::Solid,
            },
            Series {
                name: "command (m)".into(),
                points: steps
                    .iter()
                    .filter_map(|s| Some([s.t, f64::from(*s.action.get(Action::GRIPPER)?)]))
                    .collect(),
                colour: egui::Color32::GRAY,
                style: LineStyle::dashed_loose(),
            },
        ],
    );
    let joints = playback
        .joint_names
        .iter()
        .enumerate()
        .map(|(j, name)| Series {
            name: name.clone(),
            points: steps
                .iter()
                .filter_map(|s| Some([s.t, f64::from(*s.obs_state.get(j)?)]))
                .collect(),
            colour: phase_colour(j),
            style: LineStyle::Solid,
        })
        .collect();
    plots.insert(PlotKind::Joints, joints);
    if !playback.monitor.is_empty() {
        let monitor = output_series(&playback.monitor)
            .into_iter()
            .map(|(name, points, colour)| Series {
                name: name.into(),
                points,
                colour,
                style: LineStyle::Solid,
            })
            .collect();
        plots.insert(PlotKind::Monitor, monitor);
    }
    plots
}
