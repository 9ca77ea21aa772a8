//! The `door` expert: drive in front of the handle, press the lever down with the closed
//! gripper, push the unlatched door ajar, pull the arm back, and drive through, pushing the
//! door open with the arm. Injected failures: `missed_handle` (presses 10 cm beyond the
//! lever's tip),
//! `latch_not_released` (pushes the door without turning the handle), `collision_with_frame`
//! (drives through too close to the post), `timeout` (waits in front of the door).

use rapier3d::prelude::*;

use super::{Aim, ExpertAction, ExpertConfig, NoiseSource, Script, towards, turn_towards};
use crate::env::Env;
use crate::task::FailureReason;
use crate::task::door::{Door, LATCH_RELEASE, OPENING_HALF};
use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};

/// Where the built-in mobile arm's base stops in front of the door (x of its centre).
const STANCE_X: f32 = -0.65;
/// Where the built-in mobile arm's shoulder (its first arm joint) sits ahead of its base's
/// centre (m, along the base's x).
pub const BUILTIN_SHOULDER_AHEAD: f32 = 0.12;
/// The built-in mobile arm's length (m): its joints' offsets from the shoulder to the tool.
pub const BUILTIN_ARM_LENGTH: f32 = 1.0897;
/// The lateral line the base drives through on; the unsafe one hugs the post.
const THROUGH_Y: f32 = 0.18;
const UNSAFE_Y: f32 = OPENING_HALF - 0.1;
/// How far beyond the lever's tip the injected missed press comes down (m): a near miss.
const MISS_BEYOND_TIP: f32 = 0.10;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Drive,
    Reach,
    Press,
    Push,
    Retract,
    Through,
    /// After a failed attempt: back off and start the attempt again.
    BackOff,
    Wait,
    Done,
}

/// The scripted `door` expert.
#[derive(Clone, Debug)]
pub struct DoorExpert {
    config: ExpertConfig,
    noise: NoiseSource,
    script: Script<Phase>,
    /// Tool pose relative to the base at the home posture, to return to.
    home_in_base: Pose,
    /// Where the base stops in front of the door (x of its centre): see [`stance_x`].
    stance_x: f32,
    /// Tool pose relative to the base held while driving through.
    tool_in_base: Option<Pose>,
    /// The sub-task of the last step and the tool pose and base position it steered towards.
    heading: Option<Aim>,
}

impl DoorExpert {
    pub(super) fn new(env: &Env, config: ExpertConfig, noise: NoiseSource) -> Self {
        let base = base_pose(env);
        Self {
            config,
            noise,
            script: Script::new(Phase::Drive, config.inject),
            home_in_base: base.inverse() * env.tcp_pose(),
            stance_x: stance_x(env),
            tool_in_base: None,
            heading: None,
        }
    }

    /// Picks the sub-task to continue from in the state `env` is in (see
    /// [`super::Expert::resume`]): the home posture is the arm's, not wherever the tool is.
    pub(super) fn resume(&mut self, env: &Env, task: &Door) {
        let base = base_pose(env);
        self.home_in_base = base.inverse() * env.home_tool_pose();
        let world = env.world();
        let tcp = env.tcp_pose().translation;
        let door_angle = task.door_angle(world);
        let at_door = tcp.x > -0.3 && tcp.z < task.lever_pivot.z + 0.03;
        if door_angle > 0.25 {
            // Off the lever already (a takeover while the base drives through): go on
            // through, the arm held where it is, rather than stopping the base to retract.
            if tcp.z > task.lever_pivot.z + 0.05 {
                let down = Rotation::from_rotation_x(std::f32::consts::PI);
                self.tool_in_base = Some(base.inverse() * Pose::from_parts(tcp, down));
                self.script.set(Phase::Through);
            } else {
                self.script.set(Phase::Retract);
            }
        } else if !task.is_latched() {
            self.script.set(Phase::Push);
        } else if at_door {
            self.script.set(Phase::BackOff);
        }
    }

