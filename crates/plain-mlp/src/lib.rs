//! # plain-mlp
//!
//! A small, allocation-conscious `f32` multilayer-perceptron forward pass — `Linear` layers with an
//! activation between them (none after the last) — that loads PyTorch-layout safetensors files.
//! No libtorch: this is the fast rollout path for Q-networks trained with `dqn-core`, and the way
//! the shepherding environments run externally trained controllers.
//!
//! ```
//! use plain_mlp::{Activation, Linear, PlainMlp};
//! // y = relu(x·W1ᵀ + b1)·W2ᵀ + b2 with W1 = I (2×2) and W2 = [1, -1]
//! let l1 = Linear::new(2, 2, vec![1.0, 0.0, 0.0, 1.0], vec![0.0, 0.0]).unwrap();
//! let l2 = Linear::new(2, 1, vec![1.0, -1.0], vec![0.5]).unwrap();
//! let mlp = PlainMlp::new(vec![l1, l2], Activation::Relu).unwrap();
//! assert_eq!(mlp.forward(&[3.0, -2.0]).unwrap(), vec![3.5]); // relu(-2) = 0
//! let bytes = mlp.to_safetensors_bytes(&["fc1".into(), "fc2".into()]).unwrap();
//! assert_eq!(PlainMlp::from_safetensors_bytes(&bytes).unwrap(), mlp);
//! ```
#![warn(missing_docs)]

use std::cmp::Ordering;
use std::collections::BTreeMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum MlpError {
    /// A layer's weight or bias length does not match its declared shape.
    #[error("layer {layer}: {what} has {got} values, expected {expected}")]
    LayerSize {
        /// Index of the layer.
        layer: usize,
        /// `weight` or `bias`.
        what: &'static str,
        /// Number of values given.
        got: usize,
        /// Number of values expected.
        expected: usize,
    },
    /// Consecutive layers do not chain (`out_dim` of one is not `in_dim` of the next).
    #[error("layer {layer} takes {in_dim} inputs but the previous layer gives {prev_out}")]
    Chain {
        /// Index of the layer.
        layer: usize,
        /// Its input size.
        in_dim: usize,
        /// The previous layer's output size.
        prev_out: usize,
    },
    /// A network needs at least one layer, and every layer at least one input and output.
    #[error("invalid network: {0}")]
    Invalid(String),
    /// A value in a weight or bias is NaN or infinite.
    #[error("layer {layer}: {what} contains a non-finite value")]
    NonFinite {
        /// Index of the layer.
        layer: usize,
        /// `weight` or `bias`.
        what: &'static str,
    },
    /// The input has the wrong length.
    #[error("input has {got} values, the network takes {expected}")]
    InputSize {
        /// Given length.
        got: usize,
        /// Expected length.
        expected: usize,
    },
    /// A batch's length is not a whole number of input rows.
    #[error("a batch of {got} values is not a whole number of rows of {row} inputs")]
    BatchSize {
        /// Given length.
        got: usize,
        /// The network's input dimension (one row).
        row: usize,
    },
    /// The safetensors content is malformed or not what a Linear stack needs.
    #[error("safetensors: {0}")]
    Format(String),
    /// Reading a file failed.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

/// The nonlinearity applied between layers (never after the last one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Activation {
    /// `max(0, x)` (the paper's networks).
    #[default]
    Relu,
    /// `tanh(x)`.
    Tanh,
}

impl Activation {
    #[inline]
    fn apply(self, v: &mut [f32]) {
        match self {
            Activation::Relu => v.iter_mut().for_each(|x| *x = x.max(0.0)),
            Activation::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
        }
    }
}

/// One affine layer `y = x·Wᵀ + b` in PyTorch layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    /// Number of inputs.
    pub in_dim: usize,
    /// Number of outputs.
    pub out_dim: usize,
    /// Row-major `[out_dim][in_dim]` (PyTorch's `weight`).
    pub weight: Vec<f32>,
    /// `[out_dim]`.
    pub bias: Vec<f32>,
}

impl Linear {
    /// Checks sizes and finiteness.
    pub fn new(
        in_dim: usize,
        out_dim: usize,
        weight: Vec<f32>,
        bias: Vec<f32>,
    ) -> Result<Self, MlpError> {
        let l = Linear {
            in_dim,
            out_dim,
            weight,
            bias,
        };
        l.check(0)?;
        Ok(l)
    }

    fn check(&self, layer: usize) -> Result<(), MlpError> {
        if self.in_dim == 0 || self.out_dim == 0 {
            return Err(MlpError::Invalid(format!(
                "layer {layer} has shape {}x{}",
                self.out_dim, self.in_dim
            )));
        }
        if self.weight.len() != self.in_dim * self.out_dim {
            return Err(MlpError::LayerSize {
                layer,
                what: "weight",
                got: self.weight.len(),
                expected: self.in_dim * self.out_dim,
            });
        }
        if self.bias.len() != self.out_dim {
            return Err(MlpError::LayerSize {
                layer,
                what: "bias",
                got: self.bias.len(),
                expected: self.out_dim,
            });
        }
        if !self.weight.iter().all(|v| v.is_finite()) {
            return Err(MlpError::NonFinite {
                layer,
                what: "weight",
            });
        }
        if !self.bias.iter().all(|v| v.is_finite()) {
            return Err(MlpError::NonFinite {
                layer,
                what: "bias",
            });
        }
        Ok(())
    }
}

/// A feed-forward network of [`Linear`] layers.
///
/// Internally each weight matrix is also kept transposed (`[in][out]`) so the forward pass is a
/// sequence of `axpy`s that the compiler vectorises without reordering any floating-point sum.
#[derive(Debug, Clone)]
pub struct PlainMlp {
    layers: Vec<Linear>,
    transposed: Vec<Vec<f32>>,
    /// Each layer's full blocks of [`PANEL`] outputs, block by block (`[block][in][PANEL]`): the
    /// batched forward's layout, where a tile of inputs of one block is contiguous.
    panels: Vec<Vec<f32>>,
    activation: Activation,
    max_width: usize,
    isa: Isa,
}

/// Outputs per block of the batched forward (8 AVX / 4 AVX-512 registers of accumulators).
const PANEL: usize = 64;

/// `wt` (`[in][out]`, `d` inputs, `n` outputs) re-laid out as the batched forward's panels:
/// the full blocks of [`PANEL`] outputs (`[block][in][PANEL]`), then the last `n % PANEL`
/// outputs as one narrower panel (`[in][tail_width(n)]`), padded with zero weights to a multiple
/// of 8 outputs (their sums are computed and dropped, so every real output keeps its inputs and
/// their order).
fn panels_of(wt: &[f32], d: usize, n: usize) -> Vec<f32> {
    let full = n - n % PANEL;
    let tw = tail_width(n);
    let mut p = Vec::with_capacity(d * (full + tw));
    for c0 in (0..full).step_by(PANEL) {
        for i in 0..d {
            p.extend_from_slice(&wt[i * n + c0..i * n + c0 + PANEL]);
        }
    }
    if tw > 0 {
        for i in 0..d {
            p.extend_from_slice(&wt[i * n + full..i * n + n]);
            p.resize(p.len() + tw - (n - full), 0.0);
        }
    }
    p
}

