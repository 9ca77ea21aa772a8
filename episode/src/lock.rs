//! One change at a time to a finished episode (a relabel, a determinism check's record, a
//! discard): an advisory lock on a lock file beside it, `.NAME.mcap.lock`, never on the
//! episode itself. A relabel replaces the episode's inode by a rename, so a lock on the
//! episode would be taken by a late comer on the old inode while another holds the new one,
//! and an update would be lost. The lock file is removed while still held; whoever then
//! gets the removed file's lock sees it is no longer the one at its path and tries again.
//! A busy lock is waited for, a bounded time.

use std::fs::{self, File, OpenOptions};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::writer::{WriteError, try_lock};

/// How long a change waits for another one on the same episode: far longer than any
/// rewrite of one file takes, short enough that a stuck holder is reported.
pub(crate) const LOCK_WAIT: Duration = Duration::from_secs(10);

/// A held lock of one episode; released (and its file removed) when dropped.
#[derive(Debug)]
pub(crate) struct EpisodeLock {
    path: PathBuf,
    // Held open: the lock lasts as long as the descriptor.
    _file: File,
}

/// The lock file of the episode at `episode`.
pub(crate) fn lock_path(episode: &Path) -> PathBuf {
    let name = episode.file_name().unwrap_or_default().to_string_lossy();
    episode.with_file_name(format!(".{name}.lock"))
}

impl EpisodeLock {
    /// Takes the lock of the episode at `episode`, waiting at most `wait` for another
    /// holder; `Ok(None)` when it is still held after that.
    pub(crate) fn acquire(episode: &Path, wait: Duration) -> Result<Option<Self>, WriteError> {
        let path = lock_path(episode);
        let io = |action: &'static str| {
            let path = path.clone();
            move |cause| WriteError::Io {
                path,
                action,
                cause,
            }
        };
        let deadline = Instant::now() + wait;
        loop {
            let file = OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .map_err(io("creating the episode's lock file"))?;
            if try_lock(&file, &path)? {
                // Still the file at the path (not one a holder removed before we got it)?
                if same_file(&file, &path).map_err(io("checking the episode's lock file"))? {
                    return Ok(Some(Self { path, _file: file }));
                }
                continue;
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for EpisodeLock {
    fn drop(&mut self) {
        // Removed while held, then released as the descriptor closes.
        let _ = fs::remove_file(&self.path);
    }
}

/// Whether `file` is the file now at `path` (false when nothing is there).
#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> std::io::Result<bool> {
    use std::os::unix::fs::MetadataExt;
    let held = file.metadata()?;
    match fs::metadata(path) {
        Ok(there) => Ok(there.dev() == held.dev() && there.ino() == held.ino()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(e),
    }
}

/// Without inode numbers, whether a file is at `path` at all.
#[cfg(not(unix))]
fn same_file(_file: &File, path: &Path) -> std::io::Result<bool> {
    Ok(path.exists())
}
