//! Visual Backtracking Teleoperation (seed 004 §IV): one episode, three phases in order —
//! **fail** (a deliberate, task-relevant near miss), **recover** (let go, back off,
//! re-approach), **succeed**.
//!
//! - Boundaries are the operator's *next phase* button, confirmed by the task's predicates:
//!   *recover* starts only once the task has detected a recoverable failure in *fail*;
//!   *succeed* only once the gripper is open again (lift: recovery starts by letting go);
//!   the episode ends in *succeed* when the success predicate holds. A refused press says why.
//! - A terminal failure or the step limit ends the episode as invalid for VBT; so does a
//!   success before the *succeed* phase. Invalid episodes are flagged (`vbt_valid = false`,
//!   `vbt_problem`), not hidden.
//! - Near miss: the failed attempt's distance to the object (the task measures it when the
//!   gripper closes, or the tool comes down through the handle's height) against a per-task
//!   threshold, a parameter: 5 cm for lift (gripper centre to the cube's surface); 12 cm for
//!   door, where a press closer than about 8 cm beside the lever's tip catches it with the
//!   hand (measured on seeds 0-6) and so is no miss at all. A far miss is flagged
//!   (`near_miss_ok = false`), not refused.
//! - Reward: −0.01 on every step, +1 on the final transition of a successful *succeed* phase,
//!   so a valid episode of n steps sums to 1 − 0.01·(n − 1).
//! - Limits (protocol parameters, enforced by the controller): the step limit and the
//!   per-step tool displacement. The paper's 100 steps and 5 cm are for a policy acting at a
//!   few hertz; a person at 20 Hz needs about a minute for the three phases, so the default
//!   is 1,200 steps (60 s), and 2.5 cm per step (0.5 m/s) caps a runaway command well above
//!   any device's top speed (keyboard 0.15 m/s, gamepad 0.25 m/s).

use std::collections::{BTreeMap, BTreeSet};

use tandem_episode::{ActionSource, EventKind};
use tandem_input::mapping::ButtonRole;
use tandem_sim::env::Env;
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskKind;

use super::{
    Arbitration, Judgement, Limits, NearMiss, Proposals, Protocol, ProtocolKind, ProtocolStatus,
    Span, StepFacts, human_pause,
};
use crate::operator::OperatorRequest;

/// The VBT protocol's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VbtParams {
    /// Step limit of an episode (control steps).
    pub max_steps: u32,
    /// Largest tool translation per control step (m).
    pub max_translation_per_step: f32,
    /// A failed attempt farther than this from the object is a far miss (m); `None`: the
    /// task's default ([`default_near_miss_threshold`]).
    pub near_miss_threshold_m: Option<f32>,
}

/// The near-miss threshold of a task (m): see the module documentation.
pub fn default_near_miss_threshold(task: TaskKind) -> f32 {
    match task {
        TaskKind::Lift => 0.05,
        TaskKind::Door => 0.12,
    }
}

impl Default for VbtParams {
    fn default() -> Self {
        Self {
            max_steps: 1200,
            max_translation_per_step: 0.025,
            near_miss_threshold_m: None,
        }
    }
}

/// A VBT phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum VbtPhase {
    /// Fail on purpose, narrowly.
    Fail,
    /// Let go, back off, re-approach.
    Recover,
    /// Complete the task.
    Succeed,
}

impl VbtPhase {
    /// The phase's name, as recorded in every step's `phase`.
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// What the operator is asked to do in this phase of `task`.
    pub fn instruction(self, task: TaskKind) -> &'static str {
        match (task, self) {
            (TaskKind::Lift, VbtPhase::Fail) => {
                "Fail on purpose: close the gripper just beside the cube and lift (a near miss)"
            }
            (TaskKind::Lift, VbtPhase::Recover) => {
                "Recover: open the gripper, back off and re-approach the cube"
            }
            (TaskKind::Lift, VbtPhase::Succeed) => "Succeed: grasp the cube and lift it",
            (TaskKind::Door, VbtPhase::Fail) => {
                "Fail on purpose: press down just beside the handle, or push the door while it is latched"
            }
            (TaskKind::Door, VbtPhase::Recover) => {
                "Recover: back off from the door and re-approach the handle"
            }
            (TaskKind::Door, VbtPhase::Succeed) => {
                "Succeed: press the handle, push the door open and drive through"
            }
        }
    }
}

