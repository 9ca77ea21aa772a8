//! Who proposes commands. A session has a *policy* operator and a *human* operator (either
//! may be absent); every step each proposes a command, and the protocol's arbiter decides
//! which one is executed.
//!
//! - [`expert`]: the task's scripted expert as the policy (with noise and injected failures);
//! - [`human`]: a person at the devices, through the input hub;
//! - [`position`]: position control of the tool for a person's device (anchor + offset);
//! - [`prefix`]: recorded commands replayed for an episode's first steps, then another
//!   operator driving (a recorded episode continued by other hands);
//! - [`scripted`]: scripted humans for headless runs and tests: a VBT operator that fails,
//!   recovers and succeeds pressing the phase button itself, and a corrector that takes over
//!   from a failing policy;
//! - [`Operators::for_protocol`]: which operators a protocol gets for an operator choice.

pub mod expert;
pub mod human;
pub mod position;
pub mod prefix;
pub mod scripted;

use std::collections::BTreeMap;

use tandem_command::TeleopCommand;
use tandem_episode::{CameraFrame, EventKind};
use tandem_input::hub::InputHub;
use tandem_sim::env::Env;
use tandem_sim::expert::{ExpertConfig, ExpertError};
use tandem_sim::task::{FailureReason, TaskKind};

use crate::protocol::{ProtocolKind, ProtocolStatus};

pub use expert::ExpertOperator;
pub use human::HumanOperator;
pub use prefix::ReplayThen;
pub use scripted::{ScriptedCorrector, ScriptedVbt};

/// A button an operator pressed this step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OperatorRequest {
    /// Start recording, or stop if recording (for the session).
    ToggleRecording,
    /// Start the task over (for the session).
    Reset,
    /// The protocol's next phase (for the protocol).
    NextPhase,
    /// Take over from the policy, or hand back (for the protocol).
    Takeover,
}

impl OperatorRequest {
    /// Whether the session acts on it (the others go to the protocol).
    pub fn is_for_session(self) -> bool {
        matches!(self, Self::ToggleRecording | Self::Reset)
    }
}

/// One control step's proposal of an operator.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OperatorAction {
    /// The proposed command.
    pub command: TeleopCommand,
    /// What the operator is doing (a scripted expert's sub-task; empty for humans).
    pub phase: String,
    /// The operator considers the episode over.
    pub give_up: bool,
    /// Buttons pressed this step.
    pub requests: Vec<OperatorRequest>,
    /// The takeover button is held.
    pub takeover_held: bool,
    /// A person's hand is on the device, so moving it can take control (scripted humans
    /// say so only when they mean to drive).
    pub hands_on: bool,
    /// Why the robot is held still, if it is (shown in the HUD).
    pub held: Option<String>,
    /// Which device produced the command, for the HUD.
    pub device: String,
    /// The operator cannot drive (the device was unplugged): the episode waits, nothing is
    /// stepped or recorded, until it is back.
    pub pause: bool,
    /// A learned policy's report on the step (its latency, whether it was late, its state).
    pub policy: Option<PolicyReport>,
    /// Events the operator marks at the step (a learned policy lost, back, refused).
    pub events: Vec<(EventKind, String)>,
}

/// What a learned policy says of one step: recorded with it, shown in the HUD.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyReport {
    /// The round trip behind the step's action (ms), or how long the step waited for one.
    pub latency_ms: Option<f32>,
    /// No action was there in time: the policy proposes holding still.
    pub late: bool,
    /// Where the step's action is in its chunk: (index, chunk length).
    pub chunk: Option<(usize, usize)>,
    /// The round trips' median and 99th percentile (ms).
    pub round_trip_ms: (f64, f64),
    /// Whether it answers.
    pub state: PolicyState,
    /// Its file or URL.
    pub source: String,
}

/// Whether a learned policy answers, for the HUD's banner.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum PolicyState {
    /// It answers.
    #[default]
    Answering,
    /// It stopped answering (why): the robot holds until it is back.
    Lost(String),
    /// Its last answer was refused (why).
    Refused(String),
}

/// What an operator is told about the step it proposes a command for.
pub struct OperatorContext<'a> {
    /// The environment as it is before the step.
    pub env: &'a Env,
    /// The protocol's state.
    pub protocol: &'a ProtocolStatus,
    /// This operator's command was executed in the previous step.
    pub in_control: bool,
    /// Failures the task detected in this episode so far, with their step.
    pub failures: &'a [(u32, FailureReason)],
    /// The newest image of every camera (a visuomotor policy reads them).
    pub images: &'a BTreeMap<String, CameraFrame>,
    /// The command executed in the previous step (what a person watching saw the robot do).
    pub last_command: TeleopCommand,
}

/// A proposer of commands.
pub trait Operator: Send {
    /// Recorded as the episode's `operator` (`expert`, `keyboard`, `gamepad`, ...).
    fn name(&self) -> String;

    /// The command it proposes for the next control step.
    fn act(&mut self, context: &OperatorContext) -> OperatorAction;

    /// The task was reset (a new episode starts).
    fn reset(&mut self, env: &Env);

    /// Its command is executed from this step on (`true`) or no longer (`false`): a policy
    /// given control back after a correction plans again from the state it is handed.
    fn control_changed(&mut self, _env: &Env, _in_control: bool) {}

    /// Why it has not finished the task, when the episode runs out of steps while it drives:
    /// a scripted operator says where it stalled ([`tandem_sim::expert::Expert::stall_reason`]);
    /// a person or a learned policy has nothing to say.
    fn stall_reason(&self, _env: &Env) -> Option<String> {
        None
    }

