//! A LeRobot v3.0 dataset from episode files (`tandem export lerobot`).
//!
//! The layout LeRobot 0.4-0.6's `LeRobotDataset` loads:
//!
//! - `meta/info.json`: version, rate, features (dtype, shape, names; video info), totals,
//!   path templates, robot type, splits;
//! - `meta/tasks.parquet`: one row per task (the episodes' instructions), the string as
//!   pandas' index `task`;
//! - `meta/episodes/chunk-000/file-000.parquet`: one row per episode, where its rows and
//!   frames are (`dataset_to_index` exclusive) and its statistics (`stats/<feature>/<stat>`);
//! - `meta/stats.json`: every numeric feature's statistics over the dataset;
//! - `data/chunk-XXX/file-YYY.parquet`: one row per step, exactly the declared features
//!   (LeRobot's loader refuses an undeclared column);
//! - `videos/observation.images.<camera>/chunk-XXX/file-YYY.mp4`: each RGB camera as H.264,
//!   episodes one after another (each from a keyframe, frame `k` of the file at `k / fps`).
//!
//! Everything is written into a hidden sibling folder renamed to the output only once
//! complete, so an interrupted export leaves no dataset that looks finished. The same
//! episodes give the same bytes.

mod camera;
mod meta;
mod rows;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use tandem_episode::EpisodeFile;

use crate::ExportError;
use crate::stats::FeatureStats;
use crate::table::TableWriter;
use crate::video::VideoSettings;
use camera::CameraStream;
pub use rows::Feature;

/// Files per chunk folder (LeRobot's `chunks_size`).
pub const CHUNK_SIZE: usize = 1000;
/// A data file is closed after the episode that takes it past this size (LeRobot's
/// `data_files_size_in_mb`).
pub const DATA_FILE_MB: u64 = 100;
/// A video file is closed after the episode that takes it past this size (LeRobot's
/// `video_files_size_in_mb`).
pub const VIDEO_FILE_MB: u64 = 200;

/// How to write the dataset.
#[derive(Clone, Debug)]
pub struct LerobotOptions {
    /// The dataset folder to create (it must not exist).
    pub out: PathBuf,
    /// How camera streams are encoded (`fps` is taken from the episodes).
    pub video: VideoSettings,
}

/// What an export wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct LerobotSummary {
    /// Episodes written.
    pub episodes: usize,
    /// Rows (frames) written.
    pub frames: usize,
    /// Distinct tasks.
    pub tasks: usize,
    /// The cameras written as videos.
    pub cameras: Vec<String>,
    /// Rows whose camera frame repeats an earlier one (the camera had no image of that step),
    /// over all cameras.
    pub repeated_frames: usize,
    /// Depth streams not exported (LeRobot's RGB videos cannot hold them losslessly).
    pub depth_streams_skipped: usize,
    /// Bytes written in all.
    pub bytes: u64,
}

/// Progress of an export, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Episodes written.
    pub done: usize,
    /// Episodes to write.
    pub total: usize,
}

/// The dataset-wide facts every episode must agree on.
struct Shape {
    fps: u32,
    robot: String,
    state_width: usize,
    cameras: Vec<String>,
    /// Some step of some episode holds the policy's proposal (the column exists).
    policy_action: bool,
    /// Some step of some episode holds the human's command.
    human_action: bool,
}

impl Shape {
    fn of(episodes: &[EpisodeFile]) -> Result<Shape, ExportError> {
        let first = &episodes[0];
        let state_width = first
            .steps()?
            .first()
            .map(|s| s.obs_state.len())
            .ok_or_else(|| ExportError::Mismatch {
                path: first.path().to_path_buf(),
                message: "the episode holds no step".to_string(),
            })?;
        let shape = Shape {
            fps: first.info.control_hz,
            robot: first.info.robot.clone(),
            state_width,
            cameras: first.info.cameras.clone(),
            policy_action: false,
            human_action: false,
        };
        if shape.fps == 0 {
            return Err(ExportError::Mismatch {
                path: first.path().to_path_buf(),
                message: "control_hz is 0".to_string(),
            });
        }
        let mut shape = shape;
        for e in episodes {
            for s in e.steps()? {
                shape.policy_action |= s.policy_action.is_some();
                shape.human_action |= s.human_action.is_some();
            }
        }
        for e in &episodes[1..] {
            let differs = |what: &str, theirs: String, ours: String| ExportError::Mismatch {
                path: e.path().to_path_buf(),
                message: format!(
                    "its {what} is {theirs}, the dataset's (from {}) {ours}: export them separately (the filters tell them apart)",
                    first.path().display()
                ),
            };
            if e.info.control_hz != shape.fps {
                return Err(differs(
                    "control rate",
                    format!("{} Hz", e.info.control_hz),
                    format!("{} Hz", shape.fps),
                ));
            }
            if e.info.robot != shape.robot {
                return Err(differs("robot", e.info.robot.clone(), shape.robot.clone()));
            }
            if e.info.cameras != shape.cameras {
                let names = |c: &[String]| {
                    if c.is_empty() {
                        "none (state only)".to_string()
                    } else {
                        c.join(", ")
                    }
                };
                return Err(differs(
                    "camera set",
                    names(&e.info.cameras),
                    names(&shape.cameras),
                ));
            }
        }
        Ok(shape)
    }
}

