//! The step engine: the one path every control step takes, in the window and headless alike.
//!
//! One step: every operator proposes (policy, human) → the protocol's arbiter picks the
//! executed command → the environment steps → the task's tracker decides whether the episode
//! ends → the protocol judges the step (reward, phase, events) → the cameras render → the
//! monitor observes → one [`StepRecord`] is handed to the recorder (when recording). The
//! session (practice / record / review), headless collection and the benchmarks all drive
//! this engine; nothing else steps and records.

use std::collections::BTreeMap;

use tandem_command::{Action, TeleopCommand};
use tandem_episode::{ActionSource, CameraFrame, EventKind, MonitorSample, WriterStopped};
use tandem_sim::env::Env;
use tandem_sim::rollout::{Ending, EpisodeTracker};
use tandem_sim::task::{FailureReason, TaskStatus};

use crate::camera_feed::{CameraError, CameraFeed};
use crate::monitor::{Monitor, MonitorStopped, NoMonitor};
use crate::operator::{Operator, OperatorAction, OperatorContext, OperatorRequest, Operators};
use crate::protocol::{Proposals, Protocol, ProtocolKind, ProtocolStatus, StepFacts};
use crate::recorder::EpisodeRecorder;

/// Everything one control step produced: what the recorder writes and the HUD shows.
#[derive(Clone, Debug)]
pub struct StepRecord {
    /// The step's index from 0.
    pub step: u32,
    /// Simulation time at the end of the step (s).
    pub t: f64,
    /// The observation after the step (`Observation::to_vector` layout).
    pub obs_state: Vec<f32>,
    /// The executed command: the driver's, its twist within what the controller moves in one
    /// step ([`tandem_sim::env::Env::executable`]).
    pub command: TeleopCommand,
    /// The executed action (`command` with the gripper's width target).
    pub action: Action,
    /// Who produced it.
    pub action_source: ActionSource,
    /// The policy's proposal, when a policy ran.
    pub policy_action: Option<Action>,
    /// The human's command, when the protocol records it.
    pub human_action: Option<Action>,
    /// A learned policy's round trip behind `policy_action` (ms), when one ran.
    pub policy_latency_ms: Option<f32>,
    /// A learned policy had no action in time and proposed holding still.
    pub policy_late: bool,
    /// The transition's reward under the protocol.
    pub reward: f32,
    /// The protocol phase.
    pub phase: String,
    /// h_t: the human drove in the protocol's sense.
    pub intervention: bool,
    /// How the episode ends at this step, if it does.
    pub ending: Option<Ending>,
    /// What the task's predicates said.
    pub status: TaskStatus,
    /// Events of the step (protocol decisions), besides failures and phase changes, which
    /// the recorder derives from `status` and `phase`.
    pub events: Vec<(EventKind, String)>,
    /// What the monitor said, when one ran.
    pub monitor: Option<MonitorSample>,
    /// Camera images that came out during this step (of this step or earlier ones).
    pub frames: Vec<CameraFrame>,
}

impl StepRecord {
    /// Whether this is the episode's last step.
    pub fn done(&self) -> bool {
        self.ending.is_some()
    }
}

/// A moment of an episode to rewind to ([`Engine::moment`]).
pub struct EngineMoment {
    env: tandem_sim::env::EnvSnapshot,
    tracker: EpisodeTracker,
    protocol: Box<dyn Protocol>,
    monitor: Option<crate::monitor::MonitorMemory>,
    last_source: ActionSource,
}

impl Clone for EngineMoment {
    fn clone(&self) -> Self {
        Self {
            env: self.env.clone(),
            tracker: self.tracker.clone(),
            protocol: self.protocol.clone_box(),
            monitor: self.monitor.clone(),
            last_source: self.last_source,
        }
    }
}

impl EngineMoment {
    /// The control step the moment is at.
    pub fn step(&self) -> u32 {
        self.env.step()
    }
}

/// What [`Engine::step`] did.
#[derive(Debug, Default)]
pub struct EngineStep {
    /// The step, unless the episode waited (a needed device is gone).
    pub record: Option<StepRecord>,
    /// Why the episode waited, when it did.
    pub paused: Option<String>,
    /// Requests for the session (record, reset) the operators made.
    pub requests: Vec<OperatorRequest>,
    /// The cameras failed and were switched off.
    pub camera_error: Option<CameraError>,
    /// Recording stopped: nothing more can be written to the episode.
    pub recording_error: Option<WriterStopped>,
    /// The monitor stopped at this step (a `monitor_stopped` event in the step's record).
    pub monitor_stopped: Option<MonitorStopped>,
}

