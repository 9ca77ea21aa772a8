//! Behaviour cloning from recorded episodes (`tandem policy fit`): the built-in MLP fitted
//! on the steps an expert drove or labelled, written as a policy file the window, `run`,
//! `record` and `eval` load like any other (`docs/policy-format.md`).
//!
//! What it learns from, per protocol: plain demos' executed actions; VBT's *recover* and
//! *succeed* phases (not the deliberate failure); HG-DAgger's and robot-gated's intervention
//! steps (the human's executed actions), weighted `weight_interventions` times as HG-DAgger /
//! IWR do; DAgger labelling's `human_action` labels. A learned policy's step is never its
//! own label (the scripted expert's demos are demonstrations). Each step's input is what the policy would have been shown: the state before the
//! step (the previous step's `obs_state` and objects), so a file's first step is not used.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand::seq::SliceRandom;
use tandem_command::{Action, CommandFrame};
use tandem_episode::ActionSource;
use tandem_monitor::data::{EpisodeData, load_folder};
use tandem_monitor::features::FeatureSpec;
use tandem_monitor::mlp::{AdamW, Ensemble, Loss, Mlp, Targets, Trainer, member_seed};
use tandem_sim::task::TaskKind;

use crate::networks::Networks;

use crate::PolicyError;
use crate::action::{ActionLayout, ChunkSchedule};
use crate::manifest::{
    ActionSpec, FORMAT_VERSION, GRIPPER_WIDTH, MANIFEST_EXTENSION, Manifest, PolicyModel,
    Provenance,
};

/// How to fit a policy.
#[derive(Clone, Debug, PartialEq)]
pub struct FitConfig {
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Gradient steps (batches), however many passes over the training rows they make: a
    /// small first round is trained as long as a large last one.
    pub steps: usize,
    /// Rows per gradient step.
    pub batch: usize,
    /// AdamW's learning rate at the first step; it decays to 0 over the steps
    /// ([`learning_rate_at`]).
    pub learning_rate: f64,
    /// Seed of the initialisation and the batches.
    pub seed: u64,
    /// How much more an intervention step counts than a demonstration step.
    pub weight_interventions: f32,
    /// Only episodes that ended in success teach (their corrections included).
    pub successes_only: bool,
    /// Networks fitted (each from its own seed) whose outputs the policy averages. One
    /// network's success depended on its seed more than on its data; five averaged lifted
    /// on 77 % of held-out seeds after 10 lift demos where one lifted on 53 % (mean of four
    /// loops, `tandem bench dagger --members 5` against `--members 1`), and behaviour
    /// cloning on 41 door demos opened 72 % of doors where one network opened 40 %.
    pub members: usize,
}

/// Networks each round of a DAgger loop on `task` fits (`tandem dagger`, `bench dagger`,
/// the window's **Fit policy**, bench monitor's loop), where a fit of demos alone takes
/// [`FitConfig::default`]'s five. Measured with `tandem bench dagger --tasks T --seed S
/// --members M` (S = 0, 1000, 2000, 3000; four HG-DAgger rounds; held-out success on 50
/// seeds; behaviour cloning on as many labelled steps fits as many networks):
///
/// - lift: one. One network lifted on 90, 98, 92 and 80 % (behaviour cloning 98, 86, 90,
///   100 %), five on 94, 82, 100 and 98 % (98, 94, 94, 96 %): no better, for five times the compute.
///   Before the policies read the gripper's opening five did worse (92, 70, 72, 76 %
///   against 92, 98, 98, 92 %): a loop of ensembles strayed in fewer ways and its
///   corrections taught less.
/// - door: five. One network's success swung with its seed more than with its data (seed
///   2000, rounds 0 → 4: 8, 58, 22, 50, 34 %): after four rounds one network opened 70, 46,
///   34 and 74 % of the doors (behaviour cloning 40, 66, 44, 36 %), five 78, 86, 78 and
///   70 % (72, 70, 88, 60 %).
pub fn loop_members(task: TaskKind) -> usize {
    match task {
        TaskKind::Lift => 1,
        TaskKind::Door => 5,
    }
}

