//! The input hub: the device that moves drives, a pinned one keeps driving, every device's
//! record button reaches the session, and a device that disconnects mid-motion gives a
//! still command at the very next control step.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::collections::BTreeSet;

use tandem_input::hub::{DeviceKind, HubTeleop, InputHub, Mappings};
use tandem_input::keyboard::{KEYBOARD_ID, keyboard_state};
use tandem_input::mapping::Mapping;
use tandem_input::teleop::{DeviceState, ModeAction};
/// The repository's `assets/` folder, where the shipped mappings are.
fn assets_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets"))
}

fn mappings() -> Mappings {
    let load = |file: &str| {
        Mapping::load(&assets_dir().join("devices").join(file)).expect("shipped mapping loads")
    };
    Mappings {
        keyboard: load("keyboard.toml"),
        gamepad: load("gamepad.toml"),
        spacemouse: load("spacemouse.toml"),
    }
}

fn keys(held: &[&str]) -> BTreeSet<String> {
    held.iter().map(|k| k.to_string()).collect()
}

/// Publishes the keyboard with exactly these keys held.
fn press_keys(hub: &InputHub, held: &[&str]) {
    let state = keyboard_state(&keys(held), &hub.mappings().keyboard);
    hub.publish(KEYBOARD_ID, DeviceKind::Keyboard, "Keyboard", state);
}

/// A gamepad with the deadman held and the left stick pushed forward.
fn gamepad_pushing() -> DeviceState {
    let mut state = DeviceState::connected();
    state.axes.insert("left_stick_y".into(), 0.9);
    state.buttons.insert("left_bumper".into(), true);
    state
}

#[test]
fn the_device_that_moves_drives_unless_one_is_pinned() {
    let hub = InputHub::new(mappings());
    let keyboard = hub.mappings().keyboard.clone();
    press_keys(&hub, &[]);
    let mut teleop = HubTeleop::new(hub.clone());
    assert_eq!(
        teleop.update().device.map(|d| d.0).as_deref(),
        Some(KEYBOARD_ID)
    );

    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", gamepad_pushing());
    let input = teleop.update();
    assert_eq!(input.device.map(|d| d.0).as_deref(), Some("gamepad:0"));
    assert!(
        input.mapped.command.linear[0] > 0.1,
        "{:?}",
        input.mapped.command
    );

    // Pinned to the keyboard: the gamepad's motion no longer drives.
    hub.pin(Some(KEYBOARD_ID));
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", gamepad_pushing());
    let input = teleop.update();
    assert_eq!(input.device.map(|d| d.0).as_deref(), Some(KEYBOARD_ID));
    assert_eq!(input.mapped.command.linear, [0.0; 3]);

    // The keyboard's W drives forward at the keyboard's speed.
    press_keys(&hub, &["w"]);
    let input = teleop.update();
    assert!((input.mapped.command.linear[0] - keyboard.limits.linear).abs() < 1e-6);
}

#[test]
fn record_and_reset_buttons_of_any_device_reach_the_session() {
    let hub = InputHub::new(mappings());
    press_keys(&hub, &[]);
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", gamepad_pushing());
    let mut teleop = HubTeleop::new(hub.clone());
    teleop.update();
    // The gamepad drives; Enter on the keyboard still toggles recording.
    press_keys(&hub, &["enter"]);
    let input = teleop.update();
    assert_eq!(input.device.map(|d| d.1), Some(DeviceKind::Gamepad));
    assert!(
        input.mapped.actions.contains(&ModeAction::Record),
        "{:?}",
        input.mapped.actions
    );
    // Held, it does not repeat.
    assert!(!teleop.update().mapped.actions.contains(&ModeAction::Record));
}

#[test]
fn a_gamepad_disconnected_mid_motion_gives_a_still_command_at_the_next_step() {
    let hub = InputHub::new(mappings());
    let mut teleop = HubTeleop::new(hub.clone());
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", gamepad_pushing());
    let moving = teleop.update();
    assert!(moving.mapped.command.is_moving());
    assert_eq!(moving.mapped.held, None);

    hub.disconnect("gamepad:0");
    let still = teleop.update();
    assert!(
        !still.mapped.command.is_moving(),
        "{:?}",
        still.mapped.command
    );
    assert_eq!(still.mapped.held, Some("device disconnected"));
    assert!(
        still.disconnected,
        "the session is told to pause the episode"
    );

    // Reconnected (same id) and moved again: it drives again.
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", gamepad_pushing());
    let back = teleop.update();
    assert!(back.mapped.command.is_moving() && !back.disconnected);
}

#[test]
fn keyboard_keys_become_signed_axes_and_buttons() {
    let keyboard = mappings().keyboard;
    let state = keyboard_state(&keys(&["s", "a", "q", "space"]), &keyboard);
    assert_eq!(state.axes["w/s"], -1.0);
    assert_eq!(state.axes["a/d"], 1.0);
    assert_eq!(state.axes["e/q"], -1.0);
    assert_eq!(state.axes["i/k"], 0.0);
    assert!(state.buttons["space"]);
    assert!(!state.buttons["enter"]);
    // Both keys of a pair cancel.
    let both = keyboard_state(&keys(&["w", "s"]), &keyboard);
    assert_eq!(both.axes["w/s"], 0.0);
}

