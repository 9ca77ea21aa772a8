//! Scripted humans, for headless collection and for tests: they play the human's part of a
//! protocol with the task's privileged state, as a careful person would.
//!
//! - [`ScriptedVbt`]: the expert with the task's near miss injected; it presses *next phase*
//!   once the task has detected the failure, and again when its recovery re-approaches.
//! - [`ScriptedCorrector`]: a clean expert watching the policy; it takes over when the
//!   task's predicates see a failure coming (or one has happened), drives until the step the
//!   failure threatened is behind, and hands back.

use tandem_command::GripperCommand;
use tandem_sim::env::Env;
use tandem_sim::expert::{Expert, ExpertAction, ExpertConfig, ExpertError};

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

    fn stall_reason(&self, env: &Env) -> Option<String> {
        Some(self.expert.stall_reason(env))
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

/// How far the policy's executed motion may be from what the corrector would command before
/// it counts as going astray: this share of the corrector's speed, plus
/// [`ASTRAY_FLOOR_M_S`] (a policy that stalls where the corrector would creep counts too).
const ASTRAY_SHARE: f32 = 0.5;

/// See [`ASTRAY_SHARE`] (tool m/s, in the world).
const ASTRAY_FLOOR_M_S: f32 = 0.03;

/// Steps in a row the policy may go astray before the corrector takes over (0.5 s at 20 Hz).
const ASTRAY_STEPS: u32 = 10;

/// Steps a corrector that took over for a policy gone astray drives before it may hand back
/// (also when the threatened step is not done yet).
const ASTRAY_CORRECTION_STEPS: u32 = 30;

/// A scripted human watching a policy: takes over before (or at) its failure, or when the
/// policy's motion goes astray from what a clean expert would do for half a second (a
/// learned policy wandering, stalling, or hovering with the gripper open, far from any
/// failure predicate), corrects it with a
/// clean expert, and hands back once the threatened step is done (or, after going astray,
/// once it has driven a while).
pub struct ScriptedCorrector {
    expert: Expert,
    /// It wants control (it presses the takeover button on the edges, and holds it).
    wants_control: bool,
    /// The number of task failures it has already reacted to.
    failures_seen: usize,
    /// Steps in a row the policy has gone astray.
    astray: u32,
    /// Steps driven since it took over for a policy gone astray (`None`: it did not).
    correcting: Option<u32>,
    /// Its command is the one executed (the protocol gave it control).
    driving: bool,
}

impl ScriptedCorrector {
    /// The corrector for `env`'s task.
    pub fn new(env: &Env) -> Result<Self, ExpertError> {
        Ok(Self {
            expert: Expert::new(env, Self::config(env))?,
            wants_control: false,
            failures_seen: 0,
            astray: 0,
            correcting: None,
            driving: false,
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
        // While it watches, what it would do is planned afresh from the state the policy
        // leaves: its label, and what the policy going astray is measured against.
        let advice = (!context.in_control)
            .then(|| Expert::resume(env, Self::config(env)).ok())
            .flatten()
            .map(|mut expert| expert.act(env));
        let astray = !self.wants_control && self.went_astray(context, advice.as_ref());
        if !self.wants_control && (asked || env.failure_imminent() || new_failure || astray) {
            // Take over, planning from the state the policy leaves.
            if let Ok(expert) = Expert::resume(env, Self::config(env)) {
                self.expert = expert;
            }
            self.wants_control = true;
            self.correcting = astray.then_some(0);
            requests.push(OperatorRequest::Takeover);
        } else if self.wants_control && context.in_control && self.may_hand_back(env) {
            self.wants_control = false;
            self.correcting = None;
            self.astray = 0;
            requests.push(OperatorRequest::Takeover);
        }
        if let Some(steps) = &mut self.correcting {
            *steps += 1;
        }
        let action = match advice {
            Some(advice) if !context.in_control => advice,
            _ => self.expert.act(env),
        };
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

    fn stall_reason(&self, env: &Env) -> Option<String> {
        Some(self.expert.stall_reason(env))
    }

    fn reset(&mut self, env: &Env) {
        if let Ok(expert) = Expert::new(env, Self::config(env)) {
            self.expert = expert;
        }
        self.wants_control = false;
        self.failures_seen = 0;
        self.astray = 0;
        self.correcting = None;
        self.driving = false;
    }

    fn control_changed(&mut self, _env: &Env, in_control: bool) {
        if self.driving && !in_control {
            // The protocol handed control back (robot-gated's return rule) before it did: it
            // lets go of the takeover, so the next failure, stray or help request is answered
            // (holding on, it never pressed again, and a robot asking for help waited for
            // ever).
            self.wants_control = false;
            self.correcting = None;
            self.astray = 0;
        }
        self.driving = in_control;
    }
}

impl ScriptedCorrector {
    /// Whether the policy's motion has gone astray for [`ASTRAY_STEPS`] steps in a row: the
    /// tool's motion further from the `advice` of a clean expert planning from the state the
    /// policy leaves than [`ASTRAY_SHARE`] allows, or the gripper opening where it would
    /// close (or closing where it would open).
    fn went_astray(&mut self, context: &OperatorContext, advice: Option<&ExpertAction>) -> bool {
        let env = context.env;
        let Some(wanted) = advice.map(|a| a.command) else {
            self.astray = 0;
            return false;
        };
        if context.protocol.driver != crate::protocol::Driver::Policy {
            self.astray = 0;
            return false;
        }
        let (done, _) = env.command_in_world(&context.last_command);
        let (want, _) = env.command_in_world(&wanted);
        let gripper = opens(wanted.gripper).is_some_and(|open| {
            opens(context.last_command.gripper).is_some_and(|done| done != open)
        });
        if (done - want).length() > ASTRAY_SHARE * want.length() + ASTRAY_FLOOR_M_S || gripper {
            self.astray += 1;
        } else {
            self.astray = 0;
        }
        self.astray >= ASTRAY_STEPS
    }

    /// Whether it may give control back: the threatened step is done, or, after taking over
    /// for a policy gone astray, it has driven [`ASTRAY_CORRECTION_STEPS`].
    fn may_hand_back(&self, env: &Env) -> bool {
        env.critical_step_done() && self.correcting.is_none_or(|s| s >= ASTRAY_CORRECTION_STEPS)
    }
}

/// Whether a gripper command opens (`true`) or closes (`false`) the gripper; `None` when it
/// holds.
fn opens(command: GripperCommand) -> Option<bool> {
    match command {
        GripperCommand::Hold => None,
        GripperCommand::Open => Some(true),
        GripperCommand::Close => Some(false),
        GripperCommand::Opening(fraction) => Some(fraction >= 0.5),
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use tandem_sim::env::{Env, EnvConfig};
    use tandem_sim::task::TaskKind;

    use super::ScriptedCorrector;
    use crate::operator::{Operator, OperatorContext, OperatorRequest};
    use crate::protocol::{Driver, ProtocolStatus};

    #[test]
    fn a_corrector_handed_back_by_the_protocol_answers_the_next_help_request() {
        let env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift builds");
        let mut corrector = ScriptedCorrector::new(&env).expect("a corrector");
        let images = BTreeMap::new();
        let asked = ProtocolStatus {
            help_requested: true,
            driver: Driver::Policy,
            ..ProtocolStatus::default()
        };
        let ask = |corrector: &mut ScriptedCorrector| {
            corrector
                .act(&OperatorContext {
                    env: &env,
                    protocol: &asked,
                    in_control: false,
                    failures: &[],
                    images: &images,
                    last_command: Default::default(),
                })
                .requests
        };
        assert_eq!(ask(&mut corrector), vec![OperatorRequest::Takeover]);
        corrector.control_changed(&env, true);
        // The return rule gives control back to the policy; later the robot asks again.
        corrector.control_changed(&env, false);
        assert_eq!(ask(&mut corrector), vec![OperatorRequest::Takeover]);
    }
}
