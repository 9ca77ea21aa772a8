//! "Export LeRobot…" in the episode browser: the episodes the table shows (its filters are
//! the export's) written as a LeRobot v3.0 dataset beside the dataset folder, on a thread of
//! its own, with its progress in the browser.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use tandem_episode::EpisodeFile;
use tandem_export::lerobot::{LerobotOptions, LerobotSummary, export, free_output};
use tandem_export::video::VideoSettings;
use tandem_job::Job;

/// An export running: its destination, how far it got, the job.
struct Running {
    out: PathBuf,
    done: Arc<AtomicUsize>,
    total: usize,
    job: Job<Result<LerobotSummary, String>>,
}

/// The browser's export: idle, or running.
#[derive(Default)]
pub struct LerobotExport {
    running: Option<Running>,
}

impl LerobotExport {
    /// Whether an export is running.
    pub fn is_running(&self) -> bool {
        self.running.is_some()
    }

    /// Starts exporting `files` (sorted by name, so the same selection gives the same
    /// dataset) to a new folder beside `dataset`.
    pub fn start(&mut self, mut files: Vec<PathBuf>, dataset: &Path) {
        if self.running.is_some() || files.is_empty() {
            return;
        }
        files.sort();
        let out = free_output(dataset);
        let done = Arc::new(AtomicUsize::new(0));
        let (target, counter, total) = (out.clone(), Arc::clone(&done), files.len());
        let job = Job::spawn("exporting a LeRobot dataset", move || {
            let episodes = files
                .iter()
                .map(|p| EpisodeFile::open(p))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| e.to_string())?;
            let fps = episodes.first().map_or(20, |e| e.info.control_hz);
            let options = LerobotOptions {
                out: target,
                video: VideoSettings::at(fps),
            };
            export(&episodes, &options, |p| {
                counter.store(p.done, Ordering::Relaxed)
            })
            .map_err(|e| e.to_string())
        });
        self.running = Some(Running {
            out,
            done,
            total,
            job,
        });
    }

    /// The export's outcome once finished (once): the folder and what it holds, or why not.
    pub fn poll(&mut self) -> Option<Result<(PathBuf, LerobotSummary), String>> {
        let outcome = self.running.as_mut()?.job.poll()?;
        let running = self.running.take()?;
        Some(match outcome {
            Ok(Ok(summary)) => Ok((running.out, summary)),
            Ok(Err(e)) => Err(format!("export failed: {e}")),
            Err(lost) => Err(format!("export failed: {lost}")),
        })
    }

    /// A spinner and how far the running export got.
    pub fn show_progress(&self, ui: &mut egui::Ui) {
        if let Some(r) = &self.running {
            ui.spinner();
            ui.label(format!(
                "exporting {}/{} episodes",
                r.done.load(Ordering::Relaxed),
                r.total
            ))
            .on_hover_text(format!("to {}", r.out.display()));
        }
    }
}
