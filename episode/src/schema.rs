//! The episode file's contract: topic names, the JSON message types and their JSON schemas,
//! and the `episode` / `outcome` / `label_revision` metadata records.
//!
//! Every field is described in `docs/episode-format.md`; change both together and bump
//! [`SCHEMA_VERSION`] when a reader would have to change.

use std::collections::BTreeMap;
use std::str::FromStr;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use strum::IntoEnumIterator;

/// Version of this contract, written into the `episode` metadata record.
pub const SCHEMA_VERSION: &str = "5";

/// Versions this build reads: version 1 lacks the round, the policy and the derived labels,
/// which read as round 0, no policy and no labels; version 2 lacks branches (`rewind`
/// events, `branch_of`) and operators' robots' `robot_source` and profile; version 4 has
/// no H.264 camera streams (`/camera/<name>/video`).
pub const READABLE_VERSIONS: [&str; 5] = ["1", "2", "3", "4", "5"];

/// Topic names (`docs/episode-format.md`).
pub mod topic {
    /// One [`Step`](super::Step) per control step (json).
    pub const STEP: &str = "/episode/step";
    /// `foxglove.JointStates` per control step.
    pub const JOINT_STATES: &str = "/joint_states";
    /// `foxglove.FrameTransforms` per control step: every link and camera frame.
    pub const TF: &str = "/tf";
    /// `foxglove.PoseInFrame` of the tool centre point per control step.
    pub const EE_POSE: &str = "/ee_pose";
    /// [`Event`](super::Event)s: phase changes, takeovers, hand-backs, help requests, alarms.
    pub const EVENTS: &str = "/episode/events";
    /// [`RobotDescriptionMessage`](super::RobotDescriptionMessage), once.
    pub const ROBOT_DESCRIPTION: &str = "/robot_description";
    /// [`MonitorSample`](super::MonitorSample)s, per step when a monitor ran.
    pub const MONITOR: &str = "/monitor";
    /// [`StepLabel`](super::StepLabel)s: the derived class of every step, written when the
    /// episode is finished (they look ahead to takeovers and to the outcome).
    pub const LABELS: &str = "/episode/labels";

    /// `foxglove.RawImage` rgb8 of one camera.
    pub fn camera_image(camera: &str) -> String {
        format!("/camera/{camera}/image")
    }

    /// `foxglove.CompressedVideo` H.264 of one camera (in place of its `image` topic).
    pub fn camera_video(camera: &str) -> String {
        format!("/camera/{camera}/video")
    }

    /// `foxglove.RawImage` depth of one camera: `16UC1` millimetres (the default storage) or
    /// `32FC1` metres (raw storage).
    pub fn camera_depth(camera: &str) -> String {
        format!("/camera/{camera}/depth")
    }

    /// `foxglove.CameraCalibration` of one camera.
    pub fn camera_calibration(camera: &str) -> String {
        format!("/camera/{camera}/calibration")
    }
}

/// Names of the metadata records.
pub mod record {
    /// The first record: who, what and how ([`EpisodeInfo`](super::EpisodeInfo)).
    pub const EPISODE: &str = "episode";
    /// The last record: the current label ([`Outcome`](super::Outcome)).
    pub const OUTCOME: &str = "outcome";
    /// A label that was replaced by a relabel, kept with its revision number.
    pub const LABEL_REVISION: &str = "label_revision";
    /// The rule `/episode/labels` was derived with, and its revision.
    pub const LABELS: &str = "labels";
    /// The determinism check's result ([`ReplayCheck`](super::ReplayCheck)); the last one
    /// in the file is the current one.
    pub const REPLAY_CHECK: &str = "replay_check";
}

/// Media type of the URDF attachment.
pub const URDF_MEDIA_TYPE: &str = "application/xml";
/// Media type of the robot profile attachment (an operator's robot).
pub const PROFILE_MEDIA_TYPE: &str = "application/toml";

/// Who produced the executed action of a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ActionSource {
    /// The operator's command was executed.
    Human,
    /// The policy's (or scripted expert's) command was executed.
    Policy,
    /// Nothing drove the robot (paused, waiting for help).
    Idle,
}

