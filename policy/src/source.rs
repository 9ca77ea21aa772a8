//! Where a learned policy's actions come from: a policy file run in-process
//! ([`FilePolicy`]: an ONNX model with rten, or the built-in MLP), or a policy server
//! ([`ServerPolicy`]: openpi's WebSocket protocol). Both say what they read and how their
//! actions are laid out as a [`Plan`], and propose a chunk of checked rows per observation.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::networks::Networks;
use rmpv::Value;
use tandem_command::CommandFrame;
use tandem_monitor::features::MAX_YAW_SYMMETRY;
use tandem_monitor::onnx::OnnxModel;
use tandem_sim::env::Env;

use crate::PolicyError;
use crate::action::{ActionLayout, ChunkSchedule};
use crate::client::PolicyClient;
use crate::manifest::{Manifest, PolicyModel};
use crate::observation::{Observation, ObservationSpec};
use crate::wire;

/// What a policy reads and how its actions are executed.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// What it is shown.
    pub observation: ObservationSpec,
    /// How its rows are laid out.
    pub layout: ActionLayout,
    /// The frame its twists are in.
    pub frame: CommandFrame,
    /// How its chunks are executed.
    pub schedule: ChunkSchedule,
}

/// A source of a policy's actions, run on the policy's thread.
pub trait PolicySource: Send {
    /// What it is, recorded as the episode's `policy` (name, file and hash, or URL and the
    /// server's metadata).
    fn describe(&self) -> BTreeMap<String, String>;

    /// What it reads and how its actions are executed.
    fn plan(&self) -> &Plan;

    /// The chunk it proposes for `observation`: rows of the plan's layout, checked.
    fn infer(&mut self, observation: &Observation) -> Result<Vec<Vec<f32>>, PolicyError>;

    /// Called about once a second while nothing is asked (a server's keep-alive, a
    /// reconnection).
    fn idle(&mut self) {}
}

/// A policy file's model, loaded.
enum Model {
    Onnx(Box<OnnxModel>),
    /// The built-in MLP's networks.
    Mlp(Networks),
}

/// A policy file (`NAME.policy.json` and its model) run in-process.
pub struct FilePolicy {
    path: PathBuf,
    manifest: Manifest,
    model: Model,
    plan: Plan,
    sha256: String,
}

impl FilePolicy {
    /// Loads the policy file at `path` (a manifest, or an ONNX model with its manifest
    /// beside it as `NAME.policy.json`); every problem names the file.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let path = manifest_of(path);
        let manifest = Manifest::load(&path)?;
        let model_path = manifest.model_path(&path);
        let bad = |problem: String| PolicyError::BadFile {
            path: model_path.clone(),
            problem,
        };
        let bytes = tandem_sim::files::read_bytes(&model_path, tandem_sim::files::MAX_MODEL_BYTES)
            .map_err(|e| bad(format!("cannot read it: {e}")))?;
        let sha256 = crate::sha256_hex(&bytes);
        let width = manifest.input_width();
        let inputs = width * manifest.history;
        let outputs = manifest.actions.horizon * manifest.actions.layout.width();
        let model = match &manifest.model {
            PolicyModel::Onnx { .. } => {
                let shape = if manifest.history == 1 {
                    vec![1, width]
                } else {
                    vec![1, manifest.history, width]
                };
                let model = OnnxModel::load(&model_path, &shape).map_err(|e| {
                    bad(format!(
                        "{e} (its manifest declares {width} features over {} steps)",
                        manifest.history
                    ))
                })?;
                if !model.output_names().any(|n| n == "actions") {
                    return Err(bad(format!(
                        "none of its outputs ({}) is named `actions`",
                        model.output_names().collect::<Vec<_>>().join(", ")
                    )));
                }
                Model::Onnx(Box::new(model))
            }
            PolicyModel::Mlp {
                hidden, members, ..
            } => Model::Mlp(
                Networks::from_bytes(
                    &bytes,
                    *members,
                    manifest.gripper_blind_to(),
                    inputs,
                    hidden,
                    outputs,
                )
                .map_err(|e| bad(format!("weights that do not fit the manifest: {e}")))?,
            ),
        };
        let plan = Plan {
            observation: manifest.observation(),
            layout: manifest.actions.layout,
            frame: manifest.actions.frame,
            schedule: manifest.actions.schedule,
        };
        Ok(Self {
            path,
            manifest,
            model,
            plan,
            sha256,
        })
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Refuses a policy fitted for another robot, task or state width than `env`'s, naming
    /// the file and both sides.
    pub fn check(&self, env: &Env) -> Result<(), PolicyError> {
        let width = env.observation().to_vector().len() + self.manifest.features.objects_width();
        self.manifest
            .features
            .check(&env.description().name, env.task().kind().name(), width)
            .map_err(|problem| PolicyError::Mismatch {
                path: self.path.clone(),
                problem,
            })
    }
}

