//! The built-in nearest-neighbour model behind a novelty monitor: distances to known-good
//! states (kiddo), its points saved as one safetensors tensor. The MLPs are [`crate::mlp`],
//! external models [`crate::onnx`].

use std::path::Path;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

/// Dimensions of the nearest-neighbour space: the task-space features, zero-padded.
pub const KNN_DIMS: usize = 24;

/// The task-space point of a feature vector, zero-padded to [`KNN_DIMS`].
pub fn knn_point(features: &[f32], dims: &[usize]) -> [f32; KNN_DIMS] {
    let mut point = [0.0; KNN_DIMS];
    for (slot, &i) in point.iter_mut().zip(dims) {
        *slot = features.get(i).copied().unwrap_or(0.0);
    }
    point
}

/// Nearest-neighbour novelty: the distance from a state to the nearest known-good one.
pub struct Knn {
    tree: ImmutableKdTree<f32, KNN_DIMS>,
    /// The known-good points.
    pub points: Vec<[f32; KNN_DIMS]>,
    /// Which features make up a point.
    pub dims: Vec<usize>,
}

impl Knn {
    /// An index over `points` (taken from features through `dims`).
    pub fn new(points: Vec<[f32; KNN_DIMS]>, dims: Vec<usize>) -> Option<Self> {
        let tree = ImmutableKdTree::new_from_slice(&points).ok()?;
        Some(Self { tree, points, dims })
    }

    /// The Euclidean distance to the nearest known-good point.
    pub fn novelty(&self, features: &[f32]) -> f64 {
        let point = knn_point(features, &self.dims);
        let nearest = self
            .tree
            .query(&point)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        f64::from(nearest.distance).sqrt()
    }
}

/// The name of the points' tensor in a nearest-neighbour file.
const POINTS: &str = "points";

/// Writes `points` as a safetensors file holding one f32 tensor `points`, `[n, KNN_DIMS]`.
pub fn save_points(path: &Path, points: &[[f32; KNN_DIMS]]) -> Result<(), String> {
    let bytes: Vec<u8> = points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let view = TensorView::new(Dtype::F32, vec![points.len(), KNN_DIMS], &bytes)
        .map_err(|e| e.to_string())?;
    let data = safetensors::serialize([(POINTS, view)], None).map_err(|e| e.to_string())?;
    tandem_sim::files::write_atomically(path, &data).map_err(|e| format!("cannot write it: {e}"))
}

/// Reads the points [`save_points`] wrote; refuses another shape, dtype or a value that is
/// not finite.
pub fn load_points(path: &Path) -> Result<Vec<[f32; KNN_DIMS]>, String> {
    let bytes = tandem_sim::files::read_bytes(path, tandem_sim::files::MAX_MODEL_BYTES)
        .map_err(|e| format!("cannot read it: {e}"))?;
    let file =
        SafeTensors::deserialize(&bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
    let view = file
        .tensor(POINTS)
        .map_err(|_| format!("no `{POINTS}` tensor"))?;
    if view.dtype() != Dtype::F32 {
        return Err(format!("`{POINTS}` is {:?}, not F32", view.dtype()));
    }
    match view.shape() {
        [_, KNN_DIMS] => {}
        shape => {
            return Err(format!(
                "`{POINTS}` has shape {shape:?}, not [n, {KNN_DIMS}]"
            ));
        }
    }
    let values: Vec<f32> = view
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if values.iter().any(|v| !v.is_finite()) {
        return Err(format!("`{POINTS}` holds a value that is not finite"));
    }
    Ok(values
        .chunks_exact(KNN_DIMS)
        .map(|row| {
            let mut point = [0.0; KNN_DIMS];
            point.copy_from_slice(row);
            point
        })
        .collect())
}
