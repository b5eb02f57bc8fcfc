//! The validation protocol: many independent episodes, in parallel, each on its own RNG stream.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use shepherd_sim::Engine;

use crate::config::EnvConfig;
use crate::controller::{DrivingController, TargetSelector};
use crate::error::EnvError;
use crate::learned::{MlpDriver, MlpSelector};
use crate::record::EpisodeRecord;
use crate::rng::episode_rng;
use crate::shepherding::ShepherdingEnv;

/// The most episodes one [`validate`] run accepts (every episode's record is kept in memory).
pub const MAX_EPISODES: u64 = 10_000_000;

/// How to validate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValidationConfig {
    /// Number of episodes (the paper: 1000).
    pub episodes: u64,
    /// Seed; episode `i` uses [`episode_rng`]`(seed, i)` for its initial positions and noise.
    pub seed: u64,
    /// Robustness experiment: per episode, `V_max,T, σ, c, λ ~ N(μ, (rel_std·μ)²)` (the paper: 0.1),
    /// drawn from the separate stream `episode_rng(seed, i | 1 << 63)` so the initial conditions
    /// and noise are the same as the nominal run's.
    pub robust: Option<f64>,
    /// Worker threads (0 = rayon's default, all cores).
    pub threads: usize,
    /// Capture a decimated trajectory (every so many steps) for the first `capture_episodes`.
    pub capture_every: Option<u64>,
    /// How many episodes to capture.
    pub capture_episodes: u64,
    /// The simulator's engine ([`Engine::Exact`] by default; [`Engine::Fast`] is vectorised and
    /// not bit-identical, see [`shepherd_sim::Engine`]).
    #[serde(default)]
    pub engine: Engine,
    /// Episodes in flight per worker when every episode's pair is one plain learned pair
    /// ([`TargetSelector::as_mlp_selector`] and [`DrivingController::as_mlp_driver`]):
    /// [`validate`] then steps that many episodes together with one batched forward per network
    /// per step ([`validate_lockstep`](crate::validate_lockstep)), with the same records. 0 runs
    /// every episode on its own, as any other pair is run. Default
    /// [`DEFAULT_LANES`](crate::lockstep::DEFAULT_LANES).
    #[serde(default = "default_lanes")]
    pub lanes: usize,
}

fn default_lanes() -> usize {
    crate::lockstep::DEFAULT_LANES
}

impl Default for ValidationConfig {
    fn default() -> Self {
        ValidationConfig {
            episodes: 1000,
            seed: 0,
            robust: None,
            threads: 0,
            capture_every: None,
            capture_episodes: 0,
            engine: Engine::Exact,
            lanes: crate::lockstep::DEFAULT_LANES,
        }
    }
}

/// Aggregated results of a validation run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationSummary {
    /// Episodes run.
    pub episodes: u64,
    /// Successful episodes.
    pub successes: u64,
    /// `successes / episodes` (NaN for no episodes).
    #[serde(deserialize_with = "f64_or_nan")]
    pub success_rate: f64,
    /// Mean `τ*` over successes (NaN if none; JSON writes NaN as `null`, read back as NaN).
    #[serde(deserialize_with = "f64_or_nan")]
    pub settling_time_mean: f64,
    /// Population standard deviation of `τ*` over successes (NaN if none).
    #[serde(deserialize_with = "f64_or_nan")]
    pub settling_time_std: f64,
    /// Mean `CM` over episodes where it is defined (`None` for one herder).
    pub cm: Option<f64>,
    /// Mean steps per episode.
    pub mean_steps: f64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Per-episode records, in episode order.
    pub records: Vec<EpisodeRecord>,
}

/// Reads a float that a JSON writer may have turned into `null` (NaN) back as NaN.
fn f64_or_nan<'de, De: serde::Deserializer<'de>>(d: De) -> Result<f64, De::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl ValidationSummary {
    /// Aggregates records.
    pub fn from_records(records: Vec<EpisodeRecord>, wall_s: f64) -> Self {
        let episodes = records.len() as u64;
        let taus: Vec<f64> = records
            .iter()
            .filter_map(|r| r.settling_time.map(|t| t as f64))
            .collect();
        let successes = taus.len() as u64;
        let (mean, std) = mean_std(&taus);
        let cms: Vec<f64> = records.iter().filter_map(|r| r.cm).collect();
        ValidationSummary {
            episodes,
            successes,
            success_rate: if episodes > 0 {
                successes as f64 / episodes as f64
            } else {
                f64::NAN
            },
            settling_time_mean: mean,
            settling_time_std: std,
            cm: (!cms.is_empty()).then(|| cms.iter().sum::<f64>() / cms.len() as f64),
            mean_steps: records.iter().map(|r| r.steps as f64).sum::<f64>()
                / episodes.max(1) as f64,
            wall_s,
            records,
        }
    }
}