impl FitConfig {
    /// The settings of a DAgger loop's fits on `task`: the defaults with
    /// [`loop_members`] networks.
    pub fn for_loop(task: TaskKind) -> Self {
        Self {
            members: loop_members(task),
            ..Self::default()
        }
    }
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            hidden: vec![128, 128],
            steps: 2000,
            batch: 256,
            learning_rate: 1e-3,
            seed: 0,
            weight_interventions: 1.0,
            successes_only: false,
            members: 5,
        }
    }
}

/// How far fitting has got, for a progress bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Gradient steps done.
    pub done: usize,
    /// Gradient steps in all.
    pub of: usize,
    /// The mean loss over the last pass.
    pub loss: f64,
}

/// A fitted policy, to be written with [`Fitted::save`].
pub struct Fitted {
    /// Its manifest.
    pub manifest: Manifest,
    /// Its networks.
    pub model: Networks,
}

impl Fitted {
    /// Writes the policy file at `path` (`NAME.policy.json`) and its weights beside it
    /// (`NAME.safetensors`), the weights first, the manifest last and atomically, so a
    /// manifest never names weights that are not all there.
    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        let PolicyModel::Mlp { weights, .. } = &self.manifest.model else {
            return Err(PolicyError::BadFile {
                path: path.to_path_buf(),
                problem: "a fitted policy is an MLP".into(),
            });
        };
        let target = path.parent().unwrap_or(Path::new(".")).join(weights);
        let bytes = self.model.to_bytes().map_err(|e| PolicyError::BadFile {
            path: target.clone(),
            problem: e.to_string(),
        })?;
        tandem_sim::files::write_atomically(&target, &bytes).map_err(|e| PolicyError::BadFile {
            path: target.clone(),
            problem: format!("cannot write it: {e}"),
        })?;
        self.manifest.write(path)
    }
}

/// One step an expert drove or labelled, as a training row.
struct Row {
    /// The state before the step (what the policy would have been shown).
    state: Vec<f32>,
    /// The expert's action.
    action: Vec<f32>,
    /// How much it counts.
    weight: f32,
    /// It was a human's correction of a policy (HG-DAgger, robot-gated).
    intervention: bool,
    /// The frame its twist is in.
    frame: CommandFrame,
}

/// The training rows of one episode, its states read with its objects and their yaw
/// symmetry.
fn rows(episode: &EpisodeData, config: &FitConfig) -> Result<Vec<Row>, PolicyError> {
    let mut states = episode
        .states_for(&episode.objects, &episode.yaw_symmetry)
        .map_err(|e| PolicyError::Unsuitable(e.to_string()))?;
    let protocol = episode.info.protocol.as_str();
    // A learned policy's own steps (an evaluation recorded as a demo) are not an expert's.
    let learned = episode.info.policy.contains_key("source");
    let mut rows = Vec::new();
    for (i, step) in episode.steps.iter().enumerate().skip(1) {
        let (action, weight) = match protocol {
            "dagger_label" => match &step.human_action {
                Some(label) => (label.clone(), 1.0),
                None => continue,
            },
            "vbt" if !matches!(step.phase.as_str(), "recover" | "succeed") => continue,
            "hg_dagger" | "robot_gated" => {
                if !step.intervention {
                    continue;
                }
                (step.action.clone(), config.weight_interventions)
            }
            _ if step.action_source == ActionSource::Idle => continue,
            _ if step.action_source == ActionSource::Policy && learned => continue,
            _ => (step.action.clone(), 1.0),
        };
        if action.len() != Action::LEN || !action.iter().all(|v| v.is_finite()) {
            continue;
        }
        let frame = step.command_frame.parse().unwrap_or_default();
        rows.push(Row {
            // Each state is the input of one row only (the next step's).
            state: std::mem::take(&mut states[i - 1]),
            action,
            weight,
            intervention: step.intervention && matches!(protocol, "hg_dagger" | "robot_gated"),
            frame,
        });
    }
    Ok(rows)
}

/// What a fit learns from: the rows of episodes of one robot, task and set of objects.
struct Training {
    robot: String,
    task: String,
    objects: Vec<String>,
    yaw_symmetry: Vec<u32>,
    control_hz: u32,
    rows: Vec<Row>,
}

