//! The multi-herder, multi-target environment (target selection), and the episode engine that
//! validation shares with it.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shepherd_sim::{ModelParams, Simulator, State, Vec2};

use crate::config::EnvConfig;
use crate::controller::{DrivingController, HerderView, TargetSelector};
use crate::cooperation::CooperationTracker;
use crate::error::EnvError;
use crate::observation::SelectionObserver;
use crate::record::{EpisodeRecord, Trajectory};
use crate::reward::selection_reward;
use crate::settling::SettlingTracker;

/// Episode status, returned with every reset and step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Info {
    /// Steps simulated so far (the current state index `k`).
    pub step: u64,
    /// `τ*` if already determined.
    pub settling_time: Option<u64>,
    /// Cooperative metric so far (`None` for one herder).
    pub cm: Option<f64>,
    /// Sum of rewards so far.
    pub cumulative_reward: f64,
}

/// The result of one decision in [`ShepherdingEnv::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultiStep {
    /// One observation per herder (`2(n̂ + m̂)` f32 each).
    pub obs: Vec<Vec<f32>>,
    /// The global reward summed over the selection window (shared by all herders).
    pub reward: f64,
    /// Per herder, eq. `reward_nhmt` restricted to the `m̂` targets that herder sensed when it
    /// chose (`−k5 Σ_{i sensed} ReLU(|T_i| − ρ_G)`), summed over the window. Equal to `reward`
    /// for every herder when each senses all targets (`m̂ = m`, as in the paper's training);
    /// with `m̂ < m` it is the herder's local share of the task (not in the paper).
    pub sensed_rewards: Vec<f64>,
    /// Per herder, eq. `reward_nhmt` restricted to the targets in that herder's Voronoi cell
    /// (the targets nearer to it than to any other herder; ties go to the lower index), at
    /// every step of the window, summed over the window. A partition of the global reward: the
    /// herders' values add up to `reward` (up to rounding). Not in the paper.
    pub cell_rewards: Vec<f64>,
    /// Per herder, its first-order difference reward (not in the paper): at every step of the
    /// window, `−k5 · c · Δt · Σ_{i outside the goal} T̂_i · f_j(T_i)`, where `f_j` is herder
    /// `j`'s own repulsion on target `i` before the step (eq. `interaction_kernel`, one pair),
    /// summed over the window. It is the change in the global reward's rate
    /// (`−k5 Σ_i T̂_i · v_i`) that herder `j`'s velocity impulse `c f_j Δt` alone causes, i.e.
    /// the global reward minus the reward had herder `j` been absent, to first order and
    /// without the noise (the same noise cancels); positive when `j` pushes targets inward.
    pub impulse_rewards: Vec<f64>,
    /// [`impulse_rewards`](Self::impulse_rewards) with each target's term weighted by its
    /// distance outside the goal, `|T_i| − ρ_G`: herder `j`'s first-order difference reward for
    /// the quadratic penalty `−(k5/2) Σ_i ReLU(|T_i| − ρ_G)²`, which counts a push on a far
    /// target (a straggler, the one that sets `τ*`) for more than one on a target near the goal.
    /// Not in the paper.
    pub straggler_impulse_rewards: Vec<f64>,
    /// All targets stayed in the goal for `N_t` steps (success).
    pub terminated: bool,
    /// The horizon `N_h` ran out first.
    pub truncated: bool,
    /// Status.
    pub info: Info,
}

