//! The Q-network: an MLP whose parameters live in one flat tensor.
//!
//! All weights and biases of a network are views into a single contiguous f32 tensor
//! (`net.0.weight`, `net.0.bias`, `net.2.weight`, ... in that order), and the online network
//! has a matching flat gradient buffer. The training step needs no autograd graph: the
//! forward pass keeps each layer's input, and a hand-written backward pass writes every
//! weight gradient with one GEMM straight into its slice of the gradient buffer. The
//! optimiser, gradient clipping and target updates are then single passes over one buffer
//! instead of one libtorch call per parameter tensor. Training runs in feature-major layout
//! (`[features, batch]`), so every GEMM uses the weights in their natural `[out, in]` layout.
//!
//! The views are registered in a [`tch::nn::VarStore`] under PyTorch `nn.Sequential` names
//! (`net.0.weight`, `net.0.bias`, `net.2.weight`, ...: Linear layers at even indices, the
//! activations in between at odd ones), so `var_store().save("x.safetensors")` writes the same
//! tensor names as `torch.save(model.state_dict())` of
//! `nn.Sequential(Linear, ReLU, Linear, ...)` stored in an attribute `net`.

use std::collections::HashMap;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor, nn};

use crate::fork_join::{AssertSend, Helper};
use crate::{ActivationKind, DqnError};

/// Tensors by name: `name → (shape, f32 values)`.
pub(crate) type TensorMap = HashMap<String, (Vec<usize>, Vec<f32>)>;
/// One named tensor: `(name, shape, f32 values)`.
pub(crate) type NamedTensor = (String, Vec<usize>, Vec<f32>);

/// The values of a contiguous f32 CPU tensor.
///
/// # Safety
/// `t` must be a defined, contiguous CPU tensor of kind `Float`, and no mutable slice of its
/// data may be alive while the returned one is.
pub(crate) unsafe fn cpu_slice(t: &Tensor) -> &[f32] {
    // SAFETY: as the caller promises; `numel` elements of f32 start at `data_ptr`.
    unsafe { std::slice::from_raw_parts(t.data_ptr() as *const f32, t.numel()) }
}

/// The values of a contiguous f32 CPU tensor, writable.
///
/// # Safety
/// As [`cpu_slice`], and no other slice of the tensor's data may be alive while the returned
/// one is.
pub(crate) unsafe fn cpu_slice_mut(t: &mut Tensor) -> &mut [f32] {
    // SAFETY: as the caller promises.
    unsafe { std::slice::from_raw_parts_mut(t.data_ptr() as *mut f32, t.numel()) }
}

/// The error of asking a frozen (target) network for what only a trainable one has.
fn frozen(what: &str) -> DqnError {
    DqnError::Torch(tch::TchError::Torch(format!("{what} on a frozen network")))
}

/// Name of the parameter tensors of Linear layer `layer` (0-based), PyTorch style.
pub(crate) fn layer_prefix(layer: usize) -> String {
    format!("net.{}", 2 * layer)
}

/// An MLP on libtorch with flat parameter storage.
#[derive(Debug)]
pub(crate) struct QNet {
    /// `[in, hidden.., out]`.
    shape: Vec<usize>,
    activation: ActivationKind,
    /// Flat leaf `[P]` f32 holding every parameter.
    params: Tensor,
    /// Number of elements of each parameter tensor, in storage order.
    sizes: Vec<i64>,
    /// Shape of each parameter tensor, in storage order.
    dims: Vec<Vec<i64>>,
    /// `net.0.weight`, `net.0.bias`, ...
    names: Vec<String>,
    /// Views into `params`, in storage order.
    views: Vec<Tensor>,
    /// Bias views shaped `[out, 1]` for the feature-major forward.
    bias_cols: Vec<Tensor>,
    /// Transposed weight views (`[in, out]`) for the backward pass.
    weights_t: Vec<Tensor>,
    /// Trainable networks: flat gradient buffer and its per-tensor views.
    grad: Option<(Tensor, Vec<Tensor>)>,
    vs: nn::VarStore,
}

