//! The driving (low-level) controller's trainer: one herder, one target (paper §"Driving
//! sub-task"); `examples/train_driving.rs` is its command line.
//!
//! ```text
//! cargo run --release --example train_driving -- --seed 0 --out runs/driving
//! ```
//!
//! Defaults are the paper's (Table "Hyperparameters"): learning rate 1e-4, batch 64, γ 0.99,
//! ε = 0.1 constant, buffer 10,000 with 1,000 minimum, target update C = 1, network 6-128-64-25,
//! N_h = 2000, N_t = 200, at most E = 2000 episodes, quadrant-balanced initial conditions and the
//! early stop "10 consecutive successes in each quadrant, 40 in a row overall".
//! What the paper leaves open, and our choice: the loss (MSE), the optimiser (Adam), what C
//! counts (episodes: the target network is synchronised every C episodes), and the size of the
//! initial-condition square (`--ic-half-width`, default L/2 = 50).
//!
//! Every `--eval-every` episodes the greedy network is evaluated on the validation protocol (on a
//! seed stream apart from the validation seeds) and the best one is kept: DQN's last network is
//! often not its best. With `--eval-p2p-episodes N` it is also evaluated as the driver of P2P on
//! 2h5t, and the mean of the two success rates decides.
//!
//! Beyond the paper: `--init FILE` fine-tunes an existing network, and `--ic-half-widths 50,100`
//! cycles the initial-condition square's size (every four episodes), so the network also sees
//! the far-away states that multi-target episodes reach; pair it with a longer `--horizon`.
//! Writes into `--out`: `driving.safetensors` (the result), `driving-last.*` (a dqn-core checkpoint
//! of the final agent), `run.json` (provenance, config, summary), `episodes.csv` (one row per episode),
//! and `learning_curve.svg/.png` (cumulative reward per episode, moving average of 100).
//! With `--ship-to DIR` it also writes `DIR/driving.safetensors` + `DIR/driving.json`.
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::sim::rand::Rng;
use anyhow::{Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::{
    BestNetwork, BestRecord, ResumeArgs, ResumeOptions, Selection, TrainingAverage,
    check_resumed_config, finite, one, one_u8, report_two_thread_steps, safetensors_bytes,
    write_result,
};
use crate::dqn::{DqnAgent, DqnConfig, Exploration, TargetUpdateUnit, Transition};
use crate::env::{
    DrivingConfig, DrivingEnv, DrivingReward, EpisodeRecord, FirstVisible, MlpDriver, Scenario,
    ValidationConfig, episode_rng, protocol::driving_training_ics, validate,
};
use crate::plot::{BLUE, Figure, Series, moving_average};
use crate::policy::SelectorKind;
use crate::provenance::Provenance;
use crate::resume::{Checkpoints, Resumed, StopSignal, append_line, truncate_rows};
use crate::sim::{InitialCondition, State, Vec2};

/// Command-line knobs of the driving trainer; defaults are the paper's.
#[derive(Parser, Debug, Clone, Serialize, Deserialize)]
#[command(about = "Train the driving controller (n = 1, m = 1) with DQN")]
#[command(args_override_self = true)]
pub struct DrivingArgs {
    /// Seed (environment streams, network init, exploration, replay sampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Maximum number of episodes E.
    #[arg(long, default_value_t = 2000)]
    pub episodes: u64,
    /// Stop after this many seconds of training (checkpoint, log and figures are still written).
    #[arg(long)]
    pub max_seconds: Option<f64>,
    /// Horizon N_h.
    #[arg(long, default_value_t = 2000)]
    pub horizon: u64,
    /// Settling steps N_t.
    #[arg(long, default_value_t = 200)]
    pub settle_steps: u64,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4)]
    pub learning_rate: f64,
    /// Minibatch size.
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Discount γ.
    #[arg(long, default_value_t = 0.99)]
    pub gamma: f64,
    /// Multiplier on the reward fed to the learner (the logged cumulative reward stays unscaled).
    #[arg(long, default_value_t = 1.0)]
    pub reward_scale: f64,
    /// Exploration rate ε (constant, the paper's Table: no decay for this network; the start
    /// of the ramp with `--exploration-decay`).
    #[arg(long, default_value_t = 0.1)]
    pub exploration_rate: f64,
    /// Let ε fall linearly by this much per tick (a decision, or a gradient step with
    /// `--exploration-clock gradient-steps`) from `--exploration-rate` to
    /// `--exploration-final`, as the paper authors' agent template does (5e-7 per learning
    /// step to 0.01). Not the paper's reading: its Table gives this network no decay, so ε
    /// stays constant unless this is given.
    #[arg(long)]
    #[serde(default)]
    pub exploration_decay: Option<f64>,
    /// The floor of the `--exploration-decay` ramp (default 0.01, the authors' template's).
    #[arg(long, requires = "exploration_decay")]
    #[serde(default)]
    pub exploration_final: Option<f64>,
    /// Replay capacity.
    #[arg(long, default_value_t = 10_000)]
    pub buffer_size: usize,
    /// Minimum replay size before learning.
    #[arg(long, default_value_t = 1_000)]
    pub learning_starts: usize,
    /// Synchronise the target network every C episodes (or steps, see --target-update-unit).
    #[arg(long, default_value_t = 1)]
    pub target_update_interval: u64,
    /// What C counts: episodes (our reading of the paper), steps (environment steps) or
    /// gradient-steps (the paper authors' agent: every 1000 learning steps).
    #[arg(long, default_value = "episodes")]
    pub target_update_unit: String,
    /// Reward weight on the herder–target distance |T − H| (default 0.5: the paper's k1 as its
    /// text and the authors' code place it; the paper's equation puts k1 on |T| instead, the
    /// reading `--herder-target-weight 1 --target-goal-weight 0.5`).
    #[arg(long)]
    #[serde(default)]
    pub herder_target_weight: Option<f64>,
    /// Reward weight on the target–goal distance |T| (default 1, the paper's k2 as its text
    /// places it).
    #[arg(long)]
    #[serde(default)]
    pub target_goal_weight: Option<f64>,
    /// Optimiser, replay sampling, ε clock.
    #[command(flatten)]
    #[serde(flatten)]
    pub conventions: super::conventions::AgentConventions,
    /// The model's parameters (σ, λ, …), in training and in the greedy evaluations.
    #[command(flatten)]
    #[serde(default)]
    pub model: crate::model_args::ModelArgs,
    /// Environment steps per gradient update.
    #[arg(long, default_value_t = 1)]
    pub train_freq: usize,
    /// Gradient steps per update.
    #[arg(long, default_value_t = 1)]
    pub gradient_steps: usize,
    /// Loss: mse or huber.
    #[arg(long, default_value = "mse")]
    pub loss: String,
    /// Gradient-norm clipping (none if absent).
    #[arg(long)]
    pub max_grad_norm: Option<f64>,
    /// Double DQN targets.
    #[arg(long, default_value_t = false)]
    pub double_dqn: bool,
    /// Hidden layer sizes.
    #[arg(long, value_delimiter = ',', default_value = "128,64")]
    pub hidden: Vec<usize>,
    /// Half-width of the square in which initial positions are drawn (target: one quadrant of
    /// it, cycling; herder: all of it). Default L/2 = 50: the paper's "uniformly across the
    /// plane" read literally (L = 100) puts many targets more than N_h steps of herding away
    /// (the target moves at most 1 unit/s), so no episode sequence could meet the early stop.
    #[arg(long, default_value_t = 50.0)]
    pub ic_half_width: f64,
    /// Several half-widths, cycled every four episodes (one quadrant cycle each), e.g. `50,100`:
    /// training on a wider domain teaches the network the far-away states that multi-target
    /// episodes reach (a target pushed out to |T| ≈ 100 by the other herder). Overrides
    /// `--ic-half-width`.
    #[arg(long, value_delimiter = ',')]
    pub ic_half_widths: Option<Vec<f64>>,
    /// Start from these weights (a 6-…-25 safetensors, ours or the authors' naming) instead of a
    /// random initialisation: fine-tuning.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Start some episodes from recorded states instead: a `validate --failures` JSON (1h1t,
    /// trajectories every 100 steps), e.g. of a seed apart from the validation seeds. Every
    /// snapshot after step 0 is a candidate (herder and target positions, target at rest); the
    /// episode's stream `(seed, episode | 1 << 61)` picks one. Teaches the network the states
    /// where the previous one got stuck.
    #[arg(long)]
    pub start_states: Option<PathBuf>,
    /// With `--start-states`: every this-many-th episode starts from a recorded state.
    #[arg(long, default_value_t = 2)]
    pub start_state_every: u64,
    /// Early stop: consecutive successes required in each quadrant (0 disables early stopping).
    #[arg(long, default_value_t = 10)]
    pub per_quadrant: u64,
    /// Early stop: consecutive successes required overall.
    #[arg(long, default_value_t = 40)]
    pub consecutive: u64,
    /// Every this many episodes, evaluate the greedy network on the validation protocol
    /// (radius-uniform disc of radius L/2) and keep the best one (0 disables; then the last
    /// network is the result).
    #[arg(long, default_value_t = 50)]
    pub eval_every: u64,
    /// Keep instead the network at the episode where the mean cumulative reward of the last W
    /// training episodes (fewer at the start) was highest, as the paper authors' agent
    /// template saves its model whenever that average improves (not in the paper, whose
    /// figure shows "the policy saved at" an episode before its early stop; 0 = off; needs
    /// `--eval-every 0`).
    #[arg(long, default_value_t = 0)]
    #[serde(default)]
    pub keep_best_training_average: u64,
    /// Episodes per evaluation.
    #[arg(long, default_value_t = 100)]
    pub eval_episodes: u64,
    /// Seed of the evaluation episodes (kept apart from validation seeds 0–99 by default).
    #[arg(long, default_value_t = 1_000_000)]
    pub eval_seed: u64,
    /// Also evaluate the greedy network as the driver of P2P on 2h5t (n_w = 1, N_h 10,000) for
    /// this many episodes, and keep the network with the best mean of the two success rates
    /// (0: the 1h1t evaluation alone decides).
    #[arg(long, default_value_t = 0)]
    pub eval_p2p_episodes: u64,
    /// Also keep every evaluated network as `<out>/driving-ep<N>.safetensors` (for
    /// `average_networks`: a mean of a refinement's checkpoints).
    #[arg(long, default_value_t = false)]
    #[serde(default)]
    pub save_every_eval: bool,
    /// Threads of each greedy evaluation (its episodes are split across them; every episode has
    /// its own random stream, so the results are the same for any number; 0: all cores, as
    /// for the selection trainers).
    #[arg(long, default_value_t = 1)]
    #[serde(default = "one")]
    pub eval_threads: usize,
    /// libtorch intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub torch_threads: i32,
    /// Threads of each gradient step on the CPU, 1 or 2 (`DqnAgent::set_step_threads`):
    /// with 2 the independent forward passes and products of a step run on two threads,
    /// for the steps where that measures faster. The same results as 1; worth it when a core
    /// is otherwise idle.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    #[serde(default = "one_u8")]
    pub step_threads: u8,
    /// Output directory (refused if it exists and is not empty, unless --force).
    #[arg(long, default_value = "runs/driving")]
    pub out: PathBuf,
    /// Write into a non-empty --out, overwriting the files of the run that is there.
    #[arg(long, default_value_t = false)]
    pub force: bool,
    /// Also write the trained network and its sidecar here (e.g. crates/shepherd-policy/pretrained).
    #[arg(long)]
    pub ship_to: Option<PathBuf>,
    /// Save a full checkpoint (agent, replay buffer, every counter and RNG position, the
    /// evaluation history) into `<out>/resume/` every this many episodes, and always when the
    /// run stops (0: only then). `--resume <out>` continues from the latest one.
    #[arg(long, default_value_t = 50)]
    pub checkpoint_every: u64,
    /// Continue the run in this directory from its latest checkpoint, with the run's own
    /// flags (only --max-seconds and --torch-threads may be given beside it). The resumed run
    /// ends with the same networks, byte for byte, as the uninterrupted one.
    #[arg(long)]
    #[serde(skip)]
    pub resume: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct EpisodeRow {
    episode: u64,
    quadrant: u8,
    steps: u64,
    success: bool,
    settling_time: Option<u64>,
    cumulative_reward: f64,
    epsilon: f64,
    wall_s: f64,
}

