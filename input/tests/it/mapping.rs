//! The input layer on synthetic device states: shaping, deadman, toggles, disconnects, and
//! the shipped mapping files.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::PathBuf;

use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};
use tandem_input::mapping::{AxisMapping, AxisTarget, ControlMode, Mapping, shape};
use tandem_input::teleop::{DeviceState, ModeAction, Teleop};

fn axis(deadzone: f32, expo: f32, gain: f32, invert: bool) -> AxisMapping {
    AxisMapping {
        axis: "x".into(),
        target: AxisTarget::LinearX,
        gain,
        deadzone,
        expo,
        invert,
    }
}

#[test]
fn shaping_applies_deadzone_expo_gain_and_inversion() {
    let plain = axis(0.0, 0.0, 1.0, false);
    assert_eq!(shape(0.5, &plain), 0.5);
    assert_eq!(shape(2.0, &plain), 1.0, "clamped to full deflection");
    assert_eq!(
        shape(f32::NAN, &plain),
        0.0,
        "a broken reading moves nothing"
    );
    let dz = axis(0.2, 0.0, 1.0, false);
    assert_eq!(shape(0.19, &dz), 0.0);
    assert_eq!(shape(-0.2, &dz), 0.0);
    assert!(
        (shape(0.6, &dz) - 0.5).abs() < 1e-6,
        "rescaled after the deadzone"
    );
    assert_eq!(
        shape(1.0, &dz),
        1.0,
        "full deflection still reaches full output"
    );
    let cubic = axis(0.0, 1.0, 1.0, false);
    assert!((shape(0.5, &cubic) - 0.125).abs() < 1e-6);
    assert!(
        (shape(-0.5, &cubic) + 0.125).abs() < 1e-6,
        "expo keeps the sign"
    );
    let inverted = axis(0.0, 0.0, 0.5, true);
    assert!((shape(0.8, &inverted) + 0.4).abs() < 1e-6);
}

fn gamepad() -> Mapping {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/devices/gamepad.toml");
    Mapping::load(&path).expect("the shipped gamepad mapping loads")
}

fn with(axes: &[(&str, f32)], buttons: &[&str]) -> DeviceState {
    let mut s = DeviceState::connected();
    for (a, v) in axes {
        s.axes.insert(a.to_string(), *v);
    }
    for b in buttons {
        s.buttons.insert(b.to_string(), true);
    }
    s
}

#[test]
fn nothing_moves_without_the_deadman_and_the_stick_moves_the_tool_with_it() {
    let mut teleop = Teleop::new(gamepad());
    let released = teleop.update(&with(&[("left_stick_y", 1.0)], &[]));
    assert_eq!(released.command.linear, [0.0; 3]);
    assert_eq!(released.held, Some("deadman released"));
    let held = teleop.update(&with(&[("left_stick_y", 1.0)], &["left_bumper"]));
    assert!(
        (held.command.linear[0] - 0.25).abs() < 1e-6,
        "{:?}",
        held.command
    );
    assert_eq!(held.held, None);
    let stick_left = teleop.update(&with(&[("left_stick_x", -1.0)], &["left_bumper"]));
    assert!(
        stick_left.command.linear[1] > 0.2,
        "inverted axis: stick left is +y"
    );
    let mut no_deadman = gamepad();
    no_deadman.require_deadman = false;
    let free = Teleop::new(no_deadman).update(&with(&[("left_stick_y", 1.0)], &[]));
    assert!(
        free.command.linear[0] > 0.2,
        "the deadman can be configured off"
    );
}

#[test]
fn buttons_act_once_per_press() {
    let mut teleop = Teleop::new(gamepad());
    let no_deadman = teleop.update(&with(&[], &["south"]));
    assert_eq!(
        no_deadman.command.gripper,
        GripperCommand::Hold,
        "the gripper needs the deadman too"
    );
    assert!(!teleop.gripper_closed());
    teleop.update(&with(&[], &["left_bumper"]));
    let press = teleop.update(&with(&[], &["south", "left_bumper"]));
    assert_eq!(press.command.gripper, GripperCommand::Close);
    let still_held = teleop.update(&with(&[], &["south", "left_bumper"]));
    assert_eq!(
        still_held.command.gripper,
        GripperCommand::Hold,
        "no repeat while held"
    );
    teleop.update(&with(&[], &["left_bumper"]));
    let again = teleop.update(&with(&[], &["south", "left_bumper"]));
    assert_eq!(
        again.command.gripper,
        GripperCommand::Open,
        "the toggle opens next"
    );
    let frame = teleop.update(&with(&[], &["north"]));
    assert_eq!(frame.actions, vec![ModeAction::Frame(CommandFrame::World)]);
    assert_eq!(teleop.frame(), CommandFrame::World);
    let record = teleop.update(&with(&[], &["start"]));
    assert_eq!(record.actions, vec![ModeAction::Record]);
}