/// The data table's files: the open one, rolled over past [`DATA_FILE_MB`].
struct DataFiles {
    writer: Option<TableWriter>,
    number: usize,
    bytes: u64,
}

impl DataFiles {
    /// Writes one episode's rows; returns the chunk and file they went into.
    fn write(
        &mut self,
        root: &Path,
        table: &rows::EpisodeRows,
    ) -> Result<(usize, usize), ExportError> {
        let writer = match self.writer.as_mut() {
            Some(w) => w,
            None => {
                let path = root.join(data_path(self.number));
                create_parent(&path)?;
                self.writer
                    .insert(TableWriter::create(&path, &table.columns, Vec::new())?)
            }
        };
        writer.write(table.len, &table.columns)?;
        let at = chunk_of(self.number);
        self.bytes += (table.len * table.row_bytes()) as u64;
        if self.bytes > DATA_FILE_MB << 20 {
            self.finish()?;
            self.number += 1;
            self.bytes = 0;
        }
        Ok(at)
    }

    fn finish(&mut self) -> Result<(), ExportError> {
        match self.writer.take() {
            Some(w) => w.finish(),
            None => Ok(()),
        }
    }
}

/// Every numeric feature's values over the dataset, for its statistics.
#[derive(Default)]
struct DatasetValues {
    features: BTreeMap<&'static str, (usize, Vec<f32>)>,
}

impl DatasetValues {
    fn add(&mut self, table: &rows::EpisodeRows) {
        for column in &table.columns {
            let Some((name, stats)) = table.stats.iter().find(|(n, _)| *n == column.name) else {
                continue;
            };
            let entry = self
                .features
                .entry(name)
                .or_insert((stats.min.len(), Vec::new()));
            entry
                .1
                .extend(rows::numeric(&column.values).unwrap_or_default());
        }
    }

    fn stats(self) -> Vec<(String, FeatureStats)> {
        self.features
            .into_iter()
            .map(|(name, (width, values))| {
                (name.to_string(), FeatureStats::of_vectors(&values, width))
            })
            .collect()
    }
}