/// Mean and population standard deviation (NaN for an empty slice).
///
/// ```
/// assert_eq!(shepherd_env::validation::mean_std(&[1.0, 3.0]), (2.0, 1.0));
/// assert!(shepherd_env::validation::mean_std(&[]).0.is_nan());
/// ```
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Episode `i` of the validation run `v` on `cfg`, alone: its initial conditions and noise come
/// from [`episode_rng`]`(v.seed, i)` and its robustness draw (if `v.robust`) from its own stream,
/// so it is the same episode whichever other episodes run, in which order, on which thread.
/// [`validate`] is this over `0..v.episodes`; sharded sweeps (the herdability charts) call it
/// for their share of the episode indices. `v.episodes` is not consulted; the trajectory is
/// captured when `i < v.capture_episodes`.
pub fn validation_episode<S: TargetSelector, D: DrivingController>(
    cfg: &EnvConfig,
    v: &ValidationConfig,
    i: u64,
    mut selector: S,
    driver: D,
) -> Result<EpisodeRecord, EnvError> {
    episode_env(cfg, v, i, driver)?.run_episode(&mut selector, i)
}

/// The environment of episode `i` of the validation run `v`, reset to its initial conditions
/// (engine, trajectory capture, robustness draw and random stream as
/// [`validation_episode`] sets them).
pub(crate) fn episode_env<D: DrivingController>(
    cfg: &EnvConfig,
    v: &ValidationConfig,
    i: u64,
    driver: D,
) -> Result<ShepherdingEnv<D>, EnvError> {
    let mut env = ShepherdingEnv::new(*cfg, driver)?;
    env.set_engine(v.engine);
    if i < v.capture_episodes {
        env.capture_trajectory(v.capture_every);
    }
    let params = crate::protocol::robustness_params(
        &cfg.model,
        v.robust,
        v.seed,
        i,
        crate::rng::stream::ROBUST_VALIDATION,
    )?;
    env.reset_with(episode_rng(v.seed, i), params)?;
    Ok(env)
}

/// Runs `v.episodes` episodes of `cfg`, each with a fresh `(selector, driver)` from `make(i)`
/// (so stateful controllers are deterministic per episode), across threads with rayon.
/// `progress` is called once per finished episode (from worker threads).
///
/// When every episode's pair is the same plain learned pair (an [`MlpSelector`] whose sizes
/// are the scenario's and an [`MlpDriver`], as [`TargetSelector::as_mlp_selector`] and
/// [`DrivingController::as_mlp_driver`] report, also through a `Box`) and `v.lanes > 0`, the
/// episodes run in lockstep ([`validate_lockstep`](crate::validate_lockstep)): the same
/// records, faster. `make` is called once per episode either way (up front when the pairs are
/// plain; only if episodes `0..k` get one plain pair and episode `k` another are `make(0..k)`
/// called twice).
///
/// ```
/// use shepherd_env::{DrivingController, FirstVisible, Scenario, ValidationConfig, validate};
/// use shepherd_env::shepherd_sim::Vec2;
///
/// /// Pushes the target from 2 units behind it (a toy driving controller).
/// #[derive(Clone, Copy)]
/// struct Behind;
/// impl DrivingController for Behind {
///     fn command(&mut self, h: Vec2, t: Vec2, _v: Vec2) -> Vec2 {
///         (t + t.normalize() * 2.0 - h) * 4.0
///     }
/// }
///
/// let cfg = Scenario::Driving1h1t.config();
/// let v = ValidationConfig { episodes: 4, seed: 1, threads: 1, ..Default::default() };
/// let a = validate(&cfg, &v, |_| (FirstVisible, Behind), || {}).unwrap();
/// let b = validate(&cfg, &ValidationConfig { threads: 2, ..v }, |_| (FirstVisible, Behind), || {}).unwrap();
/// assert_eq!(a.records, b.records); // per-episode streams: threads do not matter
/// assert_eq!(a.episodes, 4);
/// assert_eq!(a.cm, None); // one herder
/// ```
pub fn validate<S, D, F, P>(
    cfg: &EnvConfig,
    v: &ValidationConfig,
    make: F,
    progress: P,
) -> Result<ValidationSummary, EnvError>
where
    S: TargetSelector,
    D: DrivingController,
    F: Fn(u64) -> (S, D) + Sync,
    P: Fn() + Sync,
{
    check_run(cfg, v)?;
    // Episode 0's pair when it was built to look for a plain pair and is not one.
    let mut first = None;
    if v.lanes > 0 {
        match probe(cfg, v, &make) {
            Probe::Plain(pair) => {
                let (selector, driver) = *pair;
                return crate::lockstep::validate_lockstep(
                    cfg, v, &selector, &driver, v.lanes, progress,
                );
            }
            Probe::First(selector, driver) => first = Some((selector, driver)),
            Probe::Mixed => {}
        }
    }
    let first = std::sync::Mutex::new(first);
    let start = Instant::now();
    let run = |i: u64| -> Result<EpisodeRecord, EnvError> {
        let built = if i == 0 {
            first.lock().map_or(None, |mut f| f.take())
        } else {
            None
        };
        let (selector, driver) = built.unwrap_or_else(|| make(i));
        let rec = validation_episode(cfg, v, i, selector, driver)?;
        progress();
        Ok(rec)
    };
    let records: Result<Vec<EpisodeRecord>, EnvError> = on_threads(v.threads, || {
        (0..v.episodes).into_par_iter().map(run).collect()
    })?;
    Ok(ValidationSummary::from_records(
        records?,
        start.elapsed().as_secs_f64(),
    ))
}

