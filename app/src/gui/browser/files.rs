//! The browser's file work, off the UI thread: reading the folder (the listing and the
//! trash), relabelling, discarding to the trash, restoring, the determinism check and an
//! episode's earlier labels. The window only asks for a [`FileTask`] and shows what it
//! [`FileDone`]s; a relabel of a 1 GB episode rewrites the file without stalling a frame.

use std::path::{Path, PathBuf};

use tandem_episode::{EpisodeFile, LabelEdit, Listing, Outcome, relabel, trash};
use tandem_session::verify::check_and_record;

/// What the operator asked to be done to a file.
#[derive(Clone, Debug, PartialEq)]
pub enum FileTask {
    /// A new revision of the episode's outcome (the old one kept).
    Relabel(PathBuf, LabelEdit),
    /// The episode moved to the dataset's `.trash/`.
    Discard(PathBuf),
    /// A trashed file put back where it was.
    Restore(PathBuf),
    /// The episode replayed from its seed and compared, the verdict written into it.
    Verify(PathBuf),
}

/// What a [`FileTask`] did.
#[derive(Debug)]
pub struct FileDone {
    /// What to tell the operator.
    pub message: String,
    /// Whether it reports a failure (the task's, or the file's: a replay that does not match).
    pub error: bool,
    /// A file discarded: where it went in the trash, and where it was (for Undo).
    pub discarded: Option<(PathBuf, PathBuf)>,
    /// A trashed file restored (it leaves the undo list).
    pub restored: Option<PathBuf>,
}

impl FileDone {
    fn said(error: bool, message: String) -> Self {
        Self {
            message,
            error,
            discarded: None,
            restored: None,
        }
    }
}

/// Does `task` (on the browser's file thread).
pub fn run(task: FileTask) -> FileDone {
    match task {
        FileTask::Relabel(path, edit) => match relabel(&path, &edit) {
            Ok(outcome) => FileDone::said(
                false,
                format!(
                    "relabelled {}: {} (revision {})",
                    file_name(&path),
                    outcome.termination.name(),
                    outcome.revision
                ),
            ),
            Err(e) => FileDone::said(true, format!("{}: {e}", path.display())),
        },
        FileTask::Discard(path) => match trash::discard(&path) {
            Ok(trashed) => FileDone {
                discarded: Some((trashed, path.clone())),
                ..FileDone::said(false, format!("{} moved to the trash", file_name(&path)))
            },
            Err(e) => FileDone::said(true, e.to_string()),
        },
        FileTask::Restore(trashed) => match trash::restore(&trashed) {
            Ok(path) => FileDone {
                restored: Some(trashed),
                ..FileDone::said(false, format!("{} restored", file_name(&path)))
            },
            Err(e) => FileDone::said(true, e.to_string()),
        },
        FileTask::Verify(path) => match check_and_record(&path) {
            Ok(c) => FileDone::said(
                !c.passed,
                format!(
                    "replay {}: {} steps, max error {:.3} mm / {:.3} mrad",
                    if c.passed {
                        "matches"
                    } else {
                        "DOES NOT match"
                    },
                    c.steps,
                    c.max_position_error_m * 1000.0,
                    c.max_angle_error_rad * 1000.0
                ),
            ),
            Err(e) => FileDone::said(true, e.to_string()),
        },
    }
}

/// A file in the dataset's trash, as the trash view lists it.
pub struct TrashedFile {
    /// Where it is in the trash.
    pub path: PathBuf,
    /// Protocol, outcome and robot, or why they cannot be read.
    pub summary: String,
}

/// What one read of the folder gives: the listing and the trash.
pub type FolderRead = (Listing, Vec<TrashedFile>);

/// Reads the folder's listing and its trash, each trashed file summarised from its metadata.
pub fn read_folder(dir: &Path) -> Result<FolderRead, String> {
    let listing = Listing::read(dir).map_err(|e| e.to_string())?;
    let trash = trash::trashed(dir)
        .into_iter()
        .map(|path| {
            let summary = EpisodeFile::open(&path)
                .map(|f| {
                    format!(
                        "{} · {} · {}",
                        f.info.protocol,
                        f.outcome.termination.name(),
                        f.info.robot
                    )
                })
                .unwrap_or_else(|_| "unfinished or unreadable (restored, it is recovered)".into());
            TrashedFile { path, summary }
        })
        .collect();
    Ok((listing, trash))
}

/// The earlier labels of the episode at `path` (none if it cannot be read now).
pub fn revisions(path: &Path) -> Vec<Outcome> {
    EpisodeFile::open(path)
        .map(|f| f.revisions)
        .unwrap_or_default()
}

/// A file's name, for messages.
pub fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}
