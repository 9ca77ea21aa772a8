//! Running an episode to its end with the scripted expert: the loop behind headless runs,
//! recordings, tests and benchmarks.

use crate::control::TeleopCommand;
use crate::env::Env;
use crate::expert::{Expert, ExpertAction};
use crate::task::{FailureReason, TaskStatus};

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ending {
    /// The success predicate held.
    Success,
    /// A terminal failure, or the expert gave up after a failure.
    Failure(FailureReason),
    /// The step limit was reached.
    Timeout,
}

/// What happened in an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    pub ending: Ending,
    /// Control steps taken.
    pub steps: u32,
    /// Every failure the task detected, with its step.
    pub failures: Vec<(u32, FailureReason)>,
}

/// One control step as the loop saw it.
pub struct StepReport<'a> {
    pub step: u32,
    pub command: &'a TeleopCommand,
    pub action: &'a ExpertAction,
    pub status: TaskStatus,
    /// How the episode ends, when this is its last step.
    pub ending: Option<Ending>,
    pub env: &'a Env,
}

/// Steps `env` with `expert` until success, a terminal failure, the expert's stop or the
/// step limit; `on_step` sees every step.
pub fn run_expert(
    env: &mut Env,
    expert: &mut Expert,
    mut on_step: impl FnMut(&StepReport),
) -> EpisodeSummary {
    let mut failures = Vec::new();
    let max = env.max_steps();
    loop {
        let action = expert.act(env);
        let status = env.step(&action.command);
        let step = env.step_index();
        if let Some(failure) = status.failure {
            failures.push((step, failure));
        }
        let ending = if status.success {
            Some(Ending::Success)
        } else if let Some(f) = status.failure.filter(|f| f.is_terminal()) {
            Some(Ending::Failure(f))
        } else if action.terminate {
            Some(
                failures
                    .first()
                    .map(|&(_, f)| Ending::Failure(f))
                    .unwrap_or(Ending::Timeout),
            )
        } else if step >= max {
            Some(Ending::Timeout)
        } else {
            None
        };
        on_step(&StepReport {
            step,
            command: &action.command,
            action: &action,
            status,
            ending,
            env,
        });
        if let Some(ending) = ending {
            return EpisodeSummary {
                ending,
                steps: step,
                failures,
            };
        }
    }
}
