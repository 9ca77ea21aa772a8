//! Tandem's step engine and collection protocols.
//!
//! - [`engine`]: the one path every control step takes (operators → protocol's arbiter →
//!   env → task → cameras → monitor → recorder);
//! - [`protocol`]: the protocols' rules (demo, VBT, HG-DAgger, DAgger labelling,
//!   robot-gated);
//! - [`operator`]: who proposes commands (the policy, a person at the devices, scripted
//!   humans);
//! - [`monitor`]: the runtime monitor's hook;
//! - [`recorder`]: one episode being recorded, step records to episode messages;
//! - [`capture`]: the simulation's state as the episode's messages;
//! - [`camera_feed`]: where a recording's images come from;
//! - [`test_pattern`]: synthetic camera frames for pipelines and benchmarks;
//! - [`stats`]: rolling timing percentiles (the control loop's, a policy's round trips).
//!
//! What puts the engine to work (the operator's session, headless runs, the determinism
//! check, file playback) is `tandem-session`.

pub mod camera_feed;
pub mod capture;
pub mod engine;
pub mod monitor;
pub mod operator;
pub mod protocol;
pub mod recorder;
pub mod stats;
pub mod test_pattern;