    /// Buttons pressed while the robot is not being stepped (an episode over, or in
    /// review); an operator without buttons has none.
    fn requests(&mut self) -> Vec<OperatorRequest> {
        Vec::new()
    }

    /// What it is, recorded as the episode's `policy` when it is the policy (name and
    /// parameters).
    fn describe(&self) -> BTreeMap<String, String> {
        BTreeMap::from([("name".to_string(), self.name())])
    }
}

/// Who drives in the window or on the command line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, strum::EnumString, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum OperatorChoice {
    /// A person at the keyboard, a gamepad or a SpaceMouse.
    #[default]
    Human,
    /// Scripted: the expert drives plain demos; a scripted human runs VBT and corrects the
    /// policy in the DAgger protocols.
    Expert,
}

/// How the policy of the correction protocols behaves: the task's scripted expert with
/// noise and an injected failure it does not recover from, so that it really fails.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PolicyConfig {
    /// Noise on its linear command (m/s, standard deviation); `None`: the protocol's default.
    pub noise: Option<f32>,
    /// The failure it produces; `None`: the protocol's default for the task.
    pub inject: Option<FailureReason>,
}

impl PolicyConfig {
    /// The expert's configuration under `protocol` for `task`, from `seed`. Plain demos get
    /// the expert as asked (clean, recovering from an injected failure); the correction
    /// protocols a noisy expert that fails and does not recover.
    pub fn expert(&self, protocol: ProtocolKind, task: TaskKind, seed: u64) -> ExpertConfig {
        if protocol.needs_policy() {
            ExpertConfig {
                noise: self.noise.unwrap_or(DAGGER_POLICY_NOISE),
                inject: self.inject.or(Some(default_policy_failure(task))),
                recover: false,
                seed,
            }
        } else {
            ExpertConfig {
                noise: self.noise.unwrap_or(0.0),
                inject: self.inject,
                recover: true,
                seed,
            }
        }
    }
}

/// The default noise of the correction protocols' policy (m/s).
pub const DAGGER_POLICY_NOISE: f32 = 0.02;

/// The failure the correction protocols' policy produces by default, and the one the
/// scripted VBT operator makes on purpose: the task's near miss.
pub fn default_policy_failure(task: TaskKind) -> FailureReason {
    match task {
        TaskKind::Lift => FailureReason::MissedGrasp,
        TaskKind::Door => FailureReason::MissedHandle,
    }
}

/// The operators of a session.
pub struct Operators {
    /// The policy, when one runs.
    pub policy: Option<Box<dyn Operator>>,
    /// The human (a person at the devices or a scripted human), when there is one.
    pub human: Option<Box<dyn Operator>>,
}

impl Operators {
    /// The operators `protocol` gets on `env` for `choice`: a person drives with `hub`'s
    /// devices (`None` headless, where only scripted operators exist); `Expert` gives the
    /// scripted ones. With a person at the devices and the expert driving a plain demo, the
    /// devices stay the human, for their buttons.
    pub fn for_protocol(
        protocol: ProtocolKind,
        choice: OperatorChoice,
        env: &Env,
        hub: Option<&InputHub>,
        policy: &PolicyConfig,
    ) -> Result<Self, OperatorError> {
        let task = env.task().kind();
        let seed = env.config().seed;
        let devices = || -> Option<Box<dyn Operator>> {
            hub.map(|hub| Box::new(HumanOperator::new(hub.clone())) as Box<dyn Operator>)
        };
        let expert = |config: ExpertConfig| -> Result<Box<dyn Operator>, OperatorError> {
            Ok(Box::new(ExpertOperator::new(env, config)?))
        };
        let policy_operator = if protocol.needs_policy() {
            Some(expert(policy.expert(protocol, task, seed))?)
        } else {
            None
        };
        let operators = match (protocol, choice) {
            (ProtocolKind::Demo, OperatorChoice::Human)
            | (ProtocolKind::Vbt, OperatorChoice::Human) => Self {
                policy: None,
                human: devices(),
            },
            (ProtocolKind::Demo, OperatorChoice::Expert) => Self {
                policy: Some(expert(policy.expert(protocol, task, seed))?),
                human: devices(),
            },
            (ProtocolKind::Vbt, OperatorChoice::Expert) => Self {
                policy: None,
                human: Some(Box::new(ScriptedVbt::new(env)?)),
            },
            (_, OperatorChoice::Human) => Self {
                policy: policy_operator,
                human: devices(),
            },
            (_, OperatorChoice::Expert) => Self {
                policy: policy_operator,
                human: Some(Box::new(ScriptedCorrector::new(env)?)),
            },
        };
        if operators.human.is_none() && !protocol.needs_policy() && operators.policy.is_none() {
            return Err(OperatorError::NoDriver {
                protocol: protocol.name(),
            });
        }
        if protocol.needs_policy() && operators.human.is_none() {
            return Err(OperatorError::NoHuman {
                protocol: protocol.name(),
            });
        }
        Ok(operators)
    }
}

/// Why a session's operators cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// The scripted expert cannot drive this task as asked.
    #[error(transparent)]
    Expert(#[from] ExpertError),
    /// Nobody could drive (a person was chosen where there are no devices).
    #[error(
        "the {protocol} protocol needs someone to drive: headless, choose the scripted operator (`--operator expert`)"
    )]
    NoDriver {
        /// The protocol.
        protocol: &'static str,
    },
    /// A correction protocol without a human to correct the policy.
    #[error(
        "the {protocol} protocol needs a human to correct the policy: headless, choose the scripted one (`--operator expert`)"
    )]
    NoHuman {
        /// The protocol.
        protocol: &'static str,
    },
}
