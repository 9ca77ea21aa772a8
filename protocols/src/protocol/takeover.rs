//! The human taking control from the policy and handing it back, shared by the protocols in
//! which a policy drives: the takeover button (held, or toggled) or moving the device past a
//! threshold takes control; the button, or letting the device rest, hands it back.

use tandem_command::TeleopCommand;
use tandem_episode::EventKind;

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

/// How taking over works.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TakeoverParams {
    /// How the takeover button works.
    pub button: TakeoverButton,
    /// Moving the device this fast takes over (tool m/s; rotation counts at 4×, the base at
    /// 2× this value; 0 switches motion takeover off).
    pub motion_threshold: f32,
    /// After a motion takeover, this many steps at rest hand control back.
    pub release_steps: u32,
}

impl Default for TakeoverParams {
    fn default() -> Self {
        Self {
            button: TakeoverButton::Toggle,
            motion_threshold: 0.05,
            release_steps: 10,
        }
    }
}

impl TakeoverParams {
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

    /// The parameters as recorded in `protocol_params`.
    pub fn record(&self) -> [(String, String); 3] {
        let button: &'static str = self.button.into();
        [
            ("takeover_button".to_string(), button.to_string()),
            (
                "motion_threshold_m_s".to_string(),
                self.motion_threshold.to_string(),
            ),
            ("release_steps".to_string(), self.release_steps.to_string()),
        ]
    }

    /// What hands control back, for the HUD.
    pub fn hand_back_hint(&self, how: Takeover) -> &'static str {
        match (how, self.button) {
            (Takeover::Button, TakeoverButton::Hold) => "release the takeover button to hand back",
            (Takeover::Button, TakeoverButton::Toggle) => "press the takeover button to hand back",
            (Takeover::Motion, _) => "let the device rest to hand back",
        }
    }
}

/// How the human took control.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Takeover {
    /// With the takeover button.
    Button,
    /// By moving the device.
    Motion,
}

/// Whether the human has control, step by step.
#[derive(Clone, Debug)]
pub struct TakeoverGate {
    /// How it works.
    pub params: TakeoverParams,
    /// The human has control, since this takeover.
    pub human: Option<Takeover>,
    /// Steps the device has rested since a motion takeover.
    resting: u32,
}

impl TakeoverGate {
    /// A gate with the policy in control.
    pub fn new(params: TakeoverParams) -> Self {
        Self {
            params,
            human: None,
            resting: 0,
        }
    }

    /// Whether a human proposal moves the device (a person's hand on it, not held still).
    pub fn moving(&self, human: &OperatorAction) -> bool {
        human.hands_on && human.held.is_none() && self.params.moves(&human.command)
    }

    /// Takes in the human's proposal (none: no human); returns the switch it makes, as an
    /// event (`takeover` or `hand_back`) with its reason.
    pub fn update(&mut self, human: Option<&OperatorAction>) -> Option<(EventKind, String)> {
        let before = self.human;
        let after = human.and_then(|h| self.wants_control(h));
        if after != Some(Takeover::Motion) {
            self.resting = 0;
        }
        self.human = after;
        match (before, after) {
            (None, Some(how)) => Some((
                EventKind::Takeover,
                match how {
                    Takeover::Button => "takeover button",
                    Takeover::Motion => "moved the device",
                }
                .to_string(),
            )),
            (Some(_), None) => Some((EventKind::HandBack, "control back to the policy".into())),
            _ => None,
        }
    }

    /// Gives control back to the policy without the human's hand-back (a protocol's own
    /// return rule).
    pub fn release(&mut self) {
        self.human = None;
        self.resting = 0;
    }

    /// Whether the human wants control this step, given how they have it now.
    fn wants_control(&mut self, human: &OperatorAction) -> Option<Takeover> {
        let pressed = human.requests.contains(&OperatorRequest::Takeover);
        let moving = self.moving(human);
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
