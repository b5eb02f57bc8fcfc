//! Herdability charts (issue 15): how a policy pair's success depends on the number of herders
//! `n` and of targets `m`, over a grid of `(n, m)` cells, in the spirit of Lama and di Bernardo,
//! "Shepherding control and herdability in complex multiagent systems" (arXiv 2307.16797).
//!
//! The work is a list of **units**: for every applicable cell (policy, n, m) in grid order, its
//! episodes in chunks of [`GridConfig::chunk`]. Episode `i` of every cell runs on the validation
//! stream `episode_rng(seed, i)` ([`shepherd_env::validation_episode`]), whichever unit, shard,
//! thread or machine runs it, so any sharding merges into exactly the unsharded result:
//!
//! ```
//! use shepherd_rl::herdability::{GridConfig, Shard, merge, run_shard};
//! let grid = GridConfig { herders: vec![1, 2], targets: vec![1, 3], episodes: 3, chunk: 2,
//!     horizon: 400, policies: vec!["p2p".into()], ..GridConfig::default() };
//! let whole = run_shard(&grid, Shard::WHOLE, None, |_| {}).unwrap();
//! let parts: Vec<_> = (1..=3)
//!     .map(|k| run_shard(&grid, Shard::new(k, 3).unwrap(), None, |_| {}).unwrap())
//!     .collect();
//! let (a, b) = (merge(&[whole]).unwrap(), merge(&parts).unwrap());
//! assert_eq!(a.without_wall_times(), b.without_wall_times());
//! assert_eq!(a.cells.len(), 4);
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::plain_mlp::PlainMlp;
use crate::env::{
    DrivingController, EnvConfig, MlpDriver, MlpSelector, Scenario, Sensing, TargetSelector,
    ValidationConfig, validation_episode,
};
use crate::policy::{LocalDrivingRule, SelectorKind};
use crate::sim::{InitialCondition, RadiusLaw};

/// Errors of a herdability sweep.
#[derive(Debug, thiserror::Error)]
pub enum HerdabilityError {
    /// A grid setting is invalid.
    #[error("invalid herdability setting {field}: {msg}")]
    Config {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        msg: String,
    },
    /// A policy name is not known.
    #[error(
        "unknown policy '{0}' (learned, or a heuristic selector such as p2p or voronoi, optionally +rule or +learned for the driver)"
    )]
    UnknownPolicy(String),
    /// The environment or a controller refused.
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    /// A policy could not be built.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// A shipped network could not be loaded.
    #[error(transparent)]
    Pretrained(#[from] crate::policy::pretrained::PretrainedError),
    /// Reading or writing a result file.
    #[error("{path}: {msg}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What happened.
        msg: String,
    },
    /// Shard files that do not make one sweep.
    #[error("cannot merge: {0}")]
    Merge(String),
}

fn config_err(field: &'static str, msg: impl Into<String>) -> HerdabilityError {
    HerdabilityError::Config {
        field,
        msg: msg.into(),
    }
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> HerdabilityError {
    HerdabilityError::Io {
        path: path.to_path_buf(),
        msg: e.to_string(),
    }
}

/// How the initial disc's radius depends on `m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiscRadius {
    /// `radius_at_100 · √(m / 100)`: the target density of 10h100t (60 at m = 100) in every cell.
    Sqrt {
        /// The radius at m = 100.
        radius_at_100: f64,
    },
    /// The same radius for every m (the density axis: density grows with m).
    Fixed(f64),
}

impl DiscRadius {
    /// The radius for `m` targets.
    pub fn for_targets(&self, m: usize) -> f64 {
        match *self {
            DiscRadius::Sqrt { radius_at_100 } => radius_at_100 * (m as f64 / 100.0).sqrt(),
            DiscRadius::Fixed(r) => r,
        }
    }
}

