//! Recording the scripted expert's episodes headless (`tandem record`): the plain demo
//! protocol with the expert as the operator, every step, phase change, detected failure and
//! camera image written through an [`EpisodeRecording`].
//!
//! Reward (demo protocol): 1 on the step where the success predicate first holds, 0 otherwise.

use std::path::Path;

use tandem_sim::env::Env;
use tandem_sim::expert::Expert;
use tandem_sim::rollout::{Ending, EpisodeSummary, run_expert};

use crate::camera_feed::{CameraError, CameraFeed};
use crate::capture::StepInput;
use crate::episode::{ActionSource, EpisodeInfo, FinishedEpisode, RecordError, WriteConfig};
use crate::recording::{EpisodeRecording, RecordingError, suggested_label};

/// Why a headless recording failed.
#[derive(Debug, thiserror::Error)]
pub enum ExpertRecordingError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error(transparent)]
    Camera(#[from] CameraError),
}

impl From<RecordError> for ExpertRecordingError {
    fn from(error: RecordError) -> Self {
        Self::Recording(error.into())
    }
}

/// One recorded episode.
#[derive(Clone, Debug)]
pub struct RecordedEpisode {
    pub file: FinishedEpisode,
    pub summary: EpisodeSummary,
    /// `obs_state` of the last step, for consumers to check against.
    pub final_obs_state: Vec<f32>,
    /// Colour images written per camera.
    pub images: u64,
}

/// Runs `expert` on `env` (already reset) to the end of the episode and records it in `dir`,
/// with images from `cameras` if given. `pace` is called after every step (to slow down to
/// real time, or to show progress).
pub fn record_expert_episode(
    env: &mut Env,
    expert: &mut Expert,
    dir: &Path,
    info: &EpisodeInfo,
    config: &WriteConfig,
    mut cameras: Option<&mut dyn CameraFeed>,
    mut pace: impl FnMut(u32),
) -> Result<RecordedEpisode, ExpertRecordingError> {
    let specs = cameras
        .as_ref()
        .map(|feed| feed.cameras(env))
        .unwrap_or_default();
    let mut recording = EpisodeRecording::start(dir, info, env, &specs, config)?;
    let mut failed: Option<ExpertRecordingError> = None;
    let mut final_obs_state = Vec::new();
    let summary = run_expert(env, expert, |report| {
        if failed.is_some() {
            return;
        }
        let env = report.env;
        let step = env.step_index().saturating_sub(1);
        let width_target = env.gripper().map(|g| g.width_target()).unwrap_or(0.0);
        let action = report.command.to_action(width_target).to_vec();
        let input = StepInput {
            policy_action: Some(action.clone()),
            action,
            action_source: ActionSource::Policy,
            human_action: None,
            reward: if report.ending == Some(Ending::Success) {
                1.0
            } else {
                0.0
            },
            phase: report.action.phase.to_string(),
            intervention: false,
            done: report.ending.is_some(),
        };
        let result = recording
            .step(env, input, report.status.failure)
            .map_err(ExpertRecordingError::from)
            .and_then(|()| match cameras.as_deref_mut() {
                Some(feed) => {
                    let frames = feed.capture(env, step, env.time())?;
                    Ok(recording.images(frames)?)
                }
                None => Ok(()),
            });
        if let Err(e) = result {
            failed = Some(e);
            return;
        }
        if report.ending.is_some() {
            final_obs_state = env.observation().to_vector();
        }
        pace(step);
    });
    if let Some(e) = failed {
        return Err(e);
    }
    if let Some(feed) = cameras {
        recording.images(feed.flush()?)?;
    }
    let images = if specs.is_empty() {
        0
    } else {
        recording.images_per_camera()
    };
    let file = recording.finish(suggested_label(summary.ending, "task"))?;
    Ok(RecordedEpisode {
        file,
        summary,
        final_obs_state,
        images,
    })
}
