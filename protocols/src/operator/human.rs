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

impl HumanOperator {
    /// Sets the gripper toggle to what the robot's gripper is commanded to do now.
    fn follow_gripper(&mut self, env: &Env) {
        let closed = env
            .gripper()
            .is_some_and(|g| g.width_target() < 0.5 * g.max_width);
        self.teleop.set_gripper_closed(closed);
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
        self.follow_gripper(env);
    }

    fn control_changed(&mut self, env: &Env, in_control: bool) {
        // A takeover is bumpless: the toggle starts from what the policy left the gripper
        // doing, so the first press changes it (and no press keeps it).
        if in_control {
            self.follow_gripper(env);
        }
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

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;
    use std::path::PathBuf;

    use tandem_command::{GripperCommand, TeleopCommand};
    use tandem_input::hub::{DeviceKind, Mappings};
    use tandem_input::keyboard::{KEYBOARD_ID, keyboard_state};
    use tandem_input::mapping::Mapping;
    use tandem_sim::env::EnvConfig;
    use tandem_sim::task::TaskKind;

    use super::*;

    #[test]
    fn after_a_takeover_the_first_gripper_press_changes_what_the_policy_left() {
        let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/devices"));
        let load = |file: &str| Mapping::load(&dir.join(file)).expect("the shipped mapping");
        let hub = InputHub::new(Mappings {
            keyboard: load("keyboard.toml"),
            gamepad: load("gamepad.toml"),
            spacemouse: load("spacemouse.toml"),
        });
        let press = |held: &[&str]| {
            let keys: BTreeSet<String> = held.iter().map(|k| (*k).to_string()).collect();
            let state = keyboard_state(&keys, &hub.mappings().keyboard);
            hub.publish(KEYBOARD_ID, DeviceKind::Keyboard, "Keyboard", state);
        };
        let mut env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift");
        let mut human = HumanOperator::new(hub.clone());
        human.reset(&env);
        // The policy closes the gripper; then the human takes over.
        env.step(&TeleopCommand {
            gripper: GripperCommand::Close,
            ..TeleopCommand::idle()
        });
        human.control_changed(&env, true);
        press(&[]);
        let command = human.teleop.update().mapped.command;
        assert_eq!(
            command.gripper,
            GripperCommand::Hold,
            "no press keeps it closed"
        );
        press(&["space"]);
        let command = human.teleop.update().mapped.command;
        assert_eq!(
            command.gripper,
            GripperCommand::Open,
            "the first press opens it"
        );
    }
}
