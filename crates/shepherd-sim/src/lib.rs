//! # shepherd-sim
//!
//! The stochastic dynamics of *Emergent Cooperative Strategies for Multi-Agent Shepherding via
//! Reinforcement Learning* (Napolitano, Lama, De Lellis, di Bernardo): `n` herders that are single
//! integrators with bounded velocity, and `m` non-cohesive targets that follow a second-order
//! Langevin equation, repelled by nearby herders through a tanh kernel. Stepped exactly by the
//! paper's discrete equations (explicit Euler–Maruyama), in `f64`, from an explicitly passed RNG.
//!
//! - [`ModelParams`]: the paper's Table as `Default`, plus every convention it leaves open
//!   ([`Boundary`], [`SpeedClamp`], [`Integrator`], [`InteractionEval`]).
//! - [`State`]: `H`, `T`, `V`; [`InitialCondition`]: the initial-position laws.
//! - [`Simulator::step`]: one step (allocation-free once warm); [`Simulator::step_batch`]: many
//!   independent episodes in lockstep, bit-identical to stepping each alone;
//!   [`Simulator::interaction_field`]: the repulsion on every target, as the step computes it.
//! - [`Engine`]: [`Engine::Exact`] (the default, the reference bits) or [`Engine::Fast`] (the
//!   same model with a vectorised logistic kernel, [`fast`], weights within `1e-15`).
//! - [`batch`]: a third engine, [`batch::BatchSimulator`] stepping a [`batch::BatchState`]
//!   (many episodes of one size as a structure of arrays, vectorised across episodes, with a
//!   vectorised Box–Muller sampler: the same model, other random numbers).
//! - [`kernel`]: `i^HT` (a herder exactly on a target exerts zero force); [`sensing`]:
//!   k-nearest targets and herders with deterministic tie-breaking.
//!
//! Large herds: with [`InteractionEval::Auto`] (the default) states with `n·m > 4096` use a cell
//! list and drop pairs whose kernel weight is below `1e-12` (see [`ModelParams::cutoff_radius`]),
//! `O(n + m)` per step instead of `n·m`.
//!
//! Determinism: the same seed, parameters, commands and initial state give bit-identical
//! trajectories with the same build on the same platform. Across platforms the figures can
//! differ in the last bits where the system `libm` (`tanh`, `ln`, `exp`, used by the kernel and
//! by the normal sampler's tail) differs.
//!
//! The versions of `rand`, `rand_chacha` and `nalgebra` this crate is built with are re-exported
//! ([`rand`], [`rand_chacha`], [`nalgebra`]): use them, and a `cargo add rand` that picks another
//! major version cannot give a `ChaCha8Rng` that "does not implement `Rng`".
//!
//! Property tests: the feature `proptest-support` adds the module `shepherd_sim::proptest`:
//! strategies for valid and deliberately invalid parameters, states and commands, to test code
//! built on this crate (a controller, say) the way the crate tests itself.
//!
//! ```
//! use shepherd_sim::rand::SeedableRng;
//! use shepherd_sim::{ModelParams, Simulator, State, Vec2};
//! let mut sim = Simulator::new(ModelParams::default()).unwrap(); // the paper's Table
//! let mut s = State::at_rest(vec![Vec2::new(22.0, 0.0)], vec![Vec2::new(20.0, 0.0)]).unwrap();
//! let mut rng = shepherd_sim::rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! sim.step(&mut s, &[Vec2::new(-5.0, 0.0)], &mut rng).unwrap(); // one Δt
//! assert!(s.velocities[0].x < 0.0); // pushed towards the goal (explicit Euler: T moves next step)
//! ```
#![warn(missing_docs)]

pub use nalgebra;
pub use rand;
pub use rand_chacha;

pub mod batch;
mod cell_list;
pub mod error;
pub mod fast;
pub mod init;
pub mod kernel;
pub mod params;
#[cfg(feature = "proptest-support")]
pub mod proptest;
pub mod sensing;
pub mod simulator;
pub mod state;

pub use error::SimError;
pub use init::{InitialCondition, RadiusLaw};
pub use params::{Boundary, Integrator, InteractionEval, ModelParams, SpeedClamp};
pub use simulator::{Engine, Simulator, bound_speed};
pub use state::{MAX_COORDINATE, State};

/// A 2-D vector (positions, velocities, commands), `f64`.
pub type Vec2 = nalgebra::Vector2<f64>;
