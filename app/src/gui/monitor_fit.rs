//! "Fit monitor" in the top bar: a built-in runtime monitor fitted on the dataset folder's
//! episodes off the UI thread (the bar shows how far it got), its rule calibrated for the
//! default false-alarm budget as `tandem monitor fit` does, written beside the episodes as
//! `monitor-KIND-round-K.monitor.json`; the app then previews it (and under robot-gated
//! DAgger its alarms ask for help).

use std::path::{Path, PathBuf};

use tandem_monitor::calibrate::Calibration;
use tandem_monitor::data::load_folder;
use tandem_monitor::file::{MANIFEST_EXTENSION, MonitorKind, save, stem};
use tandem_monitor::fit::{FitConfig, Progress, fit};

use super::fit_job::FitJob;

/// The kinds the bar offers, with what each says to the operator.
pub const KINDS: [(MonitorKind, &str); 3] = [
    (
        MonitorKind::Value,
        "value (BCVA): V(s) falls before a failure; asks when it stays low",
    ),
    (
        MonitorKind::Failure,
        "failure (Sirius): classifies normal / intervention / failure steps",
    ),
    (
        MonitorKind::Novelty,
        "novelty: distance to the states of successful episodes",
    ),
];

/// How far a fit got.
#[derive(Clone, Copy, Debug)]
pub enum MonitorFitStage {
    /// Episode `done` of `of` read.
    Reading {
        /// Episodes read.
        done: usize,
        /// Episodes in the folder.
        of: usize,
    },
    /// Training or calibrating.
    Fitting(Progress),
}

/// A fit that finished: the monitor file written, and how its rule was chosen.
#[derive(Debug)]
pub struct FittedMonitor {
    /// The manifest (`DATASET/monitor-KIND-round-K.monitor.json`).
    pub path: PathBuf,
    /// Episodes it was fitted on.
    pub episodes: usize,
    /// How the rule was calibrated, or why it could not be.
    pub calibration: Option<Calibration>,
}

/// The bar's monitor fit: idle, or running with its progress.
#[derive(Default)]
pub struct MonitorFit {
    job: FitJob<MonitorFitStage, FittedMonitor>,
}

impl MonitorFit {
    /// The file a fit of `kind` on the episodes of `dataset` in round `round` writes.
    pub fn output(dataset: &Path, kind: MonitorKind, round: u32) -> PathBuf {
        let kind: &str = kind.into();
        dataset.join(format!("monitor-{kind}-round-{round}.{MANIFEST_EXTENSION}"))
    }

    /// Whether a fit is running.
    pub fn is_running(&self) -> bool {
        self.job.is_running()
    }

    /// Starts fitting a `kind` monitor on the episodes of `dataset` (its subfolders are not
    /// read) with the defaults of `tandem monitor fit`, writing [`Self::output`]; a fit
    /// already running is left to finish.
    pub fn start(&mut self, dataset: &Path, kind: MonitorKind, round: u32) {
        let (folder, out) = (dataset.to_path_buf(), Self::output(dataset, kind, round));
        self.job.start("fitting a monitor", move |report| {
            let failed = |e: &dyn std::fmt::Display| format!("fitting a monitor: {e}");
            let episodes = load_folder(&folder, |done, of| {
                report(MonitorFitStage::Reading { done, of })
            })
            .map_err(|e| failed(&e))?;
            let fitted = fit(
                &episodes,
                &FitConfig::new(kind),
                &stem(&out),
                &folder.display().to_string(),
                |p| report(MonitorFitStage::Fitting(p)),
            )
            .map_err(|e| failed(&e))?;
            save(&out, &fitted.manifest, &fitted.weights)
                .map_err(|e| failed(&format!("{}: {e}", out.display())))?;
            Ok(FittedMonitor {
                path: out,
                episodes: episodes.len(),
                calibration: fitted.manifest.calibration,
            })
        });
    }

    /// The fit's outcome once it has finished (once), else `None`.
    pub fn poll(&mut self) -> Option<Result<FittedMonitor, String>> {
        self.job.poll()
    }

    /// A spinner and how far the running fit got, in the bar.
    pub fn show_progress(&self, ui: &mut egui::Ui) {
        self.job.show_progress(
            ui,
            |stage| match stage {
                None => "monitor: starting".to_string(),
                Some(MonitorFitStage::Reading { done, of }) => {
                    format!("monitor: reading {done}/{of}")
                }
                Some(MonitorFitStage::Fitting(Progress::Epoch { done, of, loss })) => {
                    format!("monitor: {}% · loss {loss:.3}", done * 100 / of.max(1))
                }
                Some(MonitorFitStage::Fitting(Progress::Index)) => "monitor: indexing".to_string(),
                Some(MonitorFitStage::Fitting(Progress::Calibrating { fold, of })) => {
                    format!("monitor: calibrating {fold}/{of}")
                }
            },
            "fitting a runtime monitor on the dataset's episodes and calibrating its rule",
        );
    }
}
