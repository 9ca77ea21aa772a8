//! The `lift` expert: approach above the cube with the fingers across two faces, descend,
//! close, lift. Injected failures: `missed_grasp` (closes 2-4 cm beside the cube and lifts),
//! `dropped` (opens the gripper once the cube is 8 cm up), `knocked_off_table` (pushes the
//! cube off the table's side), `timeout` (hovers without grasping). With `recover`, the
//! expert re-opens, backs off, re-approaches and succeeds after a recoverable failure.

use rapier3d::prelude::*;

use super::{Aim, ExpertAction, ExpertConfig, NoiseSource, Script, towards, turn_towards};
use crate::env::Env;
use crate::robot::pointing_down;
use crate::task::FailureReason;
use crate::task::lift::{CUBE_HALF, Lift, TABLE_Y};
use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};

const SPEED: f32 = 0.3;
/// How long (s) an approach tries to line the fingers up with one pair of faces.
const APPROACH_TRIES_S: f32 = 3.0;
const GAIN: f32 = 5.0;
const HOVER: f32 = 0.10;
const LIFT: f32 = 0.16;
/// Where the tool closes: this far (m) above the cube's centre.
const GRASP_ABOVE_CENTRE: f32 = 0.005;
/// How far (m) below the grasp point the descent aims, so the tool arrives at speed and
/// closes once it is down to the grasp height ([`at_grasp_height`]) instead of slowing to a
/// crawl just above it. A policy cloned from a crawling descent stopped 1-1.5 cm short, open,
/// until it timed out (most of a fitted policy's failures); `tandem bench dagger --tasks lift`
/// after four HG-DAgger rounds, seeds 0 and 1000: 48 and 68 % aiming at the grasp point, 90
/// and 86 % aiming below it.
const DESCENT_AIM_BELOW: f32 = 0.02;

/// Whether the tool is down to the grasp height of `point` (the cube's centre, or beside it
/// for the missed grasp), where the fingers close.
fn at_grasp_height(tcp: Vector, point: Vector) -> bool {
    tcp.z < point.z + GRASP_ABOVE_CENTRE + 0.006
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Approach,
    Descend,
    Close,
    Lift,
    /// After a failed attempt: open and rise before trying again.
    Release,
    /// `knocked_off_table`: beside the cube, low, then push it off the side.
    PushStart,
    Push,
    /// `timeout`: hover and never grasp.
    Dither,
    /// Failed without recovery: stop.
    Done,
}

/// The grasp yaw: the cube's yaw plus the multiple of 90° closest to the tool's yaw (the
/// fingers across two faces, turning the tool as little as it can), unless turning the tool
/// that way would take the arm's last joint (the wrist's, which turns the tool's yaw when
/// it points down) within [`WRIST_ROOM`] of a limit: then the nearest turn that does not.
fn grasp_yaw(env: &Env, tool: Rotation, cube: Rotation) -> f32 {
    let tool_yaw = crate::robot::yaw_of(tool);
    let cube_yaw = crate::robot::yaw_of(cube);
    let nearest = quarter_turns(tool_yaw - cube_yaw);
    least_turn(
        env,
        tool_yaw,
        cube_yaw,
        [0.0, 1.0, -1.0, 2.0, -2.0].map(|dk| nearest + dk),
    )
}

/// The yaw across the other pair of the cube's faces from `yaw` (a grasp yaw), turning the
/// tool least with the wrist clear of its limits: for an approach that could not line up
/// with the first pair.
fn other_faces_yaw(env: &Env, tool: Rotation, cube: Rotation, yaw: f32) -> f32 {
    let cube_yaw = crate::robot::yaw_of(cube);
    let k = quarter_turns(yaw - cube_yaw);
    least_turn(
        env,
        crate::robot::yaw_of(tool),
        cube_yaw,
        [1.0, -1.0].map(|dk| k + dk),
    )
}

/// Of the yaws `cube_yaw + k·90°` for each `k` of `ks`, the one the tool (at `tool_yaw`)
/// turns to least whose turn keeps the wrist [`WRIST_ROOM`] from its limits; the first when
/// none does.
fn least_turn<const N: usize>(env: &Env, tool_yaw: f32, cube_yaw: f32, ks: [f32; N]) -> f32 {
    let quarter = std::f32::consts::FRAC_PI_2;
    let fits = |turn: f32| {
        wrist_after(env, turn)
            .is_none_or(|(q, [lo, hi])| (lo + WRIST_ROOM..=hi - WRIST_ROOM).contains(&q))
    };
    ks.iter()
        .map(|&k| {
            let yaw = cube_yaw + k * quarter;
            (yaw, wrap_angle(yaw - tool_yaw))
        })
        .filter(|&(_, turn)| fits(turn))
        .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .map_or(cube_yaw + ks[0] * quarter, |(yaw, _)| yaw)
}

