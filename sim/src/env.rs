//! The simulation as every front end drives it: a task, its robot and controllers, stepped
//! at a fixed control rate with a fixed number of physics steps per control step.

use std::sync::Arc;

use rand::SeedableRng;
use rapier3d::prelude::*;

use crate::assets::RobotSetup;
use crate::control::{ArmController, GripperController, IkParams};
use crate::description::{RobotDescription, UrdfError};
use crate::profile::{BaseKind, ProfileError, ProfileSource, ResolvedProfile};
use crate::robot::{BuildError, Robot};
use crate::task::{
    CameraSpec, FailureReason, PrivilegedState, RobotView, Task, TaskKind, TaskStatus,
};
use crate::world::{DEFAULT_PHYSICS_DT, World, WorldSnapshot};
use tandem_command::TeleopCommand;

/// Default control rate (Hz).
pub const DEFAULT_CONTROL_HZ: u32 = 20;

/// How to build an environment.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvConfig {
    /// The task to build.
    pub task: TaskKind,
    /// Seed of the randomised reset.
    pub seed: u64,
    /// Physics step (s).
    pub physics_dt: f32,
    /// Control rate (Hz, 10-50); the control period must be a whole number of physics steps.
    pub control_hz: u32,
    /// Step limit (control steps); `None` for the task's default scaled to the control rate.
    pub max_steps: Option<u32>,
    /// Tuning of the arm's end-effector controller.
    pub ik: IkParams,
}

impl EnvConfig {
    /// Defaults for a task: 2 ms physics, 20 Hz control.
    pub fn new(task: TaskKind, seed: u64) -> Self {
        Self {
            task,
            seed,
            physics_dt: DEFAULT_PHYSICS_DT,
            control_hz: DEFAULT_CONTROL_HZ,
            max_steps: None,
            ik: IkParams::default(),
        }
    }
}

/// Why an environment could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The robot's URDF could not be read or is not valid.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// The robot's description parsed but cannot be simulated.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// The robot setup names a link or joint that the URDF does not have.
    #[error("{file}: robot setup names link or joint `{name}`, which the URDF does not have")]
    Setup {
        /// The URDF file.
        file: std::path::PathBuf,
        /// The missing link or joint.
        name: String,
    },
    /// A camera of the robot's profile has the name of one of the task's cameras (two
    /// viewpoints would interleave on one topic).
    #[error(
        "{file}: the robot's camera `{name}` has the name of one of the task's cameras; rename it"
    )]
    CameraName {
        /// The URDF file.
        file: std::path::PathBuf,
        /// The camera's name.
        name: String,
    },
    /// The control period is not a whole number of physics steps, or is outside 1-500 Hz.
    #[error(
        "control rate {hz} Hz is not a whole number of {dt} s physics steps (or is outside 1-500 Hz)"
    )]
    Rates {
        /// The control rate asked for (Hz).
        hz: u32,
        /// The physics step (s).
        dt: f32,
    },
    /// The robot lacks what the task needs (a gripper, a mobile base).
    #[error("{}: the {task} task needs {needs}, and this robot has none ({why})", path.display())]
    Unsuitable {
        /// The URDF chosen.
        path: std::path::PathBuf,
        /// The task's name.
        task: &'static str,
        /// What the task needs: `a gripper` or `a mobile base`.
        needs: &'static str,
        /// Where the robot's profile says so.
        why: String,
    },
    /// The robot's profile cannot be used.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// A URDF robot was chosen without giving its path.
    #[error("no URDF file given: type or pick the path of a URDF file first")]
    NoUrdfPath,
    /// The robot is too small for the task's object: its gripper opens less than the cube
    /// is wide, or its tool reaches too little of the table.
    #[error("{}: cannot do the {task} task: {why}", file.display())]
    TooSmall {
        /// The URDF file.
        file: std::path::PathBuf,
        /// The task's name.
        task: &'static str,
        /// What falls short, with the figures.
        why: String,
    },
    /// The gripper cannot be driven as one (a linkage that does not open steadily).
    #[error("{}: {why}", file.display())]
    Gripper {
        /// The URDF file.
        file: std::path::PathBuf,
        /// Why not.
        why: String,
    },
}

