//! A policy file: `NAME.policy.json` (the manifest: what the policy reads, how its actions
//! are laid out and scheduled, the model's file, provenance) beside its model (an ONNX file,
//! or the built-in MLP's safetensors). Every problem on loading names the file and what is
//! wrong (`docs/policy-format.md` documents the format field by field).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tandem_command::{Action, CommandFrame};
use tandem_monitor::features::FeatureSpec;

use crate::PolicyError;
use crate::action::{ActionLayout, ChunkSchedule};
use crate::observation::ObservationSpec;

/// The manifest's format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// Extension of a manifest.
pub const MANIFEST_EXTENSION: &str = "policy.json";

/// The largest chunk a policy file may declare (steps).
pub const MAX_HORIZON: usize = 1024;

/// The model behind a policy file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyModel {
    /// An ONNX model (input `features`, float32 `[1, width]` or `[1, history, width]`;
    /// output `actions`, float32 `[1, horizon, action width]`, `[horizon, action width]` or
    /// `[1, action width]`).
    Onnx {
        /// The model file, beside the manifest.
        file: String,
    },
    /// The built-in MLP (`tandem policy fit`): weights in safetensors.
    Mlp {
        /// The weights file, beside the manifest.
        weights: String,
        /// Hidden layer widths.
        hidden: Vec<usize>,
        /// Networks of this shape whose outputs are averaged (an ensemble, as `tandem policy
        /// fit --members` fits; 1: one network, absent in the file); the file holds one more
        /// with `gripper_network`.
        #[serde(
            default = "tandem_monitor::mlp::one_member",
            skip_serializing_if = "tandem_monitor::mlp::is_one_member"
        )]
        members: usize,
        /// The file holds one more network, after the members, that gives the gripper's
        /// entry alone, reading the input `gripper_width` at its mean (0, normalised): the
        /// motion reads whether the fingers are closed, the gripper's command does not copy
        /// their state ([`crate::networks`]). Absent in the file: false.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        gripper_network: bool,
    },
}

/// The most networks an ensemble may hold.
pub use tandem_monitor::mlp::MAX_MEMBERS;

/// The name of the gripper's measured opening among the state's features, the input a
/// gripper network reads at its mean.
pub const GRIPPER_WIDTH: &str = "gripper_width";

/// How a policy's outputs become actions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// How each action row is laid out.
    pub layout: ActionLayout,
    /// The frame a twist is in.
    #[serde(default)]
    pub frame: CommandFrame,
    /// Rows per chunk (H).
    pub horizon: usize,
    /// How the chunks are executed.
    #[serde(default)]
    pub schedule: ChunkSchedule,
    /// The model's outputs are standardised: an action entry is `output · std + mean` (one
    /// of each per entry of a row; empty: the outputs are the actions).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mean: Vec<f32>,
    /// See `mean`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub std: Vec<f32>,
    /// The open width (m) of a twist policy whose gripper is open or closed, never between:
    /// a width target below half of it closes (0), any other opens (this width). Behaviour
    /// cloning of an expert that only opens and closes regresses to targets between the two,
    /// which would leave the fingers half shut; absent: targets are used as they come.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub binary_gripper: Option<f32>,
}

impl ActionSpec {
    /// A row of the model's outputs as actions: destandardised, and the gripper's target
    /// snapped to open or closed for a [`binary_gripper`](Self::binary_gripper).
    pub fn denormalise(&self, row: &mut [f32]) {
        if self.mean.len() == row.len() && self.std.len() == row.len() {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = *v * s + m;
            }
        }
        if let (Some(open), ActionLayout::Twist) = (self.binary_gripper, self.layout)
            && let Some(target) = row.get_mut(Action::GRIPPER)
        {
            *target = if *target < open / 2.0 { 0.0 } else { open };
        }
    }
}

/// Where a policy came from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The dataset folders it was fitted on.
    #[serde(default)]
    pub datasets: Vec<String>,
    /// Episodes it was fitted on.
    #[serde(default)]
    pub episodes: usize,
    /// The fitting parameters.
    #[serde(default)]
    pub parameters: BTreeMap<String, serde_json::Value>,
    /// Training figures.
    #[serde(default)]
    pub figures: BTreeMap<String, f64>,
    /// What fitted it (`tandem <version>`, or a script).
    #[serde(default)]
    pub trainer: String,
}

/// A policy's manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The format's version.
    pub format_version: u32,
    /// The features it reads (the monitors' feature specification: names, the robot and
    /// task fitted for, the normalisation).
    pub features: FeatureSpec,
    /// The features the model reads, by name and in this order, from `features` (each step
    /// of a history alike); empty: all of them. A fitted policy reads the task-space ones
    /// (where the tool is, how open, where the objects are from it), not the joints' angles
    /// and speeds, so that a few demonstrations generalise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<String>,
    /// How many steps it sees at once (1: one step).
    pub history: usize,
    /// What its actions are.
    pub actions: ActionSpec,
    /// The control rate it was trained at (Hz).
    pub control_hz: u32,
    /// The model.
    pub model: PolicyModel,
    /// Where it came from.
    #[serde(default)]
    pub provenance: Provenance,
}

/// The largest policy manifest read (bytes): a manifest is a few kilobytes.
const MAX_MANIFEST_BYTES: u64 = 16 << 20;

