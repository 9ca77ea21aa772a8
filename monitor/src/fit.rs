//! Fitting the built-in monitors on recorded episodes, in seconds:
//!
//! - **value**: an MLP regressing BCVA's returns (`returns`), squashed by tanh, under BCVA's
//!   rule;
//! - **failure**: an MLP classifying Sirius's three classes (the episodes' derived labels),
//!   trained on class-balanced batches (each batch draws the classes equally, as Sirius's
//!   balanced sampling does), under Sirius's K-of-P rule;
//! - **novelty**: nearest neighbours to the task-space states of successful episodes, with α
//!   the 99th percentile of held-out successful states' distances, under Sirius's rule on
//!   novelty alone.
//!
//! Each kind's rule is then calibrated on cross-fitted validation stretches for a false-alarm
//! budget ([`crate::calibrate`]), or on rollouts held aside for it ([`calibrate_on`]); the
//! seed's thresholds stay only when it cannot be.

use std::collections::BTreeMap;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use tandem_episode::StepClass;

use crate::MonitorError;
use crate::calibrate::{
    Calibration, DEFAULT_FALSE_ALARMS, MIN_PER_OUTCOME, assign_folds, candidates, choose,
};
use crate::data::EpisodeData;
use crate::eval::{Trace, segment_traces};
use crate::features::FeatureSpec;
use crate::file::{
    FORMAT_VERSION, Manifest, ModelFile, MonitorFile, MonitorKind, Provenance, Weights,
};
use crate::mlp::{AdamW, Ensemble, Loss, MAX_MEMBERS, Mlp, Targets, Trainer, member_seed};
use crate::model::{KNN_DIMS, Knn, knn_point};
use crate::returns::{ReturnSpec, returns};
use crate::rules::{Rule, quantile};

/// How to fit a monitor.
#[derive(Clone, Debug)]
pub struct FitConfig {
    /// What to fit.
    pub kind: MonitorKind,
    /// The returns a value monitor regresses.
    pub returns: ReturnSpec,
    /// Hidden layer widths of the MLPs.
    pub hidden: Vec<usize>,
    /// Passes over the training steps.
    pub epochs: usize,
    /// Rows per gradient step.
    pub batch: usize,
    /// AdamW's learning rate.
    pub learning_rate: f64,
    /// Seed of the initialisation, the batches and the held-out split.
    pub seed: u64,
    /// The rule to store as given, uncalibrated; `None`: the kind's rule, calibrated.
    pub rule: Option<Rule>,
    /// The false-alarm budget the rule is calibrated for (a share of successful stretches);
    /// `None`: keep the kind's default thresholds without calibrating.
    pub false_alarms: Option<f64>,
    /// Read where the task's objects are from the tool besides the robot's state (the
    /// default); `false`: the robot's state alone.
    pub objects: bool,
    /// Networks a value or failure monitor fits, each from its own seed
    /// ([`crate::mlp::member_seed`]), whose raw outputs it averages ([`MLP_MEMBERS`] by
    /// default).
    pub members: usize,
}

/// Networks a value or failure monitor fits by default: one. One value network's held-out
/// figures turn on its seed more than on its data: fitted on the same 53 door VBT + HG-DAgger
/// episodes from seeds 0–5, the best rule within 10 % false alarms flagged 95, 20, 35, 40,
/// 75 and 50 % of 20 held-out failures a second ahead (mean 52 %); five networks averaged
/// (`--members 5`, seeds 0 and 1) 70 and 95 %. But five take 2.3 times as long to fit (6.8
/// against 2.9 s for those episodes, above the 5 s per 100 episodes a fit may take), and
/// the rule calibrated on the training episodes still alarmed on 100 % of the held-out
/// successes with seed 0, so one stays the default.
pub const MLP_MEMBERS: usize = 1;

impl FitConfig {
    /// Defaults for `kind`.
    pub fn new(kind: MonitorKind) -> Self {
        Self {
            kind,
            returns: ReturnSpec::default(),
            hidden: vec![64, 64],
            epochs: 25,
            batch: 512,
            learning_rate: 3e-3,
            seed: 0,
            rule: None,
            false_alarms: Some(DEFAULT_FALSE_ALARMS),
            objects: true,
            members: MLP_MEMBERS,
        }
    }
}