/// Which robot drives a task: what an operator picks in the window or on the command line.
#[derive(Clone, Debug, PartialEq)]
pub enum RobotChoice {
    /// The task's built-in robot (`arm7` for lift, `mobile_arm` for door).
    Builtin,
    /// An operator's URDF, with its profile (`None`: the one beside the URDF, or inferred).
    Urdf {
        /// The URDF file.
        path: std::path::PathBuf,
        /// A profile file given explicitly.
        profile: Option<std::path::PathBuf>,
    },
}

impl RobotChoice {
    /// An operator's URDF with the profile beside it (or inferred).
    pub fn urdf(path: impl Into<std::path::PathBuf>) -> Self {
        RobotChoice::Urdf {
            path: path.into(),
            profile: None,
        }
    }

    /// What `--urdf` and `--robot-profile` choose: the URDF with that profile, or the
    /// task's built-in robot when no URDF is given.
    pub fn from_options(urdf: Option<&std::path::Path>, profile: Option<&std::path::Path>) -> Self {
        match urdf {
            Some(path) => RobotChoice::Urdf {
                path: path.to_path_buf(),
                profile: profile.map(std::path::Path::to_path_buf),
            },
            None => RobotChoice::Builtin,
        }
    }
}

/// An operator's robot loaded and checked for a task: its description and resolved profile.
pub struct LoadedRobot {
    /// The validated URDF.
    pub description: RobotDescription,
    /// Its profile, with what was inferred and what looks unstable.
    pub profile: ResolvedProfile,
}

impl LoadedRobot {
    /// Reads the URDF and resolves its profile, without a task.
    pub fn load(
        path: &std::path::Path,
        profile: Option<&std::path::Path>,
    ) -> Result<Self, EnvError> {
        if path.as_os_str().is_empty() {
            return Err(EnvError::NoUrdfPath);
        }
        let description = RobotDescription::from_file(path)?;
        let profile = ResolvedProfile::resolve(&description, profile)?;
        Ok(Self {
            description,
            profile,
        })
    }

    /// Refuses a task the robot cannot do: every task needs a gripper; `door` also a base
    /// that drives.
    pub fn check_task(&self, task: TaskKind) -> Result<(), EnvError> {
        let why = match &self.profile.source {
            ProfileSource::File(file) => format!("its profile {}", file.display()),
            ProfileSource::Inferred { .. } => {
                "as inferred from the URDF; write a profile to say otherwise".to_string()
            }
        };
        let unsuitable = |needs| EnvError::Unsuitable {
            path: self.description.source.clone(),
            task: task.name(),
            needs,
            why: why.clone(),
        };
        if self.profile.profile.gripper.is_none() {
            return Err(unsuitable("a gripper"));
        }
        if task.needs_mobile_base() && self.profile.profile.base != BaseKind::Mobile {
            return Err(unsuitable("a mobile base"));
        }
        if task == TaskKind::Lift
            && let Some(layout) = &self.profile.profile.lift
        {
            check_lift_reach(&self.description, &self.profile.profile, layout)?;
        }
        Ok(())
    }
}

/// Refuses a lift layout whose measured reach across the table is shorter than the cube,
/// with the figures, and what the arm's kinematics say of why.
fn check_lift_reach(
    description: &RobotDescription,
    profile: &crate::profile::RobotProfile,
    layout: &crate::task::lift::Layout,
) -> Result<(), EnvError> {
    let cube = 2.0 * crate::task::lift::CUBE_HALF;
    match layout.reach {
        Some([near, far]) if far - near < cube => Err(EnvError::TooSmall {
            file: description.source.clone(),
            task: TaskKind::Lift.name(),
            why: format!(
                "from its home posture its tool reaches the table only {near:.2}–{far:.2} m from its base, less than the {:.0} mm cube; {}",
                cube * 1000.0,
                crate::profile::lift_kinematics(description, profile).unwrap_or_else(|| {
                    "a [home] in its profile from which the tool can reach down to the table may do"
                        .to_string()
                })
            ),
        }),
        _ => Ok(()),
    }
}

