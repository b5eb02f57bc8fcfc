//! # shepherd-policy
//!
//! The two-layer shepherding policy of Napolitano, Lama, De Lellis, di Bernardo (*Emergent
//! Cooperative Strategies for Multi-Agent Shepherding via Reinforcement Learning*): a
//! **driving** (low-level) controller maps a herder, its chosen target and the target's velocity
//! to a velocity command ([`DrivingController`]); a **target selector** (high-level) maps one
//! herder's view to a target index ([`TargetSelector`]). Both traits live in [`shepherd_env`]
//! and are implemented by learned networks ([`MlpDriver`], [`MlpSelector`], plain-Rust
//! inference) and by the heuristics of this crate:
//!
//! - [`driving_rule`]: [`LocalDrivingRule`], `u = −α(H − (T* + δ·T*/|T*|))` (Lama / Auletta).
//! - [`selectors`]: [`FarthestFromGoal`], [`ClosestToHerder`], [`RandomSelector`], [`Voronoi`],
//!   [`P2P`] (Auletta et al. 2022), and [`SelectorKind`] to pick one by name.
//! - [`hierarchical`]: [`HierarchicalPolicy`], the decentralised composition (every herder
//!   queries the same selector and driver with its own observation, every `n_w` steps), for any
//!   `n` and `m` through `m̂ / n̂` nearest-agent sensing.
//! - [`pretrained`]: the networks this project trained, embedded in the crate.
//!
//! No libtorch: the learned networks run on plain-Rust inference (`plain-mlp`), so this crate
//! builds anywhere `shepherd-sim` does (training, with libtorch, lives in the `shepherd-rl`
//! package).
//!
//! ## An episode with the pretrained policy
//!
//! The paper's cooperative scenario (2 herders, 5 targets) run to its end by the shipped
//! cooperative selector and driving network:
//!
//! ```
//! use shepherd_env::{Scenario, ShepherdingEnv};
//! use shepherd_policy::pretrained;
//!
//! let cfg = Scenario::Cooperative2h5t.config(); // n = 2, m = 5, N_h = 10,000
//! let mut env = ShepherdingEnv::new(cfg, pretrained::driver()?)?;
//! let mut selector = pretrained::cooperative_selector()?;
//! env.reset(0)?; // the episode's seed
//! let record = env.run_episode(&mut selector, 0)?;
//! assert!(record.success);
//! println!("tau* = {:?}, CM = {:?}", record.settling_time, record.cm);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Composing a policy by hand
//!
//! ```
//! use shepherd_policy::{HierarchicalPolicy, LocalDrivingRule, P2P};
//! use shepherd_sim::{ModelParams, State, Vec2};
//!
//! let state = State::at_rest(
//!     vec![Vec2::new(10.0, 0.0), Vec2::new(-10.0, 0.0)],
//!     vec![Vec2::new(20.0, 1.0), Vec2::new(-30.0, 0.0), Vec2::new(1.0, 1.0)],
//! )
//! .unwrap();
//! let mut policy = HierarchicalPolicy::new(P2P, LocalDrivingRule::default(), 1, 3, 2).unwrap();
//! let mut u = Vec::new();
//! policy.commands(&state, &ModelParams::default(), &mut u).unwrap();
//! assert_eq!(policy.choices(), &[Some(0), Some(1)]); // target 2 is already in the goal
//! assert_eq!(u.len(), 2);
//! ```
#![warn(missing_docs)]

pub mod driving_rule;
pub mod error;
pub mod hierarchical;
pub mod pretrained;
pub mod selectors;

pub use driving_rule::{LocalDrivingRule, Saturation};
pub use error::PolicyError;
pub use hierarchical::HierarchicalPolicy;
pub use selectors::{
    ClosestToHerder, FarthestFromGoal, LocalFarthest, LocalVoronoi, P2P, RandomSelector,
    SelectorKind, Voronoi, selector_by_name,
};
pub use shepherd_env::{DrivingController, HerderView, MlpDriver, MlpSelector, TargetSelector};
