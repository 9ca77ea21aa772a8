//! The controllers that turn a teleop command ([`tandem_command`]) into joint motor targets.
//!
//! [`ArmController`] is a resolved-rate end-effector controller: the commanded twist moves a
//! desired tool pose, and damped least squares on the multibody Jacobian (evaluated at the
//! joint *targets*, so gravity sag does not feed back into the command) turns the pose error
//! into joint targets, with a nullspace pull towards a home posture and the joints' position
//! and velocity limits respected.

use rapier3d::prelude::nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};

use crate::description::{JointKind, RobotDescription};
use crate::robot::Robot;
use crate::world::World;

/// Tuning of the end-effector controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IkParams {
    /// Largest tool translation one control step may command (m); a protocol parameter.
    pub max_translation_per_step: f32,
    /// Largest tool rotation one control step may command (rad).
    pub max_rotation_per_step: f32,
    /// Damping added everywhere (keeps the solve well posed).
    pub min_damping: f32,
    /// Damping reached at a singularity.
    pub max_damping: f32,
    /// Manipulability below which damping rises towards `max_damping`.
    pub manipulability_threshold: f32,
    /// Gain of the nullspace pull towards the home posture (1/s).
    pub nullspace_gain: f32,
    /// Joint targets stay this far inside the position limits (rad or m).
    pub limit_margin: f32,
}

impl Default for IkParams {
    fn default() -> Self {
        Self {
            max_translation_per_step: 0.05,
            max_rotation_per_step: 0.5,
            min_damping: 1e-3,
            max_damping: 0.08,
            manipulability_threshold: 0.02,
            nullspace_gain: 1.0,
            limit_margin: 0.02,
        }
    }
}

/// Turns twist commands into arm joint targets.
#[derive(Clone, Debug)]
pub struct ArmController {
    /// Arm joints (indices into [`Robot::joints`]) from the root to the tool.
    pub arm_joints: Vec<usize>,
    /// The link carrying the tool centre point.
    pub tcp_link: usize,
    /// Tuning of the damped-least-squares solve and the per-step limits.
    pub params: IkParams,
    /// Home posture of the arm joints (the nullspace target).
    pub home: Vec<f32>,
    /// Current joint targets of the arm joints.
    targets: Vec<f32>,
    /// Desired tool pose (world frame).
    desired: Pose,
}

impl ArmController {
    /// A controller for the movable, non-mimic joints on the chain from the root to `tcp_link`,
    /// starting at the robot's current joint positions. `home` has one entry per robot joint
    /// ([`Robot::joints`] order); the arm joints' entries are the nullspace target.
    pub fn new(
        world: &World,
        robot: &Robot,
        tcp_link: usize,
        home: &[f32],
        params: IkParams,
    ) -> Self {
        let chain = robot.description.chain_to(tcp_link);
        let arm_joints: Vec<usize> = robot
            .joints()
            .iter()
            .enumerate()
            .filter(|(_, j)| {
                !j.is_mimic && chain.contains(&robot.description.joints[j.description_index].child)
            })
            .map(|(i, _)| i)
            .collect();
        let q = robot.joint_positions(world);
        let targets: Vec<f32> = arm_joints.iter().map(|&i| q[i]).collect();
        let home = arm_joints
            .iter()
            .map(|&i| home.get(i).copied().unwrap_or(q[i]))
            .collect();
        let mut controller = Self {
            arm_joints,
            tcp_link,
            params,
            home,
            targets,
            desired: Pose::IDENTITY,
        };
        controller.desired = controller.target_tool_pose(world, robot);
        controller
    }

    /// The arm joints' current targets.
    pub fn targets(&self) -> &[f32] {
        &self.targets
    }

    /// The desired tool pose the controller is steering to.
    pub fn desired_tool_pose(&self) -> Pose {
        self.desired
    }

    /// Tool pose the joint targets put the tool at (forward kinematics of the targets).
    pub fn target_tool_pose(&self, world: &World, robot: &Robot) -> Pose {
        let q = self.full_targets(world, robot);
        robot
            .jacobian_at(world, self.tcp_link, Pose::IDENTITY, &q, &self.arm_joints)
            .map(|(pose, _)| pose)
            .unwrap_or_else(|| robot.link_pose(world, self.tcp_link))
    }

    fn full_targets(&self, world: &World, robot: &Robot) -> Vec<f32> {
        let mut q = robot.joint_positions(world);
        for (&joint, &target) in self.arm_joints.iter().zip(&self.targets) {
            q[joint] = target;
        }
        q
    }

