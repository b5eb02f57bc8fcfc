//! The driving environment (`n = 1, m = 1`): learn the low-level controller.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shepherd_sim::{InitialCondition, ModelParams, Simulator, State};

use crate::actions::{NUM_DRIVING_ACTIONS, driving_command};
use crate::error::EnvError;
use crate::learned::driving_observation;
use crate::reward::DrivingReward;
use crate::settling::SettlingTracker;
use crate::shepherding::Info;

/// Configuration of the driving environment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrivingConfig {
    /// The model.
    pub model: ModelParams,
    /// Reward weights.
    pub reward: DrivingReward,
    /// Horizon `N_h` (2000).
    pub horizon: u64,
    /// `N_t` (200).
    pub settle_steps: u64,
    /// Default herder initial law (uniform on the plane `[−L, L]²`).
    pub herder_ic: InitialCondition,
    /// Default target initial law (uniform on the plane; training cycles quadrants, see
    /// [`crate::protocol::driving_training_ics`]).
    pub target_ic: InitialCondition,
}

impl Default for DrivingConfig {
    fn default() -> Self {
        let model = ModelParams::default();
        DrivingConfig {
            model,
            reward: DrivingReward::default(),
            horizon: 2000,
            settle_steps: 200,
            herder_ic: InitialCondition::Square {
                half_width: model.l,
            },
            target_ic: InitialCondition::Square {
                half_width: model.l,
            },
        }
    }
}

/// One transition of the driving environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrivingStep {
    /// `[T_x, T_y, V_x, V_y, H_x, H_y]`.
    pub obs: [f32; 6],
    /// Eq. `reward_1h1t` on the new state.
    pub reward: f64,
    /// The target stayed in the goal for `N_t` steps.
    pub terminated: bool,
    /// The horizon ran out first.
    pub truncated: bool,
    /// Status.
    pub info: Info,
}

/// Gymnasium-shaped driving environment: observation `[T_x, T_y, V_x, V_y, H_x, H_y]` (f32, goal
/// at the origin, raw units), 25 discrete actions (see [`driving_command`]).
///
/// ```
/// use shepherd_env::{DrivingConfig, DrivingEnv};
/// let mut env = DrivingEnv::new(DrivingConfig::default()).unwrap();
/// let (obs, _info) = env.reset(42).unwrap();
/// let step = env.step(12).unwrap(); // action 12 = (0, 0): stand still
/// assert_eq!(&step.obs[4..], &obs[4..]);
/// assert!(!step.terminated && !step.truncated);
/// ```
#[derive(Debug, Clone)]
pub struct DrivingEnv {
    cfg: DrivingConfig,
    sim: Simulator,
    state: State,
    rng: ChaCha8Rng,
    k: u64,
    settle: SettlingTracker,
    cumulative_reward: f64,
    needs_reset: bool,
}

impl DrivingConfig {
    /// Checks every field (the model, the reward weights, the initial laws and that they lie
    /// in the domain, a horizon and settling window of at least one step), naming the first
    /// bad one; [`DrivingEnv::new`] calls it.
    ///
    /// ```
    /// use shepherd_env::DrivingConfig;
    /// assert!(DrivingConfig::default().validate().is_ok());
    /// let e = DrivingConfig { horizon: 0, ..Default::default() }.validate().unwrap_err();
    /// assert!(e.to_string().contains("horizon"));
    /// ```
    pub fn validate(&self) -> Result<(), EnvError> {
        self.reward.validate()?;
        crate::error::check_episode_setup(
            &self.model,
            &self.herder_ic,
            &self.target_ic,
            self.horizon,
            self.settle_steps,
        )
    }
}

impl DrivingEnv {
    /// Validates `cfg` ([`DrivingConfig::validate`]) and builds the environment.
    pub fn new(cfg: DrivingConfig) -> Result<Self, EnvError> {
        cfg.validate()?;
        Ok(DrivingEnv {
            sim: Simulator::new(cfg.model)?,
            // Until the first reset both agents sit at the goal at rest (observation defined).
            state: State::at_rest(
                vec![shepherd_sim::Vec2::zeros()],
                vec![shepherd_sim::Vec2::zeros()],
            )?,
            rng: ChaCha8Rng::seed_from_u64(0),
            k: 0,
            settle: SettlingTracker::new(cfg.settle_steps, cfg.horizon),
            cumulative_reward: 0.0,
            needs_reset: true,
            cfg,
        })
    }

