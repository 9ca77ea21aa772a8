//! Helpers of the end-to-end tests (in `tests/`): headless engines with the scripted
//! operators, and recording them into a dataset folder, exactly as `tandem record` does.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::Path;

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
    let spec = SessionSpec {
        dataset: dir.to_path_buf(),
        ..spec(task, protocol, seed)
    };
    let (mut engine, _) = spec.engine(None, None).expect("the task builds");
    let (dataset, _) = spec.open_dataset().expect("the dataset folder opens");
    record_episode(&mut engine, &dataset, &spec.write, |_, _| {}).expect("the episode records")
}
