//! Robot-gated DAgger (seed 002's ThriftyDAgger, with a monitor of seed 000 or 001): the
//! policy drives; when the monitor's ask-for-help rule fires, the robot holds still and asks
//! for help (a `help_request` event; the window shows a banner); the human takes over (the
//! takeover button or moving the device, [`super::takeover`]); control returns when the human
//! hands back, or by the return rule for `return_steps` steps: under ThriftyDAgger's rule the
//! monitor's own return condition (its δ_r and β_r, `MonitorSample::may_return`), otherwise
//! the monitor no longer alarms and the actions agree (`‖a_r − a_h‖² < return_agreement`).
//!
//! Without a monitor the robot never asks; the human may still take over at any time, and a
//! takeover nobody asked for is the human's until they hand back, as under HG-DAgger: the
//! return rule answers the robot's requests only. (Applied to every takeover it handed
//! control back in the middle of a correction, as soon as the policy agreed with the
//! corrector for half a second; the policy strayed again, and `tandem bench dagger --tasks
//! door --protocol robot-gated` fell from 76 % after the demos to 0 % after four rounds,
//! where it now reaches 80 %.)
//! `/monitor` is written on every step the monitor ran. Reward as for demos.

use std::collections::BTreeMap;

use tandem_episode::{ActionSource, EventKind, MonitorSample};
use tandem_input::mapping::ButtonRole;
use tandem_sim::env::Env;

use super::hg_dagger::intervention_checks;
use super::takeover::{TakeoverGate, TakeoverParams};
use super::{
    Arbitration, Driver, HUMAN_SPAN, Judgement, POLICY_SPAN, Proposals, Protocol, ProtocolKind,
    ProtocolStatus, StepFacts, human_pause, plain_judgement,
};

/// The robot-gated protocol's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotGatedParams {
    /// How the human takes over and hands back.
    pub takeover: TakeoverParams,
    /// Squared disagreement of the actions (the executed-action layout) below which the
    /// return rule may hand control back.
    pub return_agreement: f32,
    /// Steps the return rule must hold before control returns.
    pub return_steps: u32,
}

impl Default for RobotGatedParams {
    fn default() -> Self {
        Self {
            takeover: TakeoverParams::default(),
            return_agreement: 0.005,
            return_steps: 10,
        }
    }
}

/// The robot-gated protocol.
#[derive(Clone, Debug)]
pub struct RobotGated {
    params: RobotGatedParams,
    gate: TakeoverGate,
    /// The robot is waiting for help since this step.
    asking: Option<u32>,
    /// The monitor's last sample.
    last: Option<MonitorSample>,
    /// Steps the return rule has held.
    agreeing: u32,
    /// The human's takeover answers a help request (only then may the return rule hand
    /// control back).
    answering: bool,
    step: u32,
    status: ProtocolStatus,
}

impl RobotGated {
    /// The protocol with these parameters.
    pub fn new(params: RobotGatedParams) -> Self {
        Self {
            params,
            gate: TakeoverGate::new(params.takeover),
            asking: None,
            last: None,
            agreeing: 0,
            answering: false,
            step: 0,
            status: ProtocolStatus::default(),
        }
    }
}

impl Protocol for RobotGated {
    fn kind(&self) -> ProtocolKind {
        ProtocolKind::RobotGated
    }

    fn params(&self) -> BTreeMap<String, String> {
        let mut params = BTreeMap::from(self.params.takeover.record());
        params.insert(
            "return_agreement".into(),
            self.params.return_agreement.to_string(),
        );
        params.insert("return_steps".into(), self.params.return_steps.to_string());
        params
    }

    fn reset(&mut self, _env: &Env) {
        *self = Self::new(self.params);
        self.status = ProtocolStatus {
            kind: ProtocolKind::RobotGated,
            instruction: "The policy drives and asks for help when its monitor alarms: take over then, hand back once it is safe".into(),
            next: "wait for a help request (or take over)".into(),
            driver: Driver::Policy,
            advance: Some(ButtonRole::Takeover),
            ..ProtocolStatus::default()
        };
    }

