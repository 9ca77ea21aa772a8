//! A monitor file run by the step engine: every step's `obs_state` (with where the task's
//! objects are from the tool, when the monitor reads them) through the features, the model
//! and the ask-for-help rule, into a `/monitor` sample.

use tandem_episode::MonitorSample;
use tandem_protocols::engine::StepRecord;
use tandem_protocols::monitor::{Monitor, MonitorMemory, MonitorStopped};
use tandem_sim::env::Env;

use crate::MonitorError;
use crate::features::object_poses;
use crate::file::MonitorFile;
use crate::rules::{Outputs, Rule, RuleState, Verdict};

/// A loaded monitor as the engine's hook.
pub struct RuntimeMonitor {
    file: MonitorFile,
    state: RuleState,
    name: String,
    /// The model failed at a step (reported once, as [`MonitorStopped`]; the monitor then
    /// says nothing).
    stopped: bool,
}

impl RuntimeMonitor {
    /// Runs `file` on `env`'s robot and task at its control rate; refused (naming the file
    /// and both sides) when it was fitted for another robot, task or state.
    pub fn new(file: MonitorFile, env: &Env) -> Result<Self, MonitorError> {
        let features = &file.manifest.features;
        let objects = &features.objects;
        // The robot and task first: they say most about a wrong file.
        let width = env.observation().to_vector().len() + features.objects_width();
        file.check(&env.description().name, env.task().kind().name(), width)?;
        if object_poses(env, objects).is_none() {
            return Err(MonitorError::Mismatch {
                path: file.path.clone(),
                problem: format!(
                    "reads the objects {objects:?}, which {} does not have",
                    env.task().kind().name()
                ),
            });
        }
        let name = crate::file::stem(&file.path);
        let hz = f64::from(env.config().control_hz);
        let state = RuleState::new(file.manifest.rule.clone(), hz);
        Ok(Self {
            file,
            state,
            name,
            stopped: false,
        })
    }

    /// Outputs and verdict for one state (`obs_state`, with the objects' offsets when the
    /// monitor reads them; for tests and benchmarks).
    pub fn assess(&mut self, state: &[f32]) -> Result<(Outputs, Verdict), MonitorError> {
        let features = self.file.manifest.features.normalise(state);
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

    fn memory(&self) -> Option<MonitorMemory> {
        Some(std::sync::Arc::new(self.state.clone()))
    }

    fn recall(&mut self, memory: &MonitorMemory) {
        if let Some(state) = memory.downcast_ref::<RuleState>() {
            self.state = state.clone();
        }
    }

    fn reset(&mut self, _env: &Env) {
        self.state.reset();
        // Each episode's file says for itself whether its monitor ran.
        self.stopped = false;
    }

    fn observe(
        &mut self,
        env: &Env,
        step: &StepRecord,
    ) -> Result<Option<MonitorSample>, MonitorStopped> {
        if self.stopped {
            return Ok(None);
        }
        let features = &self.file.manifest.features;
        let assessed = if features.objects.is_empty() {
            self.assess(&step.obs_state)
        } else {
            // `new` checked that the task has them.
            let poses = object_poses(env, &features.objects).unwrap_or_default();
            let state = features.state(&step.obs_state, &poses);
            self.assess(&state)
        };
        let (outputs, verdict) = match assessed {
            Ok(assessed) => assessed,
            Err(e) => {
                self.stopped = true;
                return Err(MonitorStopped {
                    monitor: self.name.clone(),
                    step: step.step,
                    reason: e.to_string(),
                });
            }
        };
        let may_return = match (
            &self.file.manifest.rule,
            &step.policy_action,
            &step.human_action,
        ) {
            (Rule::Thrifty { .. }, Some(policy), Some(human)) => {
                let (policy, human) = (policy.to_array(), human.to_array());
                Some(self.state.may_return(&outputs, &policy, &human))
            }
            _ => None,
        };
        Ok(Some(MonitorSample {
            step: step.step,
            t: step.t,
            value: outputs.value,
            failure_probability: outputs.failure_probability,
            novelty: outputs.novelty,
            alarm: verdict.alarm,
            count: Some(verdict.count),
            needed: Some(verdict.needed),
            may_return,
        }))
    }
}