/// `n` herders, `m` targets, one shared selection policy queried by every herder, a pluggable
/// driving controller `D` applied to each herder's chosen target every step.
///
/// Gymnasium-shaped: [`reset`](Self::reset) then [`step`](Self::step) with one action per herder
/// (an index into that herder's sensed targets). A decision is held for `n_w` steps and the
/// global reward (eq. `reward_nhmt`) is summed over the window. `terminated` means success;
/// `truncated` means the horizon ran out.
///
/// ```
/// use shepherd_env::{DrivingController, Scenario, ShepherdingEnv};
/// use shepherd_env::shepherd_sim::Vec2;
///
/// /// Runs straight at the chosen target (a toy driving controller).
/// struct Chase;
/// impl DrivingController for Chase {
///     fn command(&mut self, herder: Vec2, target: Vec2, _velocity: Vec2) -> Vec2 {
///         (target - herder) * 10.0 // bounded by V_max,H in the simulator
///     }
/// }
///
/// let cfg = Scenario::Cooperative2h5t.config(); // n = 2, m = 5, n̂ = 2, m̂ = 5
/// let mut env = ShepherdingEnv::new(cfg, Chase).unwrap();
/// let (obs, info) = env.reset(7).unwrap();
/// assert_eq!((obs.len(), obs[0].len()), (2, 14)); // one 2(n̂ + m̂) observation per herder
/// assert_eq!(info.step, 0);
/// // Herder 0 chases its first sensed target, herder 1 its last.
/// let step = env.step(&[0, 4]).unwrap();
/// assert_eq!(step.info.step, cfg.selection_window);
/// assert!(step.reward <= 0.0);
/// assert_eq!(step.info.cm, Some(1.0)); // different targets
/// assert!(env.step(&[5, 0]).is_err()); // index out of the 5 sensed targets
/// ```
#[derive(Debug, Clone)]
pub struct ShepherdingEnv<D> {
    cfg: EnvConfig,
    sim: Simulator,
    state: State,
    rng: ChaCha8Rng,
    driver: D,
    observer: SelectionObserver,
    k: u64,
    settle: SettlingTracker,
    cm: CooperationTracker,
    choices: Vec<Option<usize>>,
    /// Each herder's target at its last step with one (for [`EpisodeRecord::target_switches`]).
    last_targets: Vec<Option<usize>>,
    target_switches: u64,
    controls: Vec<Vec2>,
    obs: Vec<Vec<f32>>,
    visible_targets: Vec<Vec<usize>>,
    visible_herders: Vec<Vec<usize>>,
    cumulative_reward: f64,
    needs_reset: bool,
    trajectory: Option<Trajectory>,
}

impl<D: DrivingController> ShepherdingEnv<D> {
    /// Validates `cfg` and builds the environment (call a reset before stepping).
    pub fn new(cfg: EnvConfig, driver: D) -> Result<Self, EnvError> {
        cfg.validate()?;
        let n = cfg.herders;
        // Until the first reset, every agent sits at the goal at rest, so observations and
        // accessors are well defined (stepping still needs a reset).
        let state = State::at_rest(vec![Vec2::zeros(); n], vec![Vec2::zeros(); cfg.targets])?;
        Ok(ShepherdingEnv {
            sim: Simulator::new(cfg.model)?,
            state,
            rng: ChaCha8Rng::seed_from_u64(0),
            driver,
            observer: SelectionObserver::new(cfg.m_hat, cfg.n_hat)
                .with_sensing(cfg.sensing, cfg.model.rho_g)
                .with_order(cfg.target_order),
            k: 0,
            settle: SettlingTracker::new(cfg.settle_steps, cfg.horizon),
            cm: CooperationTracker::default(),
            choices: vec![None; n],
            last_targets: vec![None; n],
            target_switches: 0,
            controls: vec![Vec2::zeros(); n],
            obs: vec![Vec::with_capacity(cfg.observation_len()); n],
            visible_targets: vec![Vec::new(); n],
            visible_herders: vec![Vec::new(); n],
            cumulative_reward: 0.0,
            needs_reset: true,
            trajectory: None,
            cfg,
        })
    }

    /// Selects how the simulator evaluates the herders' repulsion from now on:
    /// [`Engine::Exact`](shepherd_sim::Engine::Exact) (the default, the reference trajectories)
    /// or [`Engine::Fast`](shepherd_sim::Engine::Fast) (vectorised, not bit-identical; see
    /// [`shepherd_sim::Engine`]). Kept across resets.
    pub fn set_engine(&mut self, engine: shepherd_sim::Engine) {
        self.sim.set_engine(engine);
    }

    /// The simulator's engine.
    pub fn engine(&self) -> shepherd_sim::Engine {
        self.sim.engine()
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The current state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The model parameters in force this episode.
    pub fn params(&self) -> &ModelParams {
        self.sim.params()
    }

    /// The driving controller.
    pub fn driver_mut(&mut self) -> &mut D {
        &mut self.driver
    }

    /// Starts an episode from `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn reset(&mut self, seed: u64) -> Result<(Vec<Vec<f32>>, Info), EnvError> {
        self.reset_with(ChaCha8Rng::seed_from_u64(seed), None)
    }

