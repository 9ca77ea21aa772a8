//! Tandem's episodes as the datasets policy trainers read.
//!
//! - [`select`]: which episode files an export takes (folders or files, filtered by outcome,
//!   protocol and round);
//! - [`lerobot`]: a LeRobot v3.0 dataset (parquet tables, one H.264 MP4 stream per camera,
//!   the statistics LeRobot normalises with);
//! - [`sirius`]: Sirius's per-step action modes and intervention labels, from a step and its
//!   derived class;
//! - [`table`]: parquet tables of fixed-shape columns;
//! - [`video`]: H.264 encoding and MP4 muxing;
//! - [`stats`]: LeRobot's per-feature statistics.
//!
//! robomimic / Sirius HDF5 is written by `examples/python/export_robomimic.py` (h5py), which
//! reads the same episode files.

pub mod lerobot;
pub mod select;
pub mod sirius;
pub mod stats;
pub mod table;
pub mod video;

use std::path::{Path, PathBuf};

use tandem_episode::ReadError;

/// Why an export cannot be made. Every variant names the file or folder at fault.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// An episode file cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A file or folder cannot be created, written or renamed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error (in the message, not a separate cause).
        error: std::io::Error,
    },
    /// A table cannot be written.
    #[error("{}: {message}", path.display())]
    Write {
        /// The table's file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A camera stream cannot be encoded or muxed.
    #[error("{}: {message}", path.display())]
    Video {
        /// The video file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// An episode does not fit the dataset being written (another robot, rate, state width,
    /// camera set or image size), or holds nothing to export.
    #[error("{}: {message}", path.display())]
    Mismatch {
        /// The episode file.
        path: PathBuf,
        /// How it differs.
        message: String,
    },
    /// What was asked for selects nothing, or the output is in the way.
    #[error("{0}")]
    Usage(String),
}

impl ExportError {
    /// An I/O error on `path`.
    pub fn io(path: &Path, error: std::io::Error) -> Self {
        ExportError::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}
