//! Hyperparameters: [`DqnConfig`] and its enums.

use serde::{Deserialize, Serialize};

use crate::DqnError;

/// ε-greedy exploration schedule, indexed by the number of exploration ticks `k`
/// (one tick per [`DqnAgent::advance_exploration`](crate::DqnAgent::advance_exploration), which
/// [`DqnAgent::observe`](crate::DqnAgent::observe) calls once per observed transition).
///
/// ```
/// use dqn_core::Exploration;
/// let lin = Exploration::Linear { initial: 1.0, final_eps: 0.1, decay_steps: 10 };
/// assert_eq!(lin.epsilon_at(0), 1.0);
/// assert!((lin.epsilon_at(5) - 0.55).abs() < 1e-12);
/// assert_eq!(lin.epsilon_at(1000), 0.1);
/// let exp = Exploration::Exponential { initial: 0.05, final_eps: 0.0, decay: 1e-5 };
/// assert!((exp.epsilon_at(1) - 0.05 * (1.0 - 1e-5)).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exploration {
    /// `ε_k = epsilon` for all `k` (the paper's driving agent: 0.1).
    Constant {
        /// The exploration rate, in `[0, 1]`.
        epsilon: f64,
    },
    /// Linear interpolation from `initial` to `final_eps` over `decay_steps` ticks, then
    /// constant (Stable-Baselines3's schedule, with the fraction given as a tick count).
    /// `decay_steps = 0` means `final_eps` from the start.
    Linear {
        /// ε at tick 0.
        initial: f64,
        /// ε from tick `decay_steps` on.
        final_eps: f64,
        /// Length of the ramp in ticks.
        decay_steps: u64,
    },
    /// Multiplicative decay `ε_k = max(final_eps, initial · (1 − decay)^k)`.
    ///
    /// The paper's target-selection agent uses `initial = 0.05`, `decay = 1e-5` per decision
    /// ([`DqnConfig::paper_selection`]). For small `decay` this equals
    /// `initial · exp(−decay · k)` to within `O(decay²·k)`.
    Exponential {
        /// ε at tick 0.
        initial: f64,
        /// Floor.
        final_eps: f64,
        /// Relative decrease per tick, in `[0, 1)`.
        decay: f64,
    },
}

impl Exploration {
    /// The linear schedule that falls by `per_tick` per tick from `initial` to the floor
    /// `final_eps` (the paper authors' agent: 5e-7 per learning step to 0.01).
    ///
    /// ```
    /// use dqn_core::Exploration;
    /// let e = Exploration::linear_by(0.05, 0.01, 1e-5).unwrap();
    /// assert!((e.epsilon_at(1000) - 0.04).abs() < 1e-12);
    /// assert_eq!(e.epsilon_at(10_000), 0.01);
    /// assert!(Exploration::linear_by(0.05, 0.01, 0.0).is_err());
    /// ```
    pub fn linear_by(initial: f64, final_eps: f64, per_tick: f64) -> Result<Self, DqnError> {
        if !(per_tick.is_finite() && per_tick > 0.0) {
            return Err(DqnError::config(
                "exploration",
                format!("the linear decay per tick must be finite and > 0, got {per_tick}"),
            ));
        }
        let span = initial - final_eps;
        if !(span.is_finite() && span >= 0.0) {
            return Err(DqnError::config(
                "exploration",
                format!("initial ε {initial} must be finite and ≥ the floor {final_eps}"),
            ));
        }
        let ticks = (span / per_tick).ceil();
        if ticks > u64::MAX as f64 {
            return Err(DqnError::config(
                "exploration",
                format!(
                    "a ramp of {ticks:.3e} ticks (from {initial} to {final_eps} by {per_tick:e} \
                     per tick) is longer than a u64 counts"
                ),
            ));
        }
        let e = Exploration::Linear {
            initial,
            final_eps,
            decay_steps: ticks as u64,
        };
        e.validate()?;
        Ok(e)
    }

    /// The exploration rate after `k` ticks.
    pub fn epsilon_at(&self, k: u64) -> f64 {
        match *self {
            Exploration::Constant { epsilon } => epsilon,
            Exploration::Linear {
                initial,
                final_eps,
                decay_steps,
            } => {
                if decay_steps == 0 || k >= decay_steps {
                    final_eps
                } else {
                    initial + (final_eps - initial) * (k as f64 / decay_steps as f64)
                }
            }
            Exploration::Exponential {
                initial,
                final_eps,
                decay,
            } => {
                // powf keeps this O(1) for any k; exact for k = 0.
                let v = initial * (1.0 - decay).powf(k as f64);
                v.max(final_eps)
            }
        }
    }

