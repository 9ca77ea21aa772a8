//! "Fit policy" in the top bar: the DAgger loop's fit step in the window. The built-in
//! behaviour cloning trainer fits a policy on the dataset folder's episodes off the UI thread
//! (the bar shows how far it got), writes it beside them as `policy-round-K.policy.json`, and
//! the app then deploys it and opens the next round.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use tandem_job::Job;
use tandem_policy::fit::{FitConfig, FitStage, fit_folders};

/// A fit that finished: the policy file written, and its training figures.
#[derive(Debug)]
pub struct FittedPolicy {
    /// The policy file (`DATASET/policy-round-K.policy.json`).
    pub path: PathBuf,
    /// Expert steps it learned from.
    pub steps: usize,
    /// Episodes read.
    pub episodes: usize,
}

/// A fit running on its own thread.
struct Running {
    started: Instant,
    stage: Arc<Mutex<Option<FitStage>>>,
    job: Job<Result<FittedPolicy, String>>,
}

/// The bar's fit: idle, or running with its progress.
#[derive(Default)]
pub struct PolicyFit {
    running: Option<Running>,
}

impl PolicyFit {
    /// The file a fit of the episodes of `dataset` in round `round` writes.
    pub fn output(dataset: &Path, round: u32) -> PathBuf {
        dataset.join(format!("policy-round-{round}.policy.json"))
    }

    /// Whether a fit is running.
    pub fn is_running(&self) -> bool {
        self.running.is_some()
    }

    /// Starts fitting on the episodes of `dataset` (its subfolders are not read), writing
    /// [`Self::output`]; a fit already running is left to finish.
    pub fn start(&mut self, dataset: &Path, round: u32) {
        if self.running.is_some() {
            return;
        }
        let stage = Arc::new(Mutex::new(None));
        let (folder, out, shared) = (
            dataset.to_path_buf(),
            Self::output(dataset, round),
            Arc::clone(&stage),
        );
        let job = Job::spawn("fitting a policy", move || {
            let fitted = fit_folders(&[folder], &out, &FitConfig::for_loop(), |now| {
                *shared.lock().unwrap_or_else(PoisonError::into_inner) = Some(now);
            })
            .map_err(|e| format!("fitting a policy: {e}"))?;
            let figure = |name: &str| fitted.manifest.provenance.figures.get(name).copied();
            Ok(FittedPolicy {
                path: out,
                steps: figure("training_steps").unwrap_or(0.0) as usize,
                episodes: fitted.manifest.provenance.episodes,
            })
        });
        self.running = Some(Running {
            started: Instant::now(),
            stage,
            job,
        });
    }

    /// The fit's outcome once it has finished (once), else `None`.
    pub fn poll(&mut self) -> Option<Result<FittedPolicy, String>> {
        let outcome = self.running.as_mut()?.job.poll()?;
        self.running = None;
        Some(outcome.unwrap_or_else(|lost| Err(lost.to_string())))
    }

    /// A spinner and how far the running fit got, in the bar.
    pub fn show_progress(&self, ui: &mut egui::Ui) {
        let Some(running) = &self.running else {
            return;
        };
        let stage = *running.stage.lock().unwrap_or_else(PoisonError::into_inner);
        ui.spinner();
        ui.label(match stage {
            None => "fitting: starting".to_string(),
            Some(FitStage::Reading { done, of }) => format!("fitting: reading {done}/{of}"),
            Some(FitStage::Fitting(p)) => {
                format!(
                    "fitting: {}% · loss {:.3}",
                    p.done * 100 / p.of.max(1),
                    p.loss
                )
            }
        })
        .on_hover_text(format!(
            "behaviour cloning on the dataset's episodes, {:.0} s so far",
            running.started.elapsed().as_secs_f64()
        ));
    }
}