    /// Starts an episode from `rng` (initial positions: herders, then targets; then the noise),
    /// optionally with this episode's own model parameters (robustness experiment).
    pub fn reset_with(
        &mut self,
        mut rng: ChaCha8Rng,
        params: Option<ModelParams>,
    ) -> Result<(Vec<Vec<f32>>, Info), EnvError> {
        self.sim.set_params(params.unwrap_or(self.cfg.model))?;
        self.state = State::sample(
            self.cfg.herders,
            self.cfg.targets,
            &self.cfg.herder_ic,
            &self.cfg.target_ic,
            &mut rng,
        )?;
        self.start(rng)
    }

    /// Starts an episode from a given state (its velocities included), with the nominal model
    /// parameters `cfg.model` (like [`reset`](Self::reset)).
    pub fn reset_to(
        &mut self,
        state: State,
        rng: ChaCha8Rng,
    ) -> Result<(Vec<Vec<f32>>, Info), EnvError> {
        state.check()?;
        if state.num_herders() != self.cfg.herders || state.num_targets() != self.cfg.targets {
            return Err(crate::error::config(
                "state",
                format!(
                    "has {} herders and {} targets, the environment {} and {}",
                    state.num_herders(),
                    state.num_targets(),
                    self.cfg.herders,
                    self.cfg.targets
                ),
            ));
        }
        self.sim.set_params(self.cfg.model)?;
        self.state = state;
        self.start(rng)
    }

    fn start(&mut self, rng: ChaCha8Rng) -> Result<(Vec<Vec<f32>>, Info), EnvError> {
        self.rng = rng;
        self.k = 0;
        self.settle = SettlingTracker::new(self.cfg.settle_steps, self.cfg.horizon);
        self.settle
            .observe(0, self.state.all_targets_in_goal(self.sim.params().rho_g));
        self.cm = CooperationTracker::default();
        self.last_targets.fill(None);
        self.target_switches = 0;
        self.cumulative_reward = 0.0;
        self.needs_reset = false;
        if let Some(t) = &mut self.trajectory {
            *t = Trajectory::new(t.every);
            t.record(0, &self.state, true);
        }
        self.refresh_observations();
        Ok((self.obs.clone(), self.info()))
    }

    /// Captures a decimated trajectory (every `every` steps; `None` stops capturing). Frame 0 is
    /// recorded at the next reset; called mid-episode, capture starts with the next step.
    pub fn capture_trajectory(&mut self, every: Option<u64>) {
        self.trajectory = every.map(Trajectory::new);
    }

    /// Recomputes every herder's observation from the current state.
    pub fn refresh_observations(&mut self) {
        self.observer.observe_all(
            &self.state,
            &mut self.obs,
            &mut self.visible_targets,
            &mut self.visible_herders,
        );
    }

    /// The current observations (one per herder).
    pub fn observations(&self) -> &[Vec<f32>] {
        &self.obs
    }

    /// Global indices of the targets herder `j` senses, in observation order.
    pub fn visible_targets(&self, j: usize) -> &[usize] {
        &self.visible_targets[j]
    }

    /// Global indices of the other herders herder `j` senses, in observation order.
    pub fn visible_herders(&self, j: usize) -> &[usize] {
        &self.visible_herders[j]
    }

    /// Each herder's current choice as a global target index (`None`: none yet); held by
    /// [`step`](Self::step) for the whole selection window.
    pub fn choices(&self) -> &[Option<usize>] {
        &self.choices
    }

    /// Status.
    pub fn info(&self) -> Info {
        Info {
            step: self.k,
            settling_time: self.settle.settling_time(),
            cm: self.cm.value(),
            cumulative_reward: self.cumulative_reward,
        }
    }

    /// Whether the current step starts a selection window (the step index is a multiple of
    /// `n_w`) of an episode that has not ended: when [`run_episode`](Self::run_episode) asks its
    /// selector.
    pub fn selection_due(&self) -> bool {
        !self.needs_reset && self.k.is_multiple_of(self.cfg.selection_window)
    }

    /// Whether the episode has ended (success or horizon).
    pub fn is_done(&self) -> bool {
        self.needs_reset
    }

    fn terminated(&self) -> bool {
        self.settle.settled()
    }