/// The training rows of `episodes`, checked to be of one robot, task and set of objects, or
/// the reason they cannot be fitted on.
fn training_rows(episodes: &[EpisodeData], config: &FitConfig) -> Result<Training, PolicyError> {
    let refused = |why: String| PolicyError::Unsuitable(why);
    let first = episodes
        .first()
        .ok_or_else(|| refused("no episodes to fit on".into()))?;
    let (robot, task) = (first.info.robot.clone(), first.info.task.clone());
    if let Some(other) = episodes
        .iter()
        .find(|e| e.info.robot != robot || e.info.task != task)
    {
        return Err(refused(format!(
            "{} is {} at {}, the others {robot} at {task}: fit one robot and task at a time",
            other.path.display(),
            other.info.robot,
            other.info.task
        )));
    }
    let objects = first.objects.clone();
    if objects.is_empty() {
        return Err(refused(format!(
            "{}: its /tf does not hold the task's objects at every step",
            first.path.display()
        )));
    }
    let mut all = Vec::new();
    for episode in episodes {
        if config.successes_only && !episode.outcome.success {
            continue;
        }
        if episode.objects != objects {
            return Err(refused(format!(
                "{}: its /tf holds the objects {:?}, the others {objects:?}",
                episode.path.display(),
                episode.objects
            )));
        }
        all.extend(rows(episode, config)?);
    }
    if all.is_empty() {
        return Err(refused(format!(
            "none of the {} episodes has a step driven or labelled by an expert (plain demos, VBT's recover and succeed phases, the human's corrections or labels){}: nothing to learn from",
            episodes.len(),
            if config.successes_only {
                " in a successful episode"
            } else {
                ""
            }
        )));
    }
    one_frame(&mut all).map_err(refused)?;
    Ok(Training {
        robot,
        task,
        objects,
        yaw_symmetry: first.yaw_symmetry.clone(),
        control_hz: first.info.control_hz,
        rows: all,
    })
}

/// Puts every row in the one frame the moving rows command in, or says in which several
/// they do. A row that holds still commands nothing in any frame (a takeover's first step
/// is a hold in the device's default frame), so only the moving rows must agree.
fn one_frame(rows: &mut [Row]) -> Result<(), String> {
    let moving =
        |r: &Row| (r.action.iter().enumerate()).any(|(i, v)| i != Action::GRIPPER && *v != 0.0);
    let frames: BTreeSet<&str> = (rows.iter().filter(|r| moving(r)))
        .map(|r| <&str>::from(r.frame))
        .collect();
    if frames.len() > 1 {
        return Err(format!(
            "the expert's steps command in several frames ({}): one policy outputs twists in one frame",
            frames.into_iter().collect::<Vec<_>>().join(", ")
        ));
    }
    if let Some(frame) = rows.iter().find(|r| moving(r)).map(|r| r.frame) {
        for row in rows {
            row.frame = frame;
        }
    }
    Ok(())
}