    fn arbitrate(&mut self, proposals: &Proposals, _env: &Env) -> Arbitration {
        let mut events = Vec::new();
        let switch = self.gate.update(proposals.human);
        if let Some(event) = switch {
            if event.0 == EventKind::Takeover {
                self.status.interventions += 1;
                self.answering = self.asking.is_some();
                self.asking = None;
            }
            self.status.switched_at = Some(self.step);
            // The rule counts agreement within one takeover only.
            self.agreeing = 0;
            events.push(event);
        }
        // The return rule, for help the robot asked for: no alarm any more and the actions
        // agree, for a while.
        if self.gate.human.is_some()
            && self.answering
            && let (Some(policy), Some(human)) = (proposals.policy, proposals.human)
        {
            let disagreement: f32 = policy
                .command
                .linear
                .iter()
                .zip(&human.command.linear)
                .chain(policy.command.angular.iter().zip(&human.command.angular))
                .chain(policy.command.base.iter().zip(&human.command.base))
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            // Under ThriftyDAgger's rule the monitor decides (its δ_r and β_r); otherwise the
            // monitor must be calm and the actions agree within `return_agreement`.
            let may_return = match self.last.as_ref() {
                Some(MonitorSample {
                    may_return: Some(thrifty),
                    ..
                }) => *thrifty,
                Some(sample) => !sample.alarm && disagreement < self.params.return_agreement,
                None => false,
            };
            self.agreeing = if may_return { self.agreeing + 1 } else { 0 };
            if self.agreeing >= self.params.return_steps {
                self.gate.release();
                self.agreeing = 0;
                self.status.switched_at = Some(self.step);
                events.push((
                    EventKind::HandBack,
                    "the actions agree and the monitor is calm".into(),
                ));
            }
        }
        let source = match (self.gate.human, self.asking, proposals.policy) {
            (Some(_), _, _) => ActionSource::Human,
            (None, Some(_), _) | (None, None, None) => ActionSource::Idle,
            (None, None, Some(_)) => ActionSource::Policy,
        };
        let mut arbitration = Arbitration::driven_by(source);
        arbitration.intervention = source == ActionSource::Human;
        arbitration.record_human = proposals
            .human
            .is_some_and(|h| source == ActionSource::Human || self.gate.moving(h));
        arbitration.pause = human_pause(proposals);
        arbitration.waiting_for_help = self.gate.human.is_none() && self.asking.is_some();
        arbitration.events = events;
        self.status.driver = source.into();
        self.status.help_requested = self.asking.is_some();
        self.status.next = match (self.gate.human, self.asking) {
            (Some(how), _) => self.params.takeover.hand_back_hint(how).into(),
            (None, Some(_)) => "HELP REQUESTED: take over".into(),
            (None, None) => "wait for a help request (or take over)".into(),
        };
        arbitration
    }

    fn judge(&mut self, facts: &StepFacts) -> Judgement {
        let driver = match facts.source {
            ActionSource::Human => HUMAN_SPAN,
            ActionSource::Policy => POLICY_SPAN,
            ActionSource::Idle => "waiting",
        };
        self.status.count_step(facts, driver);
        self.status.phase = facts.driver_phase.to_string();
        self.step = facts.step + 1;
        plain_judgement(facts)
    }

    fn monitored(&mut self, sample: &MonitorSample) -> Vec<(EventKind, String)> {
        self.last = Some(sample.clone());
        if sample.alarm && self.gate.human.is_none() && self.asking.is_none() {
            self.asking = Some(sample.step);
            self.status.help_requested = true;
            return vec![(
                EventKind::HelpRequest,
                format!(
                    "the monitor's rule fired{}",
                    sample
                        .value
                        .map(|v| format!(" (V = {v:.2})"))
                        .or(sample
                            .failure_probability
                            .map(|p| format!(" (P(failure) = {p:.2})")))
                        .unwrap_or_default()
                ),
            )];
        }
        Vec::new()
    }

    fn status(&self) -> ProtocolStatus {
        let mut status = self.status.clone();
        status.checks = intervention_checks(&status);
        status
    }
}