    /// One decision: `actions[j]` indexes herder `j`'s sensed targets; the choice is held for
    /// `n_w` steps (fewer if the episode ends), then new observations are returned.
    pub fn step(&mut self, actions: &[usize]) -> Result<MultiStep, EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset);
        }
        if actions.len() != self.cfg.herders {
            return Err(EnvError::ActionCount {
                expected: self.cfg.herders,
                got: actions.len(),
            });
        }
        for (j, &a) in actions.iter().enumerate() {
            let vis = &self.visible_targets[j];
            let t = *vis.get(a).ok_or(EnvError::Action {
                action: a,
                n_actions: vis.len(),
            })?;
            self.choices[j] = Some(t);
        }
        let choices = self.choices.clone();
        let mut reward = 0.0;
        let mut sensed_rewards = vec![0.0; self.cfg.herders];
        let mut cell_rewards = vec![0.0; self.cfg.herders];
        let mut impulse_rewards = vec![0.0; self.cfg.herders];
        let mut straggler_impulse_rewards = vec![0.0; self.cfg.herders];
        for _ in 0..self.cfg.selection_window {
            self.add_impulse_rewards(&mut impulse_rewards, &mut straggler_impulse_rewards);
            reward += self.advance(&choices)?;
            let rho_g = self.sim.params().rho_g;
            for t in &self.state.targets {
                let outside = (t.norm() - rho_g).max(0.0);
                if outside > 0.0 {
                    let owner = self
                        .state
                        .herders
                        .iter()
                        .map(|h| (h - t).norm_squared())
                        .enumerate()
                        .fold(
                            (0, f64::INFINITY),
                            |best, (j, d)| {
                                if d < best.1 { (j, d) } else { best }
                            },
                        )
                        .0;
                    cell_rewards[owner] -= self.cfg.k5 * outside;
                }
            }
            for (r, vis) in sensed_rewards.iter_mut().zip(&self.visible_targets) {
                *r -= self.cfg.k5
                    * vis
                        .iter()
                        .map(|&i| (self.state.targets[i].norm() - rho_g).max(0.0))
                        .sum::<f64>();
            }
            if self.needs_reset {
                break;
            }
        }
        self.refresh_observations();
        Ok(MultiStep {
            obs: self.obs.clone(),
            reward,
            sensed_rewards,
            cell_rewards,
            impulse_rewards,
            straggler_impulse_rewards,
            terminated: self.terminated(),
            truncated: self.needs_reset && !self.terminated(),
            info: self.info(),
        })
    }

    /// Adds each herder's [`MultiStep::impulse_rewards`] and
    /// [`MultiStep::straggler_impulse_rewards`] terms for the current (pre-step) state.
    fn add_impulse_rewards(&self, out: &mut [f64], weighted: &mut [f64]) {
        let p = self.sim.params();
        let scale = self.cfg.k5 * p.c * p.dt;
        for t in &self.state.targets {
            let r = t.norm();
            if r <= p.rho_g {
                continue;
            }
            let radial = t / r;
            for ((o, w), h) in out
                .iter_mut()
                .zip(weighted.iter_mut())
                .zip(&self.state.herders)
            {
                let f = shepherd_sim::kernel::pair_repulsion(*t, *h, p.beta, p.lambda);
                let d = scale * radial.dot(&f);
                *o -= d;
                *w -= d * (r - p.rho_g);
            }
        }
    }

    /// One simulation step with herder `j` pursuing global target `choices[j]` (`None`: idle).
    /// Returns the step's global reward. Ends the episode on success or at the horizon.
    pub fn advance(&mut self, choices: &[Option<usize>]) -> Result<f64, EnvError> {
        self.check_choices(choices)?;
        let params = *self.sim.params();
        for (j, c) in choices.iter().enumerate() {
            let h = self.state.herders[j];
            self.controls[j] = match *c {
                Some(i) => self
                    .driver
                    .command(h, self.state.targets[i], self.state.velocities[i]),
                None => self.driver.idle(h, &params),
            };
        }
        self.step_controlled(choices)
    }

    /// The errors of [`advance`](Self::advance): an ended episode, a choice per herder, and
    /// every chosen target an index of one (the first out-of-range choice is reported).
    fn check_choices(&self, choices: &[Option<usize>]) -> Result<(), EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset);
        }
        if choices.len() != self.cfg.herders {
            return Err(EnvError::ActionCount {
                expected: self.cfg.herders,
                got: choices.len(),
            });
        }
        match choices.iter().flatten().find(|&&i| i >= self.cfg.targets) {
            Some(&i) => Err(EnvError::Action {
                action: i,
                n_actions: self.cfg.targets,
            }),
            None => Ok(()),
        }
    }

    /// [`advance`](Self::advance) with the herders' velocity commands given instead of asked of
    /// the driving controller: `controls[j]` is herder `j`'s (bounded by `V_max,H` as every
    /// command is), `choices[j]` its target, recorded for the cooperation metric. For callers
    /// that compute the commands of many environments at once (one batched driving forward, as
    /// [`validate_lockstep`](crate::validate_lockstep) does); with the commands `advance` would
    /// compute, the same step.
    pub fn advance_with_controls(
        &mut self,
        choices: &[Option<usize>],
        controls: &[Vec2],
    ) -> Result<f64, EnvError> {
        self.check_choices(choices)?;
        if controls.len() != self.cfg.herders {
            return Err(EnvError::ActionCount {
                expected: self.cfg.herders,
                got: controls.len(),
            });
        }
        self.controls.copy_from_slice(controls);
        self.step_controlled(choices)
    }

    /// The step itself, with `self.controls` set.
    fn step_controlled(&mut self, choices: &[Option<usize>]) -> Result<f64, EnvError> {
        let params = *self.sim.params();
        self.sim
            .step(&mut self.state, &self.controls, &mut self.rng)?;
        self.k += 1;
        self.cm.observe(choices);
        for (last, c) in self.last_targets.iter_mut().zip(choices) {
            if let Some(c) = *c {
                if last.is_some_and(|l| l != c) {
                    self.target_switches += 1;
                }
                *last = Some(c);
            }
        }
        self.settle
            .observe(self.k, self.state.all_targets_in_goal(params.rho_g));
        let r = selection_reward(&self.state.targets, params.rho_g, self.cfg.k5);
        self.cumulative_reward += r;
        let done = self.terminated() || self.k >= self.cfg.horizon;
        if let Some(t) = &mut self.trajectory {
            t.record(self.k, &self.state, done);
        }
        if done {
            self.needs_reset = true;
        }
        Ok(r)
    }

    /// Runs the current episode to its end with `selector` queried by every herder every `n_w`
    /// steps (validation uses `n_w = 1`), and returns its record. The observations are computed
    /// for each query only when [`TargetSelector::uses_sensing`] says the selector reads them
    /// (otherwise [`observations`](Self::observations) keeps the reset's until the next step or
    /// reset). Errors with
    /// [`EnvError::NeedsReset`] before a reset or after the episode ended, like [`step`](Self::step).
    pub fn run_episode<S: TargetSelector + ?Sized>(
        &mut self,
        selector: &mut S,
        episode: u64,
    ) -> Result<EpisodeRecord, EnvError> {
        if self.needs_reset {
            return Err(EnvError::NeedsReset);
        }
        let mut choices = vec![None; self.cfg.herders];
        let sense = selector.uses_sensing();
        while !self.needs_reset {
            if self.k.is_multiple_of(self.cfg.selection_window) {
                if sense {
                    self.refresh_observations();
                }
                let params = *self.sim.params();
                let views: Vec<HerderView<'_>> = (0..self.cfg.herders)
                    .map(|j| HerderView {
                        herder: j,
                        state: &self.state,
                        params: &params,
                        obs: if sense { &self.obs[j] } else { &[] },
                        visible_targets: if sense { &self.visible_targets[j] } else { &[] },
                        visible_herders: if sense { &self.visible_herders[j] } else { &[] },
                    })
                    .collect();
                selector.select_all(&views, &mut choices);
            }
            self.advance(&choices)?;
        }
        Ok(self.record(episode))
    }

    /// The record of the episode so far (the trajectory is moved out).
    pub fn record(&mut self, episode: u64) -> EpisodeRecord {
        let info = self.info();
        EpisodeRecord {
            episode,
            success: info.settling_time.is_some(),
            settling_time: info.settling_time,
            cm: info.cm,
            steps: self.k,
            cumulative_reward: self.cumulative_reward,
            target_switches: self.target_switches,
            trajectory: self.trajectory.as_mut().map(|t| {
                let every = t.every;
                std::mem::replace(t, Trajectory::new(every))
            }),
        }
    }
}