/// A herdability sweep: every policy × every `n` × every `m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridConfig {
    /// Policy pairs (see [`Policy::parse`]).
    pub policies: Vec<String>,
    /// Herder numbers `n`.
    pub herders: Vec<usize>,
    /// Target numbers `m`.
    pub targets: Vec<usize>,
    /// Episodes per cell.
    pub episodes: u64,
    /// Seed: episode `i` of every cell uses the validation stream `(seed, i)`.
    pub seed: u64,
    /// Initial disc radius as a function of `m`.
    pub radius: DiscRadius,
    /// Radius law of the initial disc (10h100t: radius-uniform).
    pub law: RadiusLaw,
    /// Horizon `N_h` of every episode.
    pub horizon: u64,
    /// What each herder senses (the paper's: nearest).
    pub sensing: Sensing,
    /// Episodes per unit of work (the granularity of sharding and of restarts).
    pub chunk: u64,
    /// Simulator engine (default: exact, the reference bits; fast: the vectorised kernel,
    /// the same statistics within sampling noise, not the same bits).
    #[serde(default)]
    pub engine: crate::sim::Engine,
    /// Episodes in flight per unit for the learned pair (selection and driving networks): they
    /// run in lockstep with batched forwards, the same results
    /// ([`validate_lockstep`](crate::env::validate_lockstep)); 0 runs them one at a time.
    #[serde(default = "default_lanes")]
    pub lanes: usize,
}

fn default_lanes() -> usize {
    crate::env::lockstep::DEFAULT_LANES
}

impl Default for GridConfig {
    /// The default grid on the 10h100t law (unbounded plane, radius-uniform disc,
    /// `N_h = 20000`), the radius growing as √m, 50 episodes per cell: n ∈ {1, 2, 3, 5, 10} ×
    /// m ∈ {1, 2, 5, 10, 20, 50}, which fits in 30 minutes on 2 cores for the three default
    /// policies (the full n ∈ {1, …, 20} × m ∈ {1, …, 200} grid costs hours: docs/HERDABILITY.md).
    fn default() -> Self {
        GridConfig {
            policies: vec!["learned".into(), "p2p".into(), "voronoi".into()],
            herders: vec![1, 2, 3, 5, 10],
            targets: vec![1, 2, 5, 10, 20, 50],
            episodes: 50,
            seed: 0,
            radius: DiscRadius::Sqrt {
                radius_at_100: 60.0,
            },
            law: RadiusLaw::RadiusUniform,
            horizon: 20_000,
            sensing: Sensing::Nearest,
            chunk: 10,
            engine: crate::sim::Engine::Exact,
            lanes: default_lanes(),
        }
    }
}

