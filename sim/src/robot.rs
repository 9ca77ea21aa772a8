//! A robot built into the physics world from its description: one rapier multibody whose
//! links are the URDF links (links joined by fixed joints merged into one body), with
//! force-based position motors on every movable joint.

use std::sync::Arc;

use rapier3d::prelude::nalgebra::DVector;
use rapier3d::prelude::*;

use crate::description::{JointKind, RobotDescription, Shape};
use crate::world::{ROBOT_ON_FLOOR, World};

/// How the robot's root link is attached to the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RootMount {
    /// Bolted to the world at this pose (an arm on a table).
    Fixed(Pose),
    /// Free to move in 6-D (a robot dropped into the scene).
    Floating(Pose),
    /// A differential-drive base on the floor, starting at this pose: the root moves in x, y
    /// and yaw, driven by (v, ω) velocity commands.
    DifferentialDrive(Pose),
}

/// Default motor stiffness per unit of effort limit (N·m/rad per N·m): 87 N·m joints get
/// 8,700 N·m/rad, which keeps the gravity sag of a Panda-sized arm under 0.005 rad.
const STIFFNESS_PER_EFFORT: f32 = 100.0;
/// Motor damping as a fraction of stiffness (a 50 ms time constant).
const DAMPING_PER_STIFFNESS: f32 = 0.05;
/// Stiffness for joints whose URDF gives no effort limit.
const DEFAULT_STIFFNESS: f32 = 2_000.0;
/// Reflected rotor inertia added to every revolute joint (kg·m²): keeps the light distal
/// joints of an arm well-conditioned at stiff gains.
const ARMATURE: f32 = 0.1;
/// Mass given to links the URDF leaves massless but that must move (kg).
const PLACEHOLDER_MASS: f32 = 0.01;
/// Base drive: velocity-motor gain (N per m/s) and force limit (N) of the planar joint.
const BASE_DRIVE_GAIN: f32 = 4_000.0;
const BASE_DRIVE_FORCE: f32 = 800.0;

/// A movable joint of the built robot.
#[derive(Clone, Debug)]
pub struct RobotJoint {
    /// The joint's name from the URDF.
    pub name: String,
    /// Index in [`RobotDescription::joints`].
    pub description_index: usize,
    /// Multibody link that this joint moves.
    link_id: usize,
    /// Which axis of the rapier joint is free.
    axis: JointAxis,
    /// Index in the multibody's generalized coordinates.
    pub dof: usize,
    /// Position limits (rad or m); infinite for continuous joints.
    pub limits: [f32; 2],
    /// Speed limit (rad/s or m/s); infinite when the URDF gives none.
    pub max_velocity: f32,
    /// Effort limit, which caps the motor's force (N·m or N); infinite when the URDF gives none.
    pub max_effort: f32,
    /// Stiffness of the position motor (N·m/rad or N/m).
    pub stiffness: f32,
    /// Damping of the position motor (N·m·s/rad or N·s/m).
    pub damping: f32,
    /// True for joints that follow another through a URDF `<mimic>` coupling (not commanded).
    pub is_mimic: bool,
}

/// Where a URDF link lives in the physics world.
#[derive(Clone, Copy, Debug)]
struct LinkPlacement {
    body: RigidBodyHandle,
    /// The link's frame in its body's frame (identity unless merged by a fixed joint).
    in_body: Pose,
}

/// The robot in the world: handles to its bodies and joints, and its state.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The description the robot was built from.
    pub description: Arc<RobotDescription>,
    /// How the root link is attached to the world.
    pub mount: RootMount,
    placements: Vec<LinkPlacement>,
    /// One collider list per URDF link (in link order).
    link_colliders: Vec<Vec<ColliderHandle>>,
    joints: Vec<RobotJoint>,
    /// Any body of the multibody, to find it in the joint set (None for a single-body robot).
    multibody_key: Option<RigidBodyHandle>,
    root_body: RigidBodyHandle,
    /// Generalized index of the base's x, y, yaw coordinates (differential drive only).
    base_dofs: Option<[usize; 3]>,
    base_link_id: usize,
}