/// The width of the batched forward's last, narrower panel: `n % PANEL` rounded up to 8.
fn tail_width(n: usize) -> usize {
    (n % PANEL).next_multiple_of(8)
}

impl PartialEq for PlainMlp {
    fn eq(&self, other: &Self) -> bool {
        self.layers == other.layers && self.activation == other.activation
    }
}

/// Reusable buffers for [`PlainMlp::forward_with`], so a rollout loop allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    idx: Vec<u32>,
    val: Vec<f32>,
}

/// Reusable buffers for [`PlainMlp::forward_batch_with`].
#[derive(Debug, Clone, Default)]
pub struct BatchScratch {
    a: Vec<f32>,
    b: Vec<f32>,
    idx: Vec<u32>,
    val: Vec<f32>,
    cnt: Vec<usize>,
}

impl PlainMlp {
    /// Builds a network; layers must chain and hold finite values.
    pub fn new(layers: Vec<Linear>, activation: Activation) -> Result<Self, MlpError> {
        if layers.is_empty() {
            return Err(MlpError::Invalid("no layers".into()));
        }
        for (i, l) in layers.iter().enumerate() {
            l.check(i)?;
            if i > 0 && layers[i - 1].out_dim != l.in_dim {
                return Err(MlpError::Chain {
                    layer: i,
                    in_dim: l.in_dim,
                    prev_out: layers[i - 1].out_dim,
                });
            }
        }
        let transposed = layers
            .iter()
            .map(|l| {
                let mut t = vec![0.0; l.weight.len()];
                for o in 0..l.out_dim {
                    for i in 0..l.in_dim {
                        t[i * l.out_dim + o] = l.weight[o * l.in_dim + i];
                    }
                }
                t
            })
            .collect();
        let panels = layers
            .iter()
            .zip(&transposed)
            .map(|(l, t): (&Linear, &Vec<f32>)| panels_of(t, l.in_dim, l.out_dim))
            .collect();
        let max_width = layers
            .iter()
            .map(|l| l.out_dim.max(l.in_dim))
            .max()
            .unwrap_or(0);
        Ok(PlainMlp {
            layers,
            transposed,
            panels,
            activation,
            max_width,
            isa: Isa::detected(),
        })
    }

