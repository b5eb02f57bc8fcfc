//! The training step on the CPU without per-step allocations.
//!
//! For small networks (6-128-64-25 at batch 64) the tensor version of
//! [`DqnAgent::train_step`](crate::DqnAgent::train_step) spent about half its time outside the
//! matrix products: libtorch's per-operator dispatch and a fresh allocation for each of about
//! fifty intermediate tensors. [`CpuStep`] keeps every intermediate in a tensor allocated once
//! per batch size, runs the GEMMs, the bias reductions and the activations with the same
//! libtorch kernels into those tensors (18 libtorch calls per step for two hidden layers, 48
//! before), and does the element-wise rest (TD targets, the loss and its derivative, gather and
//! scatter of the chosen actions, the ReLU derivative) in plain Rust with the same IEEE
//! operations in the same order. The step gives the same bits as the tensor path it replaces
//! (unit test `cpu_step_is_bit_identical_to_the_tensor_step_on_one_and_two_threads`: 24
//! configurations, every parameter after 600 steps, on one thread and on two); only the
//! reported loss is summed in f64 here, so it can differ from libtorch's f32 mean in its last
//! digits. It feeds nothing back into training.

use tch::{Device, Kind, Tensor};

use crate::fork_join::{AssertSend, Helper};
use crate::network::{QNet, cpu_slice, cpu_slice_mut};
use crate::replay::Batch;
use crate::{DqnConfig, DqnError, LossKind};

/// Preallocated tensors and buffers for one network shape and batch size.
#[derive(Debug)]
pub(crate) struct CpuStep {
    batch_size: usize,
    obs_t: Tensor,
    next_obs_t: Tensor,
    /// The target network's layer outputs on the next observations.
    target_out: Vec<Tensor>,
    /// The online network's layer outputs on the next observations (Double DQN).
    online_next_out: Vec<Tensor>,
    /// The online network's layer outputs on the observations, kept for the backward pass.
    online_out: Vec<Tensor>,
    /// Layer `l`'s input transposed: `obs_t.tr()`, `online_out[0].tr()`, ...
    inputs_t: Vec<Tensor>,
    /// Gradient with respect to the Q-values, `[n_actions, batch]`.
    d_out: Tensor,
    /// `d_hidden[l - 1]`: gradient with respect to layer `l`'s input (`l ≥ 1`).
    d_hidden: Vec<Tensor>,
    td: Vec<f32>,
}

fn zeros(rows: usize, cols: usize) -> Result<Tensor, DqnError> {
    Ok(Tensor::f_zeros(
        [rows as i64, cols as i64],
        (Kind::Float, Device::Cpu),
    )?)
}

fn layer_outputs(shape: &[usize], batch: usize) -> Result<Vec<Tensor>, DqnError> {
    shape[1..].iter().map(|&n| zeros(n, batch)).collect()
}

/// `[rows][cols]` row-major `src` into `[cols][rows]` row-major `dst`.
pub(crate) fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    for (r, row) in src.chunks_exact(cols).take(rows).enumerate() {
        for (c, &v) in row.iter().enumerate() {
            dst[c * rows + r] = v;
        }
    }
}

impl CpuStep {
    /// Buffers for a network of `shape` (`[in, hidden.., out]`) trained on batches of
    /// `batch_size`.
    pub(crate) fn new(shape: &[usize], batch_size: usize) -> Result<Self, DqnError> {
        let (d, a) = (shape[0], shape[shape.len() - 1]);
        let obs_t = zeros(d, batch_size)?;
        let online_out = layer_outputs(shape, batch_size)?;
        let mut inputs_t = vec![obs_t.f_tr()?];
        for h in &online_out[..online_out.len() - 1] {
            inputs_t.push(h.f_tr()?);
        }
        Ok(CpuStep {
            batch_size,
            next_obs_t: zeros(d, batch_size)?,
            target_out: layer_outputs(shape, batch_size)?,
            online_next_out: layer_outputs(shape, batch_size)?,
            inputs_t,
            online_out,
            obs_t,
            d_out: zeros(a, batch_size)?,
            d_hidden: shape[1..shape.len() - 1]
                .iter()
                .map(|&n| zeros(n, batch_size))
                .collect::<Result<_, _>>()?,
            td: vec![0.0; batch_size],
        })
    }

    /// The batch size the buffers were made for.
    pub(crate) fn batch_size(&self) -> usize {
        self.batch_size
    }