    /// Applies one control period (`dt` seconds) of `command` and sets the joint motors.
    pub fn apply(&mut self, world: &mut World, robot: &Robot, command: &TeleopCommand, dt: f32) {
        let previous = self.targets.clone();
        self.move_desired(world, robot, command, dt);
        self.solve(world, robot, dt);
        for (k, &index) in self.arm_joints.iter().enumerate() {
            let velocity = (self.targets[k] - previous[k]) / dt;
            robot.set_joint_target(world, index, self.targets[k], velocity);
        }
    }

    /// Rotation from a command frame to the world, as commands are applied now.
    pub fn frame_rotation(&self, world: &World, robot: &Robot, frame: CommandFrame) -> Rotation {
        match frame {
            CommandFrame::World => Rotation::IDENTITY,
            CommandFrame::Base => robot.link_pose(world, 0).rotation,
            CommandFrame::Tool => self.desired.rotation,
        }
    }

    /// What of `command` this controller moves the tool by in one period of `dt` seconds: its
    /// twist shortened, direction kept, to the per-step translation and rotation limits
    /// (a non-finite part is left for [`ArmController::apply`] to ignore). Executing either
    /// moves the tool alike; the engine executes and records this one, so an episode holds the
    /// motion that ran rather than, say, a network's outputs of tens of m/s.
    pub fn executable(&self, command: &TeleopCommand, dt: f32) -> TeleopCommand {
        let within = |v: [f32; 3], per_step: f32| {
            let most = per_step / dt;
            let length = Vector::from(v).length();
            if length > most {
                v.map(|x| x * (most / length))
            } else {
                v
            }
        };
        TeleopCommand {
            linear: within(command.linear, self.params.max_translation_per_step),
            angular: within(command.angular, self.params.max_rotation_per_step),
            ..*command
        }
    }

    /// Moves the desired pose by the commanded twist, clamped per step.
    fn move_desired(&mut self, world: &World, robot: &Robot, command: &TeleopCommand, dt: f32) {
        let frame_rotation = self.frame_rotation(world, robot, command.frame);
        let finite = |v: [f32; 3]| {
            let v = Vector::from(v);
            if v.is_finite() { v } else { Vector::ZERO }
        };
        let translation = (frame_rotation * finite(command.linear) * dt)
            .clamp_length_max(self.params.max_translation_per_step);
        let rotation = (frame_rotation * finite(command.angular) * dt)
            .clamp_length_max(self.params.max_rotation_per_step);
        self.desired.translation += translation;
        self.desired.rotation =
            (Rotation::from_scaled_axis(rotation) * self.desired.rotation).normalize();
    }

    /// Damped-least-squares steps from the current targets towards the desired pose.
    fn solve(&mut self, world: &World, robot: &Robot, dt: f32) {
        const ITERATIONS: usize = 3;
        let n = self.arm_joints.len();
        let mut q_full = self.full_targets(world, robot);
        let start = self.targets.clone();
        for _ in 0..ITERATIONS {
            let Some((pose, j)) = robot.jacobian_at(
                world,
                self.tcp_link,
                Pose::IDENTITY,
                &q_full,
                &self.arm_joints,
            ) else {
                return;
            };
            let e_lin = self.desired.translation - pose.translation;
            let e_ang = (self.desired.rotation * pose.rotation.inverse()).to_scaled_axis();
            let error = Vector6::new(e_lin.x, e_lin.y, e_lin.z, e_ang.x, e_ang.y, e_ang.z);
            if error.norm() < 1e-5 {
                break;
            }
            let p = &self.params;
            let dq = if (1..6).contains(&n) {
                // Fewer joints than a pose has freedoms (LeRobot's five-joint SO-100): the tool's
                // position first, its orientation as well as what is left allows.
                let jd = DMatrix::from_fn(6, n, |r, c| j[(r, c)]);
                position_first(&jd, &error, p)
            } else {
                self.full_pose_step(&j, &error, dt)
            };
            let Some(dq) = dq else {
                return;
            };
            for k in 0..n {
                let spec = &robot.joints()[self.arm_joints[k]];
                let max_step = spec.max_velocity * dt;
                let proposed = self.targets[k] + dq[k];
                let limited = proposed.clamp(start[k] - max_step, start[k] + max_step);
                self.targets[k] = self.clamp_to_limits(robot, k, limited);
                q_full[self.arm_joints[k]] = self.targets[k];
            }
        }
        // Anti-windup: never let the desired pose run away from what the arm can reach.
        self.limit_windup(world, robot);
    }

