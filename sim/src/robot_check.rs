//! `tandem robot check`: does a robot drive well? The standard teleop pattern (±x, ±y, ±z,
//! roll, the gripper, the base), each push from the task's reset for as long as an operator
//! holds a key, and what the robot achieved against what was commanded.

use crate::env::{Env, EnvError};
use crate::{Pose, Vector};
use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};

/// How long each push is held (s).
pub const PUSH_S: f32 = 3.0;
/// The keyboard's linear speed (m/s) and turn rate (rad/s), as in `assets/devices/keyboard.toml`.
pub const LINEAR_SPEED: f32 = 0.15;
/// Turn rate of the roll push (rad/s).
pub const ANGULAR_SPEED: f32 = 0.6;
/// Base speed (m/s) and yaw rate (rad/s) of the base pushes.
pub const BASE_SPEED: [f32; 2] = [0.4, 0.8];

/// One push and what came of it.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisCheck {
    /// What was pushed: `+x`, `roll`, `base forward`...
    pub axis: String,
    /// What the push asked for (m or rad).
    pub commanded: f32,
    /// How far the tool (or base) went along it (m or rad).
    pub achieved: f32,
    /// The share of the motion that went along the axis (1: a clean line).
    pub straightness: f32,
    /// What stopped a tool push short of 90 % of the command: the joints at a limit (by
    /// name), the links touching the scene, or a singularity; `None` when it went the
    /// distance or nothing of these was found.
    pub limited_by: Option<String>,
}

impl AxisCheck {
    /// Achieved over commanded.
    pub fn ratio(&self) -> f32 {
        if self.commanded.abs() > 0.0 {
            self.achieved / self.commanded
        } else {
            0.0
        }
    }
}

/// The whole check.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotCheck {
    /// The tool's pushes (and the base's, for a mobile robot).
    pub axes: Vec<AxisCheck>,
    /// Gripper width (m) after opening and after closing on nothing; `None` without one.
    pub gripper: Option<[f32; 2]>,
    /// Why the physics stopped, if it diverged during a push.
    pub divergence: Option<String>,
}

impl RobotCheck {
    /// The push of `axis` (`+x`, `roll`, `base forward`...), if the pattern made it.
    pub fn axis(&self, axis: &str) -> Option<&AxisCheck> {
        self.axes.iter().find(|a| a.axis == axis)
    }
}

/// Runs the pattern on `env`, resetting it before each push.
pub fn check(env: &mut Env) -> Result<RobotCheck, EnvError> {
    let steps = (PUSH_S / env.control_period()).round() as u32;
    let seed = env.config().seed;
    let mut axes = Vec::new();
    let mut divergence = None;
    let linear = [
        ("+x", Vector::X),
        ("-x", -Vector::X),
        ("+y", Vector::Y),
        ("-y", -Vector::Y),
        ("+z", Vector::Z),
        ("-z", -Vector::Z),
    ];
    for (name, axis) in linear {
        env.reset(seed)?;
        let start = env.tcp_pose();
        let command = TeleopCommand {
            linear: (axis * LINEAR_SPEED).to_array(),
            frame: CommandFrame::World,
            ..TeleopCommand::default()
        };
        hold(env, &command, steps, &mut divergence);
        let moved = env.tcp_pose().translation - start.translation;
        let commanded = LINEAR_SPEED * PUSH_S;
        axes.push(AxisCheck {
            axis: name.to_string(),
            commanded,
            achieved: moved.dot(axis),
            straightness: straightness(moved.dot(axis), moved.length()),
            limited_by: (moved.dot(axis) < SHORT * commanded)
                .then(|| what_limits(env))
                .flatten(),
        });
    }
    env.reset(seed)?;
    let start = env.tcp_pose();
    let roll = TeleopCommand {
        angular: [ANGULAR_SPEED, 0.0, 0.0],
        frame: CommandFrame::Tool,
        ..TeleopCommand::default()
    };
    hold(env, &roll, steps, &mut divergence);
    let (angle, turned) = rotation_about(start, env.tcp_pose(), start.rotation * Vector::X);
    axes.push(AxisCheck {
        axis: "roll".to_string(),
        commanded: ANGULAR_SPEED * PUSH_S,
        achieved: angle,
        straightness: straightness(angle, turned),
        limited_by: (angle < SHORT * ANGULAR_SPEED * PUSH_S)
            .then(|| what_limits(env))
            .flatten(),
    });
    if env.robot().base_pose_2d(env.world()).is_some() {
        for (name, base) in [
            ("base forward", [BASE_SPEED[0], 0.0]),
            ("base yaw", [0.0, BASE_SPEED[1]]),
        ] {
            env.reset(seed)?;
            let [x0, y0, yaw0] = base_pose(env);
            let command = TeleopCommand {
                base,
                ..TeleopCommand::default()
            };
            hold(env, &command, steps, &mut divergence);
            let [x, y, yaw] = base_pose(env);
            let (forward, sideways) = (
                (x - x0) * yaw0.cos() + (y - y0) * yaw0.sin(),
                -(x - x0) * yaw0.sin() + (y - y0) * yaw0.cos(),
            );
            axes.push(if base[0] != 0.0 {
                AxisCheck {
                    axis: name.to_string(),
                    commanded: base[0] * PUSH_S,
                    achieved: forward,
                    straightness: straightness(forward, forward.hypot(sideways)),
                    limited_by: None,
                }
            } else {
                AxisCheck {
                    axis: name.to_string(),
                    commanded: base[1] * PUSH_S,
                    achieved: yaw - yaw0,
                    straightness: straightness(
                        yaw - yaw0,
                        (yaw - yaw0).abs() + forward.hypot(sideways),
                    ),
                    limited_by: None,
                }
            });
        }
    }
    let gripper = if env.gripper().is_some() {
        env.reset(seed)?;
        let second = (1.0 / env.control_period()).round() as u32;
        let close = TeleopCommand {
            gripper: GripperCommand::Close,
            ..TeleopCommand::default()
        };
        hold(env, &close, second, &mut divergence);
        let closed = env.gripper_width();
        let open = TeleopCommand {
            gripper: GripperCommand::Open,
            ..TeleopCommand::default()
        };
        hold(env, &open, second, &mut divergence);
        Some([env.gripper_width(), closed])
    } else {
        None
    };
    env.reset(seed)?;
    Ok(RobotCheck {
        axes,
        gripper,
        divergence,
    })
}

