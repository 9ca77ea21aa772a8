//! Recorded episodes as the monitors read them: every step's state and driver, the derived
//! step classes, the outcome and the first detected failure, loaded through the episode
//! reader only (no simulation), two files at a time.

use std::path::{Path, PathBuf};

use tandem_episode::labels::{LabelRule, StepDriver, derive};
use tandem_episode::{
    EPISODE_EXTENSION, EpisodeFile, EpisodeInfo, EventKind, Outcome, ReadError, Step, StepClass,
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
}

impl EpisodeData {
    /// Reads one episode file.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let file = EpisodeFile::open(path)?;
        let steps = file.steps()?;
        let stored = file.labels()?;
        let classes = if stored.len() == steps.len() {
            stored.into_iter().map(|l| l.class).collect()
        } else {
            let drivers: Vec<StepDriver> = steps.iter().map(StepDriver::of).collect();
            derive(
                &file.info.protocol,
                &drivers,
                file.outcome.success,
                LabelRule::default(),
            )
        };
        let first_failure = file
            .events()?
            .iter()
            .find(|e| e.kind == EventKind::Failure && !e.message.starts_with("far miss"))
            .map(|e| e.step);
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
        })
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

/// The episode files of a dataset folder, sorted.
pub fn episode_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == EPISODE_EXTENSION))
        .collect();
    files.sort();
    Ok(files)
}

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