    /// One damped-least-squares step on the whole pose (six or more joints), with the
    /// nullspace pulled towards the home posture.
    fn full_pose_step(
        &self,
        j: &rapier3d::prelude::nalgebra::Matrix6xX<f32>,
        error: &Vector6<f32>,
        dt: f32,
    ) -> Option<DVector<f32>> {
        let n = self.arm_joints.len();
        let jjt = j * j.transpose();
        let manipulability = jjt.determinant().max(0.0).sqrt();
        let p = &self.params;
        let lambda2 = damping(manipulability, p);
        let chol = (jjt + Matrix6::identity() * lambda2).cholesky()?;
        // J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹, from one 6×6 inverse.
        let jt_inv = j.transpose() * chol.inverse();
        let pinv: DMatrix<f32> = DMatrix::from_fn(n, 6, |r, c| jt_inv[(r, c)]);
        let mut dq = &pinv * DVector::from_column_slice(error.as_slice());
        let posture = DVector::from_fn(n, |k, _| {
            self.home.get(k).map(|h| h - self.targets[k]).unwrap_or(0.0) * p.nullspace_gain * dt
        });
        let jd = DMatrix::from_fn(6, n, |r, c| j[(r, c)]);
        let nullspace = DMatrix::<f32>::identity(n, n) - &pinv * jd;
        dq += nullspace * posture;
        Some(dq)
    }

    /// Clamps the desired pose to within a step's reach of the pose the targets achieve.
    fn limit_windup(&mut self, world: &World, robot: &Robot) {
        let achieved = self.target_tool_pose(world, robot);
        let lag = self.desired.translation - achieved.translation;
        self.desired.translation =
            achieved.translation + lag.clamp_length_max(self.params.max_translation_per_step);
        let lag_rot = (self.desired.rotation * achieved.rotation.inverse()).to_scaled_axis();
        self.desired.rotation = (Rotation::from_scaled_axis(
            lag_rot.clamp_length_max(self.params.max_rotation_per_step),
        ) * achieved.rotation)
            .normalize();
    }

    fn clamp_to_limits(&self, robot: &Robot, k: usize, value: f32) -> f32 {
        let [lo, hi] = robot.joints()[self.arm_joints[k]].limits;
        let m = self.params.limit_margin;
        if lo.is_finite() && hi.is_finite() {
            // A range narrower than the two margins (a URDF's) holds its middle.
            let (lo, hi) = if hi - lo > 2.0 * m {
                (lo + m, hi - m)
            } else {
                let middle = 0.5 * (lo + hi);
                (middle, middle)
            };
            value.clamp(lo, hi)
        } else {
            value
        }
    }
}

/// The squared damping of a least-squares step at this manipulability: the minimum, rising
/// towards the maximum as the manipulability falls below its threshold.
fn damping(manipulability: f32, p: &IkParams) -> f32 {
    let singular = if manipulability < p.manipulability_threshold {
        1.0 - manipulability / p.manipulability_threshold
    } else {
        0.0
    };
    p.min_damping.powi(2) + (p.max_damping * singular).powi(2)
}

/// A damped pseudo-inverse `Aᵀ (A Aᵀ + λ² I)⁻¹` of a wide matrix `a` (rows ≤ columns).
fn damped_pinv(a: &DMatrix<f32>, lambda2: f32) -> Option<DMatrix<f32>> {
    let rows = a.nrows();
    let inverse = (a * a.transpose() + DMatrix::identity(rows, rows) * lambda2).try_inverse()?;
    Some(a.transpose() * inverse)
}

/// One least-squares step for an arm with fewer than six joints (the controller's, and the
/// reach measured for a profile): the position error first
/// (damped as the full solve is, on the position's manipulability), then the orientation
/// error within the motions that leave the position alone.
pub(crate) fn position_first(
    j: &DMatrix<f32>,
    error: &Vector6<f32>,
    p: &IkParams,
) -> Option<DVector<f32>> {
    let n = j.ncols();
    let jp = j.rows(0, 3).into_owned();
    let jo = j.rows(3, 3).into_owned();
    let e_lin = DVector::from_column_slice(&error.as_slice()[0..3]);
    let e_ang = DVector::from_column_slice(&error.as_slice()[3..6]);
    let manipulability = (&jp * jp.transpose()).determinant().max(0.0).sqrt();
    let jp_pinv = damped_pinv(&jp, damping(manipulability, p))?;
    let dq_position = &jp_pinv * e_lin;
    // The motions that leave the position alone, from the exact pseudo-inverse (a damped
    // one leaks orientation corrections into the position, which then stalls short).
    let exact = jp.clone().pseudo_inverse(1e-6).ok()?;
    let nullspace = DMatrix::<f32>::identity(n, n) - exact * &jp;
    let jo_free = &jo * &nullspace;
    let jo_pinv = damped_pinv(&jo_free, p.max_damping.powi(2))?;
    let dq_orientation = &nullspace * (jo_pinv * (e_ang - &jo * &dq_position));
    Some(dq_position + dq_orientation)
}