/// Fits a policy on `episodes` (all of one robot and task, with their objects in `/tf`);
/// `stem` names its weights file, `datasets` are recorded as provenance. Refused, with the
/// reason, when no step was driven or labelled by an expert.
pub fn fit(
    episodes: &[EpisodeData],
    config: &FitConfig,
    stem: &str,
    datasets: &[String],
    mut progress: impl FnMut(Progress),
) -> Result<Fitted, PolicyError> {
    let Training {
        robot,
        task,
        objects,
        yaw_symmetry,
        control_hz,
        rows: all,
    } = training_rows(episodes, config)?;
    let frame = all[0].frame;
    let features = FeatureSpec::fit(
        all.iter().map(|r| r.state.as_slice()),
        &robot,
        &task,
        &objects,
        &yaw_symmetry,
    )
    .map_err(|e| PolicyError::Unsuitable(e.to_string()))?;
    let features = with_coarse_orientation(with_fine_offsets(
        features,
        all.iter().map(|r| r.state.as_slice()),
    ));
    let works_gripper = all
        .iter()
        .any(|r| r.action[Action::GRIPPER] != all[0].action[Action::GRIPPER]);
    let picks = policy_inputs(&features, works_gripper);
    let inputs: Vec<String> = picks.iter().map(|&i| features.names[i].clone()).collect();
    let (action_mean, mut action_std) =
        moments(all.iter().map(|r| r.action.as_slice()), Action::LEN);
    for (i, std) in action_std.iter_mut().enumerate() {
        *std = std.max(finest_action_scale(i));
    }
    let xs: Vec<f32> = all
        .iter()
        .flat_map(|r| {
            let normalised = features.normalise(&r.state);
            picks
                .iter()
                .map(move |&i| normalised[i])
                .collect::<Vec<_>>()
        })
        .collect();
    let ys: Vec<f32> = all
        .iter()
        .flat_map(|r| {
            r.action
                .iter()
                .zip(action_mean.iter().zip(&action_std))
                .map(|(v, (m, s))| (v - m) / s)
        })
        .collect();
    let weights: Vec<f32> = all.iter().map(|r| r.weight).collect();
    let width = inputs.len();
    let data = Batches {
        xs: &xs,
        ys: &ys,
        weights: &weights,
        width,
    };
    let blind = inputs.iter().position(|n| n == GRIPPER_WIDTH);
    let (model, loss) = train_members(&data, blind, config, &mut progress);
    let mut figures = BTreeMap::from([
        ("training_mse".to_string(), loss),
        ("training_steps".to_string(), all.len() as f64),
    ]);
    figures.insert(
        "intervention_steps".into(),
        all.iter().filter(|r| r.intervention).count() as f64,
    );
    let parameters = BTreeMap::from([
        ("seed".to_string(), config.seed.into()),
        ("steps".to_string(), config.steps.into()),
        ("hidden".to_string(), serde_json::json!(config.hidden)),
        (
            "weight_interventions".to_string(),
            f64::from(config.weight_interventions).into(),
        ),
        ("successes_only".to_string(), config.successes_only.into()),
        ("members".to_string(), model.motion().members().len().into()),
    ]);
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        features,
        inputs,
        history: 1,
        actions: ActionSpec {
            layout: ActionLayout::Twist,
            frame,
            horizon: 1,
            schedule: ChunkSchedule::default(),
            mean: action_mean,
            std: action_std,
            binary_gripper: binary_gripper(all.iter().map(|r| r.action[Action::GRIPPER])),
        },
        control_hz,
        model: PolicyModel::Mlp {
            weights: format!("{stem}.safetensors"),
            hidden: config.hidden.clone(),
            members: model.motion().members().len(),
            gripper_network: model.gripper().is_some(),
        },
        provenance: Provenance {
            datasets: datasets.to_vec(),
            episodes: episodes.len(),
            parameters,
            figures,
            trainer: concat!("tandem ", env!("CARGO_PKG_VERSION")).into(),
        },
    };
    Ok(Fitted { manifest, model })
}

/// The finest scale (m) an object's offset from the tool is normalised by in a fitted
/// policy ([`with_fine_offsets`]).
pub const OFFSET_SCALE_M: f32 = 0.05;

/// The largest an object's offset from the tool reads in a fitted policy's inputs, in its
/// units ([`with_fine_offsets`]): inputs of tens of units (a mobile base metres from the
/// door at 5 cm per unit) leave the network's first layer to fit the far field and the task
/// fails (`tandem bench dagger --tasks door`, held-out success: behaviour cloning on 45
/// demos 54 % at the reach's scale, 0 % at 5 cm, 40 % with this cap; the loop after 4
/// rounds 72 %, 4 %, 72 %).
pub const OFFSET_MAX_UNITS: f32 = 10.0;

/// `features` with the objects' offsets from the tool read about zero (the tool at the
/// object) in units as fine as [`OFFSET_SCALE_M`], coarse enough that the farthest offset
/// in the training `states` reads at most [`OFFSET_MAX_UNITS`], and never coarser than their
/// spread, rather than standardised over the whole reach (a spread of ≈ 0.15 m on lift). The
/// expert's decisions near an object turn on millimetres (on lift it descends until the
/// tool is 1 cm above the cube's centre, then closes), which a small MLP fitted for 2,000
/// steps does not resolve at the reach's scale: it averages "descend" with "close" and
/// stalls open just above the cube. Measured with `tandem bench dagger --tasks lift`
/// (held-out success of behaviour cloning on demos alone): at the reach's scale 6–16 % with
/// 10 demos and 0–20 % with 24–45; at 5 cm 64–68 % with 10 and 92–98 % with 27–28.
fn with_fine_offsets<'a>(
    mut features: FeatureSpec,
    states: impl Iterator<Item = &'a [f32]>,
) -> FeatureSpec {
    let offsets = features.object_offsets();
    let mut farthest = vec![0.0f32; offsets.len()];
    for state in states {
        for (far, &i) in farthest.iter_mut().zip(&offsets) {
            *far = far.max(state.get(i).map_or(0.0, |v| v.abs()));
        }
    }
    for (&i, far) in offsets.iter().zip(farthest) {
        features.mean[i] = 0.0;
        features.std[i] = features.std[i].min(OFFSET_SCALE_M.max(far / OFFSET_MAX_UNITS));
    }
    features
}

