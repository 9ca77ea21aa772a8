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

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use tandem_episode::StepClass;

use crate::MonitorError;
use crate::data::EpisodeData;
use crate::features::FeatureSpec;
use crate::file::{FORMAT_VERSION, Manifest, ModelFile, MonitorKind, Provenance, Weights};
use crate::model::{KNN_DIMS, Knn, Mlp, knn_point};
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
    let mut parameters: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    parameters.insert("seed".into(), config.seed.into());
    let mut figures = BTreeMap::new();
    let (model, weights, default_rule) = match config.kind {
        MonitorKind::Value => {
            let (targets, stats) = returns(episodes, &config.returns, None);
            let (xs, ys): (Vec<Vec<f32>>, Vec<f32>) = inputs
                .iter()
                .zip(&targets)
                .flat_map(|(x, g)| x.iter().cloned().zip(g.iter().copied()))
                .unzip();
            if xs.is_empty() {
                return Err(MonitorError::NoData(
                    "no episode is labelled a success or a failure".into(),
                ));
            }
            parameters.insert(
                "returns".into(),
                serde_json::to_value(&config.returns).unwrap_or_default(),
            );
            parameters.insert(
                "distance_stats".into(),
                serde_json::to_value(stats).unwrap_or_default(),
            );
            let mlp = Mlp::new(spec.width(), &config.hidden, 1).map_err(candle)?;
            mlp.reseed(config.seed).map_err(candle)?;
            let loss = train(&mlp, &xs, Target::Value(&ys), config, &mut progress)?;
            figures.insert("training_mse".into(), loss);
            (
                ModelFile::Mlp {
                    weights: format!("{stem}.safetensors"),
                    hidden: config.hidden.clone(),
                },
                Weights::Mlp(mlp.vars),
                Rule::bcva_default(),
            )
        }
        MonitorKind::Failure => {
            let (xs, ys): (Vec<Vec<f32>>, Vec<u32>) = episodes
                .iter()
                .zip(&inputs)
                .flat_map(|(e, x)| {
                    x.iter()
                        .cloned()
                        .zip(e.training_classes().into_iter().map(class_index))
                })
                .unzip();
            let counts = [0, 1, 2].map(|c| ys.iter().filter(|&&y| y == c).count());
            for (name, count) in ["normal", "intervention", "failure"].iter().zip(counts) {
                figures.insert(format!("{name}_steps"), count as f64);
            }
            if counts[2] == 0 {
                return Err(MonitorError::NoData(
                    "no step is labelled failure: record correction protocols (hg-dagger, dagger-label), VBT episodes or failed episodes to fit a failure classifier".into(),
                ));
            }
            let mlp = Mlp::new(spec.width(), &config.hidden, 3).map_err(candle)?;
            mlp.reseed(config.seed).map_err(candle)?;
            let loss = train(&mlp, &xs, Target::Class(&ys), config, &mut progress)?;
            figures.insert("training_cross_entropy".into(), loss);
            (
                ModelFile::Mlp {
                    weights: format!("{stem}.safetensors"),
                    hidden: config.hidden.clone(),
                },
                Weights::Mlp(mlp.vars),
                Rule::sirius_default(None),
            )
        }
        MonitorKind::Novelty => {
            progress(Progress::Index);
            let dims = spec.task_space();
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
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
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
            figures.insert("alpha".into(), alpha);
            let points = points_of(&good);
            figures.insert("points".into(), points.len() as f64);
            (
                ModelFile::Knn {
                    points: format!("{stem}.knn.safetensors"),
                    dims,
                },
                Weights::Knn(points),
                Rule::Sirius {
                    beta: 1.0,
                    alpha: Some(alpha),
                    k: 5,
                    p: 10,
                },
            )
        }
    };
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

fn candle(e: candle_core::Error) -> MonitorError {
    MonitorError::Training(e.to_string())
}

/// Trains `mlp` with AdamW on shuffled batches (class-balanced ones for a classifier);
/// returns the last epoch's mean loss.
fn train(
    mlp: &Mlp,
    xs: &[Vec<f32>],
    target: Target,
    config: &FitConfig,
    progress: &mut impl FnMut(Progress),
) -> Result<f64, MonitorError> {
    let width = xs[0].len();
    let flat: Vec<f32> = xs.iter().flatten().copied().collect();
    let all = Tensor::from_vec(flat, (xs.len(), width), &Device::Cpu).map_err(candle)?;
    let mut optimiser = AdamW::new(
        mlp.vars.all_vars(),
        ParamsAdamW {
            lr: config.learning_rate,
            weight_decay: 1e-4,
            ..ParamsAdamW::default()
        },
    )
    .map_err(candle)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let n = xs.len();
    let batches = n.div_ceil(config.batch).max(1);
    // Per class, the rows of that class (a classifier draws its batches from these equally).
    let by_class: Vec<Vec<u32>> = match target {
        Target::Class(ys) => (0..3)
            .map(|c| (0..n as u32).filter(|&i| ys[i as usize] == c).collect())
            .filter(|rows: &Vec<u32>| !rows.is_empty())
            .collect(),
        Target::Value(_) => Vec::new(),
    };
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut last = 0.0;
    for epoch in 0..config.epochs {
        order.shuffle(&mut rng);
        let mut total = 0.0;
        for b in 0..batches {
            let rows: Vec<u32> = match target {
                Target::Value(_) => {
                    order[b * config.batch..((b + 1) * config.batch).min(n)].to_vec()
                }
                Target::Class(_) => (0..config.batch)
                    .map(|i| {
                        let class = &by_class[i % by_class.len()];
                        class[rng.random_range(0..class.len())]
                    })
                    .collect(),
            };
            let index = Tensor::from_vec(rows.clone(), rows.len(), &Device::Cpu).map_err(candle)?;
            let batch = all.index_select(&index, 0).map_err(candle)?;
            let out = mlp.forward(&batch).map_err(candle)?;
            let loss = match target {
                Target::Value(ys) => {
                    let y: Vec<f32> = rows.iter().map(|&r| ys[r as usize]).collect();
                    let y = Tensor::from_vec(y, (rows.len(), 1), &Device::Cpu).map_err(candle)?;
                    let prediction = out.tanh().map_err(candle)?;
                    candle_nn::loss::mse(&prediction, &y).map_err(candle)?
                }
                Target::Class(ys) => {
                    let y: Vec<u32> = rows.iter().map(|&r| ys[r as usize]).collect();
                    let y = Tensor::from_vec(y, rows.len(), &Device::Cpu).map_err(candle)?;
                    candle_nn::loss::cross_entropy(&out, &y).map_err(candle)?
                }
            };
            optimiser.backward_step(&loss).map_err(candle)?;
            total += f64::from(
                loss.to_dtype(DType::F32)
                    .and_then(|l| l.to_scalar::<f32>())
                    .map_err(candle)?,
            );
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
