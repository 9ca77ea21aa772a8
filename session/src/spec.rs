//! The one place that assembles a session from what the operator chose: the task and robot,
//! the protocol and who drives, the policy, the monitor, the dataset folder. The window (on
//! the session thread, through [`crate::runner::RunnerRequest::Configure`]) and every
//! command of the command line build through it, so a choice means the same everywhere and
//! what it tells the operator (what was inferred about a robot, what was recovered in a
//! dataset) is said in the same words.
//!
//! A part that cannot be built is a [`SpecError`] saying which part: the command line stops
//! on it; the window keeps what runs and shows the error (a robot that does not load opens
//! its dialog; a monitor that does not fit runs the session without one).

use std::path::{Path, PathBuf};

use tandem_episode::{RecoverError, Recovery, WriteConfig, WriteError};
use tandem_input::hub::InputHub;
use tandem_monitor::MonitorError;
use tandem_monitor::calibrate::Calibration;
use tandem_monitor::file::{MonitorFile, MonitorKind};
use tandem_monitor::rules::Rule;
use tandem_monitor::runtime::RuntimeMonitor;
use tandem_policy::{PolicyChoice, PolicyError, PolicyPace};
use tandem_protocols::camera_feed::CameraFeed;
use tandem_protocols::engine::Engine;
use tandem_protocols::monitor::{Monitor, NoMonitor};
use tandem_protocols::operator::{OperatorChoice, OperatorError, Operators};
use tandem_protocols::protocol::ProtocolKind;
use tandem_sim::env::{Env, EnvError, RobotChoice};
use tandem_sim::task::TaskKind;

use crate::dataset::Dataset;
use crate::session::{Notice, Session, SessionError};

/// Everything a session is made of, as chosen (in the window's bar or on the command line).
#[derive(Clone, Debug, PartialEq)]
pub struct SessionSpec {
    /// The task.
    pub task: TaskKind,
    /// The robot: the task's built-in one, or an operator's URDF.
    pub robot: RobotChoice,
    /// The seed of the first reset.
    pub seed: u64,
    /// The collection protocol.
    pub protocol: ProtocolKind,
    /// Who drives: a person at the devices, or the scripted operators.
    pub operator: OperatorChoice,
    /// The policy of the protocols where a policy drives: the scripted expert (with its
    /// noise and injected failure), a policy file or a policy server.
    pub policy: PolicyChoice,
    /// A runtime monitor to run at every step (`NAME.monitor.json`).
    pub monitor: Option<PathBuf>,
    /// The dataset folder episodes are recorded into.
    pub dataset: PathBuf,
    /// How episode files are written.
    pub write: WriteConfig,
    /// Whether a learned policy is waited for in real time (live) or for every answer
    /// (headless runs faster than real time).
    pub policy_pace: PolicyPace,
}

impl Default for SessionSpec {
    fn default() -> Self {
        Self {
            task: TaskKind::Lift,
            robot: RobotChoice::Builtin,
            seed: 0,
            protocol: ProtocolKind::Demo,
            operator: OperatorChoice::Human,
            policy: PolicyChoice::default(),
            monitor: None,
            dataset: PathBuf::from("datasets/demo"),
            write: WriteConfig::default(),
            policy_pace: PolicyPace::RealTime,
        }
    }
}

/// Which part of a session could not be built, and why (each names its file).
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The robot cannot be loaded, or cannot do the task.
    #[error(transparent)]
    Robot(#[from] EnvError),
    /// The protocol's operators cannot be made.
    #[error(transparent)]
    Operators(#[from] OperatorError),
    /// The learned policy cannot be loaded, reached or run on this robot and task.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The protocol has no place for the chosen policy.
    #[error(
        "the {protocol} protocol runs no policy: choose demo to watch the policy drive, or a DAgger protocol to correct it"
    )]
    NoPolicyPlace {
        /// The protocol.
        protocol: &'static str,
    },
    /// The monitor cannot be loaded, or was fitted for another robot, task or state.
    #[error(transparent)]
    Monitor(#[from] MonitorError),
    /// The dataset folder cannot be opened.
    #[error("opening the dataset folder {}: {source}", dir.display())]
    Dataset {
        /// The folder.
        dir: PathBuf,
        /// Why.
        source: WriteError,
    },
}

