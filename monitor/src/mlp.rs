//! A small hand-written MLP: inference, AdamW training and safetensors weights laid out as
//! candle's `VarMap` saves them (`layer<i>.weight` `[out, in]`, `layer<i>.bias` `[out]`, f32), so
//! the monitors need no ML framework. Every matrix product of a batch goes through
//! `matrixmultiply::sgemm`.

use std::cell::RefCell;
use std::ops::Range;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

/// Why weights could not be saved or loaded; a problem with a tensor names it.
#[derive(Debug, thiserror::Error)]
pub enum MlpError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The bytes are not a well-formed safetensors file.
    #[error("not a safetensors file: {0}")]
    Format(#[from] safetensors::SafeTensorError),
    /// A tensor the network needs is missing, not f32, of the wrong shape or not finite.
    #[error("tensor {name} {problem}")]
    BadTensor {
        /// The tensor.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An ensemble of no networks was asked for.
    #[error("an ensemble holds at least one network")]
    NoMembers,
    /// The shape asked for needs more weights than the file holds (a manifest's `history`
    /// or `hidden` out of all proportion): refused before anything is allocated.
    #[error("a network of widths {widths:?} needs more weights than the file's {held}")]
    TooLarge {
        /// The layer widths asked for (inputs, hidden..., outputs).
        widths: Vec<usize>,
        /// The f32 values the file can hold.
        held: usize,
    },
}

/// Where one layer's weight (`[out, in]`, row-major) and bias sit in the flat parameters.
#[derive(Clone, Copy, Debug)]
struct Layer {
    inputs: usize,
    outputs: usize,
    weight: usize,
    bias: usize,
}

/// One named tensor of the saved form.
struct Named {
    name: String,
    shape: Vec<usize>,
    range: Range<usize>,
    fan_in: usize,
}

/// A multi-layer perceptron `inputs → hidden… → outputs` with ReLU between layers and none
/// after the last: the value and failure monitors' model.
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: Vec<Layer>,
    /// Every layer's weight then bias, in layer order.
    params: Vec<f32>,
}

