//! Which episode files an export takes: dataset folders (their `*.mcap`, sorted) or files
//! named one by one, filtered by outcome, protocol and collection round.

use std::path::PathBuf;

use tandem_episode::{EpisodeFile, episode_files};

use crate::ExportError;

/// The filters of an export.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Selection {
    /// Only episodes labelled a success.
    pub successes_only: bool,
    /// Only episodes of this protocol (`demo`, `vbt`, `hg-dagger` or `hg_dagger`, …).
    pub protocol: Option<String>,
    /// Only episodes of this collection round.
    pub round: Option<u32>,
}

/// The episodes selected, and how many files were left out by the filters.
pub struct Selected {
    /// The episode files, opened (summary and metadata only), in the order given.
    pub episodes: Vec<EpisodeFile>,
    /// Files the filters left out.
    pub filtered_out: usize,
}

impl Selection {
    /// Whether `episode` passes the filters.
    pub fn takes(&self, episode: &EpisodeFile) -> bool {
        let protocol = |p: &str| p.replace('-', "_");
        (!self.successes_only || episode.outcome.success)
            && self
                .protocol
                .as_deref()
                .is_none_or(|p| protocol(p) == protocol(&episode.info.protocol))
            && self.round.is_none_or(|r| r == episode.info.round)
    }

    /// Opens the episodes of `inputs` (folders and files) that pass the filters. A file that
    /// cannot be read is an error naming it (an export never silently drops an episode); a
    /// selection that leaves nothing is an error saying what was filtered out.
    pub fn open(&self, inputs: &[PathBuf]) -> Result<Selected, ExportError> {
        let mut files = Vec::new();
        for input in inputs {
            if input.is_dir() {
                let found = episode_files(input).map_err(|e| ExportError::io(input, e))?;
                if found.is_empty() {
                    return Err(ExportError::Usage(format!(
                        "{}: no episodes (*.mcap) in this folder",
                        input.display()
                    )));
                }
                files.extend(found);
            } else {
                files.push(input.clone());
            }
        }
        let mut episodes = Vec::new();
        let mut filtered_out = 0;
        for path in &files {
            let episode = EpisodeFile::open(path)?;
            if self.takes(&episode) {
                episodes.push(episode);
            } else {
                filtered_out += 1;
            }
        }
        if episodes.is_empty() {
            return Err(ExportError::Usage(format!(
                "no episode to export: {} file(s) read, {filtered_out} left out by the filters ({self:?})",
                files.len()
            )));
        }
        Ok(Selected {
            episodes,
            filtered_out,
        })
    }
}