impl Manifest {
    /// Reads and checks the manifest at `path` (its model is loaded by the source).
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let bad = |problem: String| PolicyError::BadFile {
            path: path.to_path_buf(),
            problem,
        };
        let text = tandem_sim::files::read_text(path, MAX_MANIFEST_BYTES)
            .map_err(|e| bad(format!("cannot read it: {e}")))?;
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|e| bad(format!("not a policy manifest: {e}")))?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(bad(format!(
                "format_version {} (this build reads {FORMAT_VERSION})",
                manifest.format_version
            )));
        }
        manifest.features.check_consistent().map_err(bad)?;
        if let Some(unknown) = manifest
            .inputs
            .iter()
            .find(|name| !manifest.features.names.contains(name))
        {
            return Err(bad(format!(
                "its inputs name `{unknown}`, which is not one of its features"
            )));
        }
        if manifest
            .actions
            .binary_gripper
            .is_some_and(|w| !(w.is_finite() && w > 0.0))
        {
            return Err(bad(
                "its binary_gripper width must be a positive number (m)".into(),
            ));
        }
        if !(1..=64).contains(&manifest.history) {
            return Err(bad(format!("history {} (1 to 64 steps)", manifest.history)));
        }
        let actions = &manifest.actions;
        if !(1..=MAX_HORIZON).contains(&actions.horizon) {
            return Err(bad(format!(
                "horizon {} (1 to {MAX_HORIZON} steps)",
                actions.horizon
            )));
        }
        let replan = actions.schedule.replan_steps as usize;
        if !(1..=actions.horizon).contains(&replan) {
            return Err(bad(format!(
                "replan_steps {replan} is not between 1 and the horizon {}",
                actions.horizon
            )));
        }
        let width = actions.layout.width();
        let scale_ok = (actions.mean.is_empty() && actions.std.is_empty())
            || (actions.mean.len() == width
                && actions.std.len() == width
                && actions
                    .mean
                    .iter()
                    .chain(&actions.std)
                    .all(|v| v.is_finite()));
        if !scale_ok {
            return Err(bad(format!(
                "its action mean and std must be {width} finite numbers each (the {} layout), or absent",
                actions.layout.name()
            )));
        }
        if let PolicyModel::Mlp { members, .. } = manifest.model
            && !(1..=MAX_MEMBERS).contains(&members)
        {
            return Err(bad(format!(
                "its mlp has {members} members (1 to {MAX_MEMBERS})"
            )));
        }
        if let PolicyModel::Mlp {
            gripper_network: true,
            ..
        } = manifest.model
        {
            if manifest.actions.layout != ActionLayout::Twist {
                return Err(bad(format!(
                    "its gripper network is for the twist layout, not {}",
                    manifest.actions.layout.name()
                )));
            }
            if manifest.history != 1 || manifest.actions.horizon != 1 {
                return Err(bad(format!(
                    "its gripper network reads one step and gives one action (history {}, horizon {})",
                    manifest.history, manifest.actions.horizon
                )));
            }
            if manifest.gripper_blind_to().is_none() {
                return Err(bad(format!(
                    "it has a gripper network but `{GRIPPER_WIDTH}` is not among its inputs"
                )));
            }
        }
        if !(1..=500).contains(&manifest.control_hz) {
            return Err(bad(format!(
                "control_hz {} (1 to 500)",
                manifest.control_hz
            )));
        }
        Ok(manifest)
    }

    /// The model's input from an observation's features (one step after another): each step
    /// standardised, and only the [`inputs`](Self::inputs) kept, in their order.
    pub fn model_input(&self, features: &[f32]) -> Vec<f32> {
        let normalised = self.features.normalise_steps(features);
        if self.inputs.is_empty() {
            return normalised;
        }
        let picks: Vec<usize> = self
            .inputs
            .iter()
            .filter_map(|name| self.features.names.iter().position(|n| n == name))
            .collect();
        normalised
            .chunks(self.features.width().max(1))
            .flat_map(|step| picks.iter().filter_map(|&i| step.get(i).copied()))
            .collect()
    }

    /// Entries of the model's input per step.
    pub fn input_width(&self) -> usize {
        if self.inputs.is_empty() {
            self.features.width()
        } else {
            self.inputs.len()
        }
    }

    /// The file its model is in, beside the manifest at `path`.
    pub fn model_path(&self, path: &Path) -> PathBuf {
        let dir = path.parent().unwrap_or(Path::new("."));
        match &self.model {
            PolicyModel::Onnx { file } => dir.join(file),
            PolicyModel::Mlp { weights, .. } => dir.join(weights),
        }
    }

    /// Where among the model's inputs the gripper network reads the gripper's measured
    /// opening at its mean: `None` without a gripper network (or without that input).
    pub fn gripper_blind_to(&self) -> Option<usize> {
        match self.model {
            PolicyModel::Mlp {
                gripper_network: true,
                ..
            } if self.inputs.is_empty() => {
                self.features.names.iter().position(|n| n == GRIPPER_WIDTH)
            }
            PolicyModel::Mlp {
                gripper_network: true,
                ..
            } => self.inputs.iter().position(|n| n == GRIPPER_WIDTH),
            _ => None,
        }
    }

    /// What the policy reads, as the observer builds it.
    pub fn observation(&self) -> ObservationSpec {
        ObservationSpec {
            objects: self.features.objects.clone(),
            yaw_symmetry: self.features.yaw_symmetry.clone(),
            cameras: Vec::new(),
            image_size: (0, 0),
            history: self.history,
        }
    }

    /// Writes the manifest (its model already beside it), atomically: a temporary file
    /// synced, then renamed over `path`.
    pub fn write(&self, path: &Path) -> Result<(), PolicyError> {
        let bad = |e: &dyn std::fmt::Display| PolicyError::BadFile {
            path: path.to_path_buf(),
            problem: format!("cannot write it: {e}"),
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| bad(&e))? + "\n";
        tandem_sim::files::write_atomically(path, text.as_bytes()).map_err(|e| bad(&e))
    }
}
