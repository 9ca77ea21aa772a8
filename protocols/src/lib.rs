//! Tandem's collection protocols, labels, and the episode file format.
//!
//! - [`episode`]: the MCAP episode file (writer, recorder, reader, recovery, relabel, listing).
//! - [`capture`]: turning the simulation's state into the episode's messages.
//! - [`recording`]: one episode being recorded into a dataset folder, whoever drives.
//! - [`camera_feed`]: where a recording's images come from.
//! - [`session`]: the operator's session (practice, record, review), and its thread.
//! - [`expert_recording`]: the scripted expert's episodes recorded headless.
//! - [`test_pattern`]: synthetic camera frames for pipelines and benchmarks.
//! - [`stats`]: rolling timing percentiles.

pub mod camera_feed;
pub mod capture;
pub mod episode;
pub mod expert_recording;
pub mod recording;
pub mod session;
pub mod stats;
pub mod test_pattern;