    /// A ReLU network of `shape` (`[in, hidden.., out]`) with deterministic pseudo-random weights
    /// and biases, uniform in `±0.5/√fan_in` (PyTorch's default scale), from `seed`: for benchmarks
    /// and tests whose cost depends on the shape, not on trained values. Not a training initialiser.
    ///
    /// ```
    /// let a = plain_mlp::PlainMlp::seeded_uniform(&[6, 128, 64, 25], 7).unwrap();
    /// assert_eq!(a.shape(), vec![6, 128, 64, 25]);
    /// assert_eq!(a, plain_mlp::PlainMlp::seeded_uniform(&[6, 128, 64, 25], 7).unwrap());
    /// ```
    pub fn seeded_uniform(shape: &[usize], seed: u64) -> Result<Self, MlpError> {
        if shape.len() < 2 {
            return Err(MlpError::Invalid(format!(
                "a shape needs an input and an output size, got {shape:?}"
            )));
        }
        let mut next = lcg_uniform(seed);
        let layers = shape
            .windows(2)
            .map(|w| {
                let k = 1.0 / (w[0].max(1) as f32).sqrt();
                Linear::new(
                    w[0],
                    w[1],
                    (0..w[0] * w[1]).map(|_| next() * k).collect(),
                    (0..w[1]).map(|_| next() * k).collect(),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        PlainMlp::new(layers, Activation::Relu)
    }

    /// The network `x ↦ self(scale · x)` on the same shape: the first layer's weights multiplied
    /// by `scale`. A network trained on inputs multiplied by `scale` (normalised inputs) becomes one
    /// that takes the raw inputs. `scale` must be finite and non-zero.
    ///
    /// ```
    /// let net = plain_mlp::PlainMlp::seeded_uniform(&[2, 8, 3], 1).unwrap();
    /// let raw = net.with_input_scale(0.02).unwrap();
    /// let (a, b) = (raw.forward(&[50.0, -25.0]).unwrap(), net.forward(&[1.0, -0.5]).unwrap());
    /// assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5));
    /// assert!(net.with_input_scale(f32::NAN).is_err());
    /// ```
    pub fn with_input_scale(&self, scale: f32) -> Result<Self, MlpError> {
        if !scale.is_finite() || scale == 0.0 {
            return Err(MlpError::Invalid(format!(
                "input scale must be finite and non-zero, got {scale}"
            )));
        }
        let mut layers = self.layers.clone();
        layers[0].weight.iter_mut().for_each(|w| *w *= scale);
        PlainMlp::new(layers, self.activation)
    }

    /// The element-wise mean of the weights and biases of networks of one shape and activation
    /// (a "model soup", Wortsman et al. 2022; stochastic weight averaging when the networks are
    /// checkpoints of one run). Sums in f64. Meaningful for networks fine-tuned from a common
    /// parent, which stay in one basin; for unrelated networks the mean is usually useless.
    ///
    /// ```
    /// use plain_mlp::PlainMlp;
    /// let (a, b) = (PlainMlp::seeded_uniform(&[2, 4, 3], 1).unwrap(), PlainMlp::seeded_uniform(&[2, 4, 3], 2).unwrap());
    /// let m = PlainMlp::average(&[a.clone(), b.clone()]).unwrap();
    /// let (wa, wb, wm) = (&a.layers()[1].weight, &b.layers()[1].weight, &m.layers()[1].weight);
    /// assert!((wm[0] - 0.5 * (wa[0] + wb[0])).abs() < 1e-7);
    /// assert_eq!(PlainMlp::average(&[a.clone()]).unwrap(), a);
    /// assert!(PlainMlp::average(&[]).is_err());
    /// assert!(PlainMlp::average(&[a, PlainMlp::seeded_uniform(&[2, 5, 3], 1).unwrap()]).is_err());
    /// ```
    pub fn average(nets: &[PlainMlp]) -> Result<Self, MlpError> {
        let first = nets
            .first()
            .ok_or_else(|| MlpError::Invalid("average of no networks".into()))?;
        if let Some((i, n)) = nets
            .iter()
            .enumerate()
            .find(|(_, n)| n.shape() != first.shape() || n.activation != first.activation)
        {
            return Err(MlpError::Invalid(format!(
                "network {i} has shape {:?} ({:?}), network 0 {:?} ({:?})",
                n.shape(),
                n.activation,
                first.shape(),
                first.activation
            )));
        }
        let mean = |pick: &dyn Fn(&PlainMlp) -> &[f32]| -> Vec<f32> {
            (0..pick(first).len())
                .map(|k| {
                    let sum: f64 = nets.iter().map(|n| pick(n)[k] as f64).sum();
                    (sum / nets.len() as f64) as f32
                })
                .collect()
        };
        let layers = (0..first.layers.len())
            .map(|l| {
                let f = &first.layers[l];
                Linear::new(
                    f.in_dim,
                    f.out_dim,
                    mean(&|n| &n.layers[l].weight),
                    mean(&|n| &n.layers[l].bias),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        PlainMlp::new(layers, first.activation)
    }

    /// The same network with its forward pass compiled for `isa` (by default the widest this CPU
    /// runs, [`Isa::detected`]). Every variant gives bit-identical outputs; this is for
    /// benchmarks and tests. An instruction set the CPU lacks is an error.
    ///
    /// ```
    /// use plain_mlp::{Isa, PlainMlp};
    /// let net = PlainMlp::seeded_uniform(&[4, 32, 3], 1).unwrap();
    /// let x = [0.5, -1.0, 2.0, 0.0];
    /// for isa in Isa::available() {
    ///     let y = net.clone().with_isa(isa).unwrap().forward(&x).unwrap();
    ///     assert_eq!(y, net.forward(&x).unwrap());
    /// }
    /// ```
    pub fn with_isa(mut self, isa: Isa) -> Result<Self, MlpError> {
        if !Isa::available().contains(&isa) {
            return Err(MlpError::Invalid(format!("this CPU cannot run {isa:?}")));
        }
        self.isa = isa;
        Ok(self)
    }

    /// The instruction set the forward pass uses.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// The layers, in order.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// The activation between layers.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// Number of inputs.
    pub fn input_dim(&self) -> usize {
        self.layers[0].in_dim
    }

    /// Number of outputs.
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim
    }

    /// Layer sizes `[in, hidden.., out]`.
    pub fn shape(&self) -> Vec<usize> {
        let mut s = vec![self.input_dim()];
        s.extend(self.layers.iter().map(|l| l.out_dim));
        s
    }

    /// Forward pass into reusable buffers; returns the output slice.
    pub fn forward_with<'s>(
        &self,
        x: &[f32],
        scratch: &'s mut Scratch,
    ) -> Result<&'s [f32], MlpError> {
        if x.len() != self.input_dim() {
            return Err(MlpError::InputSize {
                got: x.len(),
                expected: self.input_dim(),
            });
        }
        scratch.a.clear();
        scratch.a.extend_from_slice(x);
        scratch.a.reserve(self.max_width);
        let last = self.layers.len() - 1;
        let isa = self.isa;
        for (k, (l, wt)) in self.layers.iter().zip(&self.transposed).enumerate() {
            scratch.b.clear();
            scratch.b.extend_from_slice(&l.bias);
            let out = &mut scratch.b[..];
            affine_accumulate(out, &scratch.a, wt, isa, &mut scratch.idx, &mut scratch.val);
            if k != last {
                self.activation.apply(out);
            }
            std::mem::swap(&mut scratch.a, &mut scratch.b);
        }
        Ok(&scratch.a[..])
    }

    /// Forward pass (allocates its buffers).
    pub fn forward(&self, x: &[f32]) -> Result<Vec<f32>, MlpError> {
        let mut s = Scratch::default();
        self.forward_with(x, &mut s).map(|y| y.to_vec())
    }

    /// Index of the largest output (the first one on ties), using reusable buffers.
    pub fn argmax_with(&self, x: &[f32], scratch: &mut Scratch) -> Result<usize, MlpError> {
        self.forward_with(x, scratch).map(argmax)
    }

    /// Index of the largest output (the first one on ties).
    pub fn argmax(&self, x: &[f32]) -> Result<usize, MlpError> {
        self.argmax_with(x, &mut Scratch::default())
    }

    /// Forward pass of many inputs at once: `xs` holds `rows` inputs back to back
    /// (`rows · input_dim` values), the result `rows · output_dim` outputs in the same order.
    /// **Bit for bit what [`forward_with`](Self::forward_with) gives each row** (every output is
    /// summed over the same inputs in the same order, separate multiplies and adds, the same
    /// zero-skipping), only faster: each block of a layer's outputs is computed for every row
    /// before the next block, so that block's weights are read from cache once per batch instead
    /// of the whole matrix streaming through the cache once per row (the shipped selection
    /// networks' 512 KiB middle layer does not fit a 512 KiB L2 beside everything else).
    ///
    /// ```
    /// use plain_mlp::{BatchScratch, PlainMlp, Scratch};
    /// let net = PlainMlp::seeded_uniform(&[3, 96, 2], 5).unwrap();
    /// let xs = [0.5, -1.0, 2.0, 0.0, 0.0, 0.0, 9.0, 3.0, -7.0];
    /// let ys = net.forward_batch_with(&xs, &mut BatchScratch::default()).unwrap().to_vec();
    /// for (x, y) in xs.chunks(3).zip(ys.chunks(2)) {
    ///     assert_eq!(net.forward_with(x, &mut Scratch::default()).unwrap(), y);
    /// }
    /// ```
    pub fn forward_batch_with<'s>(
        &self,
        xs: &[f32],
        scratch: &'s mut BatchScratch,
    ) -> Result<&'s [f32], MlpError> {
        let d = self.input_dim();
        if !xs.len().is_multiple_of(d) {
            return Err(MlpError::BatchSize {
                got: xs.len(),
                row: d,
            });
        }
        let rows = xs.len() / d;
        let mut a = std::mem::take(&mut scratch.a);
        let mut b = std::mem::take(&mut scratch.b);
        a.clear();
        a.extend_from_slice(xs);
        let last = self.layers.len() - 1;
        for (k, (l, panel)) in self.layers.iter().zip(&self.panels).enumerate() {
            b.clear();
            for _ in 0..rows {
                b.extend_from_slice(&l.bias);
            }
            affine_accumulate_rows(&mut b, &a, panel, l.in_dim, l.out_dim, self.isa, scratch);
            if k != last {
                self.activation.apply(&mut b);
            }
            std::mem::swap(&mut a, &mut b);
        }
        scratch.a = a;
        scratch.b = b;
        Ok(&scratch.a[..])
    }

    /// The index of the largest output of each row of `xs` (the first one on ties) into `out`
    /// (one per row), as [`argmax_with`](Self::argmax_with) gives them row by row, computed with
    /// [`forward_batch_with`](Self::forward_batch_with).
    ///
    /// ```
    /// use plain_mlp::{BatchScratch, PlainMlp};
    /// let net = PlainMlp::seeded_uniform(&[2, 16, 4], 1).unwrap();
    /// let xs = [1.0, 2.0, -3.0, 0.5];
    /// let mut best = [0; 2];
    /// net.argmax_batch_with(&xs, &mut best, &mut BatchScratch::default()).unwrap();
    /// assert_eq!(best, [net.argmax(&xs[..2]).unwrap(), net.argmax(&xs[2..]).unwrap()]);
    /// ```
    pub fn argmax_batch_with(
        &self,
        xs: &[f32],
        out: &mut [usize],
        scratch: &mut BatchScratch,
    ) -> Result<(), MlpError> {
        let d = self.input_dim();
        if xs.len() != out.len() * d {
            return Err(MlpError::InputSize {
                got: xs.len(),
                expected: out.len() * d,
            });
        }
        let ys = self.forward_batch_with(xs, scratch)?;
        for (o, y) in out.iter_mut().zip(ys.chunks_exact(self.output_dim())) {
            *o = argmax(y);
        }
        Ok(())
    }

    /// Loads a Linear stack from safetensors bytes.
    ///
    /// Tensors are grouped by prefix (`<prefix>.weight` `[out, in]`, `<prefix>.bias` `[out]`, F32),
    /// and layers ordered by a natural sort of the prefixes, so both `net.0, net.2, net.4`
    /// (PyTorch `nn.Sequential`) and `fc1, fc2, fc3` load in the right order. ReLU between layers.
    pub fn from_safetensors_bytes(bytes: &[u8]) -> Result<Self, MlpError> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| MlpError::Format(format!("not a valid safetensors network ({e})")))?;
        let mut groups: BTreeMap<String, (Option<Tensor>, Option<Tensor>)> = BTreeMap::new();
        for (name, view) in st.tensors() {
            let (prefix, kind) = name.rsplit_once('.').ok_or_else(|| {
                MlpError::Format(format!("tensor '{name}' is not <layer>.weight/bias"))
            })?;
            if view.dtype() != Dtype::F32 {
                return Err(MlpError::Format(format!(
                    "tensor '{name}' has dtype {:?}, expected F32",
                    view.dtype()
                )));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            let entry = groups.entry(prefix.to_string()).or_default();
            let value = Some((view.shape().to_vec(), data));
            match kind {
                "weight" => entry.0 = value,
                "bias" => entry.1 = value,
                _ => {
                    return Err(MlpError::Format(format!(
                        "tensor '{name}' is neither a weight nor a bias"
                    )));
                }
            }
        }
        let mut prefixes: Vec<String> = groups.keys().cloned().collect();
        prefixes.sort_by(|a, b| natural_cmp(a, b));
        let mut layers = Vec::with_capacity(prefixes.len());
        for p in prefixes {
            let (w, b) = groups.remove(&p).unwrap_or_default();
            let (ws, wd) =
                w.ok_or_else(|| MlpError::Format(format!("layer '{p}' has no weight")))?;
            let (bs, bd) = b.ok_or_else(|| MlpError::Format(format!("layer '{p}' has no bias")))?;
            if ws.len() != 2 || bs.len() != 1 || bs[0] != ws[0] {
                return Err(MlpError::Format(format!(
                    "layer '{p}': weight shape {ws:?} and bias shape {bs:?} are not [out, in] and [out]"
                )));
            }
            layers.push(Linear {
                in_dim: ws[1],
                out_dim: ws[0],
                weight: wd,
                bias: bd,
            });
        }
        PlainMlp::new(layers, Activation::Relu)
    }