/// One control step on `/episode/step`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Step {
    /// Control step index from 0; also the MCAP `sequence`.
    pub step: u32,
    /// Simulation time at the end of the step (s since the episode start).
    pub t: f64,
    /// The observation after the step (`tandem_sim::env::Observation::to_vector` layout).
    pub obs_state: Vec<f32>,
    /// The executed action `[vx, vy, vz, wx, wy, wz, gripper, v, ω]`.
    pub action: Vec<f32>,
    /// Who produced `action`.
    pub action_source: ActionSource,
    /// The frame `action`'s twist is in: `base`, `world` or `tool` (empty in files written
    /// before it was recorded). With the seed, it makes the episode replayable.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub command_frame: String,
    /// The policy's proposal, when a policy ran (whether or not it was executed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_action: Option<Vec<f32>>,
    /// The human's command, when the human gave one (executed or recorded as a label).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub human_action: Option<Vec<f32>>,
    /// A learned policy's round trip behind this step's `policy_action` (ms; while the step
    /// waited for an answer, how long it had waited), when a learned policy ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_latency_ms: Option<f32>,
    /// The learned policy had no action for this step in time: it proposed holding still
    /// (zero twist, the gripper held).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub policy_late: bool,
    /// Reward of this transition under the episode's protocol.
    pub reward: f32,
    /// Protocol phase (e.g. `demo`, or `fail` / `recover` / `succeed` for VBT), or the
    /// expert's sub-task when a scripted expert drives.
    pub phase: String,
    /// h_t: the human drove this step.
    pub intervention: bool,
    /// The last step of the episode.
    pub done: bool,
}

/// What an [`Event`] marks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The protocol phase changed (`phase` holds the new one).
    PhaseChange,
    /// The human took over from the policy.
    Takeover,
    /// The human handed control back.
    HandBack,
    /// The robot asked for help.
    HelpRequest,
    /// A monitor alarm fired.
    Alarm,
    /// The task detected a failure (`message` holds its name).
    Failure,
    /// The recorder's queue was full and the control loop had to wait.
    Backpressure,
    /// The operator stopped the recording before the task's predicates ended the episode.
    OperatorStop,
    /// The operator rewound the take (the message says to which step, and which episode
    /// continues it); in a branch, marks where its own steps begin.
    Rewind,
    /// A learned policy stopped answering (the message says why); the robot holds while it
    /// is gone.
    PolicyLost,
    /// The lost policy answers again.
    PolicyBack,
    /// A learned policy's answer was refused (the message says why); the robot held.
    PolicyError,
    /// The runtime monitor failed (the message says why: its model would not run, or gave
    /// NaN or infinity) and says nothing for the rest of the episode: no `/monitor` sample
    /// follows, so no alarm can come from it.
    MonitorStopped,
    /// The episode ran out of steps with a scripted driver short of the task: the message
    /// says the sub-task it was in, how far it still was from where it was heading, and what
    /// held the arm back.
    Stalled,
}

impl EventKind {
    /// The kind as the window's timeline names it.
    pub fn describe(self) -> &'static str {
        match self {
            Self::PhaseChange => "phase change",
            Self::Takeover => "takeover",
            Self::HandBack => "hand back",
            Self::HelpRequest => "help request",
            Self::Alarm => "alarm",
            Self::Failure => "failure",
            Self::Backpressure => "backpressure",
            Self::OperatorStop => "operator stop",
            Self::Rewind => "rewind",
            Self::PolicyLost => "policy lost",
            Self::PolicyBack => "policy back",
            Self::PolicyError => "policy answer refused",
            Self::MonitorStopped => "monitor stopped",
            Self::Stalled => "stalled",
        }
    }
}

/// One entry of `/episode/events`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Event {
    /// Control step at which it happened.
    pub step: u32,
    /// Simulation time (s since the episode start).
    pub t: f64,
    /// What the event marks.
    pub kind: EventKind,
    /// The phase after the event.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase: Option<String>,
    /// Human-readable detail (a failure name, the wait of a backpressure event, ...).
    #[serde(default)]
    pub message: String,
}

