//! Notices as toasts: drawn over the bottom of the 3D viewport, newest last, each fading out
//! after a while (errors stay longer), so they never resize a panel and a notice that no
//! longer applies does not stay on screen. Every notice is kept for tests and the log.

use std::time::{Duration, Instant};

use tandem_session::Notice;

/// Toasts on screen at most (the newest).
const SHOWN: usize = 4;
/// How long a notice stays on screen.
const INFO_FOR: Duration = Duration::from_secs(8);
/// How long an error stays on screen.
const ERROR_FOR: Duration = Duration::from_secs(20);
/// The last part of a toast's life, over which it fades out.
const FADE: Duration = Duration::from_secs(1);

/// The window's notices, with when each was said.
#[derive(Default)]
pub struct Toasts {
    said: Vec<(Instant, Notice)>,
    /// Notices at and before this index were closed by the operator.
    dismissed: usize,
}

impl Toasts {
    /// Every notice said, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &Notice> {
        self.said.iter().map(|(_, n)| n)
    }

    /// Says `notice` now; the same text as the newest toast only brings that one back.
    pub fn push(&mut self, notice: Notice) {
        let now = Instant::now();
        match self.said.last_mut() {
            Some((at, last)) if *last == notice => *at = now,
            _ => self.said.push((now, notice)),
        }
    }

    /// Says an error now.
    pub fn error(&mut self, text: String) {
        self.push(Notice { error: true, text });
    }

    /// Says something that is not an error now.
    pub fn info(&mut self, text: String) {
        self.push(Notice { error: false, text });
    }

    /// Draws the toasts still on screen over the bottom-left corner of `over` (with `busy`,
    /// a spinner line for work in progress, above them); `hint` when nothing is said.
    pub fn show(&mut self, ctx: &egui::Context, over: egui::Rect, busy: Option<&str>, hint: &str) {
        let now = Instant::now();
        let start = self.said.len().saturating_sub(SHOWN).max(self.dismissed);
        let live: Vec<(usize, f32)> = (start..self.said.len())
            .filter_map(|i| {
                let (at, notice) = &self.said[i];
                let life = if notice.error { ERROR_FOR } else { INFO_FOR };
                let left = life.checked_sub(now.saturating_duration_since(*at))?;
                Some((i, (left.as_secs_f32() / FADE.as_secs_f32()).min(1.0)))
            })
            .collect();
        let mut close = false;
        egui::Area::new(egui::Id::unique("toasts"))
            .order(egui::Order::Foreground)
            .pivot(egui::Align2::LEFT_BOTTOM)
            .fixed_pos(over.left_bottom() + egui::vec2(8.0, -8.0))
            .constrain_to(over)
            .show(ctx, |ui| {
                ui.set_max_width((over.width() - 16.0).clamp(120.0, 720.0));
                if let Some(busy) = busy {
                    toast(ui, 1.0, |ui| {
                        ui.horizontal_wrapped(|ui| {
                            ui.spinner();
                            ui.label(busy);
                        });
                    });
                }
                if live.is_empty() && busy.is_none() {
                    // Framed like a toast: bare text is lost over a light scene.
                    toast(ui, 0.8, |ui| {
                        ui.weak(hint);
                    });
                }
                for &(i, opacity) in &live {
                    let (_, notice) = &self.said[i];
                    toast(ui, opacity, |ui| {
                        ui.horizontal_top(|ui| {
                            close |= ui.small_button("×").on_hover_text("close").clicked();
                            let text = egui::RichText::new(&notice.text);
                            let text = if notice.error {
                                text.color(ui.visuals().error_fg_color)
                            } else {
                                text
                            };
                            ui.add(egui::Label::new(text).wrap());
                        });
                    });
                }
            });
        if close {
            self.dismissed = self.said.len();
        }
        if !live.is_empty() {
            // Fade and expire on time, also when nothing else repaints.
            ctx.request_repaint_after(Duration::from_millis(100));
        }
    }
}

/// One toast: a framed box at `opacity`.
fn toast(ui: &mut egui::Ui, opacity: f32, add: impl FnOnce(&mut egui::Ui)) {
    ui.scope(|ui| {
        ui.set_opacity(opacity);
        egui::Frame::popup(ui.style()).show(ui, add);
    });
    ui.add_space(4.0);
}
