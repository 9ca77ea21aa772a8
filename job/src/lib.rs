//! A result computed on a thread of its own, polled without blocking by a loop that must keep
//! its pace: the window's frames (reading an episode for replay, evaluating a monitor,
//! listing a dataset) and the session's steps (the determinism check of a kept episode, a
//! branch's copy of its parent's steps).
//!
//! A [`Job`] is spawned with a name ([`Job::spawn`]) or handed to another thread as a
//! [`Completer`] ([`Job::pending`]); [`Job::poll`] takes the result once it is there. A job
//! whose thread panicked, or whose completer was dropped without a result, ends with
//! [`JobError::Lost`] instead of taking the poller down with it.

use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};

/// Why a job gave no result.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JobError {
    /// The thread could not be started (the system is out of threads or memory).
    Spawn(String),
    /// The thread panicked, or dropped its completer, before giving a result.
    Lost(String),
}

impl std::fmt::Display for JobError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Spawn(name) => write!(f, "{name} could not be started"),
            Self::Lost(name) => write!(f, "{name} stopped without a result (see the log)"),
        }
    }
}

impl std::error::Error for JobError {}

/// A result being computed elsewhere.
#[derive(Debug)]
pub struct Job<T> {
    name: String,
    state: State<T>,
}

#[derive(Debug)]
enum State<T> {
    Running(Receiver<T>),
    Failed(JobError),
    Taken,
}

/// Where the thread doing a [`Job`]'s work puts its result.
#[derive(Debug)]
pub struct Completer<T>(Sender<T>);

impl<T> Completer<T> {
    /// Hands the result to the job (nothing happens if nobody polls it any more).
    pub fn complete(self, value: T) {
        let _ = self.0.send(value);
    }
}

impl<T: Send + 'static> Job<T> {
    /// Runs `work` on a new thread named `name` (the name also says what failed, in
    /// [`JobError`]).
    pub fn spawn(name: &str, work: impl FnOnce() -> T + Send + 'static) -> Self {
        let (completer, job) = Self::pending(name);
        let spawned = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || completer.complete(work()));
        match spawned {
            Ok(_) => job,
            Err(_) => Self {
                name: name.to_string(),
                state: State::Failed(JobError::Spawn(name.to_string())),
            },
        }
    }
}

impl<T> Job<T> {
    /// A job whose result another thread (already running) gives through the completer.
    pub fn pending(name: &str) -> (Completer<T>, Self) {
        let (sender, receiver) = mpsc::channel();
        let job = Self {
            name: name.to_string(),
            state: State::Running(receiver),
        };
        (Completer(sender), job)
    }

    /// What the job is.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The result, once it is there (then `None` again: it is taken once).
    pub fn poll(&mut self) -> Option<Result<T, JobError>> {
        let outcome = match &self.state {
            State::Running(receiver) => match receiver.try_recv() {
                Ok(value) => Ok(value),
                Err(TryRecvError::Empty) => return None,
                Err(TryRecvError::Disconnected) => Err(JobError::Lost(self.name.clone())),
            },
            State::Failed(error) => Err(error.clone()),
            State::Taken => return None,
        };
        self.state = State::Taken;
        Some(outcome)
    }

    /// Waits for the result (for a caller that has nothing else to do, or must not go on
    /// without it).
    pub fn wait(mut self) -> Result<T, JobError> {
        match std::mem::replace(&mut self.state, State::Taken) {
            State::Running(receiver) => receiver
                .recv()
                .map_err(|_| JobError::Lost(self.name.clone())),
            State::Failed(error) => Err(error),
            State::Taken => Err(JobError::Lost(self.name.clone())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn poll_until<T>(job: &mut Job<T>) -> Result<T, JobError> {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(outcome) = job.poll() {
                return outcome;
            }
            assert!(Instant::now() < deadline, "the job never finished");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn a_job_gives_its_result_once() {
        let mut job = Job::spawn("adding", || 2 + 2);
        assert_eq!(poll_until(&mut job), Ok(4));
        assert_eq!(job.poll(), None);
    }

    #[test]
    fn a_panicking_job_is_lost_not_a_panic_of_the_poller() {
        let mut job: Job<u32> = Job::spawn("failing check", || panic!("boom"));
        let outcome = poll_until(&mut job);
        assert_eq!(outcome, Err(JobError::Lost("failing check".into())));
        assert!(
            outcome
                .expect_err("lost")
                .to_string()
                .contains("failing check")
        );
    }

    #[test]
    fn a_pending_job_waits_for_its_completer() {
        let (completer, mut job) = Job::pending("reply");
        assert_eq!(job.poll(), None);
        completer.complete("done");
        assert_eq!(job.wait(), Ok("done"));
        let (completer, job) = Job::<u8>::pending("dropped");
        drop(completer);
        assert_eq!(job.wait(), Err(JobError::Lost("dropped".into())));
    }
}
