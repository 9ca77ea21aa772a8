//! A dataset folder episodes are recorded into: opened (created, its interrupted recordings
//! recovered, its `dataset.json` written), and the `episode` record of each new episode.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use tandem_episode::{
    DatasetDescription, DescriptionError, EpisodeInfo, RecoverError, Recovery, WriteError,
    recover_folder,
};

use tandem_protocols::engine::Engine;

/// A dataset folder episodes are recorded into.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The folder.
    pub dir: PathBuf,
    /// The folder's name, recorded in every episode.
    pub name: String,
    /// The collection round its `dataset.json` names, recorded in every episode.
    pub round: u32,
    /// Why its `dataset.json` could not be read, if it could not: recording goes on (round
    /// 0) and the file is left for the operator to fix.
    pub description_problem: Option<DescriptionError>,
    /// The task its `dataset.json` declares, when it is not the one being recorded (the
    /// episodes go in anyway, each naming its own; the operator is told). Protocols may mix:
    /// a DAgger dataset holds demos and corrections.
    pub declared_task: Option<String>,
}

/// Why a dataset's round could not be moved on.
#[derive(Debug, thiserror::Error)]
pub enum RoundError {
    /// Its `dataset.json` cannot be read.
    #[error("the next round cannot start: {0} (fix or delete the file)")]
    Unreadable(#[from] DescriptionError),
    /// Its `dataset.json` cannot be written.
    #[error("the next round cannot start: {0}")]
    Write(#[from] WriteError),
}

impl Dataset {
    /// Opens (creating it if needed) the folder `dir`, recovers any interrupted recording in
    /// it and writes its `dataset.json` if it has none. Returns the recoveries made. A
    /// `dataset.json` that cannot be read is not fatal: see `description_problem`.
    pub fn open(
        dir: &Path,
        task: &str,
        protocol: &str,
    ) -> Result<(Self, Vec<Result<Recovery, RecoverError>>), WriteError> {
        std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            action: "creating the dataset folder",
            cause: source,
        })?;
        let recoveries = recover_folder(dir)?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "dataset".into());
        let mut description_problem = None;
        let mut declared_task = None;
        let round = match DatasetDescription::read(dir) {
            Ok(Some(description)) => {
                if !description.task.is_empty() && description.task != task {
                    declared_task = Some(description.task.clone());
                }
                description.round
            }
            Err(problem) => {
                description_problem = Some(problem);
                0
            }
            Ok(None) => {
                DatasetDescription {
                    name: name.clone(),
                    task: task.into(),
                    protocol: protocol.into(),
                    round: 0,
                    notes: String::new(),
                }
                .write(dir)?;
                0
            }
        };
        Ok((
            Self {
                dir: dir.to_path_buf(),
                name,
                round,
                description_problem,
                declared_task,
            },
            recoveries,
        ))
    }

    /// Moves the dataset on to its next collection round in its `dataset.json` (the rest
    /// of the description kept); the new round. Refused, leaving the file as it is, when
    /// the description cannot be read (the operator's notes are not overwritten).
    pub fn next_round(&mut self) -> Result<u32, RoundError> {
        let mut description =
            DatasetDescription::read(&self.dir)?.unwrap_or_else(|| DatasetDescription {
                name: self.name.clone(),
                task: String::new(),
                protocol: String::new(),
                round: self.round,
                notes: String::new(),
            });
        description.round = description.round.max(self.round) + 1;
        description.write(&self.dir)?;
        self.round = description.round;
        self.description_problem = None;
        Ok(self.round)
    }

    /// The `episode` record of a new episode of `engine` (as reset), starting now, with
    /// images from `cameras`.
    pub fn episode_info(&self, engine: &Engine, cameras: Vec<String>) -> EpisodeInfo {
        let env = engine.env();
        let start_time_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let task = env.task().kind().name();
        let seed = env.config().seed;
        EpisodeInfo {
            episode_id: format!("{task}-{seed:05}-{:x}", start_time_ns / 1_000_000),
            dataset: self.name.clone(),
            task: task.into(),
            robot: env.description().name.clone(),
            protocol: engine.protocol_kind().name().into(),
            protocol_params: engine.protocol_params(),
            round: self.round,
            policy: engine.policy_description(),
            operator: engine.operator_name(),
            seed,
            control_hz: env.config().control_hz,
            cameras,
            instruction: env.task().instruction().into(),
            start_time_ns,
            app_version: env!("CARGO_PKG_VERSION").into(),
            branch: None,
            robot_source: env.profile().map(|_| {
                let source = &env.description().source;
                // The URDF was read from here, so it exists; should it be gone already, the
                // path is recorded as given (and a replay names it when it is not found).
                std::fs::canonicalize(source)
                    .unwrap_or_else(|_| source.clone())
                    .display()
                    .to_string()
            }),
        }
    }
}