    /// The next command for the `door` task.
    #[expect(
        clippy::too_many_lines,
        reason = "the expert's script is one state machine: every phase's command and its exit read in one match, in the order they run"
    )]
    pub fn act(&mut self, env: &Env, task: &Door) -> ExpertAction {
        self.script.tick();
        let world = env.world();
        let [bx, by, byaw] = env.robot().base_pose_2d(world).unwrap_or([0.0; 3]);
        let base = base_pose(env);
        let tcp = env.tcp_pose();
        let tip = task.lever_tip(world);
        let handle = task.handle_angle(world);
        let door_angle = task.door_angle(world);
        let down = Rotation::from_rotation_x(std::f32::consts::PI);
        let home = base * self.home_in_base;
        let mut tool_target = home.translation;
        let mut tool_rotation = home.rotation;
        let mut drive = [0.0, 0.0];
        let mut base_target = None;
        // What this step heads for is the sub-task it starts in (the match may move on).
        let (heading_phase, heading_attempt) = (self.phase_name(), self.script.attempt);
        let lever_y = tip.y + 0.02;

        match self.script.phase {
            Phase::Drive => {
                drive = go_to(bx, by, byaw, self.stance_x, lever_y);
                base_target = Some([self.stance_x, lever_y]);
                if (bx - self.stance_x).abs() < 0.02
                    && (by - lever_y).abs() < 0.03
                    && byaw.abs() < 0.03
                {
                    self.script
                        .set(if self.config.inject == Some(FailureReason::Timeout) {
                            Phase::Wait
                        } else {
                            Phase::Reach
                        });
                }
            }
            Phase::Reach => {
                let y = if self.script.injecting(FailureReason::MissedHandle) {
                    tip.y - MISS_BEYOND_TIP
                } else {
                    lever_y
                };
                let x = if self.script.injecting(FailureReason::LatchNotReleased) {
                    -0.07
                } else {
                    tip.x
                };
                tool_target = Vector::new(x, y, task.lever_pivot.z + 0.07);
                tool_rotation = down;
                if (tcp.translation - tool_target).length() < 0.015 && self.script.steps > 5 {
                    self.script
                        .set(if self.script.injecting(FailureReason::LatchNotReleased) {
                            Phase::Push
                        } else {
                            Phase::Press
                        });
                }
            }
            Phase::Press => {
                let y = if self.script.injecting(FailureReason::MissedHandle) {
                    tip.y - MISS_BEYOND_TIP
                } else {
                    lever_y
                };
                tool_target = Vector::new(tip.x - 0.01, y, task.lever_pivot.z - 0.05);
                tool_rotation = down;
                if handle > LATCH_RELEASE + 0.08 {
                    self.script.set(Phase::Push);
                } else if self.script.steps > 40
                    || (self.script.injecting(FailureReason::MissedHandle)
                        && tcp.translation.z < task.lever_pivot.z - 0.035)
                {
                    self.script.fail_attempt(Phase::BackOff);
                }
            }
            Phase::Push => {
                let low = if self.script.injecting(FailureReason::LatchNotReleased) {
                    task.lever_pivot.z - 0.15
                } else {
                    task.lever_pivot.z - 0.05
                };
                tool_target = Vector::new(0.12, lever_y, low);
                tool_rotation = down;
                if door_angle > 0.25 {
                    self.script.set(Phase::Retract);
                } else if self.script.steps > 50 {
                    self.script.fail_attempt(Phase::BackOff);
                }
            }
            Phase::Retract => {
                // Lift off the lever (pulling back would hook it and pull the door shut), then
                // keep the arm where it is relative to the base: it pushes the door open
                // while the base drives through.
                tool_target = Vector::new(
                    tcp.translation.x,
                    tcp.translation.y,
                    task.lever_pivot.z + 0.08,
                );
                tool_rotation = down;
                if self.script.steps > 8 {
                    self.tool_in_base = Some(base.inverse() * Pose::from_parts(tool_target, down));
                    self.script.set(Phase::Through);
                }
            }
            Phase::Through => {
                if let Some(tool) = self.tool_in_base {
                    let tool = base * tool;
                    (tool_target, tool_rotation) = (tool.translation, tool.rotation);
                }
                let line = if self.script.injecting(FailureReason::CollisionWithFrame) {
                    UNSAFE_Y
                } else {
                    THROUGH_Y
                };
                let heading = (-(by - line) * 2.0).clamp(-0.3, 0.3);
                drive = [0.3, ((heading - byaw) * 3.0).clamp(-0.6, 0.6)];
                if self.script.injecting(FailureReason::CollisionWithFrame) && bx > -0.45 {
                    drive = [0.3, 0.0];
                }
                if bx > 1.2 {
                    self.script.set(Phase::Done);
                }
                if self.script.injecting(FailureReason::CollisionWithFrame)
                    && bx > -0.3
                    && (self.script.steps > 20
                        && env
                            .robot()
                            .base_velocity(world)
                            .is_some_and(|[v, _]| v.abs() < 0.05))
                {
                    self.script.fail_attempt(Phase::BackOff);
                }
            }
            Phase::BackOff => {
                let done_backing = bx < -0.75 || self.script.steps > 60;
                drive = if bx > -0.75 { [-0.25, 0.0] } else { [0.0, 0.0] };
                if done_backing && (tcp.translation - home.translation).length() < 0.04 {
                    let next = if !self.config.recover {
                        Phase::Done
                    } else if door_angle > 0.15 {
                        Phase::Through
                    } else {
                        Phase::Drive
                    };
                    self.script.set(next);
                }
            }
            Phase::Wait => {}
            Phase::Done => {
                return ExpertAction {
                    command: TeleopCommand::idle(),
                    terminate: true,
                    phase: "done",
                };
            }
        }
        self.heading = Some(Aim {
            phase: heading_phase,
            attempt: heading_attempt,
            tool: Some(Pose::from_parts(tool_target, tool_rotation)),
            base: base_target,
        });
        let linear = self
            .noise
            .perturb(towards(tcp.translation, tool_target, 5.0, 0.3));
        let angular = turn_towards(tcp.rotation, tool_rotation, 4.0, 1.5);
        let command = TeleopCommand {
            linear: linear.to_array(),
            angular: angular.to_array(),
            frame: CommandFrame::World,
            gripper: GripperCommand::Close,
            base: drive,
        };
        ExpertAction {
            command,
            terminate: false,
            phase: self.phase_name(),
        }
    }

    /// Where it was heading at its last step.
    pub(super) fn aim(&self) -> Aim {
        self.heading
            .unwrap_or_else(|| Aim::nowhere(self.phase_name(), self.script.attempt))
    }

    /// Waiting in front of the door is the injected `timeout`, not a stall.
    pub(super) fn times_out_on_purpose(&self) -> bool {
        self.script.phase == Phase::Wait
    }

    fn phase_name(&self) -> &'static str {
        match self.script.phase {
            Phase::Drive => "drive",
            Phase::Reach => "reach",
            Phase::Press => "press",
            Phase::Push => "push",
            Phase::Retract => "retract",
            Phase::Through => "through",
            Phase::BackOff => "back_off",
            Phase::Wait => "wait",
            Phase::Done => "done",
        }
    }
}