/// The VBT protocol.
#[derive(Clone, Debug)]
pub struct Vbt {
    params: VbtParams,
    task: TaskKind,
    phase: VbtPhase,
    /// The recoverable failure detected in the fail phase: its step and name.
    failure: Option<(u32, &'static str)>,
    /// The failed attempt's distance to the object (m).
    near_miss: Option<f32>,
    /// Why the episode is invalid for VBT, once it is.
    problem: Option<String>,
    /// The episode has ended validly in the succeed phase.
    succeeded: bool,
    /// A refused request and why, for the HUD.
    refused: Option<String>,
    /// A phase change asked for this step, recorded by `judge`.
    pending: Vec<(EventKind, String)>,
    status: ProtocolStatus,
}

impl Vbt {
    /// The protocol with these parameters.
    pub fn new(params: VbtParams) -> Self {
        Self {
            params,
            task: TaskKind::Lift,
            phase: VbtPhase::Fail,
            failure: None,
            near_miss: None,
            problem: None,
            succeeded: false,
            refused: None,
            pending: Vec::new(),
            status: ProtocolStatus::default(),
        }
    }

    /// The current phase.
    pub fn phase(&self) -> VbtPhase {
        self.phase
    }

    /// The near-miss threshold for the task being run (m).
    fn near_miss_threshold(&self) -> f32 {
        self.params
            .near_miss_threshold_m
            .unwrap_or_else(|| default_near_miss_threshold(self.task))
    }

    /// Acts on the operator's *next phase* button.
    fn next_phase(&mut self, env: &Env) {
        let refused = match self.phase {
            VbtPhase::Fail => match self.failure {
                Some((_, reason)) => {
                    self.enter(VbtPhase::Recover, format!("failure {reason} detected"));
                    None
                }
                None => Some(format!(
                    "no failure detected yet: {}, then press next phase",
                    match self.task {
                        TaskKind::Lift =>
                            "close the gripper beside the cube and lift until the task reports missed_grasp",
                        TaskKind::Door =>
                            "press down beside the handle (missed_handle) or push the latched door (latch_not_released)",
                    }
                )),
            },
            VbtPhase::Recover => {
                if self.let_go(env) {
                    self.enter(VbtPhase::Succeed, "recovered".to_string());
                    None
                } else {
                    Some("open the gripper first: recovering starts by letting go".to_string())
                }
            }
            VbtPhase::Succeed => {
                Some("the episode ends by itself once the success predicate holds".to_string())
            }
        };
        self.refused = refused;
    }

    /// Whether recovering has started as it must, by letting go (the gripper opened; the
    /// door's tool has nothing to let go of).
    fn let_go(&self, env: &Env) -> bool {
        self.task == TaskKind::Door
            || env
                .gripper()
                .is_none_or(|g| g.width_target() >= 0.9 * g.max_width)
    }

    /// A refused press is said while it applies: once the failure is detected (fail) or the
    /// gripper opened (recover), the press would be taken, and the refusal goes.
    fn forget_stale_refusal(&mut self, env: &Env) {
        let applies = match self.phase {
            VbtPhase::Fail => self.failure.is_none(),
            VbtPhase::Recover => !self.let_go(env),
            VbtPhase::Succeed => true,
        };
        if !applies {
            self.refused = None;
        }
    }

    fn enter(&mut self, phase: VbtPhase, why: String) {
        self.phase = phase;
        self.pending.push((
            EventKind::PhaseChange,
            format!("{} to {}: {why}", self.status.phase, phase.name()),
        ));
    }

    fn invalid(&mut self, problem: String) {
        if self.problem.is_none() {
            self.problem = Some(problem);
        }
    }

    fn next_hint(&self) -> String {
        match self.phase {
            VbtPhase::Fail => match self.failure {
                Some((_, reason)) => {
                    format!("{reason} detected: press next phase to start recovering")
                }
                None => "make the near miss; the task must detect the failure".into(),
            },
            VbtPhase::Recover => "when re-approaching, press next phase to start succeeding".into(),
            VbtPhase::Succeed => "complete the task: the episode ends on success".into(),
        }
    }

