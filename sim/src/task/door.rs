//! `door`: the mobile manipulator opens a latched door and drives through (after BCVA's
//! latched-door task, seed 000 §V).
//!
//! Scene (world frame, z up): a wall in the plane x = 0 with a 1.1 m opening (y ∈ [-0.55,
//! 0.55]) in a frame of two posts and a lintel. The door hangs on a hinge at y = -0.55 and
//! opens away from the robot (+x). A lever handle on the robot's side, 12 cm from the free
//! edge, at a height drawn from [0.85, 0.95] m, points towards the hinge; pressing its tip down
//! past [`LATCH_RELEASE`] releases the latch (until then the hinge cannot move), and a spring
//! returns it. The latch re-engages when the door is closed and the handle up again. The base
//! starts at x ∈ [-1.7, -1.5], y ∈ [0.15, 0.45], heading ∈ [-0.2, 0.2] rad.
//!
//! Success: the door has been open past 60° and the base's centre is 0.6 m past the wall.
//! Failures: `missed_handle` (pressed down beside the lever), `latch_not_released` (pushed
//! the door with more than 15 N for 0.25 s while latched), `collision_with_frame` (arm or base touches the frame or
//! wall).

use rapier3d::prelude::*;

use super::{RobotView, TaskStatus, uniform};
use crate::robot::{Robot, RootMount, yaw_of};
use crate::scene::color_tag;
use crate::task::FailureReason;
use crate::world::{FLOOR, World};

/// Half the opening's width (m); the hinge is at y = -OPENING_HALF.
pub const OPENING_HALF: f32 = 0.55;
/// Door panel thickness (m).
pub const DOOR_THICKNESS: f32 = 0.04;
/// Handle angle that releases the latch (rad).
pub const LATCH_RELEASE: f32 = 0.5;
/// Door angle that counts as open (rad).
pub const OPEN_ANGLE: f32 = std::f32::consts::FRAC_PI_3;
/// How far past the wall the base centre must get (m).
pub const THROUGH_X: f32 = 0.6;
/// Lever length from pivot to tip (m) and pivot distance from the free edge.
pub const LEVER_LENGTH: f32 = 0.12;
/// Distance of the lever's pivot from the door's free edge (m).
pub const LEVER_FROM_EDGE: f32 = 0.12;
/// Colours of the scene as the cameras see it.
pub const FLOOR_RGBA: [f32; 4] = [0.45, 0.45, 0.47, 1.0];
/// Colour of the wall (RGBA in 0..1).
pub const WALL_RGBA: [f32; 4] = [0.82, 0.80, 0.74, 1.0];
/// Colour of the door frame (RGBA in 0..1).
pub const FRAME_RGBA: [f32; 4] = [0.30, 0.22, 0.16, 1.0];
/// Colour of the door panel (RGBA in 0..1).
pub const DOOR_RGBA: [f32; 4] = [0.62, 0.45, 0.28, 1.0];
/// Colour of the lever handle (RGBA in 0..1).
pub const LEVER_RGBA: [f32; 4] = [0.75, 0.75, 0.78, 1.0];
/// Contact force on the latched door that counts as pushing it (N).
const PUSH_FORCE: f32 = 15.0;
/// Largest opening of the unlatched hinge (rad).
const HINGE_MAX: f32 = 1.9;

/// The door scene and its predicate state.
#[derive(Clone, Debug)]
pub struct Door {
    /// The door panel's body, on the hinge.
    pub door: RigidBodyHandle,
    /// The lever handle's body, pivoting on the door.
    pub lever: RigidBodyHandle,
    /// The door panel's collider.
    pub door_collider: ColliderHandle,
    /// The lever handle's collider.
    pub lever_collider: ColliderHandle,
    hinge: ImpulseJointHandle,
    /// Frame posts, lintel and wall segments.
    pub frame_colliders: Vec<ColliderHandle>,
    /// Lever pivot in the world (at door angle 0).
    pub lever_pivot: Vector,
    latched: bool,
    max_door_angle: f32,
    robot_colliders: Vec<ColliderHandle>,
    /// Predicate memory: once-per-event reporting.
    press_reported: bool,
    pushing_latched_steps: u32,
    latch_push_reported: bool,
    in_frame_contact: bool,
    /// The tool came down through the lever's height near the door since it was last up.
    press_measured: bool,
    /// Distance from the tool to the lever when it last came down through the lever's height.
    attempt_miss: Option<f32>,
}