impl PolicySource for FilePolicy {
    fn describe(&self) -> BTreeMap<String, String> {
        let kind = match self.model {
            Model::Onnx(_) => "onnx",
            Model::Mlp(_) => "mlp",
        };
        let mut described = BTreeMap::from([
            ("name".to_string(), crate::stem(&self.path)),
            ("source".to_string(), kind.to_string()),
            ("file".to_string(), self.path.display().to_string()),
            ("model_sha256".to_string(), self.sha256.clone()),
            (
                "horizon".to_string(),
                self.manifest.actions.horizon.to_string(),
            ),
            (
                "replan_steps".to_string(),
                self.plan.schedule.replan_steps.to_string(),
            ),
        ]);
        if let Model::Mlp(networks) = &self.model {
            let members = networks.motion().members().len();
            if members > 1 {
                described.insert("members".into(), members.to_string());
            }
            if networks.gripper().is_some() {
                described.insert("gripper_network".into(), "true".into());
            }
        }
        described
    }

    fn plan(&self) -> &Plan {
        &self.plan
    }

    fn infer(&mut self, observation: &Observation) -> Result<Vec<Vec<f32>>, PolicyError> {
        let features = self.manifest.model_input(&observation.features());
        let actions = &self.manifest.actions;
        let width = actions.layout.width();
        let values = match &self.model {
            Model::Mlp(networks) => {
                let inputs = networks.motion().members()[0].inputs();
                if features.len() != inputs {
                    return Err(PolicyError::Malformed(format!(
                        "{} model inputs from the observation; the networks read {inputs}",
                        features.len()
                    )));
                }
                networks.forward_one(&features)
            }
            Model::Onnx(model) => {
                let outputs = model.run(&features).map_err(PolicyError::Malformed)?;
                outputs
                    .into_iter()
                    .find(|o| o.name == "actions")
                    .map(|o| o.values)
                    .ok_or_else(|| PolicyError::Malformed("no `actions` output".into()))?
            }
        };
        let rows = values.len() / width.max(1);
        if rows != actions.horizon {
            return Err(PolicyError::Malformed(format!(
                "the model gave {} values, not the {} × {width} of its manifest's horizon and layout",
                values.len(),
                actions.horizon
            )));
        }
        let mut rows = actions.layout.rows(&values, rows, width)?;
        for row in &mut rows {
            actions.denormalise(row);
        }
        Ok(rows)
    }
}

/// The manifest a policy path names: itself, or `NAME.policy.json` beside `NAME.onnx`.
fn manifest_of(path: &Path) -> PathBuf {
    if path.extension().is_some_and(|e| e == "onnx") {
        path.with_extension(crate::manifest::MANIFEST_EXTENSION)
    } else {
        path.to_path_buf()
    }
}

/// How long a connection attempt or a reply may take before the server counts as lost.
pub const SERVER_TIMEOUT: Duration = Duration::from_secs(2);

/// A policy served over openpi's WebSocket protocol, reconnected with back-off when lost.
pub struct ServerPolicy {
    url: String,
    client: Option<PolicyClient>,
    metadata: String,
    plan: Plan,
    /// When the next connection attempt may be made, and the wait after it fails.
    retry: (Instant, Duration),
}

impl ServerPolicy {
    /// Connects to the server at `url` and reads what it serves from its metadata
    /// (`docs/policy-format.md`: the layout, horizon, cameras, history it declares; the
    /// robot, task and state width it was trained for are checked against `env`).
    pub fn connect(url: &str, env: &Env) -> Result<Self, PolicyError> {
        let client = PolicyClient::connect(url, SERVER_TIMEOUT)?;
        let plan = plan_of(&client.metadata, env).map_err(|problem| PolicyError::Mismatch {
            path: PathBuf::from(url),
            problem,
        })?;
        Ok(Self {
            url: url.to_string(),
            metadata: value_text(&client.metadata),
            client: Some(client),
            plan,
            retry: (Instant::now(), Duration::from_millis(250)),
        })
    }

    /// The connection, made again if it was lost and the back-off allows.
    fn connection(&mut self) -> Result<&mut PolicyClient, PolicyError> {
        if self.client.is_none() {
            let (at, wait) = self.retry;
            if Instant::now() < at {
                return Err(PolicyError::Lost(format!(
                    "{}: reconnecting in {:.1} s",
                    self.url,
                    (at - Instant::now()).as_secs_f64()
                )));
            }
            match PolicyClient::connect(&self.url, SERVER_TIMEOUT) {
                Ok(client) => {
                    self.client = Some(client);
                    self.retry.1 = Duration::from_millis(250);
                }
                Err(e) => {
                    self.retry = (
                        Instant::now() + wait,
                        (wait * 2).min(Duration::from_secs(4)),
                    );
                    return Err(PolicyError::Lost(e.to_string()));
                }
            }
        }
        self.client
            .as_mut()
            .ok_or_else(|| PolicyError::Lost(format!("{}: not connected", self.url)))
    }
}