/// The finest scale a fitted policy reads the tool's orientation (its quaternion's
/// components) in ([`with_coarse_orientation`]).
pub const ORIENTATION_SCALE: f32 = 0.05;

/// The finest scales (m/s, rad/s) a fitted policy's twist is standardised by.
pub const TWIST_SCALE: [f32; 2] = [0.02, 0.1];

/// `features` with the tool's quaternion components read in units no finer than
/// [`ORIENTATION_SCALE`]. The lift expert holds the tool pointing down, so its demos spread
/// the quaternion's z and w by under 0.001: standardised by that, a tilt of a degree read as
/// tens of units and the policy's commands ran to the twist's limits (1 m/s, where no demo
/// exceeds 0.3). With this floor and [`TWIST_SCALE`], `tandem bench dagger --tasks lift`:
/// behaviour cloning on 10 demos 90 % held out (seeds 0 and 1000; 66 and 72 % without), four
/// HG-DAgger rounds 90 and 98 % (88 and 92 % without), DAgger labelling 86 and 98 % (100 and
/// 98 % without).
fn with_coarse_orientation(mut features: FeatureSpec) -> FeatureSpec {
    for (name, std) in features.names.iter().zip(features.std.iter_mut()) {
        if name.starts_with("tcp_q") {
            *std = std.max(ORIENTATION_SCALE);
        }
    }
    features
}

/// The finest scale action entry `i` is standardised by: [`TWIST_SCALE`] for the twist
/// (demos that barely turn the tool spread its tilt rates by a few mrad/s, and a correction's
/// turn then read as hundreds of units, swamping the loss), none for the rest.
fn finest_action_scale(i: usize) -> f32 {
    match i {
        0..3 => TWIST_SCALE[0],
        3..6 => TWIST_SCALE[1],
        _ => 0.0,
    }
}

/// The features a fitted policy reads: where the tool is, how open the gripper is and where
/// the objects are from it, what the expert's commands depend on. Not the joints' angles and
/// speeds (they let a few demos be memorised). The gripper's opening is read by the motion
/// networks only ([`crate::networks`]): just above the cube the expert descends open and
/// lifts closed, and DAgger labelling's policies, blind to it, stalled there (lift, seed 0,
/// held-out success after 4 rounds: 28 % blind, 100 % with it); a gripper command that reads
/// it copies the gripper's state ("open, so keep it open") and never closes (HG-DAgger 84 %
/// after round 0, 48 % after round 4 with one network reading it everywhere). Only where
/// the rows open and close the gripper (`works_gripper`): on door it is held closed, its
/// opening is contact noise of a few millimetres, and reading it took behaviour cloning on
/// 45 door demos from 40 to 2 % held out.
fn policy_inputs(features: &FeatureSpec, works_gripper: bool) -> Vec<usize> {
    let mut picks = features.task_space();
    picks.retain(|&i| works_gripper || features.names[i] != GRIPPER_WIDTH);
    picks
}

/// What [`fit_folders`] is doing, for a progress bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FitStage {
    /// Reading the episodes: files read, of how many (over all folders).
    Reading {
        /// Files read.
        done: usize,
        /// Files in all.
        of: usize,
    },
    /// Fitting.
    Fitting(Progress),
}

