//! The loaded monitor evaluated over a dataset folder ("Evaluate…" in the top bar): the
//! folder picked in a dialog, the evaluation run off the UI thread, and a window with the
//! threshold grid's F1 as a heatmap (BCVA Fig. 3; a cell clicked shows its figures), the
//! figures at the monitor's own rule, the lead times and Sirius's IOU / DCI / ROHE.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use egui_file::FileDialog;
use egui_plot::{Bar, BarChart, Plot};
use tandem_job::Job;
use tandem_monitor::eval::{Evaluation, RuleFigures, evaluate_folder};

/// Width of a lead-time histogram bin (s).
const LEAD_BIN_S: f64 = 0.5;

/// An evaluation running on its own thread.
struct Running {
    dataset: PathBuf,
    started: Instant,
    job: Job<Result<Evaluation, String>>,
}

/// A finished evaluation, as shown.
struct Finished {
    dataset: PathBuf,
    result: Result<Evaluation, String>,
    /// The grid cell clicked (row, column).
    chosen: Option<(usize, usize)>,
}

/// The evaluation window's state.
#[derive(Default)]
pub struct EvaluationPanel {
    dialog: Option<FileDialog>,
    /// What is typed in the dialog's name field (egui_file's folder dialog picks the folder
    /// it shows and ignores a typed path; its name filter sees the text, so it keeps it here).
    typed: Arc<Mutex<String>>,
    /// The monitor the dialog was opened for.
    monitor: Option<PathBuf>,
    running: Option<Running>,
    finished: Option<Finished>,
}

impl EvaluationPanel {
    /// Opens the folder dialog to evaluate `monitor` over a dataset, starting in `folder`.
    pub fn open_dialog(&mut self, monitor: &Path, folder: &Path) {
        self.typed = Arc::new(Mutex::new(String::new()));
        let typed = Arc::clone(&self.typed);
        let mut dialog = FileDialog::select_folder()
            .title("Evaluate the monitor over a dataset folder")
            .initial_path(folder.to_path_buf())
            .show_new_folder(false)
            .show_rename(false)
            .filename_filter(Box::new(move |name: &str| {
                name.clone_into(&mut typed.lock().unwrap_or_else(PoisonError::into_inner));
                true
            }));
        dialog.open();
        self.dialog = Some(dialog);
        self.monitor = Some(monitor.to_path_buf());
    }

    /// Shows the dialog, starts the evaluation of the folder picked, collects a finished
    /// one, and draws the result's window within `area`.
    pub fn show(&mut self, ctx: &egui::Context, area: egui::Rect) {
        if let (Some(shown), Some(monitor)) = (
            super::show_file_dialog(&mut self.dialog, ctx),
            self.monitor.clone(),
        ) {
            let typed = self
                .typed
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .clone();
            match typed_folder(shown, &typed) {
                Ok(dataset) => self.start(monitor, dataset),
                Err(problem) => {
                    self.finished = Some(Finished {
                        dataset: PathBuf::from(typed.trim()),
                        result: Err(problem),
                        chosen: None,
                    });
                }
            }
        }
        if let Some(outcome) = self.running.as_mut().and_then(|r| r.job.poll())
            && let Some(running) = self.running.take()
        {
            let result = outcome.unwrap_or_else(|lost| Err(lost.to_string()));
            self.finished = Some(Finished {
                dataset: running.dataset,
                result,
                chosen: None,
            });
        }
        self.window(ctx, area);
    }

    fn start(&mut self, monitor: PathBuf, dataset: PathBuf) {
        let folder = dataset.clone();
        let job = Job::spawn("evaluating the monitor", move || {
            evaluate_folder(&monitor, &folder, |_, _| {}).map_err(|e| e.to_string())
        });
        self.finished = None;
        self.running = Some(Running {
            dataset,
            started: Instant::now(),
            job,
        });
    }

    fn window(&mut self, ctx: &egui::Context, area: egui::Rect) {
        if self.running.is_none() && self.finished.is_none() {
            return;
        }
        let mut open = true;
        egui::Window::new("Monitor evaluation")
            .open(&mut open)
            .constrain_to(area)
            .default_width(520.0)
            .show(ctx, |ui| {
                if let Some(running) = &self.running {
                    ui.horizontal(|ui| {
                        ui.spinner();
                        ui.label(format!(
                            "evaluating over {} ({:.0} s)",
                            running.dataset.display(),
                            running.started.elapsed().as_secs_f64()
                        ));
                    });
                    return;
                }
                let Some(finished) = self.finished.as_mut() else {
                    return;
                };
                ui.label(format!("dataset {}", finished.dataset.display()));
                match &finished.result {
                    Err(e) => {
                        ui.colored_label(ui.visuals().error_fg_color, e);
                    }
                    Ok(evaluation) => show_evaluation(ui, evaluation, &mut finished.chosen),
                }
            });
        if !open {
            self.finished = None;
        }
    }
}