#[cfg(test)]
mod tests {
    use tandem_episode::MonitorSample;
    use tandem_sim::env::{Env, EnvConfig};
    use tandem_sim::rollout::Ending;
    use tandem_sim::task::TaskKind;

    use tandem_episode::{ActionSource, EventKind};

    use super::{RobotGated, RobotGatedParams};
    use crate::engine::{Engine, StepRecord};
    use crate::monitor::Monitor;
    use crate::operator::{Operator, OperatorAction, OperatorContext, OperatorRequest, Operators};
    use crate::protocol::hg_dagger::HgDagger;
    use crate::protocol::takeover::TakeoverParams;
    use crate::protocol::{Proposals, Protocol};

    /// A policy, or a human who never answers: always proposes to hold still.
    struct Still;

    impl Operator for Still {
        fn name(&self) -> String {
            "still".into()
        }
        fn act(&mut self, _context: &OperatorContext) -> OperatorAction {
            OperatorAction::default()
        }
        fn reset(&mut self, _env: &Env) {}
    }

    /// A monitor whose rule fires on every step.
    struct AlwaysAlarms;

    impl Monitor for AlwaysAlarms {
        fn name(&self) -> String {
            "always".into()
        }
        fn reset(&mut self, _env: &Env) {}
        fn observe(
            &mut self,
            _env: &Env,
            step: &StepRecord,
        ) -> Result<Option<MonitorSample>, crate::monitor::MonitorStopped> {
            Ok(Some(MonitorSample {
                step: step.step,
                t: step.t,
                value: Some(-1.0),
                failure_probability: None,
                novelty: None,
                alarm: true,
                count: None,
                needed: None,
                may_return: None,
            }))
        }
    }

    /// Steps an engine of `protocol` on lift (its step limit, the task's, is returned too),
    /// whose monitor always alarms and whose human never answers; the step at which it ended,
    /// if it did within `steps`.
    fn ends_at(protocol: Box<dyn Protocol>, steps: u32) -> (u32, Option<(u32, Ending)>) {
        let env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift builds");
        let operators = Operators {
            policy: Some(Box::new(Still)),
            human: Some(Box::new(Still)),
        };
        let mut engine = Engine::new(env, protocol, operators);
        engine.set_monitor(Box::new(AlwaysAlarms));
        let limit = engine.env().max_steps();
        let ended = (0..steps).find_map(|_| {
            let record = engine.step(None).record.expect("nothing pauses");
            record.ending.map(|e| (record.step, e))
        });
        (limit, ended)
    }

    #[test]
    fn steps_held_waiting_for_help_do_not_count_toward_the_step_limit_up_to_the_limit_again() {
        // The robot asks after its first step and waits: well past the limit it still waits.
        let gated = || Box::new(RobotGated::new(RobotGatedParams::default()));
        let (limit, ended) = ends_at(gated(), 460);
        assert_eq!(limit, 400);
        assert_eq!(ended, None);
        // Nobody ever answers: once it has waited as long as an episode lasts, it times out
        // (the steps it moved, and the limit's worth it waited).
        let (_, ended) = ends_at(gated(), 2000);
        assert_eq!(ended, Some((2 * limit - 1, Ending::Timeout)));
        // The same still policy under HG-DAgger (no request, nothing held) times out.
        let hg = Box::new(HgDagger::new(TakeoverParams::default()));
        assert_eq!(ends_at(hg, 460).1, Some((limit - 1, Ending::Timeout)));
    }

    /// The monitor's sample at `step`: alarming (V = −1) or calm (V = 1).
    fn sample(step: u32, alarm: bool) -> MonitorSample {
        MonitorSample {
            step,
            t: 0.0,
            value: Some(if alarm { -1.0 } else { 1.0 }),
            failure_probability: None,
            novelty: None,
            alarm,
            count: None,
            needed: None,
            may_return: None,
        }
    }

    /// The proposals of the return-rule tests: the policy's (holding still), and the human's
    /// the same command with control held, or with the takeover button pressed as well.
    struct Hands {
        policy: OperatorAction,
        holding: OperatorAction,
        pressing: OperatorAction,
    }

