//! A dataset folder: its episodes listed from their summaries and metadata only (fast enough
//! for 10,000 episodes), and its own description file.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::reader::{EpisodeFile, ReadError, not_a_file};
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
        // A FIFO or a device under that name would block the read for ever.
        match super::reader::not_a_file(&path) {
            Ok(Some(kind)) => return Err(error(format!("not a regular file ({kind})"))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            _ => {}
        }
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
                cause: source,
            }
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| WriteError::Io {
            path: path.clone(),
            action: "writing the dataset description",
            cause: std::io::Error::other(e),
        })?;
        fs::write(&temp, text).map_err(io("writing the dataset description"))?;
        fs::rename(&temp, &path).map_err(io("renaming the dataset description into place"))
    }
}

/// A `dataset.json` that cannot be read.
#[derive(Clone, Debug, thiserror::Error)]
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
    /// Robot name, from the `episode` record.
    pub robot: String,
    /// When recording started (ns since the Unix epoch), from the `episode` record.
    pub start_time_ns: u64,
    /// Protocol name, from the `episode` record.
    pub protocol: String,
    /// The collection round (DAgger rounds; 0 for demos).
    pub round: u32,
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
    /// Whether the last determinism check written into the file passed (`None`: unchecked).
    pub replay_passed: Option<bool>,
    /// Where a rewound take branched off its parent, from the `episode` record.
    pub branch: Option<crate::schema::Branch>,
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
            robot: file.info.robot.clone(),
            start_time_ns: file.info.start_time_ns,
            protocol: file.info.protocol.clone(),
            round: file.info.round,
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
            replay_passed: file.replay_check.as_ref().map(|c| c.passed),
            branch: file.info.branch.clone(),
        }
    }
}

/// A file of the folder that is not a readable episode.
#[derive(Debug)]
pub enum ListingProblem {
    /// A finished file that cannot be read.
    Unreadable(ReadError),
    /// A recording left unfinished (`tandem episode recover` repairs it).
    Unfinished(PathBuf),
    /// A recording in progress: another process holds its lock (never touched).
    Recording {
        /// The process holding it, where the system says (Linux's `/proc/locks`).
        pid: Option<u32>,
    },
    /// Not a regular file under an episode's name (a FIFO, a folder, a dangling link):
    /// skipped without being opened.
    NotAFile(String),
}

/// A row's file: what its name is, and where it leads when it is a link.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RowFile {
    /// The name in the folder.
    pub path: PathBuf,
    /// The file a link resolves to (`None`: not a link).
    pub link_target: Option<PathBuf>,
}

/// Every episode of a folder, sorted by file name; problems are rows of their own.
#[derive(Debug)]
pub struct Listing {
    /// Each file's path with its row, or why it is not a readable episode.
    pub rows: Vec<(PathBuf, Result<EpisodeRow, ListingProblem>)>,
    /// Where each row's file leads, in the order of `rows`.
    pub files: Vec<RowFile>,
    /// The folder's `dataset.json`: absent, read, or why it cannot be read (the episodes are
    /// listed anyway).
    pub description: Result<Option<DatasetDescription>, DescriptionError>,
    /// Episode ids that more than one file carries (copies under other names).
    pub duplicate_ids: BTreeSet<String>,
    /// Whether each row's file was verified chunk by chunk (`None`: not checked; in the
    /// order of `rows`).
    pub verified: Vec<Option<Result<(), String>>>,
}

