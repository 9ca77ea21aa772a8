//! Tasks: a scene around the robot, a seeded reset, success and failure predicates evaluated
//! every control step, privileged object state, cameras and an instruction.

pub mod door;
pub mod lift;

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::assets::BuiltinRobot;
use crate::robot::{Robot, RootMount};
use crate::world::World;

/// The built-in tasks (named in snake case on the command line and in files, by serde and
/// strum alike).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::EnumIter,
    strum::EnumString,
    strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum TaskKind {
    /// Pick a cube up from a table with the arm.
    Lift,
    /// Open a latched door with the mobile manipulator and drive through.
    Door,
}

impl TaskKind {
    /// The name used on the command line and in episode files.
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// Whether the task needs a base that drives (an operator's robot without one is
    /// refused for it).
    pub fn needs_mobile_base(self) -> bool {
        self.robot().setup().base == crate::profile::BaseKind::Mobile
    }

    /// The robot the task is built for.
    pub fn robot(self) -> BuiltinRobot {
        match self {
            TaskKind::Lift => BuiltinRobot::Arm7,
            TaskKind::Door => BuiltinRobot::MobileArm,
        }
    }

    /// The objects whose poses the task reports ([`PrivilegedState::objects`], in that
    /// order, and `/tf` frames of the same names in an episode file).
    pub fn object_names(self) -> &'static [&'static str] {
        match self {
            TaskKind::Lift => &["cube"],
            TaskKind::Door => &["door", "lever"],
        }
    }

    /// How many times each of [`Self::object_names`] looks the same in one turn about the
    /// vertical, where a learned model should read which way it faces from the tool (a
    /// cube's four faces: the fingers must close across two of them, and a grasp the
    /// policy could not line up missed); 0 where it should not: the door's and the lever's
    /// headings follow their hinges, which their positions already show (reading both as a
    /// cube's, four-fold, cut the fitted HG-DAgger policy's held-out door success after four
    /// rounds, `tandem bench dagger --tasks door`, from 78 to 60 %).
    pub fn object_yaw_symmetry(self) -> &'static [u32] {
        match self {
            TaskKind::Lift => &[4],
            TaskKind::Door => &[0, 0],
        }
    }

    /// The failures the task detects (besides `timeout`, which every task has).
    pub fn failure_modes(self) -> &'static [FailureReason] {
        match self {
            TaskKind::Lift => &[
                FailureReason::MissedGrasp,
                FailureReason::Dropped,
                FailureReason::KnockedOffTable,
            ],
            TaskKind::Door => &[
                FailureReason::MissedHandle,
                FailureReason::LatchNotReleased,
                FailureReason::CollisionWithFrame,
            ],
        }
    }
}

/// Why an attempt failed: the failure taxonomy of both tasks.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::EnumIter,
    strum::EnumString,
    strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum FailureReason {
    /// `lift`: the gripper closed and lifted without the cube.
    MissedGrasp,
    /// `lift`: the cube was lifted, then fell out of the gripper.
    Dropped,
    /// `lift`: the cube left the table.
    KnockedOffTable,
    /// `door`: the gripper pressed down where the handle is not.
    MissedHandle,
    /// `door`: the door was pushed while still latched.
    LatchNotReleased,
    /// `door`: the arm or the base hit the door frame.
    CollisionWithFrame,
    /// Any task: the step limit was reached.
    Timeout,
    /// Any task: the physics blew up (a robot the solver cannot simulate stably, such as
    /// one with near-zero masses); the world was stopped before any number overflowed.
    PhysicsDiverged,
}

impl FailureReason {
    /// The name written in episode files and shown to operators.
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// Whether the episode cannot go on after this failure (the object is gone, the robot
    /// crashed); other failures can be recovered from inside the episode.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            FailureReason::KnockedOffTable
                | FailureReason::Timeout
                | FailureReason::PhysicsDiverged
        )
    }
}

/// What the predicates say after one control step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TaskStatus {
    /// The success predicate holds (for as long as the task requires).
    pub success: bool,
    /// A failure detected at this step (each failure event is reported once).
    pub failure: Option<FailureReason>,
}

