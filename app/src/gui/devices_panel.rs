//! Every device the hub knows: its live axes and buttons, how it drives the tool (velocity
//! or position control), and which one drives the robot (the last one moved, or the one
//! pinned here).

use tandem_input::hub::{DeviceEntry, DeviceKind, InputHub};
use tandem_input::mapping::ControlMode;

/// `human`: whether a person drives (otherwise the expert does and no device drives).
pub fn show(ui: &mut egui::Ui, hub: &InputHub, human: bool) {
    ui.strong("Devices");
    if !human {
        ui.weak("The scripted expert drives; the devices are shown but not used.");
    }
    let (devices, active, pinned) = hub.snapshot();
    let mut pin: Option<Option<String>> = None;
    if ui
        .radio(!pinned, "the device that last moved drives")
        .clicked()
    {
        pin = Some(None);
    }
    for device in &devices {
        let driving = human && active.as_deref() == Some(device.id.as_str());
        ui.horizontal(|ui| {
            if ui
                .radio(pinned && driving, "")
                .on_hover_text("drive with this device")
                .clicked()
            {
                pin = Some(Some(device.id.clone()));
            }
            let name = if driving {
                egui::RichText::new(format!("{} (driving)", device.name)).strong()
            } else {
                egui::RichText::new(&device.name)
            };
            ui.label(name);
            if !device.state.connected {
                ui.colored_label(ui.visuals().error_fg_color, "disconnected");
            }
        });
        ui.weak(format!("{} · {}", device.id, device.detail));
        if device.kind != DeviceKind::Keyboard {
            control_mode(ui, hub, device);
        }
        // The keyboard's many key-pair axes stay folded unless asked for: the panel is
        // redrawn every frame.
        let open = device.kind != DeviceKind::Keyboard;
        egui::CollapsingHeader::new("axes and buttons")
            .id_salt(&device.id)
            .default_open(open)
            .show(ui, |ui| {
                if device.id.starts_with("hid:") {
                    ui.horizontal(|ui| {
                        let mut scale = device.deadzone_scale;
                        if ui
                            .add(egui::Slider::new(&mut scale, 0.0..=4.0).text("rest deadzone ×"))
                            .changed()
                        {
                            hub.set_deadzone_scale(&device.id, scale);
                        }
                        if ui
                            .button("Recalibrate")
                            .on_hover_text("hands off: measures the resting noise again")
                            .clicked()
                        {
                            hub.request_recalibration(&device.id);
                        }
                    });
                }
                for (axis, value) in &device.state.axes {
                    ui.horizontal(|ui| {
                        ui.add_sized([90.0, 14.0], egui::Label::new(axis.as_str()));
                        let bar = egui::ProgressBar::new((value + 1.0) / 2.0)
                            .desired_width(110.0)
                            .text(format!("{value:+.2}"));
                        ui.add(bar);
                    });
                }
                let pressed: Vec<&str> = device
                    .state
                    .buttons
                    .iter()
                    .filter(|(_, down)| **down)
                    .map(|(name, _)| name.as_str())
                    .collect();
                ui.label(if pressed.is_empty() {
                    "buttons: —".to_string()
                } else {
                    format!("buttons: {}", pressed.join(", "))
                });
            });
    }
    if devices.len() <= 1 {
        ui.weak("No gamepad or SpaceMouse found; plug one in at any time.");
    }
    if let Some(pin) = pin {
        hub.pin(pin.as_deref());
    }
}

/// The device's control mode: velocity (deflection is speed) or position (deflection is the
/// tool's offset from where it was when the mode engaged).
fn control_mode(ui: &mut egui::Ui, hub: &InputHub, device: &DeviceEntry) {
    ui.horizontal(|ui| {
        ui.label("Control");
        for mode in ControlMode::ALL {
            let hint = match mode {
                ControlMode::Velocity => "deflection sets the tool's speed; let go and it stops",
                ControlMode::Position => {
                    "deflection sets the tool's offset from where it was when this was chosen; \
                     let go and it goes back there (hold the clutch to re-centre the device)"
                }
            };
            if ui
                .selectable_label(device.mode == mode, mode.name())
                .on_hover_text(hint)
                .clicked()
            {
                hub.set_mode(&device.id, mode);
            }
        }
    });
}
