//! The episode file: one MCAP file per episode, the contract with the trainer (DESIGN §4,
//! field by field in `docs/episode-format.md`).
//!
//! - [`schema`]: topics, message types, metadata records.
//! - [`EpisodeWriter`] writes a file on the calling thread; [`Recorder`] runs it on a writer
//!   thread behind a bounded queue.
//! - [`EpisodeFile`] reads a finished file through its summary and indexes.
//! - [`recover`] repairs a `.part` left by a crash; [`relabel`] changes the label atomically,
//!   keeping the old one; [`Listing`] lists a dataset folder.

mod dataset;
mod reader;
mod recorder;
mod recover;
mod relabel;
mod rewrite;
pub mod schema;
mod writer;

pub use dataset::{
    DESCRIPTION_FILE, DatasetDescription, DescriptionError, EpisodeRow, Listing, ListingProblem,
    ListingTotals,
};
pub use reader::{EpisodeFile, ReadError, ReadProblem, StoredImage, TopicInfo};
pub use recorder::{RecordError, Recorder, RecorderStats};
pub use recover::{RecoverError, Recovery, recover, recover_folder};
pub use relabel::{LabelEdit, RelabelError, relabel};
pub use rewrite::CopyError;
pub use schema::{
    ActionSource, EpisodeInfo, Event, EventKind, MonitorSample, Outcome, RobotDescription,
    SCHEMA_VERSION, Step, StepTotals, Termination,
};
pub use writer::{
    CalibrationFrame, CameraFrame, ChunkCompression, EPISODE_EXTENSION, EpisodeMessage,
    EpisodeWriter, FinishedEpisode, ImageKind, Label, PART_EXTENSION, RobotFile, StepFrame,
    WriteConfig, WriteError, sim_time_ns,
};