/// A camera of the task: a pinhole looking along its frame's +z (x right, y down).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSpec {
    /// The camera's name, e.g. `overhead`.
    pub name: String,
    /// Optical frame in the world.
    pub pose: Pose,
    /// Vertical field of view (rad).
    pub fov_y: f32,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
}

impl CameraSpec {
    /// Default image size: 640×360 RGB, as the episode format documents.
    pub const DEFAULT_SIZE: (u32, u32) = (640, 360);

    /// Focal length in pixels (square pixels, principal point at the centre).
    pub fn focal_px(&self) -> f32 {
        self.height as f32 / 2.0 / (self.fov_y / 2.0).tan()
    }
}

/// Optical frame (z forward, x right, y down) at `eye` looking at `target`, world z up.
pub fn optical_look_at(eye: Vector, target: Vector) -> Pose {
    let z = (target - eye).normalize_or(Vector::X);
    let x = z.cross(Vector::Z).normalize_or(Vector::Y);
    let y = z.cross(x);
    Pose::from_parts(eye, Rotation::from_mat3(&Matrix::from_cols(x, y, z)))
}

/// Named object poses and task scalars that only the expert and the labels may use.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PrivilegedState {
    /// Named object poses in the world, e.g. the cube or the door.
    pub objects: Vec<(String, Pose)>,
    /// Task-specific scalars, e.g. the door's opening angle.
    pub values: Vec<(String, f32)>,
}

impl PrivilegedState {
    /// A named scalar.
    pub fn value(&self, name: &str) -> Option<f32> {
        self.values.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }

    /// A named object pose.
    pub fn object(&self, name: &str) -> Option<Pose> {
        self.objects
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| *p)
    }
}

/// A built task scene, with the state its predicates carry from step to step.
#[derive(Clone, Debug)]
pub enum Task {
    /// The `lift` task.
    Lift(lift::Lift),
    /// The `door` task.
    Door(door::Door),
}

/// What a task needs from the robot and its controllers to evaluate its predicates.
pub struct RobotView<'a> {
    /// The robot in the world.
    pub robot: &'a Robot,
    /// Tool centre point in the world (measured).
    pub tcp: Pose,
    /// Measured gripper opening (m), 0 without a gripper.
    pub gripper_width: f32,
    /// Commanded gripper opening (m), 0 without a gripper.
    pub gripper_target: f32,
    /// Each finger's colliders (for grasp detection).
    pub finger_colliders: &'a [Vec<ColliderHandle>],
}

impl Task {
    /// Builds the task's scene into `world` from `rng` (the lift's cube in `lift_layout`),
    /// and says where the robot goes.
    pub fn build(
        kind: TaskKind,
        world: &mut World,
        rng: &mut impl rand::Rng,
        lift_layout: &lift::Layout,
    ) -> (Task, RootMount) {
        match kind {
            TaskKind::Lift => {
                let (task, mount) = lift::Lift::build(world, rng, lift_layout);
                (Task::Lift(task), mount)
            }
            TaskKind::Door => {
                let (task, mount) = door::Door::build(world, rng);
                (Task::Door(task), mount)
            }
        }
    }

    /// Which task this is.
    pub fn kind(&self) -> TaskKind {
        match self {
            Task::Lift(_) => TaskKind::Lift,
            Task::Door(_) => TaskKind::Door,
        }
    }