thread_local! {
    /// Hidden activations of [`Mlp::forward_one`], reused so one row allocates only its output.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

impl Mlp {
    /// A network of this shape with every parameter zero, to be filled.
    fn zeroed(inputs: usize, hidden: &[usize], outputs: usize) -> Self {
        let widths: Vec<usize> = [&[inputs][..], hidden, &[outputs]].concat();
        let mut layers = Vec::with_capacity(widths.len() - 1);
        let mut at = 0;
        for w in widths.windows(2) {
            let (inputs, outputs) = (w[0], w[1]);
            let weight = at;
            let bias = weight + inputs * outputs;
            at = bias + outputs;
            layers.push(Layer {
                inputs,
                outputs,
                weight,
                bias,
            });
        }
        Self {
            layers,
            params: vec![0.0; at],
        }
    }

    /// A fresh network, every weight and bias uniform in ±1/√fan-in (PyTorch's default),
    /// drawn from `seed` over the tensors in name order: the same seed gives the same network
    /// (and the same one earlier builds, on candle, gave).
    pub fn new(inputs: usize, hidden: &[usize], outputs: usize, seed: u64) -> Self {
        let mut mlp = Self::zeroed(inputs, hidden, outputs);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut tensors = mlp.tensors();
        tensors.sort_by(|a, b| a.name.cmp(&b.name));
        for t in tensors {
            let bound = 1.0 / (t.fan_in.max(1) as f32).sqrt();
            for p in &mut mlp.params[t.range] {
                *p = rng.random_range(-bound..bound);
            }
        }
        mlp
    }

    /// The saved form's tensors, in layer order.
    fn tensors(&self) -> Vec<Named> {
        let mut tensors = Vec::with_capacity(2 * self.layers.len());
        for (i, l) in self.layers.iter().enumerate() {
            tensors.push(Named {
                name: format!("layer{i}.weight"),
                shape: vec![l.outputs, l.inputs],
                range: l.weight..l.bias,
                fan_in: l.inputs,
            });
            tensors.push(Named {
                name: format!("layer{i}.bias"),
                shape: vec![l.outputs],
                range: l.bias..l.bias + l.outputs,
                fan_in: l.inputs,
            });
        }
        tensors
    }

    /// Features a row must have.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs
    }

    /// Values the network gives per row.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }

    /// The hidden layers' widths, as the manifest records them.
    pub fn hidden(&self) -> Vec<usize> {
        self.layers[1..].iter().map(|l| l.inputs).collect()
    }

    /// `out = input · Wᵀ + b` for `rows` rows of one layer, then ReLU if `relu`. One row is a
    /// matrix-vector product, where sgemm's packing (and its allocation) would cost 3× the
    /// product itself.
    fn affine(&self, layer: Layer, input: &[f32], rows: usize, out: &mut [f32], relu: bool) {
        let bias = &self.params[layer.bias..layer.bias + layer.outputs];
        for row in out.chunks_exact_mut(layer.outputs) {
            row.copy_from_slice(bias);
        }
        let weight = &self.params[layer.weight..layer.bias];
        if rows == 1 {
            for (o, w) in out.iter_mut().zip(weight.chunks_exact(layer.inputs)) {
                *o += dot(w, input);
            }
        } else {
            let (a, b) = (Mat::Plain(input), Mat::Transposed(weight));
            gemm(rows, layer.inputs, layer.outputs, a, b, 1.0, out);
        }
        if relu {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }

    /// The raw outputs (before any squashing), `rows × outputs`, of `rows` rows of features.
    ///
    /// # Panics
    /// If `xs` is not `rows × inputs` long.
    pub fn forward(&self, xs: &[f32], rows: usize) -> Vec<f32> {
        assert_eq!(
            xs.len(),
            rows * self.inputs(),
            "forward: xs is not rows × inputs"
        );
        let mut x = Vec::new();
        for (i, &layer) in self.layers.iter().enumerate() {
            let input = if i == 0 { xs } else { &x };
            let mut out = vec![0.0; rows * layer.outputs];
            self.affine(layer, input, rows, &mut out, i + 1 < self.layers.len());
            x = out;
        }
        x
    }

    /// The raw outputs of one row, allocating only the result: what a monitor runs each step.
    ///
    /// # Panics
    /// If `x` is not `inputs` long.
    pub fn forward_one(&self, x: &[f32]) -> Vec<f32> {
        assert_eq!(x.len(), self.inputs(), "forward_one: x is not inputs long");
        let (hidden, last) = self.layers.split_at(self.layers.len() - 1);
        let last = last[0];
        let widest = hidden.iter().map(|l| l.outputs).max().unwrap_or(0);
        SCRATCH.with_borrow_mut(|scratch| {
            scratch.resize(2 * widest, 0.0);
            // Layer i writes into half i % 2 and reads the other one.
            for (i, &layer) in hidden.iter().enumerate() {
                let (even, odd) = scratch.split_at_mut(widest);
                let (to, from) = if i % 2 == 0 { (even, odd) } else { (odd, even) };
                let input = if i == 0 { x } else { &from[..layer.inputs] };
                self.affine(layer, input, 1, &mut to[..layer.outputs], true);
            }
            let input = match hidden.len() {
                0 => x,
                n => &scratch[(n - 1) % 2 * widest..][..last.inputs],
            };
            let mut out = vec![0.0; last.outputs];
            self.affine(last, input, 1, &mut out, false);
            out
        })
    }

    /// The weights as a safetensors file's bytes, exactly as candle's `VarMap::save` writes
    /// them (same serializer, names, shapes and dtype).
    pub fn to_bytes(&self) -> Result<Vec<u8>, MlpError> {
        let tensors = self.tensor_bytes("");
        serialize(&tensors)
    }

    /// The named tensors of the saved form, each name after `prefix`, with their values.
    fn tensor_bytes(&self, prefix: &str) -> Vec<(String, Vec<usize>, Vec<u8>)> {
        self.tensors()
            .into_iter()
            .map(|t| {
                let bytes = le_bytes(&self.params[t.range]);
                (format!("{prefix}{}", t.name), t.shape, bytes)
            })
            .collect()
    }

    /// A network of this shape with the weights in `bytes` (safetensors); refuses a missing
    /// tensor, a wrong shape or dtype, or a non-finite value, naming the tensor. Tensors the
    /// network does not have are ignored, as candle's `VarMap::load` does.
    pub fn from_bytes(
        bytes: &[u8],
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
    ) -> Result<Self, MlpError> {
        let Ensemble { mut members } = Ensemble::from_bytes(bytes, 1, inputs, hidden, outputs)?;
        Ok(members.swap_remove(0))
    }

    /// A network of this shape with the tensors named `prefix` + its own names in `file`.
    fn from_file(
        file: &SafeTensors,
        prefix: &str,
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
    ) -> Result<Self, MlpError> {
        let mut mlp = Self::zeroed(inputs, hidden, outputs);
        for t in mlp.tensors() {
            let name = format!("{prefix}{}", t.name);
            let bad = |problem: String| MlpError::BadTensor {
                name: name.clone(),
                problem,
            };
            let view = file.tensor(&name).map_err(|_| bad("is missing".into()))?;
            if view.dtype() != Dtype::F32 {
                return Err(bad(format!("is {:?}, not F32", view.dtype())));
            }
            if view.shape() != t.shape {
                return Err(bad(format!(
                    "has shape {:?}, not {:?}",
                    view.shape(),
                    t.shape
                )));
            }
            let values = view.data().chunks_exact(4);
            for (p, v) in mlp.params[t.range.clone()].iter_mut().zip(values) {
                *p = f32::from_le_bytes([v[0], v[1], v[2], v[3]]);
                if !p.is_finite() {
                    return Err(bad("holds a value that is not finite".into()));
                }
            }
        }
        Ok(mlp)
    }
}

/// The prefix of member `k`'s tensor names in a file of `count` networks: none for a single
/// network (the names candle's `VarMap` gives it), `member<k>.` in an ensemble.
fn member_prefix(k: usize, count: usize) -> String {
    if count == 1 {
        String::new()
    } else {
        format!("member{k}.")
    }
}

/// The most networks an ensemble file may hold (a policy's or a monitor's manifest naming
/// more is refused).
pub const MAX_MEMBERS: usize = 64;

/// A manifest's number of networks when it names none (every file written before
/// ensembles): one.
pub fn one_member() -> usize {
    1
}

/// Whether a manifest's number of networks is the default one, left out of the file.
pub fn is_one_member(members: &usize) -> bool {
    *members == 1
}

/// The seed member `k` of an ensemble is fitted from: member 0 from the configured seed
/// itself, so a single network is the one earlier builds fitted.
pub fn member_seed(seed: u64, k: usize) -> u64 {
    seed.wrapping_add((k as u64) << 32)
}

/// Several networks of one shape whose outputs are averaged: a fitted policy's (or
/// monitor's) seeds disagree more than its data does, and their mean is steadier than any
/// one of them.
#[derive(Clone, Debug)]
pub struct Ensemble {
    members: Vec<Mlp>,
}

impl Ensemble {
    /// The inputs each member takes.
    pub fn inputs(&self) -> usize {
        self.members[0].inputs()
    }

    /// Writes the networks to `path` ([`Ensemble::to_bytes`]), replacing it whole.
    pub fn save(&self, path: &Path) -> Result<(), MlpError> {
        let io = |source| MlpError::Io {
            path: path.into(),
            source,
        };
        tandem_sim::files::write_atomically(path, &self.to_bytes()?).map_err(io)
    }

    /// The `count` networks of this shape in the file at `path` ([`Ensemble::from_bytes`]).
    pub fn load(
        path: &Path,
        count: usize,
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
    ) -> Result<Self, MlpError> {
        let io = |source| MlpError::Io {
            path: path.into(),
            source,
        };
        let bytes =
            tandem_sim::files::read_bytes(path, tandem_sim::files::MAX_MODEL_BYTES).map_err(io)?;
        Self::from_bytes(&bytes, count, inputs, hidden, outputs)
    }

    /// The ensemble of `members` (at least one, all of one shape).
    ///
    /// # Panics
    /// If `members` is empty or their shapes differ.
    pub fn new(members: Vec<Mlp>) -> Self {
        assert!(!members.is_empty(), "an ensemble has at least one member");
        assert!(
            members
                .iter()
                .all(|m| m.layers.len() == members[0].layers.len()
                    && m.params.len() == members[0].params.len()),
            "an ensemble's members are of one shape"
        );
        Self { members }
    }

    /// Its networks.
    pub fn members(&self) -> &[Mlp] {
        &self.members
    }

    /// The members' mean raw outputs for one row.
    ///
    /// # Panics
    /// If `x` is not `inputs` long.
    pub fn forward_one(&self, x: &[f32]) -> Vec<f32> {
        let mut sum = self.members[0].forward_one(x);
        for member in &self.members[1..] {
            for (s, v) in sum.iter_mut().zip(member.forward_one(x)) {
                *s += v;
            }
        }
        let n = self.members.len() as f32;
        sum.iter_mut().for_each(|s| *s /= n);
        sum
    }

    /// The networks as one safetensors file's bytes: member k's tensors named
    /// `member<k>.layer<i>.weight` and `.bias`, a single network's as [`Mlp::to_bytes`]
    /// names them. One file, so the ensemble is written (and hashed) whole.
    pub fn to_bytes(&self) -> Result<Vec<u8>, MlpError> {
        let count = self.members.len();
        let tensors: Vec<_> = (self.members.iter().enumerate())
            .flat_map(|(k, m)| m.tensor_bytes(&member_prefix(k, count)))
            .collect();
        serialize(&tensors)
    }

    /// The `count` (≥ 1) networks of this shape in `bytes`, as [`Ensemble::to_bytes`] writes
    /// them; refused as [`Mlp::from_bytes`] refuses, naming the tensor, and before anything
    /// is allocated when the shape needs more weights than the file holds.
    pub fn from_bytes(
        bytes: &[u8],
        count: usize,
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
    ) -> Result<Self, MlpError> {
        let file = SafeTensors::deserialize(bytes)?;
        let widths: Vec<usize> = [&[inputs][..], hidden, &[outputs]].concat();
        let held = bytes.len() / 4;
        let needed = widths.windows(2).try_fold(0usize, |sum, w| {
            w[0].checked_mul(w[1])?.checked_add(w[1])?.checked_add(sum)
        });
        if count == 0 {
            return Err(MlpError::NoMembers);
        }
        if needed
            .and_then(|n| n.checked_mul(count))
            .is_none_or(|n| n > held)
        {
            return Err(MlpError::TooLarge { widths, held });
        }
        let members = (0..count)
            .map(|k| Mlp::from_file(&file, &member_prefix(k, count), inputs, hidden, outputs))
            .collect::<Result<_, _>>()?;
        Ok(Self { members })
    }
}

/// Named tensors (name, shape, little-endian f32 bytes) as a safetensors file's bytes.
fn serialize(tensors: &[(String, Vec<usize>, Vec<u8>)]) -> Result<Vec<u8>, MlpError> {
    let mut views = Vec::with_capacity(tensors.len());
    for (name, shape, bytes) in tensors {
        views.push((name, TensorView::new(Dtype::F32, shape.clone(), bytes)?));
    }
    Ok(safetensors::serialize(views, None)?)
}

/// The values as safetensors stores f32 (little-endian, as candle writes them on x86 and ARM).
fn le_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// `a · b`, in eight lanes so the compiler vectorises it.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = a8
        .remainder()
        .iter()
        .zip(b8.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in a8.zip(b8) {
        for i in 0..8 {
            lanes[i] += x[i] * y[i];
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// A row-major matrix operand of [`gemm`], stored as used or as its transpose.
#[derive(Clone, Copy)]
enum Mat<'a> {
    Plain(&'a [f32]),
    Transposed(&'a [f32]),
}

impl<'a> Mat<'a> {
    /// The data and its row and column strides as a `rows × cols` operand.
    fn strided(self, rows: usize, cols: usize) -> (&'a [f32], isize, isize) {
        match self {
            Mat::Plain(s) => (s, cols as isize, 1),
            Mat::Transposed(s) => (s, 1, rows as isize),
        }
    }
}

/// `c (m × n) = a (m × k) · b (k × n) + beta · c`, all row-major, through `sgemm`.
#[rustfmt::skip]
fn gemm(m: usize, k: usize, n: usize, a: Mat, b: Mat, beta: f32, c: &mut [f32]) {
    let (a, rsa, csa) = a.strided(m, k);
    let (b, rsb, csb) = b.strided(k, n);
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n, "gemm: short operand");
    // SAFETY: the assert keeps every index the strides reach inside the three slices, and
    // `c` is borrowed mutably, so it aliases neither `a` nor `b`.
    unsafe {
        matrixmultiply::sgemm(
            m, k, n,
            1.0, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, csb,
            beta, c.as_mut_ptr(), n as isize, 1,
        );
    }
}

/// What a [`Trainer`] minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loss {
    /// Mean squared error of the raw outputs (a plain regression).
    Mse,
    /// Mean squared error of tanh(outputs): the value monitor's returns in [-1, 1].
    TanhMse,
    /// Cross-entropy of softmax(outputs) at the row's class: the failure classifier.
    CrossEntropy,
}

/// A batch's targets: values for [`Loss::Mse`] and [`Loss::TanhMse`], classes for
/// [`Loss::CrossEntropy`].
#[derive(Clone, Copy, Debug)]
pub enum Targets<'a> {
    /// `rows × outputs` values.
    Values(&'a [f32]),
    /// One class index (below `outputs`) per row.
    Classes(&'a [u32]),
}

/// AdamW's settings, with candle-nn 0.11's semantics: decoupled weight decay
/// θ ← θ(1 − lr·wd), then the Adam step with bias correction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamW {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to √v̂ so the step stays finite.
    pub eps: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
}

impl AdamW {
    /// These learning rate and weight decay with candle's betas (0.9, 0.999) and eps (1e-8).
    pub fn new(lr: f64, weight_decay: f64) -> Self {
        let (beta1, beta2, eps) = (0.9, 0.999, 1e-8);
        Self {
            lr,
            beta1,
            beta2,
            eps,
            weight_decay,
        }
    }
}

/// Trains one [`Mlp`] by AdamW: the optimiser's moments and the buffers a step reuses.
pub struct Trainer {
    optimiser: AdamW,
    loss: Loss,
    steps: i32,
    first: Vec<f32>,
    second: Vec<f32>,
    grads: Vec<f32>,
    /// Every layer's output for the batch (after ReLU but for the last).
    outputs: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_below: Vec<f32>,
}

impl Trainer {
    /// A trainer for `mlp` (or any network of its shape) minimising `loss`.
    pub fn new(mlp: &Mlp, optimiser: AdamW, loss: Loss) -> Self {
        let n = mlp.params.len();
        Self {
            optimiser,
            loss,
            steps: 0,
            first: vec![0.0; n],
            second: vec![0.0; n],
            grads: vec![0.0; n],
            outputs: vec![Vec::new(); mlp.layers.len()],
            delta: Vec::new(),
            delta_below: Vec::new(),
        }
    }

    /// Sets the learning rate of the steps that follow (a schedule decaying it as training
    /// goes on ends nearer a minimum than a constant rate's last, noisy step).
    pub fn set_learning_rate(&mut self, lr: f64) {
        self.optimiser.lr = lr;
    }

    /// One AdamW step on a batch of `rows` rows (`xs` is `rows × inputs`); `weights`, if
    /// given, weighs each row's loss (normalised by their sum), e.g. to count a human's
    /// interventions W times. Returns the batch's loss before the step.
    ///
    /// # Panics
    /// If the lengths do not fit the network, `rows` is 0, the weights sum to 0, a class is
    /// not below `outputs`, or the targets are not the kind the loss takes.
    pub fn step(
        &mut self,
        mlp: &mut Mlp,
        xs: &[f32],
        rows: usize,
        targets: Targets,
        weights: Option<&[f32]>,
    ) -> f32 {
        let loss = self.gradients(mlp, xs, rows, targets, weights);
        self.update(mlp);
        loss as f32
    }

    /// The batch's loss, leaving its gradient in `self.grads`.
    fn gradients(
        &mut self,
        mlp: &Mlp,
        xs: &[f32],
        rows: usize,
        targets: Targets,
        weights: Option<&[f32]>,
    ) -> f64 {
        assert_eq!(
            mlp.params.len(),
            self.grads.len(),
            "step: another network's trainer"
        );
        assert!(rows > 0, "step: an empty batch");
        assert_eq!(
            xs.len(),
            rows * mlp.inputs(),
            "step: xs is not rows × inputs"
        );
        let depth = mlp.layers.len();
        for (i, &layer) in mlp.layers.iter().enumerate() {
            let (below, rest) = self.outputs.split_at_mut(i);
            let input = if i == 0 { xs } else { &below[i - 1] };
            rest[0].resize(rows * layer.outputs, 0.0);
            mlp.affine(layer, input, rows, &mut rest[0], i + 1 < depth);
        }
        let out = &self.outputs[depth - 1];
        let loss = loss_and_delta(self.loss, out, rows, targets, weights, &mut self.delta);
        for (i, &layer) in mlp.layers.iter().enumerate().rev() {
            let input = if i == 0 { xs } else { &self.outputs[i - 1] };
            // dL/dW = δᵀ · input, dL/db = Σ_rows δ, and δ below = (δ · W) ⊙ ReLU'.
            let (a, b) = (Mat::Transposed(&self.delta), Mat::Plain(input));
            let grad_w = &mut self.grads[layer.weight..layer.bias];
            gemm(layer.outputs, rows, layer.inputs, a, b, 0.0, grad_w);
            let grad_b = &mut self.grads[layer.bias..layer.bias + layer.outputs];
            grad_b.fill(0.0);
            for row in self.delta.chunks_exact(layer.outputs) {
                grad_b.iter_mut().zip(row).for_each(|(g, d)| *g += d);
            }
            if i > 0 {
                let weight = &mlp.params[layer.weight..layer.bias];
                self.delta_below.resize(rows * layer.inputs, 0.0);
                let (a, b) = (Mat::Plain(&self.delta), Mat::Plain(weight));
                let below = &mut self.delta_below;
                gemm(rows, layer.outputs, layer.inputs, a, b, 0.0, below);
                for (d, &a) in self.delta_below.iter_mut().zip(input) {
                    if a <= 0.0 {
                        *d = 0.0;
                    }
                }
                std::mem::swap(&mut self.delta, &mut self.delta_below);
            }
        }
        loss
    }

    /// AdamW's update from `self.grads`, computed as candle-nn does (in f32).
    fn update(&mut self, mlp: &mut Mlp) {
        self.steps += 1;
        let o = self.optimiser;
        let scale_m = (1.0 / (1.0 - o.beta1.powi(self.steps))) as f32;
        let scale_v = (1.0 / (1.0 - o.beta2.powi(self.steps))) as f32;
        let decay = (1.0 - o.lr * o.weight_decay) as f32;
        let (beta1, beta2) = (o.beta1 as f32, o.beta2 as f32);
        let (rest1, rest2) = ((1.0 - o.beta1) as f32, (1.0 - o.beta2) as f32);
        let (lr, eps) = (o.lr as f32, o.eps as f32);
        let moments = self.first.iter_mut().zip(self.second.iter_mut());
        for ((theta, (m, v)), &g) in mlp.params.iter_mut().zip(moments).zip(&self.grads) {
            *m = *m * beta1 + g * rest1;
            *v = *v * beta2 + g * g * rest2;
            let step = (*m * scale_m) / ((*v * scale_v).sqrt() + eps) * lr;
            *theta = *theta * decay - step;
        }
    }
}

/// The weighted mean loss of `out` (`rows × outputs`), and its gradient by `out` in `delta`.
fn loss_and_delta(
    loss: Loss,
    out: &[f32],
    rows: usize,
    targets: Targets,
    weights: Option<&[f32]>,
    delta: &mut Vec<f32>,
) -> f64 {
    let width = out.len() / rows;
    if let Some(w) = weights {
        assert_eq!(w.len(), rows, "step: not one weight per row");
    }
    let weight = |r: usize| weights.map_or(1.0, |w| w[r]);
    let total: f64 = (0..rows).map(|r| f64::from(weight(r))).sum();
    assert!(total > 0.0, "step: the row weights sum to {total}");
    delta.resize(out.len(), 0.0);
    let mut sum = 0.0;
    match (loss, targets) {
        (Loss::Mse | Loss::TanhMse, Targets::Values(ys)) => {
            assert_eq!(ys.len(), out.len(), "step: targets are not rows × outputs");
            let scale = (2.0 / (total * width as f64)) as f32;
            for (i, ((d, &o), &y)) in delta.iter_mut().zip(out).zip(ys).enumerate() {
                let w = weight(i / width);
                let (p, slope) = match loss {
                    Loss::TanhMse => (o.tanh(), 1.0 - o.tanh() * o.tanh()),
                    _ => (o, 1.0),
                };
                sum += f64::from(w) * f64::from(p - y).powi(2);
                *d = scale * w * (p - y) * slope;
            }
            sum / (total * width as f64)
        }
        (Loss::CrossEntropy, Targets::Classes(classes)) => {
            assert_eq!(classes.len(), rows, "step: not one class per row");
            let rows = out.chunks_exact(width).zip(delta.chunks_exact_mut(width));
            for (r, ((o, d), &class)) in rows.zip(classes).enumerate() {
                let class = class as usize;
                assert!(class < width, "step: class {class} of {width} outputs");
                let max = o.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
                let exps: f64 = o.iter().map(|&v| f64::from(v - max).exp()).sum();
                let log_sum = exps.ln() + f64::from(max);
                let w = f64::from(weight(r));
                sum += w * (log_sum - f64::from(o[class]));
                for (j, (d, &v)) in d.iter_mut().zip(o).enumerate() {
                    let p = (f64::from(v) - log_sum).exp() - f64::from(u8::from(j == class));
                    *d = (w * p / total) as f32;
                }
            }
            sum / total
        }
        (loss, _) => panic!("step: {loss:?} does not take these targets"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::seq::SliceRandom;
    use rand_chacha::ChaCha8Rng;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    fn trainer(mlp: &Mlp, loss: Loss) -> Trainer {
        Trainer::new(mlp, AdamW::new(1e-2, 1e-4), loss)
    }

    /// The outputs computed the plain way from the `[out, in]` layout.
    fn reference(mlp: &Mlp, x: &[f32]) -> Vec<f32> {
        let mut x = x.to_vec();
        for (i, l) in mlp.layers.iter().enumerate() {
            let weights = mlp.params[l.weight..l.bias].chunks(l.inputs);
            let z = weights
                .zip(&mlp.params[l.bias..])
                .map(|(w, b)| b + w.iter().zip(&x).map(|(a, b)| a * b).sum::<f32>());
            let hidden = i + 1 < mlp.layers.len();
            x = z.map(|z| if hidden { z.max(0.0) } else { z }).collect();
        }
        x
    }

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn forward_matches_the_plain_computation() {
        let mlp = Mlp::new(5, &[7, 6], 3, 1);
        assert_eq!(
            (mlp.inputs(), mlp.hidden(), mlp.outputs()),
            (5, vec![7, 6], 3)
        );
        let xs = random(4 * 5, 2);
        for (x, out) in xs.chunks(5).zip(mlp.forward(&xs, 4).chunks(3)) {
            assert!(close(out, &reference(&mlp, x)));
            assert!(close(&mlp.forward_one(x), &reference(&mlp, x)));
        }
        for hidden in [&[][..], &[4], &[4, 3, 5]] {
            let mlp = Mlp::new(2, hidden, 2, 3);
            assert!(close(
                &mlp.forward_one(&[0.5, -1.0]),
                &reference(&mlp, &[0.5, -1.0])
            ));
        }
    }

    #[test]
    fn initialisation_is_seeded_bounded_and_in_name_order() {
        let mlp = Mlp::new(23, &[64, 64], 1, 7);
        assert_eq!(mlp.params, Mlp::new(23, &[64, 64], 1, 7).params);
        assert_ne!(mlp.params, Mlp::new(23, &[64, 64], 1, 8).params);
        for t in mlp.tensors() {
            let bound = 1.0 / (t.fan_in as f32).sqrt();
            assert!(
                mlp.params[t.range].iter().all(|p| p.abs() <= bound),
                "{}",
                t.name
            );
        }
        // "layer0.bias" sorts first, so it takes the first draw.
        let bound = 1.0 / 23f32.sqrt();
        let first: f32 = ChaCha8Rng::seed_from_u64(7).random_range(-bound..bound);
        assert_eq!(mlp.params[mlp.layers[0].bias], first);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let (rows, xs, values) = (6, random(6 * 3, 12), random(6 * 3, 13));
        let classes = [0, 1, 2, 0, 1, 2];
        for loss in [Loss::Mse, Loss::TanhMse, Loss::CrossEntropy] {
            for weights in [None, Some(&[1.0, 3.0, 1.0, 0.5, 2.0, 0.0][..])] {
                let targets = match loss {
                    Loss::CrossEntropy => Targets::Classes(&classes),
                    _ => Targets::Values(&values),
                };
                let mut mlp = Mlp::new(3, &[5, 4], 3, 11);
                let mut trainer = trainer(&mlp, loss);
                trainer.gradients(&mlp, &xs, rows, targets, weights);
                let analytic = trainer.grads.clone();
                let (mut error, mut norm) = (0.0, 0.0);
                for (i, &a) in analytic.iter().enumerate() {
                    let (p, h) = (mlp.params[i], 1e-3);
                    mlp.params[i] = p + h;
                    let up = trainer.gradients(&mlp, &xs, rows, targets, weights);
                    mlp.params[i] = p - h;
                    let down = trainer.gradients(&mlp, &xs, rows, targets, weights);
                    mlp.params[i] = p;
                    let numeric = (up - down) / f64::from((p + h) - (p - h));
                    error += (numeric - f64::from(a)).powi(2);
                    norm += f64::from(a).powi(2);
                }
                let relative = (error / norm).sqrt();
                assert!(
                    relative < 1e-2,
                    "{loss:?} {weights:?}: relative error {relative}"
                );
            }
        }
    }

    #[test]
    fn adamw_first_step_decays_then_moves_by_lr() {
        let mut mlp = Mlp::new(1, &[], 1, 0);
        let before = mlp.params.clone();
        let mut trainer = Trainer::new(&mlp, AdamW::new(0.1, 0.5), Loss::Mse);
        trainer.grads = vec![2.0, -0.5];
        trainer.update(&mut mlp);
        // m̂ = g and v̂ = g², so Adam moves by lr·sign(g), after θ(1 − lr·wd).
        assert!((mlp.params[0] - (before[0] * 0.95 - 0.1)).abs() < 1e-6);
        assert!((mlp.params[1] - (before[1] * 0.95 + 0.1)).abs() < 1e-6);
    }

    #[test]
    fn learns_a_sine() {
        let xs: Vec<f32> = (0..64).map(|i| -3.0 + 6.0 * i as f32 / 63.0).collect();
        let ys: Vec<f32> = xs.iter().map(|x| 0.8 * x.sin()).collect();
        let mut mlp = Mlp::new(1, &[32, 32], 1, 3);
        let mut trainer = trainer(&mlp, Loss::TanhMse);
        let mut step = || trainer.step(&mut mlp, &xs, 64, Targets::Values(&ys), None);
        let first = step();
        let last = (0..800).map(|_| step()).last().unwrap();
        assert!(last < 1e-4 && last < first / 100.0, "loss {first} → {last}");
    }

    #[test]
    fn cross_entropy_separates_three_clusters() {
        let (rows, centres) = (300, [[0.0, 2.0], [-2.0, -1.0], [2.0, -1.0]]);
        let noise = random(2 * rows, 5);
        let xs: Vec<f32> = (0..2 * rows)
            .map(|i| centres[i / 2 % 3][i % 2] + noise[i])
            .collect();
        let classes: Vec<u32> = (0..rows as u32).map(|i| i % 3).collect();
        let mut mlp = Mlp::new(2, &[16], 3, 4);
        let mut trainer = trainer(&mlp, Loss::CrossEntropy);
        for _ in 0..200 {
            trainer.step(&mut mlp, &xs, rows, Targets::Classes(&classes), None);
        }
        let out = mlp.forward(&xs, rows);
        let best = |o: &[f32]| (0..3).fold(0, |b, j| if o[j] > o[b] { j } else { b });
        let right = out
            .chunks(3)
            .zip(&classes)
            .filter(|(o, c)| best(o) == **c as usize);
        assert!(right.count() > rows * 95 / 100);
    }

    #[test]
    fn save_then_load_gives_the_same_outputs() {
        let mlp = Mlp::new(23, &[64, 64], 1, 9);
        let path = std::env::temp_dir().join(format!("mlp-{}.safetensors", std::process::id()));
        Ensemble::new(vec![mlp.clone()]).save(&path).unwrap();
        let back = Ensemble::load(&path, 1, 23, &[64, 64], 1)
            .unwrap()
            .members()[0]
            .clone();
        std::fs::remove_file(&path).unwrap();
        let xs = random(3 * 23, 10);
        assert_eq!(back.params, mlp.params);
        assert_eq!(back.forward(&xs, 3), mlp.forward(&xs, 3));
        // The layout candle's VarMap writes: these names, `[out, in]` weights, F32.
        let bytes = mlp.to_bytes().unwrap();
        let file = SafeTensors::deserialize(&bytes).unwrap();
        let mut names = file.names();
        names.sort();
        let layers = ["layer0", "layer1", "layer2"];
        let expected: Vec<String> = layers
            .iter()
            .flat_map(|l| [format!("{l}.bias"), format!("{l}.weight")])
            .collect();
        assert_eq!(names, expected);
        let first = file.tensor("layer0.weight").unwrap();
        assert_eq!((first.dtype(), first.shape()), (Dtype::F32, &[64, 23][..]));
    }

    type Raw = Vec<(String, Dtype, Vec<usize>, Vec<u8>)>;

    #[test]
    fn an_ensembles_file_holds_every_member_and_its_output_is_their_mean() {
        let members: Vec<Mlp> = (0..3).map(|seed| Mlp::new(3, &[4], 2, seed)).collect();
        let ensemble = Ensemble::new(members.clone());
        let bytes = ensemble.to_bytes().expect("serialised");
        let names: Vec<String> = SafeTensors::deserialize(&bytes)
            .expect("a safetensors file")
            .names()
            .into_iter()
            .map(String::from)
            .collect();
        assert!(
            names.contains(&"member2.layer1.bias".to_string()),
            "{names:?}"
        );
        let read = Ensemble::from_bytes(&bytes, 3, 3, &[4], 2).expect("read back");
        let x = [0.3, -1.2, 0.7];
        let mean: Vec<f32> = (0..2)
            .map(|i| members.iter().map(|m| m.forward_one(&x)[i]).sum::<f32>() / 3.0)
            .collect();
        assert!(
            close(&read.forward_one(&x), &mean),
            "{:?}",
            read.forward_one(&x)
        );
        assert!(!close(&read.forward_one(&x), &members[0].forward_one(&x)));
        // One member is a plain network's file, named as candle names it.
        let single = Ensemble::new(vec![members[0].clone()])
            .to_bytes()
            .expect("one");
        assert_eq!(single, members[0].to_bytes().expect("plain"));
        // A file of fewer members than asked for is refused, naming the tensor it lacks.
        let refused = Ensemble::from_bytes(&single, 2, 3, &[4], 2).expect_err("one member");
        assert!(
            refused
                .to_string()
                .contains("member0.layer0.weight is missing"),
            "{refused}"
        );
        assert!(matches!(
            Ensemble::from_bytes(&bytes, 0, 3, &[4], 2),
            Err(MlpError::NoMembers)
        ));
    }

    #[test]
    fn bad_files_are_refused_naming_the_tensor() {
        let mlp = Mlp::new(3, &[4], 2, 0);
        let good: Raw = mlp
            .tensors()
            .into_iter()
            .map(|t| (t.name, Dtype::F32, t.shape, le_bytes(&mlp.params[t.range])))
            .collect();
        let refusal = |change: &dyn Fn(&mut Raw)| {
            let mut tensors = good.clone();
            change(&mut tensors);
            let views = tensors
                .iter()
                .map(|(n, d, s, b)| (n, TensorView::new(*d, s.clone(), b).unwrap()));
            let bytes = safetensors::serialize(views, None).unwrap();
            Mlp::from_bytes(&bytes, 3, &[4], 2).unwrap_err().to_string()
        };
        let missing = refusal(&|t| t.retain(|x| x.0 != "layer1.bias"));
        assert_eq!(missing, "tensor layer1.bias is missing");
        let transposed = refusal(&|t| t[0].2 = vec![3, 4]);
        assert_eq!(
            transposed,
            "tensor layer0.weight has shape [3, 4], not [4, 3]"
        );
        let f64s = refusal(&|t| (t[2].1, t[2].3) = (Dtype::F64, vec![0; 8 * 8]));
        assert_eq!(f64s, "tensor layer1.weight is F64, not F32");
        let nan = refusal(&|t| t[1].3[4..8].copy_from_slice(&f32::NAN.to_le_bytes()));
        assert_eq!(nan, "tensor layer0.bias holds a value that is not finite");
        let bytes = mlp.to_bytes().unwrap();
        let wider = Mlp::from_bytes(&bytes, 3, &[5], 2).unwrap_err().to_string();
        assert_eq!(wider, "tensor layer0.weight has shape [4, 3], not [5, 3]");
        // A manifest's `hidden` or `history` out of all proportion is refused before any
        // allocation (it aborted the process asking for terabytes), also where the product
        // overflows.
        for (inputs, hidden) in [
            (3, vec![1_000_000_000]),
            (3 * 1_000_000_000, vec![4]),
            (usize::MAX, vec![4]),
        ] {
            assert!(matches!(
                Mlp::from_bytes(&bytes, inputs, &hidden, 2),
                Err(MlpError::TooLarge { .. })
            ));
        }
        for broken in [&bytes[..bytes.len() - 1], &bytes[..5], b"not a file at all"] {
            assert!(matches!(
                Mlp::from_bytes(broken, 3, &[4], 2),
                Err(MlpError::Format(_))
            ));
        }
        let absent = Ensemble::load(Path::new("/nonexistent/x.safetensors"), 1, 3, &[4], 2);
        let absent = absent.unwrap_err().to_string();
        assert!(
            absent.starts_with("/nonexistent/x.safetensors: "),
            "{absent}"
        );
    }

    #[test]
    fn training_is_deterministic() {
        let run = |seed| {
            let mut mlp = Mlp::new(4, &[8, 8], 3, seed);
            let mut trainer = trainer(&mlp, Loss::CrossEntropy);
            let (xs, classes) = (random(10 * 4, 6), [0, 1, 2, 0, 1, 2, 0, 1, 2, 2]);
            for _ in 0..3 {
                trainer.step(&mut mlp, &xs, 10, Targets::Classes(&classes), None);
            }
            mlp.params.iter().map(|p| p.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
    }

    /// The value monitor's default fit (25 epochs over 20,000 rows of 23 features, [64, 64],
    /// batches of 512, gathered as `fit.rs` does) and one row's inference, timed.
    #[test]
    #[ignore = "a benchmark: cargo test --release -- --ignored --nocapture"]
    fn bench_value_fit() {
        let (n, width) = (20_000, 23);
        let xs = random(n * width, 1);
        let ys: Vec<f32> = xs
            .chunks(width)
            .map(|x| 0.9 * (2.0 * x[0] + x[1] * x[2]).tanh())
            .collect();
        let mut mlp = Mlp::new(width, &[64, 64], 1, 0);
        let mut trainer = Trainer::new(&mlp, AdamW::new(3e-3, 1e-4), Loss::TanhMse);
        let (mut rng, mut order) = (ChaCha8Rng::seed_from_u64(0), (0..n).collect::<Vec<_>>());
        let (mut batch, mut batch_ys, mut loss) = (Vec::new(), Vec::new(), 0.0);
        let start = std::time::Instant::now();
        for _ in 0..25 {
            order.shuffle(&mut rng);
            for rows in order.chunks(512) {
                batch.clear();
                batch_ys.clear();
                for &r in rows {
                    batch.extend_from_slice(&xs[r * width..][..width]);
                    batch_ys.push(ys[r]);
                }
                let targets = Targets::Values(&batch_ys);
                loss = trainer.step(&mut mlp, &batch, rows.len(), targets, None);
            }
        }
        let fit = start.elapsed();
        let start = std::time::Instant::now();
        for i in 0..200_000 {
            let x = std::hint::black_box(&xs[i % n * width..][..width]);
            std::hint::black_box(mlp.forward_one(x));
        }
        let one = start.elapsed() / 200_000;
        eprintln!("fit: {fit:?} (last batch loss {loss:.4}); forward_one: {one:?}");
    }
}
