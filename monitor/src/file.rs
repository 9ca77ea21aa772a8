//! A monitor file: `NAME.monitor.json` (the manifest: kind, features and their normalisation,
//! history, the ask-for-help rule, the model's files, provenance) beside its weights
//! (`NAME.safetensors` for an MLP, `NAME.knn.safetensors` for nearest neighbours, or an
//! ONNX file). Every problem on loading names the file and what is wrong
//! (`docs/monitor-format.md` documents the format).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::MonitorError;
use crate::calibrate::Calibration;
use crate::features::FeatureSpec;
use crate::mlp::{Ensemble, MAX_MEMBERS};
use crate::model::{KNN_DIMS, Knn, load_points, save_points};
use crate::onnx::Onnx;
use crate::rules::{Outputs, Rule};

/// The largest monitor manifest read (bytes).
const MAX_MANIFEST_BYTES: u64 = 16 << 20;

/// The longest history a monitor reads (steps; 50 s at 20 Hz): a manifest asking for more
/// is refused before anything is sized by it.
pub const MAX_HISTORY: usize = 1000;

/// The manifest's format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// Extension of a manifest.
pub const MANIFEST_EXTENSION: &str = "monitor.json";

/// What a monitor estimates.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Serialize,
    Deserialize,
    strum::EnumString,
    strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum MonitorKind {
    /// The value V(s) (BCVA): low means failure ahead.
    Value,
    /// Three-class probabilities (Sirius): normal, intervention, failure.
    Failure,
    /// Distance to known-good states (Sirius's out-of-distribution test).
    Novelty,
}

/// The model's files and shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelFile {
    /// A built-in MLP (weights in safetensors, names `layer<i>.weight` / `.bias`, prefixed
    /// `member<k>.` when `members` is above one).
    Mlp {
        /// The weights file, beside the manifest.
        weights: String,
        /// Hidden layer widths.
        hidden: Vec<usize>,
        /// The features it reads, by name, in order (empty: all of them): the built-in
        /// monitors leave out the velocities ([`FeatureSpec::without_velocities`]).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        inputs: Vec<String>,
        /// Networks of this shape in the weights file whose raw outputs the monitor averages
        /// (1 to [`MAX_MEMBERS`]; absent: one, as every file written before; a file holding
        /// more has the first `members` read).
        #[serde(
            default = "crate::mlp::one_member",
            skip_serializing_if = "crate::mlp::is_one_member"
        )]
        members: usize,
    },
    /// Built-in nearest neighbours (the known-good points in safetensors, tensor `points`).
    Knn {
        /// The points file, beside the manifest.
        points: String,
        /// The features (indices) a point is made of.
        dims: Vec<usize>,
    },
    /// An external ONNX model (`docs/monitor-format.md`: input `features`, outputs `value`,
    /// `probs`, `novelty`).
    Onnx {
        /// The model file, beside the manifest.
        file: String,
    },
}

/// Where a monitor came from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The dataset folder it was fitted on.
    pub dataset: String,
    /// FNV-1a 64 (hex) over the episode ids and label revisions it was fitted on, in order.
    pub dataset_hash: String,
    /// Episodes it was fitted on.
    pub episodes: usize,
    /// The fitting parameters.
    pub parameters: BTreeMap<String, serde_json::Value>,
    /// Training and validation figures.
    pub figures: BTreeMap<String, f64>,
    /// What fitted it (`tandem <version>`, or a script).
    pub trainer: String,
}

/// A monitor's manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The format's version.
    pub format_version: u32,
    /// What it estimates.
    pub kind: MonitorKind,
    /// The features it reads.
    pub features: FeatureSpec,
    /// How many steps it sees at once (1: one step).
    pub history: usize,
    /// The ask-for-help rule.
    pub rule: Rule,
    /// The control rate the rule's step counts assume (Hz).
    pub control_hz: u32,
    /// The model.
    pub model: ModelFile,
    /// SHA-256 of the built-in model's weights file as saved with this manifest: the two are
    /// one unit, so weights left by a save that was cut short are refused, not run with the
    /// wrong manifest. Absent in manifests other trainers write (not checked then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
    /// How the rule was chosen: calibrated at fit time for a false-alarm budget (with the
    /// validation figures), or why the default thresholds were kept. Absent: the rule was
    /// given (`--budget`, another trainer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
    /// Where it came from.
    pub provenance: Provenance,
}

