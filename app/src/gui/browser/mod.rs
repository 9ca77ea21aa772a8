//! The episode browser ("Episodes…" in the bar, or B): the dataset folder as a table built
//! from each file's summary and metadata, sorted by any column and filtered by outcome,
//! protocol, reason, operator or text, with totals; the selected episode relabelled (the
//! same atomic revision as `tandem episode relabel`) or discarded to the dataset's
//! `.trash/`, with undo, and the trash listed to restore from. The file work is
//! [`files`]', on threads of its own.

mod export;
mod files;

use std::path::{Path, PathBuf};

use files::{FileDone, FileTask, FolderRead, TrashedFile, file_name};
use indicatif::HumanBytes;
use strum::IntoEnumIterator;
use tandem_episode::browse::{Column, RowFilter, problem_text, select};
use tandem_episode::{EpisodeRow, Label, LabelEdit, Listing, Outcome, Termination};
use tandem_job::Job;
use tandem_sim::task::{FailureReason, TaskKind};

/// Height of a table row (points).
const ROW_HEIGHT: f32 = 18.0;

/// Width of each column (points).
fn width(column: Column) -> f32 {
    match column {
        Column::Id => 190.0,
        Column::Task | Column::Steps | Column::Revision | Column::Replay => 48.0,
        Column::Round => 40.0,
        Column::Robot | Column::Operator => 80.0,
        Column::Protocol | Column::Outcome => 90.0,
        Column::Date => 116.0,
        Column::Reason => 120.0,
        Column::Interventions => 36.0,
        Column::Duration | Column::Size => 64.0,
    }
}

fn heading(column: Column) -> &'static str {
    match column {
        Column::Interventions => "int.",
        Column::Revision => "rev.",
        c => c.into(),
    }
}

/// The browser's state.
pub struct EpisodeBrowser {
    /// Whether the window is up.
    pub open: bool,
    dir: PathBuf,
    loading: Option<Job<Result<FolderRead, String>>>,
    /// The trash as of the last listing.
    trash: Vec<TrashedFile>,
    /// Counts the listings read, so the selection below knows when it is stale.
    generation: u64,
    /// The rows shown, for the filter, sort and listing they were selected under.
    shown: Option<(SelectionKey, Vec<usize>)>,
    listing: Option<Listing>,
    error: Option<String>,
    sort: (Column, bool),
    filter: RowFilter,
    /// The selected row's file and the label being edited for it.
    selected: Option<(PathBuf, Label)>,
    /// Discards of this session, newest last: (where it went in the trash, where it was).
    undo: Vec<(PathBuf, PathBuf)>,
    show_trash: bool,
    /// What the last action did (error or not).
    message: Option<(bool, String)>,
    /// How many saved episodes the session had at the last listing.
    saved_seen: usize,
    /// A file task asked for this frame, started once the frame is drawn.
    asked: Option<FileTask>,
    /// The file task running (one at a time: the buttons wait meanwhile).
    working: Option<Job<FileDone>>,
    /// The selected episode's earlier labels: its file, its relabel count when read, them.
    history: Option<(PathBuf, usize, Vec<Outcome>)>,
    /// The earlier labels being read.
    history_reading: Option<Job<(PathBuf, usize, Vec<Outcome>)>>,
    /// An episode the operator asked to replay, until the app takes it.
    replay_request: Option<PathBuf>,
    /// "Export LeRobot…": the shown episodes as a LeRobot dataset.
    export: export::LerobotExport,
}

impl EpisodeBrowser {
    /// A browser of the dataset folder `dir`, closed.
    pub fn new(dir: &Path) -> Self {
        Self {
            open: false,
            dir: dir.to_path_buf(),
            loading: None,
            trash: Vec::new(),
            generation: 0,
            shown: None,
            listing: None,
            error: None,
            sort: (Column::Date, true),
            filter: RowFilter::default(),
            selected: None,
            undo: Vec::new(),
            show_trash: false,
            message: None,
            saved_seen: 0,
            asked: None,
            working: None,
            history: None,
            history_reading: None,
            replay_request: None,
            export: export::LerobotExport::default(),
        }
    }

    /// The episode the operator asked to replay ("Replay", or a double click on its id).
    pub fn take_replay_request(&mut self) -> Option<PathBuf> {
        self.replay_request.take()
    }

    /// Opens or closes the window (a listing is read on opening).
    pub fn toggle(&mut self) {
        self.open = !self.open;
        if self.open {
            self.refresh();
        }
    }