impl Robot {
    /// Builds `description` into `world`, attached as `mount` says, with joints at zero.
    ///
    /// Fails only when a collision mesh is degenerate (no volume to collide with).
    #[expect(
        clippy::too_many_lines,
        reason = "the multibody is built link by link in one walk of the tree: bodies, colliders, joints and motors share the walk's maps"
    )]
    pub fn build(
        world: &mut World,
        description: Arc<RobotDescription>,
        mount: RootMount,
    ) -> Result<Self, BuildError> {
        let d = &description;
        // Group links joined by fixed joints into one rigid body.
        let mut placements: Vec<LinkPlacement> = Vec::with_capacity(d.links.len());
        let mut body_mass: Vec<(RigidBodyHandle, MassProperties)> = Vec::new();
        for (i, link) in d.links.iter().enumerate() {
            let merged_into = d.parent_joint(i).filter(|j| !j.is_movable()).map(|j| {
                let parent = placements[j.parent];
                LinkPlacement {
                    body: parent.body,
                    in_body: parent.in_body * j.origin,
                }
            });
            let placement = merged_into.unwrap_or_else(|| {
                let is_root = i == 0;
                let builder = match mount {
                    RootMount::Fixed(pose) if is_root => RigidBodyBuilder::fixed().pose(pose),
                    RootMount::Floating(pose) | RootMount::DifferentialDrive(pose) if is_root => {
                        RigidBodyBuilder::dynamic().pose(pose)
                    }
                    _ => RigidBodyBuilder::dynamic(),
                };
                let body = world.bodies.insert(builder.can_sleep(false));
                body_mass.push((body, MassProperties::default()));
                LinkPlacement {
                    body,
                    in_body: Pose::IDENTITY,
                }
            });
            if let Some(inertial) = &link.inertial {
                let m = inertial.inertia;
                let tensor = Matrix::from_cols(
                    Vector::new(m[0][0], m[1][0], m[2][0]),
                    Vector::new(m[0][1], m[1][1], m[2][1]),
                    Vector::new(m[0][2], m[1][2], m[2][2]),
                );
                let props =
                    MassProperties::with_inertia_matrix(Vector::ZERO, inertial.mass, tensor)
                        .transform_by(&(placement.in_body * inertial.origin));
                if let Some(entry) = body_mass.iter_mut().find(|(b, _)| *b == placement.body) {
                    entry.1 += props;
                }
            }
            placements.push(placement);
        }
        for (body, props) in body_mass {
            let props = if props.mass() > 0.0 {
                props
            } else {
                MassProperties::new(
                    Vector::ZERO,
                    PLACEHOLDER_MASS,
                    Vector::splat(PLACEHOLDER_MASS * 1e-3),
                )
            };
            if let Some(rb) = world.bodies.get_mut(body) {
                rb.set_additional_mass_properties(props, false);
            }
        }

        // Colliders (massless: the URDF inertials above carry the mass).
        let mut link_colliders = Vec::with_capacity(d.links.len());
        for (link, placement) in d.links.iter().zip(&placements) {
            let mut handles = Vec::new();
            for geometry in &link.collisions {
                let (shape, local) =
                    collision_shape(&geometry.shape).ok_or_else(|| BuildError::DegenerateMesh {
                        file: d.source.clone(),
                        link: link.name.clone(),
                    })?;
                let mut collider = ColliderBuilder::new(shape)
                    .position(placement.in_body * geometry.origin * local)
                    .density(0.0)
                    .friction(1.0);
                if matches!(mount, RootMount::DifferentialDrive(_)) {
                    collider = collider.collision_groups(ROBOT_ON_FLOOR);
                }
                handles.push(world.colliders.insert_with_parent(
                    collider,
                    placement.body,
                    &mut world.bodies,
                ));
            }
            link_colliders.push(handles);
        }

        // The base's planar drive joint, from a fixed anchor at the world origin.
        let root_body = placements[0].body;
        if let RootMount::DifferentialDrive(pose) = mount {
            let anchor = world.bodies.insert(RigidBodyBuilder::fixed());
            let planar = GenericJointBuilder::new(
                JointAxesMask::LIN_Z | JointAxesMask::ANG_X | JointAxesMask::ANG_Y,
            )
            .local_frame1(pose)
            .local_frame2(Pose::IDENTITY)
            .contacts_enabled(false)
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .motor_model(JointAxis::LinY, MotorModel::ForceBased)
            .motor_model(JointAxis::AngZ, MotorModel::ForceBased)
            .build();
            world
                .multibody_joints
                .insert(anchor, root_body, planar, true);
        }

        // Movable joints as multibody joints with position motors.
        let mut joints = Vec::new();
        let mut inserted_any = matches!(mount, RootMount::DifferentialDrive(_));
        for (j, joint) in d.joints.iter().enumerate() {
            let (axis_vec, free_axis, locked, limits) = match joint.kind {
                JointKind::Fixed => continue,
                JointKind::Revolute { axis, limits } => (
                    axis,
                    JointAxis::AngX,
                    JointAxesMask::LOCKED_REVOLUTE_AXES,
                    limits.unwrap_or([f32::NEG_INFINITY, f32::INFINITY]),
                ),
                JointKind::Prismatic { axis, limits } => (
                    axis,
                    JointAxis::LinX,
                    JointAxesMask::LOCKED_PRISMATIC_AXES,
                    limits,
                ),
            };
            let parent = placements[joint.parent];
            let child = placements[joint.child];
            let axis_frame = Pose::from_rotation(Rotation::from_rotation_arc(Vector::X, axis_vec));
            let stiffness = if joint.effort.is_finite() {
                STIFFNESS_PER_EFFORT * joint.effort
            } else {
                DEFAULT_STIFFNESS
            };
            let damping = DAMPING_PER_STIFFNESS * stiffness;
            let mut builder = GenericJointBuilder::new(locked)
                .local_frame1(parent.in_body * joint.origin * axis_frame)
                .local_frame2(axis_frame)
                .contacts_enabled(false);
            if limits[0].is_finite() && limits[1].is_finite() {
                builder = builder.limits(free_axis, limits);
            }
            if joint.mimic.is_none() {
                builder = builder
                    .motor_model(free_axis, MotorModel::ForceBased)
                    .motor_position(free_axis, 0.0, stiffness, damping)
                    .motor_max_force(free_axis, joint.effort);
            }
            world
                .multibody_joints
                .insert(parent.body, child.body, builder.build(), true);
            inserted_any = true;
            joints.push(RobotJoint {
                name: joint.name.clone(),
                description_index: j,
                link_id: 0,
                axis: free_axis,
                dof: 0,
                limits,
                max_velocity: joint.velocity,
                max_effort: joint.effort,
                stiffness,
                damping,
                is_mimic: joint.mimic.is_some(),
            });
        }

        let mut robot = Robot {
            description: description.clone(),
            mount,
            placements,
            link_colliders,
            joints,
            multibody_key: inserted_any.then_some(root_body),
            root_body,
            base_dofs: None,
            base_link_id: 0,
        };
        robot.finish_multibody(world);
        Ok(robot)
    }

    /// Reads link ids and dof indices back from rapier, adds mimic couplings, armature and
    /// damping, and turns self-collision off (adjacent links overlap at the joints).
    fn finish_multibody(&mut self, world: &mut World) {
        let Some(key) = self.multibody_key else {
            return;
        };
        let link_of = |world: &World, body: RigidBodyHandle| {
            world.multibody_joints.rigid_body_link(body).copied()
        };
        let Some(root_link) = link_of(world, key) else {
            return;
        };
        for joint in &mut self.joints {
            let child =
                self.placements[self.description.joints[joint.description_index].child].body;
            if let Some(link) = link_of(world, child) {
                joint.link_id = link.id;
            }
        }
        let base_link = matches!(self.mount, RootMount::DifferentialDrive(_))
            .then(|| link_of(world, self.root_body))
            .flatten();
        let World {
            multibody_joints,
            bodies,
            ..
        } = world;
        let Some(multibody) = multibody_joints.get_multibody_mut(root_link.multibody) else {
            return;
        };
        // Settles the root's degrees of freedom (a fixed root has none), so that the
        // generalized indices read below are final.
        multibody.forward_kinematics(bodies, true);
        multibody.set_self_contacts_enabled(false);
        for joint in &mut self.joints {
            if let Some(link) = multibody.link(joint.link_id) {
                joint.dof = link.assembly_id();
            }
        }
        if let Some(base) = base_link {
            self.base_link_id = base.id;
            if let Some(link) = multibody.link(base.id) {
                let first = link.assembly_id();
                self.base_dofs = Some([first, first + 1, first + 2]);
            }
        }
        for joint in &self.joints {
            let description = &self.description.joints[joint.description_index];
            multibody.damping_mut()[joint.dof] = description.damping;
            if joint.axis == JointAxis::AngX {
                multibody.armature_mut()[joint.dof] = ARMATURE;
            }
            if let Some((target, multiplier, offset)) = description.mimic {
                let Some(driver) = self.joints.iter().find(|j| j.description_index == target)
                else {
                    continue;
                };
                multibody.add_dof_coupling(MultibodyDofCoupling {
                    link1: driver.link_id,
                    dof1: 0,
                    axis1: driver.axis as usize,
                    link2: joint.link_id,
                    dof2: 0,
                    axis2: joint.axis as usize,
                    coeff: multiplier,
                    offset,
                });
            }
        }
    }

    /// The movable joints, in URDF order.
    pub fn joints(&self) -> &[RobotJoint] {
        &self.joints
    }

    /// Index (into [`Self::joints`]) of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    fn multibody<'w>(&self, world: &'w World) -> Option<&'w Multibody> {
        let link = world
            .multibody_joints
            .rigid_body_link(self.multibody_key?)?;
        world.multibody_joints.get_multibody(link.multibody)
    }

    fn multibody_mut<'w>(&self, world: &'w mut World) -> Option<&'w mut Multibody> {
        let link = *world
            .multibody_joints
            .rigid_body_link(self.multibody_key?)?;
        world.multibody_joints.get_multibody_mut(link.multibody)
    }

    /// Position of every movable joint (rad or m), in [`Self::joints`] order.
    pub fn joint_positions(&self, world: &World) -> Vec<f32> {
        let Some(mb) = self.multibody(world) else {
            return vec![];
        };
        self.joints
            .iter()
            .map(|j| {
                mb.link(j.link_id)
                    .map(|l| l.joint().coords()[j.axis as usize])
                    .unwrap_or(0.0)
            })
            .collect()
    }

    /// Velocity of every movable joint (rad/s or m/s), in [`Self::joints`] order.
    pub fn joint_velocities(&self, world: &World) -> Vec<f32> {
        let Some(mb) = self.multibody(world) else {
            return vec![];
        };
        let v = mb.generalized_velocity();
        self.joints.iter().map(|j| v[j.dof]).collect()
    }

    /// Sets the position motor of joint `index` to `position` with feed-forward `velocity`.
    pub fn set_joint_target(&self, world: &mut World, index: usize, position: f32, velocity: f32) {
        let joint = &self.joints[index];
        if joint.is_mimic {
            return;
        }
        let (stiffness, damping) = (joint.stiffness, joint.damping);
        if let Some(link) = self
            .multibody_mut(world)
            .and_then(|mb| mb.link_mut(joint.link_id))
        {
            link.joint
                .data
                .set_motor(joint.axis, position, velocity, stiffness, damping);
        }
    }

    /// Limits the force of joint `index`'s motor (N or N·m), e.g. for a gripper's grasp force.
    pub fn set_joint_max_force(&self, world: &mut World, index: usize, force: f32) {
        let joint = &self.joints[index];
        if let Some(link) = self
            .multibody_mut(world)
            .and_then(|mb| mb.link_mut(joint.link_id))
        {
            link.joint.data.set_motor_max_force(joint.axis, force);
        }
    }

    /// Places the robot at joint positions `q` (in [`Self::joints`] order), at rest, and
    /// points every motor at that posture. Used at reset, before any physics step.
    pub fn set_posture(&self, world: &mut World, q: &[f32]) {
        let current = self.joint_positions(world);
        let joints = self.joints.clone();
        let World {
            multibody_joints,
            bodies,
            ..
        } = world;
        let Some(link) = self
            .multibody_key
            .and_then(|k| multibody_joints.rigid_body_link(k).copied())
        else {
            return;
        };
        let Some(mb) = multibody_joints.get_multibody_mut(link.multibody) else {
            return;
        };
        let mut displacement = vec![0.0; mb.ndofs()];
        for (i, joint) in joints.iter().enumerate() {
            if let (Some(target), Some(now)) = (q.get(i), current.get(i)) {
                displacement[joint.dof] = target - now;
            }
        }
        mb.apply_displacements(&displacement);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(bodies, true);
        mb.update_rigid_bodies(bodies, true);
        for (i, joint) in joints.iter().enumerate().filter(|(_, j)| !j.is_mimic) {
            if let (Some(&target), Some(link)) = (q.get(i), mb.link_mut(joint.link_id)) {
                link.joint
                    .data
                    .set_motor(joint.axis, target, 0.0, joint.stiffness, joint.damping);
            }
        }
    }

    /// The URDF link a rigid body carries (the first, for bodies merged by fixed joints).
    pub fn link_of_body(&self, body: RigidBodyHandle) -> Option<&str> {
        self.placements
            .iter()
            .position(|p| p.body == body)
            .map(|link| self.description.links[link].name.as_str())
    }

    /// World pose of a URDF link.
    pub fn link_pose(&self, world: &World, link: usize) -> Pose {
        let p = self.placements[link];
        world
            .bodies
            .get(p.body)
            .map(|b| *b.position() * p.in_body)
            .unwrap_or(Pose::IDENTITY)
    }

    /// Colliders of a URDF link.
    pub fn link_colliders(&self, link: usize) -> &[ColliderHandle] {
        &self.link_colliders[link]
    }

    /// Every collider of the robot.
    pub fn colliders(&self) -> impl Iterator<Item = ColliderHandle> + '_ {
        self.link_colliders.iter().flatten().copied()
    }

    /// World pose and 6×n Jacobian (rows: linear velocity of `point_in_link`, then angular
    /// velocity, world frame) of a link, at the joint positions `q` rather than the current
    /// ones. Columns follow `columns` (indices into [`Self::joints`]).
    ///
    /// Rapier's multibody Jacobian is for the link's centre of mass; its linear rows are
    /// shifted here to the requested point: v_p = v_c + ω × (p − c).
    pub fn jacobian_at(
        &self,
        world: &World,
        link: usize,
        point_in_link: Pose,
        q: &[f32],
        columns: &[usize],
    ) -> Option<(Pose, rapier3d::prelude::nalgebra::Matrix6xX<f32>)> {
        let mb = self.multibody(world)?;
        let body = self.placements[link].body;
        let link_id = world.multibody_joints.rigid_body_link(body)?.id;
        let current = self.joint_positions(world);
        let mut displacement = vec![0.0; mb.ndofs()];
        for (i, joint) in self.joints.iter().enumerate() {
            displacement[joint.dof] = q.get(i).copied().unwrap_or(current[i]) - current[i];
        }
        let mut full = rapier3d::math::Jacobian::<f32>::zeros(mb.ndofs());
        let body_pose = mb.forward_kinematics_single_link(
            &world.bodies,
            link_id,
            Some(&displacement),
            Some(&mut full),
        );
        let frame = body_pose * self.placements[link].in_body * point_in_link;
        let com = body_pose * world.bodies.get(body)?.local_center_of_mass();
        let r = frame.translation - com;
        let mut j = rapier3d::prelude::nalgebra::Matrix6xX::<f32>::zeros(columns.len());
        for (c, &joint) in columns.iter().enumerate() {
            let col = full.column(self.joints[joint].dof);
            let lin = Vector::new(col[0], col[1], col[2]);
            let ang = Vector::new(col[3], col[4], col[5]);
            let v = lin + ang.cross(r);
            for (row, value) in [v.x, v.y, v.z, ang.x, ang.y, ang.z].into_iter().enumerate() {
                j[(row, c)] = value;
            }
        }
        Some((frame, j))
    }

    /// Base pose on the floor plane as (x, y, yaw) for a differential-drive robot.
    pub fn base_pose_2d(&self, world: &World) -> Option<[f32; 3]> {
        self.base_dofs?;
        let mb = self.multibody(world)?;
        let coords = mb.link(self.base_link_id)?.joint().coords();
        let RootMount::DifferentialDrive(start) = self.mount else {
            return None;
        };
        let start_yaw = yaw_of(start.rotation);
        let offset = start.rotation * Vector::new(coords[0], coords[1], 0.0);
        Some([
            start.translation.x + offset.x,
            start.translation.y + offset.y,
            start_yaw + coords[5],
        ])
    }

    /// Base velocity (forward speed along its heading, yaw rate) for a differential-drive robot.
    pub fn base_velocity(&self, world: &World) -> Option<[f32; 2]> {
        let [dx, dy, dyaw] = self.base_dofs?;
        let v = self.multibody(world)?.generalized_velocity();
        let [_, _, yaw] = self.base_pose_2d(world)?;
        let RootMount::DifferentialDrive(start) = self.mount else {
            return None;
        };
        let world_v = start.rotation * Vector::new(v[dx], v[dy], 0.0);
        Some([world_v.x * yaw.cos() + world_v.y * yaw.sin(), v[dyaw]])
    }

    /// Drives the base at forward speed `v` (m/s) and yaw rate `omega` (rad/s): the planar
    /// joint's velocity motors get the unicycle velocities, so the base cannot slide sideways
    /// faster than the contacts push it.
    pub fn drive_base(&self, world: &mut World, v: f32, omega: f32) {
        let Some([_, _, yaw]) = self.base_pose_2d(world) else {
            return;
        };
        let RootMount::DifferentialDrive(start) = self.mount else {
            return;
        };
        // Velocity in the world, then in the planar joint's frame (the start pose).
        let world_v = Vector::new(v * yaw.cos(), v * yaw.sin(), 0.0);
        let local = start.rotation.inverse() * world_v;
        let base_link_id = self.base_link_id;
        if let Some(link) = self
            .multibody_mut(world)
            .and_then(|mb| mb.link_mut(base_link_id))
        {
            for (axis, target) in [
                (JointAxis::LinX, local.x),
                (JointAxis::LinY, local.y),
                (JointAxis::AngZ, omega),
            ] {
                link.joint
                    .data
                    .set_motor_velocity(axis, target, BASE_DRIVE_GAIN);
                link.joint.data.set_motor_max_force(axis, BASE_DRIVE_FORCE);
            }
        }
    }

    /// Generalized velocities of the whole multibody (for NaN checks and diagnostics).
    pub fn generalized_velocity(&self, world: &World) -> DVector<f32> {
        self.multibody(world)
            .map(|mb| mb.generalized_velocity().into_owned())
            .unwrap_or_else(|| DVector::zeros(0))
    }
}

