//! The dataset's `meta/` folder: `info.json`, `tasks.parquet`, the episodes table and
//! `stats.json`.

use std::fs;
use std::path::Path;

use serde_json::{Map, Value, json};

use super::rows::Feature;
use super::{CHUNK_SIZE, DATA_FILE_MB, VIDEO_FILE_MB};
use crate::ExportError;
use crate::stats::FeatureStats;
use crate::table::{Column, Values, write_table};
use crate::video::VideoSettings;

/// One camera's video feature.
pub struct CameraInfo {
    /// Its feature key (`observation.images.<camera>`).
    pub key: String,
    /// Frame width (pixels).
    pub width: u32,
    /// Frame height (pixels).
    pub height: u32,
}

/// Where one episode's frames of one camera are.
pub struct CameraRow {
    pub chunk: usize,
    pub file: usize,
    pub from_timestamp: f64,
    pub to_timestamp: f64,
    pub stats: FeatureStats,
}

/// One row of the episodes table.
pub struct EpisodeRow {
    pub episode_index: i64,
    pub task: String,
    pub length: i64,
    pub data_chunk: usize,
    pub data_file: usize,
    pub from_index: i64,
    /// Exclusive.
    pub to_index: i64,
    /// In the dataset's camera order.
    pub cameras: Vec<CameraRow>,
    pub stats: Vec<(&'static str, FeatureStats)>,
    pub episode_id: String,
    pub protocol: String,
    pub success: bool,
    pub seed: u64,
}

/// What `info.json` says of the dataset.
pub struct Info<'a> {
    pub robot_type: &'a str,
    pub fps: u32,
    pub episodes: usize,
    pub frames: usize,
    pub tasks: usize,
    pub features: &'a [Feature],
    pub cameras: &'a [CameraInfo],
    pub video: VideoSettings,
}

/// `meta/tasks.parquet`: `task_index` by row, the task string as pandas' index `task`
/// (LeRobot reads a task back as `tasks.iloc[task_index].name`).
pub fn write_tasks(root: &Path, tasks: &[String]) -> Result<(), ExportError> {
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null}
        ],
        "pandas_version": "2.2.0"
    });
    let columns = [
        Column::scalar("task", Values::Str(tasks.to_vec())),
        Column::scalar("task_index", Values::I64((0..tasks.len() as i64).collect())),
    ];
    let path = root.join("meta/tasks.parquet");
    super::create_parent(&path)?;
    write_table(
        &path,
        tasks.len(),
        &columns,
        vec![("pandas".to_string(), pandas.to_string())],
    )
}