/// The figures, the heatmap and the lead times of one evaluation.
fn show_evaluation(ui: &mut egui::Ui, e: &Evaluation, chosen: &mut Option<(usize, usize)>) {
    ui.label(format!(
        "{} over {} episodes ({} failures)",
        e.monitor, e.episodes, e.failures
    ));
    let at_chosen = chosen.and_then(|(r, c)| e.grid.cells.get(r).and_then(|row| row.get(c)));
    egui::Grid::new("evaluation figures")
        .num_columns(2)
        .show(ui, |ui| {
            figures_row(ui, "at its rule", &e.at_rule);
            // The row is always there, so the window keeps its size when a cell is picked.
            match at_chosen {
                Some(cell) => figures_row(ui, "at the chosen cell", cell),
                None => {
                    ui.label("chosen cell");
                    ui.weak("click a cell of the grid below for its figures and lead times");
                    ui.end_row();
                }
            }
            ui.label("Sirius");
            ui.label(format!(
                "IOU {} · DCI {} · normalised ROHE {:.3}",
                e.iou.map_or("-".into(), |v| format!("{v:.3}")),
                e.dci.map_or("-".into(), |v| format!("{v:.1} steps")),
                e.rohe
            ));
            ui.end_row();
        });
    ui.separator();
    ui.strong(format!(
        "F1 over {} (rows) × {} (columns): click a cell for its figures",
        e.grid.row_name, e.grid.column_name
    ));
    egui::Grid::new("f1 heatmap")
        .spacing([2.0, 2.0])
        .show(ui, |ui| {
            ui.label("");
            for c in &e.grid.columns {
                ui.label(format!("{c:.2}"));
            }
            ui.end_row();
            for (r, row) in e.grid.cells.iter().enumerate() {
                ui.label(format!("{:.2}", e.grid.rows.get(r).copied().unwrap_or(0.0)));
                for (c, cell) in row.iter().enumerate() {
                    let picked = *chosen == Some((r, c));
                    let button = egui::Button::new(
                        egui::RichText::new(format!("{:.2}", cell.f1))
                            .color(egui::Color32::WHITE)
                            .strong(),
                    )
                    .fill(heat(cell.f1))
                    .stroke(if picked {
                        egui::Stroke::new(2.5, egui::Color32::WHITE)
                    } else {
                        egui::Stroke::NONE
                    });
                    if ui
                        .add_sized([44.0, 20.0], button)
                        .on_hover_text(format!(
                            "precision {:.2} · recall {:.2} · false alarms {:.2}",
                            cell.precision, cell.recall, cell.false_alarm_rate
                        ))
                        .clicked()
                    {
                        *chosen = Some((r, c));
                    }
                }
                ui.end_row();
            }
        });
    let leads = &at_chosen.unwrap_or(&e.at_rule).lead_times_s;
    if !leads.is_empty() {
        ui.separator();
        ui.strong("Lead time of the first alarm before the failure (s)");
        let mut bins: std::collections::BTreeMap<i64, f64> = Default::default();
        for lead in leads {
            *bins.entry((lead / LEAD_BIN_S).floor() as i64).or_default() += 1.0;
        }
        let bars = bins
            .into_iter()
            .map(|(bin, n)| Bar::new((bin as f64 + 0.5) * LEAD_BIN_S, n).width(LEAD_BIN_S))
            .collect();
        Plot::new("lead times")
            .height(100.0)
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .show(ui, |plot| plot.bar_chart(BarChart::new("failures", bars)));
    }
}

fn figures_row(ui: &mut egui::Ui, name: &str, f: &RuleFigures) {
    ui.label(name);
    ui.label(f.to_string());
    ui.end_row();
}

/// A heatmap colour for an F1 in [0, 1]: dark red through amber to green.
fn heat(f1: f64) -> egui::Color32 {
    let t = f1.clamp(0.0, 1.0) as f32;
    let (r, g) = if t < 0.5 {
        (0.55 + 0.4 * t * 2.0, 0.1 + 0.5 * t * 2.0)
    } else {
        (0.95 - 0.75 * (t - 0.5) * 2.0, 0.6 + 0.05 * (t - 0.5) * 2.0)
    };
    egui::Color32::from_rgb((r * 255.0) as u8, (g * 255.0) as u8, 40)
}

/// The folder the dialog picked, or the one typed in its name field: a path typed there
/// (absolute, or relative to the folder shown) wins over the folder shown; the name of the
/// entry clicked is the folder picked.
fn typed_folder(shown: PathBuf, typed: &str) -> Result<PathBuf, String> {
    let typed = typed.trim();
    if typed.is_empty() || shown.ends_with(typed) {
        return Ok(shown);
    }
    let candidate = if Path::new(typed).is_absolute() {
        PathBuf::from(typed)
    } else {
        shown.join(typed)
    };
    if candidate.is_dir() {
        Ok(candidate)
    } else {
        Err(format!("{}: no such folder", candidate.display()))
    }
}
