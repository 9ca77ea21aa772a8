//! A person at the devices as the session's human operator: the hub's active device gives
//! the command, and any device's buttons (record, reset, next phase, takeover) become
//! requests.

use tandem_input::hub::{HubTeleop, InputHub};
use tandem_input::teleop::ModeAction;
use tandem_sim::env::Env;

use super::position::PositionControl;
use super::{Operator, OperatorAction, OperatorContext, OperatorRequest};

/// The operator driving through the input hub.
pub struct HumanOperator {
    teleop: HubTeleop,
    /// The hub's mappings give a position-controlled device its speed limits.
    hub: InputHub,
    /// Kind of the device that drove last (the episode's `operator`).
    last_kind: &'static str,
    /// The device that drove last (another one driving lets go of the anchor).
    last_device: String,
    position: PositionControl,
}

impl HumanOperator {
    /// An operator driving with `hub`'s devices.
    pub fn new(hub: InputHub) -> Self {
        Self {
            teleop: HubTeleop::new(hub.clone()),
            hub,
            last_kind: "keyboard",
            last_device: String::new(),
            position: PositionControl::default(),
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

    fn act(&mut self, context: &OperatorContext) -> OperatorAction {
        let input = self.teleop.update();
        let requests = requests(&input.mapped.actions);
        let device = match &input.device {
            Some((id, kind)) => {
                self.last_kind = kind.name();
                id.clone()
            }
            None => String::new(),
        };
        if device != self.last_device {
            self.position.release();
            self.last_device.clone_from(&device);
        }
        let mut command = input.mapped.command;
        match (&input.mapped.offset, &input.device) {
            (Some(offset), Some((_, kind))) => {
                let limits = self.hub.mappings().of(*kind).limits;
                let twist = self.position.command(offset, context.env, &limits);
                command.linear = twist.linear;
                command.angular = twist.angular;
                command.frame = twist.frame;
            }
            // Velocity control, or the robot held: the next position command anchors anew.
            _ => self.position.release(),
        }
        OperatorAction {
            command,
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
        self.position.release();
    }

    fn control_changed(&mut self, env: &Env, in_control: bool) {
        // A takeover is bumpless: the toggle starts from what the policy left the gripper
        // doing, so the first press changes it (and no press keeps it); position control
        // anchors where the policy left the tool.
        if in_control {
            self.follow_gripper(env);
            self.position.release();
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

    /// A hub with the shipped mappings.
    fn shipped_hub() -> InputHub {
        let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/devices"));
        let load = |file: &str| Mapping::load(&dir.join(file)).expect("the shipped mapping");
        InputHub::new(Mappings {
            keyboard: load("keyboard.toml"),
            gamepad: load("gamepad.toml"),
            spacemouse: load("spacemouse.toml"),
        })
    }

    #[test]
    fn after_a_takeover_the_first_gripper_press_changes_what_the_policy_left() {
        let hub = shipped_hub();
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

    #[test]
    fn in_position_control_the_deflection_sets_the_offset_from_the_anchor_and_the_clutch_reanchors()
    {
        use tandem_input::mapping::ControlMode;
        use tandem_input::teleop::DeviceState;
        let hub = shipped_hub();
        let id = "hid:test";
        // The cap pushed along `ty` by `push` (the mapping inverts it: tool +x for −ty),
        // the clutch (button 4) held when `clutch`.
        let publish = |push: f32, clutch: bool| {
            let mut state = DeviceState::connected();
            state.axes.insert("ty".into(), -push);
            state.buttons.insert("button4".into(), clutch);
            hub.publish(id, DeviceKind::SpaceMouse, "SpaceMouse", state);
        };
        publish(0.0, false);
        hub.set_mode(id, ControlMode::Position);
        let mut env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift");
        let mut human = HumanOperator::new(hub.clone());
        human.reset(&env);
        let status = crate::protocol::ProtocolStatus::default();
        let images = std::collections::BTreeMap::new();
        let drive = |human: &mut HumanOperator, env: &mut Env, steps: usize| {
            for _ in 0..steps {
                let action = human.act(&OperatorContext {
                    env,
                    protocol: &status,
                    in_control: true,
                    failures: &[],
                    images: &images,
                    last_command: TeleopCommand::idle(),
                });
                env.step(&action.command);
            }
            env.tcp_pose().translation
        };
        let anchor = drive(&mut human, &mut env, 1);
        // Half a push: the tool goes half the reach (7.5 cm, with the axis's expo) forward
        // and stays there, however long the push is held.
        let reach = hub.mappings().spacemouse.reach.linear;
        let axis = &hub.mappings().spacemouse.axes[0];
        let expected = tandem_input::mapping::shape(-0.5, axis) * reach;
        publish(0.5, false);
        let held = drive(&mut human, &mut env, 40);
        let later = drive(&mut human, &mut env, 20);
        assert!(
            ((held.x - anchor.x) - expected).abs() < 0.01,
            "moved {} m, expected {expected}",
            held.x - anchor.x
        );
        assert!(
            (later - held).length() < 0.005,
            "it stays: {held:?} → {later:?}"
        );
        // Let go: back to the anchor.
        publish(0.0, false);
        let back = drive(&mut human, &mut env, 40);
        assert!((back - anchor).length() < 0.01, "{anchor:?} → {back:?}");
        // Push, hold the clutch, let the cap come back, let go of the clutch: the tool
        // stays where the push took it, and the next push goes on from there.
        publish(0.5, false);
        let pushed = drive(&mut human, &mut env, 40);
        publish(0.5, true);
        drive(&mut human, &mut env, 2);
        publish(0.0, true);
        let clutched = drive(&mut human, &mut env, 10);
        publish(0.0, false);
        let released = drive(&mut human, &mut env, 40);
        assert!(
            (clutched - pushed).length() < 0.005 && (released - pushed).length() < 0.01,
            "pushed to {pushed:?}, held at {clutched:?}, left at {released:?}"
        );
        publish(0.5, false);
        let farther = drive(&mut human, &mut env, 40);
        assert!(
            ((farther.x - anchor.x) - 2.0 * expected).abs() < 0.015,
            "two pushes took it {} m",
            farther.x - anchor.x
        );
    }
}
