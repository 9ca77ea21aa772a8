//! A fit running off the UI thread, and how far it got: what "Fit policy" and "Fit monitor" in
//! the top bar share, so the window goes on drawing and the session on stepping while a model
//! is trained on the dataset.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use tandem_job::Job;

/// Idle, or one fit running with the last stage it reported (`S`), ending in a `T` or an error
/// to show.
pub struct FitJob<S, T> {
    running: Option<Running<S, T>>,
}

impl<S, T> Default for FitJob<S, T> {
    fn default() -> Self {
        Self { running: None }
    }
}

struct Running<S, T> {
    started: Instant,
    stage: Arc<Mutex<Option<S>>>,
    job: Job<Result<T, String>>,
}

impl<S: Copy + Send + 'static, T: Send + 'static> FitJob<S, T> {
    /// Whether a fit is running.
    pub fn is_running(&self) -> bool {
        self.running.is_some()
    }

    /// Runs `fit` on a thread named `name`, handing it the function it reports its stages
    /// to; a fit already running is left to finish and `fit` is dropped.
    pub fn start(
        &mut self,
        name: &str,
        fit: impl FnOnce(&(dyn Fn(S) + Sync)) -> Result<T, String> + Send + 'static,
    ) {
        if self.running.is_some() {
            return;
        }
        let stage = Arc::new(Mutex::new(None));
        let shared = Arc::clone(&stage);
        let job = Job::spawn(name, move || {
            fit(&|now| *shared.lock().unwrap_or_else(PoisonError::into_inner) = Some(now))
        });
        self.running = Some(Running {
            started: Instant::now(),
            stage,
            job,
        });
    }

    /// The fit's outcome once it has finished (once), else `None`. A fit whose thread
    /// panicked ends in an error saying so.
    pub fn poll(&mut self) -> Option<Result<T, String>> {
        let outcome = self.running.as_mut()?.job.poll()?;
        self.running = None;
        Some(outcome.unwrap_or_else(|lost| Err(lost.to_string())))
    }

    /// A spinner and `describe` of the running fit's last stage (`None` before its first
    /// report), hovered by `what` it is doing and how long it has run; nothing when idle.
    pub fn show_progress(
        &self,
        ui: &mut egui::Ui,
        describe: impl FnOnce(Option<S>) -> String,
        what: &str,
    ) {
        let Some(running) = &self.running else {
            return;
        };
        let stage = *running.stage.lock().unwrap_or_else(PoisonError::into_inner);
        ui.spinner();
        ui.label(describe(stage)).on_hover_text(format!(
            "{what}, {:.0} s so far",
            running.started.elapsed().as_secs_f64()
        ));
    }
}
