//! Episodes run without a window, through the same step engine: recorded into a dataset
//! (`tandem record`) or only run (`tandem run`, the benchmarks). Headless there is no one to
//! wait for, so an episode that pauses for a device, or whose cameras fail, is an error.

use tandem_episode::{FinishedEpisode, WriteConfig, WriteError, WriterStopped};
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

/// How a headless episode went.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// How it ended.
    pub ending: Ending,
    /// Control steps taken.
    pub steps: u32,
    /// Every failure the task detected, with its step.
    pub failures: Vec<(u32, FailureReason)>,
    /// `obs_state` of the last step, for consumers to check against.
    pub final_obs_state: Vec<f32>,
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
/// when given; `on_step` sees every step (to pace, print or count).
pub fn run_episode(
    engine: &mut Engine,
    mut recorder: Option<&mut EpisodeRecorder>,
    mut on_step: impl FnMut(&Engine, &StepRecord),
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
        on_step(engine, &record);
        if let Some(ending) = record.ending {
            return Ok(RunSummary {
                ending,
                steps: record.step + 1,
                failures: engine.failures().to_vec(),
                final_obs_state: record.obs_state,
                monitor_stopped,
            });
        }
    }
}

/// Runs `engine` (as reset) to the end of its episode and records it into `dataset`, with
/// the label the task suggests and the protocol's checks.
pub fn record_episode(
    engine: &mut Engine,
    dataset: &Dataset,
    config: &WriteConfig,
    on_step: impl FnMut(&Engine, &StepRecord),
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
    let file = recorder.finish(suggested_label(summary.ending, "task"), engine.checks())?;
    Ok(RecordedEpisode {
        file,
        summary,
        images,
    })
}