    /// Loads a Linear stack from a safetensors file (see [`PlainMlp::from_safetensors_bytes`]);
    /// a malformed file's error names it.
    ///
    /// ```
    /// let dir = std::env::temp_dir().join(format!("plain-mlp-doc-{}", std::process::id()));
    /// std::fs::create_dir_all(&dir).unwrap();
    /// let text = dir.join("notes.txt");
    /// std::fs::write(&text, "not a network").unwrap();
    /// let e = plain_mlp::PlainMlp::from_safetensors_file(&text).unwrap_err().to_string();
    /// assert!(e.contains("notes.txt") && e.contains("not a valid safetensors network"), "{e}");
    /// std::fs::remove_dir_all(&dir).ok();
    /// ```
    pub fn from_safetensors_file(path: impl AsRef<Path>) -> Result<Self, MlpError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| MlpError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_safetensors_bytes(&bytes).map_err(|e| match e {
            MlpError::Format(m) => MlpError::Format(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Serialises to safetensors with the given layer names (`<name>.weight`, `<name>.bias`).
    /// Names must sort naturally in layer order so that loading gives the same network back.
    pub fn to_safetensors_bytes(&self, layer_names: &[String]) -> Result<Vec<u8>, MlpError> {
        if layer_names.len() != self.layers.len() {
            return Err(MlpError::Invalid(format!(
                "{} layer names for {} layers",
                layer_names.len(),
                self.layers.len()
            )));
        }
        let mut sorted = layer_names.to_vec();
        sorted.sort_by(|a, b| natural_cmp(a, b));
        if sorted != layer_names {
            return Err(MlpError::Invalid(
                "layer names must be distinct and in natural sort order".into(),
            ));
        }
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .layers
            .iter()
            .zip(layer_names)
            .flat_map(|(l, n)| {
                [
                    (
                        format!("{n}.weight"),
                        vec![l.out_dim, l.in_dim],
                        le_bytes(&l.weight),
                    ),
                    (format!("{n}.bias"), vec![l.out_dim], le_bytes(&l.bias)),
                ]
            })
            .collect();
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = bytes
            .iter()
            .map(|(n, s, d)| {
                safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), d)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| MlpError::Format(e.to_string()))
            })
            .collect::<Result<_, _>>()?;
        safetensors::serialize(views, None).map_err(|e| MlpError::Format(e.to_string()))
    }
}

/// Shape and values of one loaded tensor.
type Tensor = (Vec<usize>, Vec<f32>);

/// The instruction set the layer kernel is compiled for, chosen once per process from what the
/// CPU has. Every variant performs the same multiplies and adds in the same order (no FMA, no
/// reassociation), so all give bit-identical results; only the vector width differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Plain Rust, whatever the target's baseline vectorises to (SSE2 on x86-64).
    Portable,
    /// AVX: 8 lanes.
    Avx,
    /// AVX-512F: 16 lanes.
    Avx512,
}

impl Isa {
    /// The widest variant this CPU runs (checked once; [`Isa::Portable`] off x86-64).
    /// `PLAIN_MLP_ISA=portable|avx|avx512` caps it (for benchmarks and tests); a value the CPU
    /// cannot run, or an unknown one, is ignored.
    pub fn detected() -> Isa {
        use std::sync::OnceLock;
        static ISA: OnceLock<Isa> = OnceLock::new();
        *ISA.get_or_init(|| {
            let best = Isa::available().last().copied().unwrap_or(Isa::Portable);
            match std::env::var("PLAIN_MLP_ISA").as_deref() {
                Ok("portable") => Isa::Portable,
                Ok("avx") if best != Isa::Portable => Isa::Avx,
                _ => best,
            }
        })
    }

    /// Every variant this CPU can run, narrowest first (always starts with [`Isa::Portable`]).
    pub fn available() -> Vec<Isa> {
        #[allow(unused_mut)]
        let mut v = vec![Isa::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx") {
                v.push(Isa::Avx);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                v.push(Isa::Avx512);
            }
        }
        v
    }
}

/// Writes the indices and values of the non-zero entries of `x` (NaN counts as non-zero) into
/// the front of `idx`/`val` and returns how many there are, without a data-dependent branch:
/// ReLU zeroes about half of a hidden layer in no predictable pattern, and a branch per input
/// costs more than the multiply-add it saves. The buffers grow to `x.len()` if shorter.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
#[inline]
fn compact_nonzero(x: &[f32], idx: &mut Vec<u32>, val: &mut Vec<f32>, isa: Isa) -> usize {
    if idx.len() < x.len() {
        idx.resize(x.len(), 0);
        val.resize(x.len(), 0.0);
    }
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512 {
        // SAFETY: `Isa::Avx512` comes only from `Isa::available`, which found AVX-512F; the
        // buffers hold at least `x.len()` values.
        return unsafe { compact_nonzero_avx512(x, idx, val) };
    }
    let _ = isa;
    compact_nonzero_portable(x, &mut idx[..x.len()], &mut val[..x.len()], 0, 0)
}

