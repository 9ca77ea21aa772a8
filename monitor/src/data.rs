//! Recorded episodes as the monitors read them: every step's state and driver, the derived
//! step classes, the outcome and the first detected failure, loaded through the episode
//! reader only (no simulation), two files at a time.

use std::path::{Path, PathBuf};

use foxglove::messages::FrameTransforms;
use tandem_episode::schema::topic;
use tandem_sim::task::TaskKind;

use crate::MonitorError;
use crate::features::{ObjectPose, task_state};

use tandem_episode::labels::{StepDriver, derive};
use tandem_episode::{
    EpisodeFile, EpisodeInfo, EventKind, Outcome, ReadError, Step, StepClass, Termination,
};

/// One recorded episode, as the monitors need it.
#[derive(Clone, Debug)]
pub struct EpisodeData {
    /// The file.
    pub path: PathBuf,
    /// Its `episode` record.
    pub info: EpisodeInfo,
    /// Its current label.
    pub outcome: Outcome,
    /// Every step, in order.
    pub steps: Vec<Step>,
    /// The class of every step (from `/episode/labels`, or derived now with the default rule
    /// for files written before labels were).
    pub classes: Vec<StepClass>,
    /// The step at which the task first detected a failure, if it did.
    pub first_failure: Option<u32>,
    /// The steps at which the human took over (rising edges of `intervention`).
    pub takeovers: Vec<u32>,
    /// The labels' pre-intervention window (steps), which [`Self::training_classes`] also
    /// uses before a VBT episode's deliberate failure.
    pub label_window: usize,
    /// The task's objects found in `/tf` at every step (none for an unknown task, or a file
    /// without them).
    pub objects: Vec<String>,
    /// The task's yaw symmetry of each of those objects (`TaskKind::object_yaw_symmetry`):
    /// what a policy fitted now reads of their headings (monitors read their offsets only).
    pub yaw_symmetry: Vec<u32>,
    /// Every step's poses of those objects (none when there are none).
    pub poses: Vec<Vec<ObjectPose>>,
}

