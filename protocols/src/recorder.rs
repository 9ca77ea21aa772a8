//! The engine's last stage: one episode being recorded. Every [`StepRecord`] becomes the
//! episode's messages (events, the step and its state topics, the monitor's sample, the
//! camera images), handed to the [`QueuedWriter`] that writes them on its own thread.

use std::collections::BTreeMap;
use std::path::Path;

use tandem_episode::{
    CameraFrame, EpisodeInfo, EpisodeMessage, Event, EventKind, FinishedEpisode, ImageKind, Label,
    QueueStats, QueuedWriter, Termination, WriteConfig, WriteError, WriterStopped,
};
use tandem_sim::env::Env;
use tandem_sim::rollout::Ending;
use tandem_sim::task::CameraSpec;

use crate::capture;
use crate::engine::StepRecord;

/// An episode file being recorded.
pub struct EpisodeRecorder {
    writer: QueuedWriter,
    phase: String,
    steps: u32,
    color_images: u64,
    cameras: usize,
}

impl EpisodeRecorder {
    /// Starts `<dir>/<info.episode_id>.mcap.part` with the robot's URDF and the calibration
    /// of every camera in `cameras`.
    pub fn start(
        dir: &Path,
        info: &EpisodeInfo,
        env: &Env,
        cameras: &[CameraSpec],
        config: &WriteConfig,
    ) -> Result<Self, WriteError> {
        let writer = QueuedWriter::start(dir, info, Some(&capture::robot_file(env)), config)?;
        let mut recorder = Self {
            writer,
            phase: String::new(),
            steps: 0,
            color_images: 0,
            cameras: cameras.len(),
        };
        for camera in cameras {
            let frame = capture::calibration(camera, 0, 0.0);
            // A writer that stopped already reports it at the first step.
            let _ = recorder
                .writer
                .send(EpisodeMessage::Calibration(Box::new(frame)));
        }
        Ok(recorder)
    }

    /// Records the step `env` has just taken: a phase-change event when the phase differs
    /// from the last step's, a failure event for a detected failure, the step's own events,
    /// the step with its state topics, the monitor's sample and the images.
    pub fn record(&mut self, env: &Env, record: &StepRecord) -> Result<(), WriterStopped> {
        let (step, t) = (record.step, record.t);
        if record.phase != self.phase {
            self.phase = record.phase.clone();
            self.event(step, t, EventKind::PhaseChange, self.phase.clone())?;
        }
        if let Some(failure) = record.status.failure {
            self.event(step, t, EventKind::Failure, failure.name().to_string())?;
        }
        for (kind, message) in &record.events {
            self.event(step, t, *kind, message.clone())?;
        }
        self.writer
            .send(EpisodeMessage::Step(Box::new(capture::step_frame(
                env, record,
            ))))?;
        if let Some(sample) = &record.monitor {
            self.writer.send(EpisodeMessage::Monitor(sample.clone()))?;
        }
        self.steps += 1;
        self.images(record.frames.clone())
    }

    /// Records an event (operator actions, protocol phases, failures).
    pub fn event(
        &mut self,
        step: u32,
        t: f64,
        kind: EventKind,
        message: String,
    ) -> Result<(), WriterStopped> {
        let phase = (!self.phase.is_empty()).then(|| self.phase.clone());
        self.writer.send(EpisodeMessage::Event(Event {
            step,
            t,
            kind,
            phase,
            message,
        }))
    }

    /// Records camera frames.
    pub fn images(&mut self, frames: Vec<CameraFrame>) -> Result<(), WriterStopped> {
        for frame in frames {
            if frame.kind == ImageKind::Color {
                self.color_images += 1;
            }
            self.writer.send(EpisodeMessage::Image(Box::new(frame)))?;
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
        self.writer.part_path()
    }

    /// The writer's queue statistics.
    pub fn stats(&self) -> QueueStats {
        self.writer.stats()
    }

    /// Writes the label and the protocol's checks, and publishes the file.
    pub fn finish(
        self,
        label: Label,
        checks: BTreeMap<String, String>,
    ) -> Result<FinishedEpisode, WriterStopped> {
        self.writer.finish(label, checks)
    }

    /// Drops the episode (its part file is removed).
    pub fn discard(self) -> Result<(), WriterStopped> {
        self.writer.discard()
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
