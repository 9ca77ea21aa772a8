//! Reading the files a user names (URDFs, profiles, SRDFs, meshes, manifests): only a regular file
//! is opened, since opening a FIFO blocks until a writer comes and a device never ends, and
//! no more than a bound is read. Writing the files a fit produces (manifests, weights): all
//! or nothing, so a full disk or a kill never leaves half a file where the last one was.

use std::fs::FileType;
use std::io::{self, Read};
use std::path::Path;

/// Bound on a URDF, an SRDF or a profile (bytes): far above any robot's description.
pub const MAX_DESCRIPTION_BYTES: u64 = 64 << 20;

/// Bound on a mesh file (bytes): a binary STL of 5 million triangles.
pub const MAX_MESH_BYTES: u64 = 256 << 20;

/// Bound on a model's weights or graph (bytes): far above the small networks a monitor or
/// a policy run in the control loop are.
pub const MAX_MODEL_BYTES: u64 = 1 << 30;

/// The text of the regular file at `path`, of at most `max_bytes`; anything else (a FIFO, a
/// device, a folder, a larger file) is an error saying what it is.
pub fn read_text(path: &Path, max_bytes: u64) -> io::Result<String> {
    String::from_utf8(read_bytes(path, max_bytes)?)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// The bytes of the regular file at `path`, of at most `max_bytes`, as [`read_text`].
pub fn read_bytes(path: &Path, max_bytes: u64) -> io::Result<Vec<u8>> {
    let kind = std::fs::metadata(path)?.file_type();
    if !kind.is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("not a regular file ({})", describe(kind)),
        ));
    }
    let file = std::fs::File::open(path)?;
    let len = file.metadata()?.len();
    if len > max_bytes {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{len} bytes, more than such a file can be ({max_bytes})"),
        ));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(max_bytes).read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, synced, renamed over it,
/// the folder synced.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let temp = path.with_file_name(format!(".{name}.tmp"));
    let mut file = std::fs::File::create(&temp)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    drop(file);
    std::fs::rename(&temp, path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(dir) = std::fs::File::open(dir)
    {
        let _ = dir.sync_all();
    }
    Ok(())
}

/// What a file system object that is not a regular file is.
fn describe(kind: FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if kind.is_fifo() {
            return "a FIFO";
        }
        if kind.is_socket() {
            return "a socket";
        }
        if kind.is_block_device() || kind.is_char_device() {
            return "a device";
        }
    }
    if kind.is_dir() {
        "a folder"
    } else {
        "not a file"
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_file_whole_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().expect("tempdir");
        let file = dir.path().join("m.monitor.json");
        std::fs::write(&file, "old").expect("write");
        write_atomically(&file, b"new").expect("write");
        assert_eq!(std::fs::read_to_string(&file).expect("read"), "new");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .expect("ls")
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("m.monitor.json")]);
        // A write that cannot happen leaves what was there.
        let blocked = dir.path().join("m.monitor.json").join("inside");
        assert!(write_atomically(&blocked, b"x").is_err());
        assert_eq!(std::fs::read_to_string(&file).expect("read"), "new");
    }

    /// A FIFO at `path` (nobody writes to it: opening it to read would block).
    #[cfg(unix)]
    pub(crate) fn make_fifo(path: &Path) -> std::path::PathBuf {
        let made = std::process::Command::new("mkfifo")
            .arg(path)
            .status()
            .expect("mkfifo");
        assert!(made.success(), "mkfifo {}", path.display());
        path.to_path_buf()
    }

    #[test]
    fn only_a_regular_file_of_bounded_size_is_read() {
        let dir = tempfile::tempdir().expect("tempdir");
        let file = dir.path().join("robot.urdf");
        std::fs::write(&file, "<robot/>").expect("write");
        assert_eq!(read_text(&file, 100).expect("read"), "<robot/>");
        let large = read_text(&file, 4).expect_err("too large").to_string();
        assert!(large.contains("8 bytes"), "{large}");
        let folder = read_text(dir.path(), 100)
            .expect_err("a folder")
            .to_string();
        assert!(folder.contains("a folder"), "{folder}");
        let device = read_text(Path::new("/dev/zero"), 100).expect_err("a device");
        assert!(device.to_string().contains("a device"), "{device}");
        #[cfg(unix)]
        {
            // A FIFO nobody writes to: refused at once, not blocked on.
            let fifo = make_fifo(&dir.path().join("fifo.urdf"));
            let error = read_text(&fifo, 100).expect_err("a FIFO").to_string();
            assert!(error.contains("a FIFO"), "{error}");
        }
    }
}