impl GridConfig {
    /// Checks every setting (and every policy name).
    pub fn check(&self) -> Result<(), HerdabilityError> {
        let check_sizes = |field: &'static str, v: &[usize], max: usize| {
            if v.is_empty() {
                return Err(config_err(field, "is empty"));
            }
            if let Some(&bad) = v.iter().find(|&&x| x == 0 || x > max) {
                return Err(config_err(field, format!("{bad} is not in 1..={max}")));
            }
            let mut s = v.to_vec();
            s.sort_unstable();
            s.dedup();
            if s.len() != v.len() {
                return Err(config_err(field, "has a repeated value"));
            }
            Ok(())
        };
        check_sizes("herders", &self.herders, 100_000)?;
        check_sizes("targets", &self.targets, 1_000_000)?;
        if self.policies.is_empty() {
            return Err(config_err("policies", "is empty"));
        }
        for p in &self.policies {
            Policy::parse(p)?;
        }
        if self.episodes == 0 || self.episodes > 1_000_000 {
            return Err(config_err(
                "episodes",
                format!("{} is not in 1..=1000000", self.episodes),
            ));
        }
        if self.chunk == 0 {
            return Err(config_err("chunk", "must be at least 1"));
        }
        if self.horizon == 0 {
            return Err(config_err("horizon", "must be at least 1"));
        }
        let r = match self.radius {
            DiscRadius::Sqrt { radius_at_100 } => radius_at_100,
            DiscRadius::Fixed(r) => r,
        };
        if !(r.is_finite() && r > 0.0) {
            return Err(config_err(
                "radius",
                format!("must be finite and > 0, got {r}"),
            ));
        }
        Ok(())
    }

    /// The cells in grid order (policy, then n, then m).
    pub fn cells(&self) -> Vec<CellKey> {
        let mut out = Vec::new();
        for p in &self.policies {
            for &n in &self.herders {
                for &m in &self.targets {
                    out.push(CellKey {
                        policy: p.clone(),
                        herders: n,
                        targets: m,
                    });
                }
            }
        }
        out
    }

    /// The environment of one cell for `policy`, or why the policy cannot run there.
    pub fn cell_config(&self, policy: &Policy, n: usize, m: usize) -> Result<EnvConfig, String> {
        let (n_hat, m_hat) = policy.sensed(n, m)?;
        let mut cfg = Scenario::Large10h100t.config();
        cfg.herders = n;
        cfg.targets = m;
        cfg.n_hat = n_hat;
        cfg.m_hat = m_hat;
        cfg.horizon = self.horizon;
        cfg.sensing = self.sensing;
        for ic in [&mut cfg.herder_ic, &mut cfg.target_ic] {
            if let InitialCondition::Disc { law, .. } = ic {
                *law = self.law;
            }
        }
        cfg.set_disc_radius(self.radius.for_targets(m));
        Ok(cfg)
    }

    /// The units of work, in order: each applicable cell's episodes in chunks.
    pub fn units(&self) -> Result<Vec<Unit>, HerdabilityError> {
        let mut out = Vec::new();
        for (cell, key) in self.cells().into_iter().enumerate() {
            let policy = Policy::parse(&key.policy)?;
            if self.cell_config(&policy, key.herders, key.targets).is_err() {
                continue;
            }
            let mut first = 0;
            while first < self.episodes {
                let count = self.chunk.min(self.episodes - first);
                out.push(Unit { cell, first, count });
                first += count;
            }
        }
        Ok(out)
    }
}

/// One cell of the grid.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CellKey {
    /// Policy name.
    pub policy: String,
    /// Herders `n`.
    pub herders: usize,
    /// Targets `m`.
    pub targets: usize,
}

/// Episodes `first .. first + count` of cell number `cell` (in [`GridConfig::cells`] order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Unit {
    /// Index into [`GridConfig::cells`].
    pub cell: usize,
    /// First episode index.
    pub first: u64,
    /// Number of episodes.
    pub count: u64,
}

/// Shard `k` of `n` (1-based, as `--shard K/N` and Slurm's `--array=1-N`): units `u` with
/// `u mod n = k − 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, `1..=of`.
    pub k: u64,
    /// Number of shards.
    pub of: u64,
}

impl Shard {
    /// The whole sweep as one shard.
    pub const WHOLE: Shard = Shard { k: 1, of: 1 };

    /// Shard `k` of `of`.
    pub fn new(k: u64, of: u64) -> Result<Self, HerdabilityError> {
        if of == 0 || k == 0 || k > of {
            return Err(config_err("shard", format!("{k}/{of}: need 1 <= K <= N")));
        }
        Ok(Shard { k, of })
    }

    /// Parses `K/N`.
    pub fn parse(s: &str) -> Result<Self, HerdabilityError> {
        let bad = || config_err("shard", format!("'{s}' is not K/N (for example 2/4)"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        Shard::new(
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        )
    }

    /// Whether unit number `unit_index` (in [`GridConfig::units`] order) is this shard's.
    pub fn owns(&self, unit_index: usize) -> bool {
        unit_index as u64 % self.of == self.k - 1
    }
}

/// What one episode gave (the trajectory-free part of an [`crate::env::EpisodeRecord`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode index within the cell.
    pub episode: u64,
    /// `τ*`, if the episode succeeded.
    pub settling_time: Option<u64>,
    /// Cooperative metric (one herder: none).
    pub cm: Option<f64>,
    /// Steps simulated.
    pub steps: u64,
    /// Wall seconds of this episode on one core.
    pub wall_s: f64,
}

/// The episodes of one unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnitResult {
    /// The cell.
    pub cell: CellKey,
    /// The unit.
    pub unit: Unit,
    /// Its episodes, in index order.
    pub episodes: Vec<EpisodeResult>,
}

