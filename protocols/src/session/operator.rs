//! Who drives the robot in a session: the scripted expert, or a human through a device (the
//! app wires devices in). Every operator gives one command per control step.

use tandem_sim::control::TeleopCommand;
use tandem_sim::env::Env;
use tandem_sim::expert::{Expert, ExpertConfig, ExpertError};

use crate::episode::ActionSource;

/// Something an operator's buttons asked the session for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OperatorRequest {
    /// Start recording, or stop if recording.
    ToggleRecording,
    /// Start the task over.
    Reset,
}

/// One control step's decision of an operator.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OperatorAction {
    pub command: TeleopCommand,
    /// What the operator is doing (expert phases; empty for humans).
    pub phase: String,
    /// The operator considers the episode over.
    pub give_up: bool,
    /// Session requests made this step (buttons).
    pub requests: Vec<OperatorRequest>,
    /// Why the robot is held still, if it is (shown in the HUD).
    pub held: Option<String>,
    /// Which device produced the command, for the HUD.
    pub device: String,
    /// The operator cannot drive (the device was unplugged): the episode waits, nothing is
    /// stepped or recorded, until it is back.
    pub pause: bool,
}

/// A driver of the robot.
pub trait Operator: Send {
    /// Recorded as the episode's `operator` (`expert`, `keyboard`, `gamepad`, ...).
    fn name(&self) -> String;

    /// Recorded as each step's `action_source`.
    fn source(&self) -> ActionSource;

    /// The command for the next control step of `env`.
    fn act(&mut self, env: &Env) -> OperatorAction;

    /// The task was reset (a new episode starts).
    fn reset(&mut self, env: &Env);

    /// Session requests made while the robot is not being stepped (an episode over, or in
    /// review); an operator without buttons has none.
    fn requests(&mut self) -> Vec<OperatorRequest> {
        Vec::new()
    }
}

/// The task's scripted expert as an operator.
pub struct ExpertOperator {
    config: ExpertConfig,
    expert: Expert,
}

impl ExpertOperator {
    /// The expert for `env`'s task.
    pub fn new(env: &Env, config: ExpertConfig) -> Result<Self, ExpertError> {
        Ok(Self {
            expert: Expert::new(env, config)?,
            config,
        })
    }
}

impl Operator for ExpertOperator {
    fn name(&self) -> String {
        "expert".into()
    }

    fn source(&self) -> ActionSource {
        ActionSource::Policy
    }

    fn act(&mut self, env: &Env) -> OperatorAction {
        let action = self.expert.act(env);
        OperatorAction {
            command: action.command,
            phase: action.phase.to_string(),
            give_up: action.terminate,
            device: "scripted expert".into(),
            ..OperatorAction::default()
        }
    }

    fn reset(&mut self, env: &Env) {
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
}
