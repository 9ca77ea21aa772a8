//! The runtime monitor in the window: the file dialog that loads one ("Load monitor…" in the
//! top bar), and its live strip chart — V(s) against ε, P(failure) against β, novelty
//! against α — with the rule's counter and the alarms marked, while anyone drives.

use std::path::{Path, PathBuf};

use egui_file::FileDialog;
use egui_plot::{HLine, Line, LineStyle, Plot, PlotPoints, VLine};
use tandem_monitor::file::MANIFEST_EXTENSION;
use tandem_session::runner::SessionView;

/// Colour of the alarm markers and of the help banner.
pub const ALARM: egui::Color32 = egui::Color32::from_rgb(225, 45, 45);

/// Colour of V(s) on the charts (none of the outputs' colours is the alarm's red).
const VALUE: egui::Color32 = egui::Color32::from_rgb(60, 130, 230);
/// Colour of P(failure) on the charts.
const FAILURE: egui::Color32 = egui::Color32::from_rgb(235, 140, 30);
/// Colour of novelty on the charts.
const NOVELTY: egui::Color32 = egui::Color32::from_rgb(170, 90, 220);

/// The monitor panel's state: the file dialog while it is open (what runs is the session's).
#[derive(Default)]
pub struct MonitorPanel {
    dialog: Option<FileDialog>,
}

impl MonitorPanel {
    /// Opens the file dialog on monitor manifests, starting in `folder`.
    pub fn open_dialog(&mut self, folder: &Path) {
        let mut dialog = FileDialog::open_file()
            .title("Load monitor")
            .initial_path(folder.to_path_buf())
            .show_new_folder(false)
            .show_rename(false)
            .show_files_filter(Box::new(|path: &Path| {
                path.to_string_lossy()
                    .ends_with(&format!(".{MANIFEST_EXTENSION}"))
            }));
        dialog.open();
        self.dialog = Some(dialog);
    }

    /// Shows the dialog while it is open; the manifest picked, once.
    pub fn show_dialog(&mut self, ctx: &egui::Context) -> Option<PathBuf> {
        super::show_file_dialog(&mut self.dialog, ctx)
    }

    /// Draws the panel: nothing until a monitor runs.
    pub fn show(&self, ui: &mut egui::Ui, view: &SessionView) {
        let Some(name) = &view.monitor else {
            return;
        };
        ui.separator();
        ui.strong(format!("Monitor: {name}"));
        let samples = &view.monitor_samples;
        let Some(last) = samples.last() else {
            ui.weak("no sample yet");
            return;
        };
        // The outputs in their lines' colours (the chart has no legend to cover it).
        ui.horizontal_wrapped(|ui| {
            for (output, colour) in [
                (last.value.map(|v| format!("V(s) {v:+.2}")), VALUE),
                (
                    last.failure_probability
                        .map(|p| format!("P(failure) {p:.2}")),
                    FAILURE,
                ),
                (last.novelty.map(|n| format!("novelty {n:.2}")), NOVELTY),
            ] {
                if let Some(text) = output {
                    ui.colored_label(colour, text);
                }
            }
            if let (Some(count), Some(needed)) = (last.count, last.needed) {
                ui.label(match &view.monitor_file {
                    Some(file) => file.rule.describe_count(count, needed),
                    None => format!("{count}/{needed}"),
                });
            }
        });
        if last.alarm {
            ui.colored_label(ALARM, "ALARM: the rule fires (red lines: its alarms)");
        }
        let threshold = view
            .monitor_file
            .as_ref()
            .map(|file| file.rule.chart_threshold(file.kind));
        if let (Some(file), Some((name, at))) = (&view.monitor_file, threshold) {
            // Where the dashed line is and how it was chosen: calibrated for a false-alarm
            // budget, or the seed's defaults (then with the reason).
            let how = file
                .calibration
                .as_ref()
                .map_or("the rule was given, not calibrated".into(), |c| c.summary());
            ui.weak(format!("dashed: {name} = {at:.2} · {how}"));
        }
        let outputs = output_series(samples);
        let alarms: Vec<f64> = samples
            .iter()
            .enumerate()
            .filter(|(i, s)| s.alarm && (*i == 0 || !samples[i - 1].alarm))
            .map(|(_, s)| s.t)
            .collect();
        let weak = ui.visuals().weak_text_color();
        Plot::new("monitor")
            .height(120.0)
            .show_grid(false)
            .show_background(false)
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .show(ui, |plot| {
                if let Some((name, at)) = threshold {
                    plot.hline(
                        HLine::new(name, at)
                            .color(weak)
                            .style(LineStyle::dashed_loose()),
                    );
                }
                for (name, points, colour) in outputs {
                    plot.line(Line::new(name, PlotPoints::from(points)).color(colour));
                }
                for t in alarms {
                    plot.vline(VLine::new("alarm", t).color(ALARM));
                }
            });
    }
}

/// The monitor's outputs over `samples` as chart lines (time, value), each with its name and
/// colour; outputs the monitor does not give are left out. The live chart and the replay's
/// plot draw the same lines.
pub fn output_series(
    samples: &[tandem_episode::MonitorSample],
) -> Vec<(&'static str, Vec<[f64; 2]>, egui::Color32)> {
    type Output = fn(&tandem_episode::MonitorSample) -> Option<f64>;
    let outputs: [(&str, Output, egui::Color32); 3] = [
        ("V(s)", |s| s.value, VALUE),
        ("P(failure)", |s| s.failure_probability, FAILURE),
        ("novelty", |s| s.novelty, NOVELTY),
    ];
    outputs
        .into_iter()
        .map(|(name, get, colour)| {
            let points: Vec<[f64; 2]> = samples
                .iter()
                .filter_map(|s| Some([s.t, get(s)?]))
                .collect();
            (name, points, colour)
        })
        .filter(|(_, points, _)| !points.is_empty())
        .collect()
}
