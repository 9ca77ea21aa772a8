//! Scripted humans, for headless collection and for tests: they play the human's part of a
//! protocol with the task's privileged state, as a careful person would.
//!
//! - [`ScriptedVbt`]: the expert with the task's near miss injected; it presses *next phase*
//!   once the task has detected the failure, and again when its recovery re-approaches.
//! - [`ScriptedCorrector`]: a clean expert watching the policy; it takes over when the
//!   task's predicates see a failure coming (or one has happened), drives until the step the
//!   failure threatened is behind, and hands back.

use tandem_sim::env::Env;
use tandem_sim::expert::{Expert, ExpertConfig, ExpertError};

use super::{Operator, OperatorAction, OperatorContext, OperatorRequest, default_policy_failure};

/// The expert's sub-tasks that start a new attempt at the task (after backing off).
const ATTEMPT_STARTS: [&str; 3] = ["approach", "drive", "reach"];

/// A scripted VBT operator: fails narrowly on purpose, recovers, succeeds, and marks the
/// phase boundaries itself.
pub struct ScriptedVbt {
    expert: Expert,
    /// Its sub-task in the previous step.
    last_phase: String,
    /// It has asked for the recover phase and not yet for the succeed phase.
    recovering: bool,
    /// Steps since it last pressed the button (a refused press is tried again later).
    since_press: u32,
}

impl ScriptedVbt {
    /// The operator for `env`'s task.
    pub fn new(env: &Env) -> Result<Self, ExpertError> {
        Ok(Self {
            expert: Expert::new(env, Self::config(env))?,
            last_phase: String::new(),
            recovering: false,
            since_press: 0,
        })
    }

    fn config(env: &Env) -> ExpertConfig {
        ExpertConfig {
            noise: 0.0,
            inject: Some(default_policy_failure(env.task().kind())),
            recover: true,
            seed: env.config().seed,
        }
    }
}

impl Operator for ScriptedVbt {
    fn name(&self) -> String {
        "scripted_vbt".into()
    }

    fn act(&mut self, context: &OperatorContext) -> OperatorAction {
        let action = self.expert.act(context.env);
        self.since_press += 1;
        let mut requests = Vec::new();
        let phase = context.protocol.phase.as_str();
        let new_attempt = ATTEMPT_STARTS.contains(&action.phase)
            && !ATTEMPT_STARTS.contains(&self.last_phase.as_str());
        let press = match phase {
            "fail" => context.protocol.failure_detected,
            "recover" => new_attempt || self.recovering,
            _ => false,
        };
        if press && self.since_press > 10 {
            requests.push(OperatorRequest::NextPhase);
            self.since_press = 0;
            self.recovering = phase == "recover";
        }
        if phase == "succeed" {
            self.recovering = false;
        }
        self.last_phase = action.phase.to_string();
        OperatorAction {
            command: action.command,
            phase: action.phase.to_string(),
            give_up: action.terminate,
            requests,
            device: "scripted VBT operator".into(),
            ..OperatorAction::default()
        }
    }

    fn reset(&mut self, env: &Env) {
        if let Ok(expert) = Expert::new(env, Self::config(env)) {
            self.expert = expert;
        }
        self.last_phase.clear();
        self.recovering = false;
        self.since_press = 0;
    }
}

/// A scripted human watching a policy: takes over before (or at) its failure, corrects it
/// with a clean expert, and hands back once the threatened step is done.
pub struct ScriptedCorrector {
    expert: Expert,
    /// It wants control (it presses the takeover button on the edges, and holds it).
    wants_control: bool,
    /// The number of task failures it has already reacted to.
    failures_seen: usize,
}

impl ScriptedCorrector {
    /// The corrector for `env`'s task.
    pub fn new(env: &Env) -> Result<Self, ExpertError> {
        Ok(Self {
            expert: Expert::new(env, Self::config(env))?,
            wants_control: false,
            failures_seen: 0,
        })
    }

    fn config(env: &Env) -> ExpertConfig {
        ExpertConfig {
            seed: env.config().seed,
            ..ExpertConfig::default()
        }
    }
}

impl Operator for ScriptedCorrector {
    fn name(&self) -> String {
        "scripted_corrector".into()
    }

    fn act(&mut self, context: &OperatorContext) -> OperatorAction {
        let env = context.env;
        let new_failure = context.failures.len() > self.failures_seen;
        self.failures_seen = context.failures.len();
        let mut requests = Vec::new();
        let asked = context.protocol.help_requested;
        if !self.wants_control && (asked || env.failure_imminent() || new_failure) {
            // Take over, planning from the state the policy leaves.
            if let Ok(expert) = Expert::resume(env, Self::config(env)) {
                self.expert = expert;
            }
            self.wants_control = true;
            requests.push(OperatorRequest::Takeover);
        } else if self.wants_control && context.in_control && env.critical_step_done() {
            self.wants_control = false;
            requests.push(OperatorRequest::Takeover);
        }
        let action = self.expert.act(env);
        OperatorAction {
            command: action.command,
            phase: action.phase.to_string(),
            give_up: action.terminate,
            requests,
            takeover_held: self.wants_control,
            hands_on: self.wants_control,
            device: "scripted corrector".into(),
            ..OperatorAction::default()
        }
    }

    fn reset(&mut self, env: &Env) {
        if let Ok(expert) = Expert::new(env, Self::config(env)) {
            self.expert = expert;
        }
        self.wants_control = false;
        self.failures_seen = 0;
    }
}