/// The scalar compaction of `x` into `idx`/`val` from position `k`, numbering inputs from
/// `base`; returns the new count.
#[inline(always)]
fn compact_nonzero_portable(
    x: &[f32],
    idx: &mut [u32],
    val: &mut [f32],
    base: u32,
    mut k: usize,
) -> usize {
    for (i, &xi) in x.iter().enumerate() {
        idx[k] = base + i as u32;
        val[k] = xi;
        k += (xi != 0.0) as usize;
    }
    k
}

/// The compaction with AVX-512F compress-stores, 16 inputs at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn compact_nonzero_avx512(x: &[f32], idx: &mut [u32], val: &mut [f32]) -> usize {
    use std::arch::x86_64::*;
    debug_assert!(idx.len() >= x.len() && val.len() >= x.len());
    let chunks = x.len() / 16;
    let mut k = 0usize;
    let mut lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let step = _mm512_set1_epi32(16);
    let zero = _mm512_setzero_ps();
    for c in 0..chunks {
        // SAFETY: `c * 16 + 16 <= x.len()`; the stores write `count_ones(mask)` values at
        // `k`, and `k + count_ones(mask) <= c * 16 + 16 <= x.len() <= idx.len(), val.len()`.
        unsafe {
            let v = _mm512_loadu_ps(x.as_ptr().add(c * 16));
            // Not-equal, unordered: true for NaN, as `xi != 0.0` is.
            let mask = _mm512_cmp_ps_mask::<_CMP_NEQ_UQ>(v, zero);
            _mm512_mask_compressstoreu_ps(val.as_mut_ptr().add(k), mask, v);
            _mm512_mask_compressstoreu_epi32(idx.as_mut_ptr().add(k).cast(), mask, lanes);
            k += mask.count_ones() as usize;
        }
        lanes = _mm512_add_epi32(lanes, step);
    }
    let done = chunks * 16;
    compact_nonzero_portable(&x[done..], idx, val, done as u32, k)
}

/// `out[o] += Σ_k val[k]·wt[idx[k]][o]` over the non-zero inputs `(idx, val)` in increasing
/// index order, for every `o` (so the result does not depend on the vector width). Skipping the
/// zero inputs changes at most the sign of an exact zero, never a comparison.
///
/// Outputs are processed in blocks of `B` held in registers across the whole input loop, so
/// each weight is loaded once and each output once.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
#[inline(always)]
fn affine_nonzero<const B: usize>(out: &mut [f32], idx: &[u32], val: &[f32], wt: &[f32]) {
    let n = out.len();
    let full = n - n % B;
    for c0 in (0..full).step_by(B) {
        let mut acc = [0.0f32; B];
        acc.copy_from_slice(&out[c0..c0 + B]);
        for (&i, &xi) in idx.iter().zip(val) {
            let r = i as usize * n + c0;
            let row = &wt[r..r + B];
            for (a, &w) in acc.iter_mut().zip(row) {
                *a += xi * w;
            }
        }
        out[c0..c0 + B].copy_from_slice(&acc);
    }
    if full < n {
        let tail = &mut out[full..];
        for (&i, &xi) in idx.iter().zip(val) {
            let r = i as usize * n;
            let row = &wt[r + full..r + n];
            for (o, &w) in tail.iter_mut().zip(row) {
                *o += xi * w;
            }
        }
    }
}

/// `out[o] += Σ_i x[i]·wt[i][o]` in index order for every `o`, skipping exact zeros with a
/// branch per input and block (the kernel for CPUs without AVX-512: on the shipped networks'
/// activations it measured faster there than compacting the inputs first, see
/// docs/PERFORMANCE.md).
#[inline(always)]
fn affine_branching(out: &mut [f32], x: &[f32], wt: &[f32]) {
    const B: usize = 64;
    let n = out.len();
    let full = n - n % B;
    for c0 in (0..full).step_by(B) {
        let mut acc = [0.0f32; B];
        acc.copy_from_slice(&out[c0..c0 + B]);
        for (i, &xi) in x.iter().enumerate() {
            if xi == 0.0 {
                continue;
            }
            let row = &wt[i * n + c0..i * n + c0 + B];
            for (a, &w) in acc.iter_mut().zip(row) {
                *a += xi * w;
            }
        }
        out[c0..c0 + B].copy_from_slice(&acc);
    }
    if full < n {
        let tail = &mut out[full..];
        for (i, &xi) in x.iter().enumerate() {
            if xi == 0.0 {
                continue;
            }
            let row = &wt[i * n + full..(i + 1) * n];
            for (o, &w) in tail.iter_mut().zip(row) {
                *o += xi * w;
            }
        }
    }
}

/// [`affine_branching`] compiled for AVX (8 lanes, blocks of 64 outputs in 8 registers). No
/// FMA: a separate multiply and add round exactly as the portable path does.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn affine_branching_avx(out: &mut [f32], x: &[f32], wt: &[f32]) {
    affine_branching(out, x, wt)
}

/// The loop compiled for AVX-512F (16 lanes, blocks of 256 outputs in 16 of its 32 registers). No FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn affine_nonzero_avx512(out: &mut [f32], idx: &[u32], val: &[f32], wt: &[f32]) {
    affine_nonzero::<256>(out, idx, val, wt)
}

