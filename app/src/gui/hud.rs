//! The HUD: the protocol (who drives, phase, instruction, next action, timeline), the session
//! (task, step, operator, command frame, gripper), the recording, the task's predicates, and
//! the frame-time and control-loop figures.

use egui_plot::{HLine, Line, LineStyle, Plot};
use tandem_command::{CommandFrame, GripperCommand};
use tandem_input::hub::Mappings;
use tandem_input::mapping::{ButtonRole, Mapping};
use tandem_protocols::operator::{OperatorChoice, PolicyState};
use tandem_protocols::protocol::{Driver, ProtocolStatus, Tone};
use tandem_session::SessionState;
use tandem_session::runner::SessionView;
use tandem_sim::rollout::Ending;

use super::frame_stats::FrameStats;

/// A frame's time at 60 Hz (the window's p99 target), drawn across the frame plot.
const FRAME_BUDGET_MS: f64 = 1000.0 / 60.0;

/// Control steps a switch of driver stays flashed in the HUD (1 s at 20 Hz).
const FLASH_STEPS: u32 = 20;

/// Colours of the drivers and phases, in the banner and on the timeline.
const HUMAN: egui::Color32 = egui::Color32::from_rgb(235, 140, 30);
const POLICY: egui::Color32 = egui::Color32::from_rgb(60, 130, 230);
const LABELLING: egui::Color32 = egui::Color32::from_rgb(170, 90, 220);
const FAIL: egui::Color32 = egui::Color32::from_rgb(215, 60, 50);
const RECOVER: egui::Color32 = egui::Color32::from_rgb(230, 180, 40);
const SUCCEED: egui::Color32 = egui::Color32::from_rgb(60, 175, 80);

/// Draws the HUD for the session as of `view`; `mappings` name the protocol buttons.
pub fn show(ui: &mut egui::Ui, view: &SessionView, frames: &FrameStats, mappings: &Mappings) {
    ui.heading(format!("{} · {}", view.task.name(), view.robot));
    protocol_panel(ui, view, mappings);
    policy_panel(ui, view);
    session_panel(ui, view);
    ui.separator();
    recording_panel(ui, view);
    ui.separator();
    task_panel(ui, view);
    ui.separator();
    timing_panel(ui, view, frames);
}

/// A learned policy: where it runs, its round trips, where the step is in its chunk, and a
/// banner while it is lost or its answers are refused.
fn policy_panel(ui: &mut egui::Ui, view: &SessionView) {
    let Some(report) = view.last.policy.as_ref().and_then(|p| p.policy.as_ref()) else {
        return;
    };
    match &report.state {
        PolicyState::Answering => {}
        PolicyState::Lost(why) => {
            ui.label(
                egui::RichText::new("POLICY LOST · holding still")
                    .size(18.0)
                    .strong()
                    .color(egui::Color32::WHITE)
                    .background_color(super::monitor_panel::ALARM),
            );
            ui.colored_label(ui.visuals().warn_fg_color, why);
        }
        PolicyState::Refused(why) => {
            ui.colored_label(ui.visuals().warn_fg_color, format!("Refused: {why}"));
        }
    }
    egui::Grid::new("policy").num_columns(2).show(ui, |ui| {
        ui.label("Policy");
        ui.label(&report.source);
        ui.end_row();
        ui.label("Round trip");
        let (p50, p99) = report.round_trip_ms;
        ui.label(format!("p50 {p50:.1} ms · p99 {p99:.1} ms"));
        ui.end_row();
        ui.label("Chunk");
        ui.label(match report.chunk {
            Some((i, n)) => format!("action {} of {n}", i + 1),
            None => "late: holding still".to_string(),
        });
        ui.end_row();
    });
    ui.separator();
}