/// The last step as the HUD shows it.
#[derive(Clone, Debug, Default)]
pub struct LastStep {
    /// The executed proposal (device, held reason, phase of the driver).
    pub driver: OperatorAction,
    /// The human's proposal, when there is a human.
    pub human: Option<OperatorAction>,
    /// The policy's proposal, when a policy runs.
    pub policy: Option<OperatorAction>,
    /// What the task's predicates said.
    pub status: TaskStatus,
    /// The episode waits for a device.
    pub paused: Option<String>,
}

/// The environment, the operators, the protocol, the cameras and the monitor, stepped as one.
pub struct Engine {
    env: Env,
    protocol: Box<dyn Protocol>,
    policy: Option<Box<dyn Operator>>,
    human: Option<Box<dyn Operator>>,
    cameras: Option<Box<dyn CameraFeed>>,
    monitor: Box<dyn Monitor>,
    tracker: EpisodeTracker,
    /// Who drove the previous step.
    last_source: ActionSource,
    last: LastStep,
    latest_images: BTreeMap<String, CameraFrame>,
    /// Problems met outside a step (a camera feed failing while images were dropped at a
    /// reset), for the session's notices.
    problems: Vec<String>,
    /// The monitor's samples of this episode, the newest last (at most
    /// [`MONITOR_HISTORY`]), for the window's strip chart.
    monitor_history: std::collections::VecDeque<MonitorSample>,
}

/// Monitor samples kept for the strip chart: 30 s at 20 Hz.
pub const MONITOR_HISTORY: usize = 600;

impl Engine {
    /// An engine for `env` (as reset) under `protocol`, with these operators, no cameras and
    /// no monitor.
    pub fn new(env: Env, protocol: Box<dyn Protocol>, operators: Operators) -> Self {
        let mut engine = Self {
            env,
            protocol,
            policy: operators.policy,
            human: operators.human,
            cameras: None,
            monitor: Box::new(NoMonitor),
            tracker: EpisodeTracker::default(),
            last_source: ActionSource::Idle,
            last: LastStep::default(),
            latest_images: BTreeMap::new(),
            problems: Vec::new(),
            monitor_history: std::collections::VecDeque::new(),
        };
        engine.start_episode();
        engine
    }

    /// The same engine rendering `cameras` at every step.
    pub fn with_cameras(mut self, cameras: Option<Box<dyn CameraFeed>>) -> Self {
        self.set_cameras(cameras);
        self
    }

    /// Renders `cameras` at every step from now on (the images of the feed it replaces that
    /// are still in flight are dropped).
    pub fn set_cameras(&mut self, cameras: Option<Box<dyn CameraFeed>>) {
        self.drop_pending_images();
        self.cameras = cameras;
    }

    /// The same engine running `monitor` after every step.
    pub fn with_monitor(mut self, monitor: Box<dyn Monitor>) -> Self {
        self.monitor = monitor;
        self.monitor.reset(&self.env);
        self
    }

    /// The environment.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// The protocol's kind.
    pub fn protocol_kind(&self) -> ProtocolKind {
        self.protocol.kind()
    }

    /// The protocol's parameters (recorded with every episode).
    pub fn protocol_params(&self) -> BTreeMap<String, String> {
        let mut params = self.protocol.params();
        params.insert("monitor".to_string(), self.monitor.name());
        if let Some(feed) = &self.cameras {
            params.insert("camera_source".to_string(), feed.name().to_string());
        }
        params
    }

    /// The protocol's state.
    pub fn protocol_status(&self) -> ProtocolStatus {
        self.protocol.status()
    }

    /// The protocol's checks of the episode so far (written into its outcome).
    pub fn checks(&self) -> BTreeMap<String, String> {
        self.protocol.checks()
    }

    /// Who is recorded as the episode's `operator`: the human in the correction protocols
    /// (the policy is recorded as `policy`), otherwise whoever drives.
    pub fn operator_name(&self) -> String {
        let human = self.human.as_ref().map(|h| h.name());
        let policy = self.policy.as_ref().map(|p| p.name());
        let name = if self.protocol.kind().needs_policy() {
            human.or(policy)
        } else {
            policy.or(human)
        };
        name.unwrap_or_else(|| "nobody".into())
    }

    /// Whether a policy drives (or can drive) in this engine.
    pub fn has_policy(&self) -> bool {
        self.policy.is_some()
    }

    /// The policy's name and parameters (empty without a policy).
    pub fn policy_description(&self) -> BTreeMap<String, String> {
        self.policy
            .as_ref()
            .map(|p| p.describe())
            .unwrap_or_default()
    }

