//! An operator's data-collection session over the step engine: practice, record, review.
//!
//! Flow: *practice* (the engine steps, nothing is written) → **record** resets the task to
//! the next seed and records every step → the episode ends (the task's predicates, the
//! protocol) or the operator stops → *review*: the suggested label is confirmed or edited,
//! with the protocol's checks beside it, and the episode is kept or discarded → practice on a
//! fresh reset. The [`Session`] is single-threaded and knows nothing of windows; [`crate::runner`]
//! steps it at the control rate on its own thread.
//!
//! The episode being recorded or reviewed is owned by the stage the session is in
//! ([`Stage`]): no recorder outlives its episode, and no episode is open outside those two
//! stages. Its rewind history is [`crate::rewind`], the checks of kept episodes
//! [`crate::checks`].

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use tandem_episode::{
    Branch, EventKind, FinishedEpisode, Label, Termination, WriteConfig, WriterStopped,
};
use tandem_input::hub::InputHub;
use tandem_sim::env::Env;
use tandem_sim::rollout::Ending;

use crate::checks::ReplayChecks;
use crate::dataset::Dataset;
use crate::rewind::History;
use crate::spec::{MonitorInfo, SessionSpec};
use tandem_protocols::camera_feed::CameraFeed;
use tandem_protocols::engine::{Engine, EngineMoment, EngineStep};
use tandem_protocols::monitor::Monitor;
use tandem_protocols::operator::{OperatorRequest, Operators};
use tandem_protocols::protocol::Protocol;
use tandem_protocols::recorder::{EpisodeRecorder, suggested_label};

/// What the session is doing.
#[derive(Clone, Debug, PartialEq)]
pub enum SessionState {
    /// The operator drives; nothing is recorded.
    Practice,
    /// The practice episode ended (shown until a reset or a recording).
    Ended(Ending),
    /// An episode is being recorded.
    Recording {
        /// Steps recorded so far.
        steps: u32,
        /// When recording started.
        started: Instant,
    },
    /// A recorded episode waits for its label to be confirmed and to be kept or discarded.
    Review {
        /// The label the task's predicates suggest.
        suggested: Label,
        /// The protocol's checks of the episode (VBT valid?, near miss, interventions).
        checks: BTreeMap<String, String>,
        /// The checks whose value flags the episode.
        flagged: BTreeSet<String>,
        /// Steps recorded.
        steps: u32,
        /// The part file being reviewed.
        part: PathBuf,
    },
}

/// What the session is doing, owning the episode that is open.
enum Stage {
    /// Practice (`None`), or a practice episode that ended: nothing is written.
    Idle(Option<Ending>),
    /// An episode is being recorded into `recorder`.
    Recording {
        /// Its recorder.
        recorder: EpisodeRecorder,
        /// Steps recorded so far.
        steps: u32,
        /// When recording started.
        started: Instant,
    },
    /// A recorded episode waits for the operator's verdict.
    Review {
        /// Its recorder, to be finished (kept) or discarded.
        recorder: EpisodeRecorder,
        /// What the task and the protocol say of it.
        verdict: Verdict,
    },
}

/// What the task and the protocol say of a recorded episode, for its review.
struct Verdict {
    /// The label the task's predicates suggest.
    suggested: Label,
    /// The protocol's checks.
    checks: BTreeMap<String, String>,
    /// The checks whose value flags the episode.
    flagged: BTreeSet<String>,
}

/// What the operator (or the UI) asks of the session.
#[derive(Clone, Debug, PartialEq)]
pub enum SessionRequest {
    /// Start recording an episode.
    StartRecording,
    /// Stop recording and review.
    StopRecording,
    /// Start recording, or stop if recording.
    ToggleRecording,
    /// Keep the reviewed episode (named by its part file, so a late click cannot act on
    /// another recording) with this label.
    Keep {
        /// The part file in review.
        part: PathBuf,
        /// The confirmed label.
        label: Label,
    },
    /// Discard the reviewed episode named by its part file.
    Discard {
        /// The part file in review.
        part: PathBuf,
    },
    /// Start over from this seed, or the next one.
    Reset(Option<u64>),
    /// Move the dataset on to its next collection round (a policy was fitted on the rounds
    /// so far): the episodes recorded from now on are of that round.
    NextRound,
    /// Put the world back this many seconds (at most [`crate::REWIND_HISTORY_S`]). While
    /// recording, the rewound take goes on as an episode of its own, branched from the take
    /// before the rewind (which is closed as `abort`, reason `rewound`).
    Rewind(f32),
}