/// One entry of `/monitor`: what a runtime monitor said about a step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MonitorSample {
    /// Control step the sample is about.
    pub step: u32,
    /// Simulation time (s since the episode start).
    pub t: f64,
    /// Estimated value V(s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    /// Estimated probability of failure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure_probability: Option<f64>,
    /// Novelty of the state (distance to the expert data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub novelty: Option<f64>,
    /// The ask-for-help rule fired at this step.
    pub alarm: bool,
    /// The rule's counter (BCVA: consecutive steps below ε; Sirius: flagged steps among the
    /// last P).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u32>,
    /// What the counter must reach for an alarm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub needed: Option<u32>,
    /// ThriftyDAgger's return condition at this step (the human's and the policy's actions
    /// agree within δ_r and the risk is below β_r); only under its rule, on steps where both
    /// actions are known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub may_return: Option<bool>,
}

/// The class of a step a failure classifier is trained on (Sirius, seed 001 §III-B).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StepClass {
    /// A policy step that is neither in a pre-intervention window nor at a failed end.
    Normal,
    /// The human drove this step.
    Intervention,
    /// A policy step shortly before a takeover, or at the end of a failed episode.
    Failure,
}

/// One entry of `/episode/labels`: the derived class of one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StepLabel {
    /// The step it labels (also the MCAP `sequence`).
    pub step: u32,
    /// The step's simulation time (s).
    pub t: f64,
    /// Its class.
    pub class: StepClass,
}

/// `/robot_description`: the URDF text, as Foxglove's URDF panel expects it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "RobotDescription")]
pub struct RobotDescriptionMessage {
    /// The URDF text.
    pub data: String,
}

/// The JSON schema (draft 2020-12, as JSON text) of one of the JSON message types.
pub fn json_schema<T: JsonSchema>() -> Vec<u8> {
    json_text(&schemars::schema_for!(T)).into_bytes()
}

/// `value` as JSON text: a schema, or a map or list of strings, which have no value serde_json
/// cannot write (no non-string map key, no float).
#[expect(
    clippy::expect_used,
    reason = "JSON schemas and string maps and lists always serialise"
)]
fn json_text<T: Serialize + ?Sized>(value: &T) -> String {
    serde_json::to_string(value).expect("a schema or string collection serialises")
}

/// A metadata record that does not say what the contract requires.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetadataError {
    /// The record lacks a key the contract requires.
    #[error("the `{record}` record has no `{key}`")]
    Missing {
        /// Name of the record.
        record: &'static str,
        /// The missing key.
        key: &'static str,
    },
    /// A key's value does not parse as the contract requires.
    #[error("the `{record}` record's `{key}` is `{value}`, which is not {expected}")]
    Invalid {
        /// Name of the record.
        record: &'static str,
        /// The key.
        key: &'static str,
        /// The value found.
        value: String,
        /// What the value should be (e.g. `an unsigned integer`).
        expected: &'static str,
    },
}

/// Typed access to a metadata record's string map, with errors that name the key.
struct Fields<'a> {
    record: &'static str,
    map: &'a BTreeMap<String, String>,
}

impl<'a> Fields<'a> {
    fn text(&self, key: &'static str) -> Result<String, MetadataError> {
        self.map.get(key).cloned().ok_or(MetadataError::Missing {
            record: self.record,
            key,
        })
    }

    fn parse<T: FromStr>(
        &self,
        key: &'static str,
        expected: &'static str,
    ) -> Result<T, MetadataError> {
        let value = self.text(key)?;
        value.parse().map_err(|_| MetadataError::Invalid {
            record: self.record,
            key,
            value,
            expected,
        })
    }

    fn json<T: for<'de> Deserialize<'de>>(
        &self,
        key: &'static str,
        expected: &'static str,
    ) -> Result<T, MetadataError> {
        let value = self.text(key)?;
        serde_json::from_str(&value).map_err(|_| MetadataError::Invalid {
            record: self.record,
            key,
            value,
            expected,
        })
    }
}