    /// The step at which the episode times out: the task's limit, plus the steps held waiting
    /// for help (which do not count, up to the limit again: [`EpisodeTracker::excused`]).
    pub fn step_limit(&self) -> u32 {
        let limit = self.env.max_steps();
        limit.saturating_add(self.tracker.excused(limit))
    }

    /// Every failure the task detected in this episode, with its step.
    pub fn failures(&self) -> &[(u32, FailureReason)] {
        &self.tracker.failures
    }

    /// How the episode would end if it stopped now without success.
    pub fn ending_so_far(&self) -> Ending {
        self.tracker.ending_so_far()
    }

    /// The monitor's name (`none` without one).
    pub fn monitor_name(&self) -> String {
        self.monitor.name()
    }

    /// The monitor's samples of this episode, the newest last.
    pub fn monitor_history(&self) -> impl Iterator<Item = &MonitorSample> {
        self.monitor_history.iter()
    }

    /// The last step, for the HUD.
    pub fn last_step(&self) -> &LastStep {
        &self.last
    }

    /// The newest image of every camera.
    pub fn latest_images(&self) -> &BTreeMap<String, CameraFrame> {
        &self.latest_images
    }

    /// The cameras, if any.
    pub fn cameras(&self) -> Option<&dyn CameraFeed> {
        self.cameras.as_deref()
    }

    /// The state to come back to by [`Self::rewind`]: the world and the episode's tracker.
    pub fn moment(&self) -> EngineMoment {
        EngineMoment {
            env: self.env.snapshot(),
            tracker: self.tracker.clone(),
            protocol: self.protocol.clone_box(),
            monitor: self.monitor.memory(),
            last_source: self.last_source,
        }
    }

    /// Puts the world, the episode's tracker, the protocol and the monitor's memory back at
    /// `moment` (a failure detected since is forgotten, an ending undone, the protocol's
    /// phases and counts and the monitor's rule counters those of the trajectory rewound
    /// to), and forgets the monitor's samples since. The operators
    /// carry on from where they are: a person simply drives on from the earlier world.
    pub fn rewind(&mut self, moment: &EngineMoment) {
        self.drop_pending_images();
        self.env.restore(&moment.env);
        self.tracker = moment.tracker.clone();
        self.protocol = moment.protocol.clone_box();
        if let Some(memory) = &moment.monitor {
            self.monitor.recall(memory);
        }
        self.last_source = moment.last_source;
        self.last = LastStep::default();
        let step = moment.step();
        self.monitor_history.retain(|s| s.step < step);
    }

    /// Starts over from `seed` (same robot, task, protocol and operators).
    pub fn reset(&mut self, seed: u64) -> Result<(), tandem_sim::env::EnvError> {
        self.drop_pending_images();
        self.env.reset(seed)?;
        self.start_episode();
        Ok(())
    }

    /// Drives another environment (task or robot) under `protocol` with these operators,
    /// from its reset.
    pub fn replace(&mut self, env: Env, protocol: Box<dyn Protocol>, operators: Operators) {
        self.drop_pending_images();
        self.env = env;
        self.protocol = protocol;
        self.policy = operators.policy;
        self.human = operators.human;
        self.start_episode();
    }

    /// Runs another protocol (with its operators) from a fresh reset of the same seed.
    pub fn set_protocol(
        &mut self,
        protocol: Box<dyn Protocol>,
        operators: Operators,
    ) -> Result<(), tandem_sim::env::EnvError> {
        self.protocol = protocol;
        self.policy = operators.policy;
        self.human = operators.human;
        let seed = self.env.config().seed;
        self.reset(seed)
    }

    /// Swaps the operators without resetting.
    pub fn set_operators(&mut self, operators: Operators) {
        self.policy = operators.policy;
        self.human = operators.human;
        let env = &self.env;
        for operator in self.policy.iter_mut().chain(self.human.iter_mut()) {
            operator.reset(env);
        }
    }

    /// Puts the monitor in (a loaded model, or [`NoMonitor`]) for the steps to come.
    pub fn set_monitor(&mut self, monitor: Box<dyn Monitor>) {
        self.monitor = monitor;
        self.monitor.reset(&self.env);
    }

    fn operators_mut(&mut self) -> impl Iterator<Item = &mut Box<dyn Operator>> {
        self.policy.iter_mut().chain(self.human.iter_mut())
    }

