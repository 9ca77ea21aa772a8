//! ONNX models from a researcher's own trainer, run in-process with rten (pure Rust, no
//! downloaded runtime): [`OnnxModel`] runs any graph with one float32 input and float32
//! outputs (a monitor, a policy), and [`Onnx`] reads a monitor's outputs under the contract
//! of `docs/monitor-format.md`.
//!
//! A model is run on a thread pool of one: the models are small (an MLP takes microseconds),
//! and the control loop must not share its core with a pool of workers.

use std::path::Path;
use std::sync::Arc;

use rten::{Dimension, Model, NodeId, RunOptions, ThreadPool};
use rten_tensor::Tensor;
use rten_tensor::prelude::*;

use crate::rules::Outputs;

/// One float32 output of a run: its name, shape and values.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    /// The output's name in the graph.
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub values: Vec<f32>,
}

/// An ONNX graph taking one float32 input of a fixed shape.
pub struct OnnxModel {
    model: Model,
    input: NodeId,
    /// The shape every input has.
    shape: Vec<usize>,
    outputs: Vec<(String, NodeId)>,
    options: RunOptions,
}

impl OnnxModel {
    /// Loads the model at `path` to be run on inputs of `shape`; refused (with the reason)
    /// when it cannot be read, has not exactly one input, or declares an input shape that
    /// `shape` does not fit.
    pub fn load(path: &Path, shape: &[usize]) -> Result<Self, String> {
        let bytes = tandem_sim::files::read_bytes(path, tandem_sim::files::MAX_MODEL_BYTES)
            .map_err(|e| format!("cannot read it: {e}"))?;
        // The parser and the optimiser are third-party code fed an outside file: a panic in
        // them is this file's fault, not a crash.
        let loaded = std::panic::catch_unwind(|| Model::load(bytes))
            .map_err(|_| "the ONNX reader failed on it (it is malformed)".to_string())?;
        let model = loaded.map_err(|e| format!("not an ONNX model rten can read: {e}"))?;
        let &[input] = model.input_ids() else {
            return Err(format!(
                "it has {} inputs; one float32 input is expected",
                model.input_ids().len()
            ));
        };
        if let Some(declared) = model.node_info(input).and_then(|n| n.shape()) {
            let fits = declared.len() == shape.len()
                && declared.iter().zip(shape).all(|(d, &n)| match d {
                    Dimension::Fixed(size) => *size == n,
                    Dimension::Symbolic(_) => true,
                });
            if !fits {
                return Err(format!(
                    "its input has shape {}, which does not take {shape:?} float32 values",
                    describe(&declared)
                ));
            }
        }
        let outputs = model
            .output_ids()
            .iter()
            .map(|&id| {
                let name = model
                    .node_info(id)
                    .and_then(|n| n.name().map(str::to_string))
                    .unwrap_or_default();
                (name, id)
            })
            .collect();
        let options =
            RunOptions::default().with_thread_pool(Some(Arc::new(ThreadPool::with_num_threads(1))));
        Ok(Self {
            model,
            input,
            shape: shape.to_vec(),
            outputs,
            options,
        })
    }

    /// The outputs' names, in the graph's order.
    pub fn output_names(&self) -> impl Iterator<Item = &str> {
        self.outputs.iter().map(|(name, _)| name.as_str())
    }

    /// The shape every input has.
    pub fn input_shape(&self) -> &[usize] {
        &self.shape
    }

    /// Runs the graph on `input` (as many values as the input shape holds); every output
    /// must be float32.
    pub fn run(&self, input: &[f32]) -> Result<Vec<Output>, String> {
        let expected: usize = self.shape.iter().product();
        if input.len() != expected {
            return Err(format!(
                "given {} values for an input of shape {:?}",
                input.len(),
                self.shape
            ));
        }
        let tensor = Tensor::from_data(self.shape.as_slice(), input.to_vec());
        let ids: Vec<NodeId> = self.outputs.iter().map(|&(_, id)| id).collect();
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.model.run(
                vec![(self.input, tensor.into())],
                &ids,
                Some(self.options.clone()),
            )
        }))
        .map_err(|_| "the model failed while running (a panic in rten)".to_string())?;
        let values = run.map_err(|e| e.to_string())?;
        values
            .into_iter()
            .zip(&self.outputs)
            .map(|(value, (name, _))| {
                let tensor: Tensor<f32> = value
                    .try_into()
                    .map_err(|_| format!("output `{name}` is not float32"))?;
                Ok(Output {
                    name: name.clone(),
                    shape: tensor.shape().to_vec(),
                    values: tensor.to_vec(),
                })
            })
            .collect()
    }
}

/// A declared shape, with its symbolic dimensions by name.
fn describe(shape: &[Dimension]) -> String {
    let dims: Vec<String> = shape
        .iter()
        .map(|d| match d {
            Dimension::Fixed(n) => n.to_string(),
            Dimension::Symbolic(name) => name.clone(),
        })
        .collect();
    format!("[{}]", dims.join(", "))
}

/// An external monitor under the documented contract (`docs/monitor-format.md`): one input,
/// float32, `[1, n]` or `[1, history, n]`; outputs named `value`, `probs`, `novelty`.
pub struct Onnx {
    model: OnnxModel,
}

impl Onnx {
    /// Loads an ONNX monitor reading `n` features over `history` steps.
    pub fn load(path: &Path, n: usize, history: usize) -> Result<Self, String> {
        let shape = if history == 1 {
            vec![1, n]
        } else {
            vec![1, history, n]
        };
        let model = match OnnxModel::load(path, &shape) {
            // A one-step model may also take [1, 1, n].
            Err(_) if history == 1 => OnnxModel::load(path, &[1, 1, n])?,
            other => other?,
        };
        if !model
            .output_names()
            .any(|o| matches!(o, "value" | "probs" | "novelty"))
        {
            return Err(format!(
                "none of its outputs ({}) is named value, probs or novelty",
                model.output_names().collect::<Vec<_>>().join(", ")
            ));
        }
        let onnx = Self { model };
        // One run at the training mean (standardised features all zero): a model that
        // cannot run, gives outputs of the wrong width or NaN is refused now, not at the
        // first step of a recording.
        let outputs = onnx
            .run(&vec![0.0; n * history])
            .map_err(|e| format!("it does not run on the monitor's features: {e}"))?;
        if let Some((name, v)) = outputs.first_non_finite() {
            return Err(format!(
                "it gives {v} for `{name}` at the training mean (all features 0)"
            ));
        }
        Ok(onnx)
    }

    /// The model's outputs for one step's features (the last `history` steps, oldest first,
    /// concatenated).
    pub fn run(&self, features: &[f32]) -> Result<Outputs, String> {
        let mut out = Outputs::default();
        for output in self.model.run(features)? {
            let one = || match output.values.as_slice() {
                &[v] => Ok(Some(f64::from(v))),
                values => Err(format!(
                    "`{}` has {} entries, not 1 (one number for the one row)",
                    output.name,
                    values.len()
                )),
            };
            match output.name.as_str() {
                "value" => out.value = one()?,
                "novelty" => out.novelty = one()?,
                "probs" => {
                    if output.values.len() != 3 {
                        return Err(format!(
                            "`probs` has {} entries, not 3 (normal, intervention, failure)",
                            output.values.len()
                        ));
                    }
                    out.failure_probability = Some(f64::from(output.values[2]));
                }
                _ => {}
            }
        }
        Ok(out)
    }
}