/// What one shard wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardResult {
    /// The sweep.
    pub grid: GridConfig,
    /// Which shard.
    pub shard: Shard,
    /// Its units, in unit order.
    pub units: Vec<UnitResult>,
}

/// One cell of the merged charts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// Policy name.
    pub policy: String,
    /// Herders `n`.
    pub herders: usize,
    /// Targets `m`.
    pub targets: usize,
    /// Initial disc radius.
    pub disc_radius: f64,
    /// Why the policy cannot run in this cell (then there are no episodes), e.g. the learned
    /// selection network senses 5 targets and the cell has fewer.
    pub not_applicable: Option<String>,
    /// Episodes run.
    pub episodes: u64,
    /// Successful episodes.
    pub successes: u64,
    /// `successes / episodes` (none without episodes).
    pub success_rate: Option<f64>,
    /// Mean `τ*` over the successes (none without a success).
    pub settling_time_mean: Option<f64>,
    /// Population standard deviation of `τ*` over the successes.
    pub settling_time_std: Option<f64>,
    /// Mean CM over the episodes where it is defined (n ≥ 2).
    pub cm: Option<f64>,
    /// Mean steps per episode.
    pub mean_steps: Option<f64>,
    /// Sum of the episodes' wall seconds (one-core time of the cell).
    pub wall_s: f64,
}

/// The merged sweep: every cell, in grid order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Charts {
    /// The sweep.
    pub grid: GridConfig,
    /// Every cell in [`GridConfig::cells`] order.
    pub cells: Vec<CellResult>,
}

impl Charts {
    /// A copy with every wall time set to 0 (what must not depend on the sharding).
    pub fn without_wall_times(&self) -> Charts {
        let mut c = self.clone();
        for cell in &mut c.cells {
            cell.wall_s = 0.0;
        }
        c
    }

    /// The cell of `policy` at `(n, m)`.
    pub fn cell(&self, policy: &str, n: usize, m: usize) -> Option<&CellResult> {
        self.cells
            .iter()
            .find(|c| c.policy == policy && c.herders == n && c.targets == m)
    }

    /// For each `m`, the smallest `n` of the grid whose success rate is at least `threshold`
    /// (none if no `n` reaches it).
    pub fn minimum_herders(&self, policy: &str, threshold: f64) -> Vec<(usize, Option<usize>)> {
        self.grid
            .targets
            .iter()
            .map(|&m| {
                let mut ns: Vec<usize> = self
                    .cells
                    .iter()
                    .filter(|c| c.policy == policy && c.targets == m)
                    .filter(|c| c.success_rate.is_some_and(|s| s >= threshold))
                    .map(|c| c.herders)
                    .collect();
                ns.sort_unstable();
                (m, ns.first().copied())
            })
            .collect()
    }

    /// One CSV row per cell (empty fields where there is nothing to report).
    pub fn to_csv(&self) -> String {
        let f = |x: Option<f64>| x.map(|v| format!("{v}")).unwrap_or_default();
        let mut s = String::from(
            "policy,herders,targets,disc_radius,not_applicable,episodes,successes,success_rate,settling_time_mean,settling_time_std,cm,mean_steps,wall_s\n",
        );
        for c in &self.cells {
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                c.policy,
                c.herders,
                c.targets,
                c.disc_radius,
                c.not_applicable.as_deref().unwrap_or(""),
                c.episodes,
                c.successes,
                f(c.success_rate),
                f(c.settling_time_mean),
                f(c.settling_time_std),
                f(c.cm),
                f(c.mean_steps),
                c.wall_s
            ));
        }
        s
    }
}