/// What a session's monitor is, for the window's chart (its threshold line) and the bar.
#[derive(Clone, Debug, PartialEq)]
pub struct MonitorInfo {
    /// Its manifest file.
    pub path: PathBuf,
    /// What it estimates.
    pub kind: MonitorKind,
    /// Its ask-for-help rule.
    pub rule: Rule,
    /// How the rule was chosen (`None`: given, not calibrated).
    pub calibration: Option<Calibration>,
}

/// A monitor loaded for a session: the engine's hook, and what the window shows of it.
pub struct LoadedMonitor {
    /// The engine's hook.
    pub runtime: RuntimeMonitor,
    /// What it is.
    pub info: MonitorInfo,
}

/// Why [`Session::configure`] changed nothing.
#[derive(Debug, thiserror::Error)]
pub enum ConfigureError {
    /// The session cannot change now (an episode is open, the reset failed).
    #[error(transparent)]
    Refused(#[from] SessionError),
    /// A part of the new spec cannot be built.
    #[error(transparent)]
    Build(#[from] SpecError),
}

impl SessionSpec {
    /// The task's environment with the chosen robot, reset from the seed; what was inferred
    /// about an operator's robot and what may make its physics unstable, as notices.
    pub fn env(&self) -> Result<(Env, Vec<Notice>), SpecError> {
        let env = Env::for_choice(self.task, &self.robot, self.seed)?;
        let notices = profile_notices(&env);
        Ok((env, notices))
    }

    /// The protocol's operators on `env`: `devices` are the person's (none headless, where
    /// only the scripted operators exist). A learned policy takes the policy's place (in
    /// plain demos it drives alone: an evaluation to watch).
    pub fn operators(&self, env: &Env, devices: Option<&InputHub>) -> Result<Operators, SpecError> {
        let mut operators = Operators::for_protocol(
            self.protocol,
            self.operator,
            env,
            devices,
            &self.policy.scripted(),
        )?;
        if self.policy.is_learned() {
            if self.protocol == ProtocolKind::Vbt {
                return Err(SpecError::NoPolicyPlace {
                    protocol: self.protocol.name(),
                });
            }
            if let Some(policy) = self.policy.start(env, self.policy_pace)? {
                operators.policy = Some(Box::new(policy));
            }
        }
        Ok(operators)
    }

    /// The chosen monitor, checked against `env`'s robot, task and state (`None` without
    /// one; robot-gated DAgger without one is said, as its robot then never asks for help).
    pub fn monitor(&self, env: &Env) -> Result<(Option<LoadedMonitor>, Vec<Notice>), SpecError> {
        let Some(path) = &self.monitor else {
            let notices = if self.protocol == ProtocolKind::RobotGated {
                vec![Notice {
                    error: false,
                    text: "robot-gated without a monitor: the robot never asks for help".into(),
                }]
            } else {
                Vec::new()
            };
            return Ok((None, notices));
        };
        let file = MonitorFile::load(path)?;
        let info = MonitorInfo {
            path: path.clone(),
            kind: file.manifest.kind,
            rule: file.manifest.rule.clone(),
            calibration: file.manifest.calibration.clone(),
        };
        // A rule that may cry wolf or never ask is said before anyone relies on it.
        let notices = info
            .calibration
            .as_ref()
            .and_then(Calibration::warning)
            .map(|warning| Notice {
                error: false,
                text: format!("{}: {warning}", path.display()),
            })
            .into_iter()
            .collect();
        let runtime = RuntimeMonitor::new(file, env)?;
        Ok((Some(LoadedMonitor { runtime, info }), notices))
    }

    /// The step engine of this spec: its environment, protocol, operators (`devices` for a
    /// person), monitor and `cameras`.
    pub fn engine(
        &self,
        devices: Option<&InputHub>,
        cameras: Option<Box<dyn CameraFeed>>,
    ) -> Result<(Engine, Vec<Notice>), SpecError> {
        let (engine, _, notices) = self.engine_and_monitor(devices, cameras)?;
        Ok((engine, notices))
    }

    /// [`SessionSpec::engine`], and what its monitor is.
    fn engine_and_monitor(
        &self,
        devices: Option<&InputHub>,
        cameras: Option<Box<dyn CameraFeed>>,
    ) -> Result<(Engine, Option<MonitorInfo>, Vec<Notice>), SpecError> {
        let (env, mut notices) = self.env()?;
        let operators = self.operators(&env, devices)?;
        let (monitor, said) = self.monitor(&env)?;
        notices.extend(said);
        let engine = Engine::new(env, self.protocol.build(), operators).with_cameras(cameras);
        Ok(match monitor {
            Some(monitor) => (
                engine.with_monitor(Box::new(monitor.runtime)),
                Some(monitor.info),
                notices,
            ),
            None => (engine, None, notices),
        })
    }

    /// The dataset folder, opened (created if needed, its interrupted recordings recovered,
    /// its `dataset.json` written if it has none), with what was recovered as notices.
    pub fn open_dataset(&self) -> Result<(Dataset, Vec<Notice>), SpecError> {
        let (dataset, recoveries) =
            Dataset::open(&self.dataset, self.task.name(), self.protocol.name()).map_err(
                |source| SpecError::Dataset {
                    dir: self.dataset.clone(),
                    source,
                },
            )?;
        let mut notices = recovery_notices(&self.dataset, recoveries);
        if let Some(problem) = &dataset.description_problem {
            notices.push(Notice {
                error: true,
                text: format!(
                    "{problem}; recording anyway as round 0 (fix the JSON, or delete the file and it is written again)"
                ),
            });
        }
        if let Some(declared) = &dataset.declared_task {
            notices.push(Notice {
                error: true,
                text: format!(
                    "{}: its dataset.json declares the {declared} task; recording {} episodes into it anyway (each file names its own task)",
                    self.dataset.display(),
                    self.task.name()
                ),
            });
        }
        Ok((dataset, notices))
    }

    /// The whole session: [`SessionSpec::engine`] recording into
    /// [`SessionSpec::open_dataset`]. The robot is built before the dataset is opened, so one
    /// that cannot do the task leaves the folder untouched.
    pub fn build(
        &self,
        devices: Option<&InputHub>,
        cameras: Option<Box<dyn CameraFeed>>,
    ) -> Result<(Session, Vec<Notice>), SpecError> {
        let (engine, monitor, mut notices) = self.engine_and_monitor(devices, cameras)?;
        let (dataset, said) = self.open_dataset()?;
        notices.extend(said);
        let mut session = Session::new(engine, dataset, self.write.clone());
        session.spec = Some(self.clone());
        session.devices = devices.cloned();
        session.monitor = monitor;
        Ok((session, notices))
    }
}

impl Session {
    /// Changes the session to `spec`, building only what changed, on the thread that steps
    /// it: a new task, robot or seed rebuilds the world (and its operators and monitor); a
    /// new protocol resets the same seed under it; new operators or a new policy take over
    /// without a reset; a new monitor runs from the next step; a new dataset folder receives
    /// the next recording. Refused while an episode is recorded or reviewed. A part that
    /// cannot be built changes nothing, except a monitor that does not load or fit: the
    /// session then runs without one, and says why in a notice.
    pub fn configure(&mut self, spec: SessionSpec) -> Result<Vec<Notice>, ConfigureError> {
        if self.has_episode_open() {
            return Err(SessionError::EpisodeOpen.into());
        }
        let current = self.spec.take();
        let unchanged = |same: &dyn Fn(&SessionSpec) -> bool| current.as_ref().is_some_and(same);
        let world =
            !unchanged(&|c| c.task == spec.task && c.robot == spec.robot && c.seed == spec.seed);
        let protocol = world || !unchanged(&|c| c.protocol == spec.protocol);
        let drivers =
            protocol || !unchanged(&|c| c.operator == spec.operator && c.policy == spec.policy);
        let monitor = world || !unchanged(&|c| c.monitor == spec.monitor);
        let dataset = !unchanged(&|c| c.dataset == spec.dataset);
        let built = self.build_changes(&spec, world, drivers, dataset);
        let (env, operators, dataset, mut notices) = match built {
            Ok(parts) => parts,
            Err(e) => {
                self.spec = current;
                return Err(e.into());
            }
        };
        if let Some(dataset) = dataset {
            self.dataset = dataset;
        }
        match (env, operators) {
            (Some(env), Some(operators)) => self.replace(env, spec.protocol.build(), operators)?,
            (None, Some(operators)) if protocol => {
                self.set_protocol(spec.protocol.build(), operators)?
            }
            (None, Some(operators)) => self.set_operators(operators),
            _ => {}
        }
        self.write = spec.write.clone();
        let mut applied = spec;
        if monitor {
            match applied.monitor(self.env()) {
                Ok((loaded, said)) => {
                    notices.extend(said);
                    if let Some(m) = &loaded {
                        notices.push(Notice {
                            error: false,
                            text: format!("monitor loaded: {}", m.info.path.display()),
                        });
                    }
                    let (runtime, info): (Box<dyn Monitor>, _) = match loaded {
                        Some(m) => (Box::new(m.runtime), Some(m.info)),
                        None => (Box::new(NoMonitor), None),
                    };
                    self.set_monitor(runtime);
                    self.monitor = info;
                }
                Err(e) => {
                    let had = self.monitor.is_some();
                    self.set_monitor(Box::new(NoMonitor));
                    applied.monitor = None;
                    notices.push(Notice {
                        error: true,
                        text: format!(
                            "{e}; {}",
                            if had {
                                "the monitor is unloaded"
                            } else {
                                "no monitor runs"
                            }
                        ),
                    });
                }
            }
        }
        self.spec = Some(applied);
        Ok(notices)
    }

    /// What [`Session::configure`] must build before it changes anything: the world and its
    /// operators, the operators alone, the dataset folder.
    #[allow(clippy::type_complexity)]
    fn build_changes(
        &self,
        spec: &SessionSpec,
        world: bool,
        drivers: bool,
        dataset: bool,
    ) -> Result<(Option<Env>, Option<Operators>, Option<Dataset>, Vec<Notice>), SpecError> {
        let mut notices = Vec::new();
        let env = if world {
            let (env, said) = spec.env()?;
            notices.extend(said);
            Some(env)
        } else {
            None
        };
        let operators = if drivers {
            let on = env.as_ref().unwrap_or(self.env());
            Some(spec.operators(on, self.devices.as_ref())?)
        } else {
            None
        };
        let dataset = if dataset {
            let (dataset, said) = spec.open_dataset()?;
            notices.extend(said);
            Some(dataset)
        } else {
            None
        };
        Ok((env, operators, dataset, notices))
    }
}

/// What was inferred about an operator's robot (one notice per inference) and what may make
/// its physics unstable (errors, naming the URDF); none for a built-in robot.
pub fn profile_notices(env: &Env) -> Vec<Notice> {
    let Some(profile) = env.profile() else {
        return Vec::new();
    };
    let source = env.description().source.display();
    let warnings = profile.warnings.iter().map(|w| Notice {
        error: true,
        text: format!("{source}: {w}"),
    });
    let notes = profile.notes.iter().map(|note| Notice {
        error: false,
        text: format!("inferred {note}"),
    });
    warnings.chain(notes).collect()
}

/// What recovering a dataset folder's interrupted recordings did, as notices.
pub fn recovery_notices(dir: &Path, results: Vec<Result<Recovery, RecoverError>>) -> Vec<Notice> {
    results
        .into_iter()
        .map(|result| match result {
            Ok(r) => Notice {
                error: false,
                text: format!(
                    "recovered {} ({} steps kept{})",
                    r.path.display(),
                    r.steps,
                    r.damage
                        .map(|d| format!("; the tail was cut off: {d}"))
                        .unwrap_or_default()
                ),
            },
            Err(e @ (RecoverError::Empty { .. } | RecoverError::InUse { .. })) => Notice {
                error: false,
                text: e.to_string(),
            },
            Err(e) => Notice {
                error: true,
                text: format!("could not recover a recording in {}: {e}", dir.display()),
            },
        })
        .collect()
}