impl EpisodeData {
    /// Reads one episode file.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let file = EpisodeFile::open(path)?;
        let steps = file.steps()?;
        let stored = file.labels()?;
        let rule = file.labels_rule.map(|(rule, _)| rule).unwrap_or_default();
        let classes = if stored.len() == steps.len() {
            stored.into_iter().map(|l| l.class).collect()
        } else {
            let drivers: Vec<StepDriver> = steps.iter().map(StepDriver::of).collect();
            derive(&file.info.protocol, &drivers, file.outcome.success, rule)
        };
        let first_failure = file
            .events()?
            .iter()
            .find(|e| e.kind == EventKind::Failure && !e.message.starts_with("far miss"))
            .map(|e| e.step);
        let objects = object_track(&file, steps.len())?;
        let takeovers = steps
            .iter()
            .enumerate()
            .filter(|(i, s)| s.intervention && (*i == 0 || !steps[i - 1].intervention))
            .map(|(_, s)| s.step)
            .collect();
        Ok(Self {
            path: path.to_path_buf(),
            info: file.info,
            outcome: file.outcome,
            steps,
            classes,
            first_failure,
            takeovers,
            label_window: rule.pre_intervention_steps as usize,
            objects: objects.names,
            yaw_symmetry: objects.yaw_symmetry,
            poses: objects.poses,
        })
    }

    /// Every step's input for a model that reads `objects` with `yaw_symmetry` (see
    /// [`crate::features::FeatureSpec`]): `obs_state` alone when it reads none, else with
    /// this episode's objects; an error naming the file when the episode does not have them.
    pub fn states_for(
        &self,
        objects: &[String],
        yaw_symmetry: &[u32],
    ) -> Result<Vec<Vec<f32>>, MonitorError> {
        if objects.is_empty() {
            return Ok(self.steps.iter().map(|s| s.obs_state.clone()).collect());
        }
        if objects != self.objects {
            return Err(MonitorError::NoData(format!(
                "{}: the model reads the objects {objects:?} from /tf, the episode has {:?}",
                self.path.display(),
                self.objects
            )));
        }
        Ok(self
            .steps
            .iter()
            .zip(&self.poses)
            .map(|(step, poses)| task_state(&step.obs_state, poses, yaw_symmetry))
            .collect())
    }

    /// The stretches to learn outcomes from, in order: the whole episode with its label;
    /// but a VBT episode's deliberate failure (from the start to the failure the task
    /// detected) is a failure of its own, and so is the policy's drive up to each takeover
    /// in the correction protocols (the human judged it failing, as Sirius's labels do), each
    /// followed by the rest. The last stretch has the episode's label. Nothing for an episode
    /// without a success or failure label (aborted, interrupted).
    pub fn segments(&self) -> Vec<Segment> {
        let n = self.steps.len();
        let success = match self.outcome.termination {
            Termination::Success => true,
            Termination::Failure | Termination::Timeout => false,
            _ => return Vec::new(),
        };
        // Where each failed stretch ends (exclusive).
        let ends: Vec<usize> = if self.info.protocol == VBT {
            self.first_failure
                .and_then(|step| self.steps.iter().position(|s| s.step == step))
                .map(|at| at + 1)
                .into_iter()
                .collect()
        } else if PLAIN.contains(&self.info.protocol.as_str()) {
            Vec::new()
        } else {
            self.takeovers
                .iter()
                .filter_map(|&step| self.steps.iter().position(|s| s.step == step))
                .collect()
        };
        let mut segments = Vec::new();
        let mut start = 0;
        for end in ends {
            if end > start && end < n {
                segments.push(Segment {
                    start,
                    end,
                    success: false,
                });
                start = end;
            }
        }
        segments.push(Segment {
            start,
            end: n,
            success,
        });
        segments
    }

    /// The step classes a failure classifier learns: the file's, and in a VBT episode the
    /// last [`VBT_FAILURE_WINDOW_S`] (or [`Self::label_window`] steps, if longer) of its
    /// deliberate failure `failure` (the file's
    /// labels already blame the end of a failed episode and the policy's steps before each
    /// takeover; VBT's steps are all the human's).
    pub fn training_classes(&self) -> Vec<StepClass> {
        let mut classes = self.classes.clone();
        if self.info.protocol != VBT {
            return classes;
        }
        let n = classes.len();
        let window = self
            .label_window
            .max((VBT_FAILURE_WINDOW_S * f64::from(self.info.control_hz)).round() as usize);
        for segment in self.segments() {
            if !segment.success && segment.end < n {
                let from = segment.end.saturating_sub(window);
                for class in &mut classes[from..segment.end] {
                    *class = StepClass::Failure;
                }
            }
        }
        classes
    }

    /// The step by which the episode had gone wrong: its first detected failure, its first
    /// takeover, or (for a failure without either) its last step; `None` for a success.
    pub fn failure_step(&self) -> Option<u32> {
        if self.outcome.success {
            return None;
        }
        let last = self.steps.last().map(|s| s.step);
        [self.first_failure, self.takeovers.first().copied()]
            .into_iter()
            .flatten()
            .min()
            .or(last)
    }
}

/// The task's objects as an episode's `/tf` holds them.
#[derive(Default)]
struct ObjectTrack {
    names: Vec<String>,
    yaw_symmetry: Vec<u32>,
    /// Every step's poses of them.
    poses: Vec<Vec<ObjectPose>>,
}