/// What [`validate`] finds when it looks for a plain learned pair.
enum Probe<S, D> {
    /// Every episode gets this pair (`make` was called once per episode).
    Plain(Box<(MlpSelector, MlpDriver)>),
    /// Episode 0's pair is not a plain learned pair for this scenario (`make` was called for
    /// episode 0 only; the pair is kept for it).
    First(S, D),
    /// Episodes `0..k` got one plain pair and episode `k` another (`make` will be called again
    /// for them: such a `make` is unusual).
    Mixed,
}

fn probe<S, D, F>(cfg: &EnvConfig, v: &ValidationConfig, make: &F) -> Probe<S, D>
where
    S: TargetSelector,
    D: DrivingController,
    F: Fn(u64) -> (S, D),
{
    let (s0, d0) = make(0);
    let pair = match (s0.as_mlp_selector(), d0.as_mlp_driver()) {
        (Some(s), Some(d)) if s.sizes() == (cfg.n_hat, cfg.m_hat) => (s.clone(), d.clone()),
        _ => return Probe::First(s0, d0),
    };
    for i in 1..v.episodes {
        let (s, d) = make(i);
        if s.as_mlp_selector() != Some(&pair.0) || d.as_mlp_driver() != Some(&pair.1) {
            return Probe::Mixed;
        }
    }
    Probe::Plain(Box::new(pair))
}

/// The plain learned pair every episode of `v` gets from `make`, if they all get the same one
/// and its selection network senses the scenario's `(n̂, m̂)`: what [`validate`] runs in
/// lockstep when `v.lanes > 0` (`None`: one episode at a time). Calls `make` for every episode
/// (for episode 0 only if its pair is not a plain one).
pub fn plain_pair<S, D, F>(
    cfg: &EnvConfig,
    v: &ValidationConfig,
    make: &F,
) -> Option<(MlpSelector, MlpDriver)>
where
    S: TargetSelector,
    D: DrivingController,
    F: Fn(u64) -> (S, D),
{
    match probe(cfg, v, make) {
        Probe::Plain(pair) => Some(*pair),
        _ => None,
    }
}

/// Runs `work` on `threads` rayon workers (0: rayon's global pool, all cores).
pub(crate) fn on_threads<T: Send>(
    threads: usize,
    work: impl FnOnce() -> T + Send,
) -> Result<T, EnvError> {
    if threads == 0 {
        return Ok(work());
    }
    Ok(rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| crate::error::config("threads", e.to_string()))?
        .install(work))
}

/// The checks of a validation run's configuration ([`validate`]'s errors).
pub(crate) fn check_run(cfg: &EnvConfig, v: &ValidationConfig) -> Result<(), EnvError> {
    cfg.validate()?;
    if v.episodes == 0 {
        return Err(crate::error::config(
            "episodes",
            "must be at least 1 (no episodes: no success rate)",
        ));
    }
    if v.episodes > MAX_EPISODES {
        return Err(crate::error::config(
            "episodes",
            format!(
                "{} is more than the {MAX_EPISODES} one run keeps records of",
                v.episodes
            ),
        ));
    }
    if let Some(r) = v.robust
        && (!r.is_finite() || r < 0.0)
    {
        return Err(crate::error::config(
            "robust",
            format!("relative std must be >= 0, got {r}"),
        ));
    }
    Ok(())
}
