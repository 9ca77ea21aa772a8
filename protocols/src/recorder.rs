//! The engine's last stage: one episode being recorded. Every [`StepRecord`] becomes the
//! episode's messages (events, the step and its state topics, the monitor's sample, the
//! camera images), handed to the [`QueuedWriter`] that writes them on its own thread.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use tandem_episode::{
    BranchError, CameraFrame, EpisodeFile, EpisodeInfo, EpisodeMessage, Event, EventKind,
    FinishedEpisode, ImageKind, Label, Prefix, QueueStats, QueuedWriter, Termination, WriteConfig,
    WriteError, WriterStopped, copy_prefix,
};
use tandem_sim::env::Env;
use tandem_sim::rollout::Ending;
use tandem_sim::task::CameraSpec;

use crate::capture;
use crate::engine::StepRecord;

/// An episode file being recorded.
pub struct EpisodeRecorder {
    writer: Writer,
    part_path: PathBuf,
    info: EpisodeInfo,
    phase: String,
    steps: u32,
    color_images: u64,
    cameras: usize,
}

/// The recorder's writer, or the thread copying a branch's prefix into it (the session
/// steps on meanwhile; what it records waits here, in order).
enum Writer {
    Ready(QueuedWriter),
    Copying {
        thread: JoinHandle<Option<(QueuedWriter, Result<Prefix, BranchError>)>>,
        before_step: u32,
        pending: Vec<EpisodeMessage>,
    },
    /// The copy failed: nothing more is written; the writer, if the copy gave it back, is
    /// kept so the branch can still be discarded.
    Stopped {
        writer: Option<QueuedWriter>,
        error: WriterStopped,
    },
}