    /// Number of actions (25).
    pub const N_ACTIONS: usize = NUM_DRIVING_ACTIONS;
    /// Observation length (6).
    pub const OBS_LEN: usize = 6;

    /// The configuration.
    pub fn config(&self) -> &DrivingConfig {
        &self.cfg
    }

    /// The current state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Starts an episode with the configured laws from `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn reset(&mut self, seed: u64) -> Result<([f32; 6], Info), EnvError> {
        let (h, t) = (self.cfg.herder_ic, self.cfg.target_ic);
        self.reset_with(ChaCha8Rng::seed_from_u64(seed), &h, &t)
    }

    /// Starts an episode from `rng` with the given laws (herder drawn first, then target).
    pub fn reset_with(
        &mut self,
        mut rng: ChaCha8Rng,
        herder_ic: &InitialCondition,
        target_ic: &InitialCondition,
    ) -> Result<([f32; 6], Info), EnvError> {
        crate::error::ic_inside_domain("herder_ic", herder_ic, &self.cfg.model)?;
        crate::error::ic_inside_domain("target_ic", target_ic, &self.cfg.model)?;
        let state = State::sample(1, 1, herder_ic, target_ic, &mut rng)?;
        self.reset_to(state, rng)
    }

    /// Starts an episode from a given state (one herder, one target; velocity included), e.g.
    /// a state where an earlier policy got stuck.
    ///
    /// ```
    /// use rand::SeedableRng;
    /// use shepherd_env::{DrivingConfig, DrivingEnv};
    /// use shepherd_sim::{State, Vec2};
    /// let mut env = DrivingEnv::new(DrivingConfig::default()).unwrap();
    /// let state = State::at_rest(vec![Vec2::new(40.0, 0.0)], vec![Vec2::new(36.0, 0.0)]).unwrap();
    /// let (obs, info) = env.reset_to(state, rand_chacha::ChaCha8Rng::seed_from_u64(1)).unwrap();
    /// assert_eq!(obs, [36.0, 0.0, 0.0, 0.0, 40.0, 0.0]);
    /// assert_eq!(info.step, 0);
    /// // Two herders do not fit the driving environment.
    /// let two = State::at_rest(vec![Vec2::zeros(); 2], vec![Vec2::zeros()]).unwrap();
    /// assert!(env.reset_to(two, rand_chacha::ChaCha8Rng::seed_from_u64(1)).is_err());
    /// ```
    pub fn reset_to(
        &mut self,
        state: State,
        rng: ChaCha8Rng,
    ) -> Result<([f32; 6], Info), EnvError> {
        state.check()?;
        if state.num_herders() != 1 || state.num_targets() != 1 {
            return Err(crate::error::config(
                "state",
                format!(
                    "has {} herders and {} targets, the driving environment 1 and 1",
                    state.num_herders(),
                    state.num_targets()
                ),
            ));
        }
        self.state = state;
        self.rng = rng;
        self.k = 0;
        self.settle = SettlingTracker::new(self.cfg.settle_steps, self.cfg.horizon);
        self.settle
            .observe(0, self.state.all_targets_in_goal(self.cfg.model.rho_g));
        self.cumulative_reward = 0.0;
        self.needs_reset = false;
        Ok((self.observation(), self.info()))
    }

    /// The current observation.
    pub fn observation(&self) -> [f32; 6] {
        driving_observation(
            self.state.herders[0],
            self.state.targets[0],
            self.state.velocities[0],
        )
    }

    /// Status.
    pub fn info(&self) -> Info {
        Info {
            step: self.k,
            settling_time: self.settle.settling_time(),
            cm: None,
            cumulative_reward: self.cumulative_reward,
        }
    }

    /// Applies action `a` for one step.
    pub fn step(&mut self, action: usize) -> Result<DrivingStep, EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset);
        }
        let u = driving_command(action, self.cfg.model.v_max_h)?;
        self.sim.step(&mut self.state, &[u], &mut self.rng)?;
        self.k += 1;
        let rho_g = self.cfg.model.rho_g;
        self.settle
            .observe(self.k, self.state.all_targets_in_goal(rho_g));
        let reward = self
            .cfg
            .reward
            .reward(self.state.herders[0], self.state.targets[0], rho_g);
        self.cumulative_reward += reward;
        let terminated = self.settle.settled();
        let truncated = !terminated && self.k >= self.cfg.horizon;
        self.needs_reset = terminated || truncated;
        Ok(DrivingStep {
            obs: self.observation(),
            reward,
            terminated,
            truncated,
            info: self.info(),
        })
    }
}