    /// The language instruction given to operators and recorded with episodes.
    pub fn instruction(&self) -> &'static str {
        match self {
            Task::Lift(_) => "pick up the cube and lift it",
            Task::Door(_) => "open the door and drive through it",
        }
    }

    /// Called once after the robot is built (so the task can find its colliders).
    pub fn attach_robot(&mut self, world: &World, robot: &Robot) {
        if let Task::Door(door) = self {
            door.attach_robot(world, robot);
        }
    }

    /// Evaluates the predicates after a control step.
    pub fn evaluate(&mut self, world: &mut World, view: &RobotView) -> TaskStatus {
        match self {
            Task::Lift(task) => task.evaluate(world, view),
            Task::Door(task) => task.evaluate(world, view),
        }
    }

    /// How far (m) the tool was from the task's object at the last grasp or press attempt
    /// that missed (lift: tool centre to the cube when the gripper closed; door: tool to the
    /// lever when it pressed beside it): how near a near miss was. `None` before any attempt.
    pub fn attempt_miss(&self) -> Option<f32> {
        match self {
            Task::Lift(task) => task.attempt_miss(),
            Task::Door(task) => task.attempt_miss(),
        }
    }

    /// Whether a failure is about to happen (privileged: the scripted humans of the
    /// correction protocols take over on it, as a watching person would).
    pub fn failure_imminent(&self, world: &World, view: &RobotView) -> bool {
        match self {
            Task::Lift(task) => task.failure_imminent(world, view),
            Task::Door(task) => task.failure_imminent(world, view),
        }
    }

    /// Whether the step the task's failures threaten is behind (lift: the cube in the
    /// gripper and off the table; door: unlatched and ajar), privileged: a scripted corrector
    /// hands control back on it.
    pub fn critical_step_done(&self, world: &World, view: &RobotView) -> bool {
        match self {
            Task::Lift(task) => task.critical_step_done(world, view),
            Task::Door(task) => task.critical_step_done(world),
        }
    }

    /// The body of each object [`TaskKind::object_names`] names, in that order (what an
    /// episode's `/tf` frames of those names pose).
    pub fn object_bodies(&self) -> Vec<(&'static str, RigidBodyHandle)> {
        let bodies = match self {
            Task::Lift(task) => vec![task.cube],
            Task::Door(task) => vec![task.door, task.lever],
        };
        self.kind()
            .object_names()
            .iter()
            .copied()
            .zip(bodies)
            .collect()
    }

    /// Object poses (of [`Task::object_bodies`]) and task scalars.
    pub fn privileged_state(&self, world: &World) -> PrivilegedState {
        let objects = self
            .object_bodies()
            .into_iter()
            .map(|(name, body)| {
                let pose = world
                    .bodies
                    .get(body)
                    .map(|b| *b.position())
                    .unwrap_or(Pose::IDENTITY);
                (name.to_string(), pose)
            })
            .collect();
        let values = match self {
            Task::Lift(task) => task.privileged_values(world),
            Task::Door(task) => task.privileged_values(world),
        };
        PrivilegedState { objects, values }
    }

    /// The object the tool must reach (lift: the cube; door: the lever), by name, with its
    /// collider: the window says how far the tool is from it and draws the line to it.
    pub fn target(&self) -> (&'static str, ColliderHandle) {
        match self {
            Task::Lift(task) => ("cube", task.cube_collider),
            Task::Door(task) => ("lever", task.lever_collider),
        }
    }

    /// Height (m) of the surface the work is done over (lift: the table top; door: the
    /// floor), where the window drops the tool's shadow.
    pub fn work_surface_height(&self) -> f32 {
        match self {
            Task::Lift(_) => 0.0,
            Task::Door(_) => self.floor_height(),
        }
    }

    /// Fixed cameras of the scene (robot-mounted cameras come from the robot setup).
    pub fn scene_cameras(&self) -> Vec<CameraSpec> {
        match self {
            Task::Lift(task) => task.scene_cameras(),
            Task::Door(_) => vec![],
        }
    }

    /// Height of the floor (m), where the viewport draws its grid.
    pub fn floor_height(&self) -> f32 {
        match self {
            Task::Lift(_) => lift::FLOOR_Z,
            Task::Door(_) => 0.0,
        }
    }

    /// Default step limit at the default 20 Hz control rate.
    pub fn default_max_steps(&self) -> u32 {
        match self {
            Task::Lift(_) => 400,
            Task::Door(_) => 900,
        }
    }
}

/// Samples uniformly from `[lo, hi]`.
pub(crate) fn uniform(rng: &mut impl rand::Rng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.random::<f32>()
}