    /// Reads the folder again, on a thread of its own.
    pub fn refresh(&mut self) {
        let dir = self.dir.clone();
        self.loading = Some(Job::spawn("listing the dataset", move || {
            files::read_folder(&dir)
        }));
    }

    /// Draws the window, within `area`. `saved` is how many episodes the session has kept (a change lists
    /// the folder again); `task` gives the failure names offered when relabelling, and
    /// `labeler` the name a relabel is made under (the operator's, editable).
    pub fn show(
        &mut self,
        ctx: &egui::Context,
        area: egui::Rect,
        saved: usize,
        task: TaskKind,
        labeler: &str,
    ) {
        if !self.open {
            return;
        }
        if saved != self.saved_seen {
            self.saved_seen = saved;
            self.refresh();
        }
        self.take_finished();
        let mut open = self.open;
        egui::Window::new("Episodes")
            .open(&mut open)
            .constrain_to(area)
            .default_size([1000.0, 560.0])
            .show(ctx, |ui| self.contents(ui, task.failure_modes(), labeler));
        self.open = open;
        if let Some(task) = self.asked.take()
            && self.working.is_none()
        {
            self.working = Some(Job::spawn("the episode browser's file task", move || {
                files::run(task)
            }));
        }
    }

    /// Takes in what the folder read, the file task and the label history finished.
    fn take_finished(&mut self) {
        if let Some(read) = self.loading.as_mut().and_then(Job::poll) {
            self.loading = None;
            match read {
                Ok(Ok((listing, trash))) => {
                    self.listing = Some(listing);
                    self.generation += 1;
                    self.trash = trash;
                    self.error = None;
                }
                Ok(Err(e)) => self.error = Some(e),
                Err(lost) => self.error = Some(lost.to_string()),
            }
        }
        if let Some(done) = self.working.as_mut().and_then(Job::poll) {
            self.working = None;
            match done {
                Ok(done) => {
                    if let Some(discarded) = done.discarded {
                        if self
                            .selected
                            .as_ref()
                            .is_some_and(|(p, _)| *p == discarded.1)
                        {
                            self.selected = None;
                        }
                        self.undo.push(discarded);
                    }
                    if let Some(restored) = done.restored {
                        self.undo.retain(|(t, _)| *t != restored);
                    }
                    self.message = Some((done.error, done.message));
                }
                Err(lost) => self.message = Some((true, lost.to_string())),
            }
            self.refresh();
        }
        if let Some(exported) = self.export.poll() {
            self.message = Some(match exported {
                Ok((out, summary)) => (
                    false,
                    format!(
                        "exported {} episodes ({} frames, {} camera video(s), {}) as LeRobot v3.0 to {}",
                        summary.episodes,
                        summary.frames,
                        summary.cameras.len(),
                        HumanBytes(summary.bytes),
                        out.display()
                    ),
                ),
                Err(e) => (true, e),
            });
        }
        if let Some(read) = self.history_reading.as_mut().and_then(Job::poll) {
            self.history_reading = None;
            self.history = read.ok();
        }
    }

    /// Asks for `task` (started once this frame is drawn, unless one is running).
    fn ask(&mut self, task: FileTask) {
        if self.working.is_some() {
            self.message = Some((true, "wait for the file task running to finish".into()));
        } else {
            self.asked = Some(task);
        }
    }

    fn contents(&mut self, ui: &mut egui::Ui, reasons: &[FailureReason], labeler: &str) {
        ui.horizontal(|ui| {
            ui.label(format!("{}", self.dir.display()));
            if ui.button("Refresh").clicked() {
                self.refresh();
            }
            if self.loading.is_some() {
                ui.spinner();
            }
            let trash = self.trash.len();
            ui.toggle_value(&mut self.show_trash, format!("Trash ({trash})"));
            if let Some((trashed, was)) = self.undo.last().cloned()
                && ui
                    .button("Undo discard")
                    .on_hover_text(format!("put {} back", file_name(&was)))
                    .clicked()
            {
                self.ask(FileTask::Restore(trashed));
            }
            if self.working.is_some() {
                ui.spinner();
            }
        });
        if let Some((error, text)) = &self.message {
            if *error {
                ui.colored_label(ui.visuals().error_fg_color, text);
            } else {
                ui.label(text);
            }
        }
        if let Some(e) = &self.error {
            ui.colored_label(ui.visuals().error_fg_color, e);
        }
        if self.show_trash {
            self.trash_view(ui);
            return;
        }
        let Some(listing) = self.listing.take() else {
            ui.label("reading the folder…");
            return;
        };
        self.filters(ui, &listing);
        // Sorted and filtered again only when the listing, the filter or the sort changed,
        // not every frame (a 10,000-episode folder would sort 60 times a second).
        let key = (self.filter.clone(), self.sort, self.generation);
        let shown = match self.shown.take() {
            Some((k, rows)) if k == key => rows,
            _ => select(&listing, &self.filter, self.sort.0, self.sort.1),
        };
        totals(ui, &listing, &shown);
        self.export_row(ui, &listing, &shown);
        ui.separator();
        self.table(ui, &listing, &shown, labeler);
        ui.separator();
        self.details(ui, &listing, reasons);
        self.shown = Some((key, shown));
        self.listing = Some(listing);
    }

