//! The built-in models behind a monitor: small MLPs fitted here (candle) and nearest
//! neighbours to known-good states (kiddo). External models are [`crate::onnx`].

use std::path::Path;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Linear, VarBuilder, VarMap};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// Dimensions of the nearest-neighbour space: the task-space features, zero-padded.
pub const KNN_DIMS: usize = 24;

/// A small MLP: `inputs → hidden → hidden → outputs`, ReLU between.
pub struct Mlp {
    layers: Vec<Linear>,
    /// The variables, for training and saving.
    pub vars: VarMap,
}

impl Mlp {
    /// A freshly initialised MLP.
    pub fn new(inputs: usize, hidden: &[usize], outputs: usize) -> candle_core::Result<Self> {
        let vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
        let mut sizes = vec![inputs];
        sizes.extend(hidden);
        sizes.push(outputs);
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, w)| candle_nn::linear(w[0], w[1], vb.pp(format!("layer{i}"))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Self { layers, vars })
    }

    /// Sets every weight and bias from `seed`, uniformly in ±1/√fan-in (PyTorch's default
    /// for linear layers): candle's own initialisation draws from an unseeded generator, and
    /// a fit must come out the same every time it is run on the same data.
    pub fn reseed(&self, seed: u64) -> candle_core::Result<()> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let data = self
            .vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("the MLP's variables are poisoned".into()))?;
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        for name in names {
            let var = &data[name];
            let dims = var.dims().to_vec();
            // A weight is (out, in); a bias (out) of a layer whose weight is named alike.
            let fan_in = if dims.len() == 2 {
                dims[1]
            } else {
                let weight = name.replace(".bias", ".weight");
                data.get(&weight)
                    .map_or(1, |w| w.dims().get(1).copied().unwrap_or(1))
            };
            let bound = 1.0 / (fan_in as f32).sqrt();
            let values: Vec<f32> = (0..var.elem_count())
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            var.set(&Tensor::from_vec(values, dims, &Device::Cpu)?)?;
        }
        Ok(())
    }

    /// An MLP of this shape with the weights saved at `path` (safetensors).
    pub fn load(
        path: &Path,
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
    ) -> candle_core::Result<Self> {
        let mut mlp = Self::new(inputs, hidden, outputs)?;
        mlp.vars.load(path)?;
        Ok(mlp)
    }

    /// The raw outputs (before any squashing) for a batch of rows.
    pub fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let mut x = xs.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(&x)?;
            if i + 1 < self.layers.len() {
                x = x.relu()?;
            }
        }
        Ok(x)
    }

    /// The raw outputs for one row.
    pub fn forward_one(&self, features: &[f32]) -> candle_core::Result<Vec<f32>> {
        let x = Tensor::from_slice(features, (1, features.len()), &Device::Cpu)?;
        self.forward(&x)?.squeeze(0)?.to_vec1()
    }
}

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