/// Fits a policy on the episodes of `folders` and writes it at `out` (`NAME.policy.json`,
/// its weights beside it as `NAME.safetensors`); the fitted policy. Every refusal names the
/// file or folder and the reason; nothing is written unless the fit succeeds.
pub fn fit_folders(
    folders: &[PathBuf],
    out: &Path,
    config: &FitConfig,
    progress: impl Fn(FitStage) + Sync,
) -> Result<Fitted, PolicyError> {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let Some(stem) = name
        .strip_suffix(&format!(".{MANIFEST_EXTENSION}"))
        .filter(|s| !s.is_empty())
    else {
        return Err(PolicyError::BadFile {
            path: out.to_path_buf(),
            problem: format!("a policy file is named NAME.{MANIFEST_EXTENSION}"),
        });
    };
    let mut episodes = Vec::new();
    let mut before = 0;
    for folder in folders {
        let read = load_folder(folder, |done, of| {
            progress(FitStage::Reading {
                done: before + done,
                of: before + of,
            });
        })
        .map_err(|e| PolicyError::Unsuitable(e.to_string()))?;
        before += read.len();
        episodes.extend(read);
    }
    let names: Vec<String> = folders.iter().map(|d| d.display().to_string()).collect();
    let fitted = fit(&episodes, config, stem, &names, |p| {
        progress(FitStage::Fitting(p));
    })?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| PolicyError::BadFile {
            path: dir.to_path_buf(),
            problem: format!("cannot create the folder: {e}"),
        })?;
    }
    fitted.save(out)?;
    Ok(fitted)
}

/// The open width of an expert whose gripper targets were all either closed (0) or one
/// open width (it opened and closed, never went between): the fitted policy's gripper is
/// then open or closed too ([`ActionSpec::binary_gripper`]).
fn binary_gripper(targets: impl Iterator<Item = f32>) -> Option<f32> {
    let mut open: Option<f32> = None;
    for target in targets {
        if target == 0.0 {
            continue;
        }
        match open {
            None => open = Some(target),
            Some(width) if (width - target).abs() <= 1e-6 => {}
            Some(_) => return None,
        }
    }
    open
}

/// The mean and standard deviation (1 where it is 0) of `width`-entry rows.
fn moments<'a>(rows: impl Iterator<Item = &'a [f32]>, width: usize) -> (Vec<f32>, Vec<f32>) {
    let (mut sum, mut sq, mut n) = (vec![0.0f64; width], vec![0.0f64; width], 0.0f64);
    for row in rows {
        for (i, &v) in row.iter().enumerate().take(width) {
            sum[i] += f64::from(v);
            sq[i] += f64::from(v) * f64::from(v);
        }
        n += 1.0;
    }
    let mean: Vec<f32> = sum.iter().map(|s| (s / n.max(1.0)) as f32).collect();
    let std = sq
        .iter()
        .zip(&sum)
        .map(|(q, s)| {
            let variance = (q / n.max(1.0) - (s / n.max(1.0)).powi(2)).max(0.0);
            let std = variance.sqrt() as f32;
            if std > 1e-6 { std } else { 1.0 }
        })
        .collect();
    (mean, std)
}

/// The learning rate of gradient step `step`: `config.learning_rate` decayed along a half
/// cosine to 0 at the last step. A constant rate leaves the network wherever its last noisy
/// steps took it, and the policies it gave differed by fit seed more than by their data.
/// Measured on one aggregated HG-DAgger dataset of lift (50 episodes, 1,827 expert steps),
/// `tandem eval` held-out success of five fit seeds: constant 82, 80, 82, 66, 54 % (mean 73);
/// cosine 82, 76, 90, 94, 66 % (mean 82).
fn learning_rate_at(config: &FitConfig, step: usize) -> f64 {
    let share = step as f64 / config.steps.max(1) as f64;
    config.learning_rate * 0.5 * (1.0 + (std::f64::consts::PI * share).cos())
}

/// The training rows, standardised: `width` inputs and [`Action::LEN`] targets a row.
struct Batches<'a> {
    xs: &'a [f32],
    ys: &'a [f32],
    weights: &'a [f32],
    width: usize,
}