    fn validate(&self) -> Result<(), DqnError> {
        let unit = |name: &'static str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(DqnError::config(
                    name,
                    format!("must be in [0, 1], got {v}"),
                ))
            }
        };
        match *self {
            Exploration::Constant { epsilon } => unit("exploration.epsilon", epsilon),
            Exploration::Linear {
                initial, final_eps, ..
            } => {
                unit("exploration.initial", initial)?;
                unit("exploration.final_eps", final_eps)
            }
            Exploration::Exponential {
                initial,
                final_eps,
                decay,
            } => {
                unit("exploration.initial", initial)?;
                unit("exploration.final_eps", final_eps)?;
                if (0.0..1.0).contains(&decay) {
                    Ok(())
                } else {
                    Err(DqnError::config(
                        "exploration.decay",
                        format!("must be in [0, 1), got {decay}"),
                    ))
                }
            }
        }
    }
}

/// Nonlinearity between the Q-network's hidden layers (none after the output layer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActivationKind {
    /// `max(0, x)`.
    #[default]
    Relu,
    /// `tanh(x)`.
    Tanh,
}

impl From<ActivationKind> for plain_mlp::Activation {
    fn from(a: ActivationKind) -> Self {
        match a {
            ActivationKind::Relu => plain_mlp::Activation::Relu,
            ActivationKind::Tanh => plain_mlp::Activation::Tanh,
        }
    }
}

/// Optimiser, with PyTorch's default hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    /// Adam, `β = (0.9, 0.999)`, `eps = 1e-8`, no weight decay (`torch.optim.Adam` defaults).
    #[default]
    Adam,
    /// RMSprop, `α = 0.99`, `eps = 1e-8`, no momentum, not centred (`torch.optim.RMSprop`
    /// defaults).
    RmsProp,
}

/// Temporal-difference loss (mean over the batch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossKind {
    /// Mean squared error.
    Mse,
    /// Huber with `δ = 1` (`smooth_l1_loss`, Stable-Baselines3's default).
    #[default]
    Huber,
}

/// Where the networks live.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    /// The CPU (default; the only device the test suite covers).
    #[default]
    Cpu,
    /// CUDA device with this index; agent construction fails with
    /// [`DqnError::DeviceUnavailable`] when there is no such device.
    Cuda(usize),
    /// CUDA device 0 when available, else CPU.
    Auto,
}

impl DeviceChoice {
    /// Resolves to a tch device, checking availability.
    pub fn resolve(self) -> Result<tch::Device, DqnError> {
        match self {
            DeviceChoice::Cpu => Ok(tch::Device::Cpu),
            DeviceChoice::Auto => Ok(tch::Device::cuda_if_available()),
            DeviceChoice::Cuda(i) => {
                let n = tch::Cuda::device_count();
                if (i as i64) < n {
                    Ok(tch::Device::Cuda(i))
                } else {
                    Err(DqnError::DeviceUnavailable(format!(
                        "CUDA device {i} requested, {n} available"
                    )))
                }
            }
        }
    }
}

/// What drives target-network updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetUpdateUnit {
    /// [`DqnAgent::observe`](crate::DqnAgent::observe) calls
    /// [`update_target`](crate::DqnAgent::update_target) every `target_update_interval`
    /// observed steps (Stable-Baselines3 semantics).
    #[default]
    Steps,
    /// Never automatic: the caller calls
    /// [`update_target`](crate::DqnAgent::update_target) itself, e.g. every C episodes.
    /// `target_update_interval` is then ignored.
    Manual,
    /// Every `target_update_interval` *gradient* steps, counted by
    /// [`num_updates`](crate::DqnAgent::num_updates) (the paper authors' agent: a hard copy
    /// every 1000 learning steps; the networks start equal, which is their copy at step 0).
    GradientSteps,
}

/// What advances the ε schedule by one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExplorationClock {
    /// Every observed transition ([`DqnAgent::observe`](crate::DqnAgent::observe);
    /// Stable-Baselines3's convention).
    #[default]
    Observations,
    /// Every gradient step ([`DqnAgent::train_step`](crate::DqnAgent::train_step) that
    /// trained): the paper authors' agent, whose ε falls per learning step.
    GradientSteps,
}

/// How a minibatch is drawn from the replay buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplaySampling {
    /// Uniformly with replacement (Stable-Baselines3).
    #[default]
    WithReplacement,
    /// Uniformly without replacement: `batch_size` distinct transitions (the paper authors'
    /// agent, `random.sample`).
    WithoutReplacement,
}

