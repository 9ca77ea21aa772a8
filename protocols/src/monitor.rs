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

    /// What it says about the step just taken (`Ok(None)`: nothing this step). An error
    /// stops it for good: it is returned once, and the monitor says nothing after.
    fn observe(
        &mut self,
        env: &Env,
        step: &StepRecord,
    ) -> Result<Option<MonitorSample>, MonitorStopped>;

    /// What it remembers between steps (its rule's counters), kept in the engine's rewind
    /// moments; `None` for a monitor that remembers nothing.
    fn memory(&self) -> Option<MonitorMemory> {
        None
    }

    /// Goes back to what [`Monitor::memory`] returned (a rewind).
    fn recall(&mut self, _memory: &MonitorMemory) {}
}

/// Why a monitor stopped (its model would not run, or gave NaN): recorded as a
/// `monitor_stopped` event, a notice in the window, a non-zero exit headless.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("the monitor {monitor} stopped at step {step}: {reason}")]
pub struct MonitorStopped {
    /// The monitor's name.
    pub monitor: String,
    /// The step it failed at.
    pub step: u32,
    /// What went wrong.
    pub reason: String,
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

    fn observe(
        &mut self,
        _env: &Env,
        _step: &StepRecord,
    ) -> Result<Option<MonitorSample>, MonitorStopped> {
        Ok(None)
    }
}