/// `out += x·wt` (`wt` is `[in][out]`), summing each output over the inputs in index order and
/// skipping exact zeros; `idx`/`val` are scratch for the non-zero inputs.
#[inline]
fn affine_accumulate(
    out: &mut [f32],
    x: &[f32],
    wt: &[f32],
    isa: Isa,
    idx: &mut Vec<u32>,
    val: &mut Vec<f32>,
) {
    debug_assert_eq!(wt.len(), x.len() * out.len());
    match isa {
        // SAFETY: `Isa::Avx`/`Isa::Avx512` come only from `Isa::available`, which found the
        // feature on this CPU.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            let k = compact_nonzero(x, idx, val, isa);
            unsafe { affine_nonzero_avx512(out, &idx[..k], &val[..k], wt) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx => unsafe { affine_branching_avx(out, x, wt) },
        _ => {
            let _ = (idx, val);
            affine_branching(out, x, wt)
        }
    }
}

/// `out[r][o] += Σ_i x[r][i]·wt[i][o]` for every row `r` (`x` is `rows × d`, `out`
/// `rows × n`, `panel` is [`panels_of`]`(wt)`), each output summed over the row's non-zero
/// inputs in index order, as [`affine_accumulate`] does one row: only the loops are reordered
/// (block of outputs outside, rows inside), so each block's weights stay in cache across the
/// rows. Each row's non-zero inputs and their values are listed once first (`idx`, `val`; `cnt`
/// where each tile starts): a branch per input would mispredict here, where consecutive passes
/// see different rows.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn affine_rows<const SSE: bool>(
    out: &mut [f32],
    x: &[f32],
    panel: &[f32],
    d: usize,
    n: usize,
    idx: &mut Vec<u32>,
    val: &mut Vec<f32>,
    cnt: &mut Vec<usize>,
) {
    const B: usize = PANEL;
    let rows = x.len() / d;
    if idx.len() < rows * d {
        idx.resize(rows * d, 0);
    }
    // Tiles of KT inputs of one block (16 KiB of contiguous panel for KT = 64) stay in L1
    // while every row passes through them; each row's accumulators are reloaded per tile, and
    // the tiles go in input order, so each output still sums its inputs in index order.
    // The rows' lists of non-zero inputs lie back to back in `idx` (and their values in
    // `val`): at a row stride of `d` (a power of two for the shipped networks) every row's
    // list of one tile would fall on the same few L1 sets and evict the tile.
    // `cnt[r · tiles + t]`: where row r's non-zero inputs of tile t begin in `idx` (the last
    // entry, `cnt[rows · tiles]`, is where the lists end).
    const KT: usize = 64;
    let tiles = d.div_ceil(KT);
    cnt.clear();
    let mut k = 0;
    for xr in x.chunks_exact(d) {
        for (t, xt) in xr.chunks(KT).enumerate() {
            cnt.push(k);
            #[cfg(target_arch = "x86_64")]
            if SSE {
                // SAFETY: `SSE` is set only by the AVX and AVX-512 callers, whose CPUs have
                // SSSE3; `k` is at most `r · d + t · KT` for row r and `idx` has `rows · d`
                // slots, so `k + xt.len()` fit.
                k = unsafe { compact_tile_sse(xt, (t * KT) as u32, idx, k) };
                continue;
            }
            k = compact_indices(xt, (t * KT) as u32, idx, k);
        }
    }
    cnt.push(k);
    val.clear();
    for (r, xr) in x.chunks_exact(d).enumerate() {
        let (lo, hi) = (cnt[r * tiles], cnt[(r + 1) * tiles]);
        val.extend(idx[lo..hi].iter().map(|&i| xr[i as usize]));
    }
    let full = n - n % B;
    for (b, c0) in (0..full).step_by(B).enumerate() {
        let pb = &panel[b * d * B..(b + 1) * d * B];
        for t in 0..tiles {
            for (r, or) in out.chunks_exact_mut(n).enumerate() {
                let (lo, hi) = (cnt[r * tiles + t], cnt[r * tiles + t + 1]);
                if hi > lo {
                    let acc: &mut [f32; B] = (&mut or[c0..c0 + B]).try_into().unwrap();
                    accumulate_panel(acc, &idx[lo..hi], &val[lo..hi], pb);
                }
            }
        }
    }
    // The last `n − full` outputs: a panel of 8·k outputs, all of a row's inputs in one pass
    // (it is at most `d · 56` weights, which stay in cache without tiling).
    let tw = tail_width(n);
    if tw == 0 {
        return;
    }
    let pt = &panel[full * d..];
    for (r, or) in out.chunks_exact_mut(n).enumerate() {
        let (lo, hi) = (cnt[r * tiles], cnt[(r + 1) * tiles]);
        let (ir, vr, o) = (&idx[lo..hi], &val[lo..hi], &mut or[full..]);
        match tw {
            8 => accumulate_tail::<8>(o, ir, vr, pt),
            16 => accumulate_tail::<16>(o, ir, vr, pt),
            24 => accumulate_tail::<24>(o, ir, vr, pt),
            32 => accumulate_tail::<32>(o, ir, vr, pt),
            40 => accumulate_tail::<40>(o, ir, vr, pt),
            48 => accumulate_tail::<48>(o, ir, vr, pt),
            56 => accumulate_tail::<56>(o, ir, vr, pt),
            _ => accumulate_tail::<64>(o, ir, vr, pt),
        }
    }
}

/// `acc[o] += Σ_k val[k] · panel[idx[k]][o]` over the listed inputs in order (`panel` is
/// `[in][W]`), with the `W` accumulators held in registers across the inputs.
#[inline(always)]
fn accumulate_panel<const W: usize>(acc: &mut [f32; W], idx: &[u32], val: &[f32], panel: &[f32]) {
    let mut a = *acc;
    for (&i, &xi) in idx.iter().zip(val) {
        let i = i as usize;
        for (a, &w) in a.iter_mut().zip(&panel[i * W..i * W + W]) {
            *a += xi * w;
        }
    }
    *acc = a;
}

/// [`accumulate_panel`] into the `out.len() <= W` real outputs of a padded tail panel.
#[inline(always)]
fn accumulate_tail<const W: usize>(out: &mut [f32], idx: &[u32], val: &[f32], panel: &[f32]) {
    let mut acc = [0.0f32; W];
    acc[..out.len()].copy_from_slice(out);
    accumulate_panel(&mut acc, idx, val, panel);
    out.copy_from_slice(&acc[..out.len()]);
}

/// `SHUFFLE[m]`: the `pshufb` control that packs the 32-bit lanes whose bits are set in the
/// 4-bit mask `m` to the front, in lane order.
#[cfg(target_arch = "x86_64")]
const SHUFFLE: [[u8; 16]; 16] = {
    let mut t = [[0x80u8; 16]; 16];
    let mut m = 0;
    while m < 16 {
        let (mut lane, mut out) = (0, 0);
        while lane < 4 {
            if m & (1 << lane) != 0 {
                let mut b = 0;
                while b < 4 {
                    t[m][out * 4 + b] = (lane * 4 + b) as u8;
                    b += 1;
                }
                out += 1;
            }
            lane += 1;
        }
        m += 1;
    }
    t
};

/// Appends to `ir` from position `k` the indices `first + i` of the non-zero entries of `xt`
/// (NaN counts as non-zero, as `xi != 0.0` does), four at a time without a branch, and returns
/// the new count: the scalar loop's result.
///
/// # Safety
/// The CPU must have SSSE3, and `ir` must have room for `k + xt.len()` values (true when `ir`
/// is a row's `d` slots and `k` counts the row's inputs before `xt`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
unsafe fn compact_tile_sse(xt: &[f32], first: u32, ir: &mut [u32], mut k: usize) -> usize {
    use std::arch::x86_64::*;
    debug_assert!(ir.len() >= k + xt.len());
    let quads = xt.len() / 4;
    let f = first as i32;
    let mut lanes = _mm_setr_epi32(f, f + 1, f + 2, f + 3);
    let four = _mm_set1_epi32(4);
    let zero = _mm_setzero_ps();
    for q in 0..quads {
        // SAFETY: `4q + 4 <= xt.len()`; the store writes 4 values at `k <= k0 + 4q`, within
        // the `k0 + xt.len()` slots the caller guarantees.
        unsafe {
            let v = _mm_loadu_ps(xt.as_ptr().add(4 * q));
            let m = _mm_movemask_ps(_mm_cmpneq_ps(v, zero)) as usize;
            let control = _mm_loadu_si128(SHUFFLE[m].as_ptr().cast());
            let packed = _mm_shuffle_epi8(lanes, control);
            _mm_storeu_si128(ir.as_mut_ptr().add(k).cast(), packed);
            k += m.count_ones() as usize;
        }
        lanes = _mm_add_epi32(lanes, four);
    }
    compact_indices(&xt[4 * quads..], first + 4 * quads as u32, ir, k)
}

