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
    default_driver, human_pause, plain_judgement,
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
        self.status.count_step(facts, facts.driver_phase);
        self.status.phase = facts.driver_phase.to_string();
        plain_judgement(facts)
    }

    fn status(&self) -> ProtocolStatus {
        self.status.clone()
    }
}
