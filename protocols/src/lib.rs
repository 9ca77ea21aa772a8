//! Tandem's collection protocols, labels, and the episode file format.
//!
//! - [`episode`]: the MCAP episode file (writer, recorder, reader, recovery, relabel, listing).
//! - [`capture`]: turning the simulation's state into the episode's messages.
//! - [`expert_recording`]: the scripted expert's episodes recorded headless.
//! - [`test_pattern`]: synthetic camera frames for pipelines and benchmarks.

pub mod capture;
pub mod episode;
pub mod expert_recording;
pub mod test_pattern;
