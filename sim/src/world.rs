//! The physics world: rapier's sets stepped at a fixed time step, and snapshots of all of it.

use rapier3d::prelude::*;

/// Default physics step: 2 ms (500 Hz).
pub const DEFAULT_PHYSICS_DT: f32 = 0.002;

/// Natural frequency of contact constraints between moving bodies (Hz).
const CONTACT_FREQUENCY_HZ: f32 = 120.0;

/// Solver substeps per physics step (rapier's `num_solver_iterations`, default 4). Each
/// substep recomputes the arm's multibody mass matrix, the bulk of a step's cost; at 500 Hz
/// one substep is enough.
const SOLVER_ITERATIONS: usize = 1;
/// Gauss-Seidel iterations inside that substep (default 1). Three keep a friction grasp
/// from creeping (with one, the held cube slips 13 mm in 5 s; the grasp test allows 5).
const PGS_ITERATIONS: usize = 3;

/// Every rapier set of one simulated scene, plus the pipeline that steps them.
///
/// The world is Z-up (gravity along -z), metres, kilograms, seconds.
pub struct World {
    /// Gravitational acceleration (m/s²), along -z.
    pub gravity: Vector,
    /// Rapier's integration parameters, the physics step `dt` (s) among them.
    pub params: IntegrationParameters,
    /// Rapier's islands: which bodies are awake and solved together.
    pub islands: IslandManager,
    /// Rapier's broad phase: collider pairs whose bounding boxes overlap.
    pub broad_phase: BroadPhaseBvh,
    /// Rapier's narrow phase: the contacts between collider pairs.
    pub narrow_phase: NarrowPhase,
    /// Every rigid body of the scene.
    pub bodies: RigidBodySet,
    /// Every collider of the scene.
    pub colliders: ColliderSet,
    /// Joints solved as constraints between bodies, such as the door's hinge.
    pub impulse_joints: ImpulseJointSet,
    /// Joints in reduced coordinates: the robot's multibody.
    pub multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    pipeline: PhysicsPipeline,
    /// Physics steps taken since the world was built.
    pub steps: u64,
}

/// The collision group of the floor a mobile base drives on. The base is moved by a planar
/// joint, not by its wheels, so its links never touch the floor (wheels rubbing it would
/// brake the drive): [`ROBOT_ON_FLOOR`] leaves it out.
pub const FLOOR: InteractionGroups =
    InteractionGroups::new(Group::GROUP_2, Group::ALL, InteractionTestMode::And);
/// The collision groups of a mobile robot's links: everything but the floor.
pub const ROBOT_ON_FLOOR: InteractionGroups = InteractionGroups::new(
    Group::GROUP_1,
    Group::ALL.difference(Group::GROUP_2),
    InteractionTestMode::And,
);

/// Speed (m/s) beyond which a body has left physics: nothing in the scenes moves at a
/// tenth of it (rapier itself clamps bodies at 400 m/s, where a blow-up then sits).
pub const DIVERGED_SPEED: f32 = 100.0;
/// Spin (rad/s) beyond which a body has left physics (rapier clamps spin at about 390 rad/s
/// at our physics step; the fastest joint turns at a few rad/s).
pub const DIVERGED_SPIN: f32 = 300.0;
/// Distance from the origin (m) beyond which a body has flown out of the scene.
pub const DIVERGED_DISTANCE: f32 = 1.0e3;

/// A copy of the whole physical state, for rewinding, branching and replay checks.
///
/// Restoring a snapshot and applying the same commands reproduces the same trajectory bit for
/// bit: every piece of state the solver reads (contact caches, warm-start impulses, islands) is
/// part of the copy.
#[derive(Clone)]
pub struct WorldSnapshot {
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    steps: u64,
}

impl World {
    /// An empty world with gravity along -z and the given physics step.
    pub fn new(dt: f32) -> Self {
        // Stiffer contacts than rapier's 30 Hz default: a gripper squeezing a 0.1 kg cube at
        // tens of newtons would otherwise sink about a centimetre into it.
        let params = IntegrationParameters {
            dt,
            contact_softness: SpringCoefficients::new(CONTACT_FREQUENCY_HZ, 10.0),
            num_solver_iterations: SOLVER_ITERATIONS,
            num_internal_pgs_iterations: PGS_ITERATIONS,
            ..IntegrationParameters::default()
        };
        Self {
            gravity: Vector::new(0.0, 0.0, -9.81),
            params,
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            pipeline: PhysicsPipeline::new(),
            steps: 0,
        }
    }

    /// The physics time step in seconds.
    pub fn dt(&self) -> f32 {
        self.params.dt
    }

