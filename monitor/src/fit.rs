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

use std::collections::BTreeMap;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use tandem_episode::StepClass;

use crate::MonitorError;
use crate::data::EpisodeData;
use crate::features::FeatureSpec;
use crate::file::{FORMAT_VERSION, Manifest, ModelFile, MonitorKind, Provenance, Weights};
use crate::mlp::{AdamW, Loss, Mlp, Targets, Trainer};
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
    /// The rule to store; `None`: the kind's default.
    pub rule: Option<Rule>,
    /// Read where the task's objects are from the tool besides the robot's state (the
    /// default); `false`: the robot's state alone.
    pub objects: bool,
}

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
            objects: true,
        }
    }
}

/// How far fitting has got, for a progress bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Progress {
    /// Epoch `done` of `of`, with the last batch's loss.
    Epoch {
        /// Epochs finished.
        done: usize,
        /// Epochs in all.
        of: usize,
        /// The training loss.
        loss: f64,
    },
    /// The nearest-neighbour index is being built.
    Index,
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
    let objects = if config.objects {
        if first.objects.is_empty() {
            return Err(MonitorError::NoData(format!(
                "{}: its /tf does not hold the task's objects at every step; fit on the robot's state alone",
                first.path.display()
            )));
        }
        first.objects.clone()
    } else {
        Vec::new()
    };
    // Every episode's steps as the monitor reads them, normalised once the spec is known.
    let states: Vec<Vec<&[f32]>> = episodes
        .iter()
        .map(|e| e.states_for(&objects))
        .collect::<Result<_, _>>()?;
    let spec = FeatureSpec::fit(states.iter().flatten().copied(), &robot, &task, &objects)?;
    let inputs: Vec<Vec<Vec<f32>>> = states
        .iter()
        .map(|steps| steps.iter().map(|s| spec.normalise(s)).collect())
        .collect();
    let control_hz = first.info.control_hz;
    let mut training = Training {
        episodes,
        inputs: &inputs,
        width: spec.width(),
        config,
        stem,
        parameters: BTreeMap::from([("seed".into(), config.seed.into())]),
        figures: BTreeMap::new(),
    };
    let (model, weights, default_rule) = match config.kind {
        MonitorKind::Value => training.value(&mut progress)?,
        MonitorKind::Failure => training.failure(&mut progress)?,
        MonitorKind::Novelty => training.novelty(spec.task_space(), &mut progress)?,
    };
    let Training {
        mut parameters,
        figures,
        ..
    } = training;
    let kind: &'static str = config.kind.into();
    parameters.insert("kind".into(), kind.into());
    Ok(Fitted {
        manifest: Manifest {
            format_version: FORMAT_VERSION,
            kind: config.kind,
            features: spec,
            history: 1,
            rule: config.rule.clone().unwrap_or(default_rule),
            control_hz,
            model,
            weights_sha256: None,
            provenance: Provenance {
                dataset: dataset.into(),
                dataset_hash: dataset_hash(episodes),
                episodes: episodes.len(),
                parameters,
                figures,
                trainer: concat!("tandem ", env!("CARGO_PKG_VERSION")).into(),
            },
        },
        weights,
    })
}

/// What fitting one kind of model gives: its place in the manifest, its weights and the
/// kind's default rule.
type FittedModel = (ModelFile, Weights, Rule);

/// One fit's training data and what it records along the way.
struct Training<'a> {
    episodes: &'a [EpisodeData],
    /// Every episode's steps, normalised.
    inputs: &'a [Vec<Vec<f32>>],
    /// Features per step.
    width: usize,
    config: &'a FitConfig,
    /// What the weight files are named after.
    stem: &'a str,
    /// The fitting parameters, for the provenance.
    parameters: BTreeMap<String, serde_json::Value>,
    /// The training figures, for the provenance.
    figures: BTreeMap<String, f64>,
}

impl Training<'_> {
    /// The value MLP, regressing BCVA's returns under BCVA's rule.
    fn value(&mut self, progress: &mut impl FnMut(Progress)) -> Result<FittedModel, MonitorError> {
        let config = self.config;
        let (targets, stats) = returns(self.episodes, &config.returns, None);
        let (xs, ys): (Vec<Vec<f32>>, Vec<f32>) = self
            .inputs
            .iter()
            .zip(&targets)
            .flat_map(|(x, g)| x.iter().cloned().zip(g.iter().copied()))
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
        let mut mlp = Mlp::new(self.width, &config.hidden, 1, config.seed);
        let loss = train(&mut mlp, &xs, Target::Value(&ys), config, progress)?;
        self.figures.insert("training_mse".into(), loss);
        Ok((self.mlp_file(), Weights::Mlp(mlp), Rule::bcva_default()))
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
                    .cloned()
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
        let mut mlp = Mlp::new(self.width, &config.hidden, 3, config.seed);
        let loss = train(&mut mlp, &xs, Target::Class(&ys), config, progress)?;
        self.figures.insert("training_cross_entropy".into(), loss);
        Ok((
            self.mlp_file(),
            Weights::Mlp(mlp),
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

    /// An MLP's entry in the manifest.
    fn mlp_file(&self) -> ModelFile {
        ModelFile::Mlp {
            weights: format!("{}.safetensors", self.stem),
            hidden: self.config.hidden.clone(),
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

enum Target<'a> {
    Value(&'a [f32]),
    Class(&'a [u32]),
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