impl QNet {
    /// A network with PyTorch's default `nn.Linear` initialisation
    /// (`U(−1/√fan_in, 1/√fan_in)` for weights and biases), drawn from `rng` so initialisation
    /// does not depend on libtorch's global generator.
    pub(crate) fn new(
        shape: &[usize],
        activation: ActivationKind,
        device: Device,
        trainable: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, DqnError> {
        if shape.len() < 2 || shape.contains(&0) {
            return Err(DqnError::ShapeMismatch(format!(
                "network shape {shape:?} needs ≥ 2 positive sizes"
            )));
        }
        let mut sizes = Vec::new();
        let mut dims = Vec::new();
        let mut names = Vec::new();
        let mut init = Vec::new();
        for (l, w) in shape.windows(2).enumerate() {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            for (suffix, d) in [
                ("weight", vec![fan_out as i64, fan_in as i64]),
                ("bias", vec![fan_out as i64]),
            ] {
                let n: i64 = d.iter().product();
                init.extend((0..n).map(|_| rng.random_range(-bound..bound)));
                sizes.push(n);
                dims.push(d);
                names.push(format!("{}.{suffix}", layer_prefix(l)));
            }
        }
        let params = Tensor::f_from_slice(&init)?.f_to_device(device)?;
        let mut net = QNet {
            shape: shape.to_vec(),
            activation,
            params,
            sizes,
            dims,
            names,
            views: Vec::new(),
            bias_cols: Vec::new(),
            weights_t: Vec::new(),
            grad: None,
            vs: nn::VarStore::new(device),
        };
        net.views = tch::no_grad(|| net.split_views(&net.params))?;
        net.bias_cols = net
            .views
            .chunks(2)
            .map(|wb| wb[1].f_unsqueeze(1))
            .collect::<Result<_, _>>()?;
        net.weights_t = net
            .views
            .chunks(2)
            .map(|wb| wb[0].f_tr())
            .collect::<Result<_, _>>()?;
        if trainable {
            let g = Tensor::f_zeros([net.num_params() as i64], (Kind::Float, device))?;
            let gv = net.split_views(&g)?;
            net.grad = Some((g, gv));
        }
        {
            let root = net.vs.root();
            for (name, v) in net.names.iter().zip(&net.views) {
                let mut path = root.clone();
                let mut parts = name.split('.').peekable();
                let mut leaf = "";
                while let Some(p) = parts.next() {
                    if parts.peek().is_some() {
                        path = path.sub(p);
                    } else {
                        leaf = p;
                    }
                }
                let _ = path.add(leaf, v.shallow_clone(), false);
            }
        }
        Ok(net)
    }

    fn split_views(&self, flat: &Tensor) -> Result<Vec<Tensor>, DqnError> {
        let parts = flat.f_split_with_sizes(&self.sizes, 0)?;
        parts
            .into_iter()
            .zip(&self.dims)
            .map(|(p, d)| p.f_view(d.as_slice()).map_err(DqnError::from))
            .collect()
    }

    /// `[in, hidden.., out]`.
    pub(crate) fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub(crate) fn num_params(&self) -> usize {
        self.sizes.iter().sum::<i64>() as usize
    }

    pub(crate) fn params(&self) -> &Tensor {
        &self.params
    }

    pub(crate) fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// The flat gradient buffer of a trainable network.
    pub(crate) fn grad_flat(&self) -> Result<&Tensor, DqnError> {
        self.grad
            .as_ref()
            .map(|(g, _)| g)
            .ok_or_else(|| frozen("no gradient"))
    }

    pub(crate) fn names(&self) -> &[String] {
        &self.names
    }

    fn run(&self, x: &Tensor, tensors: &[Tensor]) -> Result<Tensor, DqnError> {
        let last = tensors.len() / 2 - 1;
        let mut h = x.shallow_clone();
        for l in 0..=last {
            h = h.f_linear(&tensors[2 * l], Some(&tensors[2 * l + 1]))?;
            if l != last {
                h = match self.activation {
                    ActivationKind::Relu => h.f_relu()?,
                    ActivationKind::Tanh => h.f_tanh()?,
                };
            }
        }
        Ok(h)
    }

    /// Forward pass (the parameters never require grad: no graph is recorded).
    pub(crate) fn forward_nograd(&self, x: &Tensor) -> Result<Tensor, DqnError> {
        self.run(x, &self.views)
    }

    /// [`forward_nograd`](Self::forward_nograd) of a row-major `[rows, in]` batch into
    /// preallocated outputs (`outs[l]` is `[rows, out_l]`), without allocating: each layer is
    /// the `addmm(b, x, Wᵀ)` that `nn.Linear` (`f_linear`) runs for a 2-D input, on the same
    /// views, so the same kernels and the same bits.
    pub(crate) fn forward_rows_into(
        &self,
        x: &Tensor,
        outs: &mut [Tensor],
    ) -> Result<(), DqnError> {
        self.layers_into(x, outs, |l, out, input| {
            self.views[2 * l + 1].f_addmm_out(out, input, &self.weights_t[l])
        })
    }

    /// Forward pass in feature-major layout: `x_t` is `[in, batch]` (one column per
    /// observation), the result `[out, batch]`. Each layer is `addmm(b, W, h)` with the weight
    /// in its natural `[out, in]` layout, which MKL runs markedly faster than the row-major
    /// `h · Wᵀ` of `nn.Linear` at these sizes.
    pub(crate) fn forward_t(&self, x_t: &Tensor) -> Result<Tensor, DqnError> {
        Ok(self.forward_train_t(x_t, false)?.1)
    }

    /// [`forward_t`](Self::forward_t) that also returns every layer's input (when `keep`) for
    /// [`backward_t`](Self::backward_t): `inputs[0]` is `x_t`, later ones are post-activation
    /// hidden values, all `[features, batch]`.
    pub(crate) fn forward_train_t(
        &self,
        x_t: &Tensor,
        keep: bool,
    ) -> Result<(Vec<Tensor>, Tensor), DqnError> {
        let n_layers = self.views.len() / 2;
        let mut inputs = Vec::with_capacity(if keep { n_layers } else { 0 });
        let mut h = x_t.shallow_clone();
        for l in 0..n_layers {
            let z = self.bias_cols[l].f_addmm(&self.views[2 * l], &h)?;
            if keep {
                inputs.push(h);
            }
            h = if l + 1 == n_layers {
                z
            } else {
                match self.activation {
                    ActivationKind::Relu => z.f_relu()?,
                    ActivationKind::Tanh => z.f_tanh()?,
                }
            };
        }
        Ok((inputs, h))
    }

    /// Backpropagates `d_out_t` (`[out, batch]`, gradient of the loss with respect to the
    /// output of [`forward_train_t`](Self::forward_train_t)) and writes the parameter gradient
    /// into the flat gradient buffer, which it returns. Hand-written (no autograd graph): per
    /// layer one GEMM for the weight gradient (written in place into the flat buffer), one
    /// reduction for the bias, and one GEMM plus the activation derivative for the layer
    /// below.
    pub(crate) fn backward_t(
        &mut self,
        inputs: &[Tensor],
        d_out_t: &Tensor,
    ) -> Result<&Tensor, DqnError> {
        let (flat, gviews) = self.grad.as_mut().ok_or_else(|| frozen("backward"))?;
        let n_layers = self.views.len() / 2;
        let mut dz = d_out_t.shallow_clone();
        for l in (0..n_layers).rev() {
            let _ = dz.f_mm_out(&gviews[2 * l], &inputs[l].f_tr()?)?;
            let gb = dz.f_sum_dim_intlist([1i64].as_slice(), false, Kind::Float)?;
            gviews[2 * l + 1].f_copy_(&gb)?;
            if l > 0 {
                let dh = self.views[2 * l].f_tr()?.f_mm(&dz)?;
                dz = match self.activation {
                    ActivationKind::Relu => inputs[l].f_threshold_backward(&dh, 0.0)?,
                    ActivationKind::Tanh => Tensor::f_tanh_backward(&dh, &inputs[l])?,
                };
            }
        }
        Ok(flat)
    }

    /// [`forward_train_t`](Self::forward_train_t) into preallocated outputs: `outs[l]` (`[out_l,
    /// batch]`, contiguous CPU f32) receives layer `l`'s output, post-activation for hidden
    /// layers, so the last one holds the Q-values. The same kernels on the same operands as
    /// `forward_train_t` (`addmm` into `out`, the activation in place), so the values are the
    /// same bits; nothing is allocated.
    pub(crate) fn forward_into(&self, x_t: &Tensor, outs: &mut [Tensor]) -> Result<(), DqnError> {
        self.layers_into(x_t, outs, |l, out, input| {
            self.bias_cols[l].f_addmm_out(out, &self.views[2 * l], input)
        })
    }

    /// The layer loop of [`forward_into`](Self::forward_into) and
    /// [`forward_rows_into`](Self::forward_rows_into): `affine(l, out, input)` writes layer
    /// `l`'s affine map of `input` into `out` (in that function's layout), then the activation
    /// runs in place on every layer but the last.
    fn layers_into(
        &self,
        x: &Tensor,
        outs: &mut [Tensor],
        affine: impl Fn(usize, &Tensor, &Tensor) -> Result<Tensor, tch::TchError>,
    ) -> Result<(), DqnError> {
        let n_layers = self.views.len() / 2;
        debug_assert_eq!(outs.len(), n_layers);
        for l in 0..n_layers {
            let (done, rest) = outs.split_at_mut(l);
            let input = if l == 0 { x } else { &done[l - 1] };
            let out = &mut rest[0];
            let _ = affine(l, out, input)?;
            if l + 1 < n_layers {
                let _ = match self.activation {
                    ActivationKind::Relu => out.f_relu_()?,
                    ActivationKind::Tanh => out.f_tanh_()?,
                };
            }
        }
        Ok(())
    }

    /// [`backward_t`](Self::backward_t) into preallocated buffers, after
    /// [`forward_into`](Self::forward_into) of `x_t` into `outs`. `inputs_t[l]` is layer `l`'s
    /// input transposed (`x_t.tr()`, `outs[0].tr()`, ...), `d_hidden[l - 1]` (`[in_l, batch]`)
    /// receives the gradient with respect to layer `l`'s input for `l ≥ 1`. The GEMMs and the
    /// bias reduction are `backward_t`'s kernels writing into their outputs; the ReLU
    /// derivative (`0` where the layer's input is `≤ 0`, libtorch's `threshold_backward`) is
    /// applied in place, so the gradient is the same bits.
    pub(crate) fn backward_into(
        &mut self,
        outs: &[Tensor],
        inputs_t: &[Tensor],
        d_out_t: &Tensor,
        d_hidden: &mut [Tensor],
        helper: Option<&Helper>,
    ) -> Result<&Tensor, DqnError> {
        let (flat, gviews) = self.grad.as_mut().ok_or_else(|| frozen("backward"))?;
        let n_layers = self.views.len() / 2;
        let (activation, weights_t) = (self.activation, &self.weights_t);
        for l in (0..n_layers).rev() {
            // `d_hidden[l]` is the gradient at layer `l`'s output, below the last layer.
            let (below, here) = d_hidden.split_at_mut(l);
            let dz = if l + 1 == n_layers { d_out_t } else { &here[0] };
            let (g_w, g_b, input_t) = (&gviews[2 * l], &gviews[2 * l + 1], &inputs_t[l]);
            let layer_grad = move |dz: &Tensor| -> Result<(), DqnError> {
                let _ = dz.f_mm_out(g_w, input_t)?;
                let _ = dz.f_sum_intlist_out(g_b, [1i64].as_slice(), false, Kind::Float)?;
                Ok(())
            };
            if l == 0 {
                layer_grad(dz)?;
                continue;
            }
            let dh = &mut below[l - 1];
            let mut pass_down = || -> Result<(), DqnError> {
                let _ = weights_t[l].f_mm_out(dh, dz)?;
                match activation {
                    ActivationKind::Relu => {
                        // SAFETY: `dh` and `outs[l - 1]` are distinct contiguous f32 CPU
                        // tensors of the same `[in_l, batch]` shape (checked by the caller,
                        // `CpuStep::new`), and no other reference to their data is alive.
                        let (g, h) = unsafe { (cpu_slice_mut(dh), cpu_slice(&outs[l - 1])) };
                        // A select, not a branch, so that the loop vectorises.
                        for (g, &h) in g.iter_mut().zip(h) {
                            *g = if h <= 0.0 { 0.0 } else { *g };
                        }
                    }
                    ActivationKind::Tanh => {
                        let dy = dh.shallow_clone();
                        let _ = Tensor::f_tanh_backward_grad_input(dh, &dy, &outs[l - 1])?;
                    }
                }
                Ok(())
            };
            match helper {
                None => {
                    layer_grad(dz)?;
                    pass_down()?;
                }
                Some(h) => {
                    // The helper writes this layer's slices of the flat gradient, this thread
                    // `dh`; both read `dz`.
                    let job = AssertSend((layer_grad, dz));
                    let (a, b) = h.join(
                        move || {
                            let (layer_grad, dz) = job.into_inner();
                            layer_grad(dz)
                        },
                        pass_down,
                    );
                    a?;
                    b?;
                }
            }
        }
        Ok(flat)
    }

    /// `self ← src` (hard update).
    pub(crate) fn copy_from(&mut self, src: &QNet) -> Result<(), DqnError> {
        tch::no_grad(|| self.params.f_copy_(&src.params))?;
        Ok(())
    }

    /// `self ← τ src + (1 − τ) self` (Polyak update).
    pub(crate) fn soft_update_from(&mut self, src: &QNet, tau: f64) -> Result<(), DqnError> {
        let _ = tch::no_grad(|| self.params.f_lerp_(&src.params, tau))?;
        Ok(())
    }

    /// All parameters, flattened, copied to host memory.
    pub(crate) fn flat_values(&self) -> Result<Vec<f32>, DqnError> {
        let n = self.num_params();
        let mut out = vec![0f32; n];
        let t = self.params.f_detach()?.f_to_device(Device::Cpu)?;
        t.f_copy_data(&mut out, n)?;
        Ok(out)
    }

    /// Overwrites all parameters from a flat host vector.
    pub(crate) fn set_flat_values(&mut self, v: &[f32]) -> Result<(), DqnError> {
        if v.len() != self.num_params() {
            return Err(DqnError::ShapeMismatch(format!(
                "{} values for a network with {} parameters",
                v.len(),
                self.num_params()
            )));
        }
        let src = Tensor::f_from_slice(v)?.f_to_device(self.params.device())?;
        tch::no_grad(|| self.params.f_copy_(&src))?;
        Ok(())
    }

    /// `(name, shape, values)` of every tensor, in storage order.
    pub(crate) fn named_tensors(&self) -> Result<Vec<NamedTensor>, DqnError> {
        let flat = self.flat_values()?;
        let mut off = 0usize;
        let mut out = Vec::with_capacity(self.names.len());
        for ((name, d), &n) in self.names.iter().zip(&self.dims).zip(&self.sizes) {
            let n = n as usize;
            out.push((
                name.clone(),
                d.iter().map(|&x| x as usize).collect(),
                flat[off..off + n].to_vec(),
            ));
            off += n;
        }
        Ok(out)
    }

    /// Loads tensors by name. Every tensor of this network must be present with the same shape;
    /// extra tensors are an error too (a different architecture).
    pub(crate) fn load_named(&mut self, tensors: &TensorMap) -> Result<(), DqnError> {
        let mut flat = Vec::with_capacity(self.num_params());
        for (name, d) in self.names.iter().zip(&self.dims) {
            let want: Vec<usize> = d.iter().map(|&x| x as usize).collect();
            match tensors.get(name) {
                None => {
                    return Err(DqnError::ShapeMismatch(format!(
                        "tensor `{name}` {want:?} missing (network shape {:?})",
                        self.shape
                    )));
                }
                Some((got, _)) if *got != want => {
                    return Err(DqnError::ShapeMismatch(format!(
                        "tensor `{name}` is {got:?}, the network (shape {:?}) needs {want:?}",
                        self.shape
                    )));
                }
                Some((_, vals)) => flat.extend_from_slice(vals),
            }
        }
        if tensors.len() != self.names.len() {
            let mut extra: Vec<&String> =
                tensors.keys().filter(|k| !self.names.contains(k)).collect();
            extra.sort();
            return Err(DqnError::ShapeMismatch(format!(
                "unexpected tensors {extra:?} for network shape {:?}",
                self.shape
            )));
        }
        self.set_flat_values(&flat)
    }

    /// Copies this network into a [`plain_mlp::PlainMlp`].
    pub(crate) fn to_plain(&self) -> Result<plain_mlp::PlainMlp, DqnError> {
        let named = self.named_tensors()?;
        let mut layers = Vec::with_capacity(named.len() / 2);
        for pair in named.chunks(2) {
            let (_, wshape, w) = &pair[0];
            let (_, _, b) = &pair[1];
            layers.push(plain_mlp::Linear::new(
                wshape[1],
                wshape[0],
                w.clone(),
                b.clone(),
            )?);
        }
        Ok(plain_mlp::PlainMlp::new(layers, self.activation.into())?)
    }
}

/// Optimiser state over one flat parameter vector, with PyTorch's update rules.
#[derive(Debug)]
pub(crate) struct FlatOptimizer {
    kind: crate::OptimizerKind,
    lr: f64,
    /// Number of steps taken (Adam's bias-correction `t`).
    pub(crate) step: u64,
    /// Adam: first moment; RMSprop: unused (empty).
    m: Tensor,
    /// Adam: second moment; RMSprop: square average.
    v: Tensor,
    /// Scratch for the tensor (non-CPU) path.
    scratch: Option<Tensor>,
}

const ADAM_B1: f64 = 0.9;
const ADAM_B2: f64 = 0.999;
const ADAM_EPS: f64 = 1e-8;
const RMS_ALPHA: f64 = 0.99;
const RMS_EPS: f64 = 1e-8;

impl FlatOptimizer {
    pub(crate) fn new(
        kind: crate::OptimizerKind,
        lr: f64,
        n: usize,
        device: Device,
    ) -> Result<Self, DqnError> {
        let z = || Tensor::f_zeros([n as i64], (Kind::Float, device));
        Ok(FlatOptimizer {
            kind,
            lr,
            step: 0,
            m: match kind {
                crate::OptimizerKind::Adam => z()?,
                crate::OptimizerKind::RmsProp => z()?.f_narrow(0, 0, 0)?,
            },
            v: z()?,
            scratch: None,
        })
    }