impl Door {
    /// Builds wall, frame, door and lever; the base starts on the floor in front of it.
    pub fn build(world: &mut World, rng: &mut impl rand::Rng) -> (Self, RootMount) {
        world.add_fixed(
            Pose::from_translation(Vector::new(0.0, 0.0, -0.05)),
            ColliderBuilder::cuboid(5.0, 5.0, 0.05)
                .collision_groups(FLOOR)
                .user_data(color_tag(FLOOR_RGBA)),
        );
        let mut frame_colliders = Vec::new();
        let post_half = Vector::new(0.06, 0.05, 1.05);
        for y in [-(OPENING_HALF + post_half.y), OPENING_HALF + post_half.y] {
            let (_, c) = world.add_fixed(
                Pose::from_translation(Vector::new(0.0, y, post_half.z)),
                ColliderBuilder::cuboid(post_half.x, post_half.y, post_half.z)
                    .user_data(color_tag(FRAME_RGBA)),
            );
            frame_colliders.push(c);
        }
        let (_, lintel) = world.add_fixed(
            Pose::from_translation(Vector::new(0.0, 0.0, 2.05)),
            ColliderBuilder::cuboid(post_half.x, OPENING_HALF + 2.0 * post_half.y, 0.05)
                .user_data(color_tag(FRAME_RGBA)),
        );
        frame_colliders.push(lintel);
        for sign in [-1.0, 1.0] {
            let (_, wall) = world.add_fixed(
                Pose::from_translation(Vector::new(
                    0.0,
                    sign * (OPENING_HALF + 2.0 * post_half.y + 1.0),
                    1.1,
                )),
                ColliderBuilder::cuboid(0.05, 1.0, 1.1).user_data(color_tag(WALL_RGBA)),
            );
            frame_colliders.push(wall);
        }

        // Door panel: body origin on the hinge axis, at the floor.
        let width = 2.0 * OPENING_HALF - 0.02;
        let hinge_point = Vector::new(0.0, -OPENING_HALF + 0.005, 0.0);
        let door = world.bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_translation(hinge_point))
                .can_sleep(false),
        );
        let door_collider = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(DOOR_THICKNESS / 2.0, width / 2.0, 0.97)
                .translation(Vector::new(0.0, width / 2.0, 1.0))
                .mass(15.0)
                .friction(0.6)
                .user_data(color_tag(DOOR_RGBA)),
            door,
            &mut world.bodies,
        );
        let hinge_joint = RevoluteJointBuilder::new(-Vector::Z)
            .local_anchor1(hinge_point)
            .local_anchor2(Vector::ZERO)
            .limits([0.0, 0.0])
            .motor_velocity(0.0, 2.0)
            .motor_max_force(3.0)
            .contacts_enabled(false);
        let frame_body = world.bodies.insert(RigidBodyBuilder::fixed());
        let hinge = world
            .impulse_joints
            .insert(frame_body, door, hinge_joint, true);

        // Lever on the robot's face, pivoting about x, pointing at the hinge (-y).
        let height = uniform(rng, 0.85, 0.95);
        let lever_pivot = Vector::new(
            -DOOR_THICKNESS / 2.0 - 0.05,
            OPENING_HALF - LEVER_FROM_EDGE,
            height,
        );
        let lever = world.bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_translation(lever_pivot))
                .can_sleep(false),
        );
        let lever_collider = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.012, LEVER_LENGTH / 2.0, 0.012)
                .translation(Vector::new(0.0, -LEVER_LENGTH / 2.0, 0.0))
                .mass(0.1)
                .friction(0.9)
                .user_data(color_tag(LEVER_RGBA)),
            lever,
            &mut world.bodies,
        );
        let lever_joint = RevoluteJointBuilder::new(Vector::X)
            .local_anchor1(lever_pivot - hinge_point)
            .local_anchor2(Vector::ZERO)
            .limits([0.0, 0.8])
            .motor_model(MotorModel::ForceBased)
            .motor_position(0.0, 5.0, 0.3)
            .contacts_enabled(false);
        world.impulse_joints.insert(door, lever, lever_joint, true);

        let start = Pose::from_parts(
            Vector::new(uniform(rng, -1.7, -1.5), uniform(rng, 0.15, 0.45), 0.0),
            Rotation::from_rotation_z(uniform(rng, -0.2, 0.2)),
        );
        let task = Door {
            door,
            lever,
            door_collider,
            lever_collider,
            hinge,
            frame_colliders,
            lever_pivot,
            latched: true,
            max_door_angle: 0.0,
            robot_colliders: vec![],
            press_reported: false,
            pushing_latched_steps: 0,
            latch_push_reported: false,
            in_frame_contact: false,
            press_measured: false,
            attempt_miss: None,
        };
        (task, RootMount::DifferentialDrive(start))
    }

    pub(super) fn attach_robot(&mut self, _world: &World, robot: &Robot) {
        self.robot_colliders = robot.colliders().collect();
    }

    /// Door opening angle (rad, positive away from the robot).
    pub fn door_angle(&self, world: &World) -> f32 {
        world
            .bodies
            .get(self.door)
            .map(|b| -yaw_of(b.position().rotation))
            .unwrap_or(0.0)
    }

    /// Handle angle (rad, positive pressed down).
    pub fn handle_angle(&self, world: &World) -> f32 {
        let (Some(door), Some(lever)) = (world.bodies.get(self.door), world.bodies.get(self.lever))
        else {
            return 0.0;
        };
        let relative = door.position().rotation.inverse() * lever.position().rotation;
        let tip = relative * -Vector::Y;
        (-tip.z).atan2(-tip.y)
    }

    /// World position of the lever's tip.
    pub fn lever_tip(&self, world: &World) -> Vector {
        world
            .bodies
            .get(self.lever)
            .map(|b| b.position().transform_point(-Vector::Y * LEVER_LENGTH))
            .unwrap_or(self.lever_pivot)
    }

    /// Whether the latch holds the door closed.
    pub fn is_latched(&self) -> bool {
        self.latched
    }

    fn robot_touches(&self, world: &World, others: &[ColliderHandle]) -> bool {
        self.robot_colliders
            .iter()
            .any(|&r| others.iter().any(|&o| world.touching(r, o)))
    }

    pub(super) fn evaluate(&mut self, world: &mut World, view: &RobotView) -> TaskStatus {
        let door_angle = self.door_angle(world);
        let handle = self.handle_angle(world);
        self.max_door_angle = self.max_door_angle.max(door_angle);

        // The latch: released by the handle, re-engaged when closed with the handle up.
        let should_latch = if self.latched {
            handle < LATCH_RELEASE
        } else {
            door_angle < 0.02 && handle < LATCH_RELEASE
        };
        if should_latch != self.latched {
            self.latched = should_latch;
            if let Some(joint) = world.impulse_joints.get_mut(self.hinge, true) {
                joint.data.set_limits(
                    JointAxis::AngX,
                    [0.0, if self.latched { 0.0 } else { HINGE_MAX }],
                );
            }
        }

        let base_x = view
            .robot
            .base_pose_2d(world)
            .map(|[x, _, _]| x)
            .unwrap_or(f32::NEG_INFINITY);
        let mut status = TaskStatus {
            success: self.max_door_angle >= OPEN_ANGLE && base_x >= THROUGH_X,
            failure: None,
        };

        // Frame contact: reported when it starts.
        let frame = self.frame_colliders.clone();
        let touching_frame = self.robot_touches(world, &frame);
        if touching_frame && !self.in_frame_contact {
            status.failure = Some(FailureReason::CollisionWithFrame);
        }
        self.in_frame_contact = touching_frame;

        // Pressing down beside the lever: the tool low at the lever's height band, close to
        // the door face and to the lever, while the handle did not turn.
        let tip = self.lever_tip(world);
        let tcp = view.tcp.translation;
        let near_face = tcp.x > tip.x - 0.08
            && tcp.x < 0.0
            && (tcp.y - (tip.y + LEVER_LENGTH / 2.0)).abs() < 0.25;
        if tcp.z > self.lever_pivot.z + 0.06 {
            self.press_reported = false;
            self.press_measured = false;
        }
        let touches_lever = self.robot_touches(world, &[self.lever_collider]);
        let closed = self.latched && door_angle < 0.05;
        // The attempt's distance to the lever, as the tool comes down through its height.
        if closed && near_face && tcp.z < self.lever_pivot.z && !self.press_measured {
            self.press_measured = true;
            self.attempt_miss = world.distance_to(self.lever_collider, tcp);
        }
        if closed
            && near_face
            && tcp.z < self.lever_pivot.z - 0.03
            && handle < 0.1
            && !touches_lever
            && !self.press_reported
        {
            self.press_reported = true;
            status.failure = status.failure.or(Some(FailureReason::MissedHandle));
        }

        // Pushing the latched door (more than a touch).
        let push_force: f32 = self
            .robot_colliders
            .iter()
            .map(|&r| world.contact_force(r, self.door_collider))
            .sum();
        let pushing = self.latched && push_force > PUSH_FORCE;
        self.pushing_latched_steps = if pushing {
            self.pushing_latched_steps + 1
        } else {
            0
        };
        if !self.latched {
            self.latch_push_reported = false;
        }
        if self.pushing_latched_steps >= 5 && !self.latch_push_reported {
            self.latch_push_reported = true;
            status.failure = status.failure.or(Some(FailureReason::LatchNotReleased));
        }
        status
    }

    /// How far (m) the tool was from the lever when it last came down through the lever's
    /// height at the closed door (0 on the lever); `None` before any press.
    pub fn attempt_miss(&self) -> Option<f32> {
        self.attempt_miss
    }

    /// A failure is about to happen (privileged: for scripted humans): the tool is going down
    /// beside the lever at the closed door, or the robot leans on the latched door.
    pub(super) fn failure_imminent(&self, world: &World, view: &RobotView) -> bool {
        let tcp = view.tcp.translation;
        let tip = self.lever_tip(world);
        let near_face = tcp.x > tip.x - 0.08
            && tcp.x < 0.0
            && (tcp.y - (tip.y + LEVER_LENGTH / 2.0)).abs() < 0.25;
        let beside_lever = world
            .distance_to(self.lever_collider, tcp)
            .is_some_and(|d| d > 0.03);
        let handle_up = self.handle_angle(world) < 0.1;
        let closed = self.latched && self.door_angle(world) < 0.05;
        let pressing_beside =
            closed && near_face && beside_lever && handle_up && tcp.z < self.lever_pivot.z + 0.01;
        let leaning = self.latched && self.robot_touches(world, &[self.door_collider]);
        pressing_beside || leaning
    }

    /// The step the task's failures threaten is behind: the latch is released and the door
    /// ajar (privileged: a scripted corrector hands back on it).
    pub(super) fn critical_step_done(&self, world: &World) -> bool {
        !self.latched && self.door_angle(world) > 0.3
    }

    pub(super) fn privileged_values(&self, world: &World) -> Vec<(String, f32)> {
        vec![
            ("door_angle".to_string(), self.door_angle(world)),
            ("handle_angle".to_string(), self.handle_angle(world)),
            ("latched".to_string(), if self.latched { 1.0 } else { 0.0 }),
            ("max_door_angle".to_string(), self.max_door_angle),
        ]
    }
}
