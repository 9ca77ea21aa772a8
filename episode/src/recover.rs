//! Crash recovery: a `<id>.mcap.part` left by a crash, a kill or a write error becomes a valid,
//! indexed `<id>.mcap` holding every complete chunk, its metadata and attachments, labelled
//! `termination=interrupted`.
//!
//! The part file is removed only after the repaired file is synced and linked into place, so
//! there is always one whole copy on disk. A part that a recorder (or another recovery) still
//! holds locked is left alone. A part in which no step was recorded (a recording killed as
//! it started, a disk full at its first write, or a file that is no episode at all) can
//! never become an episode: it is moved to the dataset's `.trash/`, never deleted, and the
//! error says why.
//!
//! A finished `.mcap` that is damaged (a copy cut short, a corrupt chunk) is repaired the same
//! way into `<id>.recovered.mcap` beside it; the damaged original is kept.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::path::{Path, PathBuf};

use mcap::records::Metadata;

use super::rewrite::{self, CopyError, Labelling, Tolerance};
use super::schema::{EpisodeInfo, MetadataError, Outcome, Termination, record};
use super::writer::{
    EPISODE_EXTENSION, Label, PART_EXTENSION, WriteError, publish, sync_parent, try_lock,
};

/// Extension of the file a recovery writes before linking it into place.
const RECOVERING_EXTENSION: &str = "mcap.recovering";

/// Name of the record that keeps an earlier label that could not be read, unchanged.
const UNREADABLE_LABEL: &str = "label_unreadable";

/// What a recovery produced.
#[derive(Clone, Debug)]
pub struct Recovery {
    /// The repaired episode.
    pub path: PathBuf,
    /// Steps kept.
    pub steps: u32,
    /// Messages kept.
    pub messages: u64,
    /// What cut the part file short, if anything did (a truncated or corrupt record).
    pub damage: Option<String>,
    /// The new `outcome` record.
    pub outcome: Outcome,
}