    /// `(m, v)` on the host, for checkpoints (m is empty for RMSprop).
    pub(crate) fn state(&self) -> Result<(Vec<f32>, Vec<f32>), DqnError> {
        let get = |t: &Tensor| -> Result<Vec<f32>, DqnError> {
            let n = t.numel();
            let mut out = vec![0f32; n];
            if n > 0 {
                t.f_to_device(Device::Cpu)?.f_copy_data(&mut out, n)?;
            }
            Ok(out)
        };
        Ok((get(&self.m)?, get(&self.v)?))
    }

    /// Restores `(m, v)` from [`state`](Self::state).
    pub(crate) fn set_state(&mut self, m: &[f32], v: &[f32], step: u64) -> Result<(), DqnError> {
        if m.len() != self.m.numel() || v.len() != self.v.numel() {
            return Err(DqnError::ShapeMismatch(format!(
                "optimizer state of {}+{} values, expected {}+{}",
                m.len(),
                v.len(),
                self.m.numel(),
                self.v.numel()
            )));
        }
        let dev = self.v.device();
        tch::no_grad(|| -> Result<(), DqnError> {
            if !m.is_empty() {
                self.m
                    .f_copy_(&Tensor::f_from_slice(m)?.f_to_device(dev)?)?;
            }
            self.v
                .f_copy_(&Tensor::f_from_slice(v)?.f_to_device(dev)?)?;
            Ok(())
        })?;
        self.step = step;
        Ok(())
    }

