//! A data-collection session: an operator drives the task control step by control step, and
//! episodes are recorded on request, then reviewed (label confirmed, kept or discarded).
//!
//! This is the plain demo protocol; the guided protocols (VBT, DAgger) plug in as further
//! states of the same flow. The [`Session`] is single-threaded and knows nothing of windows;
//! [`runner`] steps it at the control rate on its own thread.
//!
//! Flow: *practice* (the operator drives, nothing is written) → **record** resets the task to
//! the next seed and writes every step → the episode ends (the task's predicates) or the
//! operator stops → *review*: the suggested label is confirmed or edited, and the episode is
//! kept or discarded → practice on a fresh reset.

pub mod operator;
pub mod runner;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use tandem_sim::env::Env;
use tandem_sim::rollout::{Ending, EpisodeTracker};
use tandem_sim::task::TaskStatus;

use crate::camera_feed::CameraFeed;
use crate::capture::StepInput;
use crate::episode::{CameraFrame, EventKind, FinishedEpisode, Label, Termination, WriteConfig};
use crate::recording::{Dataset, EpisodeRecording, suggested_label};
pub use operator::{ExpertOperator, Operator, OperatorAction, OperatorRequest};

/// The protocol name recorded by plain demo sessions.
pub const DEMO_PROTOCOL: &str = "demo";

/// What the session is doing.
#[derive(Clone, Debug, PartialEq)]
pub enum SessionState {
    /// The operator drives; nothing is recorded.
    Practice,
    /// The practice episode ended (shown until a reset or a recording).
    Ended(Ending),
    /// An episode is being recorded.
    Recording { steps: u32, started: Instant },
    /// A recorded episode waits for its label to be confirmed and to be kept or discarded.
    Review {
        suggested: Label,
        steps: u32,
        part: PathBuf,
    },
}

/// What the operator (or the UI) asks of the session.
#[derive(Clone, Debug, PartialEq)]
pub enum SessionRequest {
    StartRecording,
    StopRecording,
    ToggleRecording,
    /// Keep the reviewed episode (named by its part file, so a late click cannot act on
    /// another recording) with this label.
    Keep {
        part: PathBuf,
        label: Label,
    },
    /// Discard the reviewed episode named by its part file.
    Discard {
        part: PathBuf,
    },
    /// Start over from this seed, or the next one.
    Reset(Option<u64>),
}

/// A message for the operator: what was saved, what went wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct Notice {
    pub error: bool,
    pub text: String,
}

/// The last control step, for the HUD.
#[derive(Clone, Debug, Default)]
pub struct LastStep {
    pub action: OperatorAction,
    pub status: TaskStatus,
}

/// A session over one environment.
pub struct Session {
    env: Env,
    operator: Box<dyn Operator>,
    cameras: Option<Box<dyn CameraFeed>>,
    dataset: Dataset,
    write: WriteConfig,
    tracker: EpisodeTracker,
    state: SessionState,
    recording: Option<EpisodeRecording>,
    last: LastStep,
    latest_images: BTreeMap<String, CameraFrame>,
    notices: Vec<Notice>,
    saved: Arc<Vec<FinishedEpisode>>,
    unattended: bool,
    /// An episode of the current seed was recorded (the next recording takes the next seed).
    seed_recorded: bool,
}

impl Session {
    /// A session driving `env` (as reset) with `operator`, rendering `cameras` if given, and
    /// recording into `dataset`.
    pub fn new(
        env: Env,
        mut operator: Box<dyn Operator>,
        cameras: Option<Box<dyn CameraFeed>>,
        dataset: Dataset,
        write: WriteConfig,
    ) -> Self {
        operator.reset(&env);
        Self {
            env,
            operator,
            cameras,
            dataset,
            write,
            tracker: EpisodeTracker::default(),
            state: SessionState::Practice,
            recording: None,
            last: LastStep::default(),
            latest_images: BTreeMap::new(),
            notices: Vec::new(),
            saved: Arc::default(),
            unattended: false,
            seed_recorded: false,
        }
    }

    /// Unattended collection (the expert driving): every episode the task ends is kept with
    /// the suggested label and the next recording starts at once.
    pub fn set_unattended(&mut self, unattended: bool) {
        self.unattended = unattended;
    }

    /// The environment being driven.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// What the session is doing.
    pub fn state(&self) -> &SessionState {
        &self.state
    }

    /// Who drives (recorded as the episode's `operator`).
    pub fn operator_name(&self) -> String {
        self.operator.name()
    }

    /// The last control step's operator action and task status.
    pub fn last_step(&self) -> &LastStep {
        &self.last
    }

