//! Gamepads through gilrs (SDL's mapping database): sticks, triggers and buttons under the
//! names the gamepad mapping uses; hot-plug and disconnection reported to the hub.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use gilrs::{Axis, Button, EventType, Gilrs};

use crate::hub::{DeviceKind, InputHub};
use crate::teleop::{DeviceState, two_button_axis};

/// Axes by mapping name.
pub const AXES: [(&str, Axis); 4] = [
    ("left_stick_x", Axis::LeftStickX),
    ("left_stick_y", Axis::LeftStickY),
    ("right_stick_x", Axis::RightStickX),
    ("right_stick_y", Axis::RightStickY),
];

/// Analog triggers (0 released … 1 pressed) by mapping name.
pub const TRIGGERS: [(&str, Button); 2] = [
    ("left_trigger", Button::LeftTrigger2),
    ("right_trigger", Button::RightTrigger2),
];

/// Buttons by mapping name.
pub const BUTTONS: [(&str, Button); 15] = [
    ("south", Button::South),
    ("east", Button::East),
    ("north", Button::North),
    ("west", Button::West),
    ("left_bumper", Button::LeftTrigger),
    ("right_bumper", Button::RightTrigger),
    ("select", Button::Select),
    ("start", Button::Start),
    ("mode", Button::Mode),
    ("left_thumb", Button::LeftThumb),
    ("right_thumb", Button::RightThumb),
    ("dpad_up", Button::DPadUp),
    ("dpad_down", Button::DPadDown),
    ("dpad_left", Button::DPadLeft),
    ("dpad_right", Button::DPadRight),
];

/// Whether a gamepad mapping can read `name`: a stick, trigger, button or D-pad axis.
pub fn is_input_name(name: &str) -> bool {
    AXES.iter().any(|(n, _)| *n == name)
        || TRIGGERS.iter().any(|(n, _)| *n == name)
        || BUTTONS.iter().any(|(n, _)| *n == name)
        || matches!(name, "dpad_x" | "dpad_y")
}

/// The D-pad as two axes for mappings that drive with it (the mobile base, by default):
/// `dpad_y` is +1 with up held and -1 with down, `dpad_x` +1 with right and -1 with left.
pub(crate) fn add_dpad_axes(state: &mut DeviceState) {
    let y = two_button_axis(state.pressed("dpad_up"), state.pressed("dpad_down"));
    let x = two_button_axis(state.pressed("dpad_right"), state.pressed("dpad_left"));
    state.axes.insert("dpad_y".into(), y);
    state.axes.insert("dpad_x".into(), x);
}

/// The hub id of a gamepad.
pub fn device_id(id: gilrs::GamepadId) -> String {
    format!("gamepad:{id}")
}

pub(crate) fn run(hub: &InputHub, stop: &AtomicBool) {
    let mut gilrs = match Gilrs::new() {
        Ok(gilrs) => gilrs,
        Err(gilrs::Error::NotImplemented(gilrs)) => {
            hub.report_problem("gamepads are not supported on this platform".into());
            gilrs
        }
        Err(e) => {
            hub.report_problem(format!("gamepads unavailable: {e}"));
            return;
        }
    };
    while !stop.load(Ordering::Relaxed) {
        // Drain events (they update gilrs's state); note disconnections.
        // Drain what has arrived without waiting, so a pad streaming events cannot keep its
        // state from being published.
        while let Some(event) = gilrs.next_event() {
            if let EventType::Disconnected = event.event {
                hub.disconnect(&device_id(event.id));
            }
        }
        for (id, pad) in gilrs.gamepads() {
            let mut state = DeviceState::connected();
            for (name, axis) in AXES {
                state.axes.insert(name.into(), pad.value(axis));
            }
            for (name, button) in TRIGGERS {
                let value = pad.button_data(button).map(|d| d.value()).unwrap_or(0.0);
                state.axes.insert(name.into(), value);
            }
            for (name, button) in BUTTONS {
                state.buttons.insert(name.into(), pad.is_pressed(button));
            }
            add_dpad_axes(&mut state);
            hub.publish(&device_id(id), DeviceKind::Gamepad, pad.name(), state);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dpad_reads_as_two_axes() {
        let mut state = DeviceState::connected();
        state.buttons.insert("dpad_up".into(), true);
        state.buttons.insert("dpad_left".into(), true);
        add_dpad_axes(&mut state);
        assert_eq!(state.axes["dpad_y"], 1.0);
        assert_eq!(state.axes["dpad_x"], -1.0);
        state.buttons.insert("dpad_down".into(), true);
        state.buttons.insert("dpad_right".into(), true);
        add_dpad_axes(&mut state);
        assert_eq!((state.axes["dpad_y"], state.axes["dpad_x"]), (0.0, 0.0));
    }
}
