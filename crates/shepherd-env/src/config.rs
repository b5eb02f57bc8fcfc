//! Environment configuration and the paper's scenarios.

use serde::{Deserialize, Serialize};
use shepherd_sim::{Boundary, InitialCondition, ModelParams};

use crate::error::{EnvError, config};
use crate::observation::{Sensing, TargetOrder};

/// Configuration of a shepherding episode with `n` herders and `m` targets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    /// The model.
    pub model: ModelParams,
    /// Herders `n`.
    pub herders: usize,
    /// Targets `m`.
    pub targets: usize,
    /// Targets each herder senses, `m̂` (`≤ m`).
    pub m_hat: usize,
    /// Herders each herder senses including itself, `n̂` (`≤ n`).
    pub n_hat: usize,
    /// Horizon `N_h` (steps); the episode is truncated there.
    pub horizon: u64,
    /// `N_t`: steps all targets must stay in the goal for success (terminated).
    pub settle_steps: u64,
    /// Selection window `n_w`: a decision is held this many steps (100 in training, 1 in validation).
    pub selection_window: u64,
    /// Weight `k5` of the selection reward.
    pub k5: f64,
    /// Law of the herders' initial positions.
    pub herder_ic: InitialCondition,
    /// Law of the targets' initial positions.
    pub target_ic: InitialCondition,
    /// Which targets a herder senses (default: the paper's `m̂` nearest).
    #[serde(default)]
    pub sensing: Sensing,
    /// In which order the sensed targets are listed (default: ascending index, the paper's).
    #[serde(default)]
    pub target_order: TargetOrder,
}

/// The most herders an [`EnvConfig`] accepts (a larger number is refused, not allocated).
pub const MAX_HERDERS: usize = 1_000_000;
/// The most targets an [`EnvConfig`] accepts (about 0.5 GB of state at this size).
pub const MAX_TARGETS: usize = 10_000_000;

impl EnvConfig {
    /// Checks every field.
    ///
    /// ```
    /// use shepherd_env::{EnvConfig, Scenario};
    /// let ok = Scenario::Large10h100t.config();
    /// assert!(ok.validate().is_ok());
    /// let huge = EnvConfig { targets: 100_000_000_000, ..ok };
    /// assert!(huge.validate().unwrap_err().to_string().contains("targets"));
    /// ```
    pub fn validate(&self) -> Result<(), EnvError> {
        crate::error::check_episode_setup(
            &self.model,
            &self.herder_ic,
            &self.target_ic,
            self.horizon,
            self.settle_steps,
        )?;
        if self.herders == 0 {
            return Err(config("herders", "need at least one herder"));
        }
        if self.targets == 0 {
            return Err(config("targets", "need at least one target"));
        }
        if self.herders > MAX_HERDERS {
            return Err(config(
                "herders",
                format!("{} is more than the {MAX_HERDERS} supported", self.herders),
            ));
        }
        if self.targets > MAX_TARGETS {
            return Err(config(
                "targets",
                format!("{} is more than the {MAX_TARGETS} supported", self.targets),
            ));
        }
        if self.m_hat == 0 || self.m_hat > self.targets {
            return Err(config(
                "m_hat",
                format!(
                    "must be in 1..={} (the number of targets), got {}",
                    self.targets, self.m_hat
                ),
            ));
        }
        if self.n_hat == 0 || self.n_hat > self.herders {
            return Err(config(
                "n_hat",
                format!(
                    "must be in 1..={} (the number of herders), got {}",
                    self.herders, self.n_hat
                ),
            ));
        }
        if self.selection_window == 0 {
            return Err(config("selection_window", "must be > 0"));
        }
        if !self.k5.is_finite() || self.k5 < 0.0 {
            return Err(config(
                "k5",
                format!("must be finite and >= 0, got {}", self.k5),
            ));
        }
        Ok(())
    }

    /// Sets the radius of the herders' and the targets' initial disc (a law that is not a
    /// disc is left as it is).
    ///
    /// ```
    /// use shepherd_env::Scenario;
    /// use shepherd_env::shepherd_sim::InitialCondition;
    /// let mut cfg = Scenario::Large10h100t.config();
    /// cfg.set_disc_radius(85.0);
    /// assert!(matches!(cfg.target_ic, InitialCondition::Disc { radius, .. } if radius == 85.0));
    /// ```
    pub fn set_disc_radius(&mut self, radius: f64) {
        for ic in [&mut self.herder_ic, &mut self.target_ic] {
            if let InitialCondition::Disc { radius: r, .. } = ic {
                *r = radius;
            }
        }
    }