#[test]
fn a_disconnect_mid_motion_gives_a_still_command_at_once() {
    let mut teleop = Teleop::new(gamepad());
    let moving = teleop.update(&with(
        &[("left_stick_y", 0.8), ("right_stick_x", 0.5)],
        &["left_bumper"],
    ));
    assert!(moving.command.is_moving());
    let gone = teleop.update(&DeviceState::default());
    assert!(!gone.command.is_moving());
    assert_eq!(
        gone.command,
        TeleopCommand {
            frame: teleop.frame(),
            ..TeleopCommand::idle()
        }
    );
    assert_eq!(gone.held, Some("device disconnected"));
}

#[test]
fn every_shipped_mapping_loads_and_a_bad_one_names_its_file_and_problem() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/devices");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).expect("assets/devices") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            Mapping::load(&path).unwrap_or_else(|e| panic!("{e}"));
            count += 1;
        }
    }
    assert!(count >= 2);
    let bad = tempfile::tempdir().expect("tempdir");
    for (name, text, problem) in [
        (
            "dz.toml",
            "name = \"x\"\n[[axes]]\naxis = \"a\"\ntarget = \"linear_x\"\ndeadzone = 1.5\n",
            "deadzone",
        ),
        (
            "target.toml",
            "name = \"x\"\n[[axes]]\naxis = \"a\"\ntarget = \"warp\"\n",
            "warp",
        ),
        (
            "deadman.toml",
            "name = \"x\"\nrequire_deadman = true\n",
            "deadman",
        ),
        ("syntax.toml", "name = ", "expected"),
    ] {
        let path = bad.path().join(name);
        std::fs::write(&path, text).expect("write");
        let error = Mapping::load(&path).expect_err("refused").to_string();
        assert!(error.contains(name) && error.contains(problem), "{error}");
    }
}

#[test]
fn the_shipped_mappings_name_only_inputs_their_devices_have() {
    let pad = gamepad();
    let unknown: Vec<&str> = pad
        .input_names()
        .filter(|n| !tandem_input::gamepad::is_input_name(n))
        .collect();
    assert_eq!(unknown, Vec::<&str>::new());
    let mouse_path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/devices/spacemouse.toml");
    let mouse = Mapping::load(&mouse_path).expect("the SpaceMouse mapping loads");
    let unknown: Vec<&str> = mouse
        .input_names()
        .filter(|n| !tandem_input::spacemouse::is_input_name(n))
        .collect();
    assert_eq!(unknown, Vec::<&str>::new());
    // A misspelt name is caught.
    assert!(!tandem_input::gamepad::is_input_name("left_bumber"));
    assert!(!tandem_input::spacemouse::is_input_name("button32"));
    assert!(!tandem_input::spacemouse::is_input_name("button01"));
    assert!(tandem_input::spacemouse::is_input_name("button1"));
}

#[test]
fn position_mode_gives_the_offset_at_the_reach_and_a_held_clutch_and_refuses_a_bad_reach() {
    let mut mapping = gamepad();
    assert_eq!(mapping.mode, ControlMode::Velocity, "the shipped default");
    mapping.mode = ControlMode::Position;
    let reach = mapping.reach;
    let mut teleop = Teleop::new(mapping);
    let mut state = DeviceState::connected();
    state.buttons.insert("left_bumper".into(), true);
    state.axes.insert("left_stick_y".into(), 1.0);
    let mapped = teleop.update(&state);
    let offset = mapped.offset.expect("position control gives an offset");
    assert!(
        (offset.linear[0].abs() - reach.linear).abs() < 1e-6,
        "{offset:?}"
    );
    assert_eq!(mapped.command.linear, [0.0; 3], "no twist of its own");
    assert!(!offset.clutch);
    state.buttons.insert("east".into(), true);
    assert!(teleop.update(&state).offset.expect("offset").clutch);
    assert!(
        teleop.update(&state).offset.expect("offset").clutch,
        "held, not pressed"
    );
    // The deadman released: held still, no offset, so the anchor goes.
    state.buttons.insert("left_bumper".into(), false);
    assert_eq!(teleop.update(&state).offset, None);
    // Back to velocity control: the speed at full deflection, no offset.
    teleop.set_mode(ControlMode::Velocity);
    state.buttons.insert("left_bumper".into(), true);
    let mapped = teleop.update(&state);
    assert_eq!(mapped.offset, None);
    assert!(mapped.command.linear[0].abs() > 0.0);

    let text = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/devices/gamepad.toml"),
    )
    .expect("read");
    let position = Mapping::parse(&text.replace("mode = \"velocity\"", "mode = \"position\""))
        .expect("position mode parses");
    assert_eq!(position.mode, ControlMode::Position);
    let far = text.replace("linear = 0.15", "linear = 40");
    let error = Mapping::parse(&far).expect_err("a 40 m reach").to_string();
    assert!(error.contains("reach"), "{error}");
}