/// What a driving trainer's checkpoint holds beside the agent (`state.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct DrivingState {
    args: DrivingArgs,
    provenance: Provenance,
    episodes_done: u64,
    rows: Vec<EpisodeRow>,
    streak: u64,
    quadrant_streak: [u64; 4],
    stopped_at: Option<u64>,
    evals: Vec<(u64, f64, Option<f64>, Option<f64>)>,
    best: Option<BestRecord>,
    wall_s: f64,
    invocations: u64,
}

/// What one driving training run did.
#[derive(Debug, Clone, Serialize)]
pub struct DrivingRun {
    /// Episodes run (in all invocations of a resumed run).
    pub episodes: u64,
    /// The episode count at which the early stop fired, if it did.
    pub early_stop_episode: Option<u64>,
    /// Environment steps.
    pub env_steps: u64,
    /// Wall seconds (in all invocations).
    pub wall_s: f64,
    /// The result weights, then the figures.
    pub files: Vec<PathBuf>,
}

/// Trains a driving network (a fresh run into `args.out`, refused if it is not empty unless
/// `args.force`); stops early (like `--max-seconds`) once `stop` is raised.
pub fn train_driving(args: &DrivingArgs, stop: &StopSignal) -> Result<DrivingRun> {
    crate::cli::with_out_dir(&args.out, args.force, || run_driving(args, None, stop))
}