/// What the robot senses, recorded as `obs_state` (the privileged object state is separate).
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Positions of the movable joints (rad or m), in URDF order.
    pub joint_positions: Vec<f32>,
    /// Velocities of the movable joints (rad/s or m/s), in URDF order.
    pub joint_velocities: Vec<f32>,
    /// Tool centre point in the world.
    pub tcp: Pose,
    /// Gripper opening (m), 0 without a gripper.
    pub gripper_width: f32,
    /// Base pose on the floor (x, y, yaw) for mobile robots.
    pub base_pose: Option<[f32; 3]>,
    /// Base forward speed and yaw rate for mobile robots.
    pub base_velocity: Option<[f32; 2]>,
}

impl Observation {
    /// Flattened: joint positions, joint velocities, TCP position (xyz) and quaternion
    /// (x, y, z, w), gripper width, and for mobile robots base (x, y, yaw, v, ω).
    pub fn to_vector(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(2 * self.joint_positions.len() + 13);
        v.extend(&self.joint_positions);
        v.extend(&self.joint_velocities);
        v.extend(self.tcp.translation.to_array());
        v.extend(self.tcp.rotation.to_array());
        v.push(self.gripper_width);
        if let (Some(p), Some(vel)) = (self.base_pose, self.base_velocity) {
            v.extend(p);
            v.extend(vel);
        }
        v
    }
}

/// Everything needed to continue an environment from an earlier moment.
#[derive(Clone)]
pub struct EnvSnapshot {
    world: WorldSnapshot,
    task: Task,
    arm: ArmController,
    gripper: Option<GripperController>,
    step: u32,
    divergence: Option<String>,
}

impl EnvSnapshot {
    /// The control step the snapshot was taken at.
    pub fn step(&self) -> u32 {
        self.step
    }
}

/// The tool's way to the task's target, for an operator who cannot judge depth on a screen:
/// the HUD says the distance, the viewport draws the line (VBT's deliberate near miss is
/// made by it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// What the target is (`cube`, `lever`).
    pub name: &'static str,
    /// The point of its surface nearest the tool centre point (world frame).
    pub point: Vector,
    /// The tool centre point's distance to it (m; 0 inside it).
    pub distance: f32,
}

/// A running task: world, robot, controllers and predicate state.
pub struct Env {
    config: EnvConfig,
    description: Arc<RobotDescription>,
    setup: RobotSetup,
    world: World,
    robot: Robot,
    task: Task,
    arm: ArmController,
    gripper: Option<GripperController>,
    tcp_link: usize,
    /// Each finger's colliders (a single jaw's fixed jaw is a finger too).
    finger_colliders: Vec<Vec<ColliderHandle>>,
    substeps: u32,
    step: u32,
    divergence: Option<String>,
    profile: Option<ResolvedProfile>,
}

impl Env {
    /// Builds the task's built-in robot and scene from `config.seed`.
    pub fn new(config: EnvConfig) -> Result<Self, EnvError> {
        let robot = config.task.robot();
        let description = Arc::new(RobotDescription::from_file(&robot.urdf_path())?);
        Self::with_robot(config, description, robot.setup())
    }

    /// Builds `task` from `seed` for a robot choice: the built-in robot, or an operator's
    /// URDF with its profile (refused, with the reason, when it lacks what the task needs).
    /// Errors name the file and the problem.
    pub fn for_choice(task: TaskKind, robot: &RobotChoice, seed: u64) -> Result<Self, EnvError> {
        let config = EnvConfig::new(task, seed);
        match robot {
            RobotChoice::Builtin => Self::new(config),
            RobotChoice::Urdf { path, profile } => {
                let loaded = LoadedRobot::load(path, profile.as_deref())?;
                loaded.check_task(task)?;
                let setup = loaded.profile.profile.setup();
                let mut env = Self::with_robot(config, Arc::new(loaded.description), setup)?;
                if task == TaskKind::Lift {
                    env.check_gripper_fits_cube()?;
                }
                env.profile = Some(loaded.profile);
                Ok(env)
            }
        }
    }

