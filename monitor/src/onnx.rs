//! External monitors: an ONNX model from a researcher's own trainer, run with tract (pure
//! Rust: no downloaded runtime), under the contract of `docs/monitor-format.md`.

use std::path::Path;

use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

use crate::rules::Outputs;

/// An external ONNX model under the documented contract (`docs/monitor-format.md`): one
/// input, float32, `[1, n]` or `[1, history, n]`; outputs named `value`, `probs`, `novelty`.
pub struct Onnx {
    plan: Arc<TypedRunnableModel>,
    /// The input's shape.
    shape: Vec<usize>,
    /// For each output position: `value`, `probs` or `novelty` (other names are ignored).
    outputs: Vec<String>,
}

impl Onnx {
    /// Loads an ONNX model reading `n` features over `history` steps; errors are tract's.
    pub fn load(path: &Path, n: usize, history: usize) -> Result<Self, String> {
        let model = tract_onnx::onnx()
            .model_for_path(path)
            .map_err(|e| format!("not a model tract can read: {e}"))?;
        let rank = model
            .input_fact(0)
            .ok()
            .and_then(|f| f.shape.rank().concretize())
            .map(|r| r as usize)
            .unwrap_or(2);
        let shape = if rank == 3 {
            vec![1, history, n]
        } else if history == 1 {
            vec![1, n]
        } else {
            return Err(format!(
                "its input has rank {rank}, but a history of {history} steps needs [batch, history, features]"
            ));
        };
        let typed = model
            .with_input_fact(0, InferenceFact::dt_shape(f32::datum_type(), &shape))
            .and_then(|m| m.into_optimized())
            .map_err(|e| format!("its input does not take {shape:?} float32 features: {e}"))?;
        let outputs = typed
            .output_outlets()
            .map_err(|e| e.to_string())?
            .iter()
            .map(|&o| {
                typed
                    .outlet_label(o)
                    .map(str::to_string)
                    .unwrap_or_else(|| typed.node(o.node).name.clone())
            })
            .collect::<Vec<_>>();
        if !outputs
            .iter()
            .any(|o| matches!(o.as_str(), "value" | "probs" | "novelty"))
        {
            return Err(format!(
                "none of its outputs ({}) is named value, probs or novelty",
                outputs.join(", ")
            ));
        }
        let plan = typed.into_runnable().map_err(|e| e.to_string())?;
        Ok(Self {
            plan,
            shape,
            outputs,
        })
    }

    /// The model's outputs for one step's features (the last `history` steps, oldest first,
    /// concatenated).
    pub fn run(&self, features: &[f32]) -> Result<Outputs, String> {
        let input = Tensor::from_shape(&self.shape, features).map_err(|e| e.to_string())?;
        let results = self
            .plan
            .run(tvec!(input.into_tensor().into()))
            .map_err(|e| e.to_string())?;
        let mut out = Outputs::default();
        for (name, value) in self.outputs.iter().zip(results.iter()) {
            let view = value
                .to_plain_array_view::<f32>()
                .map_err(|e| e.to_string())?;
            let values: Vec<f64> = view.iter().map(|&v| f64::from(v)).collect();
            match name.as_str() {
                "value" => out.value = values.first().copied(),
                "novelty" => out.novelty = values.first().copied(),
                "probs" => {
                    if values.len() != 3 {
                        return Err(format!(
                            "`probs` has {} entries, not 3 (normal, intervention, failure)",
                            values.len()
                        ));
                    }
                    out.failure_probability = Some(values[2]);
                }
                _ => {}
            }
        }
        Ok(out)
    }
}
