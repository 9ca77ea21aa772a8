//! One episode being recorded, whoever drives: the step, phase and failure messages of every
//! control step and the camera images, through the [`Recorder`], into a [`Dataset`] folder.
//! Shared by the headless expert recordings and the app's sessions.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use tandem_sim::env::Env;
use tandem_sim::rollout::Ending;
use tandem_sim::task::{CameraSpec, FailureReason};

use crate::capture::{self, StepInput};
use crate::episode::{
    CameraFrame, DatasetDescription, DescriptionError, EpisodeInfo, EpisodeMessage, Event,
    EventKind, FinishedEpisode, ImageKind, Label, RecordError, Recorder, RecorderStats,
    RecoverError, Recovery, Termination, WriteConfig, WriteError, recover_folder,
};

/// Why a recording failed: it could not start, or writing stopped.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Start(#[from] WriteError),
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// An episode file being written.
pub struct EpisodeRecording {
    recorder: Recorder,
    phase: String,
    steps: u32,
    color_images: u64,
    cameras: usize,
}

impl EpisodeRecording {
    /// Starts `<dir>/<info.episode_id>.mcap.part` with the robot's URDF and the calibration
    /// of every camera in `cameras`.
    pub fn start(
        dir: &Path,
        info: &EpisodeInfo,
        env: &Env,
        cameras: &[CameraSpec],
        config: &WriteConfig,
    ) -> Result<Self, RecordingError> {
        let recorder = Recorder::start(dir, info, Some(&capture::robot_file(env)), config)?;
        let mut recording = Self {
            recorder,
            phase: String::new(),
            steps: 0,
            color_images: 0,
            cameras: cameras.len(),
        };
        for camera in cameras {
            let frame = capture::calibration(camera, 0, 0.0);
            recording
                .recorder
                .send(EpisodeMessage::Calibration(Box::new(frame)))?;
        }
        Ok(recording)
    }

    /// Records the control step `env` has just taken: a phase-change event when `input.phase`
    /// differs from the last step's, a failure event for `failure`, then the step itself.
    pub fn step(
        &mut self,
        env: &Env,
        input: StepInput,
        failure: Option<FailureReason>,
    ) -> Result<(), RecordError> {
        let step = env.step_index().saturating_sub(1);
        let t = env.time();
        if input.phase != self.phase {
            self.phase = input.phase.clone();
            self.event(step, t, EventKind::PhaseChange, self.phase.clone())?;
        }
        if let Some(failure) = failure {
            self.event(step, t, EventKind::Failure, failure.name().to_string())?;
        }
        self.recorder
            .send(EpisodeMessage::Step(Box::new(capture::step_frame(
                env, input,
            ))))?;
        self.steps += 1;
        Ok(())
    }

    /// Records an event (operator actions, protocol phases, failures).
    pub fn event(
        &mut self,
        step: u32,
        t: f64,
        kind: EventKind,
        message: String,
    ) -> Result<(), RecordError> {
        let phase = (!self.phase.is_empty()).then(|| self.phase.clone());
        self.recorder.send(EpisodeMessage::Event(Event {
            step,
            t,
            kind,
            phase,
            message,
        }))
    }

    /// Records camera frames (from a [`crate::camera_feed::CameraFeed`]).
    pub fn images(&mut self, frames: Vec<CameraFrame>) -> Result<(), RecordError> {
        for frame in frames {
            if frame.kind == ImageKind::Color {
                self.color_images += 1;
            }
            self.recorder.send(EpisodeMessage::Image(Box::new(frame)))?;
        }
        Ok(())
    }

    /// Steps recorded so far.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Colour images recorded per camera so far.
    pub fn images_per_camera(&self) -> u64 {
        self.color_images / self.cameras.max(1) as u64
    }

    /// Where the episode is being written.
    pub fn part_path(&self) -> &Path {
        self.recorder.part_path()
    }

    /// The writer's queue statistics.
    pub fn stats(&self) -> RecorderStats {
        self.recorder.stats()
    }

    /// Writes the label and publishes the file.
    pub fn finish(self, label: Label) -> Result<FinishedEpisode, RecordError> {
        self.recorder.finish(label)
    }

    /// Drops the episode (its part file is removed).
    pub fn discard(self) -> Result<(), RecordError> {
        self.recorder.discard()
    }
}

/// The label a task's predicates suggest for an episode that ended with `ending`.
pub fn suggested_label(ending: Ending, labeler: &str) -> Label {
    let (success, termination, failure_reason) = match ending {
        Ending::Success => (true, Termination::Success, String::new()),
        Ending::Failure(reason) => (false, Termination::Failure, reason.name().to_string()),
        Ending::Timeout => (false, Termination::Timeout, String::new()),
    };
    Label {
        success,
        termination,
        failure_reason,
        labeler: labeler.to_string(),
    }
}

/// A dataset folder episodes are recorded into.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub dir: PathBuf,
    /// The folder's name, recorded in every episode.
    pub name: String,
}

/// Why a dataset folder cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Description(#[from] DescriptionError),
}

impl Dataset {
    /// Opens (creating it if needed) the folder `dir`, recovers any interrupted recording in
    /// it and writes its `dataset.json` if it has none. Returns the recoveries made.
    pub fn open(
        dir: &Path,
        task: &str,
        protocol: &str,
    ) -> Result<(Self, Vec<Result<Recovery, RecoverError>>), DatasetError> {
        std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            action: "creating the dataset folder",
            source,
        })?;
        let recoveries = recover_folder(dir)?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "dataset".into());
        if DatasetDescription::read(dir)?.is_none() {
            DatasetDescription {
                name: name.clone(),
                task: task.into(),
                protocol: protocol.into(),
                round: 0,
                notes: String::new(),
            }
            .write(dir)?;
        }
        Ok((
            Self {
                dir: dir.to_path_buf(),
                name,
            },
            recoveries,
        ))
    }

    /// The `episode` record of a new episode of `env` (as reset), starting now.
    pub fn episode_info(
        &self,
        env: &Env,
        operator: &str,
        protocol: &str,
        protocol_params: BTreeMap<String, String>,
        cameras: Vec<String>,
    ) -> EpisodeInfo {
        let start_time_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let task = env.task().kind().name();
        let seed = env.config().seed;
        EpisodeInfo {
            episode_id: format!("{task}-{seed:05}-{:x}", start_time_ns / 1_000_000),
            dataset: self.name.clone(),
            task: task.into(),
            robot: env.description().name.clone(),
            protocol: protocol.into(),
            protocol_params,
            operator: operator.into(),
            seed,
            control_hz: env.config().control_hz,
            cameras,
            instruction: env.task().instruction().into(),
            start_time_ns,
            app_version: env!("CARGO_PKG_VERSION").into(),
        }
    }
}