/// Why a part file could not be recovered (it is left untouched unless it held nothing).
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The file is not an episode (its name ends in neither `.mcap.part` nor `.mcap`).
    #[error("{}: not an episode (expected a name ending in .{PART_EXTENSION} or .{EPISODE_EXTENSION})", path.display())]
    NotPart {
        /// The file given.
        path: PathBuf,
    },
    /// A finished episode that reads whole: there is nothing to repair.
    #[error("{}: a whole episode; there is nothing to recover", path.display())]
    Whole {
        /// The episode given.
        path: PathBuf,
    },
    /// Not a regular file (a FIFO, a folder): never opened, as reading it could block.
    #[error("{}: not a regular file ({kind}); only episode files are recovered", path.display())]
    NotAFile {
        /// The path given.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
    },
    /// A recorder or another recovery holds the part's lock.
    #[error("{}: still being written (another process holds it); left alone", path.display())]
    InUse {
        /// The part file.
        path: PathBuf,
    },
    /// The part and its finished episode both exist, and the part is not a known leftover.
    #[error("{}: the finished episode {} exists too; remove one of them by hand", part.display(), finished.display())]
    BothExist {
        /// The part file.
        part: PathBuf,
        /// The finished episode next to it.
        finished: PathBuf,
    },
    /// The part holds no `episode` record, so it cannot be recovered.
    #[error("{}: holds no `episode` record, so there is nothing to recover", path.display())]
    NoEpisode {
        /// The part file.
        path: PathBuf,
    },
    /// No step can be read from the part (a recording that died as it started, or a file
    /// that is no episode), so it was moved to the trash: it could never become an episode.
    #[error("{}: no step can be read from it ({why}); moved to {}", path.display(), trashed.display())]
    Empty {
        /// The part file.
        path: PathBuf,
        /// What was found instead of steps.
        why: &'static str,
        /// Where it is now.
        trashed: PathBuf,
    },
    /// Not one step can be read from a damaged finished episode: nothing to recover (the
    /// file is left as it is).
    #[error("{}: not one step can be read from it; nothing to recover (the file is left as it is)", path.display())]
    NothingToRecover {
        /// The damaged episode.
        path: PathBuf,
    },
    /// The part's `episode` record does not say what the contract requires.
    #[error("{}: its `episode` record is unusable: {problem}", path.display())]
    BadEpisode {
        /// The part file.
        path: PathBuf,
        /// What is wrong with the record.
        problem: MetadataError,
    },
    /// The part's records cannot be copied into the repaired file.
    #[error(transparent)]
    Copy(#[from] CopyError),
    /// A file cannot be opened, locked, written, linked or removed.
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Recovers one part file, or repairs a damaged finished episode into
/// `<id>.recovered.mcap` beside it.
pub fn recover(part: &Path) -> Result<Recovery, RecoverError> {
    let name = part
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let not_a_file = super::reader::not_a_file(part).map_err(|cause| WriteError::Io {
        path: part.to_path_buf(),
        action: "reading its type",
        cause,
    })?;
    if let Some(kind) = not_a_file {
        return Err(RecoverError::NotAFile {
            path: part.to_path_buf(),
            kind,
        });
    }
    let Some(id) = name.strip_suffix(&format!(".{PART_EXTENSION}")) else {
        return match name.strip_suffix(&format!(".{EPISODE_EXTENSION}")) {
            Some(id) => repair_finished(part, id),
            None => Err(RecoverError::NotPart {
                path: part.to_path_buf(),
            }),
        };
    };
    let io_err = |action| {
        move |source| WriteError::Io {
            path: part.to_path_buf(),
            action,
            cause: source,
        }
    };
    // Held for the whole recovery: a recorder still writing keeps its lock, and two
    // recoveries never work on one part.
    let lock = File::open(part).map_err(io_err("opening"))?;
    if !try_lock(&lock, part)? {
        return Err(RecoverError::InUse {
            path: part.to_path_buf(),
        });
    }
    let finished = part.with_file_name(format!("{id}.{EPISODE_EXTENSION}"));
    if finished.exists() {
        return leftover(part, &finished);
    }
    let temp = part.with_file_name(format!("{id}.{RECOVERING_EXTENSION}"));
    // Ours alone (we hold the part's lock): a temporary left by a killed recovery.
    let _ = fs::remove_file(&temp);
    let (copy_path, recovery) = match write_recovered(part, &temp, true) {
        Ok(done) => done,
        Err(e) => {
            let _ = fs::remove_file(&temp);
            return Err(e);
        }
    };
    publish(&copy_path, &finished)?;
    fs::remove_file(part).map_err(io_err("removing the recovered part file"))?;
    sync_parent(part)?;
    Ok(Recovery {
        path: finished,
        ..recovery
    })
}

/// A part next to its finished episode: the same file under two names (a finish or recovery
/// killed between linking and unlinking), or the part of a recovery killed after linking.
/// Either way the finished file is whole and the part can go; anything else is refused.
fn leftover(part: &Path, finished: &Path) -> Result<Recovery, RecoverError> {
    let episode = super::EpisodeFile::open(finished).ok();
    let recovered = episode
        .as_ref()
        .is_some_and(|e| e.outcome.termination == Termination::Interrupted);
    let (Some(episode), true) = (episode, same_file(part, finished) || recovered) else {
        return Err(RecoverError::BothExist {
            part: part.to_path_buf(),
            finished: finished.to_path_buf(),
        });
    };
    fs::remove_file(part).map_err(|source| WriteError::Io {
        path: part.to_path_buf(),
        action: "removing the already recovered part file",
        cause: source,
    })?;
    sync_parent(part)?;
    Ok(Recovery {
        path: finished.to_path_buf(),
        steps: episode.outcome.num_steps,
        messages: episode
            .summary()
            .stats
            .as_ref()
            .map_or(0, |s| s.message_count),
        damage: None,
        outcome: episode.outcome,
    })
}

/// Whether two paths name the same file.
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (fs::metadata(a), fs::metadata(b)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (a, b);
        false
    }
}

/// A finished episode that does not read whole, repaired into `<id>.recovered.mcap`; the
/// original stays.
fn repair_finished(episode: &Path, id: &str) -> Result<Recovery, RecoverError> {
    // Whole: its summary opens and every chunk's CRC holds (a changed byte in an
    // uncompressed chunk decodes, and only the CRC tells).
    if super::EpisodeFile::open(episode).is_ok() && super::EpisodeFile::verify(episode).is_ok() {
        return Err(RecoverError::Whole {
            path: episode.to_path_buf(),
        });
    }
    let repaired = episode.with_file_name(format!("{id}.recovered.{EPISODE_EXTENSION}"));
    let temp = episode.with_file_name(format!("{id}.recovered.{RECOVERING_EXTENSION}"));
    let _ = fs::remove_file(&temp);
    let (copy_path, recovery) = match write_recovered(episode, &temp, false) {
        Ok(done) => done,
        Err(e) => {
            let _ = fs::remove_file(&temp);
            return Err(e);
        }
    };
    publish(&copy_path, &repaired)?;
    Ok(Recovery {
        path: repaired,
        ..recovery
    })
}