    /// The operator's robot's profile, with what was inferred (`None` for a built-in robot).
    pub fn profile(&self) -> Option<&ResolvedProfile> {
        self.profile.as_ref()
    }

    /// Builds a task around a given robot description and setup.
    pub fn with_robot(
        config: EnvConfig,
        description: Arc<RobotDescription>,
        setup: RobotSetup,
    ) -> Result<Self, EnvError> {
        let period = 1.0 / config.control_hz.max(1) as f32;
        let substeps = (period / config.physics_dt).round() as u32;
        if !(1..=500).contains(&config.control_hz)
            || substeps == 0
            || (substeps as f32 * config.physics_dt - period).abs() > 1e-6
        {
            return Err(EnvError::Rates {
                hz: config.control_hz,
                dt: config.physics_dt,
            });
        }
        let missing = |name: &str| EnvError::Setup {
            file: description.source.clone(),
            name: name.to_string(),
        };
        let tcp_link = description
            .link_index(&setup.tcp_link)
            .ok_or_else(|| missing(&setup.tcp_link))?;
        for (joint, _) in &setup.home {
            description
                .joint_index(joint)
                .ok_or_else(|| missing(joint))?;
        }
        if let Some(g) = &setup.gripper_joint {
            description.joint_index(g).ok_or_else(|| missing(g))?;
        }
        for (_, link) in &setup.cameras {
            description.link_index(link).ok_or_else(|| missing(link))?;
        }
        let (description, tcp_link) = Self::fitted_out(description, &setup, tcp_link);
        let (world, robot, task, arm, gripper, finger_colliders) =
            Self::build_scene(&config, &description, &setup, tcp_link)?;
        let scene = task.scene_cameras();
        if let Some(name) = setup
            .cameras
            .iter()
            .map(|(name, _)| name)
            .find(|name| scene.iter().any(|c| &c.name == *name))
        {
            return Err(EnvError::CameraName {
                file: description.source.clone(),
                name: name.clone(),
            });
        }
        Ok(Self {
            config,
            description,
            setup,
            world,
            robot,
            task,
            arm,
            gripper,
            tcp_link,
            finger_colliders,
            substeps,
            step: 0,
            divergence: None,
            profile: None,
        })
    }

    /// The description as the setup drives it: the tool point a profile offsets becomes a
    /// link of its own (so the controller, the recorded frames and the views all use it),
    /// and a gripper's links without collision shapes collide as drawn.
    fn fitted_out(
        description: Arc<RobotDescription>,
        setup: &RobotSetup,
        tcp_link: usize,
    ) -> (Arc<RobotDescription>, usize) {
        let gripper = setup
            .gripper_joint
            .as_deref()
            .and_then(|g| description.joint_index(g))
            .map(|g| crate::profile::gripper_links(&description, g))
            .unwrap_or_default();
        let bare = gripper.iter().any(|&l| description.links[l].drawn_only());
        if setup.tool_offset.is_none() && !bare {
            return (description, tcp_link);
        }
        let mut d = (*description).clone();
        d.collide_as_drawn(&gripper);
        match setup.tool_offset {
            Some(offset) => {
                let (d, tool) = d.with_tool_frame(tcp_link, offset);
                (Arc::new(d), tool)
            }
            None => (Arc::new(d), tcp_link),
        }
    }

    /// Refuses an operator's robot whose gripper opens less than the lift's cube is wide (with
    /// 2 mm to spare). (Its reach is checked with the task, from the profile; `robot check`
    /// builds the lift scene around any arm, to see how it drives.)
    fn check_gripper_fits_cube(&self) -> Result<(), EnvError> {
        let cube = 2.0 * crate::task::lift::CUBE_HALF;
        match &self.gripper {
            Some(g) if g.max_width < cube + 0.002 => Err(EnvError::TooSmall {
                file: self.description.source.clone(),
                task: TaskKind::Lift.name(),
                why: format!(
                    "its gripper opens {:.0} mm, and the cube is {:.0} mm wide",
                    g.max_width * 1000.0,
                    cube * 1000.0
                ),
            }),
            _ => Ok(()),
        }
    }

