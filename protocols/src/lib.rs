//! Tandem's step engine, collection protocols and the operator's session.
//!
//! - [`engine`]: the one path every control step takes (operators → protocol's arbiter →
//!   env → task → cameras → monitor → recorder);
//! - [`protocol`]: the protocols' rules (demo, VBT, HG-DAgger, DAgger labelling);
//! - [`operator`]: who proposes commands (the policy, a person at the devices, scripted
//!   humans);
//! - [`monitor`]: the runtime monitor's hook;
//! - [`recorder`]: one episode being recorded, step records to episode messages;
//! - [`playback`]: a finished episode read for replay in the browser (poses from `/tf`);
//! - [`replay`]: the determinism check: an episode replayed from its seed and compared;
//! - [`capture`]: the simulation's state as the episode's messages;
//! - [`dataset`]: a dataset folder and the `episode` record of each new episode;
//! - [`camera_feed`]: where a recording's images come from;
//! - [`session`]: the operator's session (practice, record, review), and its thread;
//! - [`headless`]: episodes run and recorded without a window;
//! - [`test_pattern`]: synthetic camera frames for pipelines and benchmarks;
//! - [`stats`]: rolling timing percentiles.

pub mod camera_feed;
pub mod capture;
pub mod dataset;
pub mod engine;
pub mod headless;
pub mod monitor;
pub mod operator;
pub mod playback;
pub mod protocol;
pub mod recorder;
pub mod replay;
pub mod session;
pub mod stats;
pub mod test_pattern;