/// Heading (rotation about world z) of a rotation.
pub fn yaw_of(rotation: Rotation) -> f32 {
    let x = rotation * Vector::X;
    x.y.atan2(x.x)
}

/// The tool pointing down (its z axis along −z) with its x axis at `yaw` about the vertical:
/// how the lift expert holds it, and what a profile's pointing-down height is measured
/// against.
pub fn pointing_down(yaw: f32) -> Rotation {
    Rotation::from_rotation_z(yaw) * Rotation::from_rotation_x(std::f32::consts::PI)
}

/// A rapier shape for a URDF geometry, and the rotation that puts rapier's y-axis shapes on
/// URDF's z axis. Meshes collide as their convex hull (rapier's triangle meshes do not work
/// well on moving bodies).
fn collision_shape(shape: &Shape) -> Option<(SharedShape, Pose)> {
    let y_to_z = Pose::from_rotation(Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2));
    Some(match shape {
        Shape::Box { half_extents } => (
            SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z),
            Pose::IDENTITY,
        ),
        Shape::Cylinder { radius, length } => {
            (SharedShape::cylinder(length / 2.0, *radius), y_to_z)
        }
        Shape::Capsule { radius, length } => (
            SharedShape::capsule_z(length / 2.0, *radius),
            Pose::IDENTITY,
        ),
        Shape::Sphere { radius } => (SharedShape::ball(*radius), Pose::IDENTITY),
        Shape::Mesh { mesh, .. } => (SharedShape::convex_hull(&mesh.vertices)?, Pose::IDENTITY),
    })
}

/// A description that parsed but cannot be simulated.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// A collision mesh has no volume, so it has no convex hull to collide with.
    #[error(
        "{file}: link `{link}`: a collision mesh is flat or degenerate, so it has no convex hull to collide with"
    )]
    DegenerateMesh {
        /// The URDF file.
        file: std::path::PathBuf,
        /// The link whose collision mesh it is.
        link: String,
    },
}
