//! # dqn-core
//!
//! A generic, reusable Deep Q-Network for any discrete-action problem, on libtorch via
//! [`tch`]. Nothing here knows about a particular environment.
//!
//! * [`DqnAgent`] — online and target MLP Q-networks (stable PyTorch-style names
//!   `net.0.weight`, `net.0.bias`, `net.2.weight`, …), Adam or RMSprop, MSE or Huber loss,
//!   optional gradient-norm clipping and Double DQN, hard or soft (τ) target updates, ε-greedy
//!   exploration, checkpoints and export to the torch-free [`plain_mlp::PlainMlp`].
//! * [`ReplayBuffer`] — fixed-capacity ring with uniform, seeded sampling; `terminated` and
//!   `truncated` stored apart (truncation bootstraps); any number of agents may push into one
//!   buffer.
//! * [`DqnConfig`] — every hyperparameter in one serde struct with Stable-Baselines3 field
//!   names, `Default`, and presets for the paper's two networks.
//!
//! ```
//! use dqn_core::{DqnAgent, DqnConfig, Exploration, Transition};
//!
//! // A two-armed bandit: action 1 pays 1, action 0 pays 0.
//! let cfg = DqnConfig {
//!     learning_rate: 1e-2, buffer_size: 1_000, learning_starts: 32, batch_size: 32,
//!     train_freq: 1, target_update_interval: 50, hidden_sizes: vec![16],
//!     exploration: Exploration::Constant { epsilon: 0.5 }, seed: 1,
//!     ..DqnConfig::default()
//! };
//! let mut agent = DqnAgent::new(1, 2, cfg)?;
//! for _ in 0..300 {
//!     let a = agent.act(&[0.0])?;
//!     let t = Transition { obs: vec![0.0], action: a, reward: a as f32,
//!         next_obs: vec![0.0], terminated: true, truncated: false };
//!     agent.observe(t)?;
//! }
//! assert_eq!(agent.greedy_action(&[0.0])?, 1);
//! // The same greedy choice through the torch-free forward pass:
//! assert_eq!(agent.to_plain_mlp()?.argmax(&[0.0])?, 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Threads and speed
//!
//! The agent never changes libtorch's global thread count; for small networks one intra-op
//! thread (`tch::set_num_threads(1)`) is usually fastest and lets you run one agent per core.
//! All parameters of a network live in one flat tensor, so the optimiser, gradient clipping and
//! target updates are single passes (on the CPU the optimiser is a fused Rust loop). On the CPU
//! a gradient step also allocates nothing: its intermediates live in tensors made once per
//! batch size, and its element-wise part runs in Rust, with the same bits as a step built
//! from one libtorch tensor per intermediate (the path other devices take). Where a second
//! core is idle, [`DqnAgent::set_step_threads`]`(2)` runs the independent parts of each step
//! (the target network's forward pass beside the online network's, each layer's weight
//! gradient beside the gradient it passes down) on a helper thread: the same kernels on the
//! same data, so the same bits, in less wall time. The ε-greedy [`DqnAgent::act`] on the CPU
//! also runs into tensors made once.
#![warn(missing_docs)]

mod agent;
pub mod checkpoint;
mod config;
mod cpu_step;
mod error;
mod fork_join;
mod network;
mod replay;

pub use agent::DqnAgent;
pub use checkpoint::{CHECKPOINT_FORMAT, CheckpointMeta, checkpoint_paths, replay_path};
pub use config::{
    ActivationKind, DeviceChoice, DqnConfig, Exploration, ExplorationClock, LossKind,
    OptimizerKind, ReplaySampling, TargetUpdateUnit,
};
pub use error::DqnError;
pub use plain_mlp;
pub use replay::{Batch, REPLAY_FORMAT, ReplayBuffer, Transition};
pub use tch;
