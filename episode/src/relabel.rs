//! Changing a finished episode's labels: a new `outcome` (with the previous one kept as a
//! `label_revision`), or `/episode/labels` derived again with another rule. The file is
//! rewritten next to itself, synced and renamed over the old one, so a crash at any moment
//! leaves either the old or the new file whole.

use std::fs;
use std::path::Path;

use mcap::records::Metadata;

use super::labels::LabelRule;
use super::lock::{EpisodeLock, LOCK_WAIT};
use super::reader::{EpisodeFile, ReadError, ReadProblem, not_a_file};
use super::rewrite::{self, CopyError, Labelling, Tolerance};
use super::schema::{Outcome, ReplayCheck, Termination, record};
use super::writer::{WriteError, sync_parent};

/// Extension of the temporary file a relabel writes.
pub(crate) const RELABEL_EXTENSION: &str = "mcap.relabel";

/// The fields a relabel may change; `None` keeps the current value.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LabelEdit {
    /// The new outcome.
    pub success: Option<bool>,
    /// The new termination.
    pub termination: Option<Termination>,
    /// `Some("")` clears the failure reason.
    pub failure_reason: Option<String>,
    /// Who made the change (required).
    pub labeler: String,
}

/// Why a relabel failed (the file is unchanged).
#[derive(Debug, thiserror::Error)]
pub enum RelabelError {
    /// The episode cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The episode cannot be copied into the relabelled file.
    #[error(transparent)]
    Copy(#[from] CopyError),
    /// A file cannot be opened, locked, written or renamed into place.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The edit names no labeler.
    #[error("a relabel needs the labeler's name")]
    NoLabeler,
    /// The edit's outcome and termination contradict each other (a success ends in
    /// `success`, anything else is not one).
    #[error("outcome {} with termination {}: a success terminates in success, and only a success does", if *success { "success" } else { "failure" }, termination.name())]
    Contradiction {
        /// The outcome asked for.
        success: bool,
        /// The termination asked for.
        termination: Termination,
    },
    /// Another change to the episode (a relabel, a replay check's record, a discard) held
    /// its lock longer than a relabel waits.
    #[error("{}: another change to it (a relabel, a replay check) held it for over {} s; try again", path.display(), LOCK_WAIT.as_secs())]
    InUse {
        /// The episode file.
        path: std::path::PathBuf,
    },
    /// The episode is a link to a file in another folder: rewriting it there would change
    /// another dataset behind the user's back.
    #[error("{}: a link to {}, outside this dataset's folder; relabel it in its own dataset, or copy it here", link.display(), target.display())]
    OutsideDataset {
        /// The link given.
        link: std::path::PathBuf,
        /// The file it points to.
        target: std::path::PathBuf,
    },
}

/// Applies `edit` to the episode at `path` and returns the new outcome. The derived step
/// labels follow the new outcome (a failure's last steps are `failure`), as a new revision.
pub fn relabel(path: &Path, edit: &LabelEdit) -> Result<Outcome, RelabelError> {
    if edit.labeler.trim().is_empty() {
        return Err(RelabelError::NoLabeler);
    }
    if let (Some(success), Some(termination)) = (edit.success, edit.termination)
        && success != (termination == Termination::Success)
    {
        return Err(RelabelError::Contradiction {
            success,
            termination,
        });
    }
    rewrite_in_place(path, true, |episode| {
        let current = episode.outcome.clone();
        // One of the two given: the other follows it (a failure keeps how it ended unless
        // that was a success).
        let (success, termination) = match (edit.success, edit.termination) {
            (Some(success), Some(termination)) => (success, termination),
            (Some(true), None) => (true, Termination::Success),
            (Some(false), None) if current.termination == Termination::Success => {
                (false, Termination::Failure)
            }
            (Some(false), None) => (false, current.termination),
            (None, Some(termination)) => (termination == Termination::Success, termination),
            (None, None) => (current.success, current.termination),
        };
        let next = Outcome {
            success,
            termination,
            failure_reason: edit
                .failure_reason
                .clone()
                .unwrap_or_else(|| current.failure_reason.clone()),
            labeler: edit.labeler.clone(),
            revision: current.revision.saturating_add(1),
            ..current.clone()
        };
        let mut labels: Vec<Metadata> = episode
            .revisions
            .iter()
            .chain(std::iter::once(&current))
            .map(|old| Metadata {
                name: record::LABEL_REVISION.into(),
                metadata: old.to_metadata(),
            })
            .collect();
        labels.push(Metadata {
            name: record::OUTCOME.into(),
            metadata: next.to_metadata(),
        });
        let rule = episode
            .labels_rule
            .map(|(rule, _)| rule)
            .unwrap_or_default();
        (labels, rule, next)
    })
}

/// Derives the episode's `/episode/labels` again under `rule` (a new revision of its
/// `labels` record); the outcome and its revisions are unchanged. Returns the outcome.
pub fn derive_labels(path: &Path, rule: LabelRule) -> Result<Outcome, RelabelError> {
    rewrite_in_place(path, true, |episode| {
        (
            current_label_records(episode),
            rule,
            episode.outcome.clone(),
        )
    })
}

/// Writes a determinism check's result into the episode (a `replay_check` record after any
/// earlier one; labels and outcome unchanged). Returns the outcome.
pub fn record_replay_check(path: &Path, check: &ReplayCheck) -> Result<Outcome, RelabelError> {
    rewrite_in_place(path, false, |episode| {
        let mut records = current_label_records(episode);
        records.push(Metadata {
            name: record::REPLAY_CHECK.into(),
            metadata: check.to_metadata(),
        });
        let rule = episode
            .labels_rule
            .map(|(rule, _)| rule)
            .unwrap_or_default();
        (records, rule, episode.outcome.clone())
    })
}

/// The episode's label records as they are: its revisions, then its outcome.
fn current_label_records(episode: &EpisodeFile) -> Vec<Metadata> {
    episode
        .revisions
        .iter()
        .map(|old| (record::LABEL_REVISION, old))
        .chain(std::iter::once((record::OUTCOME, &episode.outcome)))
        .map(|(name, outcome)| Metadata {
            name: name.into(),
            metadata: outcome.to_metadata(),
        })
        .collect()
}

/// Rewrites the episode at `path` with the label records and label rule `edit` decides from
/// the episode as it is, under the episode's lock, and renames the result over it; the
/// labels' revision goes up when `labels_change`.
///
/// A link to a file in the same folder is followed: its target is rewritten in place and
/// the link stays a link; a link out of the folder is refused. The file's permissions (and owner, where permitted) are kept. Anything but
/// a regular file is refused before it is opened.
fn rewrite_in_place(
    link: &Path,
    labels_change: bool,
    edit: impl FnOnce(&EpisodeFile) -> (Vec<Metadata>, LabelRule, Outcome),
) -> Result<Outcome, RelabelError> {
    let io = |path: &Path, action: &'static str| {
        let path = path.to_path_buf();
        move |cause| WriteError::Io {
            path,
            action,
            cause,
        }
    };
    let path = &fs::canonicalize(link).map_err(io(link, "finding the file"))?;
    if let Some(kind) = not_a_file(path).map_err(io(path, "reading its type"))? {
        return Err(RelabelError::Read(ReadError {
            path: link.to_path_buf(),
            problem: ReadProblem::NotAFile(kind),
        }));
    }
    let folder = |p: &Path| p.parent().and_then(|d| fs::canonicalize(d).ok());
    if folder(link) != folder(path) {
        return Err(RelabelError::OutsideDataset {
            link: link.to_path_buf(),
            target: path.clone(),
        });
    }
    let kept = fs::metadata(path).map_err(io(path, "reading its permissions"))?;
    // Held until the new file has replaced the old one: one change at a time per episode.
    let Some(_lock) = EpisodeLock::acquire(path, LOCK_WAIT)? else {
        return Err(RelabelError::InUse {
            path: path.to_path_buf(),
        });
    };
    let episode = EpisodeFile::open(path)?;
    let (labels, rule, outcome) = edit(&episode);
    let labelling = Labelling {
        rule,
        // A file written before labels were gets its first; otherwise only a change to
        // the labels (not a replay check's record) is a new revision.
        revision: episode
            .labels_rule
            .map_or(1, |(_, r)| r.saturating_add(u32::from(labels_change))),
        success: outcome.success,
    };
    let temp = path.with_extension(RELABEL_EXTENSION);
    // Ours alone (we hold the lock): a temporary left by a killed relabel.
    let _ = fs::remove_file(&temp);
    let written = rewrite::copy(path, &temp, Tolerance::Strict)
        .map_err(RelabelError::from)
        .and_then(|copy| copy.finish(&labels, labelling).map_err(RelabelError::from))
        .map(|_| ());
    let written = written.and_then(|()| keep_mode_and_owner(&temp, &kept).map_err(Into::into));
    if let Err(e) = written {
        let _ = fs::remove_file(&temp);
        return Err(e);
    }
    fs::rename(&temp, path).map_err(|source| WriteError::Io {
        path: path.to_path_buf(),
        action: "replacing the episode with the relabelled copy",
        cause: source,
    })?;
    sync_parent(path)?;
    Ok(outcome)
}

/// Gives `temp` the permissions (and, where the process may, the owner) of the file it
/// replaces, so a relabel does not widen or narrow who can read an episode.
fn keep_mode_and_owner(temp: &Path, kept: &fs::Metadata) -> Result<(), WriteError> {
    fs::set_permissions(temp, kept.permissions()).map_err(|cause| WriteError::Io {
        path: temp.to_path_buf(),
        action: "keeping the file's permissions",
        cause,
    })?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        // Only root may give a file away; anyone else keeps their own ownership.
        let _ = std::os::unix::fs::chown(temp, Some(kept.uid()), Some(kept.gid()));
    }
    Ok(())
}
