//! Discarded episodes go to the dataset's `.trash/` folder, never deleted by the app: a
//! rename within the folder (atomic, the bytes untouched), undone by moving the file back.
//! The listing does not look inside `.trash/`.

use std::fs::{self, File};
use std::path::{Path, PathBuf};

use super::lock::{EpisodeLock, LOCK_WAIT};
use super::writer::{WriteError, sync_parent, try_lock};

/// The trash folder's name inside a dataset folder.
pub const TRASH_DIR: &str = ".trash";

/// The trash folder of the dataset `dir`.
pub fn trash_dir(dir: &Path) -> PathBuf {
    dir.join(TRASH_DIR)
}

/// Moves the episode file at `path` into its folder's trash and returns where it went (a
/// name already in the trash goes to `.trash/2/`, `.trash/3/`..., keeping its name). A file
/// another process writes (a recording) is refused; a relabel under way is waited for.
pub fn discard(path: &Path) -> Result<PathBuf, WriteError> {
    let io = |action: &'static str, cause: std::io::Error| WriteError::Io {
        path: path.to_path_buf(),
        action,
        cause,
    };
    let file = File::open(path).map_err(|e| io("opening the episode to discard", e))?;
    if !try_lock(&file, path)? {
        return Err(io(
            "discarding",
            std::io::Error::other("another process is writing it"),
        ));
    }
    // A relabel renaming its copy over the file after it went to the trash would bring
    // the episode back: wait for one under way.
    let Some(lock) = EpisodeLock::acquire(path, LOCK_WAIT)? else {
        return Err(io(
            "discarding",
            std::io::Error::other("another change to it (a relabel) does not finish"),
        ));
    };
    let target = move_to_trash(path)?;
    drop(lock);
    drop(file);
    Ok(target)
}

/// Moves `path` into its folder's trash (the caller holds the file's lock, or nobody can);
/// where it went.
pub(crate) fn move_to_trash(path: &Path) -> Result<PathBuf, WriteError> {
    let io = |action: &'static str, cause: std::io::Error| WriteError::Io {
        path: path.to_path_buf(),
        action,
        cause,
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let trash = trash_dir(dir);
    fs::create_dir_all(&trash).map_err(|e| io("creating the trash folder", e))?;
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let target = free_place(&trash, &name);
    if let Some(folder) = target.parent() {
        fs::create_dir_all(folder).map_err(|e| io("creating the trash folder", e))?;
    }
    fs::rename(path, &target).map_err(|e| io("moving the file to the trash", e))?;
    sync_parent(path)?;
    sync_parent(&target)?;
    Ok(target)
}

/// Moves a trashed file back to its dataset folder and returns where it went; refused when
/// a file of that name is there again.
pub fn restore(trashed: &Path) -> Result<PathBuf, WriteError> {
    let io = |action: &'static str, cause: std::io::Error| WriteError::Io {
        path: trashed.to_path_buf(),
        action,
        cause,
    };
    let dataset = trashed
        .ancestors()
        .find(|a| a.file_name().is_some_and(|n| n == TRASH_DIR))
        .and_then(Path::parent)
        .ok_or_else(|| {
            io(
                "restoring",
                std::io::Error::other(format!("not in a {TRASH_DIR} folder")),
            )
        })?;
    let target = dataset.join(trashed.file_name().unwrap_or_default());
    if target.exists() {
        return Err(io(
            "restoring",
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!("{} exists in the dataset", target.display()),
            ),
        ));
    }
    fs::rename(trashed, &target).map_err(|e| io("moving the episode out of the trash", e))?;
    sync_parent(trashed)?;
    sync_parent(&target)?;
    Ok(target)
}

/// The files in the dataset `dir`'s trash (and its numbered folders), sorted (none when
/// there is no trash).
pub fn trashed(dir: &Path) -> Vec<PathBuf> {
    let list = |folder: &Path| -> Vec<PathBuf> {
        fs::read_dir(folder)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .collect()
    };
    let mut files = Vec::new();
    for entry in list(&trash_dir(dir)) {
        if entry.is_dir() {
            files.extend(list(&entry).into_iter().filter(|p| p.is_file()));
        } else if entry.is_file() {
            files.push(entry);
        }
    }
    files.sort();
    files
}

/// `trash/name`, or `trash/2/name`, `trash/3/name`... when taken.
fn free_place(trash: &Path, name: &str) -> PathBuf {
    (1u32..)
        .map(|n| match n {
            1 => trash.join(name),
            _ => trash.join(n.to_string()).join(name),
        })
        .find(|p| !p.exists())
        .unwrap_or_else(|| trash.join(name))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discard_moves_into_the_trash_and_restore_brings_back_the_same_bytes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("lift-00001-abc.mcap");
        fs::write(&path, b"episode bytes").expect("write");
        let trashed = discard(&path).expect("discard");
        assert_eq!(trashed, dir.path().join(".trash/lift-00001-abc.mcap"));
        assert!(!path.exists());
        assert_eq!(super::trashed(dir.path()), vec![trashed.clone()]);
        // A second file of the same name does not overwrite the first in the trash.
        fs::write(&path, b"another take").expect("write");
        let second = discard(&path).expect("discard");
        assert_eq!(second, dir.path().join(".trash/2/lift-00001-abc.mcap"));
        assert_eq!(
            super::trashed(dir.path()),
            vec![second.clone(), trashed.clone()]
        );
        assert_eq!(restore(&trashed).expect("restore"), path);
        assert_eq!(fs::read(&path).expect("read"), b"episode bytes");
        let refused = restore(&second).expect_err("the name is taken again");
        assert!(
            refused.to_string().contains("exists in the dataset"),
            "{refused}"
        );
        assert!(
            second.exists(),
            "a refused restore leaves the file in the trash"
        );
    }
}