impl PolicySource for ServerPolicy {
    fn describe(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("name".to_string(), "server".to_string()),
            ("source".to_string(), "websocket".to_string()),
            ("url".to_string(), self.url.clone()),
            ("metadata".to_string(), self.metadata.clone()),
        ])
    }

    fn plan(&self) -> &Plan {
        &self.plan
    }

    fn infer(&mut self, observation: &Observation) -> Result<Vec<Vec<f32>>, PolicyError> {
        let message = wire::pack(&wire::observation_value(observation));
        let layout = self.plan.layout;
        let outcome = self
            .connection()?
            .infer(&message, SERVER_TIMEOUT)
            .and_then(|value| {
                let reply = wire::reply(&value)?;
                layout.rows(&reply.actions, reply.rows, reply.width)
            });
        if matches!(
            outcome,
            Err(PolicyError::Lost(_) | PolicyError::Timeout(_) | PolicyError::Server(_))
        ) {
            // A server that errs closes the connection (openpi's do); one that timed out may
            // answer this request late, and its answer would be taken for the next one's.
            self.client = None;
        }
        outcome
    }

    fn idle(&mut self) {
        let alive = match self.connection() {
            Ok(client) => client.keep_alive().is_ok(),
            Err(_) => return,
        };
        if !alive {
            self.client = None;
        }
    }
}

/// What a server's metadata says of the policy it serves, checked against `env`.
fn plan_of(metadata: &Value, env: &Env) -> Result<Plan, String> {
    let get = |key: &str| {
        metadata.as_map().and_then(|m| {
            m.iter()
                .find(|(k, _)| k.as_str() == Some(key))
                .map(|(_, v)| v)
        })
    };
    let text = |key: &str| get(key).and_then(Value::as_str).map(str::to_string);
    let number = |key: &str| get(key).and_then(Value::as_u64);
    let names = |key: &str| -> Option<Vec<String>> {
        get(key)?
            .as_array()?
            .iter()
            .map(|v| v.as_str().map(str::to_string))
            .collect()
    };
    if let Some(robot) = text("robot")
        && robot != env.description().name
    {
        return Err(format!(
            "it serves a policy for {robot}, not {}",
            env.description().name
        ));
    }
    let task = env.task().kind().name();
    if let Some(served) = text("task")
        && served != task
    {
        return Err(format!("it serves a policy for {served}, not {task}"));
    }
    let state_width = env.observation().to_vector().len() as u64;
    if let Some(width) = number("state_width")
        && width != state_width
    {
        return Err(format!(
            "it reads a state of {width} entries; this robot's has {state_width}"
        ));
    }
    let layout = match text("action_layout") {
        Some(name) => ActionLayout::parse(&name)?,
        None => ActionLayout::Twist,
    };
    let frame = match text("frame") {
        Some(name) => name
            .parse()
            .map_err(|_| format!("unknown frame `{name}` (base, world or tool)"))?,
        None => CommandFrame::Base,
    };
    let objects = names("objects").unwrap_or_else(|| {
        env.task()
            .kind()
            .object_names()
            .iter()
            .map(|n| n.to_string())
            .collect()
    });
    // A server that does not say reads the objects' offsets only (three per object).
    let yaw_symmetry: Vec<u32> = match get("yaw_symmetry").and_then(Value::as_array) {
        Some(orders) => orders
            .iter()
            .map(|v| {
                v.as_u64()
                    .and_then(|n| u32::try_from(n).ok())
                    .filter(|&n| n <= MAX_YAW_SYMMETRY)
            })
            .collect::<Option<_>>()
            .ok_or(format!(
                "`yaw_symmetry` is not a list of whole numbers 0 to {MAX_YAW_SYMMETRY}"
            ))?,
        None => Vec::new(),
    };
    if !yaw_symmetry.is_empty() && yaw_symmetry.len() != objects.len() {
        return Err(format!(
            "`yaw_symmetry` names {} objects, `objects` {}",
            yaw_symmetry.len(),
            objects.len()
        ));
    }
    let image_size = match get("image_size").and_then(Value::as_array) {
        Some(size) => match size.as_slice() {
            [w, h] => (
                w.as_u64().unwrap_or(224) as usize,
                h.as_u64().unwrap_or(224) as usize,
            ),
            _ => return Err("`image_size` is not [width, height]".into()),
        },
        None => (224, 224),
    };
    if !(8..=2048).contains(&image_size.0) || !(8..=2048).contains(&image_size.1) {
        return Err(format!(
            "`image_size` {image_size:?} is not 8 to 2048 pixels a side"
        ));
    }
    let history = number("history").unwrap_or(1);
    if !(1..=64).contains(&history) {
        return Err(format!("`history` {history} (1 to 64 steps)"));
    }
    let replan_steps = number("replan_steps").unwrap_or(1);
    if !(1..=1024).contains(&replan_steps) {
        return Err(format!("`replan_steps` {replan_steps} (1 to 1024)"));
    }
    let ensemble_decay = get("ensemble_decay")
        .and_then(Value::as_f64)
        .map(|d| d as f32);
    Ok(Plan {
        observation: ObservationSpec {
            objects,
            yaw_symmetry,
            cameras: names("cameras").unwrap_or_default(),
            image_size,
            history: history as usize,
        },
        layout,
        frame,
        schedule: ChunkSchedule {
            replan_steps: replan_steps as u32,
            ensemble_decay,
        },
    })
}

/// A msgpack value as JSON-like text, for the episode's metadata.
fn value_text(value: &Value) -> String {
    value.to_string()
}