    /// Everything that starts with an episode: the protocol's limits on the environment, and
    /// the protocol, operators, monitor and tracker reset.
    fn start_episode(&mut self) {
        self.protocol.limits().apply(&mut self.env);
        self.protocol.reset(&self.env);
        let env = &self.env;
        for operator in self.policy.iter_mut().chain(self.human.iter_mut()) {
            operator.reset(env);
        }
        self.monitor.reset(&self.env);
        self.monitor_history.clear();
        self.tracker = EpisodeTracker::default();
        self.last_source = ActionSource::Idle;
        self.last = LastStep::default();
    }

    /// Buttons pressed while no step is taken (the episode is over or in review).
    pub fn idle_requests(&mut self) -> Vec<OperatorRequest> {
        self.operators_mut()
            .flat_map(|o| o.requests())
            .filter(|r| r.is_for_session())
            .collect()
    }

    /// What every operator proposes for the next step, told the protocol's state.
    fn propose(
        &mut self,
        status: &ProtocolStatus,
        failures: &[(u32, FailureReason)],
    ) -> (Option<OperatorAction>, Option<OperatorAction>) {
        let last_source = self.last_source;
        let images = &self.latest_images;
        let last_command = self.last.driver.command;
        let propose = |operator: &mut Box<dyn Operator>, env: &Env, source: ActionSource| {
            operator.act(&OperatorContext {
                env,
                protocol: status,
                in_control: last_source == source,
                failures,
                images,
                last_command,
            })
        };
        let policy = self
            .policy
            .as_mut()
            .map(|p| propose(p, &self.env, ActionSource::Policy));
        let human = self
            .human
            .as_mut()
            .map(|h| propose(h, &self.env, ActionSource::Human));
        (policy, human)
    }

    /// Why the operator that drove the last step (`source`) had not finished the task, if it
    /// can say.
    fn stall_reason(&self, source: ActionSource) -> Option<String> {
        let operator = match source {
            ActionSource::Policy => self.policy.as_ref(),
            ActionSource::Human => self.human.as_ref(),
            ActionSource::Idle => None,
        }?;
        operator.stall_reason(&self.env)
    }

    /// The camera images that came out during step `step` (at time `t`); a feed that fails is
    /// switched off, its error in `out`.
    fn capture(&mut self, step: u32, t: f64, out: &mut EngineStep) -> Vec<CameraFrame> {
        let frames = match self
            .cameras
            .as_mut()
            .map(|feed| feed.capture(&self.env, step, t))
        {
            Some(Ok(frames)) => frames,
            Some(Err(e)) => {
                self.cameras = None;
                out.camera_error = Some(e);
                Vec::new()
            }
            None => Vec::new(),
        };
        for frame in &frames {
            self.latest_images
                .insert(frame.camera.clone(), frame.clone());
        }
        frames
    }

    /// What the monitor says of the step in `record`: its sample, the protocol's events on
    /// it, and the strip chart's history; a monitor that stops is an event of the step.
    fn observe(&mut self, record: &mut StepRecord, out: &mut EngineStep) {
        record.monitor = match self.monitor.observe(&self.env, record) {
            Ok(sample) => sample,
            Err(stopped) => {
                record
                    .events
                    .push((EventKind::MonitorStopped, stopped.reason.clone()));
                out.monitor_stopped = Some(stopped);
                None
            }
        };
        if let Some(sample) = &record.monitor {
            let events = self.protocol.monitored(sample);
            record.events.extend(events);
            if self.monitor_history.len() == MONITOR_HISTORY {
                self.monitor_history.pop_front();
            }
            self.monitor_history.push_back(sample.clone());
        }
    }

