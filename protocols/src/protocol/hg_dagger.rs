//! Human-gated DAgger (HG-DAgger, seed 002): the policy drives; the human takes over with
//! the takeover button (held, or toggled: a parameter) or by moving the device past a
//! threshold, and hands back by the button or by letting the device rest
//! ([`super::takeover`]). A switch applies at the control step that reads it.
//!
//! Every step records the policy's proposal (`policy_action`) and, whenever the human gave a
//! command (drove, or moved the device), `human_action`; `intervention` (h_t) is true exactly
//! while the human drives (`action_source = human`). Each switch is a `takeover` or
//! `hand_back` event. Reward as for demos: 1 when the success predicate first holds.

use std::collections::BTreeMap;

use tandem_episode::ActionSource;
use tandem_input::mapping::ButtonRole;
use tandem_sim::env::Env;

use super::takeover::{TakeoverGate, TakeoverParams};
use super::{
    Arbitration, Driver, HUMAN_SPAN, Judgement, POLICY_SPAN, Proposals, Protocol, ProtocolKind,
    ProtocolStatus, StepFacts, human_pause, plain_judgement,
};

/// The HG-DAgger protocol.
#[derive(Clone, Debug)]
pub struct HgDagger {
    gate: TakeoverGate,
    /// The step about to be taken (for the switch marker).
    step: u32,
    status: ProtocolStatus,
}

impl HgDagger {
    /// The protocol with these takeover parameters.
    pub fn new(params: TakeoverParams) -> Self {
        Self {
            gate: TakeoverGate::new(params),
            step: 0,
            status: ProtocolStatus::default(),
        }
    }
}

impl Protocol for HgDagger {
    fn kind(&self) -> ProtocolKind {
        ProtocolKind::HgDagger
    }

    fn params(&self) -> BTreeMap<String, String> {
        BTreeMap::from(self.gate.params.record())
    }

    fn reset(&mut self, _env: &Env) {
        *self = Self::new(self.gate.params);
        self.status = ProtocolStatus {
            kind: ProtocolKind::HgDagger,
            instruction: "The policy drives: watch it, take over before it fails (the takeover button, or move the device), hand back once it is safe".into(),
            next: "take over when the policy is about to fail".into(),
            driver: Driver::Policy,
            advance: Some(ButtonRole::Takeover),
            ..ProtocolStatus::default()
        };
    }

    fn arbitrate(&mut self, proposals: &Proposals, _env: &Env) -> Arbitration {
        let switch = self.gate.update(proposals.human);
        let source = match (self.gate.human, proposals.policy) {
            (Some(_), _) => ActionSource::Human,
            (None, Some(_)) => ActionSource::Policy,
            (None, None) => ActionSource::Idle,
        };
        let mut arbitration = Arbitration::driven_by(source);
        arbitration.intervention = source == ActionSource::Human;
        arbitration.record_human = proposals
            .human
            .is_some_and(|h| source == ActionSource::Human || self.gate.moving(h));
        arbitration.pause = human_pause(proposals);
        if let Some(event) = switch {
            if event.0 == tandem_episode::EventKind::Takeover {
                self.status.interventions += 1;
            }
            self.status.switched_at = Some(self.step);
            arbitration.events.push(event);
        }
        self.status.driver = source.into();
        self.status.next = match self.gate.human {
            Some(how) => self.gate.params.hand_back_hint(how).into(),
            None => "take over when the policy is about to fail".into(),
        };
        arbitration
    }

    fn judge(&mut self, facts: &StepFacts) -> Judgement {
        let driver = if facts.source == ActionSource::Human {
            HUMAN_SPAN
        } else {
            POLICY_SPAN
        };
        self.status.count_step(facts, driver);
        self.status.phase = facts.driver_phase.to_string();
        self.step = facts.step + 1;
        plain_judgement(facts)
    }

    fn status(&self) -> ProtocolStatus {
        let mut status = self.status.clone();
        status.checks = intervention_checks(&status);
        status
    }
}

/// The intervention figures of a protocol where a policy drives.
pub(crate) fn intervention_checks(status: &ProtocolStatus) -> BTreeMap<String, String> {
    BTreeMap::from([
        (
            "intervention_ratio".to_string(),
            format!("{:.3}", status.intervention_ratio()),
        ),
        ("human_steps".to_string(), status.human_steps.to_string()),
        ("policy_steps".to_string(), status.policy_steps.to_string()),
    ])
}
