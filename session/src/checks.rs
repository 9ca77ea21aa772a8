//! The determinism checks of the episodes a session keeps, each on a thread of its own: the
//! next recording never waits for one, a failed check leaves the file as it was, and what
//! each found becomes a notice.

use std::path::PathBuf;

use tandem_episode::ReplayCheck;
use tandem_job::{Job, JobError};

use crate::session::Notice;
use crate::verify::{ReplayError, check_and_record};

/// The checks still running.
#[derive(Default)]
pub(crate) struct ReplayChecks {
    running: Vec<(PathBuf, Job<Result<ReplayCheck, ReplayError>>)>,
}

impl ReplayChecks {
    /// Starts checking the kept episode at `path` (its verdict is written into it).
    pub(crate) fn start(&mut self, path: PathBuf) {
        let job = Job::spawn("the replay check", {
            let path = path.clone();
            move || check_and_record(&path)
        });
        self.running.push((path, job));
    }

    /// What the checks that finished since the last call found.
    pub(crate) fn finished(&mut self) -> Vec<Notice> {
        let mut notices = Vec::new();
        self.running.retain_mut(|(path, job)| {
            let Some(outcome) = job.poll() else {
                return true;
            };
            notices.push(said(path, outcome));
            false
        });
        notices
    }

    /// Waits for every check still running (the session closes: a check cut short would
    /// leave its rewrite behind) and says what they found.
    pub(crate) fn wait(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.running)
            .into_iter()
            .map(|(path, job)| said(&path, job.wait()))
            .collect()
    }
}

/// What the check of the episode at `path` found, as a notice.
fn said(
    path: &std::path::Path,
    outcome: Result<Result<ReplayCheck, ReplayError>, JobError>,
) -> Notice {
    let name = path
        .file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned();
    match outcome {
        Ok(Ok(c)) if c.passed => Notice {
            error: false,
            text: format!(
                "{name}: replays exactly from its seed ({} steps, max error {:.1e} m)",
                c.steps, c.max_position_error_m
            ),
        },
        Ok(Ok(c)) => Notice {
            error: true,
            text: format!(
                "{name}: does NOT replay from its seed: {:.2} mm off at step {} (kept as recorded)",
                c.max_position_error_m * 1000.0,
                c.worst_step
            ),
        },
        Ok(Err(e)) => Notice {
            error: true,
            text: format!("replay check: {e}"),
        },
        Err(lost) => Notice {
            error: true,
            text: format!("{name}: {lost}"),
        },
    }
}
