//! `lift`: the arm at a table picks up a cube.
//!
//! Scene (world frame, z up): a table whose top is the plane z = 0 around the arm's base at the
//! origin, spanning x ∈ [-0.25, 0.85], y ∈ [-0.4, 0.4]. The 5 cm cube starts at
//! x ∈ [0.45, 0.60], y ∈ [-0.15, 0.15], yaw ∈ [-45°, 45°] (uniform, from the seed); a robot
//! whose reach does not cover that region gets a [`Layout`] of its own, nearer its base.
//!
//! Success: the cube's bottom is ≥ 10 cm above the table for 10 consecutive control steps.
//! Failures: `missed_grasp` (gripper closed on nothing at the cube's height and lifted while
//! the cube stays on the table), `dropped` (the cube was lifted ≥ 3 cm in the gripper, then left it and fell),
//! `knocked_off_table` (the cube fell off the table; terminal).

use rapier3d::prelude::*;

use super::{CameraSpec, RobotView, TaskStatus, optical_look_at, uniform};
use crate::robot::RootMount;
use crate::scene::color_tag;
use crate::task::FailureReason;
use crate::world::World;

/// Half the cube's edge (m).
pub const CUBE_HALF: f32 = 0.025;
/// Lift height that counts as success (m, cube bottom above the table).
pub const SUCCESS_HEIGHT: f32 = 0.10;
/// Consecutive control steps the success height must hold.
pub const SUCCESS_STEPS: u32 = 10;
/// Table extent (x range, y range) and top height.
pub const TABLE_X: [f32; 2] = [-0.25, 0.85];
/// Table extent along y (m).
pub const TABLE_Y: [f32; 2] = [-0.4, 0.4];
/// The table stands 0.8 m tall on a floor there is no need to simulate.
pub const FLOOR_Z: f32 = -0.8;
/// Cube start ranges: x, y (m) and yaw (rad).
pub const CUBE_X: [f32; 2] = [0.45, 0.60];
/// Cube start range along y (m).
pub const CUBE_Y: [f32; 2] = [-0.15, 0.15];
/// Cube start range of yaw about z (rad).
pub const CUBE_YAW: [f32; 2] = [-std::f32::consts::FRAC_PI_4, std::f32::consts::FRAC_PI_4];

/// Where the cube starts: the built-in arm's region, or one in an operator's robot's reach
/// (its profile's `[lift]`, measured from its home posture when inferred).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layout {
    /// The cube's start range along x (m).
    pub cube_x: [f32; 2],
    /// The cube's start range along y (m).
    pub cube_y: [f32; 2],
    /// How far from the base (m) the tool was measured to reach pointing down at the cube's
    /// height, nearest and farthest (for the record; absent in the built-in layout).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reach: Option<[f32; 2]>,
}

impl Layout {
    /// The built-in arm's layout.
    pub const BUILTIN: Layout = Layout {
        cube_x: CUBE_X,
        cube_y: CUBE_Y,
        reach: None,
    };
}

/// Colours of the table and the cube as the cameras see them.
pub const TABLE_RGBA: [f32; 4] = [0.55, 0.42, 0.30, 1.0];
/// Colour of the cube (RGBA in 0..1).
pub const CUBE_RGBA: [f32; 4] = [0.85, 0.12, 0.10, 1.0];

/// The lift scene and its predicate state.
#[derive(Clone, Debug)]
pub struct Lift {
    /// The cube's rigid body.
    pub cube: RigidBodyHandle,
    /// The cube's collider.
    pub cube_collider: ColliderHandle,
    /// The table's collider.
    pub table_collider: ColliderHandle,
    /// Consecutive steps at the success height.
    lifted_steps: u32,
    /// A missed grasp was reported since the gripper last opened.
    missed_reported: bool,
    /// The gripper closed at the cube's height since it last opened.
    closed_low: bool,
    /// The cube has been lifted in the gripper and not dropped since.
    lifted_in_gripper: bool,
    knocked_off_reported: bool,
    /// Distance from the tool to the cube when the gripper last closed at the cube's height.
    attempt_miss: Option<f32>,
}

