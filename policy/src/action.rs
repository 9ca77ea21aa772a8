//! A policy's actions as Tandem executes them: each row of a chunk read in its declared
//! layout ([`ActionLayout`]) and turned into the teleop command of one control step, and
//! the chunks scheduled over the steps they cover ([`Chunks`]: the newest chunk, or ACT's
//! temporal ensemble of every chunk covering the step).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};
use tandem_command::{Action, CommandFrame, GripperCommand, TeleopCommand};
use tandem_sim::env::Env;

use crate::PolicyError;

/// The largest tool displacement per step VBT's displacement layout may ask for (m).
pub const MAX_DISPLACEMENT_M: f32 = 0.05;

/// How a policy's action rows are laid out.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum ActionLayout {
    /// The episode's own action layout, `[vx, vy, vz, wx, wy, wz, gripper, v, ω]`: the
    /// twist in the declared frame (m/s, rad/s), the gripper's width target (m), the base's
    /// speeds (m/s, rad/s).
    #[default]
    Twist,
    /// VBT's displacement layout, `[dx, dy, dz, gripper, terminate]`: the tool's displacement
    /// over the step (m, at most [`MAX_DISPLACEMENT_M`]; longer ones are shortened), a gripper
    /// toggle (above 0.5: open if closed, close if open) and a terminate flag (above 0.5: the
    /// policy considers the episode over).
    Displacement,
}

impl ActionLayout {
    /// Entries per row.
    pub fn width(self) -> usize {
        match self {
            Self::Twist => Action::LEN,
            Self::Displacement => 5,
        }
    }

    /// The layout's name in manifests and server metadata.
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// The layout a manifest or a server names; the others are refused with the reason.
    pub fn parse(name: &str) -> Result<Self, String> {
        match name {
            "twist" => Ok(Self::Twist),
            "displacement" => Ok(Self::Displacement),
            "joint" | "joints" | "joint_positions" => Err(format!(
                "the `{name}` layout is refused: Tandem drives the tool (a twist or a displacement), and joint targets would bypass the controller every protocol and recording relies on"
            )),
            "pose" | "eef_pose" => Err(format!(
                "the `{name}` layout is refused: absolute tool poses are not a command the teleop controller takes; send the displacement to it (`displacement`) instead"
            )),
            other => Err(format!(
                "unknown action layout `{other}` (known: twist, displacement)"
            )),
        }
    }

    /// The command one `row` (of [`ActionLayout::width`] finite entries) asks for on `env`,
    /// its twist in `frame`, and whether the policy considers the episode over.
    pub fn command(self, row: &[f32], frame: CommandFrame, env: &Env) -> (TeleopCommand, bool) {
        let max_width = env.gripper().map(|g| g.max_width);
        match self {
            Self::Twist => {
                let command = Action::from_slice(row)
                    .map(|a| a.to_command(frame, max_width))
                    .unwrap_or_default();
                (command, false)
            }
            Self::Displacement => {
                let mut d = [row[0], row[1], row[2]];
                let length = d.iter().map(|v| v * v).sum::<f32>().sqrt();
                if length > MAX_DISPLACEMENT_M {
                    d.iter_mut().for_each(|v| *v *= MAX_DISPLACEMENT_M / length);
                }
                let period = env.control_period();
                let gripper = match env.gripper() {
                    Some(g) if row[3] > 0.5 => {
                        if g.width_target() < 0.5 * g.max_width {
                            GripperCommand::Open
                        } else {
                            GripperCommand::Close
                        }
                    }
                    _ => GripperCommand::Hold,
                };
                let command = TeleopCommand {
                    linear: d.map(|v| v / period),
                    frame,
                    gripper,
                    ..TeleopCommand::default()
                };
                (command, row[4] > 0.5)
            }
        }
    }

    /// The rows of a reply of `rows × width` `values`, each checked: the width this layout
    /// has, every value finite.
    pub fn rows(
        self,
        values: &[f32],
        rows: usize,
        width: usize,
    ) -> Result<Vec<Vec<f32>>, PolicyError> {
        if width != self.width() {
            return Err(PolicyError::Malformed(format!(
                "the actions have {width} entries per row; the {} layout has {}",
                self.name(),
                self.width()
            )));
        }
        if values.len() != rows * width {
            return Err(PolicyError::Malformed(format!(
                "{} values for a chunk of {rows} × {width}",
                values.len()
            )));
        }
        if let Some(at) = values.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::Malformed(format!(
                "action {} of the chunk holds {} at entry {}",
                at / width,
                values[at],
                at % width
            )));
        }
        Ok(values.chunks_exact(width).map(<[f32]>::to_vec).collect())
    }
}

/// A chunk of actions for the steps from `step` on.
#[derive(Clone, Debug, PartialEq)]
pub struct Chunk {
    /// The step its first row is for (the step the observation was of).
    pub step: u32,
    /// Its rows, checked.
    pub rows: Vec<Vec<f32>>,
}

