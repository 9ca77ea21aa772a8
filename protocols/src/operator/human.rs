//! A person at the devices as the session's human operator: the hub's active device gives
//! the command, and any device's buttons (record, reset, next phase, takeover) become
//! requests.

use tandem_input::hub::{HubTeleop, InputHub};
use tandem_input::teleop::ModeAction;
use tandem_sim::env::Env;

use super::{Operator, OperatorAction, OperatorContext, OperatorRequest};

/// The operator driving through the input hub.
pub struct HumanOperator {
    teleop: HubTeleop,
    /// Kind of the device that drove last (the episode's `operator`).
    last_kind: &'static str,
}

impl HumanOperator {
    /// An operator driving with `hub`'s devices.
    pub fn new(hub: InputHub) -> Self {
        Self {
            teleop: HubTeleop::new(hub),
            last_kind: "keyboard",
        }
    }
}

impl Operator for HumanOperator {
    fn name(&self) -> String {
        self.last_kind.to_string()
    }

    fn act(&mut self, _context: &OperatorContext) -> OperatorAction {
        let input = self.teleop.update();
        let requests = requests(&input.mapped.actions);
        let device = match &input.device {
            Some((id, kind)) => {
                self.last_kind = kind.name();
                id.clone()
            }
            None => String::new(),
        };
        OperatorAction {
            command: input.mapped.command,
            phase: String::new(),
            give_up: false,
            requests,
            takeover_held: input.mapped.takeover_held,
            hands_on: true,
            held: input.mapped.held.map(str::to_string),
            device,
            pause: input.disconnected,
            ..OperatorAction::default()
        }
    }

    fn reset(&mut self, env: &Env) {
        // The reset opened (or closed) the gripper: the toggle starts from what it did, so
        // the first press after a reset changes the gripper.
        let closed = env
            .gripper()
            .is_some_and(|g| g.width_target() < 0.5 * g.max_width);
        self.teleop.set_gripper_closed(closed);
    }

    fn requests(&mut self) -> Vec<OperatorRequest> {
        requests(&self.teleop.update().mapped.actions)
    }
}

/// The requests among a step's mode actions.
fn requests(actions: &[ModeAction]) -> Vec<OperatorRequest> {
    actions
        .iter()
        .filter_map(|action| match action {
            ModeAction::Record => Some(OperatorRequest::ToggleRecording),
            ModeAction::Reset => Some(OperatorRequest::Reset),
            ModeAction::NextPhase => Some(OperatorRequest::NextPhase),
            ModeAction::Takeover => Some(OperatorRequest::Takeover),
            ModeAction::Frame(_) => None,
        })
        .collect()
}
