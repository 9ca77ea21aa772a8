//! Collection protocols: the rules of an episode, as hooks the step engine calls every control
//! step (as rapier calls its `PhysicsHooks`). A protocol decides who drives (its arbiter), the
//! phase, the reward, the intervention flag, the events, which operator requests it accepts
//! now and why not, and the checks written into the episode's outcome.
//!
//! - [`demo`]: plain demonstrations, whoever drives;
//! - [`vbt`]: Visual Backtracking Teleoperation (seed 004): fail → recover → succeed;
//! - [`hg_dagger`]: human-gated DAgger: the policy drives, the human takes over;
//! - [`dagger_label`]: classic DAgger: the policy drives, the human's commands are labels;
//! - [`robot_gated`]: robot-gated DAgger: the policy asks for help when its monitor alarms;
//! - [`takeover`]: the human taking control and handing it back (shared by the last two and
//!   HG-DAgger).

pub mod dagger_label;
pub mod demo;
pub mod hg_dagger;
pub mod robot_gated;
pub mod takeover;
pub mod vbt;

use std::collections::{BTreeMap, BTreeSet};

use tandem_episode::{ActionSource, EventKind, MonitorSample};
use tandem_input::mapping::ButtonRole;
use tandem_sim::env::Env;
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskStatus;

use crate::operator::OperatorAction;

/// The protocols an episode can be collected under.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    strum::EnumString,
    strum::IntoStaticStr,
    strum::EnumIter,
    strum::Display,
)]
#[strum(serialize_all = "snake_case")]
pub enum ProtocolKind {
    /// Plain demonstrations: start, drive, end.
    #[default]
    Demo,
    /// Fail, recover, then succeed inside one episode.
    Vbt,
    /// The policy drives; the human takes over and hands back.
    HgDagger,
    /// The policy drives; the human's commands are recorded as labels, not executed.
    DaggerLabel,
    /// The policy drives and asks for help when its monitor alarms.
    RobotGated,
}

impl ProtocolKind {
    /// The name recorded in episode files (`demo`, `vbt`, `hg_dagger`, `dagger_label`).
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// Whether a policy drives (the human corrects or labels it).
    pub fn needs_policy(self) -> bool {
        matches!(self, Self::HgDagger | Self::DaggerLabel | Self::RobotGated)
    }

    /// How the protocol is described to the operator.
    pub fn label(self) -> &'static str {
        match self {
            Self::Demo => "demo",
            Self::Vbt => "VBT (fail, recover, succeed)",
            Self::HgDagger => "HG-DAgger (take over)",
            Self::DaggerLabel => "DAgger labelling",
            Self::RobotGated => "Robot-gated DAgger (asks for help)",
        }
    }

    /// A new protocol of this kind with its default parameters.
    pub fn build(self) -> Box<dyn Protocol> {
        match self {
            Self::Demo => Box::new(demo::Demo::default()),
            Self::Vbt => Box::new(vbt::Vbt::new(vbt::VbtParams::default())),
            Self::HgDagger => {
                Box::new(hg_dagger::HgDagger::new(takeover::TakeoverParams::default()))
            }
            Self::RobotGated => Box::new(robot_gated::RobotGated::new(
                robot_gated::RobotGatedParams::default(),
            )),
            Self::DaggerLabel => Box::new(dagger_label::DaggerLabel::new(
                dagger_label::DaggerLabelParams::default(),
            )),
        }
    }
}

/// What the operators proposed for one control step (either may be absent).
#[derive(Clone, Copy, Debug, Default)]
pub struct Proposals<'a> {
    /// The policy's proposal, when a policy runs.
    pub policy: Option<&'a OperatorAction>,
    /// The human's proposal, when a human (or a scripted human) is there.
    pub human: Option<&'a OperatorAction>,
}

/// The arbiter's decision for one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct Arbitration {
    /// Whose command is executed (`idle`: a still command).
    pub source: ActionSource,
    /// h_t: the human is in control in the protocol's sense.
    pub intervention: bool,
    /// Whether the human's command is recorded (`human_action`) this step.
    pub record_human: bool,
    /// Events of this step's decision (takeover, hand back, phase change, refusals).
    pub events: Vec<(EventKind, String)>,
    /// The episode waits: nothing is stepped or recorded (a needed device is gone).
    pub pause: Option<String>,
    /// The robot holds still waiting for the human's help: the step is recorded but does not
    /// count toward the task's step limit.
    pub waiting_for_help: bool,
}

impl Arbitration {
    /// `source` drives, nothing else happens.
    pub fn driven_by(source: ActionSource) -> Self {
        Self {
            source,
            intervention: false,
            record_human: source == ActionSource::Human,
            events: Vec::new(),
            pause: None,
            waiting_for_help: false,
        }
    }
}

