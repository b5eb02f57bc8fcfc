//! # shepherd-rl
//!
//! Facade over the library crates of the workspace (and [`cli`], [`plot`], [`provenance`],
//! [`resume`], [`training`] for the examples):
//! - [`sim`]: the stochastic herder/target dynamics ([`shepherd_sim`]);
//! - [`env`](mod@env): Gymnasium-shaped environments, rewards, metrics, validation ([`shepherd_env`]);
//! - [`dqn`]: a generic DQN on libtorch ([`dqn_core`]);
//! - [`policy`]: the two-layer policy, heuristics and pretrained weights ([`shepherd_policy`]);
//! - [`mlp`]: the torch-free MLP forward pass the learned controllers run on (the `plain-mlp` crate).
//!
//! Five library crates in all; only `dqn-core` (and so this facade) needs libtorch.
#![warn(missing_docs)]

pub use dqn_core as dqn;
pub use shepherd_env as env;
pub use shepherd_env::plain_mlp as mlp;
pub use shepherd_policy as policy;
pub use shepherd_sim as sim;

pub mod cli;
pub mod herdability;
pub mod model_args;
pub mod plot;
pub mod provenance;
pub mod replay;
pub mod resume;
pub mod training;

/// The Rust snippets of the README's "Using the crates" section, compiled and run as doctests so
/// that they stay copy-pasteable.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