/// A policy pair: a target selector and a driving controller.
#[derive(Debug, Clone)]
pub struct Policy {
    selector: SelectorChoice,
    driver: DriverChoice,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SelectorChoice {
    Learned,
    Heuristic(SelectorKind),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum DriverChoice {
    Learned,
    Rule,
}

/// A boxed selector and driver for one episode.
type Controllers = (Box<dyn TargetSelector>, Box<dyn DrivingController>);

/// The shipped networks, loaded once per sweep.
struct Networks {
    driving: PlainMlp,
    selection: PlainMlp,
    cooperative: PlainMlp,
}

/// The error of a learned policy without the shipped networks.
fn no_networks() -> HerdabilityError {
    config_err("policies", "a learned policy needs the shipped networks")
}

impl Networks {
    /// The learned selector at `cfg`'s sensing: the cooperative network when it senses another
    /// herder, the 1h5t selection network otherwise.
    fn selector(&self, cfg: &EnvConfig) -> Result<MlpSelector, HerdabilityError> {
        let net = if cfg.n_hat >= 2 {
            &self.cooperative
        } else {
            &self.selection
        };
        Ok(MlpSelector::new(net.clone(), cfg.n_hat, cfg.m_hat)?)
    }

    /// The shipped driving network as a driver for `cfg`'s model.
    fn driver(&self, cfg: &EnvConfig) -> Result<MlpDriver, HerdabilityError> {
        Ok(MlpDriver::new(self.driving.clone(), cfg.model.v_max_h)?)
    }

    fn load() -> Result<Self, HerdabilityError> {
        Ok(Networks {
            driving: crate::policy::pretrained::driving_network()?,
            selection: crate::policy::pretrained::selection_network()?,
            cooperative: crate::policy::pretrained::cooperative_network()?,
        })
    }
}

/// The sensed counts of the shipped networks: the selection network (n = 1) n̂ = 1, the
/// cooperative one n̂ = 2, both m̂ = 5.
const LEARNED_M_HAT: usize = 5;

impl Policy {
    /// `learned` (the shipped driving network and the shipped selection network: the
    /// cooperative n̂ = 2 one when n ≥ 2, the 1h5t one when n = 1), or a heuristic selector
    /// name (`p2p`, `voronoi`, `farthest`, `local-voronoi`, …) driven by the local driving rule;
    /// `SELECTOR+rule` / `SELECTOR+learned` choose the driver explicitly.
    pub fn parse(name: &str) -> Result<Self, HerdabilityError> {
        let unknown = || HerdabilityError::UnknownPolicy(name.to_string());
        let (sel, drv) = match name.split_once('+') {
            Some((s, d)) => (s, Some(d)),
            None => (name, None),
        };
        let selector = if sel == "learned" {
            SelectorChoice::Learned
        } else {
            SelectorChoice::Heuristic(SelectorKind::parse(sel).map_err(|_| unknown())?)
        };
        let driver = match drv {
            None if selector == SelectorChoice::Learned => DriverChoice::Learned,
            None => DriverChoice::Rule,
            Some("learned") => DriverChoice::Learned,
            Some("rule") => DriverChoice::Rule,
            Some(_) => return Err(unknown()),
        };
        Ok(Policy { selector, driver })
    }

    /// `(n̂, m̂)` of this policy at `(n, m)`, or why it cannot run there.
    fn sensed(&self, n: usize, m: usize) -> Result<(usize, usize), String> {
        match self.selector {
            SelectorChoice::Learned => {
                if m < LEARNED_M_HAT {
                    return Err(format!(
                        "the learned selection networks sense m̂ = {LEARNED_M_HAT} targets; the cell has {m}"
                    ));
                }
                Ok((n.min(2), LEARNED_M_HAT))
            }
            SelectorChoice::Heuristic(_) => Ok((n.min(2), m.min(LEARNED_M_HAT))),
        }
    }

    fn build(
        &self,
        nets: Option<&Networks>,
        cfg: &EnvConfig,
        seed: u64,
        episode: u64,
    ) -> Result<Controllers, HerdabilityError> {
        let selector: Box<dyn TargetSelector> = match self.selector {
            SelectorChoice::Learned => Box::new(nets.ok_or_else(no_networks)?.selector(cfg)?),
            SelectorChoice::Heuristic(k) => {
                k.build(seed ^ episode.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            }
        };
        let driver: Box<dyn DrivingController> = match self.driver {
            DriverChoice::Learned => Box::new(nets.ok_or_else(no_networks)?.driver(cfg)?),
            DriverChoice::Rule => Box::new(LocalDrivingRule::for_lambda(5.0, cfg.model.lambda)?),
        };
        Ok((selector, driver))
    }

    /// The plain learned pair, when both layers are networks: such cells run in lockstep.
    fn learned_pair(
        &self,
        nets: Option<&Networks>,
        cfg: &EnvConfig,
    ) -> Result<Option<(MlpSelector, MlpDriver)>, HerdabilityError> {
        if self.selector != SelectorChoice::Learned || self.driver != DriverChoice::Learned {
            return Ok(None);
        }
        let nets = nets.ok_or_else(no_networks)?;
        Ok(Some((nets.selector(cfg)?, nets.driver(cfg)?)))
    }

    fn needs_networks(&self) -> bool {
        self.selector == SelectorChoice::Learned || self.driver == DriverChoice::Learned
    }
}

fn unit_file(dir: &Path, key: &CellKey, unit: &Unit, engine: crate::sim::Engine) -> PathBuf {
    let policy: String = key
        .policy
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    // Exact units keep the names they had before engines existed.
    let engine = match engine {
        crate::sim::Engine::Exact => "",
        crate::sim::Engine::Fast => "_fast",
        crate::sim::Engine::Batch => "_batch",
    };
    dir.join(format!(
        "{policy}_n{}_m{}_e{}-{}{engine}.json",
        key.herders,
        key.targets,
        unit.first,
        unit.first + unit.count
    ))
}

/// A finished unit on disk: reused by any later sweep whose cell has the same environment,
/// policy, seed and episode range (a grid may grow or shrink around it).
#[derive(Serialize, Deserialize)]
struct UnitFile {
    env: EnvConfig,
    /// Absent in units written before the fast engine existed: exact.
    #[serde(default)]
    engine: crate::sim::Engine,
    policy: String,
    seed: u64,
    first: u64,
    count: u64,
    episodes: Vec<EpisodeResult>,
}

/// Progress of a shard: called after every finished unit with the episodes it ran.
pub type Progress<'a> = dyn Fn(u64) + Sync + 'a;

/// Runs this shard's units: their episodes in parallel on rayon's pool. With `units_dir`, each
/// finished unit is written there atomically (one JSON file), and units already there (from a
/// killed run, or any sweep with the same cell environment, policy, seed and episode range) are
/// read back instead of run again.
pub fn run_shard(
    grid: &GridConfig,
    shard: Shard,
    units_dir: Option<&Path>,
    progress: impl Fn(u64) + Sync,
) -> Result<ShardResult, HerdabilityError> {
    grid.check()?;
    let nets = if grid
        .policies
        .iter()
        .any(|p| Policy::parse(p).is_ok_and(|p| p.needs_networks()))
    {
        Some(Networks::load()?)
    } else {
        None
    };
    if let Some(dir) = units_dir {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    let cells = grid.cells();
    let mine: Vec<Unit> = grid
        .units()?
        .into_iter()
        .enumerate()
        .filter(|(i, _)| shard.owns(*i))
        .map(|(_, u)| u)
        .collect();
    let vcfg = ValidationConfig {
        episodes: grid.episodes,
        seed: grid.seed,
        engine: grid.engine,
        ..Default::default()
    };
    let run_unit = |unit: &Unit| -> Result<UnitResult, HerdabilityError> {
        let key = &cells[unit.cell];
        let policy = Policy::parse(&key.policy)?;
        let cfg = grid
            .cell_config(&policy, key.herders, key.targets)
            .map_err(|m| config_err("policies", m))?;
        let path = units_dir.map(|d| unit_file(d, key, unit, grid.engine));
        if let Some(p) = &path
            && let Ok(bytes) = std::fs::read(p)
            && let Ok(f) = serde_json::from_slice::<UnitFile>(&bytes)
            && (f.env == cfg && f.policy == key.policy && f.seed == grid.seed)
            && f.engine == grid.engine
            && (f.first, f.count) == (unit.first, unit.count)
        {
            progress(unit.count);
            return Ok(UnitResult {
                cell: key.clone(),
                unit: *unit,
                episodes: f.episodes,
            });
        }
        // Writes the unit's file (atomically) and reports it.
        let finish = |result: UnitResult| -> Result<UnitResult, HerdabilityError> {
            if let Some(p) = &path {
                let file = UnitFile {
                    env: cfg,
                    engine: grid.engine,
                    policy: key.policy.clone(),
                    seed: grid.seed,
                    first: unit.first,
                    count: unit.count,
                    episodes: result.episodes.clone(),
                };
                let bytes = serde_json::to_vec(&file).map_err(|e| io_err(p, e))?;
                crate::dqn::checkpoint::write_atomic(p, &bytes).map_err(|e| io_err(p, e))?;
            }
            progress(unit.count);
            Ok(result)
        };
        let nets_ref = nets.as_ref();
        if let Some((sel, drv)) = policy
            .learned_pair(nets_ref, &cfg)?
            .filter(|_| grid.lanes > 0)
        {
            // Lockstep (the same records as one at a time); each episode's wall time is the
            // unit's in proportion to its steps.
            let start = Instant::now();
            let range = unit.first..unit.first + unit.count;
            let recs = crate::env::lockstep::lockstep_episodes(
                &cfg,
                &vcfg,
                &sel,
                &drv,
                range,
                grid.lanes,
                &|| {},
            )?;
            let wall = start.elapsed().as_secs_f64();
            let steps: u64 = recs.iter().map(|r| r.steps).sum::<u64>().max(1);
            let episodes = recs
                .iter()
                .map(|rec| EpisodeResult {
                    episode: rec.episode,
                    settling_time: rec.settling_time,
                    cm: rec.cm,
                    steps: rec.steps,
                    wall_s: wall * rec.steps as f64 / steps as f64,
                })
                .collect();
            return finish(UnitResult {
                cell: key.clone(),
                unit: *unit,
                episodes,
            });
        }
        let episodes: Result<Vec<EpisodeResult>, HerdabilityError> = (unit.first
            ..unit.first + unit.count)
            .into_par_iter()
            .map(|i| {
                let start = Instant::now();
                let (s, d) = policy.build(nets_ref, &cfg, grid.seed, i)?;
                let rec = validation_episode(&cfg, &vcfg, i, s, d)?;
                Ok(EpisodeResult {
                    episode: i,
                    settling_time: rec.settling_time,
                    cm: rec.cm,
                    steps: rec.steps,
                    wall_s: start.elapsed().as_secs_f64(),
                })
            })
            .collect();
        finish(UnitResult {
            cell: key.clone(),
            unit: *unit,
            episodes: episodes?,
        })
    };
    let units: Result<Vec<UnitResult>, HerdabilityError> = mine.par_iter().map(run_unit).collect();
    Ok(ShardResult {
        grid: grid.clone(),
        shard,
        units: units?,
    })
}

/// Merges shard results (in any order) into the charts. Every shard must be of the same grid,
/// and together they must hold every unit exactly once.
pub fn merge(shards: &[ShardResult]) -> Result<Charts, HerdabilityError> {
    let first = shards
        .first()
        .ok_or_else(|| HerdabilityError::Merge("no shard results".into()))?;
    let grid = first.grid.clone();
    grid.check()?;
    if let Some(s) = shards.iter().find(|s| s.grid != grid) {
        return Err(HerdabilityError::Merge(format!(
            "shard {}/{} is of a different grid",
            s.shard.k, s.shard.of
        )));
    }
    let cells = grid.cells();
    let mut by_cell: BTreeMap<usize, BTreeMap<u64, EpisodeResult>> = BTreeMap::new();
    for s in shards {
        for u in &s.units {
            if cells.get(u.unit.cell) != Some(&u.cell) {
                return Err(HerdabilityError::Merge(format!(
                    "unit of cell {:?} does not match the grid",
                    u.cell
                )));
            }
            let eps = by_cell.entry(u.unit.cell).or_default();
            for e in &u.episodes {
                if eps.insert(e.episode, e.clone()).is_some() {
                    return Err(HerdabilityError::Merge(format!(
                        "episode {} of {:?} appears twice",
                        e.episode, u.cell
                    )));
                }
            }
        }
    }
    let mut out = Vec::with_capacity(cells.len());
    for (i, key) in cells.iter().enumerate() {
        let policy = Policy::parse(&key.policy)?;
        let radius = grid.radius.for_targets(key.targets);
        let mut cell = CellResult {
            policy: key.policy.clone(),
            herders: key.herders,
            targets: key.targets,
            disc_radius: radius,
            not_applicable: None,
            episodes: 0,
            successes: 0,
            success_rate: None,
            settling_time_mean: None,
            settling_time_std: None,
            cm: None,
            mean_steps: None,
            wall_s: 0.0,
        };
        if let Err(why) = grid.cell_config(&policy, key.herders, key.targets) {
            cell.not_applicable = Some(why);
            out.push(cell);
            continue;
        }
        let eps = by_cell.remove(&i).unwrap_or_default();
        if eps.len() as u64 != grid.episodes {
            return Err(HerdabilityError::Merge(format!(
                "cell {} n={} m={} has {} of its {} episodes (a shard is missing or unfinished)",
                key.policy,
                key.herders,
                key.targets,
                eps.len(),
                grid.episodes
            )));
        }
        let eps: Vec<EpisodeResult> = eps.into_values().collect();
        let taus: Vec<f64> = eps
            .iter()
            .filter_map(|e| e.settling_time.map(|t| t as f64))
            .collect();
        let cms: Vec<f64> = eps.iter().filter_map(|e| e.cm).collect();
        let (tau_mean, tau_std) = mean_std_opt(&taus);
        cell.episodes = eps.len() as u64;
        cell.successes = taus.len() as u64;
        cell.success_rate = Some(taus.len() as f64 / eps.len() as f64);
        cell.settling_time_mean = tau_mean;
        cell.settling_time_std = tau_std;
        cell.cm = (!cms.is_empty()).then(|| cms.iter().sum::<f64>() / cms.len() as f64);
        cell.mean_steps = Some(eps.iter().map(|e| e.steps as f64).sum::<f64>() / eps.len() as f64);
        cell.wall_s = eps.iter().map(|e| e.wall_s).sum();
        out.push(cell);
    }
    Ok(Charts { grid, cells: out })
}

fn mean_std_opt(v: &[f64]) -> (Option<f64>, Option<f64>) {
    let (m, s) = crate::env::validation::mean_std(v);
    (m.is_finite().then_some(m), s.is_finite().then_some(s))
}

/// Reads a shard file written by the `herdability` example.
pub fn read_shard(path: &Path) -> Result<ShardResult, HerdabilityError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    serde_json::from_slice(&bytes)
        .map_err(|e| io_err(path, format!("not a herdability shard file: {e}")))
}

/// Writes `value` as pretty JSON, atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), HerdabilityError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|e| io_err(path, e))?;
    bytes.push(b'\n');
    crate::dqn::checkpoint::write_atomic(path, &bytes).map_err(|e| io_err(path, e))
}
