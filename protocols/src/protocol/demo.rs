//! Plain demonstrations: whoever drives (the policy when there is one, else the human) drives
//! the whole episode; the task's predicates end it and suggest its label.
//!
//! Reward: 1 on the step where the success predicate first holds, 0 otherwise. The recorded
//! phase is the driver's own (a scripted expert's sub-task; empty for a person).

use std::collections::BTreeMap;

use tandem_episode::ActionSource;
use tandem_sim::env::Env;

use super::{
    Arbitration, Judgement, Proposals, Protocol, ProtocolKind, ProtocolStatus, StepFacts,
    default_driver, extend_spans, human_pause, success_reward,
};

/// The plain demo protocol.
#[derive(Clone, Debug, Default)]
pub struct Demo {
    status: ProtocolStatus,
}

impl Protocol for Demo {
    fn kind(&self) -> ProtocolKind {
        ProtocolKind::Demo
    }

    fn params(&self) -> BTreeMap<String, String> {
        BTreeMap::new()
    }

    fn reset(&mut self, env: &Env) {
        self.status = ProtocolStatus {
            kind: ProtocolKind::Demo,
            instruction: env.task().instruction().to_string(),
            next: "Enter starts and stops recording; the task's predicates end the episode".into(),
            ..ProtocolStatus::default()
        };
    }

    fn arbitrate(&mut self, proposals: &Proposals, _env: &Env) -> Arbitration {
        let source = default_driver(proposals);
        let mut arbitration = Arbitration::driven_by(source);
        if source == ActionSource::Human {
            arbitration.pause = human_pause(proposals);
        }
        self.status.driver = source.into();
        arbitration
    }

    fn judge(&mut self, facts: &StepFacts) -> Judgement {
        match facts.source {
            ActionSource::Human => self.status.human_steps += 1,
            ActionSource::Policy => self.status.policy_steps += 1,
            ActionSource::Idle => {}
        }
        self.status.phase = facts.driver_phase.to_string();
        extend_spans(&mut self.status.spans, facts.driver_phase, facts.step);
        self.status.failure_detected |= facts.status.failure.is_some();
        Judgement {
            reward: success_reward(facts.ending),
            phase: facts.driver_phase.to_string(),
            ending: facts.ending,
            events: Vec::new(),
        }
    }

    fn status(&self) -> ProtocolStatus {
        self.status.clone()
    }
}
