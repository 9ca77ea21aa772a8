//! Human-gated DAgger (HG-DAgger, seed 002): the policy drives; the human takes over with
//! the takeover button (held, or toggled: a parameter) or by moving the device past a
//! threshold, and hands back by the button or by letting the device rest. A switch applies at
//! the control step that reads it.
//!
//! Every step records the policy's proposal (`policy_action`) and, whenever the human gave a
//! command (drove, or moved the device), `human_action`; `intervention` (h_t) is true exactly
//! while the human drives (`action_source = human`). Each switch is a `takeover` or
//! `hand_back` event. Reward as for demos: 1 when the success predicate first holds.

use std::collections::BTreeMap;

use tandem_episode::{ActionSource, EventKind};
use tandem_sim::control::TeleopCommand;
use tandem_sim::env::Env;

use super::{
    Arbitration, Judgement, Proposals, Protocol, ProtocolKind, ProtocolStatus, StepFacts,
    human_pause, plain_judgement,
};
use crate::operator::{OperatorAction, OperatorRequest};

/// How the takeover button works.
#[derive(Clone, Copy, Debug, PartialEq, Eq, strum::EnumString, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum TakeoverButton {
    /// The human drives while the button is held.
    Hold,
    /// A press takes over, the next hands back.
    Toggle,
}

/// The HG-DAgger protocol's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HgDaggerParams {
    /// How the takeover button works.
    pub button: TakeoverButton,
    /// Moving the device this fast takes over (tool m/s; rotation counts at 4×, the base at
    /// 2× this value; 0 switches motion takeover off).
    pub motion_threshold: f32,
    /// After a motion takeover, this many steps at rest hand control back.
    pub release_steps: u32,
}

impl Default for HgDaggerParams {
    fn default() -> Self {
        Self {
            button: TakeoverButton::Toggle,
            motion_threshold: 0.05,
            release_steps: 10,
        }
    }
}

impl HgDaggerParams {
    /// Whether `command` moves the device past the motion threshold.
    pub fn moves(&self, command: &TeleopCommand) -> bool {
        if self.motion_threshold <= 0.0 {
            return false;
        }
        let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
        norm(&command.linear) >= self.motion_threshold
            || norm(&command.angular) >= 4.0 * self.motion_threshold
            || norm(&command.base) >= 2.0 * self.motion_threshold
    }
}

/// How the human took control.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Takeover {
    Button,
    Motion,
}

/// The HG-DAgger protocol.
#[derive(Clone, Debug)]
pub struct HgDagger {
    params: HgDaggerParams,
    /// The human drives, since this takeover.
    human: Option<Takeover>,
    /// Steps the device has rested since a motion takeover.
    resting: u32,
    /// The step about to be taken (for the switch marker).
    step: u32,
    status: ProtocolStatus,
}

impl HgDagger {
    /// The protocol with these parameters.
    pub fn new(params: HgDaggerParams) -> Self {
        Self {
            params,
            human: None,
            resting: 0,
            step: 0,
            status: ProtocolStatus::default(),
        }
    }

    /// Whether the human wants control this step, given how they have it now.
    fn wants_control(&mut self, human: &OperatorAction) -> Option<Takeover> {
        let pressed = human.requests.contains(&OperatorRequest::Takeover);
        let moving = human.hands_on && human.held.is_none() && self.params.moves(&human.command);
        match (self.human, self.params.button) {
            (None, TakeoverButton::Toggle) if pressed => Some(Takeover::Button),
            (None, TakeoverButton::Hold) if human.takeover_held => Some(Takeover::Button),
            (None, _) if moving => Some(Takeover::Motion),
            (None, _) => None,
            (Some(Takeover::Button), TakeoverButton::Toggle) => {
                (!pressed).then_some(Takeover::Button)
            }
            (Some(Takeover::Button), TakeoverButton::Hold) => {
                human.takeover_held.then_some(Takeover::Button)
            }
            (Some(Takeover::Motion), _) => {
                if pressed {
                    return None;
                }
                self.resting = if moving { 0 } else { self.resting + 1 };
                (self.resting < self.params.release_steps).then_some(Takeover::Motion)
            }
        }
    }
}

