//! Crash recovery: a `<id>.mcap.part` left by a crash, a kill or a write error becomes a valid,
//! indexed `<id>.mcap` holding every complete chunk, its metadata and attachments, labelled
//! `termination=interrupted`.
//!
//! The part file is removed only after the repaired file is synced and renamed into place, so
//! there is always one whole copy on disk.

use std::fs;
use std::path::{Path, PathBuf};

use mcap::records::Metadata;

use super::rewrite::{self, CopyError, Tolerance};
use super::schema::{EpisodeInfo, MetadataError, Outcome, Termination, record};
use super::writer::{EPISODE_EXTENSION, Label, PART_EXTENSION, WriteError, publish, sync_parent};

/// Extension of the file a recovery writes before renaming it into place.
const RECOVERING_EXTENSION: &str = "mcap.recovering";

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

/// Why a part file could not be recovered (it is left untouched).
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    #[error("{}: not an episode being recorded (expected a name ending in .{PART_EXTENSION})", path.display())]
    NotPart { path: PathBuf },
    #[error("{}: the finished episode {} exists too; remove one of them by hand", part.display(), finished.display())]
    BothExist { part: PathBuf, finished: PathBuf },
    #[error("{}: holds no `episode` record, so there is nothing to recover", path.display())]
    NoEpisode { path: PathBuf },
    #[error("{}: its `episode` record is unusable: {problem}", path.display())]
    BadEpisode {
        path: PathBuf,
        problem: MetadataError,
    },
    #[error(transparent)]
    Copy(#[from] CopyError),
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Recovers one part file.
pub fn recover(part: &Path) -> Result<Recovery, RecoverError> {
    let name = part
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let Some(id) = name.strip_suffix(&format!(".{PART_EXTENSION}")) else {
        return Err(RecoverError::NotPart {
            path: part.to_path_buf(),
        });
    };
    let finished = part.with_file_name(format!("{id}.{EPISODE_EXTENSION}"));
    if finished.exists() {
        // A recovery interrupted between the rename and removing the part leaves both; the
        // finished file is then whole and the part a leftover.
        if let Ok(episode) = super::EpisodeFile::open(&finished)
            && episode.outcome.termination == Termination::Interrupted
        {
            fs::remove_file(part).map_err(|source| WriteError::Io {
                path: part.to_path_buf(),
                action: "removing the already recovered part file",
                source,
            })?;
            return Ok(Recovery {
                path: finished,
                steps: episode.outcome.num_steps,
                messages: episode
                    .summary()
                    .stats
                    .as_ref()
                    .map_or(0, |s| s.message_count),
                damage: None,
                outcome: episode.outcome,
            });
        }
        return Err(RecoverError::BothExist {
            part: part.to_path_buf(),
            finished,
        });
    }
    let temp = part.with_file_name(format!("{id}.{RECOVERING_EXTENSION}"));
    let result = write_recovered(part, &temp);
    let (copy_path, recovery) = match result {
        Ok(done) => done,
        Err(e) => {
            let _ = fs::remove_file(&temp);
            return Err(e);
        }
    };
    publish(&copy_path, &finished)?;
    fs::remove_file(part).map_err(|source| WriteError::Io {
        path: part.to_path_buf(),
        action: "removing the recovered part file",
        source,
    })?;
    sync_parent(part)?;
    Ok(Recovery {
        path: finished,
        ..recovery
    })
}

fn write_recovered(part: &Path, temp: &Path) -> Result<(PathBuf, Recovery), RecoverError> {
    let copy = rewrite::copy(part, temp, Tolerance::StopAtDamage)?;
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
    // A part that was finished but never renamed already has a label: keep it as a revision.
    let mut labels: Vec<Metadata> = Vec::new();
    let mut revision = 0;
    for old in &copy.labels {
        let kind = if old.name == record::OUTCOME {
            record::OUTCOME
        } else {
            record::LABEL_REVISION
        };
        if let Ok(outcome) = Outcome::from_metadata(kind, &old.metadata) {
            revision = revision.max(outcome.revision);
            labels.push(Metadata {
                name: record::LABEL_REVISION.into(),
                metadata: outcome.to_metadata(),
            });
        }
    }
    let outcome = Label {
        success: false,
        termination: Termination::Interrupted,
        failure_reason: String::new(),
        labeler: "recovery".into(),
    }
    .outcome(&copy.totals, revision + 1);
    labels.push(Metadata {
        name: record::OUTCOME.into(),
        metadata: outcome.to_metadata(),
    });
    let (steps, messages, damage) = (copy.totals.num_steps, copy.messages, copy.damage.clone());
    let path = copy.finish(&labels)?;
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

/// Recovers every part file in a dataset folder and removes temporary files left by an
/// interrupted recovery or relabel (their source is still whole). One bad file does not stop
/// the others.
pub fn recover_folder(dir: &Path) -> Result<Vec<Result<Recovery, RecoverError>>, WriteError> {
    let entries = fs::read_dir(dir).map_err(|source| WriteError::Io {
        path: dir.to_path_buf(),
        action: "listing the folder",
        source,
    })?;
    let mut parts = Vec::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.ends_with(&format!(".{PART_EXTENSION}")) {
            parts.push(path);
        } else if name.ends_with(&format!(".{RECOVERING_EXTENSION}"))
            || name.ends_with(&format!(".{}", super::relabel::RELABEL_EXTENSION))
        {
            let _ = fs::remove_file(&path);
        }
    }
    parts.sort();
    Ok(parts.iter().map(|p| recover(p)).collect())
}
