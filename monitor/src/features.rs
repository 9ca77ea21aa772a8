//! The state-feature vector a monitor sees, and its normalisation.
//!
//! The features are a step's `obs_state` (see `docs/episode-format.md`): the joint positions
//! (`q0` … in URDF order) and velocities (`qd0` …), the tool centre point's position
//! (`tcp_x`, `tcp_y`, `tcp_z`, m, world) and quaternion (`tcp_qx` … `tcp_qw`), the gripper
//! opening (`gripper_width`, m), and for mobile robots the base's pose and velocity
//! (`base_x`, `base_y`, `base_yaw`, `base_v`, `base_w`); then, unless the monitor reads the
//! robot alone, where each of the task's objects is from the tool (`cube_dx`, `cube_dy`,
//! `cube_dz`: the object's position minus the TCP's, m, world; the objects of `/tf` in a file,
//! of the simulation live): what tells a grasp that will miss from one that will not; and
//! where the task says a heading matters (the cube's faces), which way the object faces from
//! the tool (`cube_yaw_sin`, `cube_yaw_cos`: of four times the cube's heading less the
//! tool's, the same whichever pair of faces the fingers meet). Each is
//! standardised by the
//! training set's mean and standard deviation (a constant feature keeps a standard deviation
//! of 1). The specification is stored with the model, with the robot and task it was fitted
//! for; a state of another width, robot or task is refused, never silently mis-read.

use serde::{Deserialize, Serialize};
use tandem_sim::env::Env;

use crate::MonitorError;

/// Entries of `obs_state` after the joints: TCP position (3), quaternion (4), gripper (1).
const TOOL_FEATURES: usize = 8;
/// Entries a mobile base adds at the end.
const BASE_FEATURES: usize = 5;

/// The largest yaw symmetry a specification may name (a shape that looks the same every
/// 360° / 64 is round enough for its heading not to matter).
pub const MAX_YAW_SYMMETRY: u32 = 64;

/// `source` of a monitor that reads the robot's state alone.
pub const SOURCE_OBS: &str = "obs_state";
/// `source` of a monitor that also reads where the task's objects are from the tool.
pub const SOURCE_OBS_OBJECTS: &str = "obs_state+objects";

/// Which features a model reads and how they are normalised.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureSpec {
    /// Where the features come from: [`SOURCE_OBS`] or [`SOURCE_OBS_OBJECTS`].
    pub source: String,
    /// Every feature's name, in order.
    pub names: Vec<String>,
    /// The objects whose offsets from the tool follow `obs_state`, in order (none for
    /// [`SOURCE_OBS`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub objects: Vec<String>,
    /// For each of `objects`, how many times it looks the same in one turn about the
    /// vertical when its heading from the tool's is read (`<object>_yaw_sin`, `_yaw_cos`
    /// after its offsets; 0: not read). Empty (every file written before it): offsets only.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub yaw_symmetry: Vec<u32>,
    /// The robot the model was fitted for (the `episode` record's `robot`).
    pub robot: String,
    /// The task it was fitted for.
    pub task: String,
    /// Per-feature mean over the training set.
    pub mean: Vec<f32>,
    /// Per-feature standard deviation over the training set (1 where it was 0).
    pub std: Vec<f32>,
}

/// The feature names of an `obs_state` of `width` entries (the episode format's layout).
pub use tandem_episode::schema::obs_state_names as obs_names;

/// An object as the features read it: where it is and which way it faces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectPose {
    /// Its position (world, m).
    pub position: [f32; 3],
    /// The heading of its x axis about the world's vertical (rad).
    pub yaw: f32,
}

impl ObjectPose {
    /// The pose at `position` turned by the unit quaternion `[x, y, z, w]` (a `/tf` frame's
    /// or the simulation's).
    pub fn new(position: [f32; 3], [x, y, z, w]: [f32; 4]) -> Self {
        Self {
            position,
            yaw: heading([x, y, z, w]),
        }
    }
}

