//! The DQN agent: online and target networks, optimiser, replay buffer, ε-greedy.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Reduction, Tensor};

use crate::cpu_step::{CpuStep, transpose};
use crate::fork_join::{Chooser, Helper};
use crate::network::{FlatOptimizer, QNet, cpu_slice, cpu_slice_mut};
use crate::replay::{Batch, ReplayBuffer, Transition};
use crate::{DqnConfig, DqnError, ExplorationClock, LossKind, ReplaySampling, TargetUpdateUnit};

/// RNG streams derived from [`DqnConfig::seed`].
pub(crate) const STREAM_EXPLORE: u64 = 0;
pub(crate) const STREAM_REPLAY: u64 = 1;
pub(crate) const STREAM_INIT: u64 = 2;

pub(crate) fn seeded(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// A Deep Q-Network agent for observations of `obs_dim` f32 values and `n_actions` discrete
/// actions.
///
/// * [`act`](Self::act) picks an ε-greedy action, [`greedy_action`](Self::greedy_action) the
///   greedy one.
/// * [`observe`](Self::observe) stores a transition and runs the SB3-style schedule (train every
///   `train_freq` steps once `learning_starts` transitions are stored, update the target every
///   `target_update_interval` steps, tick ε). Callers who run their own schedule use
///   [`push`](Self::push), [`train_step`](Self::train_step), [`update_target`](Self::update_target)
///   and [`advance_exploration`](Self::advance_exploration) instead.
/// * Several agents sharing parameters simply push their transitions into the same agent.
///
/// Randomness: weight initialisation, exploration and replay sampling each use their own
/// [`ChaCha8Rng`] stream of [`DqnConfig::seed`]; `tch::manual_seed(seed)` is also called at
/// construction. On the CPU, the same seed, config and transition sequence give the same
/// training run (for a fixed libtorch thread count).
///
/// ```
/// use dqn_core::{DqnAgent, DqnConfig, Transition};
/// let cfg = DqnConfig { batch_size: 4, learning_starts: 4, train_freq: 1, hidden_sizes: vec![8],
///     ..DqnConfig::default() };
/// let mut agent = DqnAgent::new(2, 3, cfg).unwrap();
/// for i in 0..8 {
///     let obs = vec![i as f32, 1.0];
///     let a = agent.act(&obs).unwrap();
///     agent.observe(Transition { obs, action: a, reward: 1.0, next_obs: vec![0.0, 0.0],
///         terminated: true, truncated: false }).unwrap();
/// }
/// assert_eq!(agent.num_steps(), 8);
/// assert_eq!(agent.num_updates(), 5); // steps 4..=8
/// assert_eq!(agent.q_values(&[0.0, 0.0]).unwrap().len(), 3);
/// ```
#[derive(Debug)]
pub struct DqnAgent {
    pub(crate) config: DqnConfig,
    pub(crate) obs_dim: usize,
    pub(crate) n_actions: usize,
    pub(crate) device: Device,
    pub(crate) online: QNet,
    pub(crate) target: QNet,
    pub(crate) optim: FlatOptimizer,
    pub(crate) buffer: ReplayBuffer,
    pub(crate) rng: ChaCha8Rng,
    pub(crate) replay_rng: ChaCha8Rng,
    batch: Batch,
    discount: Vec<f32>,
    obs_t: Vec<f32>,
    next_obs_t: Vec<f32>,
    /// The allocation-free CPU step's buffers, made at the first gradient step.
    cpu_step: Option<CpuStep>,
    /// Input and layer outputs of [`act`](Self::act)'s forward pass on the CPU, made at its
    /// first greedy action.
    act_buffers: Option<(Tensor, Vec<Tensor>)>,
    /// The CPU step's second thread ([`set_step_threads`](Self::set_step_threads)).
    step_helper: Option<Helper>,
    /// Whether each step uses the helper (the faster way, re-measured every few thousand).
    step_chooser: Chooser,
    /// Take the tensor path on the CPU too (the reference the CPU step is tested against).
    #[cfg(test)]
    tensor_path: bool,
    pub(crate) num_steps: u64,
    pub(crate) num_updates: u64,
    pub(crate) num_target_updates: u64,
    pub(crate) exploration_ticks: u64,
    pub(crate) epsilon: f64,
    last_loss: Option<f32>,
}

/// Sets x86 FTZ/DAZ for its lifetime when asked, restoring MXCSR on drop.
pub(crate) struct DenormalGuard {
    #[cfg(target_arch = "x86_64")]
    prev: Option<u32>,
}

impl DenormalGuard {
    #[allow(deprecated, unused_unsafe)]
    pub(crate) fn new(enable: bool) -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
            if enable {
                // SAFETY: SSE is part of the x86_64 baseline. Only the FTZ (bit 15) and DAZ
                // (bit 6) flags change, which affect nothing but denormal handling; the previous
                // value is restored on drop.
                let prev = unsafe { _mm_getcsr() };
                unsafe { _mm_setcsr(prev | 0x8040) };
                return DenormalGuard { prev: Some(prev) };
            }
            DenormalGuard { prev: None }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = enable;
            DenormalGuard {}
        }
    }
}