/// The task's objects that `/tf` holds at every step (none when the task is unknown or a
/// frame is missing).
fn object_track(file: &EpisodeFile, steps: usize) -> Result<ObjectTrack, ReadError> {
    let none = ObjectTrack::default;
    let Ok(task) = file.info.task.parse::<TaskKind>() else {
        return Ok(none());
    };
    let names = task.object_names();
    let frames = file.protobuf_messages::<FrameTransforms>(topic::TF)?;
    if frames.len() != steps {
        return Ok(none());
    }
    let mut poses = Vec::with_capacity(steps);
    for (_, frame) in &frames {
        let step: Option<Vec<ObjectPose>> = names
            .iter()
            .map(|name| {
                let tf = frame
                    .transforms
                    .iter()
                    .find(|t| t.child_frame_id == *name)?;
                let p = tf.translation.as_ref()?;
                let q = tf.rotation.as_ref()?;
                Some(ObjectPose::new(
                    [p.x, p.y, p.z].map(|v| v as f32),
                    [q.x, q.y, q.z, q.w].map(|v| v as f32),
                ))
            })
            .collect();
        let Some(step) = step else {
            return Ok(none());
        };
        poses.push(step);
    }
    Ok(ObjectTrack {
        names: names.iter().map(|n| n.to_string()).collect(),
        yaw_symmetry: task.object_yaw_symmetry().to_vec(),
        poses,
    })
}

/// How long before a VBT episode's detected failure its steps are `failure` for the
/// classifier (s), at least: longer than the lead a timely warning needs (1 s) plus Sirius's
/// K of P window (0.25 s at K = 5), or the classifier could only ever fire too late.
const VBT_FAILURE_WINDOW_S: f64 = 2.0;

/// The protocol whose episodes hold a deliberate failure before their outcome.
const VBT: &str = "vbt";
/// The protocols without a policy whose takeovers would end a failed stretch.
const PLAIN: [&str; 2] = ["demo", VBT];

/// A stretch of an episode's steps (`start..end`) that ends in a success or a failure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Segment {
    /// Its first step's index.
    pub start: usize,
    /// One past its last step's index.
    pub end: usize,
    /// Whether it ends in a success.
    pub success: bool,
}

/// The episode files of a dataset folder, sorted (the episode crate's, re-exported for the
/// monitors' callers).
pub use tandem_episode::episode_files;

/// Reads every episode of `files` on two threads, calling `progress` after each; a file that
/// cannot be read is an error naming it.
pub fn load(
    files: &[PathBuf],
    progress: impl Fn(usize) + Sync,
) -> Result<Vec<EpisodeData>, ReadError> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let half = files.len().div_ceil(2);
    let read_all = |part: &[PathBuf]| -> Result<Vec<EpisodeData>, ReadError> {
        part.iter()
            .map(|path| {
                let episode = EpisodeData::read(path);
                progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                episode
            })
            .collect()
    };
    let (first, second) = files.split_at(half.min(files.len()));
    let (a, b) = std::thread::scope(|scope| {
        let other = scope.spawn(|| read_all(second));
        let mine = read_all(first);
        (mine, other.join())
    });
    let mut episodes = a?;
    match b {
        Ok(rest) => episodes.extend(rest?),
        Err(panic) => std::panic::resume_unwind(panic),
    }
    Ok(episodes)
}

/// Every episode of the dataset folder `dir`, read on two threads; `progress` is told how
/// many are read. A folder that cannot be listed or holds no episode is an error naming it.
pub fn load_folder(
    dir: &Path,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Vec<EpisodeData>, MonitorError> {
    let files = episode_files(dir)
        .map_err(|e| MonitorError::NoData(format!("{}: cannot list it: {e}", dir.display())))?;
    if files.is_empty() {
        let inner = dir.join("episodes");
        let hint = if inner.is_dir() {
            format!(
                " (a `tandem dagger` round keeps them in {})",
                inner.display()
            )
        } else {
            String::new()
        };
        return Err(MonitorError::NoData(format!(
            "{}: no episodes (*.mcap){hint}",
            dir.display()
        )));
    }
    let total = files.len();
    Ok(load(&files, |done| progress(done, total))?)
}
