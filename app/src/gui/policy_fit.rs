//! "Fit policy" in the top bar: the DAgger loop's fit step in the window. The built-in
//! behaviour cloning trainer fits a policy on the dataset folder's episodes off the UI thread
//! (the bar shows how far it got), writes it beside them as `policy-round-K.policy.json`, and
//! the app then deploys it and opens the next round.

use std::path::{Path, PathBuf};

use tandem_policy::fit::{FitConfig, FitStage, fit_folders};
use tandem_sim::task::TaskKind;

use super::fit_job::FitJob;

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

/// The bar's fit: idle, or running with its progress.
#[derive(Default)]
pub struct PolicyFit {
    job: FitJob<FitStage, FittedPolicy>,
}

impl PolicyFit {
    /// The file a fit of the episodes of `dataset` in round `round` writes.
    pub fn output(dataset: &Path, round: u32) -> PathBuf {
        dataset.join(format!("policy-round-{round}.policy.json"))
    }

    /// Whether a fit is running.
    pub fn is_running(&self) -> bool {
        self.job.is_running()
    }

    /// Starts fitting on the episodes of `dataset` (its subfolders are not read) with the
    /// loop's networks for `task` ([`FitConfig::for_loop`]), writing [`Self::output`]; a fit
    /// already running is left to finish.
    pub fn start(&mut self, dataset: &Path, round: u32, task: TaskKind) {
        let (folder, out) = (dataset.to_path_buf(), Self::output(dataset, round));
        self.job.start("fitting a policy", move |report| {
            let fitted = fit_folders(&[folder], &out, &FitConfig::for_loop(task), report)
                .map_err(|e| format!("fitting a policy: {e}"))?;
            let figure = |name: &str| fitted.manifest.provenance.figures.get(name).copied();
            Ok(FittedPolicy {
                path: out,
                steps: figure("training_steps").unwrap_or(0.0) as usize,
                episodes: fitted.manifest.provenance.episodes,
            })
        });
    }

    /// The fit's outcome once it has finished (once), else `None`.
    pub fn poll(&mut self) -> Option<Result<FittedPolicy, String>> {
        self.job.poll()
    }

    /// A spinner and how far the running fit got, in the bar.
    pub fn show_progress(&self, ui: &mut egui::Ui) {
        self.job.show_progress(
            ui,
            |stage| match stage {
                None => "fitting: starting".to_string(),
                Some(FitStage::Reading { done, of }) => format!("fitting: reading {done}/{of}"),
                Some(FitStage::Fitting(p)) => {
                    format!(
                        "fitting: {}% · loss {:.3}",
                        p.done * 100 / p.of.max(1),
                        p.loss
                    )
                }
            },
            "behaviour cloning on the dataset's episodes",
        );
    }
}
