//! Episodes run without a window, through the same step engine: recorded into a dataset
//! (`tandem record`) or only run (`tandem run`, the benchmarks). Headless there is no one to
//! wait for, so an episode that pauses for a device, or whose cameras fail, is an error.

use tandem_episode::{EventKind, FinishedEpisode, WriteConfig, WriteError, WriterStopped};
use tandem_sim::rollout::Ending;
use tandem_sim::task::FailureReason;

use crate::dataset::Dataset;
use tandem_protocols::camera_feed::CameraError;
use tandem_protocols::engine::{Engine, StepRecord};
use tandem_protocols::monitor::MonitorStopped;
use tandem_protocols::recorder::{EpisodeRecorder, suggested_label};

/// Why a headless episode failed.
#[derive(Debug, thiserror::Error)]
pub enum HeadlessError {
    /// The episode file could not be started.
    #[error(transparent)]
    Start(#[from] WriteError),
    /// Writing stopped.
    #[error(transparent)]
    Writer(#[from] WriterStopped),
    /// The cameras failed.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The episode waited for a device, which headless never comes.
    #[error("the episode paused ({0}); headless runs have no device to wait for")]
    Paused(String),
}

/// What a headless run does after a step: go on, or end the episode where it stands (a
/// signal asked the command to stop). A step callback that returns nothing goes on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Next {
    /// Step on.
    #[default]
    Continue,
    /// End the episode after this step.
    Stop,
}

impl From<()> for Next {
    fn from((): ()) -> Self {
        Next::Continue
    }
}

/// How a headless episode went.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// How it ended (if [`Self::stopped`], how it stood when it was stopped).
    pub ending: Ending,
    /// The caller stopped it before the task ended it.
    pub stopped: bool,
    /// Control steps taken.
    pub steps: u32,
    /// Every failure the task detected, with its step.
    pub failures: Vec<(u32, FailureReason)>,
    /// `obs_state` of the last step, for consumers to check against.
    pub final_obs_state: Vec<f32>,
    /// Where a scripted driver stalled, when the episode timed out under one (the message
    /// of its `stalled` event).
    pub stalled: Option<String>,
    /// The monitor stopped during the episode (recorded as an event; the episode ran on
    /// without it). A headless command reports it and exits non-zero.
    pub monitor_stopped: Option<MonitorStopped>,
}

/// One recorded episode.
#[derive(Clone, Debug)]
pub struct RecordedEpisode {
    /// The file written.
    pub file: FinishedEpisode,
    /// How the episode went.
    pub summary: RunSummary,
    /// Colour images written per camera.
    pub images: u64,
}

/// Steps `engine` (as reset) to the end of its episode, recording every step into `recorder`
/// when given; `on_step` sees every step (to pace, print or count) and may stop the episode
/// there ([`Next::Stop`]).
pub fn run_episode<N: Into<Next>>(
    engine: &mut Engine,
    mut recorder: Option<&mut EpisodeRecorder>,
    mut on_step: impl FnMut(&Engine, &StepRecord) -> N,
) -> Result<RunSummary, HeadlessError> {
    let mut monitor_stopped = None;
    loop {
        let step = engine.step(recorder.as_deref_mut());
        if let Some(stopped) = step.monitor_stopped {
            monitor_stopped = Some(stopped);
        }
        if let Some(e) = step.recording_error {
            return Err(e.into());
        }
        if let Some(e) = step.camera_error {
            return Err(e.into());
        }
        let Some(record) = step.record else {
            return Err(HeadlessError::Paused(step.paused.unwrap_or_default()));
        };
        let next = on_step(engine, &record).into();
        let (ending, stopped) = match record.ending {
            Some(ending) => (ending, false),
            None if next == Next::Stop => (engine.ending_so_far(), true),
            None => continue,
        };
        return Ok(RunSummary {
            ending,
            stopped,
            steps: record.step + 1,
            failures: engine.failures().to_vec(),
            stalled: record
                .events
                .iter()
                .find(|(kind, _)| *kind == EventKind::Stalled)
                .map(|(_, message)| message.clone()),
            final_obs_state: record.obs_state,
            monitor_stopped,
        });
    }
}

/// Runs `engine` (as reset) to the end of its episode and records it into `dataset`, with
/// the label the task suggests and the protocol's checks. An episode `on_step` stops is kept
/// with every step taken, labelled as a window closed on a take ([`crate::closed_label`]),
/// with an `operator_stop` event saying why.
pub fn record_episode<N: Into<Next>>(
    engine: &mut Engine,
    dataset: &Dataset,
    config: &WriteConfig,
    on_step: impl FnMut(&Engine, &StepRecord) -> N,
) -> Result<RecordedEpisode, HeadlessError> {
    let specs = engine
        .cameras()
        .map(|feed| feed.cameras(engine.env()))
        .unwrap_or_default();
    let info = dataset.episode_info(engine, specs.iter().map(|c| c.name.clone()).collect());
    let mut recorder = EpisodeRecorder::start(&dataset.dir, &info, engine.env(), &specs, config)?;
    let summary = run_episode(engine, Some(&mut recorder), on_step)?;
    recorder.images(engine.flush_cameras()?)?;
    let images = if specs.is_empty() {
        0
    } else {
        recorder.images_per_camera()
    };
    let label = if summary.stopped {
        recorder.event(
            summary.steps - 1,
            engine.env().time(),
            EventKind::OperatorStop,
            "the command was asked to stop (SIGINT or SIGTERM)".into(),
        )?;
        crate::closed_label()
    } else {
        suggested_label(summary.ending, "task")
    };
    let file = recorder.finish(label, engine.checks())?;
    Ok(RecordedEpisode {
        file,
        summary,
        images,
    })
}
