//! The episode file: one MCAP file per episode, the contract with the trainer (field by
//! field in `docs/episode-format.md`). This crate knows nothing of the simulation or of
//! sessions: whoever records hands it messages, whoever trains reads them back.
//!
//! - [`schema`]: topics, message types, metadata records.
//! - [`EpisodeWriter`] writes a file on the calling thread; [`QueuedWriter`] runs one on a
//!   writer thread behind a bounded queue.
//! - [`EpisodeFile`] reads a finished file through its summary and indexes.
//! - [`recover()`] repairs a `.part` left by a crash; [`relabel()`] changes the label atomically,
//!   keeping the old one; [`labels`] derives the steps' classes (again, with
//!   [`derive_labels`]); [`Listing`] lists a dataset folder; [`trash`] holds what was
//!   discarded, to restore; [`copy_prefix`] starts a rewound take's file with its parent's
//!   steps.
//! - [`h264`]: camera streams as H.264 (OpenH264), encoded by the writer, decoded by the reader.

mod branch;
pub mod browse;
pub mod h264;
pub mod labels;
mod listing;
mod lock;
mod queued_writer;
mod reader;
mod recover;
mod relabel;
mod rewrite;
pub mod schema;
pub mod trash;
mod writer;

pub use branch::{BranchError, Prefix, copy_prefix};
pub use labels::LabelRule;
pub use listing::{
    DESCRIPTION_FILE, DatasetDescription, DescriptionError, EpisodeRow, Listing, ListingProblem,
    ListingTotals, episode_files,
};
pub use queued_writer::{QueueStats, QueuedWriter, WriterStopped};
pub use reader::{
    EpisodeFile, ReadError, ReadProblem, StoredImage, StoredVideoFrame, TopicInfo, TopicMessages,
};
pub use recover::{RecoverError, Recovery, recover, recover_folder};
pub use relabel::{LabelEdit, RelabelError, derive_labels, record_replay_check, relabel};
pub use rewrite::CopyError;
pub use schema::{
    ActionSource, Branch, EpisodeInfo, Event, EventKind, MonitorSample, Outcome, ReplayCheck,
    RobotDescriptionMessage, SCHEMA_VERSION, Step, StepClass, StepLabel, StepTotals, Termination,
};
pub use writer::{
    CalibrationFrame, CameraFrame, ChunkCompression, DISCARDED, EPISODE_EXTENSION, EpisodeMessage,
    EpisodeWriter, FinishedEpisode, ImageKind, Label, PART_EXTENSION, RobotFile, StepFrame,
    VideoCodec, VideoFrame, WriteConfig, WriteError, depth_in_millimetres, packed_rgb, sim_time_ns,
};
