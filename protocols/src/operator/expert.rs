//! The task's scripted expert as an operator: the default policy of the correction protocols
//! (noisy, with an injected failure it does not recover from) and the driver of unattended
//! demos.

use std::collections::BTreeMap;

use tandem_sim::env::Env;
use tandem_sim::expert::{Expert, ExpertConfig, ExpertError};

use super::{Operator, OperatorAction, OperatorContext};

/// The task's scripted expert as an operator.
pub struct ExpertOperator {
    config: ExpertConfig,
    expert: Expert,
    /// The injected failure was corrected by a human: the expert, given control back, plans
    /// from the state it is handed without producing it again.
    corrected: bool,
}

impl ExpertOperator {
    /// The expert for `env`'s task.
    pub fn new(env: &Env, config: ExpertConfig) -> Result<Self, ExpertError> {
        Ok(Self {
            expert: Expert::new(env, config)?,
            config,
            corrected: false,
        })
    }
}

impl Operator for ExpertOperator {
    fn name(&self) -> String {
        "expert".into()
    }

    fn act(&mut self, context: &OperatorContext) -> OperatorAction {
        let action = self.expert.act(context.env);
        OperatorAction {
            command: action.command,
            phase: action.phase.to_string(),
            give_up: action.terminate,
            device: "scripted expert".into(),
            ..OperatorAction::default()
        }
    }

    fn stall_reason(&self, env: &Env) -> Option<String> {
        Some(self.expert.stall_reason(env))
    }

    fn reset(&mut self, env: &Env) {
        self.corrected = false;
        let config = ExpertConfig {
            seed: env.config().seed,
            ..self.config
        };
        match Expert::new(env, config) {
            Ok(expert) => self.expert = expert,
            // The configuration was accepted for this task when the operator was made; a
            // different task needs a new operator.
            Err(e) => tracing::error!("the expert cannot drive the new episode: {e}"),
        }
    }

    fn control_changed(&mut self, env: &Env, in_control: bool) {
        if !in_control {
            self.corrected = true;
            return;
        }
        if !self.corrected {
            return;
        }
        let config = ExpertConfig {
            inject: None,
            seed: env.config().seed,
            ..self.config
        };
        match Expert::resume(env, config) {
            Ok(expert) => self.expert = expert,
            Err(e) => tracing::error!("the expert cannot take control back: {e}"),
        }
    }

    fn describe(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("name".to_string(), "expert".to_string()),
            ("noise".to_string(), self.config.noise.to_string()),
            (
                "inject".to_string(),
                self.config
                    .inject
                    .map(|f| f.name().to_string())
                    .unwrap_or_default(),
            ),
            ("recover".to_string(), self.config.recover.to_string()),
        ])
    }
}