/// The failure reason of a take closed by a rewind while recording.
pub const REWOUND: &str = "rewound";

/// The failure reason of a take the session finished because it closed (the window, a
/// signal, the end of a scripted run) before the operator kept or discarded it.
pub const CLOSED: &str = "closed";

/// The label of a take finished because the session (or a headless command) closed before
/// anyone judged it: `abort`, reason [`CLOSED`], by the session.
pub fn closed_label() -> Label {
    Label {
        success: false,
        termination: Termination::Abort,
        failure_reason: CLOSED.into(),
        labeler: "session".into(),
    }
}

/// A message for the operator: what was saved, what went wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct Notice {
    /// Whether it reports a failure.
    pub error: bool,
    /// The message.
    pub text: String,
}

/// Why the session refused a change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SessionError {
    /// The task, robot or protocol cannot change while an episode is open.
    #[error("finish the current recording before changing the task, robot or protocol")]
    EpisodeOpen,
    /// The reset for the change failed.
    #[error("reset failed: {0}")]
    Reset(String),
}

/// A session over one step engine.
pub struct Session {
    engine: Engine,
    pub(crate) dataset: Dataset,
    pub(crate) write: WriteConfig,
    stage: Stage,
    pub(crate) notices: Vec<Notice>,
    pub(crate) saved: Arc<Vec<FinishedEpisode>>,
    unattended: bool,
    /// Unattended collection stops once this many episodes are kept (`--episodes N`): no
    /// take is started that the exit would leave unfinished.
    episode_limit: Option<usize>,
    /// An episode of the current seed was recorded (the next recording takes the next seed).
    seed_recorded: bool,
    /// The moments to rewind to.
    history: History,
    /// Whether a take closed by a rewind while recording is kept in the dataset (otherwise
    /// it goes to the trash, to restore from).
    keep_rewound: bool,
    /// A take a rewind closed, until its branch holds its steps.
    rewound_parent: Option<FinishedEpisode>,
    /// Determinism checks of saved episodes, running beside the session.
    replays: ReplayChecks,
    /// What the session was built from, when it was built from a spec (tests build engines
    /// of their own): what [`Session::configure`] changes.
    pub(crate) spec: Option<SessionSpec>,
    /// The person's devices, for the operators a reconfiguration builds.
    pub(crate) devices: Option<InputHub>,
    /// The monitor the engine runs, when it runs one from a file.
    pub(crate) monitor: Option<MonitorInfo>,
}

impl Session {
    /// A session stepping `engine`, recording into `dataset`.
    pub fn new(engine: Engine, dataset: Dataset, write: WriteConfig) -> Self {
        Self {
            engine,
            dataset,
            write,
            stage: Stage::Idle(None),
            notices: Vec::new(),
            saved: Arc::default(),
            unattended: false,
            episode_limit: None,
            seed_recorded: false,
            history: History::default(),
            keep_rewound: false,
            rewound_parent: None,
            replays: ReplayChecks::default(),
            spec: None,
            devices: None,
            monitor: None,
        }
    }

    /// What the session was built from (`None` for an engine assembled by hand).
    pub fn spec(&self) -> Option<&SessionSpec> {
        self.spec.as_ref()
    }

    /// The monitor the engine runs from a file, if it runs one.
    pub fn monitor(&self) -> Option<&MonitorInfo> {
        self.monitor.as_ref()
    }

    /// Keeps the takes a rewind closes while recording in the dataset, instead of moving
    /// them to its trash.
    pub fn set_keep_rewound(&mut self, keep: bool) {
        self.keep_rewound = keep;
    }

    /// Unattended collection (scripted operators): every episode that ends is kept with the
    /// suggested label and the next recording starts at once.
    pub fn set_unattended(&mut self, unattended: bool) {
        self.unattended = unattended;
    }

    /// Unattended collection starts no recording once `limit` episodes are kept.
    pub fn set_episode_limit(&mut self, limit: Option<usize>) {
        self.episode_limit = limit;
    }

    /// The step engine.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The environment being driven.
    pub fn env(&self) -> &Env {
        self.engine.env()
    }