impl Chunk {
    /// The row for `step`, if the chunk covers it.
    pub fn row(&self, step: u32) -> Option<&[f32]> {
        let i = step.checked_sub(self.step)? as usize;
        self.rows.get(i).map(Vec::as_slice)
    }
}

/// How the chunks a policy returns are executed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChunkSchedule {
    /// Steps executed from a chunk before the policy is asked again (at least 1).
    pub replan_steps: u32,
    /// ACT's temporal ensembling: every chunk covering a step is averaged, the older ones
    /// weighted more, by `exp(−decay · i)` (i = 0 the oldest); `None`: the newest chunk alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble_decay: Option<f32>,
}

impl Default for ChunkSchedule {
    fn default() -> Self {
        Self {
            replan_steps: 1,
            ensemble_decay: None,
        }
    }
}

/// The chunks received that still cover steps to come, oldest first.
#[derive(Clone, Debug, Default)]
pub struct Chunks {
    received: VecDeque<Chunk>,
}

impl Chunks {
    /// Takes in a chunk the policy returned.
    pub fn push(&mut self, chunk: Chunk) {
        self.received.push_back(chunk);
    }

    /// Forgets every chunk (a new episode, control handed back).
    pub fn clear(&mut self) {
        self.received.clear();
    }

    /// The row to execute at `step` under `schedule` (forgetting the chunks that end before
    /// it), and the position in the newest chunk covering it (`(index, length)`); `None`
    /// when no chunk covers the step.
    pub fn row(
        &mut self,
        step: u32,
        schedule: &ChunkSchedule,
    ) -> Option<(Vec<f32>, (usize, usize))> {
        self.received
            .retain(|c| c.step + c.rows.len() as u32 > step);
        let covering: Vec<&Chunk> = self
            .received
            .iter()
            .filter(|c| c.row(step).is_some())
            .collect();
        let newest = covering.last()?;
        let position = ((step - newest.step) as usize, newest.rows.len());
        let row = match schedule.ensemble_decay {
            None => newest.row(step)?.to_vec(),
            Some(decay) => {
                let width = newest.rows[0].len();
                let mut sum = vec![0.0f32; width];
                let mut total = 0.0f32;
                for (i, chunk) in covering.iter().enumerate() {
                    let weight = (-decay * i as f32).exp();
                    for (s, v) in sum.iter_mut().zip(chunk.row(step)?) {
                        *s += weight * v;
                    }
                    total += weight;
                }
                sum.iter().map(|s| s / total).collect()
            }
        };
        Some((row, position))
    }

    /// The step the newest chunk starts at.
    pub fn newest_step(&self) -> Option<u32> {
        self.received.back().map(|c| c.step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(step: u32, values: &[f32]) -> Chunk {
        Chunk {
            step,
            rows: values.iter().map(|&v| vec![v]).collect(),
        }
    }

    #[test]
    fn the_newest_chunk_covering_a_step_drives_it() {
        let mut chunks = Chunks::default();
        let schedule = ChunkSchedule::default();
        chunks.push(chunk(0, &[0.0, 1.0, 2.0, 3.0]));
        assert_eq!(chunks.row(1, &schedule), Some((vec![1.0], (1, 4))));
        chunks.push(chunk(2, &[20.0, 30.0]));
        assert_eq!(chunks.row(3, &schedule), Some((vec![30.0], (1, 2))));
        assert_eq!(chunks.row(4, &schedule), None, "no chunk reaches step 4");
    }

    #[test]
    fn temporal_ensembling_weighs_the_older_chunks_more() {
        let mut chunks = Chunks::default();
        let schedule = ChunkSchedule {
            replan_steps: 1,
            ensemble_decay: Some(std::f32::consts::LN_2),
        };
        chunks.push(chunk(0, &[0.0, 3.0]));
        chunks.push(chunk(1, &[6.0]));
        // Weights 1 (the older) and 1/2: (3 + 6/2) / 1.5 = 4.
        let (row, _) = chunks.row(1, &schedule).expect("covered");
        assert!((row[0] - 4.0).abs() < 1e-5, "{row:?}");
    }

    #[test]
    fn rows_are_checked_for_their_width_and_finite_values() {
        let layout = ActionLayout::Twist;
        assert!(layout.rows(&[0.0; 18], 2, 9).is_ok());
        let refused = |values: &[f32], rows, width| match layout.rows(values, rows, width) {
            Err(PolicyError::Malformed(why)) => why,
            other => panic!("accepted: {other:?}"),
        };
        assert!(refused(&[0.0; 14], 2, 7).contains("9"));
        let mut nan = vec![0.0; 9];
        nan[6] = f32::NAN;
        assert!(refused(&nan, 1, 9).contains("NaN"));
        assert!(ActionLayout::parse("joints").is_err());
        assert_eq!(
            ActionLayout::parse("displacement"),
            Ok(ActionLayout::Displacement)
        );
    }
}