/// `meta/episodes/chunk-000/file-000.parquet`: one row per episode.
pub fn write_episodes(
    root: &Path,
    rows: &[EpisodeRow],
    features: &[Feature],
    cameras: &[CameraInfo],
) -> Result<(), ExportError> {
    let n = rows.len();
    let ints = |f: &dyn Fn(&EpisodeRow) -> i64| Values::I64(rows.iter().map(f).collect());
    let mut columns = vec![
        Column::scalar("episode_index", ints(&|r| r.episode_index)),
        Column::list(
            "tasks",
            &[1],
            Values::Str(rows.iter().map(|r| r.task.clone()).collect()),
        ),
        Column::scalar("length", ints(&|r| r.length)),
        Column::scalar("data/chunk_index", ints(&|r| r.data_chunk as i64)),
        Column::scalar("data/file_index", ints(&|r| r.data_file as i64)),
        Column::scalar("dataset_from_index", ints(&|r| r.from_index)),
        Column::scalar("dataset_to_index", ints(&|r| r.to_index)),
    ];
    for (c, camera) in cameras.iter().enumerate() {
        let key = &camera.key;
        columns.extend([
            Column::scalar(
                &format!("videos/{key}/chunk_index"),
                ints(&|r| r.cameras[c].chunk as i64),
            ),
            Column::scalar(
                &format!("videos/{key}/file_index"),
                ints(&|r| r.cameras[c].file as i64),
            ),
            Column::scalar(
                &format!("videos/{key}/from_timestamp"),
                Values::F64(rows.iter().map(|r| r.cameras[c].from_timestamp).collect()),
            ),
            Column::scalar(
                &format!("videos/{key}/to_timestamp"),
                Values::F64(rows.iter().map(|r| r.cameras[c].to_timestamp).collect()),
            ),
        ]);
    }
    // Statistics: the data features', then the cameras'.
    let mut stat_features: Vec<(String, Vec<&FeatureStats>)> = Vec::new();
    for feature in features {
        let per_episode: Option<Vec<&FeatureStats>> = rows
            .iter()
            .map(|r| {
                r.stats
                    .iter()
                    .find(|(n, _)| *n == feature.name)
                    .map(|(_, s)| s)
            })
            .collect();
        if let Some(s) = per_episode {
            stat_features.push((feature.name.to_string(), s));
        }
    }
    for (c, camera) in cameras.iter().enumerate() {
        stat_features.push((
            camera.key.clone(),
            rows.iter().map(|r| &r.cameras[c].stats).collect(),
        ));
    }
    for (name, per_episode) in &stat_features {
        let image = per_episode.first().is_some_and(|s| s.image);
        let width = per_episode.first().map_or(0, |s| s.min.len());
        let shape: Vec<usize> = if image {
            vec![width, 1, 1]
        } else {
            vec![width]
        };
        let names: Vec<&str> = per_episode
            .first()
            .map(|s| s.entries().into_iter().map(|(n, _)| n).collect())
            .unwrap_or_default();
        for (k, stat) in names.iter().enumerate() {
            let values: Vec<f64> = per_episode
                .iter()
                .flat_map(|s| s.entries().swap_remove(k).1)
                .collect();
            columns.push(Column::list(
                &format!("stats/{name}/{stat}"),
                &shape,
                Values::F64(values),
            ));
        }
        columns.push(Column::list(
            &format!("stats/{name}/count"),
            &[1],
            Values::I64(per_episode.iter().map(|s| s.count).collect()),
        ));
    }
    columns.extend([
        Column::scalar("meta/episodes/chunk_index", Values::I64(vec![0; n])),
        Column::scalar("meta/episodes/file_index", Values::I64(vec![0; n])),
        // Tandem's own: which recorded episode each row came from.
        Column::scalar(
            "tandem_episode_id",
            Values::Str(rows.iter().map(|r| r.episode_id.clone()).collect()),
        ),
        Column::scalar(
            "tandem_protocol",
            Values::Str(rows.iter().map(|r| r.protocol.clone()).collect()),
        ),
        Column::scalar(
            "tandem_success",
            Values::Bool(rows.iter().map(|r| r.success).collect()),
        ),
        Column::scalar(
            "tandem_seed",
            Values::I64(rows.iter().map(|r| r.seed as i64).collect()),
        ),
    ]);
    let path = root.join("meta/episodes/chunk-000/file-000.parquet");
    super::create_parent(&path)?;
    write_table(&path, n, &columns, Vec::new())
}

/// `meta/stats.json`: each feature's statistics over the whole dataset.
pub fn write_stats(root: &Path, stats: &[(String, FeatureStats)]) -> Result<(), ExportError> {
    let mut map = Map::new();
    for (name, s) in stats {
        if let Some(value) = s.to_json() {
            map.insert(name.clone(), value);
        }
    }
    write_json(&root.join("meta/stats.json"), &Value::Object(map))
}

/// `meta/info.json`.
pub fn write_info(root: &Path, info: &Info) -> Result<(), ExportError> {
    let mut features = Map::new();
    for f in info.features {
        features.insert(
            f.name.to_string(),
            json!({"dtype": f.dtype, "shape": [f.width], "names": f.names}),
        );
    }
    for c in info.cameras {
        features.insert(
            c.key.clone(),
            json!({
                "dtype": "video",
                "shape": [c.height, c.width, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": c.height,
                    "video.width": c.width,
                    "video.codec": "h264",
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": false,
                    "video.fps": info.fps,
                    "video.channels": 3,
                    "video.g": info.video.keyframe_interval,
                    "has_audio": false,
                    "is_depth_map": false
                }
            }),
        );
    }
    let value = json!({
        "codebase_version": "v3.0",
        "robot_type": info.robot_type,
        "total_episodes": info.episodes,
        "total_frames": info.frames,
        "total_tasks": info.tasks,
        "chunks_size": CHUNK_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": info.fps,
        "splits": {"train": format!("0:{}", info.episodes)},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": if info.cameras.is_empty() {
            Value::Null
        } else {
            json!("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4")
        },
        "features": features,
    });
    write_json(&root.join("meta/info.json"), &value)
}

fn write_json(path: &Path, value: &Value) -> Result<(), ExportError> {
    super::create_parent(path)?;
    let text = serde_json::to_string_pretty(value).map_err(|e| ExportError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    fs::write(path, text + "\n").map_err(|e| ExportError::io(path, e))
}