    impl Hands {
        fn new() -> Self {
            let holding = OperatorAction {
                takeover_held: true,
                hands_on: true,
                ..OperatorAction::default()
            };
            Self {
                policy: OperatorAction::default(),
                pressing: OperatorAction {
                    requests: vec![OperatorRequest::Takeover],
                    ..holding.clone()
                },
                holding,
            }
        }
    }

    /// Who drives each of 40 steps in which the human holds control with the policy's very
    /// command and the monitor is calm, after the human took over at step 0, with the
    /// monitor alarming (the robot asked) at that step or not; and the hand-backs.
    fn after_takeover(asked: bool) -> (Vec<ActionSource>, Vec<EventKind>) {
        let env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift builds");
        let Hands {
            policy,
            holding,
            pressing,
        } = Hands::new();
        let mut gated = RobotGated::new(RobotGatedParams::default());
        gated.reset(&env);
        let (mut sources, mut hand_backs) = (Vec::new(), Vec::new());
        for step in 0..40 {
            gated.monitored(&sample(step, asked && step == 0));
            let human = if step == 0 { &pressing } else { &holding };
            let arbitration = gated.arbitrate(
                &Proposals {
                    policy: Some(&policy),
                    human: Some(human),
                },
                &env,
            );
            sources.push(arbitration.source);
            hand_backs.extend(
                (arbitration.events.into_iter())
                    .map(|(kind, _)| kind)
                    .filter(|kind| *kind == EventKind::HandBack),
            );
        }
        (sources, hand_backs)
    }

    #[test]
    fn the_return_rule_hands_back_the_help_the_robot_asked_for_and_no_other_takeover() {
        // Asked: the rule hands control back once the actions have agreed, the monitor calm,
        // for its return steps.
        let (sources, hand_backs) = after_takeover(true);
        let steps = RobotGatedParams::default().return_steps as usize;
        assert_eq!(hand_backs, [EventKind::HandBack]);
        assert!(sources[..steps].iter().all(|s| *s == ActionSource::Human));
        assert_eq!(sources.last(), Some(&ActionSource::Policy));
        // Not asked: the takeover is the human's until they hand back.
        let (sources, hand_backs) = after_takeover(false);
        assert!(hand_backs.is_empty(), "{hand_backs:?}");
        assert!(sources.iter().all(|s| *s == ActionSource::Human));
    }

    /// After the human handed back help by the button partway through the return rule's
    /// count, the next help they give starts the count again: the rule hands it back only
    /// after its full return steps of agreement, not after what was left of the last count.
    #[test]
    fn the_return_rule_counts_afresh_for_each_help_given() {
        let env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift builds");
        let Hands {
            policy,
            holding,
            pressing,
        } = Hands::new();
        let letting_go = OperatorAction {
            requests: vec![OperatorRequest::Takeover],
            ..OperatorAction::default()
        };
        let steps = RobotGatedParams::default().return_steps;
        let mut gated = RobotGated::new(RobotGatedParams::default());
        gated.reset(&env);
        // The robot asks at step 0 and is helped at once; the human lets go after
        // `steps - 2` steps of agreement; the robot asks again at `steps`, and is helped
        // from the step after, its monitor calm by then.
        let (first_help, second_help) = (0, steps + 1);
        let mut rule_hand_backs = Vec::new();
        for step in 0..3 * steps {
            gated.monitored(&sample(step, step == 0 || step == steps));
            let human = match step {
                s if s == first_help || s == second_help => &pressing,
                s if s == steps - 1 => &letting_go,
                s if s < steps - 1 || s > second_help => &holding,
                _ => &policy,
            };
            let arbitration = gated.arbitrate(
                &Proposals {
                    policy: Some(&policy),
                    human: Some(human),
                },
                &env,
            );
            for (kind, why) in arbitration.events {
                if kind == EventKind::HandBack && why.contains("agree") {
                    rule_hand_backs.push(step);
                }
            }
        }
        // The second help is handed back after its own `steps` steps of agreement.
        assert_eq!(rule_hand_backs, [second_help + steps - 1]);
    }
}