    #[allow(clippy::type_complexity)]
    fn build_scene(
        config: &EnvConfig,
        description: &Arc<RobotDescription>,
        setup: &RobotSetup,
        tcp_link: usize,
    ) -> Result<
        (
            World,
            Robot,
            Task,
            ArmController,
            Option<GripperController>,
            Vec<Vec<ColliderHandle>>,
        ),
        EnvError,
    > {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
        let mut world = World::new(config.physics_dt);
        let layout = setup
            .lift_layout
            .unwrap_or(crate::task::lift::Layout::BUILTIN);
        let (mut task, mount) = Task::build(config.task, &mut world, &mut rng, &layout);
        let robot = Robot::build(&mut world, description.clone(), mount)?;
        // Home posture for the arm; every other joint at zero, the gripper open.
        let mut q = vec![0.0; robot.joints().len()];
        for (name, value) in &setup.home {
            if let Some(i) = robot.joint_index(name) {
                q[i] = *value;
            }
        }
        let gripper_driver = setup
            .gripper_joint
            .as_deref()
            .and_then(|g| robot.joint_index(g));
        let gripper = gripper_driver
            .map(|d| GripperController::new(&robot, d))
            .transpose()
            .map_err(|why| EnvError::Gripper {
                file: description.source.clone(),
                why,
            })?;
        if let Some(g) = &gripper {
            q[g.driver] = g.open_position(&robot);
        }
        // Mimic joints start where their coupling puts them (the second finger open too).
        for i in 0..q.len() {
            let joint = &robot.description.joints[robot.joints()[i].description_index];
            if let Some((target, multiplier, offset)) = joint.mimic
                && let Some(t) = robot
                    .joints()
                    .iter()
                    .position(|j| j.description_index == target)
            {
                q[i] = multiplier * q[t] + offset;
            }
        }
        robot.set_posture(&mut world, &q);
        let arm = ArmController::new(&world, &robot, tcp_link, &q, config.ik);
        let finger_colliders = setup
            .gripper_joint
            .as_deref()
            .and_then(|g| description.joint_index(g))
            .map(|g| {
                crate::profile::gripper_links(description, g)
                    .into_iter()
                    .map(|link| robot.link_colliders(link).to_vec())
                    .collect()
            })
            .unwrap_or_default();
        task.attach_robot(&world, &robot);
        Ok((world, robot, task, arm, gripper, finger_colliders))
    }

