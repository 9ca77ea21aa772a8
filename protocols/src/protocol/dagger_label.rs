//! Classic DAgger labelling (seed 002's "ask the human to label D_π"): the policy drives; the
//! human's command at every step is recorded as its label (`human_action`) and not executed.
//! With `beta` > 0 the executed command is a β-mixture: each step, with probability β (drawn
//! from the episode's seed), the human's command is executed instead (DAgger's
//! π_i = β·π* + (1 − β)·π̂). `intervention` is never set: the human never takes control.
//! Reward as for demos.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use tandem_episode::ActionSource;
use tandem_sim::env::Env;

use super::{
    Arbitration, Judgement, Proposals, Protocol, ProtocolKind, ProtocolStatus, StepFacts,
    human_pause, plain_judgement,
};

/// The labelling protocol's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DaggerLabelParams {
    /// Probability that a step executes the human's command (0: the policy always drives).
    pub beta: f32,
}

impl Default for DaggerLabelParams {
    fn default() -> Self {
        Self { beta: 0.0 }
    }
}

/// The labelling protocol.
#[derive(Clone, Debug)]
pub struct DaggerLabel {
    params: DaggerLabelParams,
    rng: rand_chacha::ChaCha8Rng,
    status: ProtocolStatus,
}

impl DaggerLabel {
    /// The protocol with these parameters.
    pub fn new(params: DaggerLabelParams) -> Self {
        Self {
            params,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(0),
            status: ProtocolStatus::default(),
        }
    }
}

impl Protocol for DaggerLabel {
    fn kind(&self) -> ProtocolKind {
        ProtocolKind::DaggerLabel
    }

    fn params(&self) -> BTreeMap<String, String> {
        BTreeMap::from([("beta".to_string(), self.params.beta.to_string())])
    }

    fn reset(&mut self, env: &Env) {
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(env.config().seed ^ 0xDA66_E1AB);
        self.status = ProtocolStatus {
            kind: ProtocolKind::DaggerLabel,
            instruction: "Labelling: the policy drives; your commands are recorded as labels and are not executed. Drive as you would to do the task from where the robot is.".into(),
            next: "keep commanding what the robot should do now".into(),
            driver: super::Driver::Policy,
            labelling: true,
            ..ProtocolStatus::default()
        };
    }

    fn arbitrate(&mut self, proposals: &Proposals, _env: &Env) -> Arbitration {
        let mixed = self.params.beta > 0.0 && self.rng.random::<f32>() < self.params.beta;
        let source = match (proposals.policy, proposals.human) {
            (_, Some(_)) if mixed => ActionSource::Human,
            (Some(_), _) => ActionSource::Policy,
            (None, Some(_)) => ActionSource::Human,
            (None, None) => ActionSource::Idle,
        };
        let mut arbitration = Arbitration::driven_by(source);
        arbitration.record_human = proposals.human.is_some();
        arbitration.pause = human_pause(proposals);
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
