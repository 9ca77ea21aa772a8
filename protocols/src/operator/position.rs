//! Position control for a person at the devices (seed 003: position vs velocity control):
//! the device's deflection says where the tool should be relative to an anchor, the tool's
//! pose taken when the mode engages, and each step commands the twist that takes the tool
//! there. So the file records twists as in velocity control, and a spring-centred SpaceMouse
//! let go brings the tool back to its anchor. To reach farther, hold the clutch: the tool
//! holds still while the device comes back to centre, and moves on from there once the clutch
//! is let go.

use tandem_command::{CommandFrame, TeleopCommand};
use tandem_input::mapping::Limits;
use tandem_input::teleop::ToolOffset;
use tandem_sim::env::Env;
use tandem_sim::{Pose, Rotation, Vector};

/// How long the tool takes to close most of the way to its target (s): the servo's time
/// constant (its gain is the inverse), short enough to feel direct, long enough not to
/// overshoot the arm controller's own tracking.
const SETTLE_S: f32 = 0.25;

/// The anchor the deflection is measured from.
#[derive(Clone, Copy, Debug)]
struct Anchor {
    /// The tool's pose when it was taken.
    pose: Pose,
    /// The deflection (world frame) that puts the tool at the anchor: none when the mode
    /// engages (a deflection then moves the tool at once, as in velocity control), what the
    /// device showed when the clutch was let go (so letting go of it never jumps).
    linear: Vector,
    /// The same for the rotation (world frame, a rotation vector).
    angular: Vector,
}

/// Turns successive offsets into twists towards anchor + offset.
#[derive(Clone, Debug, Default)]
pub struct PositionControl {
    anchor: Option<Anchor>,
}

impl PositionControl {
    /// Lets go of the anchor: the next offset takes a new one where the tool is then (the
    /// mode engaged again, a reset, a takeover, the deadman released).
    pub fn release(&mut self) {
        self.anchor = None;
    }

    /// The world-frame twist that takes the tool towards where `offset` puts it, at most
    /// `limits`' speeds.
    pub fn command(&mut self, offset: &ToolOffset, env: &Env, limits: &Limits) -> TeleopCommand {
        let (linear, angular) = env.command_in_world(&TeleopCommand {
            linear: offset.linear,
            angular: offset.angular,
            frame: offset.frame,
            ..TeleopCommand::idle()
        });
        let tool = env.tcp_pose();
        if offset.clutch {
            // Held: the tool stays, the anchor follows the device.
            self.anchor = Some(Anchor {
                pose: tool,
                linear,
                angular,
            });
            return TeleopCommand::idle();
        }
        let anchor = *self.anchor.get_or_insert(Anchor {
            pose: tool,
            linear: Vector::ZERO,
            angular: Vector::ZERO,
        });
        let target = anchor.pose.translation + (linear - anchor.linear);
        let rotation = Rotation::from_scaled_axis(angular - anchor.angular) * anchor.pose.rotation;
        let v = clamp((target - tool.translation) / SETTLE_S, limits.linear);
        let w = clamp(
            (rotation * tool.rotation.inverse()).to_scaled_axis() / SETTLE_S,
            limits.angular,
        );
        TeleopCommand {
            linear: v.to_array(),
            angular: w.to_array(),
            frame: CommandFrame::World,
            ..TeleopCommand::idle()
        }
    }
}

/// `v` shortened to at most `most` (its direction kept).
fn clamp(v: Vector, most: f32) -> Vector {
    let length = v.length();
    if length > most && length > 0.0 {
        v * (most / length)
    } else {
        v
    }
}