/// The `episode` metadata record: written first, never changed.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeInfo {
    /// Unique id; the file is `<episode_id>.mcap`.
    pub episode_id: String,
    /// Name of the dataset (folder) the episode belongs to.
    pub dataset: String,
    /// Task name (`lift`, `door`).
    pub task: String,
    /// Robot name from the URDF.
    pub robot: String,
    /// Protocol name (`demo`, `vbt`, `hg_dagger`, ...).
    pub protocol: String,
    /// The protocol's parameters (JSON object of strings in the file).
    pub protocol_params: BTreeMap<String, String>,
    /// Collection round (DAgger rounds; 0 for plain demos).
    pub round: u32,
    /// The policy that ran, when one did: `name` and its parameters (JSON object of strings
    /// in the file; empty when no policy ran).
    pub policy: BTreeMap<String, String>,
    /// Who drove: `expert`, `keyboard`, `gamepad`, `spacemouse`, or an operator's name.
    pub operator: String,
    /// Seed of the task's randomised reset.
    pub seed: u64,
    /// Control rate (Hz).
    pub control_hz: u32,
    /// Names of the recorded cameras (JSON array in the file).
    pub cameras: Vec<String>,
    /// The task's language instruction.
    pub instruction: String,
    /// Wall-clock time of the episode start (ns since the Unix epoch); message log times are
    /// this plus simulation time.
    pub start_time_ns: u64,
    /// Version of the app that recorded it.
    pub app_version: String,
    /// Where the episode branched off another (a take rewound while recording); `None` for
    /// an episode recorded from its reset in one go.
    pub branch: Option<Branch>,
    /// The URDF file an operator's robot was read from (`robot_source`; `None` for a
    /// built-in robot): its meshes are there, for a replay.
    pub robot_source: Option<String>,
}

/// A rewound take's origin: its file holds the parent's steps before `step`, then its own.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Branch {
    /// The parent episode's id (`branch_of`).
    pub of: String,
    /// The first step that is the branch's own (`branch_step`): steps before it are the
    /// parent's.
    pub step: u32,
}

impl EpisodeInfo {
    /// The record's string map (with `schema_version`).
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("schema_version".into(), SCHEMA_VERSION.into());
        m.insert("episode_id".into(), self.episode_id.clone());
        m.insert("dataset".into(), self.dataset.clone());
        m.insert("task".into(), self.task.clone());
        m.insert("robot".into(), self.robot.clone());
        m.insert("protocol".into(), self.protocol.clone());
        m.insert("protocol_params".into(), json_text(&self.protocol_params));
        m.insert("round".into(), self.round.to_string());
        m.insert("policy".into(), json_text(&self.policy));
        m.insert("operator".into(), self.operator.clone());
        m.insert("seed".into(), self.seed.to_string());
        m.insert("control_hz".into(), self.control_hz.to_string());
        m.insert("cameras".into(), json_text(&self.cameras));
        m.insert("instruction".into(), self.instruction.clone());
        m.insert("start_time_ns".into(), self.start_time_ns.to_string());
        m.insert("app_version".into(), self.app_version.clone());
        if let Some(branch) = &self.branch {
            m.insert("branch_of".into(), branch.of.clone());
            m.insert("branch_step".into(), branch.step.to_string());
        }
        if let Some(source) = &self.robot_source {
            m.insert("robot_source".into(), source.clone());
        }
        m
    }

    /// Reads the record back.
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Result<Self, MetadataError> {
        let f = Fields {
            record: record::EPISODE,
            map,
        };
        let version = f.text("schema_version")?;
        if !READABLE_VERSIONS.contains(&version.as_str()) {
            return Err(MetadataError::Invalid {
                record: record::EPISODE,
                key: "schema_version",
                value: version,
                expected: "a version this build reads (1 to 4)",
            });
        }
        let since_2 = version != "1";
        Ok(Self {
            episode_id: f.text("episode_id")?,
            dataset: f.text("dataset")?,
            task: f.text("task")?,
            robot: f.text("robot")?,
            protocol: f.text("protocol")?,
            protocol_params: f.json("protocol_params", "a JSON object of strings")?,
            round: if since_2 {
                f.parse("round", "an unsigned integer")?
            } else {
                0
            },
            policy: if since_2 {
                f.json("policy", "a JSON object of strings")?
            } else {
                BTreeMap::new()
            },
            operator: f.text("operator")?,
            seed: f.parse("seed", "an unsigned integer")?,
            control_hz: f.parse("control_hz", "an unsigned integer")?,
            cameras: f.json("cameras", "a JSON array of strings")?,
            instruction: f.text("instruction")?,
            start_time_ns: f.parse("start_time_ns", "an unsigned integer")?,
            app_version: f.text("app_version")?,
            branch: if map.contains_key("branch_of") {
                Some(Branch {
                    of: f.text("branch_of")?,
                    step: f.parse("branch_step", "an unsigned integer")?,
                })
            } else {
                None
            },
            robot_source: map.get("robot_source").cloned(),
        })
    }
}

