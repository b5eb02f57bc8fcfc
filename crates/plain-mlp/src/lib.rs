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
    activation: Activation,
    max_width: usize,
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
        let max_width = layers
            .iter()
            .map(|l| l.out_dim.max(l.in_dim))
            .max()
            .unwrap_or(0);
        Ok(PlainMlp {
            layers,
            transposed,
            activation,
            max_width,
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
        let avx = has_avx();
        for (k, (l, wt)) in self.layers.iter().zip(&self.transposed).enumerate() {
            scratch.b.clear();
            scratch.b.extend_from_slice(&l.bias);
            let out = &mut scratch.b[..];
            affine_accumulate(out, &scratch.a, wt, avx);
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

/// `out[o] += Σ_i x[i]·wt[i][o]`, summing over `i` in order for every `o` (so the result does not
/// depend on the vector width), skipping inputs that are exactly zero (ReLU makes about half of
/// them so; skipping changes at most the sign of an exact zero, never a comparison).
///
/// Outputs are processed in blocks of [`BLOCK`] held in registers across the whole input loop,
/// so each weight is loaded once and each output once.
#[inline(always)]
fn affine_accumulate_portable(out: &mut [f32], x: &[f32], wt: &[f32]) {
    let n = out.len();
    let full = n - n % BLOCK;
    for c0 in (0..full).step_by(BLOCK) {
        let mut acc = [0.0f32; BLOCK];
        acc.copy_from_slice(&out[c0..c0 + BLOCK]);
        for (i, &xi) in x.iter().enumerate() {
            if xi == 0.0 {
                continue;
            }
            let row = &wt[i * n + c0..i * n + c0 + BLOCK];
            for (a, &w) in acc.iter_mut().zip(row) {
                *a += xi * w;
            }
        }
        out[c0..c0 + BLOCK].copy_from_slice(&acc);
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

/// Outputs per register block (8 AVX registers).
const BLOCK: usize = 64;

/// The same loop compiled for AVX (8 lanes). No FMA: a separate multiply and add round exactly
/// as the portable path does, so results are bit-identical with and without AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn affine_accumulate_avx(out: &mut [f32], x: &[f32], wt: &[f32]) {
    affine_accumulate_portable(out, x, wt)
}

#[inline]
fn affine_accumulate(out: &mut [f32], x: &[f32], wt: &[f32], avx: bool) {
    debug_assert_eq!(wt.len(), x.len() * out.len());
    #[cfg(target_arch = "x86_64")]
    if avx {
        // SAFETY: `avx` is true only when `has_avx()` found the feature on this CPU.
        return unsafe { affine_accumulate_avx(out, x, wt) };
    }
    let _ = avx;
    affine_accumulate_portable(out, x, wt)
}

/// Whether this CPU has AVX (checked once; always `false` off x86-64).
fn has_avx() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static AVX: OnceLock<bool> = OnceLock::new();
        *AVX.get_or_init(|| std::arch::is_x86_feature_detected!("avx"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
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
        /// AVX and portable kernels (and the zero-skipping) give bit-identical sums, for widths
        /// that are and are not multiples of the vector width, with ReLU-like zeros in the input.
        #[test]
        fn kernels_bit_identical(
            x in proptest::collection::vec(proptest::prop_oneof![proptest::strategy::Just(0.0f32), -50.0f32..50.0], 1..40),
            n in 1usize..70,
            seed in 0u64..1000,
        ) {
            let mut next = lcg_uniform(seed);
            let wt: Vec<f32> = (0..x.len() * n).map(|_| next()).collect();
            let bias: Vec<f32> = (0..n).map(|_| next()).collect();
            let want = in_order(&bias, &x, &wt);
            for avx in [false, true] {
                let mut out = bias.clone();
                affine_accumulate(&mut out, &x, &wt, avx && has_avx());
                let a: Vec<u32> = out.iter().map(|v| (v + 0.0).to_bits()).collect();
                let b: Vec<u32> = want.iter().map(|v| (v + 0.0).to_bits()).collect();
                proptest::prop_assert_eq!(a, b);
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
