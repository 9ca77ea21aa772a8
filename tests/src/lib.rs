//! Helpers of the end-to-end tests (in `tests/`): headless engines with the scripted
//! operators, and recording them into a dataset folder, exactly as `tandem record` does.

use std::path::Path;

use tandem_episode::WriteConfig;
use tandem_protocols::dataset::Dataset;
use tandem_protocols::engine::Engine;
use tandem_protocols::headless::{RecordedEpisode, record_episode};
use tandem_protocols::operator::{OperatorChoice, Operators, PolicyConfig};
use tandem_protocols::protocol::ProtocolKind;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::task::TaskKind;

/// An engine for `task` from `seed` under `protocol`, with the scripted operators and the
/// protocol's default policy, no cameras.
pub fn engine(task: TaskKind, protocol: ProtocolKind, seed: u64) -> Engine {
    let env = Env::new(EnvConfig::new(task, seed)).expect("the task builds");
    let policy = PolicyConfig {
        noise: None,
        inject: None,
    };
    let operators = Operators::for_protocol(protocol, OperatorChoice::Expert, &env, None, &policy)
        .expect("the scripted operators drive every task");
    Engine::new(env, protocol.build(), operators)
}

/// Records one episode of `task` under `protocol` from `seed` into `dir`.
pub fn record(dir: &Path, task: TaskKind, protocol: ProtocolKind, seed: u64) -> RecordedEpisode {
    let (dataset, _) =
        Dataset::open(dir, task.name(), protocol.name()).expect("the dataset folder opens");
    let mut engine = engine(task, protocol, seed);
    record_episode(&mut engine, &dataset, &WriteConfig::default(), |_, _| {})
        .expect("the episode records")
}