    /// One step's forward and backward pass on `batch`: writes the gradient of the mean loss
    /// into `online`'s flat gradient buffer and returns the loss. `discount[j]` is
    /// `γ (1 − terminated_j)`; `config` gives the loss and Double DQN. With a `helper` the
    /// independent forward passes and each layer's two backward products run on two threads
    /// ([`Helper::join`]), the same kernels on the same data.
    pub(crate) fn run(
        &mut self,
        online: &mut QNet,
        target: &QNet,
        batch: &Batch,
        discount: &[f32],
        config: &DqnConfig,
        helper: Option<&Helper>,
    ) -> Result<f32, DqnError> {
        let (double_dqn, loss) = (config.double_dqn, config.loss);
        let bs = self.batch_size;
        let d = online.shape()[0];
        // SAFETY (every `cpu_slice`/`cpu_slice_mut` below): the tensors are this struct's own
        // contiguous f32 CPU tensors, made in `new`, whose shapes the `_out` kernels keep; each
        // slice lives only while no libtorch call runs and no other slice of the same tensor
        // is alive.
        transpose(&batch.obs, bs, d, unsafe { cpu_slice_mut(&mut self.obs_t) });
        transpose(&batch.next_obs, bs, d, unsafe {
            cpu_slice_mut(&mut self.next_obs_t)
        });
        // The forward passes are independent: with a helper the target network's runs there
        // and the online network's one or two here.
        {
            let online: &QNet = online;
            let (next_obs_t, obs_t) = (&self.next_obs_t, &self.obs_t);
            let (online_next_out, online_out) = (&mut self.online_next_out, &mut self.online_out);
            let mut online_passes = || -> Result<(), DqnError> {
                if double_dqn {
                    online.forward_into(next_obs_t, online_next_out)?;
                }
                online.forward_into(obs_t, online_out)
            };
            match helper {
                None => {
                    target.forward_into(next_obs_t, &mut self.target_out)?;
                    online_passes()?;
                }
                Some(h) => {
                    // The helper writes `target_out` only; both threads read `next_obs_t`.
                    let job = AssertSend((target, next_obs_t, &mut self.target_out));
                    let (a, b) = h.join(
                        move || {
                            let (target, x, out) = job.into_inner();
                            target.forward_into(x, out)
                        },
                        online_passes,
                    );
                    a?;
                    b?;
                }
            }
        }
        let last = self.target_out.len() - 1;
        {
            let next_q = unsafe { cpu_slice(&self.target_out[last]) };
            let n_actions = next_q.len() / bs;
            let choose = unsafe { cpu_slice(&self.online_next_out[last]) };
            for j in 0..bs {
                let v = if double_dqn {
                    // libtorch's `argmax`: the first largest, NaN counting as the largest.
                    let mut best = 0;
                    for i in 1..n_actions {
                        let (x, b) = (choose[i * bs + j], choose[best * bs + j]);
                        if x > b || (x.is_nan() && !b.is_nan()) {
                            best = i;
                        }
                    }
                    next_q[best * bs + j]
                } else {
                    // libtorch's `amax`: NaN propagates.
                    let mut m = next_q[j];
                    for i in 1..n_actions {
                        let x = next_q[i * bs + j];
                        if x > m || x.is_nan() {
                            m = x;
                        }
                    }
                    m
                };
                // `addcmul(r, discount, v)`: libtorch's CPU kernel fuses the product and the
                // sum (one rounding; measured with its AVX2 kernels, the ones every machine
                // of this project runs).
                self.td[j] = discount[j].mul_add(v, batch.rewards[j]);
            }
        }
        let loss_value = {
            let q_all = unsafe { cpu_slice(&self.online_out[last]) };
            let d_out = unsafe { cpu_slice_mut(&mut self.d_out) };
            d_out.fill(0.0);
            // `diff · (2 / batch)` (MSE) or `clamp(diff, −1, 1) · (1 / batch)` (Huber): the
            // scalar is rounded to f32 first, as libtorch's `mul` with a scalar does.
            let scale = match loss {
                LossKind::Mse => (2.0 / bs as f64) as f32,
                LossKind::Huber => (1.0 / bs as f64) as f32,
            };
            let mut sum = 0.0f64;
            for j in 0..bs {
                let a = batch.actions[j] as usize;
                let diff = q_all[a * bs + j] - self.td[j];
                let ad = f64::from(diff.abs());
                let (term, g) = match loss {
                    LossKind::Mse => (ad * ad, diff),
                    LossKind::Huber if ad < 1.0 => (0.5 * ad * ad, diff.clamp(-1.0, 1.0)),
                    LossKind::Huber => (ad - 0.5, diff.clamp(-1.0, 1.0)),
                };
                sum += term;
                d_out[a * bs + j] = g * scale;
            }
            (sum / bs as f64) as f32
        };
        online.backward_into(
            &self.online_out,
            &self.inputs_t,
            &self.d_out,
            &mut self.d_hidden,
            helper,
        )?;
        Ok(loss_value)
    }
}