/// Continues the driving run in `out` from its latest checkpoint with the run's own
/// arguments and this invocation's `options` (its time budget and thread counts); it ends
/// with the same networks, byte for byte, as the uninterrupted run.
pub fn resume_driving(
    out: &Path,
    options: &ResumeOptions,
    stop: &StopSignal,
) -> Result<DrivingRun> {
    let resumed: Resumed<DrivingState> = Checkpoints::of(out).load()?;
    let mut args = resumed.state.args.clone();
    args.out = out.to_path_buf();
    options.apply(
        &mut args.max_seconds,
        &mut args.torch_threads,
        &mut args.step_threads,
    );
    run_driving(&args, Some(resumed), stop)
}

/// The `main` of `examples/train_driving.rs`: a fresh run, or `--resume DIR`.
pub fn cli_main() -> Result<()> {
    let stop = StopSignal::install();
    let argv: Vec<String> = std::env::args().collect();
    let run = if argv
        .iter()
        .skip(1)
        .any(|a| a == "--resume" || a.starts_with("--resume="))
    {
        let r = ResumeArgs::parse_from(&argv);
        resume_driving(&r.resume, &r.options, &stop)?
    } else {
        train_driving(&DrivingArgs::parse_from(&argv), &stop)?
    };
    println!(
        "driving: {} episodes ({}), {} env steps, {:.1} s; early stop at {:?}; wrote {:?}",
        run.episodes,
        if run.early_stop_episode.is_some() {
            "early stop"
        } else {
            "no early stop"
        },
        run.env_steps,
        run.wall_s,
        run.early_stop_episode,
        run.files
    );
    Ok(())
}