/// The base's pose in the world (identity for fixed robots).
fn base_pose(env: &Env) -> Pose {
    env.robot().link_pose(env.world(), 0)
}

/// Where the base stops in front of the door (x of its centre) for the robot `env` drives:
/// [`STANCE_X`] for the built-in mobile arm; for an operator's robot, the stance that puts
/// its shoulder as far from the door, for its arm's length, as the built-in arm's (an arm
/// mounted further back on its base, or a shorter one, stops the base nearer the door, so
/// the lever is in reach).
///
/// The base's front stays [`BASE_CLEARANCE`] behind the wall, whatever the arm: a short arm
/// does not drive its base into the lever.
pub fn stance_x(env: &Env) -> f32 {
    if env.profile().is_none() {
        return STANCE_X;
    }
    let (ahead, length) = shoulder_and_length(env);
    if length <= 0.0 {
        return STANCE_X;
    }
    let builtin_shoulder_from_door = -(STANCE_X + BUILTIN_SHOULDER_AHEAD);
    let stance = -builtin_shoulder_from_door * length / BUILTIN_ARM_LENGTH - ahead;
    stance.min(-BASE_CLEARANCE - base_front(env))
}

/// How far (m) the base's front stays behind the wall's plane (x = 0) at the stance: the lever
/// and the frame stand out of it.
pub const BASE_CLEARANCE: f32 = 0.15;

/// How far (m) the base's colliders reach ahead of its centre, along its x.
fn base_front(env: &Env) -> f32 {
    let base = base_pose(env);
    env.robot()
        .link_colliders(0)
        .iter()
        .filter_map(|&h| env.world().colliders.get(h))
        .map(|c| {
            c.shape()
                .compute_aabb(&(base.inverse() * *c.position()))
                .maxs
                .x
        })
        .fold(0.0, f32::max)
}

/// Where the arm's shoulder (its first arm joint) sits ahead of the base's centre (m, along
/// the base's x), and the arm's length: the joints' offsets from there to the tool, summed.
pub fn shoulder_and_length(env: &Env) -> (f32, f32) {
    let robot = env.robot();
    let d = &robot.description;
    let arm = &env.arm().arm_joints;
    let Some(first) = arm.first().map(|&k| robot.joints()[k].description_index) else {
        return (0.0, 0.0);
    };
    // In the root's (the base's) frame, from the description: the mount is fixed.
    let shoulder = d.link_pose_at(d.joints[first].parent, |_| 0.0) * d.joints[first].origin;
    let ahead = shoulder.translation.x;
    let chain = d.chain_to(env.arm().tcp_link);
    let length = chain
        .iter()
        .filter_map(|&l| l.checked_sub(1))
        .skip_while(|&j| j != first)
        .skip(1)
        .map(|j| d.joints[j].origin.translation.length())
        .sum();
    (ahead, length)
}

/// Unicycle go-to-point: turn towards the goal, drive, then face +x.
fn go_to(x: f32, y: f32, yaw: f32, gx: f32, gy: f32) -> [f32; 2] {
    let (dx, dy) = (gx - x, gy - y);
    let distance = (dx * dx + dy * dy).sqrt();
    if distance > 0.02 {
        let bearing = dy.atan2(dx);
        let error = wrap(bearing - yaw);
        let reverse = error.abs() > std::f32::consts::FRAC_PI_2;
        let heading_error = if reverse {
            wrap(error + std::f32::consts::PI)
        } else {
            error
        };
        let v = (distance * 1.5).min(0.4)
            * heading_error.cos().max(0.0)
            * if reverse { -1.0 } else { 1.0 };
        [v, (heading_error * 2.5).clamp(-0.8, 0.8)]
    } else {
        [0.0, (-yaw * 2.5).clamp(-0.8, 0.8)]
    }
}

fn wrap(angle: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    (angle + std::f32::consts::PI).rem_euclid(two_pi) - std::f32::consts::PI
}