/// The seed, step, operator and device, command frame, gripper and the driver's sub-task;
/// why the robot is held still or the episode paused.
fn session_panel(ui: &mut egui::Ui, view: &SessionView) {
    egui::Grid::new("session").num_columns(2).show(ui, |ui| {
        ui.label("Seed");
        ui.label(view.seed.to_string());
        ui.end_row();
        ui.label("Round");
        ui.label(view.round.to_string()).on_hover_text(
            "the DAgger round the episodes recorded now belong to (Fit policy opens the next)",
        );
        ui.end_row();
        ui.label("Step");
        ui.label(format!(
            "{} / {}  ({:.1} s)",
            view.step, view.max_steps, view.time
        ));
        ui.end_row();
        ui.label("Operator");
        let human_drives = view.protocol.driver == Driver::Human;
        let device = &view
            .last
            .human
            .as_ref()
            .filter(|_| human_drives)
            .unwrap_or(&view.last.driver)
            .device;
        ui.label(if device.is_empty() {
            view.operator.clone()
        } else {
            format!("{} · {device}", view.operator)
        });
        ui.end_row();
        ui.label("Frame");
        ui.label(match view.last.driver.command.frame {
            CommandFrame::Base => "base",
            CommandFrame::World => "world",
            CommandFrame::Tool => "tool",
        });
        ui.end_row();
        ui.label("Gripper");
        let command = match view.last.driver.command.gripper {
            GripperCommand::Hold => "hold".to_string(),
            GripperCommand::Open => "opening".to_string(),
            GripperCommand::Close => "closing".to_string(),
            GripperCommand::Opening(f) => format!("to {:.0} % open", f * 100.0),
        };
        ui.label(format!("{:.1} mm · {command}", view.gripper_width * 1000.0));
        ui.end_row();
        if let Some(target) = view.target {
            ui.label(format!("To the {}", target.name));
            target_distance(ui, target.distance, view.protocol.near_miss_band);
            ui.end_row();
        }
        if !view.last.driver.phase.is_empty() {
            ui.label("Sub-task");
            ui.label(&view.last.driver.phase);
            ui.end_row();
        }
    });
    if let Some(held) = view.held() {
        ui.colored_label(
            egui::Color32::from_rgb(230, 160, 40),
            format!("Held still: {held}"),
        );
    }
    if view.last.paused.is_some() {
        ui.colored_label(
            egui::Color32::from_rgb(230, 160, 40),
            "Episode paused until the device is back",
        );
    }
}

/// The tool's distance to the task's target; while VBT's failure is to be made, coloured
/// by whether a grasp or press here would be a near miss (within the band) or a far one.
fn target_distance(ui: &mut egui::Ui, distance: f32, band: Option<f32>) {
    let text = format!("{:.1} cm", distance * 100.0);
    let Some(band) = band else {
        ui.label(text);
        return;
    };
    let (colour, verdict) = if distance <= band {
        (SUCCEED, "near miss here")
    } else {
        (RECOVER, "too far")
    };
    ui.colored_label(colour, format!("{text} · {verdict}"))
        .on_hover_text(format!(
            "a grasp or press within {:.0} cm of the target is a near miss (VBT's fail phase)",
            band * 100.0
        ));
}