impl DrivingArgs {
    /// The half-widths of the squares the training episodes start in (`--ic-half-widths`, or
    /// `--ic-half-width` alone), checked: finite, > 0 and within the model's domain. The
    /// trainer draws from them, and `train_all` calls it for every driving stage before the
    /// first stage starts.
    ///
    /// ```
    /// use clap::Parser;
    /// use shepherd_rl::training::driving::DrivingArgs;
    /// let wide = DrivingArgs::parse_from(["train_driving", "--ic-half-widths", "50,100"]);
    /// assert_eq!(wide.initial_half_widths()?, [50.0, 100.0]);
    /// let out = DrivingArgs::parse_from(["train_driving", "--ic-half-widths", "50,300"]);
    /// assert!(format!("{:#}", out.initial_half_widths().unwrap_err()).contains("--domain-half-width"));
    /// # Ok::<(), anyhow::Error>(())
    /// ```
    pub fn initial_half_widths(&self) -> Result<Vec<f64>> {
        let half_widths = self
            .ic_half_widths
            .clone()
            .unwrap_or_else(|| vec![self.ic_half_width]);
        if half_widths.is_empty() || half_widths.iter().any(|w| !w.is_finite() || *w <= 0.0) {
            anyhow::bail!("--ic-half-widths must be finite and > 0, got {half_widths:?}");
        }
        let l = self.model.apply(DrivingConfig::default().model)?.l;
        if let Some(w) = half_widths.iter().find(|w| **w > l) {
            anyhow::bail!(
                "--ic-half-width(s) {w} is wider than the domain's half-width {l} \
                 (--domain-half-width)"
            );
        }
        Ok(half_widths)
    }