/// What the step engine tells the protocol about a step it has taken.
pub struct StepFacts<'a> {
    /// The environment after the step.
    pub env: &'a Env,
    /// The step's index (0-based).
    pub step: u32,
    /// What the task's predicates said.
    pub status: TaskStatus,
    /// How the episode ends here by the task's rules (success, a terminal failure, the driver
    /// giving up, the step limit), if it does.
    pub ending: Option<Ending>,
    /// Who drove it.
    pub source: ActionSource,
    /// The driving operator's own phase (a scripted expert's sub-task; empty for humans).
    pub driver_phase: &'a str,
}

/// The protocol's verdict on a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Judgement {
    /// The transition's reward under the protocol.
    pub reward: f32,
    /// The step's phase, as recorded.
    pub phase: String,
    /// How the episode ends here, if it does (the task's ending, or the protocol's own).
    pub ending: Option<Ending>,
    /// Events the protocol marks at this step.
    pub events: Vec<(EventKind, String)>,
}

/// A stretch of steps with one phase or one driver, for the timeline strip.
#[derive(Clone, Debug, PartialEq)]
pub struct Span {
    /// The phase or driver.
    pub label: String,
    /// First step.
    pub start: u32,
    /// Last step (inclusive).
    pub end: u32,
}

impl Span {
    /// What the span is, for its colour.
    pub fn tone(&self) -> Tone {
        Tone::of(&self.label)
    }
}

/// What a phase or a stretch of the timeline is, for how it is drawn: one of VBT's phases,
/// who drove, or neither (a scripted expert's sub-task, a wait).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Tone {
    /// Anything else.
    #[default]
    Neutral,
    /// VBT's deliberate failure.
    Fail,
    /// VBT's recovery.
    Recover,
    /// VBT's success.
    Succeed,
    /// The human drove.
    Human,
    /// The policy drove.
    Policy,
}

impl Tone {
    /// The tone of a phase or driver as the protocols record and span it (`fail`,
    /// `recover`, `succeed`; `human`, `policy`).
    pub fn of(label: &str) -> Self {
        match label {
            _ if label == vbt::VbtPhase::Fail.name() => Self::Fail,
            _ if label == vbt::VbtPhase::Recover.name() => Self::Recover,
            _ if label == vbt::VbtPhase::Succeed.name() => Self::Succeed,
            HUMAN_SPAN => Self::Human,
            POLICY_SPAN => Self::Policy,
            _ => Self::Neutral,
        }
    }
}

/// The span label of steps the human drove, in the protocols a policy drives.
pub const HUMAN_SPAN: &str = "human";
/// The span label of steps the policy drove.
pub const POLICY_SPAN: &str = "policy";

/// How far the failed attempt of a VBT episode was from the object, once measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NearMiss {
    /// The distance (m).
    pub distance_m: f32,
    /// Whether it is within the protocol's threshold (a near miss, not a far one).
    pub near: bool,
}

/// Extends `spans` with `step` labelled `label`.
pub fn extend_spans(spans: &mut Vec<Span>, label: &str, step: u32) {
    match spans.last_mut() {
        Some(last) if last.label == label => last.end = step,
        _ => spans.push(Span {
            label: label.to_string(),
            start: step,
            end: step,
        }),
    }
}

/// The protocol's state as the operator (and scripted operators) see it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ProtocolStatus {
    /// Which protocol.
    pub kind: ProtocolKind,
    /// The current phase.
    pub phase: String,
    /// The phase is the protocol's own (VBT's), shown to the operator, rather than the
    /// driver's sub-task.
    pub own_phase: bool,
    /// What the operator should do now, for this task.
    pub instruction: String,
    /// The next allowed action, or what has to happen before it is allowed.
    pub next: String,
    /// The button that takes the protocol on (VBT's next phase, the takeover), if one does.
    pub advance: Option<ButtonRole>,
    /// Who drives now.
    pub driver: Driver,
    /// Takeovers so far in this episode.
    pub interventions: u32,
    /// Steps the human drove in this episode.
    pub human_steps: u32,
    /// Steps the policy drove in this episode.
    pub policy_steps: u32,
    /// The last refused request and why (shown in the HUD).
    pub refused: Option<String>,
    /// The phases (or drivers) so far, for the timeline strip.
    pub spans: Vec<Span>,
    /// The human's commands are recorded as labels and not executed.
    pub labelling: bool,
    /// The step at which the driver last changed (the HUD flashes on it).
    pub switched_at: Option<u32>,
    /// The protocol's checks so far (as they will be written into the outcome).
    pub checks: BTreeMap<String, String>,
    /// The checks among them whose value flags the episode for the operator's attention.
    pub flagged: BTreeSet<String>,
    /// The near miss of a VBT episode's failed attempt, once measured.
    pub near_miss: Option<NearMiss>,
    /// While VBT's deliberate failure is still to be made: an attempt this near the task's
    /// target (m) is a near miss (the HUD colours the tool's distance to the target by it).
    pub near_miss_band: Option<f32>,
    /// A failure the task detected in this episode and the protocol took note of.
    pub failure_detected: bool,
    /// The robot holds still and asks for help (robot-gated DAgger).
    pub help_requested: bool,
}