    /// Simulated time in seconds.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.params.dt as f64
    }

    /// Advances the world by one physics step.
    pub fn step(&mut self) {
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
        self.steps += 1;
    }

    /// The first moving body whose state is no longer physical (a position or velocity that
    /// is not finite or beyond [`DIVERGED_SPEED`], [`DIVERGED_SPIN`] or
    /// [`DIVERGED_DISTANCE`]): the solver has
    /// blown up, typically on a robot with near-zero masses or inertias. Checked after every
    /// control step, before the numbers overflow, so what was last recorded stays finite.
    /// The flag says whether the body's state is still finite.
    pub fn diverged_body(&self) -> Option<(RigidBodyHandle, String, bool)> {
        self.bodies.iter().find_map(|(handle, body)| {
            if !body.is_dynamic() {
                return None;
            }
            let (x, v, w) = (body.translation(), body.linvel(), body.angvel());
            let finite = x.is_finite() && v.is_finite() && w.is_finite();
            let problem = if !finite {
                "a position or velocity that is not a number".to_string()
            } else if v.length() > DIVERGED_SPEED {
                format!("a speed of {:.3e} m/s", v.length())
            } else if w.length() > DIVERGED_SPIN {
                format!("a spin of {:.3e} rad/s", w.length())
            } else if x.length() > DIVERGED_DISTANCE {
                format!("a position {:.3e} m from the origin", x.length())
            } else {
                return None;
            };
            Some((handle, problem, finite))
        })
    }

    /// Stops every body where it is (velocities zeroed, the robot's included): what the
    /// simulation does once it has diverged, so no later read sees the blow-up grow.
    pub fn halt(&mut self) {
        let mut multibodies = Vec::new();
        for (handle, body) in self.bodies.iter_mut() {
            body.set_linvel(Vector::ZERO, false);
            body.set_angvel(Vector::ZERO, false);
            if let Some(link) = self.multibody_joints.rigid_body_link(handle) {
                multibodies.push(link.multibody);
            }
        }
        for index in multibodies {
            if let Some(multibody) = self.multibody_joints.get_multibody_mut(index) {
                multibody.generalized_velocity_mut().fill(0.0);
            }
        }
    }

    /// Inserts a fixed body with one collider (tables, walls, door frames).
    pub fn add_fixed(
        &mut self,
        pose: Pose,
        collider: ColliderBuilder,
    ) -> (RigidBodyHandle, ColliderHandle) {
        let body = self.bodies.insert(RigidBodyBuilder::fixed().pose(pose));
        let collider = self
            .colliders
            .insert_with_parent(collider, body, &mut self.bodies);
        (body, collider)
    }

    /// Whether two colliders are in contact after the last step.
    pub fn touching(&self, a: ColliderHandle, b: ColliderHandle) -> bool {
        self.narrow_phase
            .contact_pair(a, b)
            .is_some_and(|pair| pair.has_any_active_contact())
    }

    /// The smallest gap (m, negative when they overlap) between two colliders' contact points
    /// after the last step; `None` when the narrow phase holds none. (The contacts
    /// [`Self::touching`] counts include ones predicted a little ahead, a centimetre or two
    /// apart.)
    pub fn contact_gap(&self, a: ColliderHandle, b: ColliderHandle) -> Option<f32> {
        self.narrow_phase
            .contact_pair(a, b)?
            .manifolds()
            .iter()
            .flat_map(|m| m.points.iter().map(|p| p.dist))
            .reduce(f32::min)
    }

    /// Distance (m) from `point` to a collider's surface, 0 inside it; `None` for a collider
    /// that is not in the world.
    pub fn distance_to(&self, collider: ColliderHandle, point: Vector) -> Option<f32> {
        let collider = self.colliders.get(collider)?;
        Some(
            collider
                .shape()
                .distance_to_point(collider.position(), point, true),
        )
    }

    /// The point of a collider's surface nearest `point` (`point` itself inside it); `None`
    /// for a collider that is not in the world.
    pub fn nearest_point(&self, collider: ColliderHandle, point: Vector) -> Option<Vector> {
        let collider = self.colliders.get(collider)?;
        Some(
            collider
                .shape()
                .project_point(collider.position(), point, true)
                .point,
        )
    }

    /// Magnitude of the contact force between two colliders over the last step (N).
    pub fn contact_force(&self, a: ColliderHandle, b: ColliderHandle) -> f32 {
        self.narrow_phase
            .contact_pair(a, b)
            .map(|pair| pair.total_impulse_magnitude() / self.params.dt)
            .unwrap_or(0.0)
    }

    /// Copies the whole physical state.
    pub fn snapshot(&self) -> WorldSnapshot {
        WorldSnapshot {
            islands: self.islands.clone(),
            broad_phase: self.broad_phase.clone(),
            narrow_phase: self.narrow_phase.clone(),
            bodies: self.bodies.clone(),
            colliders: self.colliders.clone(),
            impulse_joints: self.impulse_joints.clone(),
            multibody_joints: self.multibody_joints.clone(),
            soft_bodies: self.soft_bodies.clone(),
            ccd: self.ccd.clone(),
            steps: self.steps,
        }
    }

    /// Puts the world back in a snapshot's state.
    pub fn restore(&mut self, snapshot: &WorldSnapshot) {
        let s = snapshot.clone();
        self.islands = s.islands;
        self.broad_phase = s.broad_phase;
        self.narrow_phase = s.narrow_phase;
        self.bodies = s.bodies;
        self.colliders = s.colliders;
        self.impulse_joints = s.impulse_joints;
        self.multibody_joints = s.multibody_joints;
        self.soft_bodies = s.soft_bodies;
        self.ccd = s.ccd;
        self.steps = s.steps;
        // The pipeline's buffers are scratch space, but start from fresh ones so no state of
        // the abandoned branch can leak into the restored one.
        self.pipeline = PhysicsPipeline::new();
    }
}
