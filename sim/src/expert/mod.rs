//! Scripted experts: controllers with privileged state that complete a task, optionally with
//! noise on their commands and with a named failure injected on request (and then, if asked,
//! a recovery). They are the default operator of headless runs and the default policy of
//! DAgger sessions.

pub mod door;
pub mod lift;

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rapier3d::prelude::*;

use crate::env::Env;
use crate::task::{FailureReason, Task, TaskKind};
use tandem_command::TeleopCommand;

/// How the expert should behave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExpertConfig {
    /// Standard deviation of Gaussian noise added to the linear velocity command (m/s).
    pub noise: f32,
    /// A failure to produce on the first attempt.
    pub inject: Option<FailureReason>,
    /// After the injected failure, recover and complete the task.
    pub recover: bool,
    /// Seed of the noise and of the failure's details.
    pub seed: u64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            noise: 0.0,
            inject: None,
            recover: true,
            seed: 0,
        }
    }
}

/// The expert's output for one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExpertAction {
    /// The command to send this step.
    pub command: TeleopCommand,
    /// The expert considers the episode over (done, or failed without recovery).
    pub terminate: bool,
    /// What the expert is doing, for logs and the step printout.
    pub phase: &'static str,
}

/// Why an expert cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum ExpertError {
    /// The failure to inject is not one the task's expert can produce.
    #[error("the {task} expert cannot inject `{failure}` (it can inject: {known})")]
    UnknownFailure {
        /// The task's name.
        task: &'static str,
        /// The failure asked for.
        failure: &'static str,
        /// The failures it can inject, comma-separated.
        known: String,
    },
}

/// A scripted expert for one of the built-in tasks.
#[derive(Clone, Debug)]
pub enum Expert {
    /// The expert for the `lift` task.
    Lift(lift::LiftExpert),
    /// The expert for the `door` task.
    Door(door::DoorExpert),
}

impl Expert {
    /// The expert for the environment's task.
    pub fn new(env: &Env, config: ExpertConfig) -> Result<Self, ExpertError> {
        let kind = env.task().kind();
        if let Some(failure) = config.inject {
            let supported =
                failure == FailureReason::Timeout || kind.failure_modes().contains(&failure);
            if !supported {
                let mut known: Vec<&str> = kind.failure_modes().iter().map(|f| f.name()).collect();
                known.push(FailureReason::Timeout.name());
                return Err(ExpertError::UnknownFailure {
                    task: kind.name(),
                    failure: failure.name(),
                    known: known.join(", "),
                });
            }
        }
        let noise = NoiseSource::new(config);
        Ok(match kind {
            TaskKind::Lift => Expert::Lift(lift::LiftExpert::new(config, noise)),
            TaskKind::Door => Expert::Door(door::DoorExpert::new(env, config, noise)),
        })
    }

    /// An expert taking over mid-episode (a scripted human correcting a policy, or a policy
    /// given control back): it starts from the sub-task the state is in, so a cube already
    /// in the gripper is lifted and a tool down beside the cube backs off first, instead of
    /// starting the task from the beginning.
    pub fn resume(env: &Env, config: ExpertConfig) -> Result<Self, ExpertError> {
        let mut expert = Self::new(env, config)?;
        match (&mut expert, env.task()) {
            (Expert::Lift(expert), Task::Lift(task)) => expert.resume(env, task),
            (Expert::Door(expert), Task::Door(task)) => expert.resume(env, task),
            _ => {}
        }
        Ok(expert)
    }

    /// Why the expert has not finished the task, in a sentence, when its episode runs out
    /// of steps: the sub-task it was in, how far the tool (and a mobile base) still was from
    /// where it was heading, and what held the arm back (a joint at its limit, a link
    /// touching the scene, a singularity), as `tandem robot check` names them.
    pub fn stall_reason(&self, env: &Env) -> String {
        let (aim, injected_timeout) = match self {
            Expert::Lift(expert) => (expert.aim(), expert.times_out_on_purpose()),
            Expert::Door(expert) => (expert.aim(), expert.times_out_on_purpose()),
        };
        if injected_timeout {
            return format!(
                "the scripted expert was told to time out (`{}`, the injected `timeout`)",
                aim.phase
            );
        }
        let mut parts = Vec::new();
        if let Some(tool) = aim.tool {
            let tcp = env.tcp_pose();
            let distance = (tool.translation - tcp.translation).length();
            let turn = tool.rotation.angle_between(tcp.rotation);
            parts.push(format!(
                "its tool was {:.1} cm from where it was heading and {turn:.2} rad from the orientation it wanted",
                distance * 100.0
            ));
        }
        if let (Some([x, y]), Some([bx, by, _])) = (aim.base, env.robot().base_pose_2d(env.world()))
        {
            parts.push(format!(
                "its base was {:.1} cm from where it was driving",
                (x - bx).hypot(y - by) * 100.0
            ));
        }
        let attempt = match aim.attempt {
            0 => String::new(),
            n => format!(", attempt {}", n + 1),
        };
        let held = crate::robot_check::what_limits(env).map_or_else(
            || "no joint was at a limit, no link touched the scene and the arm was not near a singularity".to_string(),
            |why| format!("held back by {why}"),
        );
        format!(
            "the scripted expert was still at `{}`{attempt}: {}; {held}",
            aim.phase,
            if parts.is_empty() {
                "it had no target".to_string()
            } else {
                parts.join(", ")
            }
        )
    }