    /// "Export LeRobot…" for the readable episodes the filters show.
    fn export_row(&mut self, ui: &mut egui::Ui, listing: &Listing, shown: &[usize]) {
        ui.horizontal(|ui| {
            let readable = shown.iter().filter(|&&i| listing.rows[i].1.is_ok()).count();
            let button = egui::Button::new(format!("Export LeRobot… ({readable} episodes)"));
            if ui
                .add_enabled(readable > 0 && !self.export.is_running(), button)
                .on_hover_text(
                    "write the episodes shown (the filters choose them) as a LeRobot v3.0 \
                     dataset in a new folder beside this one: parquet tables and H.264 videos",
                )
                .clicked()
            {
                let files = shown
                    .iter()
                    .filter(|&&i| listing.rows[i].1.is_ok())
                    .map(|&i| listing.rows[i].0.clone())
                    .collect();
                self.export.start(files, &self.dir);
            }
            self.export.show_progress(ui);
        });
    }

    fn filters(&mut self, ui: &mut egui::Ui, listing: &Listing) {
        let distinct = |field: fn(&EpisodeRow) -> &String| {
            let mut values: Vec<String> = listing.episodes().map(|r| field(r).clone()).collect();
            values.sort();
            values.dedup();
            values.retain(|v| !v.is_empty());
            values
        };
        ui.horizontal(|ui| {
            ui.label("Filter");
            egui::ComboBox::from_id_salt("filter outcome")
                .selected_text(self.filter.termination.map_or("any outcome", |t| t.name()))
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut self.filter.termination, None, "any outcome");
                    for t in Termination::iter() {
                        ui.selectable_value(&mut self.filter.termination, Some(t), t.name());
                    }
                });
            let mut rounds: Vec<u32> = listing.episodes().map(|r| r.round).collect();
            rounds.sort_unstable();
            rounds.dedup();
            egui::ComboBox::from_id_salt("filter round")
                .selected_text(
                    self.filter
                        .round
                        .map_or("any round".into(), |r| format!("round {r}")),
                )
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut self.filter.round, None, "any round");
                    for round in rounds {
                        ui.selectable_value(
                            &mut self.filter.round,
                            Some(round),
                            format!("round {round}"),
                        );
                    }
                });
            for (name, field, choice) in [
                (
                    "protocol",
                    (|r: &EpisodeRow| &r.protocol) as fn(&EpisodeRow) -> &String,
                    &mut self.filter.protocol,
                ),
                (
                    "reason",
                    |r: &EpisodeRow| &r.failure_reason,
                    &mut self.filter.reason,
                ),
                (
                    "operator",
                    |r: &EpisodeRow| &r.operator,
                    &mut self.filter.operator,
                ),
            ] {
                let any = format!("any {name}");
                egui::ComboBox::from_id_salt(("filter", name))
                    .selected_text(choice.clone().unwrap_or_else(|| any.clone()))
                    .show_ui(ui, |ui| {
                        ui.selectable_value(choice, None, any.clone());
                        for value in distinct(field) {
                            ui.selectable_value(choice, Some(value.clone()), value);
                        }
                    });
            }
            ui.add(
                egui::TextEdit::singleline(&mut self.filter.text)
                    .hint_text("text in id, robot, operator…")
                    .desired_width(180.0),
            );
            if self.filter != RowFilter::default() && ui.button("Clear").clicked() {
                self.filter = RowFilter::default();
            }
        });
    }

    fn table(&mut self, ui: &mut egui::Ui, listing: &Listing, shown: &[usize], labeler: &str) {
        ui.horizontal(|ui| {
            for column in Column::iter() {
                let arrow = match self.sort {
                    (c, true) if c == column => " ⏷",
                    (c, false) if c == column => " ⏶",
                    _ => "",
                };
                let button = egui::Button::new(
                    egui::RichText::new(format!("{}{arrow}", heading(column))).strong(),
                )
                .frame(false);
                if ui
                    .add_sized([width(column), ROW_HEIGHT], button)
                    .on_hover_text("sort by this column (again: reverse)")
                    .clicked()
                {
                    self.sort = (column, self.sort.0 != column || !self.sort.1);
                }
            }
        });
        let selected = self.selected.as_ref().map(|(p, _)| p.clone());
        egui::ScrollArea::vertical()
            .max_height(280.0)
            .auto_shrink([false, true])
            .show_rows(ui, ROW_HEIGHT, shown.len(), |ui, range| {
                for &i in &shown[range] {
                    let (path, row) = &listing.rows[i];
                    ui.horizontal(|ui| match row {
                        Ok(row) => {
                            for column in Column::iter() {
                                let text = cell(row, column);
                                if column == Column::Id {
                                    let picked = selected.as_ref() == Some(path);
                                    let label = egui::Button::selectable(picked, text);
                                    let response = ui
                                        .add_sized([width(column), ROW_HEIGHT], label)
                                        .on_hover_text("click to select, double click to replay");
                                    if response.clicked() {
                                        self.selected =
                                            Some((path.clone(), label_of(row, labeler)));
                                    }
                                    if response.double_clicked() {
                                        self.replay_request = Some(path.clone());
                                    }
                                } else {
                                    let colour = match (column, row.termination) {
                                        (Column::Outcome, Termination::Success) => {
                                            Some(egui::Color32::from_rgb(90, 190, 90))
                                        }
                                        (Column::Outcome, _) => Some(ui.visuals().warn_fg_color),
                                        _ => None,
                                    };
                                    let mut text = egui::RichText::new(text);
                                    if let Some(c) = colour {
                                        text = text.color(c);
                                    }
                                    ui.add_sized(
                                        [width(column), ROW_HEIGHT],
                                        egui::Label::new(text).truncate(),
                                    );
                                }
                            }
                        }
                        Err(problem) => {
                            ui.add_sized(
                                [width(Column::Id), ROW_HEIGHT],
                                egui::Label::new(file_name(path)).truncate(),
                            );
                            ui.weak(problem_text(problem));
                        }
                    });
                }
            });
    }

    fn details(&mut self, ui: &mut egui::Ui, listing: &Listing, reasons: &[FailureReason]) {
        let Some(path) = self.selected.as_ref().map(|(p, _)| p.clone()) else {
            ui.weak("click an episode's id to relabel or discard it");
            return;
        };
        let Some(row) = listing
            .rows
            .iter()
            .find(|(p, _)| p == &path)
            .and_then(|(_, r)| r.as_ref().ok())
        else {
            self.selected = None;
            return;
        };
        ui.strong(format!(
            "{} · {} steps · labelled {} by {} (revision {})",
            row.episode_id,
            row.steps,
            row.termination.name(),
            row.labeler,
            row.relabels + 1
        ));
        if let Some(branch) = &row.branch {
            ui.label(format!(
                "a rewound take: its first {} steps are those of {}",
                branch.step, branch.of
            ));
        }
        if row.relabels > 0 {
            let stale = self
                .history
                .as_ref()
                .is_none_or(|(p, n, _)| p != &path || *n != row.relabels);
            if stale && self.history_reading.is_none() {
                let (file, relabels) = (path.clone(), row.relabels);
                self.history_reading = Some(Job::spawn("reading earlier labels", move || {
                    let revisions = files::revisions(&file);
                    (file, relabels, revisions)
                }));
            }
            if let Some((_, _, revisions)) = &self.history {
                egui::CollapsingHeader::new(format!("Earlier labels ({})", revisions.len()))
                    .id_salt("label history")
                    .show(ui, |ui| {
                        for r in revisions {
                            ui.label(format!(
                                "revision {}: {}{} by {}",
                                r.revision,
                                r.termination.name(),
                                if r.failure_reason.is_empty() {
                                    String::new()
                                } else {
                                    format!(" ({})", r.failure_reason)
                                },
                                r.labeler
                            ));
                        }
                    });
            }
        }
        let Some((_, label)) = self.selected.as_mut() else {
            return;
        };
        super::label_editor::edit_label(ui, "browser", label, reasons);
        let label = label.clone();
        ui.horizontal(|ui| {
            if ui
                .button("▶ Replay")
                .on_hover_text("open it in the viewport, with its timeline and plots")
                .clicked()
            {
                self.replay_request = Some(path.clone());
            }
            if ui
                .button("Relabel")
                .on_hover_text("a new revision of the outcome; the old one is kept in the file")
                .clicked()
            {
                let edit = LabelEdit {
                    success: Some(label.success),
                    termination: Some(label.termination),
                    failure_reason: Some(label.failure_reason.clone()),
                    labeler: label.labeler.clone(),
                };
                self.ask(FileTask::Relabel(path.clone(), edit));
            }
            if ui
                .add_enabled(self.working.is_none(), egui::Button::new("Verify replay"))
                .on_hover_text(
                    "replay its commands from its seed and compare with the recorded poses; \
                     the result goes into the file",
                )
                .clicked()
            {
                self.ask(FileTask::Verify(path.clone()));
            }
            if ui
                .button("Discard to trash")
                .on_hover_text(
                    "moves the file to the dataset's .trash/ (Undo discard puts it back)",
                )
                .clicked()
            {
                self.ask(FileTask::Discard(path.clone()));
            }
        });
    }

    fn trash_view(&mut self, ui: &mut egui::Ui) {
        if self.trash.is_empty() {
            ui.weak("the trash is empty");
            return;
        }
        let mut restore = None;
        egui::ScrollArea::vertical()
            .max_height(360.0)
            .show(ui, |ui| {
                for file in &self.trash {
                    ui.horizontal(|ui| {
                        ui.label(file_name(&file.path));
                        ui.weak(&file.summary);
                        if ui.button("Restore").clicked() {
                            restore = Some(file.path.clone());
                        }
                    });
                }
            });
        if let Some(file) = restore {
            self.ask(FileTask::Restore(file));
        }
    }
}