/// The scalar loop [`compact_tile_sse`] reproduces: appends to `ir` from position `k` the
/// indices `first + i` of the non-zero entries of `xt` (NaN counts as non-zero), without a
/// data-dependent branch, and returns the new count. `ir` needs room for `k + xt.len()`.
#[inline(always)]
fn compact_indices(xt: &[f32], first: u32, ir: &mut [u32], mut k: usize) -> usize {
    for (i, &xi) in xt.iter().enumerate() {
        ir[k] = first + i as u32;
        k += (xi != 0.0) as usize;
    }
    k
}

/// The batched layer for `isa` (blocks of 64 outputs: 8 AVX registers, 4 AVX-512 ones; no FMA).
#[inline]
#[allow(clippy::too_many_arguments)]
fn affine_accumulate_rows(
    out: &mut [f32],
    x: &[f32],
    panel: &[f32],
    d: usize,
    n: usize,
    isa: Isa,
    s: &mut BatchScratch,
) {
    debug_assert_eq!(panel.len(), d * (n - n % PANEL + tail_width(n)));
    debug_assert_eq!(x.len() / d * n, out.len());
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx")]
        #[allow(clippy::too_many_arguments)]
        unsafe fn avx(
            out: &mut [f32],
            x: &[f32],
            panel: &[f32],
            d: usize,
            n: usize,
            s: &mut BatchScratch,
        ) {
            affine_rows::<true>(out, x, panel, d, n, &mut s.idx, &mut s.val, &mut s.cnt)
        }
        #[target_feature(enable = "avx512f")]
        #[allow(clippy::too_many_arguments)]
        unsafe fn avx512(
            out: &mut [f32],
            x: &[f32],
            panel: &[f32],
            d: usize,
            n: usize,
            s: &mut BatchScratch,
        ) {
            affine_rows::<true>(out, x, panel, d, n, &mut s.idx, &mut s.val, &mut s.cnt)
        }
        match isa {
            // SAFETY: `Isa::Avx`/`Isa::Avx512` come only from `Isa::available`, which found
            // the feature on this CPU.
            Isa::Avx512 => return unsafe { avx512(out, x, panel, d, n, s) },
            Isa::Avx => return unsafe { avx(out, x, panel, d, n, s) },
            Isa::Portable => {}
        }
    }
    let _ = isa;
    affine_rows::<false>(out, x, panel, d, n, &mut s.idx, &mut s.val, &mut s.cnt)
}

/// A 64-bit LCG yielding f32 uniform in [−0.5, 0.5): the deterministic stream behind
/// [`PlainMlp::seeded_uniform`], for benchmark and test inputs (not a statistical RNG).
///
/// ```
/// let (mut a, mut b) = (plain_mlp::lcg_uniform(3), plain_mlp::lcg_uniform(3));
/// let x = a();
/// assert!((-0.5..0.5).contains(&x));
/// assert_eq!(x, b());
/// ```
pub fn lcg_uniform(seed: u64) -> impl FnMut() -> f32 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
    }
}

fn le_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Index of the first maximum of `v` (0 for an empty slice). NaN never wins.
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] || v[best].is_nan() && !x.is_nan() {
            best = i;
        }
    }
    best
}

