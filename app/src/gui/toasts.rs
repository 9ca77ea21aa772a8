//! Notices as toasts: painted over the bottom of the 3D viewport, newest last, each fading
//! out after a while (errors stay longer), so they never resize a panel and a notice that no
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
    /// Notices before this index were closed by the operator.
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

    /// Paints the toasts still on screen over the bottom-left corner of `ui`'s area (the
    /// viewport's panel, after the scene, in its layer), with `busy`, a line for work in
    /// progress, above them; `hint` when nothing is said. A click on a toast closes it and those before it.
    pub fn show(&mut self, ui: &mut egui::Ui, busy: Option<&str>, hint: &str) {
        let now = Instant::now();
        let start = self.said.len().saturating_sub(SHOWN).max(self.dismissed);
        let mut lines: Vec<Toast> = Vec::new();
        let text = ui.visuals().text_color();
        if let Some(busy) = busy {
            lines.push(Toast {
                index: None,
                text: format!("⏳ {busy}"),
                colour: text,
                opacity: 1.0,
            });
        }
        for i in start..self.said.len() {
            let (at, notice) = &self.said[i];
            let life = if notice.error { ERROR_FOR } else { INFO_FOR };
            let Some(left) = life.checked_sub(now.saturating_duration_since(*at)) else {
                continue;
            };
            let colour = if notice.error {
                ui.visuals().error_fg_color
            } else {
                text
            };
            let opacity = (left.as_secs_f32() / FADE.as_secs_f32()).min(1.0);
            lines.push(Toast {
                index: Some(i),
                text: notice.text.clone(),
                colour,
                opacity,
            });
        }
        if lines.is_empty() {
            lines.push(Toast {
                index: None,
                text: hint.to_string(),
                colour: ui.visuals().weak_text_color(),
                opacity: 0.8,
            });
        }
        let area = ui.max_rect();
        let wrap = (area.width() - 32.0).clamp(120.0, 720.0);
        let font = egui::TextStyle::Body.resolve(ui.style());
        let fill = ui.visuals().window_fill;
        let stroke = ui.visuals().window_stroke;
        let mut bottom = area.bottom() - 8.0;
        let mut closed = None;
        // Newest at the bottom, older ones above.
        for toast in lines.into_iter().rev() {
            let galley = ui.painter().layout(
                toast.text,
                font.clone(),
                toast.colour.gamma_multiply(toast.opacity),
                wrap,
            );
            let size = galley.size() + egui::vec2(12.0, 8.0);
            let rect =
                egui::Rect::from_min_size(egui::pos2(area.left() + 8.0, bottom - size.y), size);
            let painter = ui.painter();
            painter.rect(
                rect,
                4.0,
                fill.gamma_multiply(toast.opacity),
                stroke,
                egui::StrokeKind::Inside,
            );
            let said = galley.text().to_string();
            painter.galley(rect.min + egui::vec2(6.0, 4.0), galley, toast.colour);
            let id = ui.scope_id().with(("toast", toast.index));
            let sense = if toast.index.is_some() {
                egui::Sense::click()
            } else {
                egui::Sense::hover()
            };
            let response = ui.interact(rect, id, sense);
            response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Label, true, &said));
            if let Some(index) = toast.index
                && response.on_hover_text("click to close").clicked()
            {
                closed = Some(index);
            }
            bottom = rect.top() - 4.0;
        }
        if let Some(index) = closed {
            self.dismissed = self.dismissed.max(index + 1);
        }
    }
}

impl Extend<Notice> for Toasts {
    fn extend<I: IntoIterator<Item = Notice>>(&mut self, notices: I) {
        notices.into_iter().for_each(|n| self.push(n));
    }
}

impl FromIterator<Notice> for Toasts {
    fn from_iter<I: IntoIterator<Item = Notice>>(notices: I) -> Self {
        let mut toasts = Self::default();
        toasts.extend(notices);
        toasts
    }
}

/// One line painted over the viewport.
struct Toast {
    /// The notice it shows (`None`: the hint or the busy line, which cannot be closed).
    index: Option<usize>,
    text: String,
    colour: egui::Color32,
    /// 1 while shown, down to 0 as it fades out.
    opacity: f32,
}
