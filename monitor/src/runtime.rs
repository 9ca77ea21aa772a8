//! A monitor file run by the step engine: every step's `obs_state` through the features,
//! the model and the ask-for-help rule, into a `/monitor` sample.

use tandem_episode::MonitorSample;
use tandem_protocols::engine::StepRecord;
use tandem_protocols::monitor::Monitor;
use tandem_sim::env::Env;

use crate::MonitorError;
use crate::file::MonitorFile;
use crate::rules::{Outputs, RuleState, Verdict};

/// A loaded monitor as the engine's hook.
pub struct RuntimeMonitor {
    file: MonitorFile,
    state: RuleState,
    name: String,
    /// The last problem running the model (reported once; the monitor then says nothing).
    failed: Option<MonitorError>,
}

impl RuntimeMonitor {
    /// Runs `file` on `env`'s robot and task at its control rate; refused (naming the file
    /// and both sides) when it was fitted for another robot, task or state.
    pub fn new(file: MonitorFile, env: &Env) -> Result<Self, MonitorError> {
        let width = env.observation().to_vector().len();
        file.check(&env.description().name, env.task().kind().name(), width)?;
        let name = crate::file::stem(&file.path);
        let hz = f64::from(env.config().control_hz);
        let state = RuleState::new(file.manifest.rule.clone(), hz);
        Ok(Self {
            file,
            state,
            name,
            failed: None,
        })
    }

    /// Outputs and verdict for one state (for tests and the evaluation).
    pub fn assess(&mut self, obs_state: &[f32]) -> Result<(Outputs, Verdict), MonitorError> {
        let features = self.file.manifest.features.normalise(obs_state);
        let outputs = self.file.outputs(&features)?;
        Ok((outputs, self.state.update(&outputs)))
    }

    /// The monitor file.
    pub fn file(&self) -> &MonitorFile {
        &self.file
    }
}

impl Monitor for RuntimeMonitor {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self, _env: &Env) {
        self.state.reset();
    }

    fn observe(&mut self, _env: &Env, step: &StepRecord) -> Option<MonitorSample> {
        if self.failed.is_some() {
            return None;
        }
        match self.assess(&step.obs_state) {
            Ok((outputs, verdict)) => Some(MonitorSample {
                step: step.step,
                t: step.t,
                value: outputs.value,
                failure_probability: outputs.failure_probability,
                novelty: outputs.novelty,
                alarm: verdict.alarm,
                count: Some(verdict.count),
                needed: Some(verdict.needed),
            }),
            Err(e) => {
                tracing::error!("{e}; the monitor stops");
                self.failed = Some(e);
                None
            }
        }
    }
}
