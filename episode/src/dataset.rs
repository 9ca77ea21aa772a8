//! A dataset folder: its episodes listed from their summaries and metadata only (fast enough
//! for 10,000 episodes), and its own description file.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::reader::{EpisodeFile, ReadError};
use super::schema::{Termination, topic};
use super::writer::{EPISODE_EXTENSION, PART_EXTENSION, WriteError};

/// Name of the dataset description in its folder.
pub const DESCRIPTION_FILE: &str = "dataset.json";

/// What a dataset is for (`dataset.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetDescription {
    /// Name of the dataset (by default its folder's name).
    pub name: String,
    /// Task the episodes are recorded in (`lift`, `door`).
    pub task: String,
    /// Collection protocol of the episodes (`demo`, `vbt`, `hg_dagger`, `dagger_label`).
    pub protocol: String,
    /// DAgger round of the newest episodes (0 for plain demos).
    #[serde(default)]
    pub round: u32,
    /// Free-form notes about the dataset (empty by default).
    #[serde(default)]
    pub notes: String,
}

impl DatasetDescription {
    /// Reads `dir/dataset.json`, if there is one.
    pub fn read(dir: &Path) -> Result<Option<Self>, DescriptionError> {
        let path = dir.join(DESCRIPTION_FILE);
        let error = |message: String| DescriptionError {
            path: path.clone(),
            message,
        };
        match fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| error(e.to_string())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(error(e.to_string())),
        }
    }

    /// Writes `dir/dataset.json` (atomically: temporary file, then rename).
    pub fn write(&self, dir: &Path) -> Result<(), WriteError> {
        let path = dir.join(DESCRIPTION_FILE);
        let temp = dir.join(format!("{DESCRIPTION_FILE}.tmp"));
        let io = |action| {
            let path = path.clone();
            move |source| WriteError::Io {
                path,
                action,
                source,
            }
        };
        let text = serde_json::to_string_pretty(self).expect("a description always serialises");
        fs::write(&temp, text).map_err(io("writing the dataset description"))?;
        fs::rename(&temp, &path).map_err(io("renaming the dataset description into place"))
    }
}

/// A `dataset.json` that cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct DescriptionError {
    /// The `dataset.json` that could not be read.
    pub path: PathBuf,
    /// Why not (the I/O or JSON error's message).
    pub message: String,
}

/// One row of a listing.
#[derive(Clone, Debug)]
pub struct EpisodeRow {
    /// The episode's id (the file is `<episode_id>.mcap`).
    pub episode_id: String,
    /// Task name, from the `episode` record.
    pub task: String,
    /// Protocol name, from the `episode` record.
    pub protocol: String,
    /// Who drove, from the `episode` record.
    pub operator: String,
    /// Whether the current label is a success.
    pub success: bool,
    /// How the episode ended, by the current label.
    pub termination: Termination,
    /// The task's failure name, empty when none.
    pub failure_reason: String,
    /// Control steps recorded (messages on `/episode/step`).
    pub steps: u32,
    /// Simulation time covered (s).
    pub duration_s: f64,
    /// Takeovers (the outcome's `num_interventions`).
    pub interventions: u32,
    /// Size of the file (bytes).
    pub size_bytes: u64,
    /// Who set the current label (`task`, `recovery` or an operator's name).
    pub labeler: String,
    /// Label revisions before the current one.
    pub relabels: usize,
    /// Camera images stored (all cameras).
    pub images: u64,
}

impl EpisodeRow {
    fn from_file(file: &EpisodeFile) -> Self {
        let images = file
            .topics()
            .iter()
            .filter(|t| t.topic.starts_with("/camera/") && t.topic.ends_with("/image"))
            .map(|t| t.messages)
            .sum();
        let hz = file.info.control_hz.max(1) as f64;
        let steps = file.message_count(topic::STEP) as u32;
        Self {
            episode_id: file.info.episode_id.clone(),
            task: file.info.task.clone(),
            protocol: file.info.protocol.clone(),
            operator: file.info.operator.clone(),
            success: file.outcome.success,
            termination: file.outcome.termination,
            failure_reason: file.outcome.failure_reason.clone(),
            steps,
            duration_s: steps as f64 / hz,
            interventions: file.outcome.num_interventions,
            size_bytes: file.size,
            labeler: file.outcome.labeler.clone(),
            relabels: file.revisions.len(),
            images,
        }
    }
}

/// A file of the folder that is not a readable episode.
#[derive(Debug)]
pub enum ListingProblem {
    /// A finished file that cannot be read.
    Unreadable(ReadError),
    /// A recording left unfinished (recover it).
    Unfinished(PathBuf),
}

/// Every episode of a folder, sorted by file name; problems are rows of their own.
#[derive(Debug, Default)]
pub struct Listing {
    /// Each file's path with its row, or why it is not a readable episode.
    pub rows: Vec<(PathBuf, Result<EpisodeRow, ListingProblem>)>,
}

impl Listing {
    /// Reads `dir`: each `.mcap` through its summary and metadata; `.part` files are listed as
    /// unfinished.
    pub fn read(dir: &Path) -> Result<Self, WriteError> {
        let entries = fs::read_dir(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            action: "listing the folder",
            source,
        })?;
        let mut paths: Vec<PathBuf> = entries
            .flatten()
            // A FIFO or device under an episode's name must not block the listing.
            .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
            .map(|e| e.path())
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
                name.ends_with(&format!(".{EPISODE_EXTENSION}"))
                    || name.ends_with(&format!(".{PART_EXTENSION}"))
            })
            .collect();
        paths.sort();
        let rows = paths
            .into_iter()
            .map(|path| {
                let is_part = path.extension().is_some_and(|e| e == "part");
                let row = if is_part {
                    Err(ListingProblem::Unfinished(path.clone()))
                } else {
                    EpisodeFile::open(&path)
                        .map(|f| EpisodeRow::from_file(&f))
                        .map_err(ListingProblem::Unreadable)
                };
                (path, row)
            })
            .collect();
        Ok(Self { rows })
    }

    /// The readable episodes.
    pub fn episodes(&self) -> impl Iterator<Item = &EpisodeRow> {
        self.rows.iter().filter_map(|(_, r)| r.as_ref().ok())
    }

    /// Totals over the readable episodes.
    pub fn totals(&self) -> ListingTotals {
        let mut t = ListingTotals::default();
        for row in self.episodes() {
            t.episodes += 1;
            t.successes += row.success as usize;
            t.steps += row.steps as u64;
            t.duration_s += row.duration_s;
            t.interventions += row.interventions as u64;
            t.size_bytes += row.size_bytes;
        }
        t.problems = self.rows.len() - t.episodes;
        t
    }
}

/// Sums over a listing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ListingTotals {
    /// Readable episodes.
    pub episodes: usize,
    /// Readable episodes labelled a success.
    pub successes: usize,
    /// Control steps over the readable episodes.
    pub steps: u64,
    /// Simulation time covered by the readable episodes (s).
    pub duration_s: f64,
    /// Takeovers over the readable episodes.
    pub interventions: u64,
    /// Total size of the readable episode files (bytes).
    pub size_bytes: u64,
    /// Rows that are errors or unfinished recordings.
    pub problems: usize,
}
