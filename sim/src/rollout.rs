//! Running an episode to its end with the scripted expert: the loop behind headless runs,
//! recordings, tests and benchmarks.

use crate::env::Env;
use crate::expert::{Expert, ExpertAction};
use crate::task::{FailureReason, TaskStatus};
use tandem_command::TeleopCommand;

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
    /// How the episode ended.
    pub ending: Ending,
    /// Control steps taken.
    pub steps: u32,
    /// Every failure the task detected, with its step.
    pub failures: Vec<(u32, FailureReason)>,
}

/// One control step as the loop saw it.
pub struct StepReport<'a> {
    /// Control steps taken since the reset, this one included.
    pub step: u32,
    /// The command applied this step.
    pub command: &'a TeleopCommand,
    /// The expert's output this step (command, phase, whether to stop).
    pub action: &'a ExpertAction,
    /// What the task's predicates said after the step.
    pub status: TaskStatus,
    /// How the episode ends, when this is its last step.
    pub ending: Option<Ending>,
    /// The environment after the step.
    pub env: &'a Env,
}

/// Decides when an episode ends, step by step, whoever drives: success, a terminal failure,
/// the driver giving up (the expert's `terminate`), or the step limit.
#[derive(Clone, Debug, Default)]
pub struct EpisodeTracker {
    /// Every failure the task detected so far, with its step.
    pub failures: Vec<(u32, FailureReason)>,
    /// Steps the robot was held still waiting for help (robot-gated DAgger): they do not
    /// count toward the step limit, so a late answer does not end the episode as a timeout,
    /// up to as many as the limit itself ([`Self::excused`]).
    pub held: u32,
}

impl EpisodeTracker {
    /// Takes in the status after control step `step` (1-based count of steps taken) of an
    /// episode limited to `max_steps`; returns how it ends, if it does here.
    pub fn observe(
        &mut self,
        step: u32,
        status: TaskStatus,
        give_up: bool,
        max_steps: u32,
    ) -> Option<Ending> {
        if let Some(failure) = status.failure {
            self.failures.push((step, failure));
        }
        if status.success {
            Some(Ending::Success)
        } else if let Some(f) = status.failure.filter(|f| f.is_terminal()) {
            Some(Ending::Failure(f))
        } else if give_up {
            Some(self.ending_so_far())
        } else if step.saturating_sub(self.excused(max_steps)) >= max_steps {
            Some(Ending::Timeout)
        } else {
            None
        }
    }

    /// The held steps that do not count toward a step limit of `max_steps`: all of them, up
    /// to `max_steps`. A robot left waiting longer than its episode's own length times out,
    /// so an episode nobody answers (a person gone, a scripted human that never takes over)
    /// does not run, and grow its file, for ever.
    pub fn excused(&self, max_steps: u32) -> u32 {
        self.held.min(max_steps)
    }

    /// Counts a step the robot was held still waiting for help (see [`Self::held`]).
    pub fn hold(&mut self) {
        self.held += 1;
    }

    /// How the episode would be labelled if it stopped now without success: its first
    /// failure, or a timeout when nothing failed.
    pub fn ending_so_far(&self) -> Ending {
        self.failures
            .first()
            .map(|&(_, f)| Ending::Failure(f))
            .unwrap_or(Ending::Timeout)
    }
}

/// Steps `env` with `expert` until success, a terminal failure, the expert's stop or the
/// step limit; `on_step` sees every step.
pub fn run_expert(
    env: &mut Env,
    expert: &mut Expert,
    mut on_step: impl FnMut(&StepReport),
) -> EpisodeSummary {
    let mut tracker = EpisodeTracker::default();
    let max = env.max_steps();
    loop {
        let action = expert.act(env);
        let status = env.step(&action.command);
        let step = env.step_index();
        let ending = tracker.observe(step, status, action.terminate, max);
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
                failures: tracker.failures,
            };
        }
    }
}