impl ProtocolStatus {
    /// Counts a judged step: who drove it, its stretch on the timeline (`span`: the phase or
    /// the driver), and a failure the task detected.
    pub(crate) fn count_step(&mut self, facts: &StepFacts, span: &str) {
        match facts.source {
            ActionSource::Human => self.human_steps += 1,
            ActionSource::Policy => self.policy_steps += 1,
            ActionSource::Idle => {}
        }
        extend_spans(&mut self.spans, span, facts.step);
        self.failure_detected |= facts.status.failure.is_some();
    }

    /// Seed 002's intervention ratio α (ThriftyDAgger's): the human's share of the steps
    /// someone drove, interventions over all robot actions (0 before any step).
    pub fn intervention_ratio(&self) -> f64 {
        let driven = self.human_steps + self.policy_steps;
        if driven == 0 {
            0.0
        } else {
            f64::from(self.human_steps) / f64::from(driven)
        }
    }
}

/// Who drives, as the HUD shows it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Driver {
    /// The human (or a scripted human).
    #[default]
    Human,
    /// The policy.
    Policy,
    /// Nothing: the robot holds still.
    Nobody,
}

impl From<ActionSource> for Driver {
    fn from(source: ActionSource) -> Self {
        match source {
            ActionSource::Human => Driver::Human,
            ActionSource::Policy => Driver::Policy,
            ActionSource::Idle => Driver::Nobody,
        }
    }
}

/// Limits a protocol puts on the controller and the episode.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Limits {
    /// Step limit (`None`: the task's default).
    pub max_steps: Option<u32>,
    /// Largest tool translation per control step (m; `None`: the controller's default).
    pub max_translation_per_step: Option<f32>,
}

impl Limits {
    /// Sets these limits on `env`, and the defaults where they say `None` (so a protocol
    /// never inherits the limits of the one that ran before it).
    pub fn apply(&self, env: &mut Env) {
        env.set_step_limit(self.max_steps);
        env.set_max_translation_per_step(
            self.max_translation_per_step
                .unwrap_or(tandem_sim::control::IkParams::default().max_translation_per_step),
        );
    }
}

/// A protocol's state copied (for the engine's rewind moments): implemented for every
/// protocol that is `Clone`.
pub trait ProtocolClone {
    /// A copy of the protocol as it is now.
    fn clone_box(&self) -> Box<dyn Protocol>;
}

impl<T: Protocol + Clone + 'static> ProtocolClone for T {
    fn clone_box(&self) -> Box<dyn Protocol> {
        Box::new(self.clone())
    }
}

/// The rules of an episode, called by the step engine.
pub trait Protocol: ProtocolClone + Send {
    /// Which protocol this is.
    fn kind(&self) -> ProtocolKind;

    /// Its parameters, recorded in the episode's `protocol_params`.
    fn params(&self) -> BTreeMap<String, String>;

    /// Limits it puts on the episode (applied to the environment by the engine).
    fn limits(&self) -> Limits {
        Limits::default()
    }

    /// A new episode starts in `env` (just reset).
    fn reset(&mut self, env: &Env);

    /// Decides who drives this step from both proposals (and the protocol requests in them:
    /// next phase, takeover).
    fn arbitrate(&mut self, proposals: &Proposals, env: &Env) -> Arbitration;

    /// Judges the step just taken: reward, phase, ending, events.
    fn judge(&mut self, facts: &StepFacts) -> Judgement;

    /// What the monitor said about the step just judged (robot-gated protocols ask for help
    /// on it); returns the events it marks at the step. The default ignores it.
    fn monitored(&mut self, _sample: &MonitorSample) -> Vec<(EventKind, String)> {
        Vec::new()
    }

    /// The state the HUD and the operators see.
    fn status(&self) -> ProtocolStatus;

    /// The checks written into the episode's outcome (as of now).
    fn checks(&self) -> BTreeMap<String, String> {
        self.status().checks
    }
}

/// The judgement of the protocols without phases of their own: the driver's phase, the
/// task's ending, and a reward of 1 on the step where the success predicate first holds, 0
/// otherwise.
pub(crate) fn plain_judgement(facts: &StepFacts) -> Judgement {
    Judgement {
        reward: if facts.ending == Some(Ending::Success) {
            1.0
        } else {
            0.0
        },
        phase: facts.driver_phase.to_string(),
        ending: facts.ending,
        events: Vec::new(),
    }
}

/// Who drives when nothing special happens: the policy if there is one, else the human.
pub(crate) fn default_driver(proposals: &Proposals) -> ActionSource {
    if proposals.policy.is_some() {
        ActionSource::Policy
    } else if proposals.human.is_some() {
        ActionSource::Human
    } else {
        ActionSource::Idle
    }
}

/// Why the episode must wait: the human's device is gone (and the human is needed).
pub(crate) fn human_pause(proposals: &Proposals) -> Option<String> {
    proposals
        .human
        .filter(|h| h.pause)
        .map(|_| "the device is unplugged: the episode waits until it is back".to_string())
}
