//! A device mapping: which axis drives which part of the teleop command, with per-axis gain,
//! deadzone, expo and inversion, and which button does what. Mappings live in
//! `assets/devices/*.toml`, one per device kind, and can be edited by the operator.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The part of the teleop command an axis drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisTarget {
    /// TCP linear velocity along x, y, z of the command frame.
    LinearX,
    /// TCP linear velocity along y.
    LinearY,
    /// TCP linear velocity along z.
    LinearZ,
    /// TCP angular velocity about x, y, z of the command frame.
    AngularX,
    /// TCP angular velocity about y.
    AngularY,
    /// TCP angular velocity about z.
    AngularZ,
    /// Base forward speed.
    BaseForward,
    /// Base yaw rate.
    BaseYaw,
    /// Gripper opening: -1 closed … +1 open (an analog trigger).
    GripperWidth,
}

/// What a button does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ButtonRole {
    /// Nothing moves unless it is held (when the mapping requires a deadman).
    Deadman,
    /// Press to close the gripper if open, open it if closed.
    GripperToggle,
    /// Press to open the gripper.
    GripperOpen,
    /// Press to close the gripper.
    GripperClose,
    /// Cycle the command frame (base → world → tool).
    NextFrame,
    /// Start or stop recording.
    Record,
    /// Reset the task.
    Reset,
    /// Ask the protocol for its next phase (VBT: fail → recover → succeed).
    NextPhase,
    /// Take control from the policy (held or toggled, as the protocol says), or hand it back.
    Takeover,
    /// Position control's clutch: while held, the tool holds still and the device can come
    /// back to centre; let go, the device moves the tool on from there (to reach farther than
    /// one deflection goes).
    Clutch,
}

/// How a device's deflection drives the tool (seed 003: position vs velocity control).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlMode {
    /// Deflection sets the tool's velocity (the limits at full deflection): let go and it
    /// stops where it is.
    #[default]
    Velocity,
    /// Deflection sets the tool's offset from an anchor taken when the mode engages (the
    /// reach at full deflection): let go and it goes back to the anchor. Holding the clutch
    /// button moves the anchor with the device. Recorded as the twist that moves the tool
    /// there, as in velocity mode.
    Position,
}

impl ControlMode {
    /// Both modes, for choosers.
    pub const ALL: [ControlMode; 2] = [ControlMode::Velocity, ControlMode::Position];

    /// Its name in mappings and the device panel.
    pub fn name(self) -> &'static str {
        match self {
            ControlMode::Velocity => "velocity",
            ControlMode::Position => "position",
        }
    }
}

/// How far full deflection moves the tool from its anchor in position control.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reach {
    /// Tool translation (m).
    pub linear: f32,
    /// Tool rotation (rad).
    pub angular: f32,
}

impl Default for Reach {
    fn default() -> Self {
        Self {
            linear: 0.15,
            angular: 0.6,
        }
    }
}

/// One axis of a mapping.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisMapping {
    /// The device's name for the axis (e.g. `left_stick_x`, `tx`, or a key pair `w/s`).
    pub axis: String,
    /// The part of the command it drives.
    pub target: AxisTarget,
    /// Output at full deflection, as a fraction of the target's maximum speed.
    #[serde(default = "one")]
    pub gain: f32,
    /// Deflections below this (0-1) count as zero; the rest is rescaled to start at zero.
    #[serde(default)]
    pub deadzone: f32,
    /// 0 = linear, 1 = cubic: more precision near the centre.
    #[serde(default)]
    pub expo: f32,
    /// Reverses the axis's direction.
    #[serde(default)]
    pub invert: bool,
}

/// One button of a mapping.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ButtonMapping {
    /// The device's name for the button (e.g. `south`, `button0`, or a key such as `space`).
    pub button: String,
    /// What the button does.
    pub role: ButtonRole,
}

/// Top speeds the normalised axes scale to.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// TCP linear speed (m/s).
    pub linear: f32,
    /// TCP angular speed (rad/s).
    pub angular: f32,
    /// Base forward speed (m/s).
    pub base_forward: f32,
    /// Base yaw rate (rad/s).
    pub base_yaw: f32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            linear: 0.25,
            angular: 1.0,
            base_forward: 0.5,
            base_yaw: 1.0,
        }
    }
}

/// A whole device mapping.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// Shown in the device panel.
    pub name: String,
    /// Whether a `deadman` button must be held for anything to move.
    #[serde(default)]
    pub require_deadman: bool,
    /// Top speeds the axes scale to (velocity control), and the fastest the tool goes to
    /// its target (position control).
    #[serde(default)]
    pub limits: Limits,
    /// How the deflection drives the tool (the device panel can change it).
    #[serde(default)]
    pub mode: ControlMode,
    /// Position control's reach at full deflection.
    #[serde(default)]
    pub reach: Reach,
    /// The mapped axes.
    #[serde(default)]
    pub axes: Vec<AxisMapping>,
    /// The mapped buttons.
    #[serde(default)]
    pub buttons: Vec<ButtonMapping>,
}

fn one() -> f32 {
    1.0
}

/// A mapping file that cannot be used, naming the file and the problem.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct MappingError {
    /// The mapping file.
    pub path: PathBuf,
    /// What is wrong with it.
    pub problem: MappingProblem,
}

impl From<toml::de::Error> for MappingProblem {
    fn from(error: toml::de::Error) -> Self {
        Self::Toml(error)
    }
}

