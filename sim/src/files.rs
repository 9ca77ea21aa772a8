//! Reading the files a user names (URDFs, profiles, SRDFs, manifests): only a regular file
//! is opened, since opening a FIFO blocks until a writer comes and a device never ends, and
//! no more than a bound is read.

use std::fs::FileType;
use std::io::{self, Read};
use std::path::Path;

/// Bound on a URDF, an SRDF or a profile (bytes): far above any robot's description.
pub const MAX_DESCRIPTION_BYTES: u64 = 64 << 20;

/// The text of the regular file at `path`, of at most `max_bytes`; anything else (a FIFO, a
/// device, a folder, a larger file) is an error saying what it is.
pub fn read_text(path: &Path, max_bytes: u64) -> io::Result<String> {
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
    let mut text = String::new();
    file.take(max_bytes).read_to_string(&mut text)?;
    Ok(text)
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
mod tests {
    use super::*;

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
            let fifo = dir.path().join("fifo.urdf");
            let made = std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .expect("mkfifo");
            assert!(made.success());
            let error = read_text(&fifo, 100).expect_err("a FIFO").to_string();
            assert!(error.contains("a FIFO"), "{error}");
        }
    }
}
