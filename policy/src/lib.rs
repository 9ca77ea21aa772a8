//! Tandem's learned policies: the researcher's own policy in the loop of every protocol
//! (`docs/policy-format.md`).
//!
//! - [`observation`]: what a policy is shown (the step's `obs_state`, the objects from the
//!   tool, the cameras' images, the instruction, a history);
//! - [`action`]: how its action rows are laid out and its chunks scheduled;
//! - [`manifest`]: the policy file, `NAME.policy.json` beside its model;
//! - [`networks`]: the built-in MLP policy's networks (motion, and a gripper network blind
//!   to the gripper's state);
//! - [`fit`]: behaviour cloning of the built-in MLP from recorded episodes;
//! - [`source`]: where the actions come from: a policy file run in-process (ONNX with rten,
//!   or the built-in MLP), or a policy server;
//! - [`wire`] and [`client`]: openpi's WebSocket policy protocol (msgpack-numpy);
//! - [`server`]: the same protocol served from Rust (tests, benchmarks);
//! - [`operator`]: a policy as the step engine's operator, on a thread of its own, held
//!   safe when it is slow, wrong or gone.

pub mod action;
pub mod client;
pub mod fit;
pub mod manifest;
pub mod networks;
pub mod observation;
pub mod operator;
pub mod server;
pub mod source;
pub mod wire;

use std::path::{Path, PathBuf};

use tandem_protocols::operator::PolicyConfig;
use tandem_sim::env::Env;

pub use operator::{LearnedPolicy, PolicyPace, PolicyTiming};

/// Why a policy cannot be loaded, reached or run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// A policy file (or its model) is unusable: the message names the file.
    #[error("{}: {problem}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// The policy was made for another robot, task or state (the file or URL, both sides).
    #[error("{}: {problem}", path.display())]
    Mismatch {
        /// The policy file, or the server's URL.
        path: PathBuf,
        /// Both sides.
        problem: String,
    },
    /// The policy cannot run here (what it reads is missing, its thread cannot start).
    #[error("{0}")]
    Unsuitable(String),
    /// The server cannot be reached.
    #[error("{url}: {problem}")]
    Connect {
        /// The server's URL.
        url: String,
        /// Why.
        problem: String,
    },
    /// The server reported an error (openpi sends its traceback).
    #[error("the policy server failed: {}", .0.lines().last().unwrap_or_default())]
    Server(String),
    /// An answer that is not a chunk of actions (wrong shape, dtype, non-finite values).
    #[error("the policy's answer is refused: {0}")]
    Malformed(String),
    /// The connection was lost.
    #[error("the policy server is gone: {0}")]
    Lost(String),
    /// No answer in time.
    #[error("{0}")]
    Timeout(String),
}

/// Which policy drives under the protocols where a policy drives.
#[derive(Clone, Debug, PartialEq)]
pub enum PolicyChoice {
    /// The task's scripted expert, with noise and an injected failure (the default).
    Scripted(PolicyConfig),
    /// A policy file (`NAME.policy.json`, or `NAME.onnx` with its manifest beside it).
    File(PathBuf),
    /// A policy server speaking openpi's WebSocket protocol (`ws://host:port`).
    Server(String),
}

impl Default for PolicyChoice {
    fn default() -> Self {
        Self::Scripted(PolicyConfig::default())
    }
}

impl PolicyChoice {
    /// The choice a command line or a text field names: a `ws://` URL is a server, anything
    /// else a policy file.
    pub fn named(text: &str) -> Self {
        let text = text.trim();
        if text.starts_with("ws://") || text.starts_with("wss://") {
            Self::Server(text.to_string())
        } else {
            Self::File(PathBuf::from(text))
        }
    }

    /// Whether it is a learned policy (a file or a server), not the scripted expert.
    pub fn is_learned(&self) -> bool {
        !matches!(self, Self::Scripted(_))
    }

    /// The scripted expert's settings (the defaults for a learned policy).
    pub fn scripted(&self) -> PolicyConfig {
        match self {
            Self::Scripted(config) => *config,
            _ => PolicyConfig::default(),
        }
    }

    /// Starts the learned policy on `env` at `pace` (`None` for the scripted expert, which
    /// the protocols' operators make themselves), checked against `env`'s robot and task.
    pub fn start(&self, env: &Env, pace: PolicyPace) -> Result<Option<LearnedPolicy>, PolicyError> {
        let period = std::time::Duration::from_secs_f32(env.control_period());
        let timing = PolicyTiming::at(pace, period);
        let source: Box<dyn source::PolicySource> = match self {
            Self::Scripted(_) => return Ok(None),
            Self::File(path) => {
                let policy = source::FilePolicy::load(path)?;
                policy.check(env)?;
                Box::new(policy)
            }
            Self::Server(url) => Box::new(source::ServerPolicy::connect(url, env)?),
        };
        LearnedPolicy::start(source, env, timing).map(Some)
    }
}

/// The SHA-256 of `bytes`, in hex (the episode records its policy's).
pub(crate) fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// `NAME` of `NAME.policy.json` (or of any file, without its extension).
pub(crate) fn stem(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    name.strip_suffix(&format!(".{}", manifest::MANIFEST_EXTENSION))
        .map(str::to_string)
        .unwrap_or_else(|| {
            path.file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or(name)
        })
}
