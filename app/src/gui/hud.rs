//! The HUD: the session (task, step, operator, command frame, gripper), the recording, the
//! task's predicates, and the frame-time and control-loop figures.

use egui_plot::{HLine, Line, LineStyle, Plot};
use tandem_protocols::session::SessionState;
use tandem_protocols::session::runner::SessionView;
use tandem_sim::control::{CommandFrame, GripperCommand};
use tandem_sim::rollout::Ending;

use super::frame_stats::FrameStats;

/// A frame's time at 60 Hz (DESIGN §7's target for p99), drawn across the frame plot.
const FRAME_BUDGET_MS: f64 = 1000.0 / 60.0;

/// Draws the HUD for the session as of `view`.
pub fn show(ui: &mut egui::Ui, view: &SessionView, frames: &FrameStats) {
    ui.heading(format!("{} · {}", view.task.name(), view.robot));
    ui.label(egui::RichText::new(&view.instruction).italics());
    egui::Grid::new("session").num_columns(2).show(ui, |ui| {
        ui.label("Seed");
        ui.label(view.seed.to_string());
        ui.end_row();
        ui.label("Step");
        ui.label(format!(
            "{} / {}  ({:.1} s)",
            view.step, view.max_steps, view.time
        ));
        ui.end_row();
        ui.label("Operator");
        let device = &view.last.action.device;
        ui.label(if device.is_empty() {
            view.operator.clone()
        } else {
            format!("{} · {device}", view.operator)
        });
        ui.end_row();
        ui.label("Frame");
        ui.label(match view.last.action.command.frame {
            CommandFrame::Base => "base",
            CommandFrame::World => "world",
            CommandFrame::Tool => "tool",
        });
        ui.end_row();
        ui.label("Gripper");
        let command = match view.last.action.command.gripper {
            GripperCommand::Hold => "hold".to_string(),
            GripperCommand::Open => "opening".to_string(),
            GripperCommand::Close => "closing".to_string(),
            GripperCommand::Width(w) => format!("to {:.0} mm", w * 1000.0),
        };
        ui.label(format!("{:.1} mm · {command}", view.gripper_width * 1000.0));
        ui.end_row();
        if !view.last.action.phase.is_empty() {
            ui.label("Phase");
            ui.label(&view.last.action.phase);
            ui.end_row();
        }
    });
    if let Some(held) = &view.last.action.held {
        ui.colored_label(
            egui::Color32::from_rgb(230, 160, 40),
            format!("Held still: {held}"),
        );
    }
    if view.last.action.pause {
        ui.colored_label(
            egui::Color32::from_rgb(230, 160, 40),
            "Episode paused until the device is back",
        );
    }

    ui.separator();
    ui.strong("Recording");
    match &view.state {
        SessionState::Recording { steps, started } => {
            ui.colored_label(
                egui::Color32::from_rgb(220, 50, 50),
                format!(
                    "REC  {:.1} s · {steps} steps",
                    started.elapsed().as_secs_f32()
                ),
            );
        }
        SessionState::Review { steps, .. } => {
            ui.label(format!("review: {steps} steps recorded"));
        }
        _ => {
            ui.label("not recording (Enter to start)");
        }
    }
    ui.label(format!(
        "{} kept in {}",
        view.saved.len(),
        view.dataset.display()
    ));

    ui.separator();
    ui.strong("Task status");
    let success = view.last.status.success || matches!(view.ending(), Some(Ending::Success));
    ui.label(if success {
        "success predicate holds"
    } else {
        "success predicate not yet"
    });
    if view.failures.is_empty() {
        ui.label("no failure detected");
    }
    for (step, failure) in &view.failures {
        ui.colored_label(
            ui.visuals().warn_fg_color,
            format!("failure: {} at step {step}", failure.name()),
        );
    }
    if let Some(ending) = view.ending() {
        ui.strong(format!(
            "Episode over: {} — Backspace resets",
            match ending {
                Ending::Success => "success".to_string(),
                Ending::Failure(f) => format!("failure ({})", f.name()),
                Ending::Timeout => "timeout".to_string(),
            }
        ));
    }

    ui.separator();
    ui.strong("Timing");
    let stats = &view.stats;
    egui::Grid::new("timing").num_columns(2).show(ui, |ui| {
        ui.label("Frame");
        ui.label(format!(
            "p50 {:.1} ms · p99 {:.1} ms",
            frames.percentile(0.5),
            frames.percentile(0.99)
        ));
        ui.end_row();
        ui.label("Control loop");
        ui.label(format!(
            "{:.0} Hz · jitter p50 {:.2} / p99 {:.2} ms",
            1.0 / stats.period.max(1e-9),
            stats.jitter_p50_ms,
            stats.jitter_p99_ms
        ));
        ui.end_row();
        ui.label("Step");
        ui.label(format!(
            "p50 {:.1} ms · p99 {:.1} ms · {} late",
            stats.step_p50_ms, stats.step_p99_ms, stats.overruns
        ));
        ui.end_row();
    });
    let points = frames.recent_peaks();
    let budget_color = ui.visuals().weak_text_color();
    // No grid and no background: on a software rasteriser they cost more than the rest of
    // the HUD's text. The budget line and the y axis give the scale.
    Plot::new("frame times")
        .height(70.0)
        .show_axes([false, true])
        .show_grid(false)
        .show_background(false)
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .include_y(0.0)
        .include_y(20.0)
        .show(ui, |plot| {
            plot.hline(
                HLine::new("60 Hz budget", FRAME_BUDGET_MS)
                    .color(budget_color)
                    .style(LineStyle::dashed_loose()),
            );
            plot.line(Line::new("slowest of 4 frames, ms", points));
        });
}
