//! The runtime monitor's hook in the step engine: after every step (and its cameras), a
//! monitor may say what it thinks of the state (value, failure probability, novelty, alarm).
//! Its sample is recorded on `/monitor` and handed to the protocol. Without a monitor the
//! engine uses [`NoMonitor`], which says nothing.

use tandem_episode::MonitorSample;
use tandem_sim::env::Env;

use crate::engine::StepRecord;

/// A runtime monitor, as the step engine runs it.
pub trait Monitor: Send {
    /// Its name (the monitor file's, or `none`), recorded in the episode's parameters.
    fn name(&self) -> String;

    /// A new episode starts in `env`.
    fn reset(&mut self, env: &Env);

    /// What it says about the step just taken (`None`: nothing this step).
    fn observe(&mut self, env: &Env, step: &StepRecord) -> Option<MonitorSample>;

    /// What it remembers between steps (its rule's counters), kept in the engine's rewind
    /// moments; `None` for a monitor that remembers nothing.
    fn memory(&self) -> Option<MonitorMemory> {
        None
    }

    /// Goes back to what [`Monitor::memory`] returned (a rewind).
    fn recall(&mut self, _memory: &MonitorMemory) {}
}

/// A monitor's memory between steps, opaque to the engine (each monitor downcasts its own).
pub type MonitorMemory = std::sync::Arc<dyn std::any::Any + Send + Sync>;

/// The default: no monitor runs.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoMonitor;

impl Monitor for NoMonitor {
    fn name(&self) -> String {
        "none".into()
    }

    fn reset(&mut self, _env: &Env) {}

    fn observe(&mut self, _env: &Env, _step: &StepRecord) -> Option<MonitorSample> {
        None
    }
}