impl Writer {
    fn stopped(path: &Path, message: String) -> Self {
        Writer::Stopped {
            writer: None,
            error: stopped(path, message),
        }
    }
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
            part_path: writer.part_path().to_path_buf(),
            writer: Writer::Ready(writer),
            info: info.clone(),
            phase: String::new(),
            steps: 0,
            color_images: 0,
            cameras: cameras.len(),
        };
        for camera in cameras {
            let frame = capture::calibration(camera, 0, 0.0);
            // A writer that stopped already reports it at the first step.
            let _ = recorder.send(EpisodeMessage::Calibration(Box::new(frame)));
        }
        Ok(recorder)
    }

    /// Starts a rewound take's file (`info` names its parent and branch step) for `env` as
    /// rewound, whose protocol is in `phase`: the robot and the calibrations as
    /// [`EpisodeRecorder::start`] writes them, then the parent's steps before the branch step
    /// read back from the finished `parent` on a thread of its own, so the take goes on at
    /// once (its steps are written after the copy, in order).
    pub fn branch(
        parent: &Path,
        dir: &Path,
        info: &EpisodeInfo,
        env: &Env,
        cameras: &[CameraSpec],
        config: &WriteConfig,
        phase: String,
    ) -> Result<Self, BranchError> {
        let before_step = info.branch.as_ref().map_or(0, |b| b.step);
        // Opened here, so the parent may go to the trash while it is copied.
        let parent = EpisodeFile::open(parent)?;
        let mut recorder = Self::start(dir, info, env, cameras, config)?;
        if let Writer::Ready(writer) = std::mem::replace(
            &mut recorder.writer,
            Writer::stopped(&recorder.part_path, "replaced".into()),
        ) {
            // The writer goes to the copying thread through a channel, so that if the thread
            // cannot be started it is still here to be discarded.
            let (sender, receiver) = std::sync::mpsc::sync_channel::<QueuedWriter>(1);
            let spawned = std::thread::Builder::new()
                .name("branch-prefix".into())
                .spawn(move || {
                    let mut writer = receiver.recv().ok()?;
                    let copied = copy_prefix(&parent, before_step, &mut writer);
                    Some((writer, copied))
                });
            let thread = match spawned {
                Ok(thread) => thread,
                Err(e) => {
                    let _ = writer.discard();
                    return Err(BranchError::Thread(e.to_string()));
                }
            };
            if let Err(std::sync::mpsc::SendError(writer)) = sender.send(writer) {
                let _ = writer.discard();
                return Err(BranchError::Thread("it ended before it started".into()));
            }
            recorder.writer = Writer::Copying {
                thread,
                before_step,
                pending: Vec::new(),
            };
        }
        recorder.steps = before_step;
        recorder.phase = phase;
        Ok(recorder)
    }

    /// Hands `message` to the writer, or keeps it until the prefix is copied.
    fn send(&mut self, message: EpisodeMessage) -> Result<(), WriterStopped> {
        self.settle(false)?;
        match &mut self.writer {
            Writer::Ready(writer) => writer.send(message),
            Writer::Copying { pending, .. } => {
                pending.push(message);
                Ok(())
            }
            Writer::Stopped { error, .. } => Err(error.clone()),
        }
    }

    /// Takes the writer back from a finished prefix copy (waiting for it if `wait`) and
    /// writes what was kept meanwhile.
    fn settle(&mut self, wait: bool) -> Result<(), WriterStopped> {
        let finished = match &self.writer {
            Writer::Copying { thread, .. } => wait || thread.is_finished(),
            _ => false,
        };
        if !finished {
            return Ok(());
        }
        let placeholder = Writer::stopped(&self.part_path, "copying".into());
        let Writer::Copying {
            thread,
            before_step,
            pending,
        } = std::mem::replace(&mut self.writer, placeholder)
        else {
            return Ok(());
        };
        let Ok(Some((mut writer, copied))) = thread.join() else {
            let error = stopped(
                &self.part_path,
                "copying the parent's steps panicked".into(),
            );
            self.writer = Writer::Stopped {
                writer: None,
                error: error.clone(),
            };
            return Err(error);
        };
        let result = match copied {
            Ok(prefix) if prefix.steps == before_step => {
                self.color_images += prefix.color_images;
                pending.into_iter().try_for_each(|m| writer.send(m))
            }
            Ok(prefix) => Err(stopped(
                &self.part_path,
                format!(
                    "the parent has {} steps before step {before_step}",
                    prefix.steps
                ),
            )),
            Err(e) => Err(stopped(
                &self.part_path,
                format!("copying the parent's steps: {e}"),
            )),
        };
        self.writer = match &result {
            Ok(()) => Writer::Ready(writer),
            Err(error) => Writer::Stopped {
                writer: Some(writer),
                error: error.clone(),
            },
        };
        result
    }

    /// Waits for a branch's prefix to be copied: `Err` if the copy failed.
    pub fn wait_for_prefix(&mut self) -> Result<(), WriterStopped> {
        self.settle(true)?;
        match &self.writer {
            Writer::Stopped { error, .. } => Err(error.clone()),
            _ => Ok(()),
        }
    }

    /// Whether a branch's prefix is copied: `None` while it is being copied, `Some(Err)` if
    /// the copy failed (the branch can then only be discarded), `Some(Ok)` once it is
    /// copied, or for a recording that is not a branch.
    pub fn prefix_copied(&mut self) -> Option<Result<(), WriterStopped>> {
        if let Err(e) = self.settle(false) {
            return Some(Err(e));
        }
        match &self.writer {
            Writer::Copying { .. } => None,
            Writer::Ready(_) => Some(Ok(())),
            Writer::Stopped { error, .. } => Some(Err(error.clone())),
        }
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
        self.send(EpisodeMessage::Step(Box::new(capture::step_frame(
            env, record,
        ))))?;
        if let Some(sample) = &record.monitor {
            self.send(EpisodeMessage::Monitor(sample.clone()))?;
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
        self.send(EpisodeMessage::Event(Event {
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
            self.send(EpisodeMessage::Image(Box::new(frame)))?;
        }
        Ok(())
    }

    /// The episode's `episode` record.
    pub fn info(&self) -> &EpisodeInfo {
        &self.info
    }

    /// Steps recorded so far.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Whether a branch's prefix is still being copied.
    pub fn copying(&self) -> bool {
        matches!(&self.writer, Writer::Copying { thread, .. } if !thread.is_finished())
    }

    /// Colour images recorded per camera so far.
    pub fn images_per_camera(&self) -> u64 {
        self.color_images / self.cameras.max(1) as u64
    }

    /// Where the episode is being written.
    pub fn part_path(&self) -> &Path {
        &self.part_path
    }

    /// The writer's queue statistics (none while a branch's prefix is copied).
    pub fn stats(&self) -> QueueStats {
        match &self.writer {
            Writer::Ready(writer) => writer.stats(),
            _ => QueueStats::default(),
        }
    }

    /// Writes the label and the protocol's checks, and publishes the file (after a branch's
    /// prefix is copied).
    pub fn finish(
        mut self,
        label: Label,
        checks: BTreeMap<String, String>,
    ) -> Result<FinishedEpisode, WriterStopped> {
        self.settle(true)?;
        match self.writer {
            Writer::Ready(writer) => writer.finish(label, checks),
            Writer::Copying { .. } => Err(stopped(&self.part_path, "still copying".into())),
            Writer::Stopped { error, .. } => Err(error),
        }
    }

    /// Drops the episode (its part file is removed).
    pub fn discard(mut self) -> Result<(), WriterStopped> {
        // A failed copy keeps its writer to discard with; the copy's error is moot here.
        let _ = self.settle(true);
        match self.writer {
            Writer::Ready(writer)
            | Writer::Stopped {
                writer: Some(writer),
                ..
            } => writer.discard(),
            Writer::Copying { .. } => Err(stopped(&self.part_path, "still copying".into())),
            Writer::Stopped {
                writer: None,
                error,
            } => Err(error),
        }
    }
}

fn stopped(path: &Path, message: String) -> WriterStopped {
    WriterStopped {
        path: path.to_path_buf(),
        message,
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