    /// What the session is doing.
    pub fn state(&self) -> SessionState {
        match &self.stage {
            Stage::Idle(None) => SessionState::Practice,
            Stage::Idle(Some(ending)) => SessionState::Ended(*ending),
            Stage::Recording { steps, started, .. } => SessionState::Recording {
                steps: *steps,
                started: *started,
            },
            Stage::Review { recorder, verdict } => SessionState::Review {
                suggested: verdict.suggested.clone(),
                checks: verdict.checks.clone(),
                flagged: verdict.flagged.clone(),
                steps: recorder.steps(),
                part: recorder.part_path().to_path_buf(),
            },
        }
    }

    /// Notices not yet taken by the UI.
    pub fn take_notices(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.notices)
    }

    /// Episodes kept so far.
    pub fn saved(&self) -> &[FinishedEpisode] {
        &self.saved
    }

    /// The dataset episodes go to.
    pub fn dataset(&self) -> &Dataset {
        &self.dataset
    }

    /// Whether a rewound take's file is still being given its parent's steps (on a thread;
    /// the take is recorded on meanwhile).
    pub fn copying_prefix(&self) -> bool {
        self.recorder().is_some_and(EpisodeRecorder::copying)
    }

    /// Whether the robot is being stepped (not ended, not in review).
    pub fn is_running(&self) -> bool {
        matches!(self.stage, Stage::Idle(None) | Stage::Recording { .. })
    }

    /// The open episode's recorder (recording or in review).
    fn recorder(&self) -> Option<&EpisodeRecorder> {
        match &self.stage {
            Stage::Recording { recorder, .. } | Stage::Review { recorder, .. } => Some(recorder),
            Stage::Idle(_) => None,
        }
    }

    /// The open episode's recorder, to write to.
    fn recorder_mut(&mut self) -> Option<&mut EpisodeRecorder> {
        match &mut self.stage {
            Stage::Recording { recorder, .. } | Stage::Review { recorder, .. } => Some(recorder),
            Stage::Idle(_) => None,
        }
    }

    /// Closes the stage: back to practice, with the open episode's recorder (and its
    /// verdict, if it was in review) handed out to be finished or discarded.
    fn close_stage(&mut self) -> Option<(EpisodeRecorder, Option<Verdict>)> {
        match std::mem::replace(&mut self.stage, Stage::Idle(None)) {
            Stage::Recording { recorder, .. } => Some((recorder, None)),
            Stage::Review { recorder, verdict } => Some((recorder, Some(verdict))),
            Stage::Idle(ending) => {
                self.stage = Stage::Idle(ending);
                None
            }
        }
    }

    /// Drives another environment (task or robot) under `protocol` with its operators;
    /// refused while an episode is recorded or reviewed.
    pub fn replace(
        &mut self,
        env: Env,
        protocol: Box<dyn Protocol>,
        operators: Operators,
    ) -> Result<(), SessionError> {
        if self.has_episode_open() {
            return Err(SessionError::EpisodeOpen);
        }
        self.engine.replace(env, protocol, operators);
        self.after_change();
        Ok(())
    }

    /// Runs another protocol with its operators; refused while an episode is open.
    pub fn set_protocol(
        &mut self,
        protocol: Box<dyn Protocol>,
        operators: Operators,
    ) -> Result<(), SessionError> {
        if self.has_episode_open() {
            return Err(SessionError::EpisodeOpen);
        }
        self.engine
            .set_protocol(protocol, operators)
            .map_err(|e| SessionError::Reset(e.to_string()))?;
        self.after_change();
        Ok(())
    }

    /// Swaps the operators (another device, or the scripted ones) without resetting.
    pub fn set_operators(&mut self, operators: Operators) {
        self.engine.set_operators(operators);
    }

    /// Runs `monitor` from the next step on.
    pub fn set_monitor(&mut self, monitor: Box<dyn Monitor>) {
        self.engine.set_monitor(monitor);
        self.monitor = None;
    }

    /// Renders `cameras` at every step from now on (not while an episode is open: its
    /// cameras were recorded in its `episode` record).
    pub fn set_cameras(
        &mut self,
        cameras: Option<Box<dyn CameraFeed>>,
    ) -> Result<(), SessionError> {
        if self.has_episode_open() {
            return Err(SessionError::EpisodeOpen);
        }
        self.engine.set_cameras(cameras);
        Ok(())
    }

    /// Whether an episode is being recorded or reviewed (the task, robot and protocol cannot
    /// change then).
    pub fn has_episode_open(&self) -> bool {
        self.recorder().is_some()
    }

    fn after_change(&mut self) {
        self.history.clear();
        self.take_engine_problems();
        self.stage = Stage::Idle(None);
        self.seed_recorded = false;
    }

    /// Moves the dataset on to its next round, unless an episode is open (it would be
    /// recorded as one round and kept as the next).
    fn next_round(&mut self) {
        if self.has_episode_open() {
            self.notice(
                true,
                "finish the current recording before the next round starts".into(),
            );
            return;
        }
        match self.dataset.next_round() {
            Ok(round) => self.notice(
                false,
                format!("round {round}: the episodes recorded from now on are of round {round}"),
            ),
            Err(e) => self.notice(true, e.to_string()),
        }
    }

    /// Acts on a request.
    pub fn handle(&mut self, request: SessionRequest) {
        match request {
            SessionRequest::StartRecording => self.start_recording(),
            SessionRequest::StopRecording => self.stop_recording(),
            SessionRequest::ToggleRecording => match self.stage {
                Stage::Recording { .. } => self.stop_recording(),
                Stage::Review { .. } => self.notice(
                    false,
                    "keep or discard the recorded episode before recording another".into(),
                ),
                _ => self.start_recording(),
            },
            SessionRequest::Keep { part, label } => {
                if self.reviewing(&part) {
                    self.keep(label);
                }
            }
            SessionRequest::Discard { part } => {
                if self.reviewing(&part) {
                    self.discard();
                }
            }
            SessionRequest::NextRound => self.next_round(),
            SessionRequest::Rewind(seconds) => self.rewind(seconds),
            SessionRequest::Reset(seed) => {
                if self.has_episode_open() {
                    self.notice(
                        false,
                        "stop and review the recording before resetting".into(),
                    );
                } else {
                    let seed = seed.unwrap_or(self.env().config().seed + 1);
                    self.reset(seed);
                }
            }
        }
    }

    /// Whether the episode in review is the one written to `part`.
    fn reviewing(&mut self, part: &Path) -> bool {
        let matches = matches!(
            &self.stage,
            Stage::Review { recorder, .. } if recorder.part_path() == part
        );
        if !matches {
            self.notice(
                false,
                format!(
                    "{} is not the episode in review; nothing done",
                    part.display()
                ),
            );
        }
        matches
    }

    /// One control step of the engine, recorded when recording. While nothing runs (an
    /// episode over, or in review) only the operators' buttons are read, so reset and
    /// record still act.
    pub fn step(&mut self) {
        for notice in self.replays.finished() {
            self.notice(notice.error, notice.text);
        }
        self.settle_rewound(false);
        if !self.is_running() {
            let requests = self.engine.idle_requests();
            self.forward(requests);
            return;
        }
        let EngineStep {
            record,
            paused: _,
            requests,
            camera_error,
            recording_error,
            monitor_stopped,
        } = {
            let recorder = match &mut self.stage {
                Stage::Recording { recorder, .. } => Some(recorder),
                _ => None,
            };
            self.engine.step(recorder)
        };
        if let Some(e) = camera_error {
            self.notice(true, format!("{e}; cameras switched off"));
        }
        if let Some(stopped) = monitor_stopped {
            self.notice(
                true,
                format!("{stopped}; it says nothing more this episode (an event in the file)"),
            );
        }
        if let Some(e) = recording_error {
            self.notice(true, format!("{e}; the steps written so far are kept"));
            // The writer stopped; what reached the file is recovered on the next start.
            self.close_stage();
            self.settle_rewound(false);
        }
        if let Some(record) = record {
            if let Stage::Recording { steps, .. } = &mut self.stage {
                *steps += 1;
            }
            let hz = self.engine.env().config().control_hz;
            self.history.remember(self.engine.moment(), hz);
            for (kind, message) in &record.events {
                if *kind == EventKind::Stalled {
                    // An outcome, not a fault of the app (an injected timeout is asked for).
                    self.notice(false, format!("timeout: {message}"));
                }
            }
            if let Some(ending) = record.ending {
                match self.stage {
                    Stage::Recording { .. } => {
                        self.review(Some(ending), "");
                        if self.unattended {
                            self.keep(suggested_label(ending, "task"));
                            if self.episode_limit.is_none_or(|n| self.saved.len() < n) {
                                self.start_recording();
                            }
                        }
                    }
                    // Practice that ran out of steps starts again from its reset, said, so
                    // someone trying the keys is never left at a dead end; a success or a
                    // failure stays on screen until reset.
                    _ if ending == Ending::Timeout => {
                        let seed = self.env().config().seed;
                        let limit = self.env().max_steps();
                        self.reset(seed);
                        self.notice(
                            false,
                            format!(
                                "practice ran its {limit} steps without recording: the scene is reset (Enter records an episode)"
                            ),
                        );
                    }
                    _ => self.stage = Stage::Idle(Some(ending)),
                }
            }
        }
        self.forward(requests);
    }

    /// Acts on the session requests an operator's buttons made.
    fn forward(&mut self, requests: Vec<OperatorRequest>) {
        for request in requests {
            match request {
                OperatorRequest::ToggleRecording => self.handle(SessionRequest::ToggleRecording),
                OperatorRequest::Reset => self.handle(SessionRequest::Reset(None)),
                OperatorRequest::NextPhase | OperatorRequest::Takeover => {}
            }
        }
    }

    fn start_recording(&mut self) {
        if self.has_episode_open() {
            return;
        }
        // A seed is recorded once: the current one unless it was already recorded.
        let seed = if self.seed_recorded {
            self.env().config().seed + 1
        } else {
            self.env().config().seed
        };
        self.reset(seed);
        self.seed_recorded = true;
        let specs = self
            .engine
            .cameras()
            .map(|feed| feed.cameras(self.engine.env()))
            .unwrap_or_default();
        let info = self
            .dataset
            .episode_info(&self.engine, specs.iter().map(|c| c.name.clone()).collect());
        match EpisodeRecorder::start(
            &self.dataset.dir,
            &info,
            self.engine.env(),
            &specs,
            &self.write,
        ) {
            Ok(recorder) => {
                self.stage = Stage::Recording {
                    recorder,
                    steps: 0,
                    started: Instant::now(),
                };
            }
            Err(e) => self.notice(true, format!("cannot start recording: {e}")),
        }
    }

    fn stop_recording(&mut self) {
        if matches!(self.stage, Stage::Recording { .. }) {
            self.review(None, "stopped by the operator");
        }
    }

    /// The session ends (the window closes, a signal, the end of a scripted run): an open
    /// take is finished in the dataset labelled `abort` (reason `closed`) with every step
    /// recorded, and the determinism checks still running are waited for, so a clean exit
    /// leaves no `.mcap.part` and no `.mcap.relabel` behind.
    pub fn close(&mut self) {
        if matches!(self.stage, Stage::Recording { .. }) {
            self.review(None, "the session closed while recording");
        }
        if matches!(self.stage, Stage::Review { .. }) {
            self.keep(closed_label());
        }
        let checked = self.replays.wait();
        for notice in checked {
            self.notice(notice.error, notice.text);
        }
    }

    /// Ends the recording's stepping and waits for the operator's verdict; without an
    /// `ending` the take was stopped, and an event says why (`stopped_because`).
    fn review(&mut self, ending: Option<Ending>, stopped_because: &str) {
        if !matches!(self.stage, Stage::Recording { .. }) {
            return;
        }
        let flushed = self.engine.flush_cameras();
        let last_step = self.env().step_index().saturating_sub(1);
        let time = self.env().time();
        let suggested = match ending {
            Some(ending) => suggested_label(ending, "task"),
            None if !self.engine.failures().is_empty() => {
                suggested_label(self.engine.ending_so_far(), "task")
            }
            None => Label {
                success: false,
                termination: Termination::Abort,
                failure_reason: String::new(),
                labeler: "task".into(),
            },
        };
        let verdict = Verdict {
            suggested,
            checks: self.engine.checks(),
            flagged: self.engine.protocol_status().flagged,
        };
        let Some((mut recorder, _)) = self.close_stage() else {
            return;
        };
        let mut problems = Vec::new();
        match flushed {
            Ok(frames) => {
                if let Err(e) = recorder.images(frames) {
                    problems.push(format!("writing the last images: {e}"));
                }
            }
            Err(e) => problems.push(e.to_string()),
        }
        if ending.is_none()
            && let Err(e) = recorder.event(
                last_step,
                time,
                EventKind::OperatorStop,
                stopped_because.into(),
            )
        {
            problems.push(e.to_string());
        }
        self.stage = Stage::Review { recorder, verdict };
        for problem in problems {
            self.notice(true, problem);
        }
    }

    /// Puts the world back `seconds` (to the oldest moment kept, if that is nearer); while
    /// recording, the take goes on as a branch of its own.
    fn rewind(&mut self, seconds: f32) {
        if matches!(self.stage, Stage::Review { .. }) {
            self.notice(
                false,
                "keep or discard the recorded episode before rewinding".into(),
            );
            return;
        }
        let now = self.engine.env().step_index();
        let back = (seconds.max(0.0) * self.engine.env().config().control_hz as f32).round() as u32;
        let Some(moment) = self.history.back(now, back) else {
            self.notice(false, "nothing to rewind to yet".into());
            return;
        };
        if self.has_episode_open() {
            self.branch(&moment);
        } else {
            self.engine.rewind(&moment);
            self.stage = Stage::Idle(None);
        }
        let period = self.engine.env().control_period();
        self.notice(
            false,
            format!(
                "rewound {:.1} s to step {}",
                (now - moment.step()) as f32 * period,
                moment.step()
            ),
        );
    }

    /// Closes the take being recorded as `abort` (reason `rewound`), rewinds to `moment`
    /// and goes on recording the take as a new episode whose file starts with the closed
    /// take's steps before `moment`. The closed take goes to the trash unless
    /// [`Session::set_keep_rewound`] said to keep it.
    fn branch(&mut self, moment: &EngineMoment) {
        // A branch still being given its parent's steps finishes that first.
        self.settle_rewound(true);
        let started = match self.stage {
            Stage::Recording { started, .. } => started,
            _ => Instant::now(),
        };
        let Some((mut parent, _)) = self.close_stage() else {
            return;
        };
        let at = moment.step();
        let specs = self
            .engine
            .cameras()
            .map(|feed| feed.cameras(self.engine.env()))
            .unwrap_or_default();
        let mut info = self
            .dataset
            .episode_info(&self.engine, specs.iter().map(|c| c.name.clone()).collect());
        info.start_time_ns = parent.info().start_time_ns;
        if info.episode_id == parent.info().episode_id {
            // Rewound within the millisecond the take started in.
            info.episode_id.push_str("-branch");
        }
        info.branch = Some(Branch {
            of: parent.info().episode_id.clone(),
            step: at,
        });
        // The take before the rewind ends where it is, with its last images.
        let mut problems = Vec::new();
        match self.engine.flush_cameras() {
            Ok(frames) => {
                if let Err(e) = parent.images(frames) {
                    problems.push(format!("writing the last images: {e}"));
                }
            }
            Err(e) => problems.push(e.to_string()),
        }
        let last = self.env().step_index().saturating_sub(1);
        if let Err(e) = parent.event(
            last,
            self.env().time(),
            EventKind::Rewind,
            format!(
                "rewound to step {at}; the take goes on as {}",
                info.episode_id
            ),
        ) {
            problems.push(e.to_string());
        }
        for problem in problems {
            self.notice(true, problem);
        }
        let label = Label {
            success: false,
            termination: Termination::Abort,
            failure_reason: REWOUND.into(),
            labeler: parent.info().operator.clone(),
        };
        let parent_id = parent.info().episode_id.clone();
        let closed = match parent.finish(label, self.engine.checks()) {
            Ok(file) => file,
            Err(e) => {
                self.notice(
                    true,
                    format!(
                        "closing the take before the rewind failed: {e}; it is recovered on the next start, and the rewound take is not recorded"
                    ),
                );
                self.engine.rewind(moment);
                return;
            }
        };
        self.engine.rewind(moment);
        let t = self.env().time();
        let phase = self.engine.protocol_status().phase;
        match EpisodeRecorder::branch(
            &closed.path,
            &self.dataset.dir,
            &info,
            self.engine.env(),
            &specs,
            &self.write,
            phase,
        ) {
            Ok(mut recorder) => {
                let marked = recorder.event(
                    at,
                    t,
                    EventKind::Rewind,
                    format!("branched from {parent_id} at step {at}"),
                );
                if let Err(e) = marked {
                    self.notice(true, e.to_string());
                }
                self.stage = Stage::Recording {
                    recorder,
                    steps: at,
                    started,
                };
                // The parent is trashed (or kept) once the branch holds its steps.
                self.rewound_parent = Some(closed);
                self.settle_rewound(false);
            }
            Err(e) => {
                self.notice(
                    true,
                    format!(
                        "the rewound take cannot be recorded as its own episode: {e}; the take before the rewind is kept"
                    ),
                );
                self.saved_file(closed);
            }
        }
    }

    /// Decides the fate of the take a rewind closed, once its branch holds its steps (or
    /// could not be given them; `wait`: until then): to the trash, or kept with
    /// [`Session::set_keep_rewound`]. A branch whose copy failed is discarded, and the take
    /// before the rewind is kept, so the steps exist once.
    fn settle_rewound(&mut self, wait: bool) {
        if self.rewound_parent.is_none() {
            return;
        }
        let copied = match self.recorder_mut() {
            Some(recorder) if wait => Some(recorder.wait_for_prefix()),
            Some(recorder) => recorder.prefix_copied(),
            // The branch's recording stopped (a write error): the parent stays.
            None => Some(Err(WriterStopped {
                path: PathBuf::new(),
                message: "the branch's recording stopped".into(),
            })),
        };
        let Some(copied) = copied else {
            return;
        };
        let Some(parent) = self.rewound_parent.take() else {
            return;
        };
        let parent_id = parent
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        match copied {
            Err(e) => {
                if let Some((recorder, _)) = self.close_stage() {
                    let _ = recorder.discard();
                }
                self.notice(
                    true,
                    format!(
                        "the rewound take could not be given the steps before the rewind ({e}); it is discarded, and the take before the rewind is kept"
                    ),
                );
                self.saved_file(parent);
            }
            Ok(()) if self.keep_rewound => {
                self.notice(
                    false,
                    format!("kept the take before the rewind: {}", parent.path.display()),
                );
                self.saved_file(parent);
            }
            Ok(()) => match tandem_episode::trash::discard(&parent.path) {
                Ok(_) => self.notice(
                    false,
                    format!(
                        "the take before the rewind ({parent_id}) is in the trash: restore it from the Trash view of Episodes… (B)"
                    ),
                ),
                Err(e) => {
                    self.notice(
                        true,
                        format!("moving the take before the rewind to the trash: {e}; it is kept"),
                    );
                    self.saved_file(parent);
                }
            },
        }
    }

    fn keep(&mut self, label: Label) {
        let had = self.has_episode_open();
        self.settle_rewound(true);
        let Some((recorder, verdict)) = self.close_stage() else {
            // A branch whose copy failed was discarded just now: on to the next episode.
            if had {
                self.after_review();
            }
            return;
        };
        let checks = match verdict {
            Some(verdict) => verdict.checks,
            None => self.engine.checks(),
        };
        match recorder.finish(label, checks) {
            Ok(file) => {
                self.notice(
                    false,
                    format!(
                        "saved {} ({} steps, {})",
                        file.path.display(),
                        file.outcome.num_steps,
                        file.outcome.termination.name()
                    ),
                );
                self.saved_file(file);
            }
            Err(e) => self.notice(
                true,
                format!("saving failed: {e}; the recording is recovered on the next start"),
            ),
        }
        self.after_review();
    }

    /// Counts a file kept in the dataset and starts its determinism check, on a thread of
    /// its own: the next recording never waits for it, and a failed check leaves the file as
    /// it was.
    fn saved_file(&mut self, file: FinishedEpisode) {
        self.replays.start(file.path.clone());
        Arc::make_mut(&mut self.saved).push(file);
    }

    fn discard(&mut self) {
        let had = self.has_episode_open();
        self.settle_rewound(true);
        let Some((recorder, _)) = self.close_stage() else {
            // A branch whose copy failed was discarded just now: on to the next episode.
            if had {
                self.after_review();
            }
            return;
        };
        if let Err(e) = recorder.discard() {
            self.notice(true, format!("discarding failed: {e}"));
        } else {
            self.notice(false, "episode discarded".into());
        }
        self.after_review();
    }

    fn after_review(&mut self) {
        let seed = self.env().config().seed + 1;
        self.reset(seed);
    }

    fn reset(&mut self, seed: u64) {
        if seed != self.env().config().seed {
            self.seed_recorded = false;
        }
        self.history.clear();
        match self.engine.reset(seed) {
            Ok(()) => self.stage = Stage::Idle(None),
            Err(e) => self.notice(true, format!("reset failed: {e}")),
        }
        self.take_engine_problems();
    }

    fn take_engine_problems(&mut self) {
        for problem in self.engine.take_problems() {
            self.notice(true, problem);
        }
    }

    fn notice(&mut self, error: bool, text: String) {
        if error {
            tracing::error!("{text}");
        } else {
            tracing::info!("{text}");
        }
        self.notices.push(Notice { error, text });
    }
}
