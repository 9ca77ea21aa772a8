//! The keyboard as a device: the keys held now become axes and buttons by the names the
//! keyboard mapping uses (`assets/devices/keyboard.toml`).
//!
//! Key names are egui's, lower-cased (`w`, `space`, `up`, `enter`). An axis named `a/b`
//! reads +1 while `a` is held, -1 while `b` is held, 0 with both or neither.

use std::collections::BTreeSet;

use crate::mapping::Mapping;
use crate::teleop::{DeviceState, two_button_axis};

/// The device id the keyboard is published under.
pub const KEYBOARD_ID: &str = "keyboard";

/// The keyboard's state for `mapping` with the keys in `held` down.
pub fn keyboard_state(held: &BTreeSet<String>, mapping: &Mapping) -> DeviceState {
    let mut state = DeviceState::connected();
    let down = |key: &str| held.contains(key);
    for axis in &mapping.axes {
        let value = match axis.axis.split_once('/') {
            Some((plus, minus)) => two_button_axis(down(plus), down(minus)),
            None => two_button_axis(down(&axis.axis), false),
        };
        state.axes.insert(axis.axis.clone(), value);
    }
    for button in &mapping.buttons {
        state
            .buttons
            .insert(button.button.clone(), down(&button.button));
    }
    state
}
