//! A human at the devices as the session's operator: the hub's active device gives the
//! command, and any device's record / reset buttons become session requests.

use tandem_input::hub::{HubTeleop, InputHub};
use tandem_input::teleop::ModeAction;
use tandem_protocols::episode::ActionSource;
use tandem_protocols::session::{Operator, OperatorAction, OperatorRequest};
use tandem_sim::env::Env;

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

    fn source(&self) -> ActionSource {
        ActionSource::Human
    }

    fn act(&mut self, _env: &Env) -> OperatorAction {
        let input = self.teleop.update();
        let requests = session_requests(&input.mapped.actions);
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
            held: input.mapped.held.map(str::to_string),
            device,
            pause: input.disconnected,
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
        session_requests(&self.teleop.update().mapped.actions)
    }
}

/// The session requests among a step's mode actions.
fn session_requests(actions: &[ModeAction]) -> Vec<OperatorRequest> {
    actions
        .iter()
        .filter_map(|action| match action {
            ModeAction::Record => Some(OperatorRequest::ToggleRecording),
            ModeAction::Reset => Some(OperatorRequest::Reset),
            ModeAction::Frame(_) => None,
        })
        .collect()
}
