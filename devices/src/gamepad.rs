//! Gamepads through gilrs (SDL's mapping database): sticks, triggers and buttons under the
//! names the gamepad mapping uses; hot-plug and disconnection reported to the hub.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use gilrs::{Axis, Button, EventType, Gilrs};

use tandem_input::gamepad;
use tandem_input::hub::{DeviceKind, InputHub};
use tandem_input::teleop::DeviceState;

/// gilrs's axis for each of the sticks' mapping names ([`gamepad::AXES`], in order).
const AXES: [Axis; 4] = [
    Axis::LeftStickX,
    Axis::LeftStickY,
    Axis::RightStickX,
    Axis::RightStickY,
];

/// gilrs's button for each analog trigger's mapping name ([`gamepad::TRIGGERS`]).
const TRIGGERS: [Button; 2] = [Button::LeftTrigger2, Button::RightTrigger2];

/// gilrs's button for each button's mapping name ([`gamepad::BUTTONS`]).
const BUTTONS: [Button; 15] = [
    Button::South,
    Button::East,
    Button::North,
    Button::West,
    Button::LeftTrigger,
    Button::RightTrigger,
    Button::Select,
    Button::Start,
    Button::Mode,
    Button::LeftThumb,
    Button::RightThumb,
    Button::DPadUp,
    Button::DPadDown,
    Button::DPadLeft,
    Button::DPadRight,
];

/// The hub id of a gamepad.
pub fn device_id(id: gilrs::GamepadId) -> String {
    format!("gamepad:{id}")
}

/// Reads every gamepad into `hub` until `stop` is set.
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
            for (name, axis) in gamepad::AXES.into_iter().zip(AXES) {
                state.axes.insert(name.into(), pad.value(axis));
            }
            for (name, button) in gamepad::TRIGGERS.into_iter().zip(TRIGGERS) {
                let value = pad.button_data(button).map(|d| d.value()).unwrap_or(0.0);
                state.axes.insert(name.into(), value);
            }
            for (name, button) in gamepad::BUTTONS.into_iter().zip(BUTTONS) {
                state.buttons.insert(name.into(), pad.is_pressed(button));
            }
            gamepad::add_dpad_axes(&mut state);
            hub.publish(&device_id(id), DeviceKind::Gamepad, pad.name(), state);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
