//! A gamepad as the mappings see it: the names of its sticks, triggers and buttons (SDL's
//! layout), and the D-pad read as two axes. The reader that fills these from a real pad is
//! `tandem-devices` (gilrs).

use crate::teleop::{DeviceState, two_button_axis};

/// The sticks' axes, by mapping name (−1 … 1).
pub const AXES: [&str; 4] = [
    "left_stick_x",
    "left_stick_y",
    "right_stick_x",
    "right_stick_y",
];

/// The analog triggers, by mapping name (0 released … 1 pressed).
pub const TRIGGERS: [&str; 2] = ["left_trigger", "right_trigger"];

/// The buttons, by mapping name.
pub const BUTTONS: [&str; 15] = [
    "south",
    "east",
    "north",
    "west",
    "left_bumper",
    "right_bumper",
    "select",
    "start",
    "mode",
    "left_thumb",
    "right_thumb",
    "dpad_up",
    "dpad_down",
    "dpad_left",
    "dpad_right",
];

/// Whether a gamepad mapping can read `name`: a stick, trigger, button or D-pad axis.
pub fn is_input_name(name: &str) -> bool {
    AXES.contains(&name)
        || TRIGGERS.contains(&name)
        || BUTTONS.contains(&name)
        || matches!(name, "dpad_x" | "dpad_y")
}

/// The D-pad as two axes for mappings that drive with it (the mobile base, by default):
/// `dpad_y` is +1 with up held and -1 with down, `dpad_x` +1 with right and -1 with left.
pub fn add_dpad_axes(state: &mut DeviceState) {
    let y = two_button_axis(state.pressed("dpad_up"), state.pressed("dpad_down"));
    let x = two_button_axis(state.pressed("dpad_right"), state.pressed("dpad_left"));
    state.axes.insert("dpad_y".into(), y);
    state.axes.insert("dpad_x".into(), x);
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