    /// The training environment's configuration these flags give (horizon, settling window,
    /// model, reward weights; the initial laws on the model's domain, which training replaces
    /// by [`DrivingArgs::initial_half_widths`]'s squares), checked ([`DrivingConfig::validate`]):
    /// the trainer builds its environment from it, and `train_all` calls it for every driving
    /// stage before the first stage starts.
    ///
    /// ```
    /// use clap::Parser;
    /// use shepherd_rl::training::driving::DrivingArgs;
    /// let paper = DrivingArgs::parse_from(["train_driving"]);
    /// assert_eq!(paper.env_config()?.horizon, 2000);
    /// let none = DrivingArgs::parse_from(["train_driving", "--settle-steps", "0"]);
    /// assert!(none.env_config().unwrap_err().to_string().contains("settle_steps"));
    /// # Ok::<(), anyhow::Error>(())
    /// ```
    pub fn env_config(&self) -> Result<DrivingConfig> {
        let model = self.model.apply(DrivingConfig::default().model)?;
        let env_cfg = DrivingConfig {
            horizon: self.horizon,
            settle_steps: self.settle_steps,
            model,
            // The default laws, on this model's domain (training draws its own from
            // `initial_half_widths`).
            herder_ic: InitialCondition::Square {
                half_width: model.l,
            },
            target_ic: InitialCondition::Square {
                half_width: model.l,
            },
            reward: {
                let d = DrivingReward::default();
                DrivingReward {
                    herder_target_distance: self
                        .herder_target_weight
                        .unwrap_or(d.herder_target_distance),
                    target_goal_distance: self.target_goal_weight.unwrap_or(d.target_goal_distance),
                    ..d
                }
            },
        };
        env_cfg.validate()?;
        Ok(env_cfg)
    }

    /// The agent's configuration these flags give, checked ([`DqnConfig::validate`]): the
    /// trainer builds its agent from it, and `train_all` calls it for every driving stage
    /// before the first stage starts.
    ///
    /// ```
    /// use clap::Parser;
    /// use shepherd_rl::training::driving::DrivingArgs;
    /// let paper = DrivingArgs::parse_from(["train_driving"]);
    /// assert_eq!(paper.dqn_config()?.buffer_size, 10_000);
    /// let bad = DrivingArgs::parse_from(["train_driving", "--exploration-decay", "nan"]);
    /// assert!(format!("{:#}", bad.dqn_config().unwrap_err()).contains("--exploration-decay"));
    /// # Ok::<(), anyhow::Error>(())
    /// ```
    pub fn dqn_config(&self) -> Result<DqnConfig> {
        let target_update_interval =
            super::conventions::target_update_interval(self.target_update_interval)?;
        let config = DqnConfig {
            learning_rate: self.learning_rate,
            buffer_size: self.buffer_size,
            learning_starts: self.learning_starts,
            batch_size: self.batch_size,
            gamma: self.gamma,
            train_freq: self.train_freq,
            gradient_steps: self.gradient_steps,
            exploration: match self.exploration_decay {
                None => Exploration::Constant {
                    epsilon: self.exploration_rate,
                },
                Some(d) => Exploration::linear_by(
                    self.exploration_rate,
                    self.exploration_final.unwrap_or(0.01),
                    d,
                )
                .context("--exploration-decay, --exploration-rate, --exploration-final")?,
            },
            hidden_sizes: self.hidden.clone(),
            loss: super::conventions::loss(&self.loss)?,
            max_grad_norm: self.max_grad_norm,
            double_dqn: self.double_dqn,
            seed: self.seed,
            target_update_unit: match self.target_update_unit.as_str() {
                "episodes" => TargetUpdateUnit::Manual,
                "steps" => TargetUpdateUnit::Steps,
                "gradient-steps" => TargetUpdateUnit::GradientSteps,
                other => anyhow::bail!(
                    "unknown --target-update-unit '{other}' (episodes, steps or gradient-steps)"
                ),
            },
            target_update_interval,
            ..DqnConfig::default()
        };
        self.conventions.finish(config)
    }
}