    /// The next command.
    pub fn act(&mut self, env: &Env) -> ExpertAction {
        match (self, env.task()) {
            (Expert::Lift(expert), Task::Lift(task)) => expert.act(env, task),
            (Expert::Door(expert), Task::Door(task)) => expert.act(env, task),
            _ => ExpertAction {
                command: TeleopCommand::idle(),
                terminate: true,
                phase: "wrong task",
            },
        }
    }
}

/// Where an expert was heading at its last step, for [`Expert::stall_reason`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct Aim {
    /// The sub-task.
    pub phase: &'static str,
    /// Failed attempts before this one.
    pub attempt: u32,
    /// The tool pose it steered towards.
    pub tool: Option<Pose>,
    /// The base position (x, y) it drove towards, when it drove the base.
    pub base: Option<[f32; 2]>,
}

impl Aim {
    /// An expert in `phase` that has not stepped yet, so heads nowhere.
    fn nowhere(phase: &'static str, attempt: u32) -> Self {
        Self {
            phase,
            attempt,
            tool: None,
            base: None,
        }
    }
}

/// Seeded Gaussian noise for the linear command, and other seeded draws.
#[derive(Clone, Debug)]
pub struct NoiseSource {
    rng: rand_chacha::ChaCha8Rng,
    /// `None` when the configured noise is zero (or not a valid standard deviation).
    normal: Option<Normal<f32>>,
}

impl NoiseSource {
    fn new(config: ExpertConfig) -> Self {
        let normal = (config.noise > 0.0)
            .then(|| Normal::new(0.0, config.noise).ok())
            .flatten();
        Self {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(config.seed ^ 0x5EED_E8E7),
            normal,
        }
    }

    /// Adds noise to a linear velocity.
    pub fn perturb(&mut self, v: Vector) -> Vector {
        let Some(normal) = self.normal else { return v };
        v + Vector::new(
            normal.sample(&mut self.rng),
            normal.sample(&mut self.rng),
            normal.sample(&mut self.rng),
        )
    }

    /// A uniform draw in `[lo, hi]`.
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        crate::task::uniform(&mut self.rng, lo, hi)
    }
}

/// Phase bookkeeping shared by the experts: the current phase, how many steps it has lasted,
/// and the attempt number (attempt 0 is the one that carries an injected failure).
#[derive(Clone, Debug)]
pub(crate) struct Script<P> {
    pub phase: P,
    pub steps: u32,
    pub attempt: u32,
    inject: Option<FailureReason>,
}

impl<P: Copy> Script<P> {
    fn new(phase: P, inject: Option<FailureReason>) -> Self {
        Self {
            phase,
            steps: 0,
            attempt: 0,
            inject,
        }
    }

    /// Moves to `phase`, restarting its step count.
    fn set(&mut self, phase: P) {
        self.phase = phase;
        self.steps = 0;
    }

    /// Counts one more step in the current phase.
    fn tick(&mut self) {
        self.steps += 1;
    }

    /// Whether this attempt should produce `failure`.
    fn injecting(&self, failure: FailureReason) -> bool {
        self.attempt == 0 && self.inject == Some(failure)
    }

    /// The attempt failed: count it and move to `phase` (backing off).
    fn fail_attempt(&mut self, phase: P) {
        self.attempt += 1;
        self.set(phase);
    }
}

/// Proportional velocity towards a target position, capped in speed.
pub(crate) fn towards(from: Vector, to: Vector, gain: f32, max_speed: f32) -> Vector {
    ((to - from) * gain).clamp_length_max(max_speed)
}

/// Proportional angular velocity (rad/s) from `current` to `target`, capped.
pub(crate) fn turn_towards(
    current: Rotation,
    target: Rotation,
    gain: f32,
    max_rate: f32,
) -> Vector {
    ((target * current.inverse()).to_scaled_axis() * gain).clamp_length_max(max_rate)
}
