//! Tandem's runtime monitors: what tells a robot to ask for help, trained from the episodes
//! Tandem records and run live in the step engine.
//!
//! - [`data`]: recorded episodes as the monitors read them (through the episode reader only);
//! - [`returns`]: BCVA's discounted returns under time, kinematic and pixel distances;
//! - [`features`]: the state-feature vector and its normalisation;
//! - [`mlp`]: the built-in MLP, trained here (AdamW), its weights in safetensors;
//! - [`model`]: the built-in nearest neighbours (kiddo);
//! - [`onnx`]: external ONNX models (rten);
//! - [`fit`]: fitting the built-in value, failure and novelty monitors;
//! - [`calibrate`]: choosing the ask-for-help rule at fit time for a false-alarm budget;
//! - [`file`](mod@file): the monitor file (manifest and weights) and loading it;
//! - [`rules`]: the ask-for-help rules (BCVA, Sirius, ThriftyDAgger);
//! - [`runtime`]: a monitor file as the step engine's hook;
//! - [`eval`]: evaluating a monitor over recorded episodes.

pub mod calibrate;
pub mod data;
pub mod eval;
pub mod features;
pub mod file;
pub mod fit;
pub mod mlp;
pub mod model;
pub mod onnx;
pub mod returns;
pub mod rules;
pub mod runtime;

use std::path::PathBuf;

/// Why a monitor cannot be fitted, loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    /// A monitor file (or one it names) is unusable: the message names the file.
    #[error("{}: {problem}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// The monitor was fitted for another robot, task or state than it is given.
    #[error("{}: {problem}", path.display())]
    Mismatch {
        /// The monitor file.
        path: PathBuf,
        /// Both sides.
        problem: String,
    },
    /// An episode could not be read.
    #[error(transparent)]
    Read(#[from] tandem_episode::ReadError),
    /// The episodes do not hold what the fit needs.
    #[error("{0}")]
    NoData(String),
    /// Training failed numerically.
    #[error("training failed: {0}")]
    Training(String),
}