/// Copies what can be read of `part` into `temp`, labelled interrupted. A part from which
/// no step can be read is moved to the trash when `trash_empty` (it can never become an
/// episode, and left in place it would fail every listing).
fn write_recovered(
    part: &Path,
    temp: &Path,
    trash_empty: bool,
) -> Result<(PathBuf, Recovery), RecoverError> {
    let empty = |why: &'static str| {
        let path = part.to_path_buf();
        if !trash_empty {
            return Err(RecoverError::NothingToRecover { path });
        }
        let trashed = super::trash::move_to_trash(part)?;
        Err(RecoverError::Empty { path, why, trashed })
    };
    let size = fs::metadata(part).map(|m| m.len()).unwrap_or(0);
    if size == 0 {
        return empty("it is empty");
    }
    let copy = match rewrite::copy(part, temp, Tolerance::StopAtDamage) {
        Err(CopyError::NoRecords { .. }) => return empty("not one MCAP record"),
        copied => copied?,
    };
    if copy.totals.num_steps == 0 && copy.labels.is_empty() {
        let _ = fs::remove_file(temp);
        return empty("no step was recorded in it");
    }
    let Some(episode) = &copy.episode_record else {
        return Err(RecoverError::NoEpisode {
            path: part.to_path_buf(),
        });
    };
    if let Err(problem) = EpisodeInfo::from_metadata(episode) {
        return Err(RecoverError::BadEpisode {
            path: part.to_path_buf(),
            problem,
        });
    }
    // A part that was finished but never renamed already has a label: keep it as a revision
    // (and one that cannot be read, unchanged under a name of its own).
    let mut labels: Vec<Metadata> = Vec::new();
    let mut revision = 0u32;
    for old in &copy.labels {
        let kind = if old.name == record::OUTCOME {
            record::OUTCOME
        } else {
            record::LABEL_REVISION
        };
        match Outcome::from_metadata(kind, &old.metadata) {
            Ok(outcome) => {
                revision = revision.max(outcome.revision);
                labels.push(Metadata {
                    name: record::LABEL_REVISION.into(),
                    metadata: outcome.to_metadata(),
                });
            }
            Err(_) => labels.push(Metadata {
                name: UNREADABLE_LABEL.into(),
                metadata: old.metadata.clone(),
            }),
        }
    }
    let outcome = Label {
        success: false,
        termination: Termination::Interrupted,
        failure_reason: String::new(),
        labeler: "recovery".into(),
    }
    .outcome(&copy.totals, revision.saturating_add(1), &BTreeMap::new());
    labels.push(Metadata {
        name: record::OUTCOME.into(),
        metadata: outcome.to_metadata(),
    });
    let (steps, messages, damage) = (copy.totals.num_steps, copy.messages, copy.damage.clone());
    let labelling = Labelling {
        rule: copy.labels_rule.map(|(rule, _)| rule).unwrap_or_default(),
        revision: copy.labels_rule.map_or(1, |(_, r)| r.saturating_add(1)),
        success: outcome.success,
    };
    let path = copy.finish(&labels, labelling)?;
    Ok((
        path,
        Recovery {
            path: temp.to_path_buf(),
            steps,
            messages,
            damage,
            outcome,
        },
    ))
}

/// Recovers every part file in a dataset folder and removes temporary files left by a killed
/// recovery or relabel (only when their source is not locked, i.e. no one is working on it).
/// One bad file does not stop the others; a part still being recorded is reported as in use.
pub fn recover_folder(dir: &Path) -> Result<Vec<Result<Recovery, RecoverError>>, WriteError> {
    let entries = fs::read_dir(dir).map_err(|source| WriteError::Io {
        path: dir.to_path_buf(),
        action: "listing the folder",
        cause: source,
    })?;
    let mut parts = Vec::new();
    for entry in entries.flatten() {
        if !entry.file_type().is_ok_and(|t| t.is_file()) {
            continue;
        }
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        let temp_source = [
            (RECOVERING_EXTENSION, PART_EXTENSION),
            (super::relabel::RELABEL_EXTENSION, EPISODE_EXTENSION),
        ]
        .into_iter()
        .find_map(|(temp, source)| {
            let id = name.strip_suffix(&format!(".{temp}"))?;
            Some(path.with_file_name(format!("{id}.{source}")))
        });
        if name.ends_with(&format!(".{PART_EXTENSION}")) {
            parts.push(path);
        } else if let Some(source) = temp_source {
            let idle = File::open(&source)
                .map(|f| try_lock(&f, &source).unwrap_or(false))
                .unwrap_or(true);
            if idle {
                let _ = fs::remove_file(&path);
            }
        }
    }
    parts.sort();
    Ok(parts.iter().map(|p| recover(p)).collect())
}
