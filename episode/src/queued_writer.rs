//! [`QueuedWriter`]: an [`EpisodeWriter`] on a writer thread of its own behind a bounded queue,
//! so the control loop never waits on the disk.
//!
//! When the queue is full the sender waits for room rather than dropping anything, counts the
//! wait and records a `backpressure` event, so a slow disk is visible in the file and in
//! [`QueueStats`]. A write error stops the recording: later sends and `finish` return it,
//! and the `.part` written so far stays on disk for recovery.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use super::schema::{EpisodeInfo, Event, EventKind};
use super::writer::{
    EpisodeMessage, EpisodeWriter, FinishedEpisode, Label, RobotFile, WriteConfig, WriteError,
};

/// The writer thread stopped (a write error, or the thread ended): nothing more can be
/// written, and the `.part` written so far stays on disk for recovery.
#[derive(Debug, Clone, thiserror::Error)]
#[error("recording stopped: {message}")]
pub struct WriterStopped {
    /// The file being written.
    pub path: PathBuf,
    /// What stopped it, naming the file and the cause.
    pub message: String,
}

impl WriterStopped {
    fn from_write(error: &WriteError) -> Self {
        Self {
            path: error.path().to_path_buf(),
            message: error.to_string(),
        }
    }
}

/// Live figures of a recording, for the HUD and the benchmark.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct QueueStats {
    /// Messages handed to the recorder.
    pub sent: u64,
    /// Messages written to the file.
    pub written: u64,
    /// Messages that found the queue full, so the sender had to wait (each one is a
    /// `backpressure` event in the file).
    pub backpressure_events: u64,
    /// Total time senders waited on a full queue (µs).
    pub backpressure_wait_us: u64,
}

#[derive(Default)]
struct Counters {
    sent: AtomicU64,
    written: AtomicU64,
    backpressure_events: AtomicU64,
    backpressure_wait_us: AtomicU64,
}

enum Command {
    Write(EpisodeMessage),
    Finish(Label, BTreeMap<String, String>),
    Discard,
}

/// Writes one episode on a writer thread: messages are queued, never dropped.
pub struct QueuedWriter {
    sender: Option<SyncSender<Command>>,
    /// The writer thread: the finished episode, or `None` when it was discarded or dropped.
    thread: Option<JoinHandle<Result<Option<FinishedEpisode>, WriteError>>>,
    counters: Arc<Counters>,
    failure: Arc<Mutex<Option<WriterStopped>>>,
    part_path: PathBuf,
    last_step: u32,
    last_t: f64,
}

impl QueuedWriter {
    /// Creates the part file (errors such as an existing episode or an unwritable folder are
    /// returned here) and starts the writer thread.
    pub fn start(
        dir: &Path,
        info: &EpisodeInfo,
        robot: Option<&RobotFile>,
        config: &WriteConfig,
    ) -> Result<Self, WriteError> {
        let writer = EpisodeWriter::create(dir, info, robot, config)?;
        let part_path = writer.part_path().to_path_buf();
        let (sender, receiver) = mpsc::sync_channel(config.queue_capacity.max(1));
        let counters = Arc::new(Counters::default());
        let failure = Arc::new(Mutex::new(None));
        let thread = {
            let counters = counters.clone();
            let failure = failure.clone();
            let interval = config.sync_interval;
            std::thread::Builder::new()
                .name("episode-writer".into())
                .spawn(move || write_loop(writer, receiver, interval, &counters, &failure))
                .map_err(|source| WriteError::Io {
                    path: part_path.clone(),
                    action: "starting the writer thread",
                    cause: source,
                })?
        };
        Ok(Self {
            sender: Some(sender),
            thread: Some(thread),
            counters,
            failure,
            part_path,
            last_step: 0,
            last_t: 0.0,
        })
    }

    /// The file being written.
    pub fn part_path(&self) -> &Path {
        &self.part_path
    }

    /// Queues one message. Never drops: on a full queue it waits and records the wait.
    pub fn send(&mut self, message: EpisodeMessage) -> Result<(), WriterStopped> {
        if let EpisodeMessage::Step(frame) = &message {
            self.last_step = frame.step.step;
            self.last_t = frame.step.t;
        }
        self.counters.sent.fetch_add(1, Ordering::Relaxed);
        let waited = self.push(Command::Write(message))?;
        if let Some(wait) = waited {
            self.counters
                .backpressure_events
                .fetch_add(1, Ordering::Relaxed);
            let event = Event {
                step: self.last_step,
                t: self.last_t,
                kind: EventKind::Backpressure,
                phase: None,
                message: format!(
                    "recorder queue full: the control loop waited {:.1} ms",
                    wait.as_secs_f64() * 1e3
                ),
            };
            self.counters.sent.fetch_add(1, Ordering::Relaxed);
            self.push(Command::Write(EpisodeMessage::Event(event)))?;
        }
        Ok(())
    }

    /// Queues one message copied from another file (a branch's prefix): waits on a full
    /// queue without recording it, since no control loop is waiting on a copy.
    pub fn send_copied(&mut self, message: EpisodeMessage) -> Result<(), WriterStopped> {
        if let EpisodeMessage::Step(frame) = &message {
            self.last_step = frame.step.step;
            self.last_t = frame.step.t;
        }
        self.counters.sent.fetch_add(1, Ordering::Relaxed);
        self.push(Command::Write(message)).map(|_| ())
    }