impl Lift {
    /// Builds the table and a cube at a random pose in `layout`; the arm is bolted at the
    /// origin.
    pub fn build(
        world: &mut World,
        rng: &mut impl rand::Rng,
        layout: &Layout,
    ) -> (Self, RootMount) {
        let half = Vector::new(
            (TABLE_X[1] - TABLE_X[0]) / 2.0,
            (TABLE_Y[1] - TABLE_Y[0]) / 2.0,
            -FLOOR_Z / 2.0,
        );
        let centre = Vector::new(
            (TABLE_X[0] + TABLE_X[1]) / 2.0,
            (TABLE_Y[0] + TABLE_Y[1]) / 2.0,
            -half.z,
        );
        let (_, table_collider) = world.add_fixed(
            Pose::from_translation(centre),
            ColliderBuilder::cuboid(half.x, half.y, half.z)
                .friction(0.8)
                .user_data(color_tag(TABLE_RGBA)),
        );
        let x = uniform(rng, layout.cube_x[0], layout.cube_x[1]);
        let y = uniform(rng, layout.cube_y[0], layout.cube_y[1]);
        let yaw = uniform(rng, CUBE_YAW[0], CUBE_YAW[1]);
        let cube = world.bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(
                    Vector::new(x, y, CUBE_HALF),
                    Rotation::from_rotation_z(yaw),
                ))
                .can_sleep(false),
        );
        let cube_collider = world.colliders.insert_with_parent(
            // 0.1 kg, a wooden block
            ColliderBuilder::cuboid(CUBE_HALF, CUBE_HALF, CUBE_HALF)
                .mass(0.1)
                .friction(1.0)
                .user_data(color_tag(CUBE_RGBA)),
            cube,
            &mut world.bodies,
        );
        let task = Lift {
            cube,
            cube_collider,
            table_collider,
            lifted_steps: 0,
            missed_reported: false,
            closed_low: false,
            lifted_in_gripper: false,
            knocked_off_reported: false,
            attempt_miss: None,
        };
        (task, RootMount::Fixed(Pose::IDENTITY))
    }

    /// The cube's pose.
    pub fn cube_pose(&self, world: &World) -> Pose {
        world
            .bodies
            .get(self.cube)
            .map(|b| *b.position())
            .unwrap_or(Pose::IDENTITY)
    }

    /// Height of the cube's bottom above the table (for an upright cube).
    pub fn cube_height(&self, world: &World) -> f32 {
        self.cube_pose(world).translation.z - CUBE_HALF
    }

    /// Whether every finger touches the cube.
    pub fn grasped(&self, world: &World, view: &RobotView) -> bool {
        !view.finger_colliders.is_empty()
            && view.finger_colliders.iter().all(|finger| {
                finger
                    .iter()
                    .any(|&f| world.touching(f, self.cube_collider))
            })
    }

    pub(super) fn evaluate(&mut self, world: &mut World, view: &RobotView) -> TaskStatus {
        let cube = self.cube_pose(world).translation;
        let height = cube.z - CUBE_HALF;
        let grasped = self.grasped(world, view);
        self.lifted_steps = if height >= SUCCESS_HEIGHT {
            self.lifted_steps + 1
        } else {
            0
        };
        let mut status = TaskStatus {
            success: self.lifted_steps >= SUCCESS_STEPS,
            failure: None,
        };

        let off_table = cube.z < -0.05
            || cube.x < TABLE_X[0]
            || cube.x > TABLE_X[1]
            || cube.y < TABLE_Y[0]
            || cube.y > TABLE_Y[1];
        if off_table && !self.knocked_off_reported {
            self.knocked_off_reported = true;
            status.failure = Some(FailureReason::KnockedOffTable);
            return status;
        }
        // Missed grasp: the gripper closed on nothing and rose while the cube stayed down.
        // Reported once per closing of the gripper.
        if view.gripper_target > 2.0 * CUBE_HALF + 0.005 {
            self.missed_reported = false;
            self.closed_low = false;
        }
        let closing = view.gripper_target < 2.0 * CUBE_HALF;
        // Only a gripper that closed down at the cube's height was a grasp attempt.
        if closing && view.tcp.translation.z < 2.0 * CUBE_HALF + 0.02 {
            if !self.closed_low {
                self.attempt_miss = world.distance_to(self.cube_collider, view.tcp.translation);
            }
            self.closed_low = true;
        }
        let closed_on_nothing = closing && view.gripper_width < 2.0 * CUBE_HALF - 0.015;
        let tcp_raised = view.tcp.translation.z > 2.0 * CUBE_HALF + 0.05;
        if self.closed_low
            && closed_on_nothing
            && tcp_raised
            && height < 0.02
            && !self.missed_reported
        {
            self.missed_reported = true;
            status.failure = Some(FailureReason::MissedGrasp);
        }
        // Dropped: lifted in the gripper, then out of it and away from the tool.
        if grasped && height >= 0.03 {
            self.lifted_in_gripper = true;
        }
        if self.lifted_in_gripper && !grasped && (cube - view.tcp.translation).length() > 0.06 {
            self.lifted_in_gripper = false;
            status.failure = status.failure.or(Some(FailureReason::Dropped));
        }
        status
    }

    /// How far (m) the tool centre was from the cube's surface when the gripper last closed
    /// at the cube's height (0 when it closed around it); `None` before any grasp attempt.
    pub fn attempt_miss(&self) -> Option<f32> {
        self.attempt_miss
    }

    /// A missed grasp is about to happen: the tool is down at the cube's height, beside the
    /// cube rather than over it, and within reach of it (privileged: for scripted humans).
    pub(super) fn failure_imminent(&self, world: &World, view: &RobotView) -> bool {
        let cube = self.cube_pose(world);
        let local = cube.inverse() * view.tcp.translation;
        let beside = local.x.abs().max(local.y.abs()) > CUBE_HALF + 0.005;
        let low = view.tcp.translation.z < 2.0 * CUBE_HALF + 0.01;
        let near = (view.tcp.translation - cube.translation).length() < 0.1;
        let lifted = cube.translation.z - CUBE_HALF > 0.02;
        low && beside && near && !lifted
    }

    /// The step the task's failures threaten is behind: the cube is in the gripper and off
    /// the table (privileged: a scripted corrector hands back on it).
    pub(super) fn critical_step_done(&self, world: &World, view: &RobotView) -> bool {
        let cube = self.cube_pose(world).translation;
        cube.z - CUBE_HALF > 0.03 && (cube - view.tcp.translation).length() < 0.04
    }

    pub(super) fn privileged_values(&self, world: &World) -> Vec<(String, f32)> {
        vec![("cube_height".to_string(), self.cube_height(world))]
    }

    /// An overhead camera in front of the table, looking down at the workspace.
    pub(super) fn scene_cameras(&self) -> Vec<CameraSpec> {
        let (width, height) = CameraSpec::DEFAULT_SIZE;
        let eye = Vector::new(1.25, 0.0, 0.9);
        let target = Vector::new(0.45, 0.0, 0.05);
        vec![CameraSpec {
            name: "overhead".to_string(),
            pose: optical_look_at(eye, target),
            fov_y: 0.9,
            width,
            height,
        }]
    }
}