impl Drop for DenormalGuard {
    #[allow(deprecated, unused_unsafe)]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        if let Some(prev) = self.prev {
            // SAFETY: restores the value read in `new`.
            unsafe { std::arch::x86_64::_mm_setcsr(prev) };
        }
    }
}

/// `[rows][cols]` row-major → `[cols][rows]` row-major, into a vector sized to fit.
fn transpose_into(src: &[f32], rows: usize, cols: usize, dst: &mut Vec<f32>) {
    dst.clear();
    dst.resize(rows * cols, 0.0);
    transpose(src, rows, cols, dst);
}

fn argmax_first(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

impl DqnAgent {
    /// A fresh agent. Validates `config` ([`DqnConfig::validate`]), `obs_dim ≥ 1`,
    /// `n_actions ≥ 1` and the device.
    pub fn new(obs_dim: usize, n_actions: usize, config: DqnConfig) -> Result<Self, DqnError> {
        config.validate()?;
        if obs_dim == 0 {
            return Err(DqnError::config("obs_dim", "must be at least 1"));
        }
        if n_actions == 0 {
            return Err(DqnError::config("n_actions", "must be at least 1"));
        }
        let device = config.device.resolve()?;
        tch::manual_seed(config.seed as i64);
        let mut shape = Vec::with_capacity(config.hidden_sizes.len() + 2);
        shape.push(obs_dim);
        shape.extend_from_slice(&config.hidden_sizes);
        shape.push(n_actions);
        let mut init_rng = seeded(config.seed, STREAM_INIT);
        let online = QNet::new(&shape, config.activation, device, true, &mut init_rng)?;
        let mut target = QNet::new(&shape, config.activation, device, false, &mut init_rng)?;
        target.copy_from(&online)?;
        let optim = FlatOptimizer::new(
            config.optimizer,
            config.learning_rate,
            online.num_params(),
            device,
        )?;
        let buffer = ReplayBuffer::new(config.buffer_size, obs_dim)?;
        let epsilon = config.exploration.epsilon_at(0);
        Ok(DqnAgent {
            rng: seeded(config.seed, STREAM_EXPLORE),
            replay_rng: seeded(config.seed, STREAM_REPLAY),
            config,
            obs_dim,
            n_actions,
            device,
            online,
            target,
            optim,
            buffer,
            batch: Batch::default(),
            discount: Vec::new(),
            obs_t: Vec::new(),
            next_obs_t: Vec::new(),
            cpu_step: None,
            step_helper: None,
            step_chooser: Chooser::default(),
            act_buffers: None,
            #[cfg(test)]
            tensor_path: false,
            num_steps: 0,
            num_updates: 0,
            num_target_updates: 0,
            exploration_ticks: 0,
            epsilon,
            last_loss: None,
        })
    }

    /// The configuration the agent was built with.
    pub fn config(&self) -> &DqnConfig {
        &self.config
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The device the networks live on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// Layer sizes `[obs_dim, hidden.., n_actions]`.
    pub fn network_shape(&self) -> &[usize] {
        self.online.shape()
    }

    /// The online network's variables, named `net.0.weight`, `net.0.bias`, `net.2.weight`, …
    /// (PyTorch `nn.Sequential` layout). The tensors are views of the agent's parameters:
    /// writing into them (e.g. `VarStore::load`) changes the online network (not the target).
    pub fn online_var_store(&self) -> &tch::nn::VarStore {
        self.online.var_store()
    }

    /// The target network's variables, named like [`online_var_store`](Self::online_var_store).
    pub fn target_var_store(&self) -> &tch::nn::VarStore {
        self.target.var_store()
    }

    /// The replay buffer.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// The replay buffer, mutably (e.g. to [`clear`](ReplayBuffer::clear) it or to prefill it).
    /// Pushing here bypasses the action-range check of [`push`](Self::push); an out-of-range
    /// action then makes [`train_step`](Self::train_step) fail with a libtorch error.
    pub fn buffer_mut(&mut self) -> &mut ReplayBuffer {
        &mut self.buffer
    }

    /// Observed steps ([`observe`](Self::observe) calls).
    pub fn num_steps(&self) -> u64 {
        self.num_steps
    }

    /// Gradient steps taken.
    pub fn num_updates(&self) -> u64 {
        self.num_updates
    }

    /// Target-network updates performed.
    pub fn num_target_updates(&self) -> u64 {
        self.num_target_updates
    }

    /// Exploration ticks so far (the `k` of [`Exploration::epsilon_at`](crate::Exploration::epsilon_at)).
    pub fn exploration_ticks(&self) -> u64 {
        self.exploration_ticks
    }

    /// Current ε.
    pub fn exploration_rate(&self) -> f64 {
        self.epsilon
    }

    /// Runs CPU gradient steps on up to `threads` threads (1, the default, or 2): with 2 a
    /// helper thread runs the target network's forward pass beside the online network's, and
    /// each layer's weight gradient beside the gradient it passes down. Every kernel still
    /// runs single-threaded on the same data, so training gives **the same bits** as on one
    /// thread; only the wall time changes. Two threads are not always faster (on this
    /// project's virtual machines they were slower for minutes at a time), so every 4096
    /// steps the agent times 64 steps each way and runs the rest the faster way
    /// ([`two_thread_steps`](Self::two_thread_steps) says how often that was two). Worth it
    /// when a core is otherwise idle; the helper spins for about half a millisecond after its
    /// last job and then parks, so it takes no core while the caller does something else.
    /// Devices other than the CPU ignore it.
    ///
    /// Errors: `threads` other than 1 or 2 ([`DqnError::InvalidConfig`] naming
    /// `step_threads`), or the thread cannot be started ([`DqnError::Io`]).
    ///
    /// ```
    /// use dqn_core::{DqnAgent, DqnConfig};
    /// let cfg = DqnConfig { hidden_sizes: vec![8], ..DqnConfig::default() };
    /// let mut agent = DqnAgent::new(2, 3, cfg).unwrap();
    /// agent.set_step_threads(2).unwrap();
    /// assert_eq!(agent.step_threads(), 2);
    /// assert!(agent.set_step_threads(3).is_err());
    /// ```
    pub fn set_step_threads(&mut self, threads: usize) -> Result<(), DqnError> {
        match threads {
            1 => {
                self.step_helper = None;
                self.step_chooser = Chooser::default();
            }
            2 => {
                if self.step_helper.is_none() {
                    let h = Helper::new(self.config.flush_denormals).map_err(|source| {
                        DqnError::Io {
                            path: "<thread dqn-step>".into(),
                            source,
                        }
                    })?;
                    self.step_helper = Some(h);
                    self.step_chooser = Chooser::default();
                }
            }
            n => {
                return Err(DqnError::config(
                    "step_threads",
                    format!("must be 1 or 2, got {n}"),
                ));
            }
        }
        Ok(())
    }

    /// Threads per CPU gradient step at most ([`set_step_threads`](Self::set_step_threads)).
    pub fn step_threads(&self) -> usize {
        if self.step_helper.is_some() { 2 } else { 1 }
    }

    /// Of the CPU gradient steps since [`set_step_threads`](Self::set_step_threads)`(2)`, how
    /// many ran on two threads, and how many in all (`(0, 0)` on one thread).
    pub fn two_thread_steps(&self) -> (u64, u64) {
        self.step_chooser.counts()
    }

    /// Loss of the most recent gradient step.
    pub fn last_loss(&self) -> Option<f32> {
        self.last_loss
    }

    /// Ticks the ε schedule once ([`observe`](Self::observe) does this automatically).
    pub fn advance_exploration(&mut self) {
        self.exploration_ticks += 1;
        self.epsilon = self.config.exploration.epsilon_at(self.exploration_ticks);
    }

    fn check_obs(&self, obs: &[f32], what: &'static str) -> Result<(), DqnError> {
        if obs.len() != self.obs_dim {
            return Err(DqnError::ObsDim {
                expected: self.obs_dim,
                got: obs.len(),
            });
        }
        if !obs.iter().all(|v| v.is_finite()) {
            return Err(DqnError::NonFinite { what });
        }
        Ok(())
    }

    fn forward_host(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>, DqnError> {
        let _g = DenormalGuard::new(self.config.flush_denormals);
        let x = Tensor::f_from_slice(obs)?
            .f_view([rows as i64, self.obs_dim as i64])?
            .f_to_device(self.device)?;
        let q = tch::no_grad(|| self.online.forward_nograd(&x))?;
        let q = q.f_to_device(Device::Cpu)?.f_to_kind(Kind::Float)?;
        let n = rows * self.n_actions;
        let mut out = vec![0f32; n];
        q.f_copy_data(&mut out, n)?;
        Ok(out)
    }

    /// Q-values of the online network for one observation.
    pub fn q_values(&self, obs: &[f32]) -> Result<Vec<f32>, DqnError> {
        self.check_obs(obs, "obs")?;
        self.forward_host(obs, 1)
    }

    /// Q-values for `obs.len() / obs_dim` observations laid out row-major; returns
    /// `[rows][n_actions]` row-major.
    pub fn q_values_batch(&self, obs: &[f32]) -> Result<Vec<f32>, DqnError> {
        if obs.is_empty() || !obs.len().is_multiple_of(self.obs_dim) {
            return Err(DqnError::ObsDim {
                expected: self.obs_dim,
                got: obs.len(),
            });
        }
        if !obs.iter().all(|v| v.is_finite()) {
            return Err(DqnError::NonFinite { what: "obs" });
        }
        self.forward_host(obs, obs.len() / self.obs_dim)
    }

    /// Greedy actions for a row-major batch of observations (see
    /// [`q_values_batch`](Self::q_values_batch)); first maximum on ties.
    pub fn greedy_actions_batch(&self, obs: &[f32]) -> Result<Vec<usize>, DqnError> {
        let q = self.q_values_batch(obs)?;
        Ok(q.chunks(self.n_actions).map(argmax_first).collect())
    }

    /// The action with the largest online Q-value (the first one on ties).
    pub fn greedy_action(&self, obs: &[f32]) -> Result<usize, DqnError> {
        Ok(argmax_first(&self.q_values(obs)?))
    }

    /// ε-greedy action with the current ε, drawing from the agent's exploration RNG: with
    /// probability ε a uniformly random action, else [`greedy_action`](Self::greedy_action).
    /// Does not tick the ε schedule.
    pub fn act(&mut self, obs: &[f32]) -> Result<usize, DqnError> {
        self.check_obs(obs, "obs")?;
        let u: f64 = self.rng.random();
        if u < self.epsilon {
            Ok(self.rng.random_range(0..self.n_actions))
        } else if self.device == Device::Cpu {
            Ok(argmax_first(self.q_values_preallocated(obs)?))
        } else {
            self.greedy_action(obs)
        }
    }

    /// [`q_values`](Self::q_values) on the CPU into buffers made once: the same kernels and
    /// bits without the five allocations per call (checked by `act`'s caller).
    fn q_values_preallocated(&mut self, obs: &[f32]) -> Result<&[f32], DqnError> {
        let _g = DenormalGuard::new(self.config.flush_denormals);
        let _ng = tch::no_grad_guard();
        if self.act_buffers.is_none() {
            let zeros = |n: usize| Tensor::f_zeros([1, n as i64], (Kind::Float, Device::Cpu));
            let outs = self.online.shape()[1..]
                .iter()
                .map(|&n| zeros(n))
                .collect::<Result<Vec<_>, _>>()?;
            self.act_buffers = Some((zeros(self.obs_dim)?, outs));
        }
        let (x, outs) = self.act_buffers.as_mut().expect("made above");
        // SAFETY: `x` and `outs` are this agent's own contiguous f32 CPU tensors of the
        // shapes made above (the `_out` kernel keeps them); no other slice of them is alive.
        unsafe { cpu_slice_mut(x) }.copy_from_slice(obs);
        self.online.forward_rows_into(x, outs)?;
        Ok(unsafe { cpu_slice(outs.last().expect("a layer")) })
    }

    /// Stores a transition in the replay buffer only (no step counting, no training).
    pub fn push(&mut self, t: Transition) -> Result<(), DqnError> {
        if t.action >= self.n_actions {
            return Err(DqnError::ActionOutOfRange {
                action: t.action,
                n_actions: self.n_actions,
            });
        }
        self.buffer.push(t)
    }

    /// Stores a transition and advances the schedule by one step:
    ///
    /// 1. push into the buffer (errors leave the agent unchanged);
    /// 2. `num_steps += 1`, and one ε tick with [`ExplorationClock::Observations`];
    /// 3. if the buffer holds `≥ max(learning_starts, batch_size)` transitions and
    ///    `num_steps % train_freq == 0`: `gradient_steps` calls of [`train_step`](Self::train_step);
    /// 4. if `target_update_unit == Steps` and `num_steps % target_update_interval == 0`:
    ///    [`update_target`](Self::update_target).
    pub fn observe(&mut self, t: Transition) -> Result<(), DqnError> {
        self.push(t)?;
        self.num_steps += 1;
        if self.config.exploration_clock == ExplorationClock::Observations {
            self.advance_exploration();
        }
        let c = &self.config;
        if self.ready() && self.num_steps.is_multiple_of(c.train_freq as u64) {
            for _ in 0..self.config.gradient_steps {
                self.train_step()?;
            }
        }
        if self.config.target_update_unit == TargetUpdateUnit::Steps
            && self
                .num_steps
                .is_multiple_of(self.config.target_update_interval as u64)
        {
            self.update_target()?;
        }
        Ok(())
    }

    fn ready(&self) -> bool {
        self.buffer.len() >= self.config.learning_starts.max(self.config.batch_size)
    }

    /// One gradient step on a uniformly sampled minibatch, if the buffer holds at least
    /// `max(learning_starts, batch_size)` transitions; returns the loss (`None` when not
    /// ready). With [`ExplorationClock::GradientSteps`] it ticks ε, and with
    /// [`TargetUpdateUnit::GradientSteps`] it updates the target every
    /// `target_update_interval` gradient steps.
    ///
    /// Target: `r + γ (1 − terminated) max_a Q⁻(s', a)`, or with Double DQN
    /// `r + γ (1 − terminated) Q⁻(s', argmax_a Q(s', a))`. Truncated transitions bootstrap.
    pub fn train_step(&mut self) -> Result<Option<f32>, DqnError> {
        if !self.ready() {
            return Ok(None);
        }
        let _g = DenormalGuard::new(self.config.flush_denormals);
        match self.config.replay_sampling {
            ReplaySampling::WithReplacement => self.buffer.sample_into(
                self.config.batch_size,
                &mut self.replay_rng,
                &mut self.batch,
            )?,
            ReplaySampling::WithoutReplacement => self.buffer.sample_distinct_into(
                self.config.batch_size,
                &mut self.replay_rng,
                &mut self.batch,
            )?,
        }
        let gamma = self.config.gamma as f32;
        self.discount.clear();
        self.discount
            .extend(self.batch.terminated.iter().map(|&d| gamma * (1.0 - d)));
        #[cfg(test)]
        let cpu = self.device == Device::Cpu && !self.tensor_path;
        #[cfg(not(test))]
        let cpu = self.device == Device::Cpu;
        // With a helper, the chooser says whether this step uses it, and times it.
        let chosen = cpu && self.step_helper.is_some();
        let use_helper = chosen && self.step_chooser.pick();
        let started = chosen.then(std::time::Instant::now);
        let (loss_v, grad) = if cpu {
            let bs = self.batch.batch_size;
            if self.cpu_step.as_ref().map(CpuStep::batch_size) != Some(bs) {
                self.cpu_step = Some(CpuStep::new(self.online.shape(), bs)?);
            }
            let step = self.cpu_step.as_mut().expect("made above");
            let _ng = tch::no_grad_guard();
            let loss = step.run(
                &mut self.online,
                &self.target,
                &self.batch,
                &self.discount,
                &self.config,
                self.step_helper.as_ref().filter(|_| use_helper),
            )?;
            (loss, self.online.grad_flat()?.shallow_clone())
        } else {
            self.tensor_step()?
        };
        self.optim.step(
            self.online.params(),
            &grad,
            self.config.max_grad_norm,
            self.step_helper.as_ref().filter(|_| use_helper),
        )?;
        if let Some(t) = started {
            self.step_chooser.record(t.elapsed().as_secs_f64());
        }
        self.num_updates += 1;
        self.last_loss = Some(loss_v);
        if self.config.exploration_clock == ExplorationClock::GradientSteps {
            self.advance_exploration();
        }
        if self.config.target_update_unit == TargetUpdateUnit::GradientSteps
            && self
                .num_updates
                .is_multiple_of(self.config.target_update_interval as u64)
        {
            self.update_target()?;
        }
        Ok(Some(loss_v))
    }

    /// The gradient step's forward and backward pass with one libtorch tensor per
    /// intermediate: the path on devices other than the CPU, and the reference the CPU step
    /// ([`CpuStep`]) is tested against. Returns the loss and the flat gradient.
    fn tensor_step(&mut self) -> Result<(f32, Tensor), DqnError> {
        let b = &self.batch;
        let bs = b.batch_size;
        let d = self.obs_dim;
        // Feature-major (`[obs_dim, batch]`) observations for the training forward passes.
        transpose_into(&b.obs, bs, d, &mut self.obs_t);
        transpose_into(&b.next_obs, bs, d, &mut self.next_obs_t);
        let dev = self.device;
        let to_dev = |t: Tensor| -> Result<Tensor, DqnError> {
            if dev == Device::Cpu {
                Ok(t)
            } else {
                Ok(t.f_to_device(dev)?)
            }
        };
        let (bs, d) = (bs as i64, d as i64);
        let obs_t = to_dev(Tensor::f_from_slice(&self.obs_t)?.f_view([d, bs])?)?;
        let next_obs_t = to_dev(Tensor::f_from_slice(&self.next_obs_t)?.f_view([d, bs])?)?;
        let actions = to_dev(Tensor::f_from_slice(&b.actions)?.f_view([1, bs])?)?;
        let rewards = to_dev(Tensor::f_from_slice(&b.rewards)?.f_view([1, bs])?)?;
        let discount = to_dev(Tensor::f_from_slice(&self.discount)?.f_view([1, bs])?)?;

        let _ng = tch::no_grad_guard();
        // All `[n_actions, batch]` / `[1, batch]` below.
        let next_q = self.target.forward_t(&next_obs_t)?;
        let next_v = if self.config.double_dqn {
            let a = self.online.forward_t(&next_obs_t)?.f_argmax(0, true)?;
            next_q.f_gather(0, &a, false)?
        } else {
            next_q.f_amax([0i64].as_slice(), true)?
        };
        let td_target = rewards.f_addcmul(&discount, &next_v)?;
        let (inputs, q_all) = self.online.forward_train_t(&obs_t, true)?;
        let q = q_all.f_gather(0, &actions, false)?;
        let diff = q.f_sub(&td_target)?;
        // Loss and its derivative with respect to the selected Q-values (mean reduction).
        let (loss, d_q) = match self.config.loss {
            LossKind::Mse => (
                diff.f_square()?.f_mean(Kind::Float)?,
                diff.f_mul_scalar(2.0 / bs as f64)?,
            ),
            LossKind::Huber => (
                q.f_huber_loss(&td_target, Reduction::Mean, 1.0)?,
                diff.f_clamp(-1.0, 1.0)?.f_mul_scalar(1.0 / bs as f64)?,
            ),
        };
        let d_out = q_all.f_zeros_like()?.f_scatter(0, &actions, &d_q)?;
        let grad = self.online.backward_t(&inputs, &d_out)?.shallow_clone();
        Ok((loss.f_double_value(&[])? as f32, grad))
    }

    /// Updates the target network from the online one: a hard copy when `tau == 1`, else the
    /// Polyak average `θ⁻ ← τ θ + (1 − τ) θ⁻`.
    ///
    /// With [`TargetUpdateUnit::Manual`] this is the only way the target changes, e.g. call it
    /// at the end of every C-th episode.
    pub fn update_target(&mut self) -> Result<(), DqnError> {
        if self.config.tau >= 1.0 {
            self.target.copy_from(&self.online)?;
        } else {
            self.target
                .soft_update_from(&self.online, self.config.tau)?;
        }
        self.num_target_updates += 1;
        Ok(())
    }

    /// Exports the online network to the torch-free [`plain_mlp::PlainMlp`] (same layer order,
    /// weights and activation) for fast single-observation rollouts.
    pub fn to_plain_mlp(&self) -> Result<plain_mlp::PlainMlp, DqnError> {
        self.online.to_plain()
    }

    /// Online parameters flattened in storage order (`net.0.weight`, `net.0.bias`, ...).
    pub fn online_parameters(&self) -> Result<Vec<f32>, DqnError> {
        self.online.flat_values()
    }

    /// Target parameters flattened in storage order.
    pub fn target_parameters(&self) -> Result<Vec<f32>, DqnError> {
        self.target.flat_values()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ActivationKind, Exploration, OptimizerKind};

    /// Trains three agents of one seed on one transition stream: the CPU step on one thread,
    /// the tensor path, and the CPU step on two threads; returns their online parameter
    /// vectors and loss series in that order.
    fn three_paths(cfg: DqnConfig, obs_dim: usize, n_actions: usize) -> [(Vec<f32>, Vec<f32>); 3] {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let stream: Vec<Transition> = (0..600)
            .map(|_| Transition {
                obs: (0..obs_dim).map(|_| rng.random_range(-2.0..2.0)).collect(),
                action: rng.random_range(0..n_actions),
                reward: rng.random_range(-3.0..1.0),
                next_obs: (0..obs_dim).map(|_| rng.random_range(-2.0..2.0)).collect(),
                terminated: rng.random_bool(0.1),
                truncated: false,
            })
            .collect();
        // Two threads: the chooser runs steps 64-127 of every 4096 on two threads whichever
        // way is faster, so ~540 steps here include at least 64 two-thread ones.
        [(false, 1), (true, 1), (false, 2)].map(|(tensor_path, threads)| {
            let mut agent = DqnAgent::new(obs_dim, n_actions, cfg.clone()).unwrap();
            agent.tensor_path = tensor_path;
            agent.set_step_threads(threads).unwrap();
            let mut losses = Vec::new();
            for t in &stream {
                agent.observe(t.clone()).unwrap();
                losses.extend(agent.last_loss());
            }
            (agent.online_parameters().unwrap(), losses)
        })
    }

    #[test]
    fn act_gives_the_q_values_bits_of_the_allocating_forward_pass() {
        for activation in [ActivationKind::Relu, ActivationKind::Tanh] {
            let cfg = DqnConfig {
                batch_size: 16,
                learning_starts: 16,
                hidden_sizes: vec![32, 16],
                learning_rate: 1e-2,
                activation,
                exploration: Exploration::Constant { epsilon: 0.0 },
                seed: 5,
                ..DqnConfig::default()
            };
            let mut agent = DqnAgent::new(6, 5, cfg).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let mut obs = || -> Vec<f32> { (0..6).map(|_| rng.random_range(-3.0..3.0)).collect() };
            for _ in 0..300 {
                let (o, n) = (obs(), obs());
                let action = agent.act(&o).unwrap();
                agent
                    .observe(Transition {
                        obs: o,
                        action,
                        reward: 1.0,
                        next_obs: n,
                        terminated: false,
                        truncated: false,
                    })
                    .unwrap();
            }
            for _ in 0..1000 {
                let o = obs();
                let reference = agent.q_values(&o).unwrap();
                let fast = agent.q_values_preallocated(&o).unwrap().to_vec();
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert!(
                    bits(&fast) == bits(&reference),
                    "{activation:?}: {fast:?} {reference:?}"
                );
                assert_eq!(agent.act(&o).unwrap(), agent.greedy_action(&o).unwrap());
            }
        }
    }

    #[test]
    fn cpu_step_is_bit_identical_to_the_tensor_step_on_one_and_two_threads() {
        let mut cases = 0;
        for batch_size in [64, 32, 50] {
            for loss in [LossKind::Huber, LossKind::Mse] {
                for double_dqn in [false, true] {
                    for (activation, optimizer) in [
                        (ActivationKind::Relu, OptimizerKind::Adam),
                        (ActivationKind::Tanh, OptimizerKind::RmsProp),
                    ] {
                        let cfg = DqnConfig {
                            batch_size,
                            learning_starts: batch_size,
                            buffer_size: 400,
                            hidden_sizes: vec![32, 16],
                            learning_rate: 1e-3,
                            target_update_interval: 50,
                            exploration: Exploration::Constant { epsilon: 0.1 },
                            loss,
                            double_dqn,
                            activation,
                            optimizer,
                            seed: 3,
                            // MXCSR is per thread: the helper must set it too.
                            flush_denormals: batch_size == 50,
                            ..DqnConfig::default()
                        };
                        let [(fast, fast_loss), (reference, ref_loss), (two, two_loss)] =
                            three_paths(cfg, 6, 5);
                        let what = format!("{batch_size} {loss:?} {double_dqn} {activation:?}");
                        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert!(bits(&two) == bits(&fast), "{what}: two threads differ");
                        assert!(
                            bits(&two_loss) == bits(&fast_loss),
                            "{what}: two threads' losses"
                        );
                        assert_eq!(fast.len(), reference.len());
                        let differ = fast
                            .iter()
                            .zip(&reference)
                            .filter(|(a, b)| a.to_bits() != b.to_bits())
                            .count();
                        assert_eq!(differ, 0, "{what}: {differ} parameters differ");
                        assert_eq!(fast_loss.len(), ref_loss.len(), "{what}");
                        assert!(fast_loss.len() > 500, "{what}");
                        for (a, b) in fast_loss.iter().zip(&ref_loss) {
                            assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{what}: {a} {b}");
                        }
                        cases += 1;
                    }
                }
            }
        }
        assert_eq!(cases, 24);
    }
}