    /// One update of `params` with gradient `grad` (both flat, same length), after scaling the
    /// gradient so that its L2 norm is at most `max_norm` (PyTorch `clip_grad_norm_`
    /// semantics, `1e-6` in the denominator).
    pub(crate) fn step(
        &mut self,
        params: &Tensor,
        grad: &Tensor,
        max_norm: Option<f64>,
        helper: Option<&Helper>,
    ) -> Result<(), DqnError> {
        self.step += 1;
        let cpu_ok = params.device() == Device::Cpu
            && grad.device() == Device::Cpu
            && params.kind() == Kind::Float
            && grad.kind() == Kind::Float
            && params.is_contiguous()
            && grad.is_contiguous()
            && self.v.is_contiguous()
            && self.m.is_contiguous()
            && grad.numel() == params.numel()
            && self.v.numel() == params.numel();
        if cpu_ok {
            self.step_cpu(params, grad, max_norm, helper);
            Ok(())
        } else {
            tch::no_grad(|| self.step_tensor(params, grad, max_norm))
        }
    }

    /// Fused single-pass update on host memory; with a helper and at least
    /// [`SPLIT_UPDATE_MIN_PARAMS`] parameters, the second half of them is updated there
    /// (element-wise, so the same bits).
    fn step_cpu(
        &mut self,
        params: &Tensor,
        grad: &Tensor,
        max_norm: Option<f64>,
        helper: Option<&Helper>,
    ) {
        let n = params.numel();
        let helper = helper.filter(|_| n >= SPLIT_UPDATE_MIN_PARAMS);
        // SAFETY: `step` checked that all tensors are contiguous f32 CPU tensors of `n`
        // elements (m may be empty for RMSprop, checked below). `params`, `grad`, `m` and `v`
        // are four distinct allocations owned by the agent (the parameter buffer, the
        // gradient buffer and the two moment buffers), so none of the slices alias. CPU
        // libtorch ops are synchronous and none runs while the slices live.
        let (p, g, v) = unsafe {
            (
                std::slice::from_raw_parts_mut(params.data_ptr() as *mut f32, n),
                std::slice::from_raw_parts(grad.data_ptr() as *const f32, n),
                std::slice::from_raw_parts_mut(self.v.data_ptr() as *mut f32, n),
            )
        };
        let scale = match max_norm {
            Some(max) => {
                let coef = max / (sum_squares(g).sqrt() + 1e-6);
                coef.min(1.0) as f32
            }
            None => 1.0,
        };
        match self.kind {
            crate::OptimizerKind::Adam => {
                // SAFETY: as above; m has n elements for Adam.
                let m = unsafe { std::slice::from_raw_parts_mut(self.m.data_ptr() as *mut f32, n) };
                let t = self.step as f64;
                let bc1 = 1.0 - ADAM_B1.powf(t);
                let bc2 = 1.0 - ADAM_B2.powf(t);
                let c = AdamConsts {
                    scale,
                    b1: ADAM_B1 as f32,
                    b2: ADAM_B2 as f32,
                    step_size: (self.lr / bc1) as f32,
                    inv_bc2_sqrt: (1.0 / bc2.sqrt()) as f32,
                    eps: ADAM_EPS as f32,
                };
                in_halves(
                    helper,
                    n,
                    (p, g, m, v),
                    |(p, g, m, v), at| {
                        let ((p0, p1), (g0, g1)) = (p.split_at_mut(at), g.split_at(at));
                        let ((m0, m1), (v0, v1)) = (m.split_at_mut(at), v.split_at_mut(at));
                        ((p0, g0, m0, v0), (p1, g1, m1, v1))
                    },
                    |(p, g, m, v)| adam_dispatch(p, g, m, v, &c),
                );
            }
            crate::OptimizerKind::RmsProp => {
                let c = RmsConsts {
                    scale,
                    alpha: RMS_ALPHA as f32,
                    lr: self.lr as f32,
                    eps: RMS_EPS as f32,
                };
                in_halves(
                    helper,
                    n,
                    (p, g, v),
                    |(p, g, v), at| {
                        let ((p0, p1), (g0, g1)) = (p.split_at_mut(at), g.split_at(at));
                        let (v0, v1) = v.split_at_mut(at);
                        ((p0, g0, v0), (p1, g1, v1))
                    },
                    |(p, g, v)| rms_dispatch(p, g, v, &c),
                );
            }
        }
    }