    /// The newest image of every camera.
    pub fn latest_images(&self) -> &BTreeMap<String, CameraFrame> {
        &self.latest_images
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

    /// Whether the robot is being stepped (not ended, not in review).
    pub fn is_running(&self) -> bool {
        matches!(
            self.state,
            SessionState::Practice | SessionState::Recording { .. }
        )
    }

    /// Swaps in a new environment (another task or robot) and its operator; refused while
    /// an episode is recorded or reviewed.
    pub fn replace(&mut self, env: Env, mut operator: Box<dyn Operator>) -> Result<(), String> {
        if self.recording.is_some() {
            return Err("finish the current recording before changing the task or robot".into());
        }
        self.drop_pending_images();
        operator.reset(&env);
        self.env = env;
        self.operator = operator;
        self.tracker = EpisodeTracker::default();
        self.last = LastStep::default();
        self.state = SessionState::Practice;
        self.seed_recorded = false;
        Ok(())
    }

    /// Swaps the operator (another device or the expert) without resetting.
    pub fn set_operator(&mut self, mut operator: Box<dyn Operator>) {
        operator.reset(&self.env);
        self.operator = operator;
    }

    /// Acts on a request.
    pub fn handle(&mut self, request: SessionRequest) {
        match request {
            SessionRequest::StartRecording => self.start_recording(),
            SessionRequest::StopRecording => self.stop_recording(),
            SessionRequest::ToggleRecording => match self.state {
                SessionState::Recording { .. } => self.stop_recording(),
                SessionState::Review { .. } => self.notice(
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
            SessionRequest::Reset(seed) => {
                if self.recording.is_some() {
                    self.notice(
                        false,
                        "stop and review the recording before resetting".into(),
                    );
                } else {
                    let seed = seed.unwrap_or(self.env.config().seed + 1);
                    self.reset(seed);
                }
            }
        }
    }

    /// Whether the episode in review is the one written to `part`.
    fn reviewing(&mut self, part: &std::path::Path) -> bool {
        let matches = matches!(&self.state, SessionState::Review { part: p, .. } if p == part);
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

    /// One control step: the operator acts, the task is evaluated, the cameras render, and
    /// when recording everything is written. Does nothing unless [`Self::is_running`].
    pub fn step(&mut self) {
        if !self.is_running() {
            // The robot is not stepped, but the operator's buttons (reset, record) still act.
            let requests = self.operator.requests();
            self.forward(requests);
            return;
        }
        let action = self.operator.act(&self.env);
        if action.pause {
            // The robot holds still and the episode waits for the operator's device.
            let requests = action.requests.clone();
            self.last.action = action;
            self.forward(requests);
            return;
        }
        let status = self.env.step(&action.command);
        let step_count = self.env.step_index();
        let ending = self
            .tracker
            .observe(step_count, status, action.give_up, self.env.max_steps());
        let step = step_count.saturating_sub(1);
        let t = self.env.time();
        let frames = match self.cameras.as_mut() {
            Some(feed) => match feed.capture(&self.env, step, t) {
                Ok(frames) => frames,
                Err(e) => {
                    self.notice(true, format!("{e}; cameras switched off"));
                    self.cameras = None;
                    Vec::new()
                }
            },
            None => Vec::new(),
        };
        for frame in &frames {
            self.latest_images
                .insert(frame.camera.clone(), frame.clone());
        }
        if let Some(recording) = self.recording.as_mut() {
            let width_target = self.env.gripper().map(|g| g.width_target()).unwrap_or(0.0);
            let executed = action.command.to_action(width_target).to_vec();
            let source = self.operator.source();
            let input = StepInput {
                policy_action: matches!(source, crate::episode::ActionSource::Policy)
                    .then(|| executed.clone()),
                human_action: matches!(source, crate::episode::ActionSource::Human)
                    .then(|| executed.clone()),
                action: executed,
                action_source: source,
                reward: if ending == Some(Ending::Success) {
                    1.0
                } else {
                    0.0
                },
                phase: action.phase.clone(),
                intervention: false,
                done: ending.is_some(),
            };
            let result = recording
                .step(&self.env, input, status.failure)
                .and_then(|()| recording.images(frames));
            if let Err(e) = result {
                self.notice(
                    true,
                    format!("recording stopped: {e}; the steps written so far are kept"),
                );
                // The writer stopped; what reached the file is recovered on the next start.
                self.recording = None;
                self.state = SessionState::Practice;
            }
        }
        let requests = action.requests.clone();
        self.last = LastStep { action, status };
        if let SessionState::Recording { steps, .. } = &mut self.state {
            *steps += 1;
        }
        if let Some(ending) = ending {
            match self.state {
                SessionState::Recording { .. } => {
                    self.review(Some(ending));
                    if self.unattended {
                        self.keep(suggested_label(ending, "task"));
                        self.start_recording();
                    }
                }
                _ => self.state = SessionState::Ended(ending),
            }
        }
        self.forward(requests);
    }

    /// Acts on the session requests an operator's buttons made.
    fn forward(&mut self, requests: Vec<OperatorRequest>) {
        for request in requests {
            self.handle(match request {
                OperatorRequest::ToggleRecording => SessionRequest::ToggleRecording,
                OperatorRequest::Reset => SessionRequest::Reset(None),
            });
        }
    }

    fn start_recording(&mut self) {
        if self.recording.is_some() {
            return;
        }
        // A seed is recorded once: the current one unless it was already recorded.
        let seed = if self.seed_recorded {
            self.env.config().seed + 1
        } else {
            self.env.config().seed
        };
        self.reset(seed);
        self.seed_recorded = true;
        let specs = self
            .cameras
            .as_ref()
            .map(|feed| feed.cameras(&self.env))
            .unwrap_or_default();
        let mut params = BTreeMap::new();
        if let Some(feed) = &self.cameras {
            params.insert("camera_source".to_string(), feed.name().to_string());
        }
        let info = self.dataset.episode_info(
            &self.env,
            &self.operator.name(),
            DEMO_PROTOCOL,
            params,
            specs.iter().map(|c| c.name.clone()).collect(),
        );
        match EpisodeRecording::start(&self.dataset.dir, &info, &self.env, &specs, &self.write) {
            Ok(recording) => {
                self.recording = Some(recording);
                self.state = SessionState::Recording {
                    steps: 0,
                    started: Instant::now(),
                };
            }
            Err(e) => self.notice(true, format!("cannot start recording: {e}")),
        }
    }

    fn stop_recording(&mut self) {
        if matches!(self.state, SessionState::Recording { .. }) {
            self.review(None);
        }
    }

    /// Ends the recording's stepping and waits for the operator's verdict.
    fn review(&mut self, ending: Option<Ending>) {
        let Some(recording) = self.recording.as_mut() else {
            return;
        };
        if let Some(feed) = self.cameras.as_mut() {
            match feed.flush() {
                Ok(frames) => {
                    if let Err(e) = recording.images(frames) {
                        self.notices.push(Notice {
                            error: true,
                            text: format!("writing the last images: {e}"),
                        });
                    }
                }
                Err(e) => self.notices.push(Notice {
                    error: true,
                    text: e.to_string(),
                }),
            }
        }
        let suggested = match ending {
            Some(ending) => suggested_label(ending, "task"),
            None => match self.tracker.failures.first() {
                Some(_) => suggested_label(self.tracker.ending_so_far(), "task"),
                None => Label {
                    success: false,
                    termination: Termination::Abort,
                    failure_reason: String::new(),
                    labeler: "task".into(),
                },
            },
        };
        if ending.is_none()
            && let Err(e) = recording.event(
                self.env.step_index().saturating_sub(1),
                self.env.time(),
                EventKind::OperatorStop,
                "stopped by the operator".into(),
            )
        {
            self.notices.push(Notice {
                error: true,
                text: e.to_string(),
            });
        }
        self.state = SessionState::Review {
            suggested,
            steps: recording.steps(),
            part: recording.part_path().to_path_buf(),
        };
    }

    fn keep(&mut self, label: Label) {
        let Some(recording) = self.recording.take() else {
            return;
        };
        match recording.finish(label) {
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
                Arc::make_mut(&mut self.saved).push(file);
            }
            Err(e) => self.notice(
                true,
                format!("saving failed: {e}; the recording is recovered on the next start"),
            ),
        }
        self.after_review();
    }

    fn discard(&mut self) {
        let Some(recording) = self.recording.take() else {
            return;
        };
        if let Err(e) = recording.discard() {
            self.notice(true, format!("discarding failed: {e}"));
        } else {
            self.notice(false, "episode discarded".into());
        }
        self.after_review();
    }

    fn after_review(&mut self) {
        let seed = self.env.config().seed + 1;
        self.reset(seed);
    }

    /// Waits for images still in flight (they show the previous scene) and drops them.
    fn drop_pending_images(&mut self) {
        if let Some(feed) = self.cameras.as_mut()
            && let Err(e) = feed.flush()
        {
            self.notices.push(Notice {
                error: true,
                text: e.to_string(),
            });
        }
        self.latest_images.clear();
    }

    fn reset(&mut self, seed: u64) {
        self.drop_pending_images();
        if seed != self.env.config().seed {
            self.seed_recorded = false;
        }
        match self.env.reset(seed) {
            Ok(()) => {
                self.operator.reset(&self.env);
                self.tracker = EpisodeTracker::default();
                self.last = LastStep::default();
                self.state = SessionState::Practice;
            }
            Err(e) => self.notice(true, format!("reset failed: {e}")),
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