/// All DQN hyperparameters, serialisable, with Stable-Baselines3 names where SB3 has the field.
///
/// `Default` follows SB3's `DQN` defaults except where noted on a field. The two paper presets
/// are [`DqnConfig::paper_driving`] and [`DqnConfig::paper_selection`].
///
/// ```
/// let mut c = dqn_core::DqnConfig::default();
/// assert!(c.validate().is_ok());
/// c.batch_size = 0;
/// assert!(c.validate().is_err());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DqnConfig {
    /// Optimiser step size (SB3 default 1e-4). Finite and > 0.
    pub learning_rate: f64,
    /// Replay-buffer capacity in transitions (SB3 default 1e6; memory is allocated as the
    /// buffer fills, not up front).
    pub buffer_size: usize,
    /// No gradient step before the buffer holds this many transitions (SB3 default 100).
    /// At most `buffer_size`.
    pub learning_starts: usize,
    /// Minibatch size (SB3 default 32). In `1..=buffer_size`.
    pub batch_size: usize,
    /// Discount factor in `[0, 1]` (SB3 default 0.99).
    pub gamma: f64,
    /// Train every this many observed steps (SB3 default 4). ≥ 1.
    pub train_freq: usize,
    /// Gradient steps per training round (SB3 default 1). ≥ 1.
    pub gradient_steps: usize,
    /// Target update every this many observed steps when
    /// `target_update_unit == Steps` (SB3 default 10 000). ≥ 1.
    pub target_update_interval: usize,
    /// Soft-update coefficient in `(0, 1]`: `θ⁻ ← τ θ + (1 − τ) θ⁻`; `1.0` is a hard copy
    /// (SB3 default).
    pub tau: f64,
    /// ε-greedy schedule (default: linear 1.0 → 0.05 over 100 000 ticks; SB3 expresses the
    /// ramp as a fraction of the total run instead).
    pub exploration: Exploration,
    /// Hidden-layer widths (SB3 default `[64, 64]`); each ≥ 1, may be empty (linear Q).
    pub hidden_sizes: Vec<usize>,
    /// Nonlinearity between layers.
    pub activation: ActivationKind,
    /// Optimiser.
    pub optimizer: OptimizerKind,
    /// TD loss.
    pub loss: LossKind,
    /// Clip the global gradient L2 norm to this value (SB3 default `Some(10.0)`); `None`
    /// disables clipping.
    pub max_grad_norm: Option<f64>,
    /// Double DQN targets: the online network picks the next action, the target network
    /// evaluates it.
    pub double_dqn: bool,
    /// Seed for weight initialisation, exploration and replay sampling (and `tch::manual_seed`).
    pub seed: u64,
    /// Device for the networks.
    pub device: DeviceChoice,
    /// Automatic (`Steps`, `GradientSteps`) or caller-driven (`Manual`) target updates.
    pub target_update_unit: TargetUpdateUnit,
    /// What ticks the ε schedule (default: every observed transition).
    pub exploration_clock: ExplorationClock,
    /// Minibatches with or without replacement (default: with).
    pub replay_sampling: ReplaySampling,
    /// Set the x86 FTZ/DAZ flags (flush denormals to zero) on the calling thread for the
    /// duration of each gradient step and forward pass, restoring them afterwards. No effect on
    /// other architectures or on CUDA kernels. Default `false`.
    pub flush_denormals: bool,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            learning_rate: 1e-4,
            buffer_size: 1_000_000,
            learning_starts: 100,
            batch_size: 32,
            gamma: 0.99,
            train_freq: 4,
            gradient_steps: 1,
            target_update_interval: 10_000,
            tau: 1.0,
            exploration: Exploration::Linear {
                initial: 1.0,
                final_eps: 0.05,
                decay_steps: 100_000,
            },
            hidden_sizes: vec![64, 64],
            activation: ActivationKind::Relu,
            optimizer: OptimizerKind::Adam,
            loss: LossKind::Huber,
            max_grad_norm: Some(10.0),
            double_dqn: false,
            seed: 0,
            device: DeviceChoice::Cpu,
            target_update_unit: TargetUpdateUnit::Steps,
            exploration_clock: ExplorationClock::Observations,
            replay_sampling: ReplaySampling::WithReplacement,
            flush_denormals: false,
        }
    }
}