/// Fits [`FitConfig::members`] motion networks (at least one), each from its own seed, and,
/// with the input index `blind` (the gripper's opening), a gripper network from the next
/// seed on the same rows with that input held at its mean, on as many threads as the machine
/// has cores; the networks and the motion networks' mean last-pass loss. Progress counts all
/// their gradient steps together.
fn train_members(
    data: &Batches,
    blind: Option<usize>,
    config: &FitConfig,
    progress: &mut impl FnMut(Progress),
) -> (Networks, f64) {
    let members = config.members.max(1);
    let count = members + usize::from(blind.is_some());
    let blinded: Option<Vec<f32>> = blind.map(|col| {
        (data.xs.iter().enumerate())
            .map(|(i, &v)| if i % data.width == col { 0.0 } else { v })
            .collect()
    });
    let blinded = blinded.as_ref().map(|xs| Batches { xs, ..*data });
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (tell, told) = std::sync::mpsc::channel::<(usize, usize, f64)>();
    let mut results: Vec<Option<(Mlp, f64)>> = (0..count).map(|_| None).collect();
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads.min(count))
            .map(|first| {
                let tell = tell.clone();
                let blinded = blinded.as_ref();
                scope.spawn(move || {
                    let mut done = Vec::new();
                    for k in (first..count).step_by(threads.min(count)) {
                        let seed = member_seed(config.seed, k);
                        // The network after the members is the gripper's.
                        let rows = blinded.filter(|_| k >= members).unwrap_or(data);
                        let mut mlp = Mlp::new(rows.width, &config.hidden, Action::LEN, seed);
                        let loss = train(&mut mlp, rows, config, seed, &mut |p: Progress| {
                            // The receiver outlives the workers.
                            let _ = tell.send((k, p.done, p.loss));
                        });
                        done.push((k, mlp, loss));
                    }
                    done
                })
            })
            .collect();
        drop(tell);
        let mut done = vec![0; count];
        let mut losses = vec![0.0; count];
        for (k, steps, loss) in told {
            done[k] = steps;
            losses[k] = loss;
            progress(Progress {
                done: done.iter().sum(),
                of: config.steps * count,
                loss: losses[..members].iter().sum::<f64>() / members as f64,
            });
        }
        for worker in workers {
            match worker.join() {
                Ok(done) => done
                    .into_iter()
                    .for_each(|(k, m, l)| results[k] = Some((m, l))),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
    });
    let (mut networks, losses): (Vec<Mlp>, Vec<f64>) = results.into_iter().flatten().unzip();
    let loss = losses[..members].iter().sum::<f64>() / members as f64;
    let gripper = blind.and_then(|col| Some((networks.pop()?, col)));
    (Networks::new(Ensemble::new(networks), gripper), loss)
}