impl Listing {
    /// Reads `dir`: each `.mcap` through its summary and metadata (links are followed);
    /// unfinished `.part` files as being recorded (locked) or as waiting for recovery; other
    /// kinds of file under an episode's name as problems, never opened.
    pub fn read(dir: &Path) -> Result<Self, WriteError> {
        let entries = fs::read_dir(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            action: "listing the folder",
            cause: source,
        })?;
        let mut paths: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
                name.ends_with(&format!(".{EPISODE_EXTENSION}"))
                    || name.ends_with(&format!(".{PART_EXTENSION}"))
            })
            .collect();
        paths.sort();
        let mut rows = Vec::with_capacity(paths.len());
        let mut files = Vec::with_capacity(paths.len());
        for path in paths {
            let link_target = fs::symlink_metadata(&path)
                .is_ok_and(|m| m.file_type().is_symlink())
                .then(|| fs::read_link(&path).unwrap_or_default());
            let row = match not_a_file(&path) {
                Err(e) => Err(ListingProblem::NotAFile(match &link_target {
                    Some(target) => format!(
                        "a link to {} that cannot be followed ({e})",
                        target.display()
                    ),
                    None => e.to_string(),
                })),
                Ok(Some(kind)) => Err(ListingProblem::NotAFile(format!(
                    "{kind}, not an episode file"
                ))),
                Ok(None) if path.extension().is_some_and(|e| e == "part") => {
                    Err(match lock_holder(&path) {
                        LockState::Held(pid) => ListingProblem::Recording { pid },
                        LockState::Free => ListingProblem::Unfinished(path.clone()),
                    })
                }
                Ok(None) => EpisodeFile::open(&path)
                    .map(|f| EpisodeRow::from_file(&f))
                    .map_err(ListingProblem::Unreadable),
            };
            files.push(RowFile {
                path: path.clone(),
                link_target,
            });
            rows.push((path, row));
        }
        let mut seen = BTreeSet::new();
        let mut duplicate_ids = BTreeSet::new();
        for (_, row) in &rows {
            if let Ok(row) = row
                && !seen.insert(row.episode_id.clone())
            {
                duplicate_ids.insert(row.episode_id.clone());
            }
        }
        let verified = vec![None; rows.len()];
        Ok(Self {
            rows,
            files,
            description: DatasetDescription::read(dir),
            duplicate_ids,
            verified,
        })
    }

    /// Checks every readable episode chunk by chunk (each chunk's CRC and the data section's),
    /// calling `progress` after each file; the results are in `verified`.
    pub fn verify(&mut self, mut progress: impl FnMut(usize, usize)) {
        let total = self.rows.len();
        for (i, (path, row)) in self.rows.iter().enumerate() {
            if row.is_ok() {
                self.verified[i] = Some(EpisodeFile::verify(path).map_err(|e| e.to_string()));
            }
            progress(i + 1, total);
        }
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

/// The finished episode files directly in a dataset folder, sorted by name (not its
/// `.trash/`, not unfinished parts).
pub fn episode_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = fs::read_dir(dir)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == EPISODE_EXTENSION))
        .collect();
    files.sort();
    Ok(files)
}

/// Whether another process holds a file's advisory lock (a recorder writing it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LockState {
    /// No one holds it.
    Free,
    /// Held, by this process id when the system says.
    Held(Option<u32>),
}

/// Who holds `path`'s lock, read from `/proc/locks` on Linux without taking the lock (taking
/// it, even for a moment, could make a recorder starting at that instant fail).
pub fn lock_holder(path: &Path) -> LockState {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::MetadataExt;
        let (Ok(meta), Ok(locks)) = (fs::metadata(path), fs::read_to_string("/proc/locks")) else {
            return LockState::Free;
        };
        let inode = meta.ino().to_string();
        // `1: FLOCK  ADVISORY  WRITE 4019 fd:00:1441890 0 EOF`
        for line in locks.lines() {
            let fields: Vec<&str> = line.split_whitespace().collect();
            if fields.get(1) == Some(&"FLOCK")
                && let (Some(pid), Some(file)) = (fields.get(4), fields.get(5))
                && file.rsplit(':').next() == Some(inode.as_str())
            {
                return LockState::Held(pid.parse().ok());
            }
        }
        LockState::Free
    }
    #[cfg(not(target_os = "linux"))]
    {
        match fs::File::open(path).map(|f| f.try_lock()) {
            Ok(Err(fs::TryLockError::WouldBlock)) => LockState::Held(None),
            _ => LockState::Free,
        }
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