    fn refresh_status(&mut self) {
        let mut checks = BTreeMap::new();
        let complete = self.succeeded && self.problem.is_none();
        checks.insert("vbt_valid".to_string(), complete.to_string());
        let problem = match (&self.problem, self.succeeded) {
            (Some(problem), _) => problem.clone(),
            (None, true) => String::new(),
            (None, false) => format!("ended in the {} phase", self.phase.name()),
        };
        checks.insert("vbt_problem".to_string(), problem);
        let mut flagged = BTreeSet::new();
        if !complete {
            flagged.insert("vbt_valid".to_string());
        }
        self.status.near_miss = self.near_miss.map(|distance| NearMiss {
            distance_m: distance,
            near: distance <= self.near_miss_threshold(),
        });
        if let Some(miss) = self.status.near_miss {
            checks.insert("near_miss_m".to_string(), format!("{:.4}", miss.distance_m));
            checks.insert("near_miss_ok".to_string(), miss.near.to_string());
            if !miss.near {
                flagged.insert("near_miss_ok".to_string());
            }
        }
        for Span { label, start, end } in &self.status.spans {
            checks.insert(format!("phase_{label}_steps"), format!("{start}-{end}"));
        }
        self.status.checks = checks;
        self.status.flagged = flagged;
        self.status.phase = self.phase.name().to_string();
        self.status.instruction = self.phase.instruction(self.task).to_string();
        self.status.next = self.next_hint();
        self.status.refused = self.refused.clone();
        self.status.failure_detected = self.failure.is_some();
        self.status.near_miss_band = (self.phase == VbtPhase::Fail && self.failure.is_none())
            .then(|| self.near_miss_threshold());
    }
}

impl Protocol for Vbt {
    fn kind(&self) -> ProtocolKind {
        ProtocolKind::Vbt
    }

    fn params(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("max_steps".to_string(), self.params.max_steps.to_string()),
            (
                "max_translation_per_step_m".to_string(),
                self.params.max_translation_per_step.to_string(),
            ),
            (
                "near_miss_threshold_m".to_string(),
                self.near_miss_threshold().to_string(),
            ),
            ("step_reward".to_string(), "-0.01".to_string()),
            ("success_reward".to_string(), "1".to_string()),
        ])
    }

    fn limits(&self) -> Limits {
        Limits {
            max_steps: Some(self.params.max_steps),
            max_translation_per_step: Some(self.params.max_translation_per_step),
        }
    }

    fn reset(&mut self, env: &Env) {
        *self = Self {
            task: env.task().kind(),
            status: ProtocolStatus {
                kind: ProtocolKind::Vbt,
                own_phase: true,
                advance: Some(ButtonRole::NextPhase),
                ..ProtocolStatus::default()
            },
            ..Self::new(self.params)
        };
        self.refresh_status();
    }

    fn arbitrate(&mut self, proposals: &Proposals, env: &Env) -> Arbitration {
        if let Some(human) = proposals.human {
            for request in &human.requests {
                if *request == OperatorRequest::NextPhase {
                    self.next_phase(env);
                }
            }
        }
        let mut arbitration = Arbitration::driven_by(if proposals.human.is_some() {
            ActionSource::Human
        } else {
            ActionSource::Idle
        });
        arbitration.pause = human_pause(proposals);
        arbitration.events = std::mem::take(&mut self.pending);
        self.status.driver = arbitration.source.into();
        self.refresh_status();
        arbitration
    }

    fn judge(&mut self, facts: &StepFacts) -> Judgement {
        self.status.count_step(facts, self.phase.name());
        let mut events = Vec::new();
        if let Some(failure) = facts.status.failure
            && !failure.is_terminal()
            && self.phase == VbtPhase::Fail
            && self.failure.is_none()
        {
            self.failure = Some((facts.step, failure.name()));
            self.near_miss = facts.env.task().attempt_miss();
            let threshold = self.near_miss_threshold();
            if let Some(distance) = self.near_miss
                && distance > threshold
            {
                events.push((
                    EventKind::Failure,
                    format!(
                        "far miss: {:.1} cm from the object (near is within {:.1} cm)",
                        distance * 100.0,
                        threshold * 100.0
                    ),
                ));
            }
        }
        let mut reward = -0.01;
        match facts.ending {
            Some(Ending::Success) if self.phase == VbtPhase::Succeed => {
                self.succeeded = true;
                reward = 1.0;
            }
            Some(Ending::Success) => self.invalid(format!(
                "succeeded in the {} phase, before recovering from a failure",
                self.phase.name()
            )),
            Some(Ending::Failure(reason)) => {
                self.invalid(format!("terminal failure {}", reason.name()))
            }
            Some(Ending::Timeout) => self.invalid(format!(
                "step limit reached in the {} phase",
                self.phase.name()
            )),
            None => {}
        }
        self.forget_stale_refusal(facts.env);
        self.refresh_status();
        Judgement {
            reward,
            phase: self.phase.name().to_string(),
            ending: facts.ending,
            events,
        }
    }

    fn status(&self) -> ProtocolStatus {
        self.status.clone()
    }
}
