//! The question asked when the window is closed while an episode is open: stop and review
//! it, close anyway (the session finishes it in the dataset labelled `abort`, reason
//! `closed`, with every step recorded; relabel it in the browser later), or go back to it.

use tandem_session::runner::SessionView;
use tandem_session::{SessionRequest, SessionState};

/// Holds a close request back while an episode is open, until the operator decides.
#[derive(Default)]
pub struct ClosePrompt {
    open: bool,
    /// The next close goes through without asking.
    confirmed: bool,
}

impl ClosePrompt {
    /// Lets every later close through without asking (unattended `--frames` runs).
    pub fn allow_close(&mut self) {
        self.confirmed = true;
    }

    /// Whether the question is on screen.
    pub fn is_open(&self) -> bool {
        self.open
    }

    /// Call every frame, drawn or not (a minimised window can be closed too): cancels a
    /// close request while `view` has an episode open and raises the question.
    pub fn intercept(&mut self, ctx: &egui::Context, view: &SessionView) {
        if !self.confirmed
            && view.has_episode_open()
            && ctx.input(|i| i.viewport().close_requested())
        {
            ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
            self.open = true;
        }
    }

    /// Shows the question if it is up; returns the session request the answer makes.
    pub fn show(&mut self, ctx: &egui::Context, view: &SessionView) -> Option<SessionRequest> {
        if !self.open {
            return None;
        }
        let recording = match &view.state {
            SessionState::Recording { steps, .. } => Some(*steps),
            SessionState::Review { .. } => None,
            // The episode was closed meanwhile (kept, discarded or ended): nothing to ask.
            _ => {
                self.open = false;
                return None;
            }
        };
        let mut request = None;
        let modal = super::modal("close prompt").show(ctx, |ui| {
            ui.set_max_width(440.0);
            ui.heading("Close Tandem?");
            ui.label(match recording {
                Some(steps) => format!("An episode is being recorded ({steps} steps so far)."),
                None => "The recorded episode has not been kept or discarded yet.".to_string(),
            });
            ui.label(
                "Closing now keeps it in the dataset labelled `abort` (reason `closed`) \
                 with every step recorded; the episode browser can relabel it later.",
            );
            ui.separator();
            ui.horizontal(|ui| {
                if recording.is_some()
                    && ui
                        .button("Stop and review")
                        .on_hover_text(
                            "stop recording and label the episode; close the window afterwards",
                        )
                        .clicked()
                {
                    request = Some(SessionRequest::StopRecording);
                    self.open = false;
                }
                if ui.button("Close anyway").clicked() {
                    self.confirmed = true;
                    self.open = false;
                    ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
                }
                if ui.button("Cancel (Esc)").clicked() {
                    self.open = false;
                }
            });
        });
        if modal.should_close() {
            self.open = false;
        }
        request
    }
}