impl Protocol for HgDagger {
    fn kind(&self) -> ProtocolKind {
        ProtocolKind::HgDagger
    }

    fn params(&self) -> BTreeMap<String, String> {
        let button: &'static str = self.params.button.into();
        BTreeMap::from([
            ("takeover_button".to_string(), button.to_string()),
            (
                "motion_threshold_m_s".to_string(),
                self.params.motion_threshold.to_string(),
            ),
            (
                "release_steps".to_string(),
                self.params.release_steps.to_string(),
            ),
        ])
    }

    fn reset(&mut self, env: &Env) {
        *self = Self::new(self.params);
        self.status = ProtocolStatus {
            kind: ProtocolKind::HgDagger,
            instruction: format!(
                "The policy drives: watch it, take over before it fails ({}), hand back once it is safe",
                match self.params.button {
                    TakeoverButton::Hold => "hold the takeover button or move the device",
                    TakeoverButton::Toggle => "press the takeover button or move the device",
                }
            ),
            next: "take over when the policy is about to fail".into(),
            driver: super::Driver::Policy,
            ..ProtocolStatus::default()
        };
        let _ = env;
    }

    fn arbitrate(&mut self, proposals: &Proposals, _env: &Env) -> Arbitration {
        let before = self.human;
        let after = match proposals.human {
            Some(human) => self.wants_control(human),
            None => None,
        };
        if after != Some(Takeover::Motion) {
            self.resting = 0;
        }
        self.human = after;
        let source = match (after, proposals.policy) {
            (Some(_), _) => ActionSource::Human,
            (None, Some(_)) => ActionSource::Policy,
            (None, None) => ActionSource::Idle,
        };
        let mut arbitration = Arbitration::driven_by(source);
        arbitration.intervention = source == ActionSource::Human;
        arbitration.record_human = proposals.human.is_some_and(|h| {
            source == ActionSource::Human || (h.hands_on && self.params.moves(&h.command))
        });
        arbitration.pause = human_pause(proposals);
        match (before, after) {
            (None, Some(how)) => {
                self.status.interventions += 1;
                self.status.switched_at = Some(self.step);
                arbitration.events.push((
                    EventKind::Takeover,
                    match how {
                        Takeover::Button => "takeover button",
                        Takeover::Motion => "moved the device",
                    }
                    .to_string(),
                ));
            }
            (Some(_), None) => {
                self.status.switched_at = Some(self.step);
                arbitration.events.push((
                    EventKind::HandBack,
                    "control back to the policy".to_string(),
                ));
            }
            _ => {}
        }
        self.status.driver = source.into();
        self.status.next = match after {
            Some(Takeover::Button) => match self.params.button {
                TakeoverButton::Hold => "release the takeover button to hand back".into(),
                TakeoverButton::Toggle => "press the takeover button to hand back".into(),
            },
            Some(Takeover::Motion) => "let the device rest to hand back".into(),
            None => "take over when the policy is about to fail".into(),
        };
        arbitration
    }

    fn judge(&mut self, facts: &StepFacts) -> Judgement {
        let driver = if facts.source == ActionSource::Human {
            "human"
        } else {
            "policy"
        };
        self.status.count_step(facts, driver);
        self.status.phase = facts.driver_phase.to_string();
        self.step = facts.step + 1;
        plain_judgement(facts)
    }

    fn status(&self) -> ProtocolStatus {
        let mut status = self.status.clone();
        status.checks = BTreeMap::from([
            (
                "intervention_ratio".to_string(),
                format!("{:.3}", status.intervention_ratio()),
            ),
            ("human_steps".to_string(), status.human_steps.to_string()),
            ("policy_steps".to_string(), status.policy_steps.to_string()),
        ]);
        status
    }
}