/// The heading about the world's vertical of the x axis of the unit quaternion
/// `[x, y, z, w]` (rad).
fn heading([x, y, z, w]: [f32; 4]) -> f32 {
    (2.0 * (x * y + z * w)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Where each of the task's objects `names` is in `env`, and which way it faces, or `None`
/// if one is missing: what [`task_state`] reads live.
pub fn object_poses(env: &Env, names: &[String]) -> Option<Vec<ObjectPose>> {
    if names.is_empty() {
        return Some(Vec::new());
    }
    let objects = env.privileged_state().objects;
    names
        .iter()
        .map(|name| {
            objects.iter().find(|(n, _)| n == name).map(|(_, pose)| {
                let r = pose.rotation;
                ObjectPose::new(pose.translation.to_array(), [r.x, r.y, r.z, r.w])
            })
        })
        .collect()
}

/// How many features each of `objects` objects adds to the state: its offset from the tool
/// (3), then, when `yaw_symmetry` reads its heading (an entry of at least 1), the sine and
/// cosine of that many times its heading from the tool's (2).
fn object_widths(objects: usize, yaw_symmetry: &[u32]) -> impl Iterator<Item = usize> + '_ {
    (0..objects).map(|k| {
        3 + if yaw_symmetry.get(k).is_some_and(|&n| n > 0) {
            2
        } else {
            0
        }
    })
}

/// A monitor's or policy's input state: `obs_state`, then for each object its position
/// minus the tool's and, where `yaw_symmetry` (one per object, or empty: none) reads it,
/// the sine and cosine of its symmetry times its heading from the tool's (a cube reads the
/// same whichever pair of faces the fingers meet).
pub fn task_state(obs_state: &[f32], objects: &[ObjectPose], yaw_symmetry: &[u32]) -> Vec<f32> {
    let mut state = Vec::with_capacity(obs_state.len() + 5 * objects.len());
    state.extend_from_slice(obs_state);
    let at = tool_index(obs_state);
    let tcp = [0, 1, 2].map(|k| obs_state.get(at + k).copied().unwrap_or(0.0));
    let tool_yaw = heading([3, 4, 5, 6].map(|k| obs_state.get(at + k).copied().unwrap_or(0.0)));
    for (k, object) in objects.iter().enumerate() {
        state.extend((0..3).map(|i| object.position[i] - tcp[i]));
        if let Some(&n) = yaw_symmetry.get(k).filter(|&&n| n > 0) {
            let turn = n as f32 * (object.yaw - tool_yaw);
            state.extend([turn.sin(), turn.cos()]);
        }
    }
    state
}

/// Where the tool's entries (TCP position, then quaternion) start in an `obs_state`: after
/// the joints' positions and velocities.
fn tool_index(obs_state: &[f32]) -> usize {
    let width = obs_state.len();
    let mobile = width >= TOOL_FEATURES + BASE_FEATURES && (width - TOOL_FEATURES) % 2 == 1;
    width.saturating_sub(TOOL_FEATURES + if mobile { BASE_FEATURES } else { 0 })
}

impl FeatureSpec {
    /// The specification of `states` (every step's [`task_state`] with `objects` and
    /// `yaw_symmetry`) recorded with `robot` at `task`: names from the layout, mean and
    /// standard deviation over the states.
    pub fn fit<'a>(
        states: impl Iterator<Item = &'a [f32]> + Clone,
        robot: &str,
        task: &str,
        objects: &[String],
        yaw_symmetry: &[u32],
    ) -> Result<Self, MonitorError> {
        let width = states
            .clone()
            .next()
            .map(<[f32]>::len)
            .ok_or(MonitorError::NoData("no step to fit features on".into()))?;
        let obs_width = width.saturating_sub(object_widths(objects.len(), yaw_symmetry).sum());
        if obs_width < TOOL_FEATURES {
            return Err(MonitorError::NoData(format!(
                "obs_state has {obs_width} entries; fewer than the tool's {TOOL_FEATURES}"
            )));
        }
        let mut sum = vec![0.0f64; width];
        let mut sq = vec![0.0f64; width];
        let mut n = 0usize;
        for state in states {
            if state.len() != width {
                return Err(MonitorError::NoData(format!(
                    "states of {} and {width} entries in one training set",
                    state.len()
                )));
            }
            for (i, &v) in state.iter().enumerate() {
                sum[i] += f64::from(v);
                sq[i] += f64::from(v) * f64::from(v);
            }
            n += 1;
        }
        let n = n as f64;
        let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
        let std: Vec<f32> = sq
            .iter()
            .zip(&sum)
            .map(|(q, s)| {
                let variance = (q / n - (s / n) * (s / n)).max(0.0);
                let std = variance.sqrt() as f32;
                if std > 1e-6 { std } else { 1.0 }
            })
            .collect();
        let mut names = obs_names(obs_width);
        for (object, width) in objects
            .iter()
            .zip(object_widths(objects.len(), yaw_symmetry))
        {
            names.extend(["dx", "dy", "dz"].map(|axis| format!("{object}_{axis}")));
            if width > 3 {
                names.extend(["yaw_sin", "yaw_cos"].map(|part| format!("{object}_{part}")));
            }
        }
        Ok(Self {
            source: if objects.is_empty() {
                SOURCE_OBS
            } else {
                SOURCE_OBS_OBJECTS
            }
            .into(),
            names,
            objects: objects.to_vec(),
            yaw_symmetry: if yaw_symmetry.iter().any(|&n| n > 0) {
                yaw_symmetry.to_vec()
            } else {
                Vec::new()
            },
            robot: robot.into(),
            task: task.into(),
            mean,
            std,
        })
    }

    /// What the features are, in words (`the robot's state and cube`), for `show` commands.
    pub fn describe(&self) -> String {
        if self.objects.is_empty() {
            "the robot's state".to_string()
        } else {
            format!("the robot's state and {}", self.objects.join(", "))
        }
    }

    /// Number of features.
    pub fn width(&self) -> usize {
        self.names.len()
    }

    /// Number of features the objects add after `obs_state`.
    pub fn objects_width(&self) -> usize {
        object_widths(self.objects.len(), &self.yaw_symmetry).sum()
    }

    /// The input state of one step: `obs_state` with the objects at `poses` (in the order
    /// of `objects`) as this specification reads them.
    pub fn state(&self, obs_state: &[f32], poses: &[ObjectPose]) -> Vec<f32> {
        task_state(obs_state, poses, &self.yaw_symmetry)
    }

    /// The indices of the objects' offsets from the tool (`<object>_dx`, `_dy`, `_dz`).
    pub fn object_offsets(&self) -> Vec<usize> {
        let mut at = self.width().saturating_sub(self.objects_width());
        let mut offsets = Vec::new();
        for width in object_widths(self.objects.len(), &self.yaw_symmetry) {
            offsets.extend(at..at + 3);
            at += width;
        }
        offsets
    }

    /// Whether the model can read states of `robot` at `task`; the error names both.
    pub fn check(&self, robot: &str, task: &str, width: usize) -> Result<(), String> {
        if self.robot != robot || self.task != task {
            return Err(format!(
                "fitted for {} at {}, not {robot} at {task}",
                self.robot, self.task
            ));
        }
        if self.width() != width {
            return Err(format!(
                "reads {} features, the state has {width}",
                self.width()
            ));
        }
        Ok(())
    }

    /// `states`, several steps of this width one after the other (a history), each
    /// standardised.
    pub fn normalise_steps(&self, states: &[f32]) -> Vec<f32> {
        states
            .chunks(self.width().max(1))
            .flat_map(|state| self.normalise(state))
            .collect()
    }

    /// The standardised features of one `obs_state` (its width already checked).
    pub fn normalise(&self, state: &[f32]) -> Vec<f32> {
        state
            .iter()
            .zip(self.mean.iter().zip(&self.std))
            .map(|(v, (m, s))| (v - m) / s)
            .collect()
    }

    /// The indices of the task-space features (tool pose, gripper, base, objects from the
    /// tool) that the novelty monitor measures distance in: where the robot's tool is and how
    /// open, not how its joints got there.
    pub fn task_space(&self) -> Vec<usize> {
        let offsets = self.width().saturating_sub(self.objects_width());
        self.names
            .iter()
            .enumerate()
            .filter(|(i, n)| {
                n.starts_with("tcp_")
                    || n.starts_with("base_")
                    || *n == "gripper_width"
                    || *i >= offsets
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// The indices of every feature but the velocities (the joints' `qd<i>`, the base's
    /// `base_v` and `base_w`): what the built-in MLP monitors read. A robot held still, as
    /// robot-gated DAgger holds it while it waits for help, then reads as the same pose in
    /// motion; with the velocities a value monitor read zero speed, rare in training, as
    /// safety (and `bench monitor`'s held-out false alarms were higher with them).
    pub fn without_velocities(&self) -> Vec<usize> {
        self.names
            .iter()
            .enumerate()
            .filter(|(_, n)| !(n.starts_with("qd") || *n == "base_v" || *n == "base_w"))
            .map(|(i, _)| i)
            .collect()
    }

    /// The indices of the features `names` (empty: all, in order); an error names one that is
    /// not a feature.
    pub fn indices_of(&self, names: &[String]) -> Result<Vec<usize>, String> {
        if names.is_empty() {
            return Ok((0..self.width()).collect());
        }
        names
            .iter()
            .map(|name| {
                self.names.iter().position(|n| n == name).ok_or_else(|| {
                    format!("its MLP reads `{name}`, which is not one of its features")
                })
            })
            .collect()
    }

    /// Whether every mean and standard deviation is finite, the lists match the names and
    /// the source says whether objects follow.
    pub fn is_consistent(&self) -> bool {
        let source = if self.objects.is_empty() {
            SOURCE_OBS
        } else {
            SOURCE_OBS_OBJECTS
        };
        self.source == source
            && (self.yaw_symmetry.is_empty() || self.yaw_symmetry.len() == self.objects.len())
            && self.yaw_symmetry.iter().all(|&n| n <= MAX_YAW_SYMMETRY)
            && self.width() >= self.objects_width()
            && self.mean.len() == self.width()
            && self.std.len() == self.width()
            && self.mean.iter().all(|v| v.is_finite())
            && self.std.iter().all(|v| v.is_finite() && *v > 0.0)
    }

    /// [`Self::is_consistent`] as a manifest loader says it: the reason a manifest's
    /// features are refused (monitors' and policies' alike).
    pub fn check_consistent(&self) -> Result<(), String> {
        if self.is_consistent() {
            Ok(())
        } else {
            Err("its features' mean and std do not match their names, or are not finite".into())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_sim::Rotation;

    /// The specification of built-in-arm lift `states` with the cube read at `yaw_symmetry`.
    fn fit_cube(states: &[Vec<f32>], yaw_symmetry: &[u32]) -> FeatureSpec {
        let objects = ["cube".to_string()];
        let states = states.iter().map(Vec::as_slice);
        FeatureSpec::fit(states, "arm7", "lift", &objects, yaw_symmetry).expect("fit")
    }

    #[test]
    fn names_follow_the_layout_of_fixed_and_mobile_robots() {
        let arm = obs_names(2 * 9 + 8);
        assert_eq!(arm.len(), 26);
        assert_eq!(arm[9], "qd0");
        assert_eq!(arm[25], "gripper_width");
        let mobile = obs_names(2 * 11 + 8 + 5);
        assert_eq!(mobile.len(), 35);
        assert_eq!(mobile[34], "base_w");
        assert_eq!(mobile[22], "tcp_x");
    }

    #[test]
    fn objects_follow_the_state_as_offsets_from_the_tool() {
        let mut obs = vec![0.0; 2 * 9 + 8];
        obs[18..21].copy_from_slice(&[0.5, 0.25, 1.0]);
        let cube = ObjectPose {
            position: [1.0, 0.0, 1.5],
            yaw: 0.0,
        };
        let state = task_state(&obs, &[cube], &[]);
        assert_eq!(state.len(), 29);
        assert_eq!(state[26..], [0.5, -0.25, 0.5]);
        let spec = fit_cube(&[state.clone(), state], &[]);
        assert_eq!(spec.names[26..], ["cube_dx", "cube_dy", "cube_dz"]);
        assert_eq!(spec.source, SOURCE_OBS_OBJECTS);
        assert!(spec.is_consistent());
        assert!(spec.task_space().ends_with(&[26, 27, 28]));
        assert_eq!(spec.object_offsets(), [26, 27, 28]);
    }

    #[test]
    fn a_cube_reads_the_same_from_whichever_pair_of_faces_the_tool_meets() {
        let mut obs = vec![0.0; 2 * 9 + 8];
        // The tool pointing down (half a turn about x), turned 10° about the vertical.
        let tool = Rotation::from_rotation_z(10f32.to_radians())
            * Rotation::from_rotation_x(std::f32::consts::PI);
        obs[21..25].copy_from_slice(&[tool.x, tool.y, tool.z, tool.w]);
        let cube = |degrees: f32| {
            let r = Rotation::from_rotation_z(degrees.to_radians());
            ObjectPose::new([0.5, 0.0, 0.0], [r.x, r.y, r.z, r.w])
        };
        let state = |degrees| task_state(&obs, &[cube(degrees)], &[4]);
        assert_eq!(state(0.0).len(), 31);
        // 30° from the tool's heading reads as a turn of 4 × 30° = 120°.
        let [sin, cos] = [state(40.0)[29], state(40.0)[30]];
        assert!((sin - 120f32.to_radians().sin()).abs() < 1e-4, "{sin}");
        assert!((cos - 120f32.to_radians().cos()).abs() < 1e-4, "{cos}");
        // A quarter turn more shows the same faces: the same features.
        for (a, b) in state(40.0)[29..].iter().zip(&state(130.0)[29..]) {
            assert!((a - b).abs() < 1e-4, "{a} against {b}");
        }
        // Lined up with the tool, the fingers are across two faces.
        assert!((state(10.0)[30] - 1.0).abs() < 1e-5);
        let spec = fit_cube(&[state(0.0), state(40.0)], &[4]);
        assert_eq!(
            spec.names[26..],
            [
                "cube_dx",
                "cube_dy",
                "cube_dz",
                "cube_yaw_sin",
                "cube_yaw_cos"
            ]
        );
        assert_eq!(spec.objects_width(), 5);
        assert_eq!(spec.object_offsets(), [26, 27, 28]);
        assert!(spec.is_consistent());
        assert_eq!(spec.state(&obs, &[cube(40.0)]), state(40.0));
        // A file naming a symmetry for another number of objects, or an absurd one, is
        // refused.
        for wrong in [vec![4, 4], vec![MAX_YAW_SYMMETRY + 1]] {
            let spec = FeatureSpec {
                yaw_symmetry: wrong.clone(),
                ..spec.clone()
            };
            assert!(!spec.is_consistent(), "{wrong:?}");
        }
    }

    #[test]
    fn features_are_standardised_and_constants_kept_finite() {
        let states: Vec<Vec<f32>> = (0..10)
            .map(|i| {
                let mut s = vec![1.0; 26];
                s[0] = i as f32;
                s
            })
            .collect();
        let spec = FeatureSpec::fit(states.iter().map(Vec::as_slice), "arm7", "lift", &[], &[])
            .expect("fit");
        assert!(spec.is_consistent());
        assert!((spec.mean[0] - 4.5).abs() < 1e-5);
        assert_eq!(spec.std[1], 1.0, "a constant feature keeps a std of 1");
        let z = spec.normalise(&states[9]);
        assert!((z[0] - 4.5 / spec.std[0]).abs() < 1e-4);
        assert_eq!(z[1], 0.0);
        assert!(spec.check("arm7", "lift", 26).is_ok());
        let error = spec.check("panda", "lift", 26).expect_err("another robot");
        assert!(error.contains("arm7") && error.contains("panda"), "{error}");
        assert!(spec.check("arm7", "lift", 30).is_err());
        assert_eq!(spec.task_space().len(), 8);
    }
}