/// Compares strings with digit runs taken as numbers ("net.2" < "net.10").
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a.as_bytes(), b.as_bytes());
    loop {
        match (a.first(), b.first()) {
            (None, None) => return Ordering::Equal,
            (None, _) => return Ordering::Less,
            (_, None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let na = a.iter().take_while(|c| c.is_ascii_digit()).count();
                let nb = b.iter().take_while(|c| c.is_ascii_digit()).count();
                let (da, db) = (&a[..na], &b[..nb]);
                let ta = da.iter().skip_while(|&&c| c == b'0').collect::<Vec<_>>();
                let tb = db.iter().skip_while(|&&c| c == b'0').collect::<Vec<_>>();
                let ord = ta.len().cmp(&tb.len()).then_with(|| ta.cmp(&tb));
                if ord != Ordering::Equal {
                    return ord;
                }
                a = &a[na..];
                b = &b[nb..];
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(y);
                }
                a = &a[1..];
                b = &b[1..];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[allow(clippy::needless_range_loop)] // the literal formula, as a reference
    fn naive(mlp: &PlainMlp, x: &[f32]) -> Vec<f32> {
        let mut h = x.to_vec();
        for (k, l) in mlp.layers().iter().enumerate() {
            let mut y = l.bias.clone();
            for o in 0..l.out_dim {
                for i in 0..l.in_dim {
                    y[o] += l.weight[o * l.in_dim + i] * h[i];
                }
            }
            if k + 1 != mlp.layers().len() {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            h = y;
        }
        h
    }

    fn lcg_net(shape: &[usize], seed: u64) -> PlainMlp {
        let mut next = lcg_uniform(seed);
        let layers = shape
            .windows(2)
            .map(|w| {
                Linear::new(
                    w[0],
                    w[1],
                    (0..w[0] * w[1]).map(|_| next()).collect(),
                    (0..w[1]).map(|_| next()).collect(),
                )
                .unwrap()
            })
            .collect();
        PlainMlp::new(layers, Activation::Relu).unwrap()
    }

    #[test]
    fn natural_order() {
        let mut v = vec!["net.10", "net.2", "net.0", "fc2", "fc1"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["fc1", "fc2", "net.0", "net.2", "net.10"]);
    }

    #[test]
    fn matches_naive_forward_and_roundtrips() {
        let mlp = lcg_net(&[6, 128, 64, 25], 7);
        assert_eq!(mlp.shape(), vec![6, 128, 64, 25]);
        let x = [1.0, -2.0, 0.3, 0.1, 4.0, -5.0];
        let (a, b) = (mlp.forward(&x).unwrap(), naive(&mlp, &x));
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "{p} vs {q}");
        }
        let names: Vec<String> = ["net.0", "net.2", "net.4"].map(String::from).to_vec();
        let bytes = mlp.to_safetensors_bytes(&names).unwrap();
        let back = PlainMlp::from_safetensors_bytes(&bytes).unwrap();
        assert_eq!(back, mlp);
        assert_eq!(back.forward(&x).unwrap(), a);
    }

    #[test]
    fn errors_not_panics() {
        assert!(matches!(
            PlainMlp::new(vec![], Activation::Relu),
            Err(MlpError::Invalid(_))
        ));
        assert!(matches!(
            Linear::new(2, 2, vec![0.0; 3], vec![0.0; 2]),
            Err(MlpError::LayerSize { what: "weight", .. })
        ));
        assert!(matches!(
            Linear::new(1, 1, vec![f32::NAN], vec![0.0]),
            Err(MlpError::NonFinite { .. })
        ));
        let a = Linear::new(2, 3, vec![0.0; 6], vec![0.0; 3]).unwrap();
        let b = Linear::new(2, 1, vec![0.0; 2], vec![0.0]).unwrap();
        assert!(matches!(
            PlainMlp::new(vec![a, b], Activation::Relu),
            Err(MlpError::Chain { layer: 1, .. })
        ));
        let mlp = lcg_net(&[3, 4, 2], 1);
        assert!(matches!(
            mlp.forward(&[1.0]),
            Err(MlpError::InputSize {
                got: 1,
                expected: 3
            })
        ));
        assert!(matches!(
            mlp.forward_batch_with(&[1.0; 7], &mut BatchScratch::default()),
            Err(MlpError::BatchSize { got: 7, row: 3 })
        ));
        assert!(PlainMlp::from_safetensors_bytes(b"not a file").is_err());
        assert!(PlainMlp::from_safetensors_file("/nonexistent/x.safetensors").is_err());
    }

    #[test]
    fn argmax_first_on_ties_and_skips_nan() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0]), 1);
        assert_eq!(argmax(&[f32::NAN, 0.0, -1.0]), 1);
    }

    /// The in-order sum the kernels must reproduce exactly, zeros included (no skipping).
    fn in_order(out: &[f32], x: &[f32], wt: &[f32]) -> Vec<f32> {
        let n = out.len();
        let mut y = out.to_vec();
        for (i, &xi) in x.iter().enumerate() {
            for o in 0..n {
                y[o] += xi * wt[i * n + o];
            }
        }
        y
    }

    proptest::proptest! {
        /// Portable, AVX and AVX-512 kernels (and the zero-skipping) give bit-identical sums, for widths
        /// that are and are not multiples of the vector width, with ReLU-like zeros in the input.
        #[test]
        fn kernels_bit_identical(
            x in proptest::collection::vec(proptest::prop_oneof![proptest::strategy::Just(0.0f32), -50.0f32..50.0], 1..100),
            n in 1usize..300,
            seed in 0u64..1000,
        ) {
            let mut next = lcg_uniform(seed);
            let wt: Vec<f32> = (0..x.len() * n).map(|_| next()).collect();
            let bias: Vec<f32> = (0..n).map(|_| next()).collect();
            let want = in_order(&bias, &x, &wt);
            let (mut idx, mut val) = (Vec::new(), Vec::new());
            for isa in Isa::available() {
                let mut out = bias.clone();
                affine_accumulate(&mut out, &x, &wt, isa, &mut idx, &mut val);
                let a: Vec<u32> = out.iter().map(|v| (v + 0.0).to_bits()).collect();
                let b: Vec<u32> = want.iter().map(|v| (v + 0.0).to_bits()).collect();
                proptest::prop_assert_eq!(a, b);
            }
        }

        /// Both compactions (AVX-512 compress-stores and the scalar loop) list the same non-zero
        /// inputs (NaN included) in index order, into buffers longer or shorter than the input.
        #[test]
        fn compactions_agree(
            x in proptest::collection::vec(proptest::prop_oneof![proptest::strategy::Just(0.0f32), proptest::strategy::Just(-0.0f32), proptest::strategy::Just(f32::NAN), -5.0f32..5.0], 0..90),
            spare in 0usize..40,
        ) {
            let want: Vec<(u32, u32)> = x.iter().enumerate().filter(|(_, v)| **v != 0.0).map(|(i, v)| (i as u32, v.to_bits())).collect();
            for isa in Isa::available() {
                let (mut idx, mut val) = (vec![7; spare], vec![1.0; spare]);
                let k = compact_nonzero(&x, &mut idx, &mut val, isa);
                let got: Vec<(u32, u32)> = idx[..k].iter().zip(&val[..k]).map(|(&i, v)| (i, v.to_bits())).collect();
                proptest::prop_assert_eq!(&got, &want, "{:?}", isa);
            }
        }

        /// The batched layer gives every row exactly the one-row kernel's sums (same bits, same
        /// signs of zero), for widths and input counts on and off the block and tile sizes,
        /// any number of rows, ReLU-like zeros of both signs, with every ISA.
        #[test]
        fn batched_rows_bit_identical(
            d in 1usize..200,
            n in 1usize..300,
            rows in 0usize..9,
            zeros in 0.0f64..1.0,
            seed in 0u64..1000,
        ) {
            let mut next = lcg_uniform(seed);
            let wt: Vec<f32> = (0..d * n).map(|_| next()).collect();
            let bias: Vec<f32> = (0..n).map(|_| next()).collect();
            let x: Vec<f32> = (0..rows * d)
                .map(|_| if f64::from(next()) + 0.5 < zeros { if next() < 0.0 { -0.0 } else { 0.0 } } else { next() * 100.0 })
                .collect();
            let (mut idx, mut val) = (Vec::new(), Vec::new());
            for isa in Isa::available() {
                let mut out: Vec<f32> = (0..rows).flat_map(|_| bias.iter().copied()).collect();
                affine_accumulate_rows(&mut out, &x, &panels_of(&wt, d, n), d, n, isa, &mut BatchScratch::default());
                for (r, xr) in x.chunks_exact(d).enumerate() {
                    let mut want = bias.clone();
                    affine_accumulate(&mut want, xr, &wt, isa, &mut idx, &mut val);
                    let a: Vec<u32> = out[r * n..(r + 1) * n].iter().map(|v| v.to_bits()).collect();
                    let b: Vec<u32> = want.iter().map(|v| v.to_bits()).collect();
                    proptest::prop_assert_eq!(a, b, "{:?}, row {}", isa, r);
                }
            }
        }

        /// Whole networks: `forward_batch_with` and `argmax_batch_with` equal the row-by-row
        /// forward, for every ISA.
        #[test]
        fn forward_batch_equals_rows(seed in 0u64..1000, rows in 1usize..40) {
            let mlp = lcg_net(&[7, 150, 70, 5], seed);
            let mut next = lcg_uniform(seed + 1);
            let xs: Vec<f32> = (0..rows * 7).map(|_| next() * 60.0).collect();
            for isa in Isa::available() {
                let m = mlp.clone().with_isa(isa).unwrap();
                let mut bs = BatchScratch::default();
                let ys = m.forward_batch_with(&xs, &mut bs).unwrap().to_vec();
                let mut best = vec![0; rows];
                m.argmax_batch_with(&xs, &mut best, &mut bs).unwrap();
                for (r, x) in xs.chunks_exact(7).enumerate() {
                    let y = m.forward(x).unwrap();
                    let a: Vec<u32> = y.iter().map(|v| v.to_bits()).collect();
                    let b: Vec<u32> = ys[r * 5..(r + 1) * 5].iter().map(|v| v.to_bits()).collect();
                    proptest::prop_assert_eq!(a, b);
                    proptest::prop_assert_eq!(best[r], argmax(&y));
                }
            }
        }

        #[test]
        fn forward_equals_naive(seed in 0u64..1000, x in proptest::collection::vec(-50.0f32..50.0, 5)) {
            let mlp = lcg_net(&[5, 16, 8, 3], seed);
            let a = mlp.forward(&x).unwrap();
            let b = naive(&mlp, &x);
            for (p, q) in a.iter().zip(&b) {
                proptest::prop_assert!((p - q).abs() <= 1e-4 * (1.0 + q.abs()));
            }
        }
    }
}
