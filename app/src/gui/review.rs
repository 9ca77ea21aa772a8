//! The review of a recorded episode: the label the task's predicates suggest, editable, then
//! Keep (Y) or Discard (N).

use tandem_episode::Label;
use tandem_session::runner::SessionView;
use tandem_session::{SessionRequest, SessionState};

/// The label being edited, for the episode whose part file it names.
#[derive(Default)]
pub struct ReviewForm {
    editing: Option<(std::path::PathBuf, Label)>,
}

impl ReviewForm {
    /// Shows the dialog while the session is in review; returns the operator's verdict.
    pub fn show(&mut self, ctx: &egui::Context, view: &SessionView) -> Option<SessionRequest> {
        let SessionState::Review {
            suggested,
            checks,
            flagged,
            steps,
            part,
        } = &view.state
        else {
            self.editing = None;
            return None;
        };
        if self.editing.as_ref().is_none_or(|(p, _)| p != part) {
            let mut label = suggested.clone();
            label.labeler = view.operator.clone();
            self.editing = Some((part.clone(), label));
        }
        let (_, label) = self.editing.as_mut()?;
        let mut verdict = None;
        super::modal("review").show(ctx, |ui| {
            ui.heading("Episode recorded");
            ui.label(format!("{steps} steps · {}", part.display()));
            ui.label(format!(
                "The task suggests: {}{}",
                suggested.termination.name(),
                if suggested.failure_reason.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", suggested.failure_reason)
                }
            ));
            if !checks.is_empty() {
                ui.separator();
                ui.strong(format!("{} checks", view.protocol.kind.label()));
                egui::Grid::new("checks").num_columns(2).show(ui, |ui| {
                    for (key, value) in checks {
                        ui.label(key);
                        if flagged.contains(key) {
                            ui.colored_label(ui.visuals().warn_fg_color, value);
                        } else {
                            ui.label(value);
                        }
                        ui.end_row();
                    }
                });
            }
            if view.protocol.interventions > 0 {
                ui.label(format!("{} interventions", view.protocol.interventions));
            }
            ui.separator();
            super::label_editor::edit_label(ui, "review", label, view.task.failure_modes());
            ui.separator();
            let typing = ui.ctx().egui_wants_keyboard_input();
            let (keep_key, discard_key) = ui.input(|i| {
                (
                    !typing && i.key_pressed(egui::Key::Y),
                    !typing && i.key_pressed(egui::Key::N),
                )
            });
            ui.horizontal(|ui| {
                if ui.button("Keep (Y)").clicked() || keep_key {
                    verdict = Some(SessionRequest::Keep {
                        part: part.clone(),
                        label: label.clone(),
                    });
                }
                if ui.button("Discard (N)").clicked() || discard_key {
                    verdict = Some(SessionRequest::Discard { part: part.clone() });
                }
            });
        });
        if verdict.is_some() {
            self.editing = None;
        }
        verdict
    }
}
