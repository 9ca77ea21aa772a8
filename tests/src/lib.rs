//! Helpers of the end-to-end tests (in `tests/`): headless engines with the scripted
//! operators, and recording them into a dataset folder, exactly as `tandem record` does.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

pub mod onnx;

use std::path::{Path, PathBuf};

use tandem_episode::VideoCodec;
use tandem_protocols::camera_feed::CameraFeed;
use tandem_protocols::engine::Engine;
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::SessionSpec;
use tandem_session::headless::{RecordedEpisode, record_episode};
use tandem_sim::task::TaskKind;

/// The session `tandem record` runs for `task` under `protocol` from `seed`: the scripted
/// operators and the protocol's default policy.
pub fn spec(task: TaskKind, protocol: ProtocolKind, seed: u64) -> SessionSpec {
    SessionSpec {
        task,
        seed,
        protocol,
        operator: OperatorChoice::Expert,
        ..SessionSpec::default()
    }
}

/// An engine for `task` from `seed` under `protocol`, with the scripted operators and the
/// protocol's default policy, no cameras.
pub fn engine(task: TaskKind, protocol: ProtocolKind, seed: u64) -> Engine {
    spec(task, protocol, seed)
        .engine(None, None)
        .expect("the scripted operators drive every task")
        .0
}

/// Records one episode of `task` under `protocol` from `seed` into `dir`.
pub fn record(dir: &Path, task: TaskKind, protocol: ProtocolKind, seed: u64) -> RecordedEpisode {
    record_with_cameras(dir, task, protocol, seed, None, VideoCodec::default())
}

/// Records one episode as [`record`] does, with the images of `cameras` stored as `video`.
pub fn record_with_cameras(
    dir: &Path,
    task: TaskKind,
    protocol: ProtocolKind,
    seed: u64,
    cameras: Option<Box<dyn CameraFeed>>,
    video: VideoCodec,
) -> RecordedEpisode {
    let mut spec = SessionSpec {
        dataset: dir.to_path_buf(),
        ..spec(task, protocol, seed)
    };
    spec.write.video = video;
    let (mut engine, _) = spec.engine(None, cameras).expect("the task builds");
    let (dataset, _) = spec.open_dataset().expect("the dataset folder opens");
    record_episode(&mut engine, &dataset, &spec.write, |_, _| {}).expect("the episode records")
}

/// Writes an ONNX twist policy for the built-in arm at lift into `dir` (`NAME.policy.json`
/// beside `NAME.onnx`): the action `features · weights + bias` of the unnormalised state and
/// the cube's offset from the tool (`weights` is `width × 9`, `width` that state's width, or
/// another to write a model that does not fit its manifest). Returns the manifest's path.
pub fn write_onnx_policy(dir: &Path, name: &str, weights: &[f32], bias: &[f32; 9]) -> PathBuf {
    let (features, control_hz) = lift_features();
    onnx::write_affine(&dir.join(format!("{name}.onnx")), "actions", weights, bias);
    let manifest = serde_json::json!({
        "format_version": 1,
        "features": features,
        "history": 1,
        "actions": {"layout": "twist", "frame": "world", "horizon": 1},
        "control_hz": control_hz,
        "model": {"onnx": {"file": format!("{name}.onnx")}},
    });
    write_manifest(&dir.join(format!("{name}.policy.json")), &manifest)
}

/// Writes an ONNX value monitor for the built-in arm at lift into `dir`
/// (`NAME.monitor.json` beside `NAME.onnx`, BCVA's rule): the output `output` is
/// `features · weights + bias` of the same features as [`write_onnx_policy`]'s (`weights`
/// is `width × bias.len()`). Returns the manifest's path.
pub fn write_onnx_monitor(
    dir: &Path,
    name: &str,
    output: &str,
    weights: &[f32],
    bias: &[f32],
) -> PathBuf {
    let (features, control_hz) = lift_features();
    onnx::write_affine(&dir.join(format!("{name}.onnx")), output, weights, bias);
    let manifest = serde_json::json!({
        "format_version": 1,
        "kind": "value",
        "features": features,
        "history": 1,
        "rule": {"bcva": {"epsilon": -0.5, "nu_s": 1.0}},
        "control_hz": control_hz,
        "model": {"onnx": {"file": format!("{name}.onnx")}},
        "provenance": {
            "dataset": "none", "dataset_hash": "0", "episodes": 0,
            "parameters": {}, "figures": {}, "trainer": "tandem tests",
        },
    });
    write_manifest(&dir.join(format!("{name}.monitor.json")), &manifest)
}

/// The manifests' `features` of the built-in arm at lift (the unnormalised state and the
/// cube's offset from the tool), and the control rate.
fn lift_features() -> (serde_json::Value, u32) {
    let env = tandem_sim::env::Env::new(tandem_sim::env::EnvConfig::new(TaskKind::Lift, 0))
        .expect("the task builds");
    let state = env.observation().to_vector().len();
    let width = state + 3;
    let mut names = tandem_monitor::features::obs_names(state);
    names.extend(["cube_dx", "cube_dy", "cube_dz"].map(String::from));
    let features = serde_json::json!({
        "source": "obs_state+objects",
        "names": names,
        "objects": ["cube"],
        "robot": env.description().name,
        "task": "lift",
        "mean": vec![0.0; width],
        "std": vec![1.0; width],
    });
    (features, env.config().control_hz)
}

fn write_manifest(path: &Path, manifest: &serde_json::Value) -> PathBuf {
    std::fs::write(path, serde_json::to_string_pretty(manifest).expect("json"))
        .expect("writes the manifest");
    path.to_path_buf()
}

/// An ONNX value monitor for the built-in arm at lift that runs at the training mean (so it
/// loads) and gives infinity once the arm's state sums large enough, partway through an
/// episode: a monitor that stops while it runs. Returns the manifest's path.
pub fn overflowing_onnx_monitor(dir: &Path) -> PathBuf {
    write_onnx_monitor(
        dir,
        "overflow",
        "value",
        &vec![1e38; lift_policy_width()],
        &[0.0],
    )
}

/// The state width of the built-in arm at lift with the cube's offset (what
/// [`write_onnx_policy`]'s policies read).
pub fn lift_policy_width() -> usize {
    let env = tandem_sim::env::Env::new(tandem_sim::env::EnvConfig::new(TaskKind::Lift, 0))
        .expect("the task builds");
    env.observation().to_vector().len() + 3
}