/// A push that achieves less than this share of its command is said to fall short.
const SHORT: f32 = 0.9;
/// How near (rad or m) beyond the controller's own margin a joint counts as at its limit.
const AT_LIMIT: f32 = 0.01;
/// A contact this close (m) or closer is touching.
const TOUCH: f32 = 0.002;
/// The arm's isotropy (smallest over largest singular value of the tool's position
/// Jacobian) under which it is near a singularity.
const SINGULAR: f32 = 0.05;

/// Why the tool stopped where it is, as `tandem robot check` says it: the arm joints at a
/// limit (the controller keeps them its margin inside), the robot's links that touch the
/// scene, or a near-singular arm. (Self-collisions are not simulated, so they never stop a
/// push.)
pub(crate) fn what_limits(env: &Env) -> Option<String> {
    let robot = env.robot();
    let world = env.world();
    let arm = env.arm();
    let q = robot.joint_positions(world);
    let margin = arm.params.limit_margin + AT_LIMIT;
    let mut reasons = Vec::new();
    let at_limit: Vec<String> = arm
        .arm_joints
        .iter()
        .filter_map(|&k| {
            let joint = &robot.joints()[k];
            let [lo, hi] = joint.limits;
            if q[k] <= lo + margin {
                Some(format!("`{}` at its lower limit {lo:.2}", joint.name))
            } else if q[k] >= hi - margin {
                Some(format!("`{}` at its upper limit {hi:.2}", joint.name))
            } else {
                None
            }
        })
        .collect();
    if !at_limit.is_empty() {
        reasons.push(format!("joint {}", at_limit.join(", joint ")));
    }
    let robot_colliders: std::collections::HashSet<_> = robot.colliders().collect();
    let mut touching: Vec<String> = robot
        .colliders()
        .filter(|&c| {
            world.colliders.iter().any(|(other, _)| {
                !robot_colliders.contains(&other)
                    && world.contact_gap(c, other).is_some_and(|gap| gap <= TOUCH)
            })
        })
        .filter_map(|c| {
            let body = world.colliders.get(c)?.parent()?;
            robot.link_of_body(body).map(str::to_string)
        })
        .collect();
    touching.dedup();
    if !touching.is_empty() {
        reasons.push(format!(
            "link {} touching the scene",
            touching
                .iter()
                .map(|l| format!("`{l}`"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if let Some((_, j)) =
        robot.jacobian_at(world, arm.tcp_link, Pose::IDENTITY, &q, &arm.arm_joints)
    {
        let isotropy = crate::profile::isotropy_of(&j.fixed_rows::<3>(0).into_owned());
        if isotropy < SINGULAR {
            reasons.push(format!("near a singularity (isotropy {isotropy:.3})"));
        }
    }
    (!reasons.is_empty()).then(|| reasons.join("; "))
}

fn hold(env: &mut Env, command: &TeleopCommand, steps: u32, divergence: &mut Option<String>) {
    for _ in 0..steps {
        env.step(command);
        if let Some(why) = env.divergence() {
            divergence.get_or_insert_with(|| why.to_string());
            return;
        }
    }
}

fn base_pose(env: &Env) -> [f32; 3] {
    env.robot()
        .base_pose_2d(env.world())
        .unwrap_or([0.0, 0.0, 0.0])
}

/// `along / total`, 0 when nothing moved.
fn straightness(along: f32, total: f32) -> f32 {
    if total > 1e-6 {
        along.abs() / total
    } else {
        0.0
    }
}

/// The angle turned about `axis` from `a` to `b`, and the whole angle turned.
fn rotation_about(a: Pose, b: Pose, axis: Vector) -> (f32, f32) {
    let delta = b.rotation * a.rotation.inverse();
    let (rotation_axis, angle) = delta.to_axis_angle();
    (rotation_axis.dot(axis) * angle, angle.abs())
}