/// The whole number of quarter turns nearest `angle` (rad).
fn quarter_turns(angle: f32) -> f32 {
    (angle / std::f32::consts::FRAC_PI_2).round()
}

/// `angle` wrapped into [-π, π).
fn wrap_angle(angle: f32) -> f32 {
    (angle + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI
}

/// Room (rad) the wrist keeps from its limits when the expert picks the yaw to grasp at.
const WRIST_ROOM: f32 = 0.2;

/// The arm's last joint's position after the tool turns `turn` (rad) about the vertical, and
/// its limits; `None` without a revolute last joint.
fn wrist_after(env: &Env, turn: f32) -> Option<(f32, [f32; 2])> {
    let robot = env.robot();
    let &last = env.arm().arm_joints.last()?;
    let joint = &robot.joints()[last];
    let description = &robot.description.joints[joint.description_index];
    let crate::description::JointKind::Revolute { axis, .. } = description.kind else {
        return None;
    };
    let axis = robot.link_pose(env.world(), description.child).rotation * axis;
    let q = robot.joint_positions(env.world())[last];
    Some((q + turn * axis.z, joint.limits))
}

/// How far (rad) the tool may tilt from pointing down and still be lined up over the cube
/// (once the approach has lasted a second; a profile's pointing-down height uses it too).
pub(crate) const ALIGNED_TILT: f32 = 0.12;

/// Whether the tool points down with the fingers across the cube's faces (`yaw`): within
/// 0.05 rad, or, once the approach has lasted a second, within [`ALIGNED_TILT`] of pointing down
/// and 0.1 rad of the yaw (what an arm of five joints gets to: it cannot hold every
/// orientation everywhere).
fn aligned(tool: Rotation, yaw: f32, steps: u32) -> bool {
    if (pointing_down(yaw) * tool.inverse())
        .to_scaled_axis()
        .length()
        < 0.05
    {
        return true;
    }
    let tilt = (tool * Vector::Z).angle_between(-Vector::Z);
    let quarter = std::f32::consts::FRAC_PI_2;
    let yaw_error = (crate::robot::yaw_of(tool) - yaw).rem_euclid(quarter);
    steps > 20 && tilt < ALIGNED_TILT && yaw_error.min(quarter - yaw_error) < 0.1
}

/// The scripted `lift` expert.
#[derive(Clone, Debug)]
pub struct LiftExpert {
    config: ExpertConfig,
    noise: NoiseSource,
    script: Script<Phase>,
    /// Grasp offset from the cube centre along the tool's x axis for the missed grasp (m).
    miss_offset: f32,
    /// The grasp yaw relative to the cube's once an approach could not turn the fingers to
    /// the faces in [`APPROACH_TRIES_S`] and tries the next pair: fixed from then on (added to
    /// the nearest pair's yaw instead, it moved with the tool and the tool spun after it).
    faces: Option<f32>,
    /// Grasp point and yaw chosen at the start of the descent.
    grasp: Option<(Vector, f32)>,
    /// The sub-task of the last step and the tool pose it steered towards.
    heading: Option<Aim>,
}

impl LiftExpert {
    pub(super) fn new(config: ExpertConfig, mut noise: NoiseSource) -> Self {
        // Finger centre 2-4 cm beyond the cube's face (fingers are 2 cm wide).
        let miss_offset = CUBE_HALF + 0.01 + noise.uniform(0.02, 0.04);
        let phase = match config.inject {
            Some(FailureReason::KnockedOffTable) => Phase::PushStart,
            Some(FailureReason::Timeout) => Phase::Dither,
            _ => Phase::Approach,
        };
        Self {
            config,
            noise,
            script: Script::new(phase, config.inject),
            miss_offset,
            faces: None,
            grasp: None,
            heading: None,
        }
    }

    /// Picks the sub-task to continue from in the state `env` is in (see [`super::Expert::resume`]).
    pub(super) fn resume(&mut self, env: &Env, task: &Lift) {
        let tcp = env.tcp_pose();
        let cube = task.cube_pose(env.world());
        let in_hand = (cube.translation - tcp.translation).length() < 0.03
            && env.gripper_target() < 2.0 * CUBE_HALF;
        let low = tcp.translation.z < cube.translation.z + HOVER - 0.03;
        let closed = env
            .gripper()
            .is_some_and(|g| g.width_target() < g.max_width - 1e-3);
        // Open and right above the cube, at the hover height or below: the descent goes on
        // from here (turning the fingers to the faces on the way down), or, at the grasp
        // point already, the fingers close. (A resumed expert starts with no steps in its
        // phase, so these are decided by the state, not by time spent in the phase before.)
        let over = (tcp.translation.truncate() - cube.translation.truncate()).length() < 0.012
            && tcp.translation.z > cube.translation.z
            && tcp.translation.z < cube.translation.z + HOVER + 0.012;
        if in_hand {
            self.grasp = Some((tcp.translation, crate::robot::yaw_of(tcp.rotation)));
            self.script.set(Phase::Lift);
        } else if over && !closed {
            let point = cube.translation;
            self.grasp = Some((point, grasp_yaw(env, tcp.rotation, cube.rotation)));
            self.script.set(if at_grasp_height(tcp.translation, point) {
                Phase::Close
            } else {
                Phase::Descend
            });
        } else if low {
            self.script.set(Phase::Release);
        }
        // Otherwise (high, the gripper open or closed on nothing) the approach: it opens the
        // gripper on its way to the hover point. (Releasing first would hold the tool still
        // up there until the cube settles: planned afresh every step, as a labeller does, it
        // would never move.)
    }

    /// How far (m) the injected missed grasp lands from the cube's centre.
    pub fn near_miss_offset(&self) -> f32 {
        self.miss_offset
    }

    /// The next command for the `lift` task.
    #[expect(
        clippy::too_many_lines,
        reason = "the expert's script is one state machine: every phase's command and its exit read in one match, in the order they run"
    )]
    pub fn act(&mut self, env: &Env, task: &Lift) -> ExpertAction {
        let tcp = env.tcp_pose();
        let cube = task.cube_pose(env.world());
        let cube_height = cube.translation.z - CUBE_HALF;
        let tool_yaw = crate::robot::yaw_of(tcp.rotation);
        let cube_yaw = crate::robot::yaw_of(cube.rotation);
        let yaw = match self.faces {
            Some(relative) => cube_yaw + relative,
            None => grasp_yaw(env, tcp.rotation, cube.rotation),
        };
        let above = |z: f32| Vector::new(cube.translation.x, cube.translation.y, z);

        // What this step heads for is the sub-task it starts in (the match may move on).
        let (heading_phase, heading_attempt) = (self.phase_name(), self.script.attempt);
        let mut gripper = GripperCommand::Hold;
        let mut target = tcp.translation;
        let mut target_yaw = yaw;
        self.script.tick();
        match self.script.phase {
            Phase::Approach => {
                gripper = GripperCommand::Open;
                let offset = if self.script.injecting(FailureReason::MissedGrasp) {
                    Rotation::from_rotation_z(yaw) * Vector::X * self.miss_offset
                } else {
                    Vector::ZERO
                };
                target = above(cube.translation.z + HOVER) + offset;
                let close = (tcp.translation - target).length() < 0.012;
                let aligned = aligned(tcp.rotation, yaw, self.script.steps);
                let tried = self.script.steps as f32 * env.control_period() > APPROACH_TRIES_S;
                if tried && !(close && aligned) {
                    // Not aligned in time (a wrist at its limit, an arm that cannot point
                    // down there): the other pair of faces.
                    self.faces = Some(wrap_angle(
                        other_faces_yaw(env, tcp.rotation, cube.rotation, yaw) - cube_yaw,
                    ));
                    self.script.set(Phase::Approach);
                } else if close && aligned && self.script.steps > 3 {
                    // Lined up, perhaps with the pair of faces not aimed at (after a second
                    // `aligned` takes either pair): the descent keeps the pair the fingers are
                    // across rather than turning them on the way down.
                    // (An injected missed grasp keeps its aim: its offset is along that yaw.)
                    let aimed = wrap_angle(tool_yaw - yaw).abs() < 0.1
                        || self.script.injecting(FailureReason::MissedGrasp);
                    let across =
                        cube_yaw + quarter_turns(tool_yaw - cube_yaw) * std::f32::consts::FRAC_PI_2;
                    self.grasp = Some((
                        above(cube.translation.z) + offset,
                        if aimed { yaw } else { across },
                    ));
                    self.script.set(Phase::Descend);
                }
            }
            Phase::Descend => {
                let (point, grasp_yaw) = self.grasp.unwrap_or((above(cube.translation.z), yaw));
                target = point + Vector::Z * (GRASP_ABOVE_CENTRE - DESCENT_AIM_BELOW);
                target_yaw = grasp_yaw;
                if at_grasp_height(tcp.translation, point) || self.script.steps > 40 {
                    self.script.set(Phase::Close);
                }
            }
            Phase::Close => {
                gripper = GripperCommand::Close;
                target = self
                    .grasp
                    .map(|(p, _)| p + Vector::Z * GRASP_ABOVE_CENTRE)
                    .unwrap_or(target);
                target_yaw = self.grasp.map(|(_, y)| y).unwrap_or(yaw);
                if self.script.steps > 8 {
                    self.script.set(Phase::Lift);
                }
            }
            Phase::Lift => {
                gripper = GripperCommand::Close;
                let (point, grasp_yaw) = self.grasp.unwrap_or((above(cube.translation.z), yaw));
                target_yaw = grasp_yaw;
                let lift_to = if self.script.injecting(FailureReason::Dropped) {
                    0.08
                } else {
                    LIFT
                };
                target = Vector::new(point.x, point.y, CUBE_HALF + lift_to);
                let up = tcp.translation.z > CUBE_HALF + lift_to - 0.01;
                if self.script.injecting(FailureReason::Dropped) && up {
                    self.fail_attempt();
                } else if up && cube_height < 0.02 {
                    // Lifted and the cube stayed behind: a missed grasp.
                    self.fail_attempt();
                }
            }
            Phase::Release => {
                gripper = GripperCommand::Open;
                target = Vector::new(
                    tcp.translation.x,
                    tcp.translation.y,
                    (cube.translation.z + HOVER).max(tcp.translation.z),
                );
                target_yaw = tool_yaw;
                let settled = cube_height < 0.01
                    && env
                        .world()
                        .bodies
                        .get(task.cube)
                        .is_some_and(|b| b.linvel().length() < 0.02);
                if self.script.steps > 12 && settled {
                    self.script.set(if self.config.recover {
                        Phase::Approach
                    } else {
                        Phase::Done
                    });
                }
            }
            Phase::PushStart => {
                gripper = GripperCommand::Close;
                let side = if cube.translation.y >= 0.0 { 1.0 } else { -1.0 };
                let start = Vector::new(
                    cube.translation.x,
                    cube.translation.y - side * 0.09,
                    CUBE_HALF,
                );
                target = if (tcp.translation.truncate() - start.truncate()).length() > 0.02 {
                    start + Vector::Z * 0.1
                } else {
                    start
                };
                target_yaw = 0.0;
                if (tcp.translation - start).length() < 0.01 {
                    self.script.set(Phase::Push);
                }
            }
            Phase::Push => {
                gripper = GripperCommand::Close;
                let side = if cube.translation.y >= 0.0 { 1.0 } else { -1.0 };
                target = Vector::new(cube.translation.x, side * (TABLE_Y[1] + 0.15), CUBE_HALF);
                target_yaw = 0.0;
            }
            Phase::Dither => {
                gripper = GripperCommand::Open;
                let t = self.script.steps as f32 * env.control_period();
                target = above(cube.translation.z + HOVER + 0.05)
                    + Vector::new(0.04 * t.sin(), 0.04 * t.cos(), 0.0);
            }
            Phase::Done => {
                return ExpertAction {
                    command: TeleopCommand::idle(),
                    terminate: true,
                    phase: "done",
                };
            }
        }
        if self.script.phase == Phase::Lift && cube_height >= 0.12 {
            // Holding the cube high: the success predicate will fire; stay still.
            target = tcp.translation;
        }
        self.heading = Some(Aim {
            phase: heading_phase,
            attempt: heading_attempt,
            tool: Some(Pose::from_parts(target, pointing_down(target_yaw))),
            base: None,
        });
        let linear = self
            .noise
            .perturb(towards(tcp.translation, target, GAIN, SPEED));
        let angular = turn_towards(tcp.rotation, pointing_down(target_yaw), 4.0, 1.5);
        let command = TeleopCommand {
            linear: linear.to_array(),
            angular: angular.to_array(),
            frame: CommandFrame::World,
            gripper,
            ..TeleopCommand::default()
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

    /// Hovering without grasping is the injected `timeout`, not a stall.
    pub(super) fn times_out_on_purpose(&self) -> bool {
        self.script.phase == Phase::Dither
    }

    /// The current attempt failed: open and back off, then try again (or stop, without
    /// recovery; the failure has played out either way).
    fn fail_attempt(&mut self) {
        self.grasp = None;
        self.script.fail_attempt(Phase::Release);
    }

    fn phase_name(&self) -> &'static str {
        match self.script.phase {
            Phase::Approach => "approach",
            Phase::Descend => "descend",
            Phase::Close => "close",
            Phase::Lift => "lift",
            Phase::Release => "release",
            Phase::PushStart => "push_start",
            Phase::Push => "push",
            Phase::Dither => "hover",
            Phase::Done => "done",
        }
    }
}
