//! The one input layer every device feeds: a device's current state, through its
//! [`Mapping`], becomes the control step's [`TeleopCommand`] plus the mode actions its buttons
//! asked for. A disconnected device, or a released deadman, gives a command that holds still.

use std::collections::BTreeMap;

use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};

use crate::mapping::{AxisTarget, ButtonRole, ControlMode, Mapping, shape};

/// What a device reports at one moment: normalised axes in [-1, 1] and buttons, by name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeviceState {
    /// Whether the device is connected (a disconnected one holds the robot still).
    pub connected: bool,
    /// Normalised axes in [-1, 1], by name.
    pub axes: BTreeMap<String, f32>,
    /// Buttons by name (`true` = held).
    pub buttons: BTreeMap<String, bool>,
}

impl DeviceState {
    /// A connected device at rest.
    pub fn connected() -> Self {
        Self {
            connected: true,
            ..Self::default()
        }
    }

    /// Whether `button` is held (a button the device does not report is not).
    pub fn pressed(&self, button: &str) -> bool {
        self.buttons.get(button).copied().unwrap_or(false)
    }
}

/// An axis made of two buttons (or keys): +1 with `plus` held, -1 with `minus`, 0 with both
/// or neither.
pub fn two_button_axis(plus: bool, minus: bool) -> f32 {
    f32::from(u8::from(plus)) - f32::from(u8::from(minus))
}

/// A one-shot action a button press asked for (acted on by the session, not the robot).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeAction {
    /// The command frame changed to this one.
    Frame(CommandFrame),
    /// Start or stop recording.
    Record,
    /// Reset the task.
    Reset,
    /// The protocol's next phase.
    NextPhase,
    /// The takeover button was pressed.
    Takeover,
}

/// Position control's input of one control step: where the deflection puts the tool
/// relative to its anchor (the operator turns it into the twist that gets it there).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ToolOffset {
    /// Translation from the anchor (m), in `frame`.
    pub linear: [f32; 3],
    /// Rotation from the anchor (rad, as a rotation vector), in `frame`.
    pub angular: [f32; 3],
    /// The frame the offset is expressed in.
    pub frame: CommandFrame,
    /// The clutch is held: the tool holds still and its pose becomes the anchor of the
    /// deflection, so the device can come back to centre without moving it.
    pub clutch: bool,
}

/// The mapped command of one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct MappedInput {
    /// The command for the robot (in position control its twist is zero: `offset` says
    /// where the tool should be).
    pub command: TeleopCommand,
    /// Position control's offset from the anchor; `None` in velocity control and whenever
    /// the robot is held (deadman released, device gone), which lets go of the anchor.
    pub offset: Option<ToolOffset>,
    /// Mode actions the buttons asked for.
    pub actions: Vec<ModeAction>,
    /// Why the robot is held still, if it is (shown in the HUD).
    pub held: Option<&'static str>,
    /// The takeover button is held (for protocols where holding it means the human drives).
    pub takeover_held: bool,
}

/// Turns successive device states into commands (keeps the toggles and the frame).
#[derive(Clone, Debug)]
pub struct Teleop {
    mapping: Mapping,
    mode: ControlMode,
    frame: CommandFrame,
    gripper_closed: bool,
    previous: BTreeMap<String, bool>,
}

impl Teleop {
    /// A teleop layer for `mapping`, in the default command frame with the gripper toggle open.
    pub fn new(mapping: Mapping) -> Self {
        Self {
            mode: mapping.mode,
            mapping,
            frame: CommandFrame::default(),
            gripper_closed: false,
            previous: BTreeMap::new(),
        }
    }

    /// The mapping in use.
    pub fn mapping(&self) -> &Mapping {
        &self.mapping
    }

    /// How the deflection drives the tool now (the mapping's mode unless changed).
    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// Drives the tool by velocity or by position from now on.
    pub fn set_mode(&mut self, mode: ControlMode) {
        self.mode = mode;
    }

    /// Whether the gripper toggle is in its closed state.
    pub fn gripper_closed(&self) -> bool {
        self.gripper_closed
    }

    /// Sets the toggle's state (the hub shares one toggle between devices).
    pub fn set_gripper_closed(&mut self, closed: bool) {
        self.gripper_closed = closed;
    }

    /// The current command frame.
    pub fn frame(&self) -> CommandFrame {
        self.frame
    }

