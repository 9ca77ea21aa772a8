//! An operator that replays recorded commands for an episode's first steps, then lets
//! another operator drive: a recorded episode continued from one of its steps by other
//! hands (what the policy alone would have done from a help request on, for instance).

use std::collections::BTreeMap;

use tandem_command::TeleopCommand;
use tandem_sim::env::Env;

use super::{Operator, OperatorAction, OperatorContext};

/// Replays `commands` (one per step from the reset), then hands over to the operator it
/// wraps. The wrapped operator is asked at every step, its answer discarded while the
/// replay lasts, so an operator that remembers what it saw (a policy's history) has seen
/// every state when it takes over.
pub struct ReplayThen {
    commands: Vec<TeleopCommand>,
    next: usize,
    then: Box<dyn Operator>,
}

impl ReplayThen {
    /// Replays `commands`, then lets `then` drive.
    pub fn new(commands: Vec<TeleopCommand>, then: Box<dyn Operator>) -> Self {
        Self {
            commands,
            next: 0,
            then,
        }
    }
}

impl Operator for ReplayThen {
    fn name(&self) -> String {
        self.then.name()
    }

    fn act(&mut self, context: &OperatorContext) -> OperatorAction {
        let action = self.then.act(context);
        let replayed = self.commands.get(self.next).copied();
        self.next += 1;
        match replayed {
            Some(command) => OperatorAction {
                command,
                phase: "replay".into(),
                device: "replay".into(),
                ..OperatorAction::default()
            },
            None => action,
        }
    }

    fn reset(&mut self, env: &Env) {
        self.next = 0;
        self.then.reset(env);
    }

    fn control_changed(&mut self, env: &Env, in_control: bool) {
        self.then.control_changed(env, in_control);
    }

    fn stall_reason(&self, env: &Env) -> Option<String> {
        (self.next > self.commands.len())
            .then(|| self.then.stall_reason(env))
            .flatten()
    }

    fn describe(&self) -> BTreeMap<String, String> {
        self.then.describe()
    }
}