/// How an episode ended (named in snake case, by serde and strum alike).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    strum::EnumIter,
    strum::IntoStaticStr,
    strum::Display,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Termination {
    /// The task succeeded.
    Success,
    /// The task failed (the reason is in `failure_reason`).
    Failure,
    /// The step limit was reached.
    Timeout,
    /// The operator stopped it.
    Abort,
    /// The recording stopped without finishing (crash, kill, write error); recovered.
    Interrupted,
}

impl Termination {
    /// The name written in files.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

impl FromStr for Termination {
    type Err = String;
    /// A termination by name; the error lists the known ones.
    fn from_str(s: &str) -> Result<Self, String> {
        Self::iter().find(|t| t.name() == s).ok_or_else(|| {
            let known: Vec<_> = Self::iter().map(|t| t.name()).collect();
            format!("unknown termination `{s}` (known: {})", known.join(", "))
        })
    }
}

/// The label of an episode: the `outcome` record (current) or a `label_revision` (replaced).
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Whether the episode counts as a success.
    pub success: bool,
    /// How the episode ended.
    pub termination: Termination,
    /// The task's failure name (`missed_grasp`, ...), empty when none.
    pub failure_reason: String,
    /// Steps on `/episode/step`.
    pub num_steps: u32,
    /// Takeovers: rising edges of `intervention` over the steps.
    pub num_interventions: u32,
    /// Sum of the steps' rewards.
    pub total_reward: f64,
    /// Who set this label: `task` (the predicate), `recovery`, or an operator's name.
    pub labeler: String,
    /// 1 for the label written at record time; each relabel adds one.
    pub revision: u32,
    /// The protocol's checks of the episode (e.g. VBT's `vbt_valid`, `near_miss_m` and phase
    /// step ranges), kept through relabels. Written as further keys of the record.
    pub checks: BTreeMap<String, String>,
}

/// The keys of an `outcome` record that are not protocol checks.
const OUTCOME_KEYS: [&str; 8] = [
    "success",
    "termination",
    "failure_reason",
    "num_steps",
    "num_interventions",
    "total_reward",
    "labeler",
    "revision",
];

impl Outcome {
    /// The record's string map.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = self.checks.clone();
        m.insert("success".into(), self.success.to_string());
        m.insert("termination".into(), self.termination.name().into());
        m.insert("failure_reason".into(), self.failure_reason.clone());
        m.insert("num_steps".into(), self.num_steps.to_string());
        m.insert(
            "num_interventions".into(),
            self.num_interventions.to_string(),
        );
        m.insert("total_reward".into(), self.total_reward.to_string());
        m.insert("labeler".into(), self.labeler.clone());
        m.insert("revision".into(), self.revision.to_string());
        m
    }

    /// Reads an `outcome` or `label_revision` record back.
    pub fn from_metadata(
        record: &'static str,
        map: &BTreeMap<String, String>,
    ) -> Result<Self, MetadataError> {
        let f = Fields { record, map };
        Ok(Self {
            success: f.parse("success", "true or false")?,
            termination: f.parse("termination", "a known termination")?,
            failure_reason: f.text("failure_reason")?,
            num_steps: f.parse("num_steps", "an unsigned integer")?,
            num_interventions: f.parse("num_interventions", "an unsigned integer")?,
            total_reward: f.parse("total_reward", "a number")?,
            labeler: f.text("labeler")?,
            revision: f.parse("revision", "an unsigned integer")?,
            checks: map
                .iter()
                .filter(|(k, _)| !OUTCOME_KEYS.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
        })
    }
}

