//! Recording the scripted expert's episodes headless (`tandem record`): the plain demo
//! protocol with the expert as the operator, every step, phase change and detected failure
//! written through the [`Recorder`].
//!
//! Reward (demo protocol): 1 on the step where the success predicate first holds, 0 otherwise.

use std::path::Path;

use tandem_sim::env::Env;
use tandem_sim::expert::Expert;
use tandem_sim::rollout::{Ending, EpisodeSummary, run_expert};

use crate::capture::{self, StepInput};
use crate::episode::{
    ActionSource, CameraFrame, EpisodeInfo, EpisodeMessage, Event, EventKind, FinishedEpisode,
    ImageKind, Label, RecordError, Recorder, Termination, WriteConfig, WriteError,
};
use crate::test_pattern;

/// Where camera images come from in a headless recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CameraSource {
    /// No images (until the renderer can run headless).
    #[default]
    None,
    /// Synthetic [`test_pattern`] frames for every task camera, for pipelines and benchmarks.
    TestPattern,
}

/// Why a headless recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Start(#[from] WriteError),
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// One recorded episode.
#[derive(Clone, Debug)]
pub struct RecordedEpisode {
    pub file: FinishedEpisode,
    pub summary: EpisodeSummary,
    /// `obs_state` of the last step, for consumers to check against.
    pub final_obs_state: Vec<f32>,
    /// Images written per camera.
    pub images: u64,
}

/// Runs `expert` on `env` (already reset) to the end of the episode and records it in `dir`.
/// `pace` is called after every step (to slow down to real time, or to show progress).
pub fn record_expert_episode(
    env: &mut Env,
    expert: &mut Expert,
    dir: &Path,
    info: &EpisodeInfo,
    config: &WriteConfig,
    cameras: CameraSource,
    mut pace: impl FnMut(u32),
) -> Result<RecordedEpisode, RecordingError> {
    let mut recorder = Recorder::start(dir, info, Some(&capture::robot_file(env)), config)?;
    let camera_specs = match cameras {
        CameraSource::None => Vec::new(),
        CameraSource::TestPattern => env.cameras(),
    };
    for camera in &camera_specs {
        let frame = capture::calibration(camera, 0, 0.0);
        recorder.send(EpisodeMessage::Calibration(Box::new(frame)))?;
    }
    let mut failed: Option<RecordError> = None;
    let mut phase = String::new();
    let mut final_obs_state = Vec::new();
    let mut images = 0;
    let summary = run_expert(env, expert, |report| {
        if failed.is_some() {
            return;
        }
        let env = report.env;
        let step = env.step_index().saturating_sub(1);
        let t = env.time();
        let mut messages = Vec::new();
        if report.action.phase != phase {
            phase = report.action.phase.to_string();
            messages.push(EpisodeMessage::Event(Event {
                step,
                t,
                kind: EventKind::PhaseChange,
                phase: Some(phase.clone()),
                message: String::new(),
            }));
        }
        if let Some(failure) = report.status.failure {
            messages.push(EpisodeMessage::Event(Event {
                step,
                t,
                kind: EventKind::Failure,
                phase: Some(phase.clone()),
                message: failure.name().to_string(),
            }));
        }
        let width_target = env.gripper().map(|g| g.width_target()).unwrap_or(0.0);
        let action = report.command.to_action(width_target).to_vec();
        let frame = capture::step_frame(
            env,
            StepInput {
                policy_action: Some(action.clone()),
                action,
                action_source: ActionSource::Policy,
                human_action: None,
                reward: if report.ending == Some(Ending::Success) {
                    1.0
                } else {
                    0.0
                },
                phase: phase.clone(),
                intervention: false,
                done: report.ending.is_some(),
            },
        );
        if report.ending.is_some() {
            final_obs_state = frame.step.obs_state.clone();
        }
        messages.push(EpisodeMessage::Step(Box::new(frame)));
        for camera in &camera_specs {
            images += 1;
            messages.push(EpisodeMessage::Image(Box::new(CameraFrame {
                camera: camera.name.clone(),
                kind: ImageKind::Color,
                step,
                t,
                image: test_pattern::image(
                    camera,
                    env.tcp_pose().translation.to_array(),
                    step,
                    test_pattern::RENDER_NOISE,
                ),
            })));
        }
        for message in messages {
            if let Err(e) = recorder.send(message) {
                failed = Some(e);
                return;
            }
        }
        pace(step);
    });
    if let Some(e) = failed {
        return Err(e.into());
    }
    let label = match summary.ending {
        Ending::Success => Label {
            success: true,
            termination: Termination::Success,
            failure_reason: String::new(),
            labeler: "task".into(),
        },
        Ending::Failure(reason) => Label {
            success: false,
            termination: Termination::Failure,
            failure_reason: reason.name().into(),
            labeler: "task".into(),
        },
        Ending::Timeout => Label {
            success: false,
            termination: Termination::Timeout,
            failure_reason: String::new(),
            labeler: "task".into(),
        },
    };
    let file = recorder.finish(label)?;
    Ok(RecordedEpisode {
        file,
        summary,
        final_obs_state,
        images: if camera_specs.is_empty() {
            0
        } else {
            images / camera_specs.len() as u64
        },
    })
}
