//! The key map overlay (H), made from the mappings in use: the keyboard's keys, and for every
//! button action its key, gamepad button and SpaceMouse button.

use tandem_input::hub::Mappings;
use tandem_input::mapping::{AxisTarget, ButtonRole};

/// Shows the key map window while `open`, within `area`: never taller than it (it scrolls).
pub fn show(ctx: &egui::Context, area: egui::Rect, mappings: &Mappings, open: &mut bool) {
    let keyboard = &mappings.keyboard;
    let room = area.shrink(8.0);
    egui::Window::new("Keys")
        .open(open)
        .collapsible(false)
        .resizable(false)
        .constrain_to(room)
        .max_height(room.height() - 40.0)
        .vscroll(true)
        .show(ctx, |ui| {
            egui::Grid::new("keys")
                .num_columns(2)
                .striped(true)
                .show(ui, |ui| {
                    for axis in &keyboard.axes {
                        let keys = axis.axis.replace('/', " / ").to_uppercase();
                        ui.monospace(keys);
                        ui.label(axis_meaning(axis.target));
                        ui.end_row();
                    }
                    for button in &keyboard.buttons {
                        ui.monospace(button.button.to_uppercase());
                        ui.label(button_meaning(button.role));
                        ui.end_row();
                    }
                    for (device, mapping) in [
                        ("gamepad", &mappings.gamepad),
                        ("SpaceMouse", &mappings.spacemouse),
                    ] {
                        for button in &mapping.buttons {
                            ui.monospace(format!("{device} {}", button.button));
                            ui.label(button_meaning(button.role));
                            ui.end_row();
                        }
                    }
                    for (keys, meaning) in [
                        ("H", "show / hide this key map"),
                        ("B", "show / hide the episode browser"),
                        (
                            "R",
                            "rewind the world 2 s (the last 10 s are kept; recording, the take goes on as its own episode)",
                        ),
                        ("V · double-click", "reset the 3D view"),
                        ("left drag", "orbit the view"),
                        ("right / middle drag", "pan the view"),
                        ("wheel", "zoom"),
                        ("Y / N", "keep / discard (to the trash) a recorded episode"),
                    ] {
                        ui.monospace(keys);
                        ui.label(meaning);
                        ui.end_row();
                    }
                });
            ui.weak("Edit assets/devices/*.toml to change the maps.");
        });
}

fn axis_meaning(target: AxisTarget) -> &'static str {
    match target {
        AxisTarget::LinearX => "tool forward / back (x)",
        AxisTarget::LinearY => "tool left / right (y)",
        AxisTarget::LinearZ => "tool up / down (z)",
        AxisTarget::AngularX => "roll",
        AxisTarget::AngularY => "pitch",
        AxisTarget::AngularZ => "yaw",
        AxisTarget::BaseForward => "base forward / back",
        AxisTarget::BaseYaw => "base turn left / right",
        AxisTarget::GripperWidth => "gripper opening",
    }
}

/// What a button role does, as the key map says it.
pub fn button_meaning(role: ButtonRole) -> &'static str {
    match role {
        ButtonRole::Deadman => "deadman (hold to move)",
        ButtonRole::GripperToggle => "open / close the gripper",
        ButtonRole::GripperOpen => "open the gripper",
        ButtonRole::GripperClose => "close the gripper",
        ButtonRole::NextFrame => "next command frame (base, world, tool)",
        ButtonRole::Record => "start / stop recording",
        ButtonRole::Reset => "reset the task",
        ButtonRole::NextPhase => "next protocol phase (VBT: fail, recover, succeed)",
        ButtonRole::Takeover => "take over from the policy / hand back (DAgger)",
        ButtonRole::Clutch => "clutch (position control: hold, let the device re-centre)",
    }
}
