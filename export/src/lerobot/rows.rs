//! One episode's rows of the data table: every step as LeRobot's frame, with Tandem's extras as
//! features of their own, and the episode's statistics of each.

use tandem_command::Action;
use tandem_episode::{EpisodeFile, StepClass};

use crate::ExportError;
use crate::sirius;
use crate::stats::FeatureStats;
use crate::table::{Column, Values};

/// A data-table feature: its name, dtype and shape as `info.json` declares them, and the
/// names of its entries.
#[derive(Clone, Debug, PartialEq)]
pub struct Feature {
    /// The column's name.
    pub name: &'static str,
    /// LeRobot's dtype (`float32`, `int64`, `bool`, `string`).
    pub dtype: &'static str,
    /// Entries per row (1 for a scalar).
    pub width: usize,
    /// The entries' names (`None` for a scalar).
    pub names: Option<Vec<String>>,
}

/// The steps of one episode as columns, in the data table's order.
pub struct EpisodeRows {
    /// Rows (steps).
    pub len: usize,
    /// The columns, in [`features`]' order.
    pub columns: Vec<Column>,
    /// Each numeric feature's statistics over this episode (strings have none).
    pub stats: Vec<(&'static str, FeatureStats)>,
}

impl EpisodeRows {
    /// A row's size in the data table, roughly (for closing files near their size).
    pub fn row_bytes(&self) -> usize {
        self.columns
            .iter()
            .map(|c| 4 * c.shape.iter().product::<usize>().max(1))
            .sum()
    }
}

/// What the data table holds, for a state of `state_width` entries; the policy's and the
/// human's actions only when some episode recorded them.
pub fn features(state_width: usize, policy_action: bool, human_action: bool) -> Vec<Feature> {
    let scalar = |name, dtype| Feature {
        name,
        dtype,
        width: 1,
        names: None,
    };
    let actions = || Some(Action::NAMES.iter().map(|s| s.to_string()).collect());
    let mut features = vec![
        Feature {
            name: "observation.state",
            dtype: "float32",
            width: state_width,
            names: Some(tandem_episode::schema::obs_state_names(state_width)),
        },
        Feature {
            name: "action",
            dtype: "float32",
            width: Action::LEN,
            names: actions(),
        },
        scalar("timestamp", "float32"),
        scalar("frame_index", "int64"),
        scalar("episode_index", "int64"),
        scalar("index", "int64"),
        scalar("task_index", "int64"),
        scalar("next.reward", "float32"),
        scalar("next.done", "bool"),
        scalar("intervention", "bool"),
        scalar("action_mode", "int64"),
        scalar("intv_label", "int64"),
    ];
    if policy_action {
        features.push(Feature {
            name: "policy_action",
            dtype: "float32",
            width: Action::LEN,
            names: actions(),
        });
    }
    if human_action {
        features.push(Feature {
            name: "human_action",
            dtype: "float32",
            width: Action::LEN,
            names: actions(),
        });
    }
    features.extend([
        scalar("phase", "string"),
        scalar("step_class", "string"),
        scalar("episode_success", "bool"),
    ]);
    features
}

/// Where an episode's rows sit in the dataset.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// The episode's index in the dataset.
    pub episode_index: i64,
    /// The global index of its first row.
    pub first_index: i64,
    /// Its task's index.
    pub task_index: i64,
    /// Frames per second.
    pub fps: u32,
}