#[test]
fn a_tap_between_two_reads_still_counts_once() {
    let hub = InputHub::new(mappings());
    let mut teleop = HubTeleop::new(hub.clone());
    let mut pad = DeviceState::connected();
    pad.buttons.insert("start".into(), false);
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", pad.clone());
    teleop.update();
    // Start pressed and released between two control steps.
    pad.buttons.insert("start".into(), true);
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", pad.clone());
    pad.buttons.insert("start".into(), false);
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", pad.clone());
    let records = |input: &tandem_input::hub::HubInput| {
        input
            .mapped
            .actions
            .iter()
            .filter(|a| **a == ModeAction::Record)
            .count()
    };
    assert_eq!(records(&teleop.update()), 1, "the tap is seen");
    assert_eq!(records(&teleop.update()), 0, "and only once");
}

#[test]
fn the_gripper_toggle_is_shared_when_another_device_takes_over() {
    let hub = InputHub::new(mappings());
    let mut teleop = HubTeleop::new(hub.clone());
    // Space on the keyboard closes the gripper.
    press_keys(&hub, &["space"]);
    let closed = teleop.update();
    assert_eq!(
        closed.mapped.command.gripper,
        tandem_command::GripperCommand::Close
    );
    press_keys(&hub, &[]);
    teleop.update();
    // The gamepad takes over; its first toggle opens the gripper (one press, not two).
    let mut pad = gamepad_pushing();
    pad.buttons.insert("south".into(), true);
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", pad);
    let opened = teleop.update();
    assert_eq!(opened.device.map(|d| d.1), Some(DeviceKind::Gamepad));
    assert_eq!(
        opened.mapped.command.gripper,
        tandem_command::GripperCommand::Open
    );
}

#[test]
fn a_pad_moved_without_its_deadman_does_not_take_over() {
    let hub = InputHub::new(mappings());
    press_keys(&hub, &["w"]);
    let mut teleop = HubTeleop::new(hub.clone());
    let mut drifting = gamepad_pushing();
    drifting.buttons.insert("left_bumper".into(), false);
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", drifting);
    let input = teleop.update();
    assert_eq!(input.device.map(|d| d.0).as_deref(), Some(KEYBOARD_ID));
    assert!(
        input.mapped.command.linear[0] > 0.1,
        "the keyboard still drives"
    );
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", gamepad_pushing());
    let input = teleop.update();
    assert_eq!(input.device.map(|d| d.0).as_deref(), Some("gamepad:0"));
}

#[test]
fn the_arrow_keys_and_the_dpad_drive_the_mobile_base() {
    let hub = InputHub::new(mappings());
    press_keys(&hub, &["up", "left"]);
    let mut teleop = HubTeleop::new(hub.clone());
    let [forward, yaw] = teleop.update().mapped.command.base;
    assert!(
        forward > 0.1 && yaw > 0.1,
        "up drives forward, left turns left: {forward} {yaw}"
    );

    let mut pad = DeviceState::connected();
    pad.buttons.insert("left_bumper".into(), true);
    pad.axes.insert("dpad_y".into(), -1.0);
    pad.axes.insert("dpad_x".into(), 1.0);
    hub.publish("gamepad:0", DeviceKind::Gamepad, "Pad", pad);
    let [forward, yaw] = teleop.update().mapped.command.base;
    assert!(
        forward < -0.1 && yaw < -0.1,
        "down backs up, right turns right: {forward} {yaw}"
    );
}

#[test]
fn a_pinned_spacemouse_plugged_back_in_at_another_path_drives_again() {
    let hub = InputHub::new(mappings());
    let mut pushing = DeviceState::connected();
    pushing.axes.insert("tx".into(), 0.5);
    hub.publish(
        "hid:/dev/hidraw3",
        DeviceKind::SpaceMouse,
        "SpaceMouse",
        pushing.clone(),
    );
    hub.pin(Some("hid:/dev/hidraw3"));
    hub.disconnect("hid:/dev/hidraw3");
    let mut teleop = HubTeleop::new(hub.clone());
    assert!(teleop.update().disconnected, "unplugged: the robot holds");

    hub.publish(
        "hid:/dev/hidraw4",
        DeviceKind::SpaceMouse,
        "SpaceMouse",
        pushing,
    );
    hub.plugged_in("hid:/dev/hidraw4", DeviceKind::SpaceMouse);
    let (entries, active, pinned) = hub.snapshot();
    assert_eq!(
        entries.iter().filter(|e| e.id.starts_with("hid:")).count(),
        1
    );
    assert_eq!(active.as_deref(), Some("hid:/dev/hidraw4"));
    assert!(pinned, "still pinned, now to the puck plugged back in");
    let input = teleop.update();
    assert!(!input.disconnected && input.mapped.command.is_moving());
}