impl DqnConfig {
    /// The paper's driving column (Table "Hyperparameters", n = 1, m = 1): network 6-128-64-25
    /// (ReLU), learning rate 1e-4, batch 64, γ = 0.99, constant ε = 0.1, buffer 10,000 with a
    /// minimum of 1,000, target update C = 1, one gradient step per environment step.
    ///
    /// The paper does not say what C counts, nor the loss or optimiser: this preset uses Adam and
    /// MSE, and [`TargetUpdateUnit::Manual`] — the caller synchronises the target every C = 1
    /// *episodes* (`target_update_interval` records C).
    pub fn paper_driving() -> Self {
        DqnConfig {
            learning_rate: 1e-4,
            buffer_size: 10_000,
            learning_starts: 1_000,
            batch_size: 64,
            gamma: 0.99,
            train_freq: 1,
            gradient_steps: 1,
            target_update_interval: 1,
            tau: 1.0,
            exploration: Exploration::Constant { epsilon: 0.1 },
            hidden_sizes: vec![128, 64],
            loss: LossKind::Mse,
            max_grad_norm: None,
            target_update_unit: TargetUpdateUnit::Manual,
            ..DqnConfig::default()
        }
    }

    /// The paper's target-selection column (n = 1, m = 5): network 12-512-256-5 (hidden
    /// `[512, 256]`, ReLU), learning rate 1e-4, batch 32, γ = 0.99, ε = 0.05 decaying by 1e-5 per
    /// observed transition (`max(0, 0.05·(1 − 1e-5)^k)`), buffer 50,000 with a minimum of 1,000,
    /// target update C = 10 (episodes, [`TargetUpdateUnit::Manual`], as for the driving preset).
    /// Adam and MSE are this crate's choices.
    pub fn paper_selection() -> Self {
        DqnConfig {
            learning_rate: 1e-4,
            buffer_size: 50_000,
            learning_starts: 1_000,
            batch_size: 32,
            gamma: 0.99,
            train_freq: 1,
            gradient_steps: 1,
            target_update_interval: 10,
            tau: 1.0,
            exploration: Exploration::Exponential {
                initial: 0.05,
                final_eps: 0.0,
                decay: 1e-5,
            },
            hidden_sizes: vec![512, 256],
            loss: LossKind::Mse,
            max_grad_norm: None,
            target_update_unit: TargetUpdateUnit::Manual,
            ..DqnConfig::default()
        }
    }

    /// Checks every field; the first problem found is returned as
    /// [`DqnError::InvalidConfig`].
    pub fn validate(&self) -> Result<(), DqnError> {
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(DqnError::config(
                "learning_rate",
                format!("must be finite and > 0, got {}", self.learning_rate),
            ));
        }
        if self.buffer_size == 0 {
            return Err(DqnError::config("buffer_size", "must be at least 1"));
        }
        if self.batch_size == 0 {
            return Err(DqnError::config("batch_size", "must be at least 1"));
        }
        if self.batch_size > self.buffer_size {
            return Err(DqnError::config(
                "batch_size",
                format!(
                    "{} exceeds buffer_size {}",
                    self.batch_size, self.buffer_size
                ),
            ));
        }
        if self.learning_starts > self.buffer_size {
            return Err(DqnError::config(
                "learning_starts",
                format!(
                    "{} exceeds buffer_size {}",
                    self.learning_starts, self.buffer_size
                ),
            ));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(DqnError::config(
                "gamma",
                format!("must be in [0, 1], got {}", self.gamma),
            ));
        }
        if self.train_freq == 0 {
            return Err(DqnError::config("train_freq", "must be at least 1"));
        }
        if self.gradient_steps == 0 {
            return Err(DqnError::config("gradient_steps", "must be at least 1"));
        }
        if self.target_update_unit != TargetUpdateUnit::Manual && self.target_update_interval == 0 {
            return Err(DqnError::config(
                "target_update_interval",
                "must be at least 1 (or use target_update_unit = manual)",
            ));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(DqnError::config(
                "tau",
                format!("must be in (0, 1], got {}", self.tau),
            ));
        }
        self.exploration.validate()?;
        if let Some(i) = self.hidden_sizes.iter().position(|&h| h == 0) {
            return Err(DqnError::config(
                "hidden_sizes",
                format!("layer {i} has width 0"),
            ));
        }
        if let Some(n) = self.max_grad_norm
            && !(n.is_finite() && n > 0.0)
        {
            return Err(DqnError::config(
                "max_grad_norm",
                format!("must be finite and > 0, got {n}"),
            ));
        }
        Ok(())
    }
}