/// A loaded model.
pub enum Model {
    /// A built-in MLP (an ensemble of one or more) and the features it reads (indices, in
    /// order).
    Mlp(Ensemble, Vec<usize>),
    /// Built-in nearest neighbours.
    Knn(Knn),
    /// An ONNX model.
    Onnx(Box<Onnx>),
}

/// A monitor ready to run: its manifest and its model.
pub struct MonitorFile {
    /// The manifest file.
    pub path: PathBuf,
    /// What it says.
    pub manifest: Manifest,
    /// The model it names.
    pub model: Model,
}

/// A name for `NAME.monitor.json`'s sibling files.
pub fn stem(manifest: &Path) -> String {
    let name = manifest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    name.strip_suffix(&format!(".{MANIFEST_EXTENSION}"))
        .unwrap_or(&name)
        .to_string()
}

impl MonitorFile {
    /// Loads a manifest and the model it names; an error names the file and the problem.
    pub fn load(path: &Path) -> Result<Self, MonitorError> {
        let bad = |problem: String| MonitorError::BadFile {
            path: path.to_path_buf(),
            problem,
        };
        let text = tandem_sim::files::read_text(path, MAX_MANIFEST_BYTES)
            .map_err(|e| bad(format!("cannot read it: {e}")))?;
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|e| bad(format!("not a monitor manifest: {e}")))?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(bad(format!(
                "format_version {} (this build reads {FORMAT_VERSION})",
                manifest.format_version
            )));
        }
        manifest.features.check_consistent().map_err(bad)?;
        manifest.rule.check().map_err(bad)?;
        if manifest.control_hz == 0 {
            return Err(bad(
                "control_hz 0: the rule's step counts need the control rate".into(),
            ));
        }
        // (An MLP labelled novelty is refused where its outputs are sized, below.)
        if matches!(manifest.model, ModelFile::Knn { .. }) && manifest.kind != MonitorKind::Novelty
        {
            return Err(bad(format!(
                "a {} monitor whose model is nearest neighbours, which measure novelty",
                <&str>::from(manifest.kind)
            )));
        }
        if !(1..=MAX_HISTORY).contains(&manifest.history) {
            return Err(bad(format!(
                "history {} (1 to {MAX_HISTORY} steps)",
                manifest.history
            )));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let beside = |file: &str| -> Result<PathBuf, MonitorError> {
            let p = dir.join(file);
            if p.is_file() {
                Ok(p)
            } else if p.exists() {
                Err(bad(format!(
                    "names {}, which is not a regular file (a FIFO, a folder, a device)",
                    p.display()
                )))
            } else {
                Err(bad(format!("names {}, which is not there", p.display())))
            }
        };
        let n = manifest.features.width();
        let model = match &manifest.model {
            ModelFile::Mlp {
                weights,
                hidden,
                inputs,
                members,
            } => {
                if !(1..=MAX_MEMBERS).contains(members) {
                    return Err(bad(format!(
                        "its mlp has {members} members (1 to {MAX_MEMBERS})"
                    )));
                }
                let inputs = manifest.features.indices_of(inputs).map_err(bad)?;
                let outputs = match manifest.kind {
                    MonitorKind::Value => 1,
                    MonitorKind::Failure => 3,
                    MonitorKind::Novelty => {
                        return Err(bad(
                            "a novelty monitor is nearest neighbours, not an MLP".into()
                        ));
                    }
                };
                let file = beside(weights)?;
                check_weights(&file, manifest.weights_sha256.as_deref()).map_err(bad)?;
                let reads = inputs.len();
                Model::Mlp(
                    Ensemble::load(&file, *members, reads * manifest.history, hidden, outputs)
                        .map_err(|e| {
                            bad(format!(
                                "{}: weights that do not fit {members} network(s) of {reads} features: {e}",
                                file.display()
                            ))
                        })?,
                    inputs,
                )
            }
            ModelFile::Knn { points, dims } => {
                if dims.len() > KNN_DIMS || dims.iter().any(|&d| d >= n) {
                    return Err(bad(format!(
                        "its neighbour dimensions {dims:?} are not among its {n} features (at most {KNN_DIMS})"
                    )));
                }
                let file = beside(points)?;
                check_weights(&file, manifest.weights_sha256.as_deref()).map_err(bad)?;
                let points =
                    load_points(&file).map_err(|e| bad(format!("{}: {e}", file.display())))?;
                Model::Knn(
                    Knn::new(points, dims.clone())
                        .ok_or_else(|| bad(format!("{}: no known-good points", file.display())))?,
                )
            }
            ModelFile::Onnx { file } => {
                let file = beside(file)?;
                Model::Onnx(Box::new(
                    Onnx::load(&file, n, manifest.history)
                        .map_err(|e| bad(format!("{}: {e}", file.display())))?,
                ))
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            manifest,
            model,
        })
    }

    /// A monitor held in memory from a fit's manifest and weights, without files (calibration
    /// runs its folds' models so); `None` for weights kept elsewhere or an empty index.
    pub fn in_memory(manifest: Manifest, weights: &Weights) -> Option<Self> {
        let model = match (weights, &manifest.model) {
            (Weights::Mlp(networks), ModelFile::Mlp { inputs, .. }) => {
                Model::Mlp(networks.clone(), manifest.features.indices_of(inputs).ok()?)
            }
            (Weights::Knn(points), ModelFile::Knn { dims, .. }) => {
                Model::Knn(Knn::new(points.clone(), dims.clone())?)
            }
            _ => return None,
        };
        Some(Self {
            path: PathBuf::from("<being fitted>"),
            manifest,
            model,
        })
    }

    /// Refuses a monitor fitted for another robot, task or state width, naming both.
    pub fn check(&self, robot: &str, task: &str, width: usize) -> Result<(), MonitorError> {
        self.manifest
            .features
            .check(robot, task, width)
            .map_err(|problem| MonitorError::Mismatch {
                path: self.path.clone(),
                problem,
            })
    }

    /// The model's outputs for standardised features (the last `history` steps' worth); NaN
    /// or infinity from the model is an error (a rule would never alarm on it).
    pub fn outputs(&self, features: &[f32]) -> Result<Outputs, MonitorError> {
        let outputs = self.raw_outputs(features)?;
        if let Some((name, v)) = outputs.first_non_finite() {
            return Err(MonitorError::BadFile {
                path: self.path.clone(),
                problem: format!("its model gave {v} for the {name}"),
            });
        }
        Ok(outputs)
    }

    /// The model's outputs as they come.
    fn raw_outputs(&self, features: &[f32]) -> Result<Outputs, MonitorError> {
        let failed = |problem: String| MonitorError::BadFile {
            path: self.path.clone(),
            problem,
        };
        match &self.model {
            Model::Mlp(mlp, inputs) => {
                let width = self.manifest.features.width().max(1);
                let read: Vec<f32> = features
                    .chunks(width)
                    .flat_map(|step| inputs.iter().filter_map(|&i| step.get(i).copied()))
                    .collect();
                if read.len() != mlp.inputs() || !features.len().is_multiple_of(width) {
                    return Err(failed(format!(
                        "its MLP takes {} of {width} features per step, given {}",
                        inputs.len(),
                        features.len()
                    )));
                }
                let raw = mlp.forward_one(&read);
                Ok(match self.manifest.kind {
                    MonitorKind::Value => Outputs {
                        value: raw.first().map(|v| f64::from(v.tanh())),
                        ..Outputs::default()
                    },
                    _ => {
                        let probs = softmax(&raw);
                        Outputs {
                            failure_probability: probs.get(2).copied(),
                            ..Outputs::default()
                        }
                    }
                })
            }
            Model::Knn(knn) => Ok(Outputs {
                novelty: Some(knn.novelty(features)),
                ..Outputs::default()
            }),
            Model::Onnx(onnx) => onnx.run(features).map_err(failed),
        }
    }
}