fn run_driving(
    args: &DrivingArgs,
    resumed: Option<Resumed<DrivingState>>,
    stop: &StopSignal,
) -> Result<DrivingRun> {
    let provenance = Provenance::capture();
    tch::set_num_threads(args.torch_threads);

    let env_cfg = args.env_config()?;
    // The greedy evaluations' scenarios, with the same model.
    let with_model = |mut c: crate::env::EnvConfig| {
        c.model = env_cfg.model;
        c
    };
    let mut env = DrivingEnv::new(env_cfg)?;
    let training_average = TrainingAverage::new(args.keep_best_training_average, args.eval_every)?;
    let config = args.dqn_config()?;
    let half_widths = args.initial_half_widths()?;

    // Recorded start states: (herder, target) positions.
    let start_states: Vec<(Vec2, Vec2)> = match &args.start_states {
        Some(p) => {
            let text = fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let records: Vec<EpisodeRecord> = serde_json::from_str(&text)
                .with_context(|| format!("parsing {} (a validate --failures file)", p.display()))?;
            let states: Vec<_> = records
                .iter()
                .filter_map(|r| r.trajectory.as_ref())
                .flat_map(|t| {
                    t.steps
                        .iter()
                        .zip(t.herders.iter().zip(&t.targets))
                        .filter(|(k, (h, tg))| **k > 0 && h.len() == 1 && tg.len() == 1)
                        .map(|(_, (h, tg))| {
                            (Vec2::new(h[0][0], h[0][1]), Vec2::new(tg[0][0], tg[0][1]))
                        })
                })
                .collect();
            if states.is_empty() {
                anyhow::bail!(
                    "--start-states {}: no 1-herder 1-target snapshots",
                    p.display()
                );
            }
            states
        }
        None => Vec::new(),
    };
    if !start_states.is_empty() && args.start_state_every == 0 {
        anyhow::bail!("--start-state-every must be > 0");
    }

    let ckpts = Checkpoints::of(&args.out);
    let csv_path = args.out.join("episodes.csv");
    let mut agent;
    let mut csv;
    let mut state;
    let mut best: Option<BestNetwork> = None;
    match resumed {
        Some(r) => {
            check_resumed_config(&r, &config)?;
            best = BestNetwork::restore(r.state.best, &r)?;
            csv = truncate_rows(&csv_path, r.state.episodes_done)?;
            agent = r.agent;
            state = r.state;
            state.invocations += 1;
            eprintln!(
                "resuming {} after {} episodes ({} env steps)",
                args.out.display(),
                state.episodes_done,
                agent.num_steps()
            );
        }
        None => {
            agent = DqnAgent::new(DrivingEnv::OBS_LEN, DrivingEnv::N_ACTIONS, config.clone())?;
            if let Some(p) = &args.init {
                agent
                    .load_weights(p)
                    .with_context(|| format!("loading --init {}", p.display()))?;
            }
            csv = fs::File::create(&csv_path)?;
            append_line(
                &mut csv,
                "episode,quadrant,steps,success,settling_time,cumulative_reward,epsilon,wall_s",
            )?;
            state = DrivingState {
                args: args.clone(),
                provenance: provenance.clone(),
                episodes_done: 0,
                rows: Vec::new(),
                streak: 0,
                quadrant_streak: [0; 4],
                stopped_at: None,
                evals: Vec::new(),
                best: None,
                wall_s: 0.0,
                invocations: 1,
            };
        }
    }
    agent.set_step_threads(usize::from(args.step_threads))?;
    let checkpoint = |agent: &DqnAgent,
                      state: &mut DrivingState,
                      best: &Option<BestNetwork>,
                      wall_s: f64|
     -> Result<()> {
        state.best = BestNetwork::record(best);
        state.wall_s = wall_s;
        BestNetwork::save_checkpoint(&ckpts, state.episodes_done, agent, &*state, best)
    };
    let bar = ProgressBar::new(args.episodes);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} ep  {msg}",
    )?);
    bar.set_position(state.episodes_done);
    let start = Instant::now();
    let wall_before = state.wall_s;
    let wall = |start: &Instant| wall_before + start.elapsed().as_secs_f64();
    // An early-stopped run has nothing left to do when resumed.
    let first = if state.stopped_at.is_some() {
        args.episodes
    } else {
        state.episodes_done
    };
    for ep in first..args.episodes {
        if args
            .max_seconds
            .is_some_and(|s| start.elapsed().as_secs_f64() > s)
            || stop.raised()
        {
            break;
        }
        let (herder_ic, target_ic, q) =
            driving_training_ics(ep, half_widths[(ep / 4) as usize % half_widths.len()]);
        let (mut obs, _) = if !start_states.is_empty() && (ep + 1) % args.start_state_every == 0 {
            let mut pick = episode_rng(args.seed, ep | crate::env::stream::START_STATE);
            let (h, t) = start_states[pick.random_range(0..start_states.len())];
            env.reset_to(
                State::at_rest(vec![h], vec![t])?,
                episode_rng(args.seed, ep),
            )?
        } else {
            env.reset_with(episode_rng(args.seed, ep), &herder_ic, &target_ic)?
        };
        let step = loop {
            let a = agent.act(&obs)?;
            let s = env.step(a)?;
            agent.observe(Transition {
                obs: obs.to_vec(),
                action: a,
                reward: (s.reward * args.reward_scale) as f32,
                next_obs: s.obs.to_vec(),
                terminated: s.terminated,
                truncated: s.truncated,
            })?;
            obs = s.obs;
            if s.terminated || s.truncated {
                break s;
            }
        };
        if config.target_update_unit == TargetUpdateUnit::Manual
            && (ep + 1) % args.target_update_interval == 0
        {
            agent.update_target()?;
        }
        let success = step.info.settling_time.is_some();
        state.streak = if success { state.streak + 1 } else { 0 };
        state.quadrant_streak[q as usize] = if success {
            state.quadrant_streak[q as usize] + 1
        } else {
            0
        };
        let row = EpisodeRow {
            episode: ep,
            quadrant: q,
            steps: step.info.step,
            success,
            settling_time: step.info.settling_time,
            cumulative_reward: step.info.cumulative_reward,
            epsilon: agent.exploration_rate(),
            wall_s: wall(&start),
        };
        append_line(
            &mut csv,
            &format!(
                "{},{},{},{},{},{:.3},{},{:.2}",
                row.episode,
                row.quadrant,
                row.steps,
                row.success as u8,
                row.settling_time.map_or(String::new(), |t| t.to_string()),
                row.cumulative_reward,
                row.epsilon,
                row.wall_s
            ),
        )?;
        bar.set_message(format!(
            "R {:>9.0}  steps {:>4}  streak {:>2}  loss {:.3e}",
            row.cumulative_reward,
            row.steps,
            state.streak,
            agent.last_loss().unwrap_or(f32::NAN)
        ));
        bar.inc(1);
        state.rows.push(row);
        if let Some(rule) = &training_average {
            rule.consider(
                &mut best,
                ep + 1,
                state.rows.iter().map(|r| r.cumulative_reward),
                || Ok(agent.to_plain_mlp()?),
                &args.out.join("driving-best-so-far.safetensors"),
            )?;
        }
        if args.eval_every > 0 && (ep + 1) % args.eval_every == 0 {
            let mlp = agent.to_plain_mlp()?;
            let v = ValidationConfig {
                episodes: args.eval_episodes,
                seed: args.eval_seed,
                threads: args.eval_threads,
                ..ValidationConfig::default()
            };
            let v_max_h = env_cfg.model.v_max_h;
            let s = validate(
                &with_model(Scenario::Driving1h1t.config()),
                &v,
                |_| {
                    (
                        FirstVisible,
                        MlpDriver::new(mlp.clone(), v_max_h).expect("6-25 network"),
                    )
                },
                || {},
            )?;
            let p2p = if args.eval_p2p_episodes > 0 {
                let v = ValidationConfig {
                    episodes: args.eval_p2p_episodes,
                    ..v
                };
                let s = validate(
                    &with_model(Scenario::Cooperative2h5t.config()),
                    &v,
                    |_| {
                        (
                            SelectorKind::P2P.build(0),
                            MlpDriver::new(mlp.clone(), v_max_h).expect("6-25 network"),
                        )
                    },
                    || {},
                )?;
                Some(s.success_rate)
            } else {
                None
            };
            state
                .evals
                .push((ep + 1, s.success_rate, finite(s.settling_time_mean), p2p));
            if args.save_every_eval {
                crate::dqn::checkpoint::write_atomic(
                    &args.out.join(format!("driving-ep{}.safetensors", ep + 1)),
                    &safetensors_bytes(&mlp)?,
                )?;
            }
            let score = p2p.map_or(s.success_rate, |p| 0.5 * (s.success_rate + p));
            let better = BestNetwork::consider(
                &mut best,
                ep + 1,
                score,
                s.settling_time_mean,
                &mlp,
                Some(&args.out.join("driving-best-so-far.safetensors")),
            )?;
            bar.suspend(|| {
                eprintln!(
                    "eval after {} episodes: success {:.3}, tau* {}{}{}",
                    ep + 1,
                    s.success_rate,
                    crate::cli::num(s.settling_time_mean, 0),
                    p2p.map_or(String::new(), |p| format!(", P2P 2h5t success {p:.3}")),
                    if better { "  (best so far)" } else { "" }
                )
            });
        }
        state.episodes_done = ep + 1;
        if args.per_quadrant > 0
            && state.streak >= args.consecutive
            && state
                .quadrant_streak
                .iter()
                .all(|&s| s >= args.per_quadrant)
        {
            state.stopped_at = Some(ep + 1);
            break;
        }
        if args.checkpoint_every > 0 && state.episodes_done % args.checkpoint_every == 0 {
            checkpoint(&agent, &mut state, &best, wall(&start))?;
        }
    }
    bar.finish();
    let wall_s = wall(&start);
    checkpoint(&agent, &mut state, &best, wall_s)?;
    let rows = &state.rows;
    let stopped_at = state.stopped_at;
    let episodes_run = rows.len() as u64;

    let ckpt = args.out.join("driving-last");
    agent.save(&ckpt)?;
    let rewards: Vec<f64> = rows.iter().map(|r| r.cumulative_reward).collect();
    let smooth = moving_average(&rewards, 100);
    let files = Figure::new(
        "Driving training (n = 1, m = 1)",
        "Episode",
        "Cumulative reward",
    )
    .with(Series::raw(
        rewards
            .iter()
            .enumerate()
            .map(|(i, &r)| (i as f64, r))
            .collect(),
        (180, 200, 230),
    ))
    .with(Series::line(
        "moving average (100)",
        smooth
            .iter()
            .enumerate()
            .map(|(i, &r)| (i as f64, r))
            .collect(),
        BLUE,
    ))
    .save(args.out.join("learning_curve"))?;

    #[derive(Serialize)]
    struct Run<'a> {
        what: &'static str,
        provenance: &'a Provenance,
        args: &'a DrivingArgs,
        dqn_config: &'a DqnConfig,
        env_config: &'a DrivingConfig,
        seed: u64,
        episodes: u64,
        early_stop_episode: Option<u64>,
        env_steps: u64,
        gradient_steps: u64,
        wall_s: f64,
        weights: String,
        #[serde(flatten)]
        selection: Selection,
        /// With `--keep-best-training-average`: the selected network's moving average.
        #[serde(skip_serializing_if = "Option::is_none")]
        best_training_average: Option<f64>,
        evaluations: &'a [(u64, f64, Option<f64>, Option<f64>)],
        /// Invocations that made the run (1 + the number of `--resume`s).
        invocations: u64,
        /// The first invocation's provenance (this one's is `provenance`).
        first_provenance: &'a Provenance,
    }
    let run = Run {
        what: "driving controller (n = 1, m = 1), trained by examples/train_driving.rs",
        provenance: &provenance,
        args,
        dqn_config: &config,
        env_config: &env_cfg,
        seed: args.seed,
        episodes: episodes_run,
        early_stop_episode: stopped_at,
        env_steps: agent.num_steps(),
        gradient_steps: agent.num_updates(),
        wall_s,
        weights: "driving.safetensors".into(),
        selection: TrainingAverage::selection(training_average, &best, || {
            format!(
                "best greedy evaluation ({} episodes, seed {}, every {} training episodes)",
                args.eval_episodes, args.eval_seed, args.eval_every
            )
        }),
        best_training_average: TrainingAverage::kept(training_average, &best),
        evaluations: &state.evals,
        invocations: state.invocations,
        first_provenance: &state.provenance,
    };
    let json = serde_json::to_string_pretty(&run)?;
    // The result: the best evaluated network, or the last one.
    let result = write_result(
        &args.out,
        "driving",
        &best,
        &fs::read(ckpt.with_extension("safetensors"))?,
        &json,
        args.ship_to.as_deref(),
    )?;
    let mut all = vec![result];
    all.extend(files);
    report_two_thread_steps(args.step_threads, &agent);
    Ok(DrivingRun {
        episodes: episodes_run,
        early_stop_episode: stopped_at,
        env_steps: agent.num_steps(),
        wall_s,
        files: all,
    })
}