    /// Device-generic update with libtorch ops (used on CUDA).
    fn step_tensor(
        &mut self,
        params: &Tensor,
        grad: &Tensor,
        max_norm: Option<f64>,
    ) -> Result<(), DqnError> {
        let mut g = grad.f_to_kind(Kind::Float)?;
        if let Some(max) = max_norm {
            let coef = g
                .f_norm()?
                .f_add_scalar(1e-6)?
                .f_reciprocal()?
                .f_mul_scalar(max)?
                .f_clamp_max(1.0)?;
            g = g.f_mul(&coef)?;
        }
        let mut p = params.shallow_clone();
        let scratch = match &mut self.scratch {
            Some(s) => s.shallow_clone(),
            None => {
                let s = g.f_empty_like()?;
                self.scratch = Some(s.shallow_clone());
                s
            }
        };
        let mut s = scratch;
        match self.kind {
            crate::OptimizerKind::Adam => {
                let t = self.step as f64;
                let bc1 = 1.0 - ADAM_B1.powf(t);
                let bc2 = 1.0 - ADAM_B2.powf(t);
                let _ = self.m.f_lerp_(&g, 1.0 - ADAM_B1)?;
                let g2 = g.f_square()?;
                let _ = self.v.f_lerp_(&g2, 1.0 - ADAM_B2)?;
                // s = m / (sqrt(v) / sqrt(bc2) + eps) * (-lr / bc1)
                s.f_copy_(&self.v)?;
                let _ = s.f_sqrt_()?;
                let _ = s.f_mul_scalar_(1.0 / bc2.sqrt())?;
                let _ = s.f_add_scalar_(ADAM_EPS)?;
                let upd = self.m.f_div(&s)?.f_mul_scalar(-self.lr / bc1)?;
                let _ = p.f_add_(&upd)?;
            }
            crate::OptimizerKind::RmsProp => {
                let g2 = g.f_square()?;
                let _ = self.v.f_lerp_(&g2, 1.0 - RMS_ALPHA)?;
                s.f_copy_(&self.v)?;
                let _ = s.f_sqrt_()?;
                let _ = s.f_add_scalar_(RMS_EPS)?;
                let upd = g.f_div(&s)?.f_mul_scalar(-self.lr)?;
                let _ = p.f_add_(&upd)?;
            }
        }
        Ok(())
    }
}

/// `update(slices)` on this thread, or with a helper `split(slices, len / 2)` and the second
/// half updated on the helper beside the first here (an element-wise update: the same bits).
fn in_halves<S: Send>(
    helper: Option<&Helper>,
    len: usize,
    slices: S,
    split: impl FnOnce(S, usize) -> (S, S),
    update: impl Fn(S) + Sync,
) {
    match helper {
        None => update(slices),
        Some(h) => {
            let (first, second) = split(slices, len / 2);
            let update = &update;
            h.join(move || update(second), || update(first));
        }
    }
}

/// Below this many parameters the optimiser's update stays on one thread even with a
/// helper: for the 6-128-64-25 network (10,049 parameters) splitting it made the two-thread
/// step slower (78 µs against 70 µs a step, the halves' cache lines then move between the
/// cores every step), for 12-512-256-5 (139,013) faster (342 against 354 µs; criterion
/// bench `train_step`, session 33).
pub(crate) const SPLIT_UPDATE_MIN_PARAMS: usize = 1 << 16;

struct AdamConsts {
    scale: f32,
    b1: f32,
    b2: f32,
    step_size: f32,
    inv_bc2_sqrt: f32,
    eps: f32,
}

struct RmsConsts {
    scale: f32,
    alpha: f32,
    lr: f32,
    eps: f32,
}

#[inline(always)]
fn adam_body(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: &AdamConsts) {
    let n = p.len().min(g.len()).min(m.len()).min(v.len());
    let (p, g, m, v) = (&mut p[..n], &g[..n], &mut m[..n], &mut v[..n]);
    for i in 0..n {
        let gi = g[i] * c.scale;
        let mi = c.b1 * m[i] + (1.0 - c.b1) * gi;
        let vi = c.b2 * v[i] + (1.0 - c.b2) * gi * gi;
        m[i] = mi;
        v[i] = vi;
        p[i] -= c.step_size * mi / (vi.sqrt() * c.inv_bc2_sqrt + c.eps);
    }
}

#[inline(always)]
fn rms_body(p: &mut [f32], g: &[f32], v: &mut [f32], c: &RmsConsts) {
    let n = p.len().min(g.len()).min(v.len());
    let (p, g, v) = (&mut p[..n], &g[..n], &mut v[..n]);
    for i in 0..n {
        let gi = g[i] * c.scale;
        let vi = c.alpha * v[i] + (1.0 - c.alpha) * gi * gi;
        v[i] = vi;
        p[i] -= c.lr * gi / (vi.sqrt() + c.eps);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn adam_avx2(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: &AdamConsts) {
    adam_body(p, g, m, v, c)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rms_avx2(p: &mut [f32], g: &[f32], v: &mut [f32], c: &RmsConsts) {
    rms_body(p, g, v, c)
}

fn adam_dispatch(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: &AdamConsts) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the enabled features (checked just above).
        unsafe { adam_avx2(p, g, m, v, c) };
        return;
    }
    adam_body(p, g, m, v, c)
}

fn rms_dispatch(p: &mut [f32], g: &[f32], v: &mut [f32], c: &RmsConsts) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the enabled features (checked just above).
        unsafe { rms_avx2(p, g, v, c) };
        return;
    }
    rms_body(p, g, v, c)
}