/// How far fitting has got, for a progress bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Progress {
    /// Epoch `done` of `of`, with the last batch's loss; an ensemble's epochs are counted
    /// over all its networks.
    Epoch {
        /// Epochs finished (summed over the networks).
        done: usize,
        /// Epochs in all (times the networks).
        of: usize,
        /// The training loss.
        loss: f64,
    },
    /// The nearest-neighbour index is being built.
    Index,
    /// The rule is being calibrated: the model of part `fold` of `of` is being fitted.
    Calibrating {
        /// The part (1-based).
        fold: usize,
        /// Parts in all.
        of: usize,
    },
}

/// A fitted monitor, to be saved with [`crate::file::save`].
pub struct Fitted {
    /// Its manifest (the weights' file names derived from `stem`).
    pub manifest: Manifest,
    /// Its weights.
    pub weights: Weights,
}

/// FNV-1a 64 over the episodes' ids and label revisions, in order: the provenance hash.
pub fn dataset_hash(episodes: &[EpisodeData]) -> String {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for e in episodes {
        for byte in format!("{}:{};", e.info.episode_id, e.outcome.revision).bytes() {
            hash ^= u64::from(byte);
            hash = hash.wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{hash:016x}")
}

/// Fits a monitor of `config.kind` on `episodes` (all of one robot and task); `stem` names
/// its weight files; `dataset` is recorded as provenance.
pub fn fit(
    episodes: &[EpisodeData],
    config: &FitConfig,
    stem: &str,
    dataset: &str,
    mut progress: impl FnMut(Progress),
) -> Result<Fitted, MonitorError> {
    if config.kind == MonitorKind::Novelty && config.members > 1 {
        return Err(MonitorError::Training(format!(
            "{} networks asked for a novelty monitor, which is nearest neighbours, not networks to average",
            config.members
        )));
    }
    let first = episodes
        .first()
        .ok_or_else(|| MonitorError::NoData("no episodes to fit on".into()))?;
    let (robot, task) = (first.info.robot.clone(), first.info.task.clone());
    if let Some(other) = episodes
        .iter()
        .find(|e| e.info.robot != robot || e.info.task != task)
    {
        return Err(MonitorError::NoData(format!(
            "{} is {} at {}, the others {robot} at {task}: fit one robot and task at a time",
            other.path.display(),
            other.info.robot,
            other.info.task
        )));
    }
    // A copied file would be learnt from twice and hashed as two episodes.
    let mut seen: BTreeMap<&str, &std::path::Path> = BTreeMap::new();
    for e in episodes {
        if let Some(first) = seen.insert(&e.info.episode_id, &e.path) {
            return Err(MonitorError::NoData(format!(
                "{} and {} are the same episode (id {}): keep one of them",
                first.display(),
                e.path.display(),
                e.info.episode_id
            )));
        }
    }
    let (objects, yaw_symmetry) = if config.objects {
        if first.objects.is_empty() {
            return Err(MonitorError::NoData(format!(
                "{}: its /tf does not hold the task's objects at every step; fit on the robot's state alone",
                first.path.display()
            )));
        }
        // The objects' offsets only, not which way they face (as fitted policies read the
        // cube): with the cube's heading the novelty monitor's distances turned on it, not on
        // the few centimetres a failing grasp is off, and flagged 10 % of the held-out lift
        // failures where it flags 80 % (`tandem bench monitor`, success-only novelty).
        (first.objects.clone(), Vec::new())
    } else {
        (Vec::new(), Vec::new())
    };
    // Every episode's steps as the monitor reads them, normalised once the spec is known.
    let states: Vec<Vec<Vec<f32>>> = episodes
        .iter()
        .map(|e| e.states_for(&objects, &yaw_symmetry))
        .collect::<Result<_, _>>()?;
    let spec = FeatureSpec::fit(
        states.iter().flatten().map(Vec::as_slice),
        &robot,
        &task,
        &objects,
        &yaw_symmetry,
    )?;
    let inputs: Vec<Vec<Vec<f32>>> = states
        .iter()
        .map(|steps| steps.iter().map(|s| spec.normalise(s)).collect())
        .collect();
    let control_hz = first.info.control_hz;
    let mut training = Training::new(episodes, &inputs, &spec, config, stem);
    let (model, weights, default_rule) = training.model(spec.task_space(), &mut progress)?;
    let Training {
        mut parameters,
        figures,
        ..
    } = training;
    let kind: &'static str = config.kind.into();
    parameters.insert("kind".into(), kind.into());
    let mut manifest = Manifest {
        format_version: FORMAT_VERSION,
        kind: config.kind,
        features: spec,
        history: 1,
        rule: default_rule,
        control_hz,
        model,
        weights_sha256: None,
        calibration: None,
        provenance: Provenance {
            dataset: dataset.into(),
            dataset_hash: dataset_hash(episodes),
            episodes: episodes.len(),
            parameters,
            figures,
            trainer: concat!("tandem ", env!("CARGO_PKG_VERSION")).into(),
        },
    };
    match (&config.rule, config.false_alarms) {
        (Some(rule), _) => manifest.rule = rule.clone(),
        (None, None) => {}
        (None, Some(budget)) => {
            let calibration = calibrate(
                episodes,
                &inputs,
                &mut manifest,
                config,
                budget,
                stem,
                &mut progress,
            )?;
            manifest.calibration = Some(calibration);
        }
    }
    Ok(Fitted { manifest, weights })
}

/// Calibrates `manifest`'s rule for a false-alarm `budget` by cross-fitting (see
/// [`crate::calibrate`]): each part's model is fitted on the other parts' episodes, run on
/// that part's stretches, and the kind's rules swept over all of them. The manifest keeps
/// its default rule when the episodes cannot calibrate it, or a part's model cannot be
/// fitted (the calibration says why).
fn calibrate(
    episodes: &[EpisodeData],
    inputs: &[Vec<Vec<f32>>],
    manifest: &mut Manifest,
    config: &FitConfig,
    budget: f64,
    stem: &str,
    progress: &mut impl FnMut(Progress),
) -> Result<Calibration, MonitorError> {
    let (folds, fold_of) = match assign_folds(episodes, config.seed) {
        Ok(assigned) => assigned,
        Err(reason) => return Ok(Calibration::Uncalibrated { reason }),
    };
    let mut traces = Vec::new();
    for fold in 0..folds {
        progress(Progress::Calibrating {
            fold: fold + 1,
            of: folds,
        });
        let (train, validate): (Vec<usize>, Vec<usize>) =
            (0..episodes.len()).partition(|&i| fold_of[i] != fold);
        let part: Vec<EpisodeData> = train.iter().map(|&i| episodes[i].clone()).collect();
        let part_inputs: Vec<Vec<Vec<f32>>> = train.iter().map(|&i| inputs[i].clone()).collect();
        let mut training = Training::new(&part, &part_inputs, &manifest.features, config, stem);
        let (model, weights, _) = match training.model(manifest.features.task_space(), &mut |_| {})
        {
            Ok(fitted) => fitted,
            // The whole set fitted, so the monitor stands; only its rule cannot be chosen.
            Err(e) => {
                return Ok(Calibration::Uncalibrated {
                    reason: format!(
                        "the model of part {} of {folds} ({} episodes) could not be fitted: {e}",
                        fold + 1,
                        part.len()
                    ),
                });
            }
        };
        let mut fold_manifest = manifest.clone();
        fold_manifest.model = model;
        let Some(monitor) = MonitorFile::in_memory(fold_manifest, &weights) else {
            return Ok(Calibration::Uncalibrated {
                reason: format!("part {} of {folds} fitted no model", fold + 1),
            });
        };
        for &i in &validate {
            traces.extend(segment_traces(&monitor, &episodes[i])?);
        }
    }
    Ok(choose_rule(manifest, &traces, budget, folds, None))
}

/// Sweeps the kind's rules over `traces` and stores in `manifest` the one that flags the
/// most failed stretches a second ahead within the false-alarm `budget`; what it found.
fn choose_rule(
    manifest: &mut Manifest,
    traces: &[Trace],
    budget: f64,
    folds: usize,
    rollouts: Option<String>,
) -> Calibration {
    let rules = candidates(manifest.kind, &manifest.rule);
    let Some(chosen) = choose(&rules, traces, budget) else {
        return Calibration::Uncalibrated {
            reason: "no rule to sweep".into(),
        };
    };
    manifest.rule = chosen.rule.clone();
    let failures = traces.iter().filter(|t| !t.success).count();
    Calibration::Calibrated {
        false_alarm_budget: budget,
        folds,
        rollouts,
        failures,
        successes: traces.len() - failures,
        rules_tried: rules.len(),
        recall_1s_ahead: chosen.recall_1s_ahead,
        false_alarm_rate: chosen.false_alarm_rate,
        median_lead_s: chosen.median_lead_s,
    }
}

/// Calibrates `fitted`'s rule for a false-alarm `budget` on `rollouts` held aside for it
/// (from the folder `source`) instead of the training episodes: deployment-like rollouts,
/// the policy driving as it will be monitored. A training set of corrected episodes is
/// cleaner than a policy's own rollouts, and a rule chosen on it alarmed on 58 % of a
/// learned policy's successes on lift and on every one on door (`tandem bench monitor`).
/// Without [`MIN_PER_OUTCOME`] failed and successful stretches among the rollouts the rule
/// is left as it was and the calibration says why. `fitted` is a fit left uncalibrated
/// ([`FitConfig::false_alarms`] `None`): the rules swept keep its kind's default settings.
/// A rollout of another robot or task is refused, naming it.
pub fn calibrate_on(
    fitted: &mut Fitted,
    rollouts: &[EpisodeData],
    budget: f64,
    source: &str,
) -> Result<(), MonitorError> {
    let features = &fitted.manifest.features;
    if let Some(other) = rollouts
        .iter()
        .find(|e| e.info.robot != features.robot || e.info.task != features.task)
    {
        return Err(MonitorError::NoData(format!(
            "{} (calibrating on {source}) is {} at {}; the monitor is fitted for {} at {}",
            other.path.display(),
            other.info.robot,
            other.info.task,
            features.robot,
            features.task
        )));
    }
    let Some(monitor) = MonitorFile::in_memory(fitted.manifest.clone(), &fitted.weights) else {
        return Err(MonitorError::NoData(
            "the fitted monitor has no model".into(),
        ));
    };
    let mut traces = Vec::new();
    for episode in rollouts {
        traces.extend(segment_traces(&monitor, episode)?);
    }
    let failures = traces.iter().filter(|t| !t.success).count();
    let successes = traces.len() - failures;
    fitted.manifest.calibration = Some(if failures.min(successes) < MIN_PER_OUTCOME {
        Calibration::Uncalibrated {
            reason: format!(
                "the rollouts in {source} hold {failures} failed and {successes} successful stretches; calibrating needs {MIN_PER_OUTCOME} of each"
            ),
        }
    } else {
        choose_rule(
            &mut fitted.manifest,
            &traces,
            budget,
            0,
            Some(source.to_string()),
        )
    });
    Ok(())
}

/// What fitting one kind of model gives: its place in the manifest, its weights and the
/// kind's default rule.
type FittedModel = (ModelFile, Weights, Rule);

/// One fit's training data and what it records along the way.
struct Training<'a> {
    episodes: &'a [EpisodeData],
    /// Every episode's steps, normalised.
    inputs: &'a [Vec<Vec<f32>>],
    /// What the MLPs read of every step's features, and those features' names.
    mlp_inputs: Vec<usize>,
    mlp_names: Vec<String>,
    config: &'a FitConfig,
    /// What the weight files are named after.
    stem: &'a str,
    /// The fitting parameters, for the provenance.
    parameters: BTreeMap<String, serde_json::Value>,
    /// The training figures, for the provenance.
    figures: BTreeMap<String, f64>,
}

impl<'a> Training<'a> {
    /// Training `config`'s kind on `episodes` and their normalised `inputs`.
    fn new(
        episodes: &'a [EpisodeData],
        inputs: &'a [Vec<Vec<f32>>],
        spec: &FeatureSpec,
        config: &'a FitConfig,
        stem: &'a str,
    ) -> Self {
        let mlp_inputs = spec.without_velocities();
        Self {
            episodes,
            inputs,
            mlp_names: mlp_inputs.iter().map(|&i| spec.names[i].clone()).collect(),
            mlp_inputs,
            config,
            stem,
            parameters: BTreeMap::from([("seed".into(), config.seed.into())]),
            figures: BTreeMap::new(),
        }
    }

    /// The model of the config's kind (novelty reads the task-space features `dims`).
    fn model(
        &mut self,
        dims: Vec<usize>,
        progress: &mut impl FnMut(Progress),
    ) -> Result<FittedModel, MonitorError> {
        match self.config.kind {
            MonitorKind::Value => self.value(progress),
            MonitorKind::Failure => self.failure(progress),
            MonitorKind::Novelty => self.novelty(dims, progress),
        }
    }

    /// The value MLP, regressing BCVA's returns under BCVA's rule.
    fn value(&mut self, progress: &mut impl FnMut(Progress)) -> Result<FittedModel, MonitorError> {
        let config = self.config;
        let (targets, stats) = returns(self.episodes, &config.returns, None);
        let (xs, ys): (Vec<Vec<f32>>, Vec<f32>) = self
            .inputs
            .iter()
            .zip(&targets)
            .flat_map(|(x, g)| x.iter().map(|row| self.mlp_row(row)).zip(g.iter().copied()))
            .unzip();
        if xs.is_empty() {
            return Err(MonitorError::NoData(
                "no episode is labelled a success or a failure".into(),
            ));
        }
        self.parameters.insert(
            "returns".into(),
            serde_json::to_value(&config.returns).unwrap_or_default(),
        );
        self.parameters.insert(
            "distance_stats".into(),
            serde_json::to_value(stats).unwrap_or_default(),
        );
        let (networks, loss) = train_members(1, &xs, Target::Value(&ys), config, progress)?;
        self.figures.insert("training_mse".into(), loss);
        Ok((
            self.mlp_file(),
            Weights::Mlp(networks),
            Rule::bcva_default(),
        ))
    }

    /// The three-class failure MLP, on the episodes' step classes, under Sirius's rule.
    fn failure(
        &mut self,
        progress: &mut impl FnMut(Progress),
    ) -> Result<FittedModel, MonitorError> {
        let config = self.config;
        let (xs, ys): (Vec<Vec<f32>>, Vec<u32>) = self
            .episodes
            .iter()
            .zip(self.inputs)
            .flat_map(|(e, x)| {
                x.iter()
                    .map(|row| self.mlp_row(row))
                    .zip(e.training_classes().into_iter().map(class_index))
            })
            .unzip();
        let counts = [0, 1, 2].map(|c| ys.iter().filter(|&&y| y == c).count());
        for (name, count) in ["normal", "intervention", "failure"].iter().zip(counts) {
            self.figures.insert(format!("{name}_steps"), count as f64);
        }
        if counts[2] == 0 {
            return Err(MonitorError::NoData(
                "no step is labelled failure: record correction protocols (hg-dagger, dagger-label), VBT episodes or failed episodes to fit a failure classifier".into(),
            ));
        }
        let (networks, loss) = train_members(3, &xs, Target::Class(&ys), config, progress)?;
        self.figures.insert("training_cross_entropy".into(), loss);
        Ok((
            self.mlp_file(),
            Weights::Mlp(networks),
            Rule::sirius_default(None),
        ))
    }

    /// Nearest neighbours to the successful episodes' non-failure states (the features
    /// `dims`), with α the 99th percentile of held-out known-good states' distances.
    fn novelty(
        &mut self,
        dims: Vec<usize>,
        progress: &mut impl FnMut(Progress),
    ) -> Result<FittedModel, MonitorError> {
        progress(Progress::Index);
        let (episodes, inputs) = (self.episodes, self.inputs);
        let good: Vec<usize> = (0..episodes.len())
            .filter(|&i| episodes[i].outcome.success)
            .collect();
        if good.is_empty() {
            return Err(MonitorError::NoData(
                "no successful episode to take known-good states from".into(),
            ));
        }
        let points_of = |chosen: &[usize]| -> Vec<[f32; KNN_DIMS]> {
            chosen
                .iter()
                .flat_map(|&e| {
                    inputs[e]
                        .iter()
                        .zip(episodes[e].training_classes())
                        .filter(|(_, class)| *class != StepClass::Failure)
                        .map(|(x, _)| knn_point(x, &dims))
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        // α: how far held-out known-good states are from the rest, at the 99th percentile.
        let mut order = good.clone();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.config.seed);
        order.shuffle(&mut rng);
        let held = (order.len() / 5).max(usize::from(order.len() > 1));
        let alpha = if held > 0 {
            let index = Knn::new(points_of(&order[held..]), (0..KNN_DIMS).collect())
                .ok_or_else(|| MonitorError::NoData("no known-good state".into()))?;
            let distances: Vec<f64> = points_of(&order[..held])
                .iter()
                .map(|p| index.novelty(p))
                .collect();
            quantile(&distances, 0.99).unwrap_or(1.0)
        } else {
            1.0
        };
        self.figures.insert("alpha".into(), alpha);
        let points = points_of(&good);
        self.figures.insert("points".into(), points.len() as f64);
        let file = ModelFile::Knn {
            points: format!("{}.knn.safetensors", self.stem),
            dims,
        };
        let rule = Rule::Sirius {
            beta: 1.0,
            alpha: Some(alpha),
            k: 5,
            p: 10,
        };
        Ok((file, Weights::Knn(points), rule))
    }

    /// What an MLP reads of one step's features.
    fn mlp_row(&self, features: &[f32]) -> Vec<f32> {
        self.mlp_inputs.iter().map(|&i| features[i]).collect()
    }

    /// An MLP's entry in the manifest.
    fn mlp_file(&self) -> ModelFile {
        ModelFile::Mlp {
            weights: format!("{}.safetensors", self.stem),
            hidden: self.config.hidden.clone(),
            inputs: self.mlp_names.clone(),
            members: self.config.members.max(1),
        }
    }
}

/// A class's index: normal 0, intervention 1, failure 2.
pub fn class_index(class: StepClass) -> u32 {
    match class {
        StepClass::Normal => 0,
        StepClass::Intervention => 1,
        StepClass::Failure => 2,
    }
}

#[derive(Clone, Copy)]
enum Target<'a> {
    Value(&'a [f32]),
    Class(&'a [u32]),
}

/// Fits `config.members` networks of `outputs` outputs (at least one) on the rows `xs`,
/// member `k` from [`member_seed`]`(config.seed, k)`, on as many threads as there are cores;
/// the ensemble and its members' mean last-epoch loss. Progress counts every member's
/// epochs.
fn train_members(
    outputs: usize,
    xs: &[Vec<f32>],
    target: Target,
    config: &FitConfig,
    progress: &mut impl FnMut(Progress),
) -> Result<(Ensemble, f64), MonitorError> {
    let count = config.members.max(1);
    if count > MAX_MEMBERS {
        return Err(MonitorError::Training(format!(
            "{count} networks asked for; a monitor holds at most {MAX_MEMBERS}"
        )));
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(count);
    let (tell, told) = std::sync::mpsc::channel::<(usize, usize, f64)>();
    let mut results: Vec<Option<Result<(Mlp, f64), MonitorError>>> =
        (0..count).map(|_| None).collect();
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|first| {
                let tell = tell.clone();
                scope.spawn(move || {
                    (first..count)
                        .step_by(threads)
                        .map(|k| {
                            let seed = member_seed(config.seed, k);
                            let mut mlp = Mlp::new(xs[0].len(), &config.hidden, outputs, seed);
                            let member = FitConfig {
                                seed,
                                ..config.clone()
                            };
                            let fitted = train(&mut mlp, xs, target, &member, &mut |p| {
                                if let Progress::Epoch { done, loss, .. } = p {
                                    // The receiver outlives the workers.
                                    let _ = tell.send((k, done, loss));
                                }
                            });
                            (k, fitted.map(|loss| (mlp, loss)))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        drop(tell);
        let (mut done, mut losses) = (vec![0; count], vec![None; count]);
        for (k, epochs, loss) in told {
            done[k] = epochs;
            losses[k] = Some(loss);
            // The mean over the members that have reported (one not started has no loss).
            let reported: Vec<f64> = losses.iter().flatten().copied().collect();
            progress(Progress::Epoch {
                done: done.iter().sum(),
                of: config.epochs * count,
                loss: reported.iter().sum::<f64>() / reported.len().max(1) as f64,
            });
        }
        for worker in workers {
            match worker.join() {
                Ok(fitted) => fitted.into_iter().for_each(|(k, r)| results[k] = Some(r)),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
    });
    let (members, losses): (Vec<Mlp>, Vec<f64>) = results
        .into_iter()
        .flatten()
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .unzip();
    let loss = losses.iter().sum::<f64>() / losses.len().max(1) as f64;
    Ok((Ensemble::new(members), loss))
}

/// Trains `mlp` with AdamW on shuffled batches (class-balanced ones for a classifier);
/// returns the last epoch's mean loss.
fn train(
    mlp: &mut Mlp,
    xs: &[Vec<f32>],
    target: Target,
    config: &FitConfig,
    progress: &mut impl FnMut(Progress),
) -> Result<f64, MonitorError> {
    let width = xs[0].len();
    let loss = match target {
        Target::Value(_) => Loss::TanhMse,
        Target::Class(_) => Loss::CrossEntropy,
    };
    let mut trainer = Trainer::new(mlp, AdamW::new(config.learning_rate, 1e-4), loss);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let n = xs.len();
    let batch_size = config.batch.max(1);
    let batches = n.div_ceil(batch_size).max(1);
    // Per class, the rows of that class (a classifier draws its batches from these equally).
    let by_class: Vec<Vec<usize>> = match target {
        Target::Class(ys) => (0..3)
            .map(|c| (0..n).filter(|&i| ys[i] == c).collect())
            .filter(|rows: &Vec<usize>| !rows.is_empty())
            .collect(),
        Target::Value(_) => Vec::new(),
    };
    let mut order: Vec<usize> = (0..n).collect();
    let (mut batch, mut values, mut classes) = (Vec::new(), Vec::new(), Vec::new());
    let mut last = 0.0;
    for epoch in 0..config.epochs {
        order.shuffle(&mut rng);
        let mut total = 0.0;
        for b in 0..batches {
            let rows: Vec<usize> = match target {
                Target::Value(_) => order[b * batch_size..((b + 1) * batch_size).min(n)].to_vec(),
                Target::Class(_) => (0..batch_size)
                    .map(|i| {
                        let class = &by_class[i % by_class.len()];
                        class[rng.random_range(0..class.len())]
                    })
                    .collect(),
            };
            batch.clear();
            batch.extend(rows.iter().flat_map(|&r| xs[r].iter().copied()));
            let targets = match target {
                Target::Value(ys) => {
                    values.clear();
                    values.extend(rows.iter().map(|&r| ys[r]));
                    Targets::Values(&values)
                }
                Target::Class(ys) => {
                    classes.clear();
                    classes.extend(rows.iter().map(|&r| ys[r]));
                    Targets::Classes(&classes)
                }
            };
            let loss = trainer.step(mlp, &batch, rows.len(), targets, None);
            if !loss.is_finite() {
                return Err(MonitorError::Training(format!(
                    "the loss became {loss} in epoch {} (features of {width} entries)",
                    epoch + 1
                )));
            }
            total += f64::from(loss);
        }
        last = total / batches as f64;
        progress(Progress::Epoch {
            done: epoch + 1,
            of: config.epochs,
            loss: last,
        });
    }
    Ok(last)
}
