//! What a learned policy alone would have done from a step of a recorded episode: the
//! episode's executed commands replayed from its seed up to that step, then its policy
//! driving without a human or a monitor until the task ends it. A robot-gated help request
//! after which the policy alone still succeeds was not needed: the monitor's false alarms
//! on a learned policy's own rollouts, which no label in the file can tell.
//!
//! The replay runs through the step engine (the demo protocol, the policy as its driver,
//! [`ReplayThen`] replaying the prefix), so the determinism the determinism check verifies
//! ([`crate::verify`]) puts the world where it was at the step. The episode's step limit
//! applies from the reset as in any episode: steps the robot held waiting for help before
//! the step count against it here.

use std::path::{Path, PathBuf};

use tandem_episode::{EpisodeFile, ReadError};
use tandem_protocols::engine::Engine;
use tandem_protocols::operator::{Operator, ReplayThen};
use tandem_protocols::protocol::ProtocolKind;

use crate::headless::{HeadlessError, RunSummary, run_episode};
use crate::spec::{SessionSpec, SpecError};
use crate::verify::command_of;

/// Why the policy could not be run from the step.
#[derive(Debug, thiserror::Error)]
pub enum UnassistedError {
    /// The episode cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The session (its policy) cannot be built.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// The world cannot be reset to the episode's seed.
    #[error(transparent)]
    Env(#[from] tandem_sim::env::EnvError),
    /// The run stopped.
    #[error(transparent)]
    Run(#[from] HeadlessError),
    /// A recorded step is not a command this build can replay.
    #[error("{}: step {step}: cannot replay its action", path.display())]
    NotReplayable {
        /// The episode file.
        path: PathBuf,
        /// The step.
        step: u32,
    },
    /// `spec` drives no learned policy.
    #[error("no policy to run alone from step {0}: the session has none")]
    NoPolicy(u32),
}

/// How the episode at `path` would have gone had `spec`'s policy driven alone from step
/// `from` on (its steps before `from` replayed as recorded; with `from` past its last
/// step, the whole episode replayed). `spec` gives the task, robot and policy (without a
/// learned one, the task's scripted expert); the seed is the episode's.
pub fn policy_alone_from(
    spec: &SessionSpec,
    path: &Path,
    from: u32,
) -> Result<RunSummary, UnassistedError> {
    let file = EpisodeFile::open(path)?;
    let steps = file.steps()?;
    let alone = SessionSpec {
        protocol: ProtocolKind::Demo,
        monitor: None,
        seed: file.info.seed,
        ..spec.clone()
    };
    let (env, _) = alone.env()?;
    let commands = steps
        .iter()
        .take_while(|s| s.step < from)
        .map(|s| {
            command_of(s, &env).ok_or_else(|| UnassistedError::NotReplayable {
                path: path.to_path_buf(),
                step: s.step,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut operators = alone.operators(&env, None)?;
    let policy = operators
        .policy
        .take()
        .ok_or(UnassistedError::NoPolicy(from))?;
    operators.policy = Some(Box::new(ReplayThen::new(commands, policy)) as Box<dyn Operator>);
    let mut engine = Engine::new(env, ProtocolKind::Demo.build(), operators);
    engine.reset(file.info.seed)?;
    Ok(run_episode(&mut engine, None, |_, _| ())?)
}