/// A parallel gripper driven through one (driver) joint; the other fingers follow by mimic.
#[derive(Clone, Debug)]
pub struct GripperController {
    /// The driver joint (index into [`Robot::joints`]).
    pub driver: usize,
    /// Every finger joint, driver included.
    pub fingers: Vec<usize>,
    /// Fully open width (m).
    pub max_width: f32,
    /// Force (N) or torque (N·m) limit of the closing motor.
    pub grasp_force: f32,
    opening: Opening,
    width_target: f32,
}

/// How a gripper's opening is read from, and set through, its driver joint.
#[derive(Clone, Debug)]
enum Opening {
    /// Prismatic fingers (a Panda hand): the opening is the sum of the finger positions,
    /// each finger taking an equal share.
    FingerSum,
    /// A revolute driver moving a linkage (UFactory's, Robotiq's grippers): the opening is
    /// the distance between the two finger pads less its value closed, tabulated over the
    /// driver's range from the description's kinematics: `(driver position, opening)`,
    /// ordered by position, the opening changing steadily along it. A single revolute jaw
    /// (an SO-100's) has the same table, read from the jaws' geometry ([`crate::jaw`]).
    Linkage(Vec<[f32; 2]>),
}

/// Positions of a linkage driver tabulated between its limits.
const LINKAGE_SAMPLES: usize = 64;

impl GripperController {
    /// Default grasp force limit (N), well within a Panda hand's 70 N continuous force.
    pub const DEFAULT_GRASP_FORCE: f32 = 20.0;

    /// A gripper on `driver` and the joints that mimic it, starting open. A revolute driver
    /// must open and close its fingers steadily over its range (the reason is the error).
    pub fn new(robot: &Robot, driver: usize) -> Result<Self, String> {
        let description = &robot.description;
        let driver_description = robot.joints()[driver].description_index;
        let fingers: Vec<usize> = robot
            .joints()
            .iter()
            .enumerate()
            .filter(|(i, j)| {
                *i == driver
                    || description.joints[j.description_index]
                        .mimic
                        .is_some_and(|(t, _, _)| t == driver_description)
            })
            .map(|(i, _)| i)
            .collect();
        let opening = match description.joints[driver_description].kind {
            JointKind::Revolute { .. }
                if crate::jaw::is_single_jaw(description, driver_description) =>
            {
                Opening::Linkage(crate::jaw::measure(description, driver_description)?.table)
            }
            JointKind::Revolute { .. } => Opening::Linkage(linkage_table(
                description,
                driver_description,
                robot.joints()[driver].limits,
            )?),
            _ => Opening::FingerSum,
        };
        let max_width = match &opening {
            Opening::FingerSum => fingers.iter().map(|&f| robot.joints()[f].limits[1]).sum(),
            Opening::Linkage(table) => table.iter().map(|[_, w]| *w).fold(0.0, f32::max),
        };
        Ok(Self {
            driver,
            fingers,
            max_width,
            grasp_force: Self::DEFAULT_GRASP_FORCE,
            opening,
            width_target: max_width,
        })
    }

    /// The driver's position that opens the gripper fully.
    pub fn open_position(&self, robot: &Robot) -> f32 {
        match &self.opening {
            Opening::FingerSum => robot.joints()[self.driver].limits[1],
            Opening::Linkage(_) => self.driver_position_for(self.max_width),
        }
    }

    /// The driver position that gives `width` (m), clamped to the gripper's range.
    fn driver_position_for(&self, width: f32) -> f32 {
        match &self.opening {
            Opening::FingerSum => width / self.fingers.len() as f32,
            Opening::Linkage(table) => interpolate(table, 1, 0, width),
        }
    }

    /// The commanded opening width (m).
    pub fn width_target(&self) -> f32 {
        self.width_target
    }

    /// The measured opening width (m).
    pub fn width(&self, world: &World, robot: &Robot) -> f32 {
        let q = robot.joint_positions(world);
        match &self.opening {
            Opening::FingerSum => self.fingers.iter().map(|&f| q[f]).sum(),
            Opening::Linkage(table) => interpolate(table, 0, 1, q[self.driver]),
        }
    }

