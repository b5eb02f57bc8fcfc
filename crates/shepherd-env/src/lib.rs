//! # shepherd-env
//!
//! Gymnasium-shaped environments for the shepherding problem of Napolitano et al., on top of
//! [`shepherd_sim`]; no libtorch.
//!
//! - [`DrivingEnv`]: `n = 1, m = 1`, observation `[T, V, H]`, 25 actions, eq. `reward_1h1t`.
//! - [`ShepherdingEnv`]: `n` herders, `m` targets, shared target-selection policy with local
//!   sensing ([`SelectionObserver`]), pluggable [`DrivingController`], window `n_w`, eq. `reward_nhmt`.
//! - Metrics: [`SettlingTracker`] (`τ*`), [`CooperationTracker`] (`CM`), [`EpisodeRecord`].
//! - Protocols: [`validate`] (parallel, per-episode streams), [`Scenario`] presets,
//!   [`protocol::driving_training_ics`].
//! - Learned controllers with plain-Rust inference: [`MlpDriver`], [`MlpSelector`].
//!
//! An episode of the paper's 1h1t validation scenario with a hand-written driving controller
//! (for the learned ones, see the `shepherd-policy` crate):
//!
//! ```
//! use shepherd_env::shepherd_sim::Vec2;
//! use shepherd_env::{DrivingController, FirstVisible, Scenario, ShepherdingEnv};
//!
//! /// Aims 1.5 behind the target, seen from the goal at the origin.
//! struct Behind;
//! impl DrivingController for Behind {
//!     fn command(&mut self, herder: Vec2, target: Vec2, _velocity: Vec2) -> Vec2 {
//!         (target + target.try_normalize(0.0).unwrap_or_else(Vec2::zeros) * 1.5 - herder) * 5.0
//!     }
//! }
//!
//! let mut env = ShepherdingEnv::new(Scenario::Driving1h1t.config(), Behind)?;
//! env.reset(0)?; // the episode's seed
//! let record = env.run_episode(&mut FirstVisible, 0)?;
//! assert!(record.steps <= 2000); // N_h
//! println!("success {}, tau* {:?}", record.success, record.settling_time);
//! # Ok::<(), shepherd_env::EnvError>(())
//! ```
#![warn(missing_docs)]

pub mod actions;
pub mod config;
pub mod controller;
pub mod cooperation;
pub mod driving;
pub mod error;
pub mod learned;
pub mod lockstep;
pub mod observation;
pub mod protocol;
pub mod record;
pub mod reward;
pub mod rng;
pub mod settling;
pub mod shepherding;
pub mod validation;

pub use config::{EnvConfig, Scenario};
pub use controller::{
    DrivingController, FirstVisible, HerderView, Sticky, TargetSelector, hold_at_goal_edge,
};
pub use cooperation::CooperationTracker;
pub use driving::{DrivingConfig, DrivingEnv, DrivingStep};
pub use error::EnvError;
pub use learned::{HysteresisSelector, MlpDriver, MlpSelector, driving_observation};
pub use lockstep::validate_lockstep;
pub use observation::{SelectionObserver, Sensing, TargetOrder};
pub use record::{EpisodeRecord, Trajectory};
pub use reward::DrivingReward;
pub use rng::{episode_rng, stream};
pub use settling::SettlingTracker;
pub use shepherding::{Info, MultiStep, ShepherdingEnv};
pub use validation::{
    ValidationConfig, ValidationSummary, plain_pair, validate, validation_episode,
};

pub use plain_mlp;
pub use shepherd_sim;