    /// Starts over from `seed` (same robot, same task).
    pub fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        self.config.seed = seed;
        let (world, robot, task, arm, gripper, fingers) =
            Self::build_scene(&self.config, &self.description, &self.setup, self.tcp_link)?;
        (
            self.world,
            self.robot,
            self.task,
            self.arm,
            self.gripper,
            self.finger_colliders,
        ) = (world, robot, task, arm, gripper, fingers);
        self.step = 0;
        self.divergence = None;
        Ok(())
    }

    /// Applies `command` for one control period and evaluates the task.
    pub fn step(&mut self, command: &TeleopCommand) -> TaskStatus {
        let dt = self.control_period();
        self.arm.apply(&mut self.world, &self.robot, command, dt);
        if let Some(gripper) = &mut self.gripper {
            gripper.apply(&mut self.world, &self.robot, command.gripper);
        }
        let [v, omega] = command.base;
        let finite = |x: f32| if x.is_finite() { x } else { 0.0 };
        self.robot
            .drive_base(&mut self.world, finite(v), finite(omega));
        // The solver is third-party code fed an operator's robot: a panic in it ends the
        // episode as a divergence (the world rebuilt, as its state is unknown), not the app.
        let world = &mut self.world;
        let substeps = self.substeps;
        let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            for _ in 0..substeps {
                world.step();
            }
        }));
        if let Err(panic) = stepped {
            let message = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            return self.diverged(format!("the physics solver failed ({message})"), false);
        }
        // Once per control step: rapier clamps speeds (400 m/s, about 390 rad/s), so a
        // blow-up is still finite a control period later, and is caught here.
        if let Some((body, problem, finite)) = self.world.diverged_body() {
            self.world.halt();
            let what = self
                .robot
                .link_of_body(body)
                .map_or("an object".to_string(), |link| format!("link `{link}`"));
            return self.diverged(format!("{what} reached {problem}"), finite);
        }
        self.step += 1;
        let view = RobotView {
            robot: &self.robot,
            tcp: self.tcp_pose(),
            gripper_width: self.gripper_width(),
            gripper_target: self.gripper_target(),
            finger_colliders: &self.finger_colliders,
        };
        self.task.evaluate(&mut self.world, &view)
    }

    /// Ends the episode as `physics_diverged` for `why`: the world stays stopped where it is
    /// when its state is still finite, and is put back at its start otherwise.
    fn diverged(&mut self, why: String, finite: bool) -> TaskStatus {
        if !finite {
            // Past saving where it is: back to the start, so that nothing read from the
            // world from now on is not a number. (It built before, from the same
            // description and seed.)
            let step = self.step;
            if self.reset(self.config.seed).is_ok() {
                self.step = step;
            }
        }
        self.step += 1;
        self.divergence = Some(format!(
            "the physics diverged at step {}: {why}{}",
            self.step - 1,
            if finite {
                "; the world was stopped there"
            } else {
                "; the world was put back at its start"
            }
        ));
        TaskStatus {
            success: false,
            failure: Some(FailureReason::PhysicsDiverged),
        }
    }

    /// Why the physics stopped, once it has diverged (which link, how); the world is at
    /// rest from then on, and the episode ends as `physics_diverged`.
    pub fn divergence(&self) -> Option<&str> {
        self.divergence.as_deref()
    }

    /// The commanded gripper opening (m), 0 without a gripper.
    pub fn gripper_target(&self) -> f32 {
        self.gripper
            .as_ref()
            .map(|g| g.width_target())
            .unwrap_or(0.0)
    }

    /// Whether the task's privileged predicates see a failure coming (for scripted humans
    /// that take over as a watching person would).
    pub fn failure_imminent(&self) -> bool {
        self.task.failure_imminent(&self.world, &self.robot_view())
    }

    /// Whether the step the task's failures threaten is behind (for scripted humans that
    /// hand control back once it is).
    pub fn critical_step_done(&self) -> bool {
        self.task
            .critical_step_done(&self.world, &self.robot_view())
    }

    /// Where the tool is relative to the task's target (see [`Target`]).
    pub fn target(&self) -> Option<Target> {
        let (name, collider) = self.task.target();
        let tcp = self.tcp_pose().translation;
        let point = self.world.nearest_point(collider, tcp)?;
        Some(Target {
            name,
            point,
            distance: (point - tcp).length(),
        })
    }

    fn robot_view(&self) -> RobotView<'_> {
        RobotView {
            robot: &self.robot,
            tcp: self.tcp_pose(),
            gripper_width: self.gripper_width(),
            gripper_target: self.gripper_target(),
            finger_colliders: &self.finger_colliders,
        }
    }

    /// The tool's world pose at the arm's home posture, with the base where it is now.
    pub fn home_tool_pose(&self) -> Pose {
        let mut q = self.robot.joint_positions(&self.world);
        for (&joint, &home) in self.arm.arm_joints.iter().zip(&self.arm.home) {
            q[joint] = home;
        }
        self.robot
            .jacobian_at(
                &self.world,
                self.tcp_link,
                Pose::IDENTITY,
                &q,
                &self.arm.arm_joints,
            )
            .map(|(pose, _)| pose)
            .unwrap_or_else(|| self.tcp_pose())
    }

    /// Sets the step limit (`None`: the task's default), from the next step on.
    pub fn set_step_limit(&mut self, max_steps: Option<u32>) {
        self.config.max_steps = max_steps;
    }

    /// Sets the largest tool translation one control step may command (m), now and after
    /// every reset: a protocol's per-step displacement limit, enforced by the controller.
    pub fn set_max_translation_per_step(&mut self, metres: f32) {
        self.config.ik.max_translation_per_step = metres;
        self.arm.params.max_translation_per_step = metres;
    }

    /// The configuration (seed included).
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// Control period (s).
    pub fn control_period(&self) -> f32 {
        self.substeps as f32 * self.config.physics_dt
    }

    /// What of `command` the arm's controller moves in one control period
    /// ([`ArmController::executable`]).
    pub fn executable(&self, command: &TeleopCommand) -> TeleopCommand {
        self.arm.executable(command, self.control_period())
    }

    /// Control steps taken since the reset.
    pub fn step_index(&self) -> u32 {
        self.step
    }

    /// Simulated time since the reset (s).
    pub fn time(&self) -> f64 {
        self.world.time()
    }

    /// The step limit.
    pub fn max_steps(&self) -> u32 {
        self.config.max_steps.unwrap_or_else(|| {
            self.task.default_max_steps() * self.config.control_hz / DEFAULT_CONTROL_HZ
        })
    }

    /// The physics world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The world, for tools and tests that drive the motors below the controllers.
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// The robot in the world.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The task scene and its predicate state.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The arm's end-effector controller.
    pub fn arm(&self) -> &ArmController {
        &self.arm
    }

    /// The gripper's controller; `None` for robots without a gripper.
    pub fn gripper(&self) -> Option<&GripperController> {
        self.gripper.as_ref()
    }

    /// The description the robot was built from.
    pub fn description(&self) -> &Arc<RobotDescription> {
        &self.description
    }

    /// The tool centre point's world pose (measured).
    pub fn tcp_pose(&self) -> Pose {
        self.robot.link_pose(&self.world, self.tcp_link)
    }

    /// Measured gripper opening (m).
    pub fn gripper_width(&self) -> f32 {
        self.gripper
            .as_ref()
            .map(|g| g.width(&self.world, &self.robot))
            .unwrap_or(0.0)
    }

    /// What the robot senses.
    pub fn observation(&self) -> Observation {
        Observation {
            joint_positions: self.robot.joint_positions(&self.world),
            joint_velocities: self.robot.joint_velocities(&self.world),
            tcp: self.tcp_pose(),
            gripper_width: self.gripper_width(),
            base_pose: self.robot.base_pose_2d(&self.world),
            base_velocity: self.robot.base_velocity(&self.world),
        }
    }

    /// Object poses and task scalars (for experts and labels only).
    pub fn privileged_state(&self) -> PrivilegedState {
        self.task.privileged_state(&self.world)
    }

    /// A command's linear and angular velocity expressed in the world frame (for gizmos).
    pub fn command_in_world(&self, command: &TeleopCommand) -> (Vector, Vector) {
        let rotation = self
            .arm
            .frame_rotation(&self.world, &self.robot, command.frame);
        (
            rotation * Vector::from(command.linear),
            rotation * Vector::from(command.angular),
        )
    }

    /// Every camera: the scene's and the robot-mounted ones at their current pose.
    pub fn cameras(&self) -> Vec<CameraSpec> {
        let (width, height) = CameraSpec::DEFAULT_SIZE;
        let mut cameras = self.task.scene_cameras();
        for (name, link) in &self.setup.cameras {
            if let Some(index) = self.description.link_index(link) {
                cameras.push(CameraSpec {
                    name: name.clone(),
                    pose: self.robot.link_pose(&self.world, index),
                    fov_y: 1.0,
                    width,
                    height,
                });
            }
        }
        cameras
    }

    /// Copies the whole state.
    pub fn snapshot(&self) -> EnvSnapshot {
        EnvSnapshot {
            world: self.world.snapshot(),
            task: self.task.clone(),
            arm: self.arm.clone(),
            gripper: self.gripper.clone(),
            step: self.step,
            divergence: self.divergence.clone(),
        }
    }

    /// Returns to a snapshot taken from this environment.
    pub fn restore(&mut self, snapshot: &EnvSnapshot) {
        self.world.restore(&snapshot.world);
        self.task = snapshot.task.clone();
        self.arm = snapshot.arm.clone();
        self.gripper = snapshot.gripper.clone();
        self.step = snapshot.step;
        self.divergence = snapshot.divergence.clone();
    }
}