/// Reads `episode`'s steps and labels into the columns of `features`.
pub fn read(
    episode: &EpisodeFile,
    features: &[Feature],
    at: Placement,
) -> Result<EpisodeRows, ExportError> {
    let steps = episode.steps()?;
    let labels = episode.labels()?;
    let path = episode.path();
    let mismatch = |message: String| ExportError::Mismatch {
        path: path.to_path_buf(),
        message,
    };
    if steps.is_empty() {
        return Err(mismatch("the episode holds no step".to_string()));
    }
    let n = steps.len();
    let mut classes: Vec<Option<StepClass>> = vec![None; n];
    for label in &labels {
        if let Some(c) = classes.get_mut(label.step as usize) {
            *c = Some(label.class);
        }
    }
    let class = |i: usize| classes[i];
    let protocol = episode.info.protocol.as_str();
    let mut columns = Vec::with_capacity(features.len());
    let mut stats = Vec::new();
    for feature in features {
        let values = match feature.name {
            "observation.state" | "action" | "policy_action" | "human_action" => {
                let mut v = Vec::with_capacity(n * feature.width);
                for (i, s) in steps.iter().enumerate() {
                    let row: Option<&Vec<f32>> = match feature.name {
                        "observation.state" => Some(&s.obs_state),
                        "action" => Some(&s.action),
                        "policy_action" => s.policy_action.as_ref(),
                        _ => s.human_action.as_ref(),
                    };
                    match row {
                        Some(r) if r.len() == feature.width => v.extend_from_slice(r),
                        Some(r) => {
                            return Err(mismatch(format!(
                                "step {i}: `{}` has {} entries where the dataset has {}",
                                feature.name,
                                r.len(),
                                feature.width
                            )));
                        }
                        None => v.extend(std::iter::repeat_n(f32::NAN, feature.width)),
                    }
                }
                Values::F32(v)
            }
            "timestamp" => Values::F32(
                (0..n)
                    .map(|i| (i as f64 / f64::from(at.fps)) as f32)
                    .collect(),
            ),
            "frame_index" => Values::I64((0..n as i64).collect()),
            "episode_index" => Values::I64(vec![at.episode_index; n]),
            "index" => Values::I64((at.first_index..at.first_index + n as i64).collect()),
            "task_index" => Values::I64(vec![at.task_index; n]),
            "next.reward" => Values::F32(steps.iter().map(|s| s.reward).collect()),
            "next.done" => Values::Bool(steps.iter().map(|s| s.done).collect()),
            "intervention" => Values::Bool(steps.iter().map(|s| s.intervention).collect()),
            "action_mode" => Values::I64(
                steps
                    .iter()
                    .map(|s| sirius::action_mode(protocol, s))
                    .collect(),
            ),
            "intv_label" => Values::I64(
                steps
                    .iter()
                    .enumerate()
                    .map(|(i, s)| sirius::intervention_label(protocol, s, class(i)))
                    .collect(),
            ),
            "phase" => Values::Str(steps.iter().map(|s| s.phase.clone()).collect()),
            "step_class" => Values::Str(
                (0..n)
                    .map(|i| class(i).map_or("", class_name).to_string())
                    .collect(),
            ),
            "episode_success" => Values::Bool(vec![episode.outcome.success; n]),
            other => return Err(mismatch(format!("no column `{other}` is known"))),
        };
        if let Some(s) = numeric(&values).map(|v| FeatureStats::of_vectors(&v, feature.width)) {
            stats.push((feature.name, s));
        }
        columns.push(if feature.width == 1 && feature.names.is_none() {
            Column::scalar(feature.name, values)
        } else {
            Column::list(feature.name, &[feature.width], values)
        });
    }
    Ok(EpisodeRows {
        len: n,
        columns,
        stats,
    })
}

/// The values as floats for their statistics (`None` for strings).
pub(crate) fn numeric(values: &Values) -> Option<Vec<f32>> {
    match values {
        Values::F32(v) => Some(v.clone()),
        Values::F64(v) => Some(v.iter().map(|x| *x as f32).collect()),
        Values::I64(v) => Some(v.iter().map(|x| *x as f32).collect()),
        Values::Bool(v) => Some(v.iter().map(|x| f32::from(u8::from(*x))).collect()),
        Values::Str(_) => None,
    }
}

/// A class as the labels name it.
fn class_name(class: StepClass) -> &'static str {
    match class {
        StepClass::Normal => "normal",
        StepClass::Intervention => "intervention",
        StepClass::Failure => "failure",
    }
}