/// Σ x² with 8 independent f64 accumulators (vectorisable, deterministic order; the AVX2
/// build gives bit-identical results, only faster).
fn sum_squares(g: &[f32]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the enabled features (checked just above).
        return unsafe { sum_squares_avx2(g) };
    }
    sum_squares_body(g)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sum_squares_avx2(g: &[f32]) -> f64 {
    sum_squares_body(g)
}

#[inline(always)]
fn sum_squares_body(g: &[f32]) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = g.chunks_exact(8);
    let rem = chunks.remainder();
    for c in chunks {
        for k in 0..8 {
            let x = c[k] as f64;
            acc[k] += x * x;
        }
    }
    let mut s: f64 = acc.iter().sum();
    for &x in rem {
        s += (x as f64) * (x as f64);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The hand-written backward pass equals libtorch autograd on the same loss.
    #[test]
    fn manual_gradient_matches_autograd() {
        for act in [ActivationKind::Relu, ActivationKind::Tanh] {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let mut net = QNet::new(&[5, 7, 6, 4], act, Device::Cpu, true, &mut rng).unwrap();
            let x = Tensor::randn([9, 5], (Kind::Float, Device::Cpu));
            let d_out = Tensor::randn([9, 4], (Kind::Float, Device::Cpu));
            let (inputs, out_t) = net.forward_train_t(&x.tr().contiguous(), true).unwrap();
            let out = out_t.tr();
            let manual = net
                .backward_t(&inputs, &d_out.tr().contiguous())
                .unwrap()
                .shallow_clone();
            let diff0 = (&out - net.forward_nograd(&x).unwrap())
                .abs()
                .max()
                .double_value(&[]);
            assert!(diff0 < 1e-6, "feature-major forward differs by {diff0}");

            let p = net.params().detach().copy().set_requires_grad(true);
            let parts = p.split_with_sizes(&net.sizes, 0);
            let mut h = x.shallow_clone();
            for l in 0..3 {
                let w = parts[2 * l].view(net.dims[2 * l].as_slice());
                h = h.linear(&w, Some(&parts[2 * l + 1]));
                if l < 2 {
                    h = match act {
                        ActivationKind::Relu => h.relu(),
                        ActivationKind::Tanh => h.tanh(),
                    };
                }
            }
            let diff = (&h - &out).abs().max().double_value(&[]);
            assert!(diff < 1e-6, "forward differs by {diff}");
            let loss = (&h * &d_out).sum(Kind::Float);
            let g = Tensor::run_backward(&[&loss], &[&p], false, false)
                .pop()
                .unwrap();
            let err = (&g - &manual).abs().max().double_value(&[]);
            assert!(err < 1e-5, "{act:?}: gradient differs by {err}");
        }
    }

    #[test]
    fn fused_cpu_adam_matches_tensor_path() {
        for kind in [crate::OptimizerKind::Adam, crate::OptimizerKind::RmsProp] {
            // Long enough for the fused update to split over two threads with a helper (an
            // odd length: unequal halves).
            let n = SPLIT_UPDATE_MIN_PARAMS as i64 + 3;
            let p0 = Tensor::randn([n], (Kind::Float, Device::Cpu));
            let (pa, pb, pc) = (p0.copy(), p0.copy(), p0.copy());
            let mut oa = FlatOptimizer::new(kind, 1e-2, n as usize, Device::Cpu).unwrap();
            let mut ob = FlatOptimizer::new(kind, 1e-2, n as usize, Device::Cpu).unwrap();
            let mut oc = FlatOptimizer::new(kind, 1e-2, n as usize, Device::Cpu).unwrap();
            let helper = Helper::new(false).unwrap();
            for _ in 0..5 {
                let g = Tensor::randn([n], (Kind::Float, Device::Cpu)) * 3.0;
                oa.step(&pa, &g, Some(1.0), None).unwrap();
                ob.step += 1;
                ob.step_tensor(&pb, &g, Some(1.0)).unwrap();
                oc.step(&pc, &g, Some(1.0), Some(&helper)).unwrap();
            }
            let bits = |t: &Tensor| {
                Vec::<f32>::try_from(t)
                    .unwrap()
                    .iter()
                    .map(|x| x.to_bits())
                    .collect::<Vec<_>>()
            };
            assert!(bits(&pa) == bits(&pc), "{kind:?}: two threads differ");
            let err = (&pa - &pb).abs().max().double_value(&[]);
            assert!(err < 1e-5, "{kind:?}: {err}");
            let moved = (&pa - &p0).abs().max().double_value(&[]);
            assert!(moved > 1e-3, "{kind:?} did not move");
        }
    }
}