/// The determinism check: the episode's commands replayed from its seed, and how far the
/// replay's tool and objects came from the recorded ones.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayCheck {
    /// Steps replayed.
    pub steps: u32,
    /// Largest position error of the tool or an object (m).
    pub max_position_error_m: f64,
    /// Largest orientation error of the tool or an object (rad).
    pub max_angle_error_rad: f64,
    /// The step where the position error peaked.
    pub worst_step: u32,
    /// Both errors within the tolerances.
    pub passed: bool,
    /// Position tolerance (m).
    pub tolerance_m: f64,
    /// Orientation tolerance (rad).
    pub tolerance_rad: f64,
}

impl ReplayCheck {
    /// The record's string map.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("steps".into(), self.steps.to_string()),
            (
                "max_position_error_m".into(),
                self.max_position_error_m.to_string(),
            ),
            (
                "max_angle_error_rad".into(),
                self.max_angle_error_rad.to_string(),
            ),
            ("worst_step".into(), self.worst_step.to_string()),
            ("passed".into(), self.passed.to_string()),
            ("tolerance_m".into(), self.tolerance_m.to_string()),
            ("tolerance_rad".into(), self.tolerance_rad.to_string()),
        ])
    }

    /// Reads a `replay_check` record back.
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Result<Self, MetadataError> {
        let f = Fields {
            record: record::REPLAY_CHECK,
            map,
        };
        Ok(Self {
            steps: f.parse("steps", "an unsigned integer")?,
            max_position_error_m: f.parse("max_position_error_m", "a number")?,
            max_angle_error_rad: f.parse("max_angle_error_rad", "a number")?,
            worst_step: f.parse("worst_step", "an unsigned integer")?,
            passed: f.parse("passed", "true or false")?,
            tolerance_m: f.parse("tolerance_m", "a number")?,
            tolerance_rad: f.parse("tolerance_rad", "a number")?,
        })
    }
}

/// Running totals over the steps of an episode, for its [`Outcome`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTotals {
    /// Steps counted.
    pub num_steps: u32,
    /// Takeovers: rising edges of `intervention`.
    pub num_interventions: u32,
    /// Sum of the steps' rewards.
    pub total_reward: f64,
    last_intervention: bool,
}

impl StepTotals {
    /// Counts one more step.
    pub fn add(&mut self, step: &Step) {
        self.num_steps += 1;
        self.total_reward += f64::from(step.reward);
        if step.intervention && !self.last_intervention {
            self.num_interventions += 1;
        }
        self.last_intervention = step.intervention;
    }
}

/// Entries of `obs_state` after the joints: TCP position (3), quaternion (4), gripper (1).
const OBS_TOOL_ENTRIES: usize = 8;
/// Entries a mobile base adds at the end of `obs_state`.
const OBS_BASE_ENTRIES: usize = 5;

/// The names of an `obs_state` of `width` entries, in order: `q0` … (joint positions, URDF
/// order), `qd0` … (velocities), `tcp_x` … `tcp_qw`, `gripper_width`, and a mobile base's
/// `base_x`, `base_y`, `base_yaw`, `base_v`, `base_w`: what monitors and exporters call them.
/// A width that fits no such layout (a damaged or foreign file) is named `s0` … instead.
pub fn obs_state_names(width: usize) -> Vec<String> {
    if width < OBS_TOOL_ENTRIES {
        return (0..width).map(|i| format!("s{i}")).collect();
    }
    let mobile =
        width >= OBS_TOOL_ENTRIES + OBS_BASE_ENTRIES && (width - OBS_TOOL_ENTRIES) % 2 == 1;
    let joints = (width - OBS_TOOL_ENTRIES - if mobile { OBS_BASE_ENTRIES } else { 0 }) / 2;
    let mut names: Vec<String> = (0..joints).map(|i| format!("q{i}")).collect();
    names.extend((0..joints).map(|i| format!("qd{i}")));
    names.extend(
        [
            "tcp_x",
            "tcp_y",
            "tcp_z",
            "tcp_qx",
            "tcp_qy",
            "tcp_qz",
            "tcp_qw",
            "gripper_width",
        ]
        .map(String::from),
    );
    if mobile {
        names.extend(["base_x", "base_y", "base_yaw", "base_v", "base_w"].map(String::from));
    }
    if names.len() != width {
        return (0..width).map(|i| format!("s{i}")).collect();
    }
    names
}