    /// Sends a command; returns how long it waited when the queue was full.
    fn push(&mut self, command: Command) -> Result<Option<std::time::Duration>, WriterStopped> {
        let Some(sender) = &self.sender else {
            return Err(self.stopped());
        };
        match sender.try_send(command) {
            Ok(()) => Ok(None),
            Err(TrySendError::Full(command)) => {
                let started = Instant::now();
                sender.send(command).map_err(|_| self.stopped())?;
                let wait = started.elapsed();
                self.counters
                    .backpressure_wait_us
                    .fetch_add(wait.as_micros() as u64, Ordering::Relaxed);
                Ok(Some(wait))
            }
            Err(TrySendError::Disconnected(_)) => Err(self.stopped()),
        }
    }

    fn stopped(&self) -> WriterStopped {
        self.failure
            .lock()
            .ok()
            .and_then(|f| f.clone())
            .unwrap_or_else(|| WriterStopped {
                path: self.part_path.clone(),
                message: format!("{}: the writer thread ended", self.part_path.display()),
            })
    }

    /// The error that stopped the recording, if any (for the HUD between sends).
    pub fn error(&self) -> Option<WriterStopped> {
        self.failure.lock().ok().and_then(|f| f.clone())
    }

    /// Live figures.
    pub fn stats(&self) -> QueueStats {
        let c = &self.counters;
        QueueStats {
            sent: c.sent.load(Ordering::Relaxed),
            written: c.written.load(Ordering::Relaxed),
            backpressure_events: c.backpressure_events.load(Ordering::Relaxed),
            backpressure_wait_us: c.backpressure_wait_us.load(Ordering::Relaxed),
        }
    }

    /// Writes everything queued, the labels, the outcome (with the protocol's `checks`) and
    /// the summary, and renames the file into place.
    pub fn finish(
        mut self,
        label: Label,
        checks: BTreeMap<String, String>,
    ) -> Result<FinishedEpisode, WriterStopped> {
        self.close(Command::Finish(label, checks))?
            .ok_or_else(|| self.stopped())
    }

    /// Drops the episode: the part file is removed.
    pub fn discard(mut self) -> Result<(), WriterStopped> {
        self.close(Command::Discard).map(|_| ())
    }

    fn close(&mut self, command: Command) -> Result<Option<FinishedEpisode>, WriterStopped> {
        let sent = self.push(command);
        self.sender = None;
        let joined = self.thread.take().map(|t| t.join());
        sent?;
        match joined {
            Some(Ok(Ok(done))) => Ok(done),
            Some(Ok(Err(error))) => Err(WriterStopped::from_write(&error)),
            Some(Err(_)) | None => Err(self.stopped()),
        }
    }
}

impl Drop for QueuedWriter {
    /// A recorder dropped without `finish` (a panic in the session, say) stops writing and
    /// leaves its part file for recovery.
    fn drop(&mut self) {
        self.sender = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn write_loop(
    mut writer: EpisodeWriter,
    receiver: Receiver<Command>,
    interval: std::time::Duration,
    counters: &Counters,
    failure: &Mutex<Option<WriterStopped>>,
) -> Result<Option<FinishedEpisode>, WriteError> {
    let report = |error: WriteError| {
        tracing::debug!("{error}");
        if let Ok(mut slot) = failure.lock() {
            *slot = Some(WriterStopped::from_write(&error));
        }
        Err(error)
    };
    let mut last_sync = Instant::now();
    let mut dirty = false;
    loop {
        let command = match receiver.recv_timeout(interval) {
            Ok(command) => command,
            Err(RecvTimeoutError::Timeout) => {
                if dirty {
                    if let Err(e) = writer.sync() {
                        writer.abandon();
                        return report(e);
                    }
                    dirty = false;
                    last_sync = Instant::now();
                }
                continue;
            }
            // The recorder was dropped without finishing: keep the part for recovery.
            Err(RecvTimeoutError::Disconnected) => {
                let synced = writer.sync();
                writer.abandon();
                return synced.map(|()| None);
            }
        };
        match command {
            Command::Write(message) => {
                // Events mark moments worth keeping (phase changes, takeovers): sync at once.
                // Backpressure events do not, or a slow disk would be synced ever more often.
                let sync_now = matches!(&message, EpisodeMessage::Event(e) if e.kind != EventKind::Backpressure);
                if let Err(e) = writer.write(message) {
                    writer.abandon();
                    return report(e);
                }
                counters.written.fetch_add(1, Ordering::Relaxed);
                dirty = true;
                if sync_now || last_sync.elapsed() >= interval {
                    if let Err(e) = writer.sync() {
                        writer.abandon();
                        return report(e);
                    }
                    dirty = false;
                    last_sync = Instant::now();
                }
            }
            Command::Finish(label, checks) => {
                return writer.finish(&label, &checks).map(Some).or_else(report);
            }
            Command::Discard => return writer.discard().map(|_| None).or_else(report),
        }
    }
}