    /// Observation length `2(n̂ + m̂)` of the selection layer.
    pub fn observation_len(&self) -> usize {
        2 * (self.n_hat + self.m_hat)
    }
}

/// The paper's scenarios, with their validation settings (`n_w = 1`, radius-uniform disc of
/// radius `L/2` for every agent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Scenario {
    /// `n = 1, m = 1`, `N_h = 2000`.
    Driving1h1t,
    /// `n = 1, m = 5`, `m̂ = 5`, `N_h = 10000`.
    Selection1h5t,
    /// `n = 2, m = 5`, `n̂ = 2, m̂ = 5`, `N_h = 10000`.
    Cooperative2h5t,
    /// `n = 10, m = 100` on the unbounded plane, each herder sensing 5 targets and 1 other herder.
    Large10h100t,
}

impl Scenario {
    /// Parses `1h1t`, `1h5t`, `2h5t`, `10h100t`.
    ///
    /// ```
    /// use shepherd_env::Scenario;
    /// let s = Scenario::parse("2h5t").unwrap();
    /// assert_eq!(s, Scenario::Cooperative2h5t);
    /// assert_eq!(s.name(), "2h5t");
    /// let cfg = s.config();
    /// assert_eq!((cfg.herders, cfg.targets, cfg.n_hat, cfg.m_hat), (2, 5, 2, 5));
    /// assert_eq!((cfg.horizon, cfg.settle_steps, cfg.selection_window), (10_000, 200, 1));
    /// assert_eq!(cfg.observation_len(), 14);
    /// assert!(Scenario::parse("3h3t").is_err());
    /// ```
    pub fn parse(s: &str) -> Result<Self, EnvError> {
        match s {
            "1h1t" => Ok(Scenario::Driving1h1t),
            "1h5t" => Ok(Scenario::Selection1h5t),
            "2h5t" => Ok(Scenario::Cooperative2h5t),
            "10h100t" => Ok(Scenario::Large10h100t),
            _ => Err(config(
                "scenario",
                format!("unknown scenario '{s}' (expected 1h1t, 1h5t, 2h5t or 10h100t)"),
            )),
        }
    }

    /// The short name (`1h1t`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Scenario::Driving1h1t => "1h1t",
            Scenario::Selection1h5t => "1h5t",
            Scenario::Cooperative2h5t => "2h5t",
            Scenario::Large10h100t => "10h100t",
        }
    }

    /// The validation configuration of this scenario.
    ///
    /// For `10h100t` (the paper gives no numbers) we put all agents in a radius-uniform disc of
    /// radius 60, with `N_h = 20000`.
    pub fn config(&self) -> EnvConfig {
        let model = ModelParams::default();
        let disc = InitialCondition::validation(model.l);
        let base = EnvConfig {
            model,
            herders: 1,
            targets: 1,
            m_hat: 1,
            n_hat: 1,
            horizon: 2000,
            settle_steps: 200,
            selection_window: 1,
            k5: 1.0,
            herder_ic: disc,
            target_ic: disc,
            sensing: Sensing::Nearest,
            target_order: TargetOrder::Index,
        };
        match self {
            Scenario::Driving1h1t => base,
            Scenario::Selection1h5t => EnvConfig {
                targets: 5,
                m_hat: 5,
                horizon: 10_000,
                ..base
            },
            Scenario::Cooperative2h5t => EnvConfig {
                herders: 2,
                targets: 5,
                m_hat: 5,
                n_hat: 2,
                horizon: 10_000,
                ..base
            },
            Scenario::Large10h100t => {
                let ring = InitialCondition::Disc {
                    radius: 60.0,
                    law: shepherd_sim::RadiusLaw::RadiusUniform,
                };
                EnvConfig {
                    model: ModelParams {
                        boundary: Boundary::Unbounded,
                        ..model
                    },
                    herders: 10,
                    targets: 100,
                    m_hat: 5,
                    n_hat: 2,
                    horizon: 20_000,
                    herder_ic: ring,
                    target_ic: ring,
                    ..base
                }
            }
        }
    }
}