    /// The opening width (m) `command` would set as the target now.
    pub fn target_for(&self, command: GripperCommand) -> f32 {
        match command {
            GripperCommand::Hold => self.width_target,
            GripperCommand::Open => self.max_width,
            GripperCommand::Close => 0.0,
            GripperCommand::Opening(f) if f.is_finite() => f.clamp(0.0, 1.0) * self.max_width,
            GripperCommand::Opening(_) => self.width_target,
        }
    }

    /// Applies a gripper command and sets the finger motor.
    pub fn apply(&mut self, world: &mut World, robot: &Robot, command: GripperCommand) {
        self.width_target = self.target_for(command);
        let position = self.driver_position_for(self.width_target);
        robot.set_joint_target(world, self.driver, position, 0.0);
        robot.set_joint_max_force(world, self.driver, self.grasp_force);
    }
}

/// A linkage gripper's `(driver position, opening)` table: the two finger pads are the pair
/// of the fingers' leaf links whose distance changes most over the driver's range (each
/// mimic joint at its coupling, every other joint at zero); the opening is their distance
/// less its smallest value.
fn linkage_table(
    d: &RobotDescription,
    driver: usize,
    [lo, hi]: [f32; 2],
) -> Result<Vec<[f32; 2]>, String> {
    let name = &d.joints[driver].name;
    let value = |q: f32| {
        move |j: usize| match d.joints[j].mimic {
            _ if j == driver => q,
            Some((t, multiplier, offset)) if t == driver => multiplier * q + offset,
            _ => 0.0,
        }
    };
    let moved = |j: usize| j == driver || d.joints[j].mimic.is_some_and(|(t, _, _)| t == driver);
    // Links carried by the driver or a follower, with nothing movable below them.
    let pads: Vec<usize> = (1..d.links.len())
        .filter(|&l| d.chain_to(l).iter().skip(1).any(|&c| moved(c - 1)))
        .filter(|&l| !d.joints.iter().any(|j| j.is_movable() && j.parent == l))
        .collect();
    let at = |link: usize, q: f32| d.link_pose_at(link, value(q)).translation;
    let distance = |a: usize, b: usize, q: f32| (at(a, q) - at(b, q)).length();
    let mut best: Option<(usize, usize, f32)> = None;
    for (i, &a) in pads.iter().enumerate() {
        for &b in &pads[i + 1..] {
            let range = (distance(a, b, hi) - distance(a, b, lo)).abs();
            if best.is_none_or(|(_, _, r)| range > r) {
                best = Some((a, b, range));
            }
        }
    }
    let Some((a, b, range)) = best.filter(|(_, _, r)| *r > 1e-3) else {
        return Err(format!(
            "gripper joint `{name}` moves no two fingers apart over its range [{lo}, {hi}]"
        ));
    };
    let samples: Vec<[f32; 2]> = (0..LINKAGE_SAMPLES)
        .map(|k| {
            let q = lo + (hi - lo) * k as f32 / (LINKAGE_SAMPLES - 1) as f32;
            [q, distance(a, b, q)]
        })
        .collect();
    let rising = samples[LINKAGE_SAMPLES - 1][1] > samples[0][1];
    if samples
        .windows(2)
        .any(|w| (w[1][1] > w[0][1]) != rising && (w[1][1] - w[0][1]).abs() > 1e-6)
    {
        return Err(format!(
            "gripper joint `{name}`: the fingers `{}` and `{}` do not open steadily over its range [{lo}, {hi}] ({range:.3} m)",
            d.links[a].name, d.links[b].name
        ));
    }
    let closed = samples.iter().map(|s| s[1]).fold(f32::INFINITY, f32::min);
    Ok(samples.into_iter().map(|[q, w]| [q, w - closed]).collect())
}

/// Linear interpolation in a table of monotone columns: column `to` at `x` in column `from`
/// (clamped to the table's ends).
fn interpolate(table: &[[f32; 2]], from: usize, to: usize, x: f32) -> f32 {
    let (Some(first), Some(last)) = (table.first(), table.last()) else {
        return 0.0;
    };
    let rising = last[from] >= first[from];
    for w in table.windows(2) {
        let (a, b) = (w[0], w[1]);
        let inside = if rising {
            (a[from]..=b[from]).contains(&x)
        } else {
            (b[from]..=a[from]).contains(&x)
        };
        if inside && a[from] != b[from] {
            let t = (x - a[from]) / (b[from] - a[from]);
            return a[to] + t * (b[to] - a[to]);
        }
    }
    // Outside the table: the nearer end.
    if (x - first[from]).abs() <= (x - last[from]).abs() {
        first[to]
    } else {
        last[to]
    }
}