/// What a selection of rows was made under: the filter, the sort, the listing's generation.
type SelectionKey = (RowFilter, (Column, bool), u64);

/// Totals over the rows shown, and how many the folder has.
fn totals(ui: &mut egui::Ui, listing: &Listing, shown: &[usize]) {
    let rows: Vec<&EpisodeRow> = shown
        .iter()
        .filter_map(|&i| listing.rows[i].1.as_ref().ok())
        .collect();
    let successes = rows.iter().filter(|r| r.success).count();
    let hours: f64 = rows.iter().map(|r| r.duration_s).sum::<f64>() / 3600.0;
    let bytes: u64 = rows.iter().map(|r| r.size_bytes).sum();
    let all = listing.totals();
    ui.label(format!(
        "{} of {} episodes shown · success {:.0} % · {:.2} h simulated · {}{}",
        rows.len(),
        all.episodes,
        if rows.is_empty() {
            0.0
        } else {
            100.0 * successes as f64 / rows.len() as f64
        },
        hours,
        HumanBytes(bytes),
        if all.problems > 0 {
            format!(" · {} files that are not readable episodes", all.problems)
        } else {
            String::new()
        }
    ));
}

fn cell(row: &EpisodeRow, column: Column) -> String {
    match column {
        Column::Id => row.episode_id.clone(),
        Column::Task => row.task.clone(),
        Column::Robot => row.robot.clone(),
        Column::Protocol => row.protocol.clone(),
        Column::Round => row.round.to_string(),
        Column::Operator => row.operator.clone(),
        Column::Outcome => row.termination.name().to_string(),
        Column::Reason => row.failure_reason.clone(),
        Column::Steps => row.steps.to_string(),
        Column::Interventions => row.interventions.to_string(),
        Column::Duration => format!("{:.1} s", row.duration_s),
        Column::Size => HumanBytes(row.size_bytes).to_string(),
        Column::Date => date(row.start_time_ns),
        Column::Revision => (row.relabels + 1).to_string(),
        Column::Replay => match row.replay_passed {
            Some(true) => "✔".into(),
            Some(false) => "❌".into(),
            None => "–".into(),
        },
    }
}

/// `YYYY-MM-DD HH:MM` (UTC) of a Unix time in ns.
fn date(ns: u64) -> String {
    let time = std::time::UNIX_EPOCH + std::time::Duration::from_nanos(ns);
    let text = humantime::format_rfc3339_seconds(time).to_string();
    text.get(..16).unwrap_or(&text).replace('T', " ")
}

/// The row's current label, to be relabelled by `labeler`.
fn label_of(row: &EpisodeRow, labeler: &str) -> Label {
    Label {
        success: row.success,
        termination: row.termination,
        failure_reason: row.failure_reason.clone(),
        labeler: labeler.to_string(),
    }
}