/// What is wrong with a mapping (the messages hold their causes; none is chained again).
#[derive(Debug, thiserror::Error)]
pub enum MappingProblem {
    /// The file cannot be read.
    #[error("cannot read it: {0}")]
    Read(std::io::Error),
    /// The TOML does not parse or does not describe a mapping.
    #[error("{0}")]
    Toml(toml::de::Error),
    /// An axis's deadzone is outside [0, 1).
    #[error("axis `{axis}`: deadzone {value} is not in [0, 1)")]
    Deadzone {
        /// The axis's name.
        axis: String,
        /// The deadzone given.
        value: f32,
    },
    /// An axis's expo is outside [0, 1].
    #[error("axis `{axis}`: expo {value} is not in [0, 1]")]
    Expo {
        /// The axis's name.
        axis: String,
        /// The expo given.
        value: f32,
    },
    /// An axis's gain is negative or not a number.
    #[error("axis `{axis}`: gain {value} is not a non-negative number")]
    Gain {
        /// The axis's name.
        axis: String,
        /// The gain given.
        value: f32,
    },
    /// A speed limit is negative or not a number.
    #[error("limits must be non-negative numbers")]
    Limits,
    /// Position control's reach is not a positive number, or absurdly far.
    #[error("reach must be positive: at most 1 m (linear) and π rad (angular)")]
    Reach,
    /// `require_deadman` without a deadman button.
    #[error("require_deadman is set but no button has the `deadman` role")]
    NoDeadman,
    /// Inputs the device does not have (misspelt names read nothing).
    #[error("the device has no input named {0}; those do nothing")]
    UnknownInputs(String),
}

impl Mapping {
    /// The device inputs the mapping reads, axes first (an axis `a/b` names two keys), so
    /// they can be checked against the names a device has: a misspelt one reads nothing.
    pub fn input_names(&self) -> impl Iterator<Item = &str> {
        let axes = self.axes.iter().flat_map(|a| a.axis.split('/'));
        axes.chain(self.buttons.iter().map(|b| b.button.as_str()))
    }

    /// Reads and checks a mapping file.
    pub fn load(path: &Path) -> Result<Self, MappingError> {
        let err = |problem: MappingProblem| MappingError {
            path: path.to_path_buf(),
            problem,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(MappingProblem::Read(e)))?;
        Self::parse(&text).map_err(err)
    }

    /// Parses and checks a mapping from TOML text.
    pub fn parse(text: &str) -> Result<Self, MappingProblem> {
        let mapping: Mapping = toml::from_str(text)?;
        mapping.check()?;
        Ok(mapping)
    }

    /// A mapping that reads nothing: what a device kind gets when its file cannot be used.
    pub fn empty(name: &str) -> Self {
        Self {
            name: name.to_string(),
            require_deadman: false,
            limits: Limits::default(),
            mode: ControlMode::default(),
            reach: Reach::default(),
            axes: Vec::new(),
            buttons: Vec::new(),
        }
    }

    /// The inputs named in the mapping that `known` says the device does not have.
    pub fn unknown_inputs(&self, known: impl Fn(&str) -> bool) -> Option<MappingProblem> {
        let unknown: Vec<&str> = self.input_names().filter(|n| !known(n)).collect();
        (!unknown.is_empty()).then(|| MappingProblem::UnknownInputs(unknown.join(", ")))
    }

    fn check(&self) -> Result<(), MappingProblem> {
        for a in &self.axes {
            let axis = || a.axis.clone();
            if !(0.0..1.0).contains(&a.deadzone) {
                return Err(MappingProblem::Deadzone {
                    axis: axis(),
                    value: a.deadzone,
                });
            }
            if !(0.0..=1.0).contains(&a.expo) {
                return Err(MappingProblem::Expo {
                    axis: axis(),
                    value: a.expo,
                });
            }
            if !a.gain.is_finite() || a.gain < 0.0 {
                return Err(MappingProblem::Gain {
                    axis: axis(),
                    value: a.gain,
                });
            }
        }
        let l = &self.limits;
        if [l.linear, l.angular, l.base_forward, l.base_yaw]
            .iter()
            .any(|v| !v.is_finite() || *v < 0.0)
        {
            return Err(MappingProblem::Limits);
        }
        let r = &self.reach;
        let within = |v: f32, most: f32| v.is_finite() && v > 0.0 && v <= most;
        if !within(r.linear, 1.0) || !within(r.angular, std::f32::consts::PI) {
            return Err(MappingProblem::Reach);
        }
        if self.require_deadman && !self.buttons.iter().any(|b| b.role == ButtonRole::Deadman) {
            return Err(MappingProblem::NoDeadman);
        }
        Ok(())
    }
}

/// Applies deadzone, expo, inversion and gain to a normalised deflection in [-1, 1].
pub fn shape(value: f32, axis: &AxisMapping) -> f32 {
    if !value.is_finite() {
        return 0.0;
    }
    let x = value.clamp(-1.0, 1.0);
    let magnitude = x.abs();
    if magnitude <= axis.deadzone {
        return 0.0;
    }
    let m = (magnitude - axis.deadzone) / (1.0 - axis.deadzone);
    let curved = (1.0 - axis.expo) * m + axis.expo * m * m * m;
    let signed = curved.copysign(x) * axis.gain;
    if axis.invert { -signed } else { signed }
}
