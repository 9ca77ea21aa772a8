//! The label's fields as an operator edits them, in the review dialog and the episode
//! browser alike: outcome, termination, failure reason (typed or one of the task's), labeler.

use strum::IntoEnumIterator;
use tandem_episode::{Label, Termination};
use tandem_sim::task::FailureReason;

/// Edits `label` in place; `reasons` are the failure names offered beside the typed field.
/// The outcome and the termination follow each other (a success terminates in success, and
/// only a success does), so no label contradicts itself.
pub fn edit_label(ui: &mut egui::Ui, id: &str, label: &mut Label, reasons: &[FailureReason]) {
    ui.horizontal(|ui| {
        ui.label("Outcome");
        let success = ui
            .radio_value(&mut label.success, true, "success")
            .changed();
        let failure = ui
            .radio_value(&mut label.success, false, "failure")
            .changed();
        if success {
            label.termination = Termination::Success;
        } else if failure && label.termination == Termination::Success {
            label.termination = Termination::Failure;
        }
    });
    ui.horizontal(|ui| {
        ui.label("Termination");
        egui::ComboBox::from_id_salt((id, "termination"))
            .selected_text(label.termination.name())
            .show_ui(ui, |ui| {
                for t in Termination::iter() {
                    if ui
                        .selectable_value(&mut label.termination, t, t.name())
                        .changed()
                    {
                        label.success = t == Termination::Success;
                    }
                }
            });
    });
    ui.horizontal(|ui| {
        ui.label("Failure reason");
        ui.add(egui::TextEdit::singleline(&mut label.failure_reason).desired_width(160.0));
        egui::ComboBox::from_id_salt((id, "reasons"))
            .selected_text("…")
            .show_ui(ui, |ui| {
                for f in reasons {
                    if ui.selectable_label(false, f.name()).clicked() {
                        label.failure_reason = f.name().to_string();
                    }
                }
            });
    });
    ui.horizontal(|ui| {
        ui.label("Labeler");
        ui.add(egui::TextEdit::singleline(&mut label.labeler).desired_width(160.0));
    });
}