/// Softmax of raw class scores.
pub fn softmax(raw: &[f32]) -> Vec<f64> {
    let max = raw.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let exp: Vec<f64> = raw.iter().map(|&v| f64::from(v - max).exp()).collect();
    let sum: f64 = exp.iter().sum();
    exp.iter().map(|e| e / sum).collect()
}

/// Writes a manifest and its weights: `NAME.monitor.json` at `path`, the weights beside it.
pub fn save(path: &Path, manifest: &Manifest, weights: &Weights) -> Result<(), MonitorError> {
    let io = |what: &Path, e: &dyn std::fmt::Display| MonitorError::BadFile {
        path: what.to_path_buf(),
        problem: format!("cannot write it: {e}"),
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    // The weights first, then the manifest naming their hash: each written whole, and a
    // save cut short between the two leaves a pair that is refused, never one that runs.
    let mut manifest = manifest.clone();
    let written = match (&manifest.model, weights) {
        (ModelFile::Mlp { weights: file, .. }, Weights::Mlp(networks)) => {
            let target = dir.join(file);
            networks.save(&target).map_err(|e| io(&target, &e))?;
            Some(target)
        }
        (ModelFile::Knn { points: file, .. }, Weights::Knn(points)) => {
            let target = dir.join(file);
            save_points(&target, points).map_err(|e| io(&target, &e))?;
            Some(target)
        }
        (ModelFile::Onnx { .. }, Weights::External) => None,
        _ => {
            return Err(MonitorError::BadFile {
                path: path.to_path_buf(),
                problem: "the weights do not match the model the manifest names".into(),
            });
        }
    };
    if let Some(target) = written {
        let bytes = std::fs::read(&target).map_err(|e| io(&target, &e))?;
        manifest.weights_sha256 = Some(sha256_hex(&bytes));
    }
    manifest.write(path)
}

/// The SHA-256 of `bytes`, in hex.
fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Refuses the weights file at `file` if the manifest names another hash for it.
fn check_weights(file: &Path, expected: Option<&str>) -> Result<(), String> {
    let Some(expected) = expected else {
        return Ok(());
    };
    let bytes = tandem_sim::files::read_bytes(file, tandem_sim::files::MAX_MODEL_BYTES)
        .map_err(|e| format!("{}: cannot read it: {e}", file.display()))?;
    if sha256_hex(&bytes) == expected {
        Ok(())
    } else {
        Err(format!(
            "{}: not the weights this manifest was saved with (a save was cut short, or the file was replaced); fit again",
            file.display()
        ))
    }
}

impl Manifest {
    /// Writes the manifest alone (its weights already beside it).
    pub fn write(&self, path: &Path) -> Result<(), MonitorError> {
        let io = |e: &dyn std::fmt::Display| MonitorError::BadFile {
            path: path.to_path_buf(),
            problem: format!("cannot write it: {e}"),
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| io(&e))? + "\n";
        // All or nothing: a full disk or a kill leaves the previous manifest, never half of
        // this one.
        tandem_sim::files::write_atomically(path, text.as_bytes()).map_err(|e| io(&e))
    }
}

/// The weights a fitted monitor saves.
pub enum Weights {
    /// An MLP, or an ensemble of them.
    Mlp(Ensemble),
    /// Nearest neighbours' points.
    Knn(Vec<[f32; KNN_DIMS]>),
    /// Weights kept elsewhere (an ONNX file written by another trainer).
    External,
}