/// Writes the LeRobot v3.0 dataset of `episodes` (in order) to `options.out`.
pub fn export(
    episodes: &[EpisodeFile],
    options: &LerobotOptions,
    mut progress: impl FnMut(Progress),
) -> Result<LerobotSummary, ExportError> {
    if episodes.is_empty() {
        return Err(ExportError::Usage("no episode to export".to_string()));
    }
    let out = &options.out;
    if out.exists() {
        return Err(ExportError::Usage(format!(
            "{} exists: choose a new folder (an export never writes into an existing one)",
            out.display()
        )));
    }
    let staging = staging_dir(out)?;
    match write_all(episodes, options, &staging, &mut progress) {
        Ok(summary) => {
            fs::rename(&staging, out).map_err(|e| ExportError::io(out, e))?;
            Ok(summary)
        }
        Err(e) => {
            // Nothing half-written stays behind; the episodes were only read.
            let _ = fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

/// Where the window exports the dataset folder `dataset` to: `<dataset>-lerobot` beside it,
/// or `-lerobot-2`, `-lerobot-3`… if taken (an export never writes into an existing folder).
pub fn free_output(dataset: &Path) -> PathBuf {
    let name = dataset.file_name().map_or_else(
        || "dataset".to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let parent = dataset.parent().unwrap_or(Path::new("."));
    let mut candidate = parent.join(format!("{name}-lerobot"));
    let mut n = 2;
    while candidate.exists() {
        candidate = parent.join(format!("{name}-lerobot-{n}"));
        n += 1;
    }
    candidate
}

/// The hidden sibling folder an export is written in, emptied of an earlier interrupted one.
fn staging_dir(out: &Path) -> Result<PathBuf, ExportError> {
    let name = out
        .file_name()
        .ok_or_else(|| ExportError::Usage(format!("{}: not a folder name", out.display())))?;
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty());
    let parent = parent.unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(ExportError::Usage(format!(
            "{}: its parent folder does not exist",
            out.display()
        )));
    }
    let staging = parent.join(format!(".{}.partial", name.to_string_lossy()));
    if staging.exists() {
        fs::remove_dir_all(&staging).map_err(|e| ExportError::io(&staging, e))?;
    }
    fs::create_dir_all(&staging).map_err(|e| ExportError::io(&staging, e))?;
    Ok(staging)
}

fn write_all(
    episodes: &[EpisodeFile],
    options: &LerobotOptions,
    root: &Path,
    progress: &mut impl FnMut(Progress),
) -> Result<LerobotSummary, ExportError> {
    let shape = Shape::of(episodes)?;
    let video = VideoSettings {
        fps: shape.fps,
        ..options.video
    };
    let tasks = task_list(episodes);
    let features = rows::features(shape.state_width, shape.policy_action, shape.human_action);
    let mut cameras: Vec<CameraStream> =
        shape.cameras.iter().map(|c| CameraStream::new(c)).collect();
    let mut data = DataFiles {
        writer: None,
        number: 0,
        bytes: 0,
    };
    let mut values = DatasetValues::default();
    let mut episode_rows = Vec::new();
    let mut repeated_frames = 0;
    let mut depth_streams_skipped = 0;
    let mut index = 0i64;
    for (e, episode) in episodes.iter().enumerate() {
        let task = task_of(episode);
        let task_index = tasks.iter().position(|t| *t == task).unwrap_or(0) as i64;
        let at = rows::Placement {
            episode_index: e as i64,
            first_index: index,
            task_index,
            fps: shape.fps,
        };
        let table = rows::read(episode, &features, at)?;
        let (data_chunk, data_file) = data.write(root, &table)?;
        values.add(&table);
        let mut placements = Vec::new();
        for camera in &mut cameras {
            let (placement, repeated) = camera.write_episode(episode, table.len, root, video)?;
            repeated_frames += repeated;
            placements.push(placement);
        }
        depth_streams_skipped += episode
            .topics()
            .iter()
            .filter(|t| t.topic.ends_with("/depth"))
            .count();
        episode_rows.push(meta::EpisodeRow {
            episode_index: e as i64,
            task,
            length: table.len as i64,
            data_chunk,
            data_file,
            from_index: index,
            to_index: index + table.len as i64,
            cameras: placements,
            stats: table.stats,
            episode_id: episode.info.episode_id.clone(),
            protocol: episode.info.protocol.clone(),
            success: episode.outcome.success,
            seed: episode.info.seed,
        });
        index += table.len as i64;
        progress(Progress {
            done: e + 1,
            total: episodes.len(),
        });
    }
    data.finish()?;
    let mut dataset_stats = values.stats();
    let mut camera_info = Vec::new();
    for camera in cameras {
        if let Some(writer) = camera.writer {
            writer.finish()?;
        }
        dataset_stats.push((
            camera.key.clone(),
            FeatureStats::of_histograms(&camera.histograms, camera.frames),
        ));
        let (width, height) = camera.size.unwrap_or((0, 0));
        camera_info.push(meta::CameraInfo {
            key: camera.key,
            width,
            height,
        });
    }
    let frames = index as usize;
    meta::write_tasks(root, &tasks)?;
    meta::write_episodes(root, &episode_rows, &features, &camera_info)?;
    meta::write_stats(root, &dataset_stats)?;
    meta::write_info(
        root,
        &meta::Info {
            robot_type: &shape.robot,
            fps: shape.fps,
            episodes: episodes.len(),
            frames,
            tasks: tasks.len(),
            features: &features,
            cameras: &camera_info,
            video,
        },
    )?;
    Ok(LerobotSummary {
        episodes: episodes.len(),
        frames,
        tasks: tasks.len(),
        cameras: shape.cameras,
        repeated_frames,
        depth_streams_skipped,
        bytes: folder_bytes(root),
    })
}

/// The episode's task string: its language instruction, or the task's name without one.
fn task_of(episode: &EpisodeFile) -> String {
    if episode.info.instruction.is_empty() {
        episode.info.task.clone()
    } else {
        episode.info.instruction.clone()
    }
}

/// The distinct tasks, in order of first appearance.
fn task_list(episodes: &[EpisodeFile]) -> Vec<String> {
    let mut tasks: Vec<String> = Vec::new();
    for e in episodes {
        let t = task_of(e);
        if !tasks.contains(&t) {
            tasks.push(t);
        }
    }
    tasks
}

/// A file number's chunk and index within it.
fn chunk_of(number: usize) -> (usize, usize) {
    (number / CHUNK_SIZE, number % CHUNK_SIZE)
}

/// The data file of a number, as `info.json`'s `data_path` template makes it.
fn data_path(number: usize) -> String {
    let (chunk, file) = chunk_of(number);
    format!("data/chunk-{chunk:03}/file-{file:03}.parquet")
}

/// A camera's video file of a number, as `info.json`'s `video_path` template makes it.
fn video_path(key: &str, number: usize) -> String {
    let (chunk, file) = chunk_of(number);
    format!("videos/{key}/chunk-{chunk:03}/file-{file:03}.mp4")
}

fn create_parent(path: &Path) -> Result<(), ExportError> {
    match path.parent() {
        Some(dir) => fs::create_dir_all(dir).map_err(|e| ExportError::io(dir, e)),
        None => Ok(()),
    }
}

/// Bytes of every file under `dir`.
fn folder_bytes(dir: &Path) -> u64 {
    let Ok(entries) = fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => folder_bytes(&e.path()),
            _ => e.metadata().map_or(0, |m| m.len()),
        })
        .sum()
}
