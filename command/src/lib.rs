//! What an operator commands, shared by everything that proposes, executes or records a
//! control step: the devices' mappings, the scripted experts, learned policies, the
//! simulation's controllers and the episode files. It holds no physics, so the input layer
//! and the policy clients use it without the simulator.
//!
//! - [`TeleopCommand`]: one control period's command (a twist in a [`CommandFrame`], a
//!   [`GripperCommand`], the base's speeds);
//! - [`Action`]: the command as episode files record it (`action[]`, `policy_action[]`,
//!   `human_action[]`), with the conversions both ways.

use serde::{Deserialize, Serialize};

/// The frame a twist command is expressed in.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::EnumString,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum CommandFrame {
    /// The robot's root link (the arm's base or the mobile base): "forward" stays forward.
    #[default]
    Base,
    /// The world frame.
    World,
    /// The tool centre point frame: rotations turn about the tool.
    Tool,
}

/// What the gripper should do this control step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperCommand {
    /// Keep the current target.
    #[default]
    Hold,
    /// Open fully.
    Open,
    /// Close with the grasp force limit until the fingers stop.
    Close,
    /// Go to this fraction of the gripper's full opening (0 closed, 1 fully open), whatever
    /// the robot's gripper width: an analog trigger's position.
    Opening(f32),
}

/// One control period's command from an operator or a policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TeleopCommand {
    /// Tool-centre-point linear velocity (m/s) in `frame`.
    pub linear: [f32; 3],
    /// Tool angular velocity (rad/s) in `frame`.
    pub angular: [f32; 3],
    /// The frame `linear` and `angular` are expressed in.
    pub frame: CommandFrame,
    /// What the gripper should do this step.
    pub gripper: GripperCommand,
    /// Base forward speed (m/s) and yaw rate (rad/s); ignored by fixed robots.
    pub base: [f32; 2],
}

impl TeleopCommand {
    /// A command that moves nothing and keeps the gripper as it is.
    pub fn idle() -> Self {
        Self::default()
    }

    /// The command as recorded: its twist and base speeds, and `gripper_width_target`, the
    /// width (m) the gripper's controller aims for under this command.
    pub fn to_action(&self, gripper_width_target: f32) -> Action {
        Action {
            linear: self.linear,
            angular: self.angular,
            gripper: gripper_width_target,
            base: self.base,
        }
    }

    /// Whether any part of the command asks for motion.
    pub fn is_moving(&self) -> bool {
        self.linear
            .iter()
            .chain(&self.angular)
            .chain(&self.base)
            .any(|v| v.abs() > 1e-6)
            || self.gripper != GripperCommand::Hold
    }
}

/// One step's command as episode files record it, in the layout
/// `[vx, vy, vz, wx, wy, wz, gripper, v, ω]` ([`Action::NAMES`]): the twist in the step's
/// command frame (m/s, rad/s), the gripper's width target (m), the base's forward speed (m/s)
/// and yaw rate (rad/s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Action {
    /// Tool-centre-point linear velocity (m/s).
    pub linear: [f32; 3],
    /// Tool angular velocity (rad/s).
    pub angular: [f32; 3],
    /// The width the gripper aims for (m; 0 closed).
    pub gripper: f32,
    /// Base forward speed (m/s) and yaw rate (rad/s).
    pub base: [f32; 2],
}

impl Action {
    /// Entries of the recorded vector.
    pub const LEN: usize = 9;

    /// The entries' names, in order (the episode format's and the policy contract's).
    pub const NAMES: [&'static str; Self::LEN] =
        ["vx", "vy", "vz", "wx", "wy", "wz", "gripper", "v", "w"];

    /// Where the gripper's width target is in the recorded vector.
    pub const GRIPPER: usize = 6;

    /// The recorded vector.
    pub fn to_array(&self) -> [f32; Self::LEN] {
        let [vx, vy, vz] = self.linear;
        let [wx, wy, wz] = self.angular;
        let [v, w] = self.base;
        [vx, vy, vz, wx, wy, wz, self.gripper, v, w]
    }

    /// The recorded vector, as episode records hold it.
    pub fn to_vec(&self) -> Vec<f32> {
        self.to_array().to_vec()
    }

    /// The action a recorded vector holds; `None` unless it has [`Action::LEN`] entries.
    pub fn from_slice(values: &[f32]) -> Option<Self> {
        let &[vx, vy, vz, wx, wy, wz, gripper, v, w] = values else {
            return None;
        };
        Some(Self {
            linear: [vx, vy, vz],
            angular: [wx, wy, wz],
            gripper,
            base: [v, w],
        })
    }

    /// Whether every entry is a finite number.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }

    /// The command that executes this action with its twist in `frame`, for a gripper that
    /// opens to `max_width` (m; `None`: the robot has no gripper, which is then held): a
    /// target at or beyond the full opening opens, at or below 0 closes, and anything
    /// between goes to that fraction of the opening. The inverse of
    /// [`TeleopCommand::to_action`] for every command a controller records.
    pub fn to_command(&self, frame: CommandFrame, max_width: Option<f32>) -> TeleopCommand {
        let gripper = match max_width {
            None => GripperCommand::Hold,
            Some(max) if self.gripper >= max => GripperCommand::Open,
            Some(_) if self.gripper <= 0.0 => GripperCommand::Close,
            Some(max) => GripperCommand::Opening(self.gripper / max),
        };
        TeleopCommand {
            linear: self.linear,
            angular: self.angular,
            frame,
            gripper,
            base: self.base,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_action_converts_to_the_recorded_vector_and_back() {
        let command = TeleopCommand {
            linear: [0.1, -0.2, 0.3],
            angular: [0.4, 0.5, -0.6],
            frame: CommandFrame::Tool,
            gripper: GripperCommand::Opening(0.25),
            base: [0.7, -0.8],
        };
        let action = command.to_action(0.02);
        let vector = action.to_vec();
        assert_eq!(vector, [0.1, -0.2, 0.3, 0.4, 0.5, -0.6, 0.02, 0.7, -0.8]);
        assert_eq!(vector[Action::GRIPPER], 0.02);
        let back = Action::from_slice(&vector).expect("nine entries");
        assert_eq!(back, action);
        assert_eq!(back.to_command(CommandFrame::Tool, Some(0.08)), command);
        assert_eq!(Action::from_slice(&vector[..8]), None);
    }

    #[test]
    fn the_gripper_target_becomes_open_close_or_a_fraction() {
        let at = |gripper| Action {
            gripper,
            ..Action::default()
        };
        let command = |a: Action, max| a.to_command(CommandFrame::Base, max).gripper;
        assert_eq!(command(at(0.08), Some(0.08)), GripperCommand::Open);
        assert_eq!(command(at(0.0), Some(0.08)), GripperCommand::Close);
        assert_eq!(command(at(0.04), Some(0.08)), GripperCommand::Opening(0.5));
        assert_eq!(command(at(0.04), None), GripperCommand::Hold);
        assert!(!at(f32::NAN).is_finite());
    }
}