    /// The command for this control step.
    pub fn update(&mut self, state: &DeviceState) -> MappedInput {
        if !state.connected {
            self.previous.clear();
            return MappedInput {
                command: self.still(),
                offset: None,
                actions: Vec::new(),
                held: Some("device disconnected"),
                takeover_held: false,
            };
        }
        let mut actions = Vec::new();
        let mut gripper = GripperCommand::Hold;
        let mut clutch = false;
        let deadman = self
            .mapping
            .buttons
            .iter()
            .any(|b| b.role == ButtonRole::Deadman && state.pressed(&b.button));
        // The gripper is the robot moving too: with a deadman required, it needs the deadman.
        let may_move = deadman || !self.mapping.require_deadman;
        for b in &self.mapping.buttons {
            let now = state.pressed(&b.button);
            let before = self.previous.get(&b.button).copied().unwrap_or(false);
            let pressed = now && !before;
            let grips = pressed && may_move;
            match b.role {
                ButtonRole::GripperToggle if grips => {
                    self.gripper_closed = !self.gripper_closed;
                    gripper = if self.gripper_closed {
                        GripperCommand::Close
                    } else {
                        GripperCommand::Open
                    };
                }
                ButtonRole::GripperOpen if grips => {
                    self.gripper_closed = false;
                    gripper = GripperCommand::Open;
                }
                ButtonRole::GripperClose if grips => {
                    self.gripper_closed = true;
                    gripper = GripperCommand::Close;
                }
                ButtonRole::NextFrame if pressed => {
                    self.frame = match self.frame {
                        CommandFrame::Base => CommandFrame::World,
                        CommandFrame::World => CommandFrame::Tool,
                        CommandFrame::Tool => CommandFrame::Base,
                    };
                    actions.push(ModeAction::Frame(self.frame));
                }
                ButtonRole::Record if pressed => actions.push(ModeAction::Record),
                ButtonRole::Reset if pressed => actions.push(ModeAction::Reset),
                ButtonRole::NextPhase if pressed => actions.push(ModeAction::NextPhase),
                ButtonRole::Takeover if pressed => actions.push(ModeAction::Takeover),
                ButtonRole::Clutch if now => clutch = true,
                _ => {}
            }
        }
        self.previous = self
            .mapping
            .buttons
            .iter()
            .map(|b| (b.button.clone(), state.pressed(&b.button)))
            .collect();
        let takeover_held = self
            .mapping
            .buttons
            .iter()
            .any(|b| b.role == ButtonRole::Takeover && state.pressed(&b.button));
        if !may_move {
            return MappedInput {
                command: self.still(),
                offset: None,
                actions,
                held: Some("deadman released"),
                takeover_held,
            };
        }
        let limits = self.mapping.limits;
        // Full deflection is the top speed in velocity control, the reach in position
        // control (where the twist is then the operator's to compute).
        let (linear, angular) = match self.mode {
            ControlMode::Velocity => (limits.linear, limits.angular),
            ControlMode::Position => (self.mapping.reach.linear, self.mapping.reach.angular),
        };
        let mut command = TeleopCommand {
            gripper,
            ..self.still()
        };
        for axis in &self.mapping.axes {
            let value = state.axes.get(&axis.axis).copied().unwrap_or(0.0);
            let v = shape(value, axis);
            match axis.target {
                AxisTarget::LinearX => command.linear[0] += v * linear,
                AxisTarget::LinearY => command.linear[1] += v * linear,
                AxisTarget::LinearZ => command.linear[2] += v * linear,
                AxisTarget::AngularX => command.angular[0] += v * angular,
                AxisTarget::AngularY => command.angular[1] += v * angular,
                AxisTarget::AngularZ => command.angular[2] += v * angular,
                AxisTarget::BaseForward => command.base[0] += v * limits.base_forward,
                AxisTarget::BaseYaw => command.base[1] += v * limits.base_yaw,
                AxisTarget::GripperWidth if value.is_finite() => {
                    // -1 closed … +1 open, as a fraction of the robot's full opening.
                    command.gripper = GripperCommand::Opening((v.clamp(-1.0, 1.0) + 1.0) / 2.0);
                }
                AxisTarget::GripperWidth => {}
            }
        }
        let offset = (self.mode == ControlMode::Position).then(|| ToolOffset {
            linear: std::mem::take(&mut command.linear),
            angular: std::mem::take(&mut command.angular),
            frame: command.frame,
            clutch,
        });
        MappedInput {
            command,
            offset,
            actions,
            held: None,
            takeover_held,
        }
    }

    /// A command that moves nothing, in the current frame.
    fn still(&self) -> TeleopCommand {
        TeleopCommand {
            frame: self.frame,
            ..TeleopCommand::idle()
        }
    }
}