/// Trains `mlp` with AdamW on shuffled weighted batches drawn from `seed` for
/// [`FitConfig::steps`] gradient steps, pass after pass over the rows; the last pass's mean
/// loss.
fn train(
    mlp: &mut Mlp,
    data: &Batches,
    config: &FitConfig,
    seed: u64,
    progress: &mut impl FnMut(Progress),
) -> f64 {
    let Batches {
        xs,
        ys,
        weights,
        width,
    } = *data;
    let n = weights.len();
    let mut trainer = Trainer::new(mlp, AdamW::new(config.learning_rate, 1e-4), Loss::Mse);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..n).collect();
    let batch = config.batch.max(1);
    let (mut bx, mut by, mut bw) = (Vec::new(), Vec::new(), Vec::new());
    let mut last = 0.0;
    let mut done = 0;
    while done < config.steps {
        order.shuffle(&mut rng);
        let mut total = 0.0;
        let mut batches = 0;
        for chunk in order.chunks(batch).take(config.steps - done) {
            trainer.set_learning_rate(learning_rate_at(config, done + batches));
            bx.clear();
            by.clear();
            bw.clear();
            for &r in chunk {
                bx.extend_from_slice(&xs[r * width..(r + 1) * width]);
                by.extend_from_slice(&ys[r * Action::LEN..(r + 1) * Action::LEN]);
                bw.push(weights[r]);
            }
            total +=
                f64::from(trainer.step(mlp, &bx, chunk.len(), Targets::Values(&by), Some(&bw)));
            batches += 1;
        }
        done += batches;
        last = total / batches.max(1) as f64;
        progress(Progress {
            done,
            of: config.steps,
            loss: last,
        });
    }
    last
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_learning_rate_decays_from_the_configured_rate_to_zero_at_the_last_step() {
        let config = FitConfig::default();
        assert!((learning_rate_at(&config, 0) - config.learning_rate).abs() < 1e-12);
        let halfway = learning_rate_at(&config, config.steps / 2);
        assert!(
            (halfway - config.learning_rate / 2.0).abs() < 1e-9,
            "{halfway}"
        );
        assert!(learning_rate_at(&config, config.steps) < 1e-12);
    }

    fn row(action: [f32; Action::LEN], frame: CommandFrame) -> Row {
        Row {
            state: Vec::new(),
            action: action.to_vec(),
            weight: 1.0,
            intervention: false,
            frame,
        }
    }

    #[test]
    fn a_hold_in_another_frame_joins_the_moving_rows_frame_but_two_moving_frames_are_refused() {
        let mut moving = [0.0; Action::LEN];
        moving[0] = 0.1;
        let mut hold = [0.0; Action::LEN];
        hold[Action::GRIPPER] = 0.08;
        let mut rows = vec![
            row(hold, CommandFrame::Base),
            row(moving, CommandFrame::World),
            row(moving, CommandFrame::World),
        ];
        assert_eq!(one_frame(&mut rows), Ok(()));
        assert!(rows.iter().all(|r| r.frame == CommandFrame::World));
        rows.push(row(moving, CommandFrame::Tool));
        let refused = one_frame(&mut rows).expect_err("two frames");
        assert!(refused.contains("tool, world"), "{refused}");
    }

    #[test]
    fn the_objects_offsets_are_read_in_centimetres_about_the_tool_and_the_rest_as_fitted() {
        let names = [
            "tcp_x",
            "gripper_width",
            "cube_dx",
            "cube_dy",
            "cube_dz",
            "cube_yaw_sin",
            "cube_yaw_cos",
        ];
        let features = FeatureSpec {
            source: tandem_monitor::features::SOURCE_OBS_OBJECTS.into(),
            names: names.map(String::from).to_vec(),
            objects: vec!["cube".into()],
            yaw_symmetry: vec![4],
            robot: "tandem_arm".into(),
            task: "lift".into(),
            mean: vec![0.4, 0.05, 0.1, -0.02, -0.2, 0.1, 0.5],
            std: vec![0.2, 0.03, 0.15, 0.01, 0.12, 0.6, 0.4],
        };
        assert!(features.is_consistent());
        // The tool 0.3 m from the cube at most, and once 2 m beside it along y.
        let states = [
            [0.4, 0.05, 0.3, 0.0, -0.1, 0.5, 0.8],
            [0.4, 0.05, -0.1, 2.0, -0.2, -0.3, 0.9],
        ];
        let fine = with_fine_offsets(features.clone(), states.iter().map(|s| &s[..]));
        assert_eq!(fine.mean[..2], features.mean[..2]);
        assert_eq!(fine.std[..2], features.std[..2]);
        assert_eq!(fine.mean[2..5], [0.0; 3]);
        // 5 cm where the offsets stay within 10 units of it; coarser where 2 m would read
        // 40; a spread already finer is kept.
        assert_eq!(fine.std[2..5], [OFFSET_SCALE_M, 0.01, OFFSET_SCALE_M]);
        // Which way the cube faces is not an offset: standardised as fitted.
        assert_eq!(fine.mean[5..], features.mean[5..]);
        assert_eq!(fine.std[5..], features.std[5..]);
        let wide = FeatureSpec {
            std: vec![0.2, 0.03, 0.15, 0.8, 0.12, 0.6, 0.4],
            ..features
        };
        let fine = with_fine_offsets(wide, states.iter().map(|s| &s[..]));
        assert!((fine.std[3] - 0.2).abs() < 1e-6, "{:?}", fine.std);
        // The tool 1 cm above the grasp point reads 0.2 units from it, not 0.07.
        let at = fine.normalise(&[0.4, 0.05, 0.0, 0.0, -0.01, 0.1, 0.5]);
        assert!((at[4] + 0.2).abs() < 1e-6, "{at:?}");
    }

    #[test]
    fn a_gripper_only_opened_and_closed_is_binary_and_one_in_between_is_not() {
        assert_eq!(binary_gripper([0.08, 0.0, 0.08].into_iter()), Some(0.08));
        assert_eq!(binary_gripper([0.08, 0.04, 0.0].into_iter()), None);
        assert_eq!(binary_gripper([0.0, 0.0].into_iter()), None);
    }
}