    /// One control step, recorded into `recorder` when given.
    pub fn step(&mut self, recorder: Option<&mut EpisodeRecorder>) -> EngineStep {
        let status = self.protocol.status();
        let failures = self.tracker.failures.clone();
        let (mut policy, human) = self.propose(&status, &failures);
        let mut out = EngineStep {
            requests: policy
                .iter()
                .chain(human.iter())
                .flat_map(|a| a.requests.iter().copied())
                .filter(|r| r.is_for_session())
                .collect(),
            ..EngineStep::default()
        };
        let arbitration = self.protocol.arbitrate(
            &Proposals {
                policy: policy.as_ref(),
                human: human.as_ref(),
            },
            &self.env,
        );
        if let Some(reason) = arbitration.pause {
            // Nothing moves: the HUD shows the human's (still) proposal as what drives.
            self.last.driver = human.clone().unwrap_or_default();
            self.last.human = human;
            self.last.paused = Some(reason.clone());
            out.paused = Some(reason);
            return out;
        }
        let source = arbitration.source;
        if source != self.last_source {
            self.hand_over(source, &mut policy, &status, &failures);
        }
        self.last_source = source;
        let executed = match source {
            ActionSource::Policy => policy.clone(),
            ActionSource::Human => human.clone(),
            ActionSource::Idle => None,
        }
        .unwrap_or_else(|| OperatorAction {
            held: Some("nobody drives".into()),
            ..OperatorAction::default()
        });
        // What the controller moves of it: a policy's proposal stays as it came, in
        // `policy_action`.
        let command = self.env.executable(&executed.command);
        let action_of = |env: &Env, command: &TeleopCommand| {
            let gripper = env
                .gripper()
                .map(|g| g.target_for(command.gripper))
                .unwrap_or(0.0);
            command.to_action(gripper)
        };
        let policy_action = policy.as_ref().map(|p| action_of(&self.env, &p.command));
        let human_action = human
            .as_ref()
            .filter(|_| arbitration.record_human)
            .map(|h| action_of(&self.env, &h.command));
        let action = action_of(&self.env, &command);

        let task_status = self.env.step(&command);
        let taken = self.env.step_index();
        if arbitration.waiting_for_help {
            self.tracker.hold();
        }
        let ending =
            self.tracker
                .observe(taken, task_status, executed.give_up, self.env.max_steps());
        let step = taken.saturating_sub(1);
        let judgement = self.protocol.judge(&StepFacts {
            env: &self.env,
            step,
            status: task_status,
            ending,
            source,
            driver_phase: &executed.phase,
        });
        let t = self.env.time();
        let frames = self.capture(step, t, &mut out);
        let mut events = arbitration.events;
        events.extend(judgement.events);
        // The step limit, not a driver that gave up (it said why by its failure or phase).
        if judgement.ending == Some(Ending::Timeout)
            && !executed.give_up
            && let Some(reason) = self.stall_reason(source)
        {
            events.push((EventKind::Stalled, reason));
        }
        let report = policy.as_mut().and_then(|p| {
            events.append(&mut p.events);
            p.policy.clone()
        });
        let mut record = StepRecord {
            step,
            t,
            obs_state: self.env.observation().to_vector(),
            command,
            action,
            action_source: source,
            policy_action,
            human_action,
            policy_latency_ms: report.as_ref().and_then(|r| r.latency_ms),
            policy_late: report.as_ref().is_some_and(|r| r.late),
            reward: judgement.reward,
            phase: judgement.phase,
            intervention: arbitration.intervention,
            ending: judgement.ending,
            status: task_status,
            events,
            monitor: None,
            frames,
        };
        self.observe(&mut record, &mut out);
        if let Some(recorder) = recorder
            && let Err(e) = recorder.record(&self.env, &record)
        {
            out.recording_error = Some(e);
        }
        self.last = LastStep {
            driver: executed,
            human,
            policy,
            status: task_status,
            paused: None,
        };
        out.record = Some(record);
        out
    }

    /// Tells the operators who drives from now on; a policy given control back proposes
    /// again from the state it is handed.
    fn hand_over(
        &mut self,
        source: ActionSource,
        policy: &mut Option<OperatorAction>,
        status: &ProtocolStatus,
        failures: &[(u32, FailureReason)],
    ) {
        let env = &self.env;
        if let Some(human) = self.human.as_mut() {
            human.control_changed(env, source == ActionSource::Human);
        }
        if let Some(operator) = self.policy.as_mut() {
            let gained = source == ActionSource::Policy;
            operator.control_changed(env, gained);
            if gained && self.last_source != ActionSource::Idle {
                let mut again = operator.act(&OperatorContext {
                    env,
                    protocol: status,
                    in_control: true,
                    failures,
                    images: &self.latest_images,
                    last_command: self.last.driver.command,
                });
                // What the first proposal of the step marked is not lost with it.
                if let Some(first) = policy.take() {
                    let mut events = first.events;
                    events.append(&mut again.events);
                    again.events = events;
                }
                *policy = Some(again);
            }
        }
    }

    /// Waits for the images still being rendered and returns them.
    pub fn flush_cameras(&mut self) -> Result<Vec<CameraFrame>, CameraError> {
        match self.cameras.as_mut() {
            Some(feed) => feed.flush(),
            None => Ok(Vec::new()),
        }
    }

    /// Waits for images still in flight (they show the previous scene) and drops them; an
    /// error of the feed becomes a problem (the cameras stay on).
    pub fn drop_pending_images(&mut self) {
        self.latest_images.clear();
        if let Err(e) = self.flush_cameras() {
            self.problems.push(e.to_string());
        }
    }

    /// Problems met outside a step since the last call.
    pub fn take_problems(&mut self) -> Vec<String> {
        std::mem::take(&mut self.problems)
    }
}