/// What is being recorded, and what was kept where.
fn recording_panel(ui: &mut egui::Ui, view: &SessionView) {
    ui.strong("Recording");
    match &view.state {
        SessionState::Recording { steps, .. } => {
            // The take's own time (what the file holds), not the wall clock: a rewind takes it
            // back, a pause does not run it on.
            ui.colored_label(
                egui::Color32::from_rgb(220, 50, 50),
                format!("REC  {:.1} s · {steps} steps", view.time),
            );
            if view.copying_prefix {
                // Wrapped, so the text never widens the panel.
                ui.horizontal_wrapped(|ui| {
                    ui.spinner();
                    ui.weak("copying the steps before the rewind into this take's file");
                });
            }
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
}

/// What the task's predicates say: success, the failures detected, how the episode ended.
fn task_panel(ui: &mut egui::Ui, view: &SessionView) {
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
}

/// The frame times and the control loop's figures, with the recent frame peaks against the
/// 60 Hz budget.
fn timing_panel(ui: &mut egui::Ui, view: &SessionView, frames: &FrameStats) {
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

/// The protocol: a banner saying who drives (flashing at a switch), the phase and what to do,
/// the next allowed action with its buttons, a refused request, the interventions and the
/// timeline strip of phases or drivers.
fn protocol_panel(ui: &mut egui::Ui, view: &SessionView, mappings: &Mappings) {
    let status = &view.protocol;
    ui.label(egui::RichText::new(format!("Protocol: {}", status.kind.label())).strong());
    // A scripted operator (the expert of a demo, the scripted human) is neither the person
    // at the window nor a policy.
    let (scripted, learned) = view.spec.as_ref().map_or((false, false), |s| {
        (s.operator != OperatorChoice::Human, s.policy.is_learned())
    });
    let scripted_drives = scripted
        && match status.driver {
            Driver::Human => true,
            Driver::Policy => !status.kind.needs_policy() && !learned,
            Driver::Nobody => false,
        };
    let (text, colour) = match (status.driver, status.labelling) {
        (_, true) => ("LABELLING · the policy drives", LABELLING),
        _ if scripted_drives => ("SCRIPTED OPERATOR DRIVES", HUMAN),
        (Driver::Human, _) if view.has_policy => ("HUMAN DRIVES", HUMAN),
        (Driver::Human, _) => ("YOU DRIVE", HUMAN),
        (Driver::Policy, _) => ("POLICY DRIVES", POLICY),
        (Driver::Nobody, _) => ("NOBODY DRIVES", egui::Color32::GRAY),
    };
    let flashing = status
        .switched_at
        .is_some_and(|at| view.step.saturating_sub(at) < FLASH_STEPS);
    let banner = egui::RichText::new(text).size(22.0).strong();
    let banner = if flashing {
        banner.color(egui::Color32::WHITE).background_color(colour)
    } else {
        banner.color(colour)
    };
    ui.label(banner);
    if status.help_requested {
        ui.label(
            egui::RichText::new("HELP REQUESTED")
                .size(22.0)
                .strong()
                .color(egui::Color32::WHITE)
                .background_color(super::monitor_panel::ALARM),
        );
    }
    if status.own_phase {
        ui.label(
            egui::RichText::new(format!("Phase: {}", status.phase))
                .size(16.0)
                .color(tone_colour(Tone::of(&status.phase))),
        );
    }
    ui.label(egui::RichText::new(&status.instruction).italics());
    let buttons = status
        .advance
        .map(|role| format!(" [{}]", buttons_for(mappings, role)))
        .unwrap_or_default();
    ui.label(format!("Next: {}{buttons}", status.next));
    if let Some(refused) = &status.refused {
        ui.colored_label(ui.visuals().warn_fg_color, format!("Refused: {refused}"));
    }
    if status.kind.needs_policy() {
        ui.label(format!(
            "Interventions: {} · intervention ratio (alpha) {:.2} ({} human / {} policy steps)",
            status.interventions,
            status.intervention_ratio(),
            status.human_steps,
            status.policy_steps
        ));
    }
    // The near miss once measured; the episode's validity is judged in the review.
    if let Some(miss) = status.near_miss {
        let text = format!(
            "Near miss: {:.1} cm from the object{}",
            miss.distance_m * 100.0,
            if miss.near {
                ""
            } else {
                " (a far miss: flagged)"
            }
        );
        if miss.near {
            ui.label(text);
        } else {
            ui.colored_label(ui.visuals().warn_fg_color, text);
        }
    }
    timeline(ui, status, view.max_steps.max(view.step));
    ui.separator();
}

/// The phases (or drivers) so far as coloured spans across the episode's step limit.
fn timeline(ui: &mut egui::Ui, status: &ProtocolStatus, steps: u32) {
    let width = ui.available_width().max(60.0);
    let (rect, response) = ui.allocate_exact_size(egui::vec2(width, 12.0), egui::Sense::hover());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, ui.visuals().extreme_bg_color);
    let x = |step: u32| rect.left() + rect.width() * step as f32 / steps.max(1) as f32;
    for span in &status.spans {
        let span_rect = egui::Rect::from_x_y_ranges(
            x(span.start)..=x(span.end + 1).max(x(span.start) + 1.0),
            rect.y_range(),
        );
        painter.rect_filled(span_rect, 0.0, tone_colour(span.tone()));
    }
    response.on_hover_text(
        status
            .spans
            .iter()
            .map(|s| format!("{} {}-{}", s.label, s.start, s.end))
            .collect::<Vec<_>>()
            .join(" · "),
    );
}

/// The colour of a phase or driver on the timeline.
fn tone_colour(tone: Tone) -> egui::Color32 {
    match tone {
        Tone::Fail => FAIL,
        Tone::Recover => RECOVER,
        Tone::Succeed => SUCCEED,
        Tone::Human => HUMAN,
        Tone::Policy => POLICY,
        Tone::Neutral => egui::Color32::from_gray(140),
    }
}

/// The key, gamepad button and SpaceMouse button of a role (e.g. `P · west · button2`).
pub fn buttons_for(mappings: &Mappings, role: ButtonRole) -> String {
    let name = |mapping: &Mapping, device: &str| {
        mapping
            .buttons
            .iter()
            .find(|b| b.role == role)
            .map(|b| format!("{device} {}", b.button))
    };
    [
        name(&mappings.keyboard, "key"),
        name(&mappings.gamepad, "pad"),
        name(&mappings.spacemouse, "SpaceMouse"),
    ]
    .into_iter()
    .flatten()
    .collect::<Vec<_>>()
    .join(" · ")
}
