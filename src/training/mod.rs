//! The trainers as library calls. This module: the target-selection training loop shared by
//! `train_selection` (n = 1, m = 5) and `train_cooperative` (n = 2, m = 5, n̂ = 2): parameter
//! sharing, one replay buffer, global reward. [`driving`]: the driving trainer. Every trainer
//! is resumable ([`crate::resume`]).

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use serde::{Deserialize, Serialize};
use shepherd_sim::rand::Rng;

use crate::dqn::{DqnAgent, DqnConfig, Exploration, TargetUpdateUnit, Transition};
use crate::env::{
    CooperationTracker, DrivingController, EnvConfig, HysteresisSelector, MlpDriver, MlpSelector,
    Scenario, ShepherdingEnv, Sticky, TargetSelector, ValidationConfig, episode_rng,
    plain_mlp::PlainMlp, validate,
};
use crate::plot::{BLUE, Figure, ORANGE, Series, moving_average};
use crate::provenance::Provenance;
use crate::resume::{Checkpoints, Resumed, StopSignal};
use keep::{EvalKeep, EvalScore};

pub mod average;
pub mod conventions;
pub mod driving;
pub mod es;
pub mod imitation;
pub mod keep;
pub mod recipe;
pub mod select;
pub mod table;

/// A JSON file, with its path in the error.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    use anyhow::Context as _;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))
}

/// Command-line knobs of the selection trainers; defaults are the paper's 1h5t column.
#[derive(Parser, Debug, Clone, Serialize, Deserialize)]
#[command(args_override_self = true)]
pub struct SelectionArgs {
    /// Seed (environment streams, network init, exploration, replay sampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of episodes E.
    #[arg(long, default_value_t = 20_000)]
    pub episodes: u64,
    /// Stop after this many seconds of training (checkpoint and figures are still written).
    #[arg(long)]
    pub max_seconds: Option<f64>,
    /// Herders n (= n̂).
    #[arg(long, default_value_t = 1)]
    pub herders: usize,
    /// Targets m (= m̂).
    #[arg(long, default_value_t = 5)]
    pub targets: usize,
    /// Targets each herder senses, m̂ (default: m, every target). Fewer than m trains where
    /// there are more targets than are sensed, as in the paper's large-scale scenario.
    #[arg(long)]
    pub sensed_targets: Option<usize>,
    /// Herders each herder senses including itself, n̂ (default: n).
    #[arg(long)]
    pub sensed_herders: Option<usize>,
    /// Which targets a herder senses: nearest (the paper's) or outside-goal (the m̂ nearest
    /// outside the goal region, topped up from inside; not in the paper).
    #[arg(long, default_value = "nearest")]
    pub sensing: String,
    /// Order of the sensed targets in the observation: index (the paper's) or farthest-first
    /// (descending distance from the goal; not in the paper).
    #[arg(long, default_value = "index")]
    pub target_order: String,
    /// Each herder keeps its target while that target is still sensed and outside the goal,
    /// and the network is asked only then (the `Sticky` selector rule of `validate --sticky`,
    /// during training and in the greedy evaluations; not in the paper). Every step's
    /// transition is stored with the action the herder executed.
    #[arg(long, default_value_t = false)]
    pub sticky: bool,
    /// The unbounded plane and the initial disc of radius 60 of `--scenario 10h100t` (default:
    /// the paper's domain [−L, L]² and the disc of radius L/2).
    #[arg(long, default_value_t = false)]
    pub unbounded: bool,
    /// Horizon N_h.
    #[arg(long, default_value_t = 10_000)]
    pub horizon: u64,
    /// Settling steps N_t.
    #[arg(long, default_value_t = 200)]
    pub settle_steps: u64,
    /// Selection window n_w during training.
    #[arg(long, default_value_t = 100)]
    pub nw: u64,
    /// Reward weight k5.
    #[arg(long, default_value_t = 1.0)]
    pub k5: f64,
    /// Multiplier on the window-summed reward fed to the learner (1/n_w by default: the window
    /// mean; a constant factor, so the optimal policy is unchanged, and Q-values stay O(10²)).
    #[arg(long)]
    pub reward_scale: Option<f64>,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4)]
    pub learning_rate: f64,
    /// Minibatch size.
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Discount γ (per decision).
    #[arg(long, default_value_t = 0.99)]
    pub gamma: f64,
    /// Initial exploration rate ε.
    #[arg(long, default_value_t = 0.05)]
    pub exploration_initial: f64,
    /// ε decay per tick (a decision, or a gradient step with `--exploration-clock
    /// gradient-steps`): exponential ε_k = max(final, initial·(1 − decay)^k), or linear
    /// ε_k = max(final, initial − decay·k) (see --exploration-schedule).
    #[arg(long, default_value_t = 1e-5)]
    pub exploration_decay: f64,
    /// Form of the ε decay: exponential (our reading of the paper's "decay 1e-5") or linear
    /// (the paper authors' agent).
    #[arg(long, default_value = "exponential")]
    #[serde(default = "default_exploration_schedule")]
    pub exploration_schedule: String,
    /// Floor of ε.
    #[arg(long, default_value_t = 0.01)]
    pub exploration_final: f64,
    /// Replay capacity.
    #[arg(long, default_value_t = 50_000)]
    pub buffer_size: usize,
    /// Minimum replay size before learning.
    #[arg(long, default_value_t = 1_000)]
    pub learning_starts: usize,
    /// Train every this many observed transitions (one per herder per decision; 1 = after each).
    /// With many herders, `--train-freq n` keeps one training round per decision.
    #[arg(long, default_value_t = 1)]
    pub train_freq: usize,
    /// Gradient steps per training round.
    #[arg(long, default_value_t = 1)]
    pub gradient_steps: usize,
    /// Synchronise the target network every C episodes (or gradient steps, see
    /// --target-update-unit).
    #[arg(long, default_value_t = 10)]
    pub target_update_interval: u64,
    /// What C counts: episodes (our reading of the paper) or gradient-steps (the paper
    /// authors' agent: every 1000 learning steps).
    #[arg(long, default_value = "episodes")]
    #[serde(default = "default_target_update_unit")]
    pub target_update_unit: String,
    /// Optimiser, replay sampling, ε clock.
    #[command(flatten)]
    #[serde(flatten)]
    pub conventions: conventions::AgentConventions,
    /// The model's parameters (σ, λ, …), in training and in the greedy evaluations.
    #[command(flatten)]
    #[serde(default)]
    pub model: crate::model_args::ModelArgs,
    /// Loss: mse or huber.
    #[arg(long, default_value = "mse")]
    pub loss: String,
    /// Double DQN targets.
    #[arg(long, default_value_t = false)]
    pub double_dqn: bool,
    /// Hidden layer sizes.
    #[arg(long, value_delimiter = ',', default_value = "512,256")]
    pub hidden: Vec<usize>,
    /// Radii of the initial-condition disc, cycled per episode (default: the validation disc,
    /// L/2 = 50). E.g. `50,100`: every other episode starts spread over twice the radius, so the
    /// network also learns the states where a target has been pushed far from the goal.
    #[arg(long, value_delimiter = ',')]
    pub ic_radii: Option<Vec<f64>>,
    /// Multiply every observation by this before the network sees it (e.g. 0.02 = 1/(L/2):
    /// positions O(1) instead of O(50)); the exported network has it folded into its first layer,
    /// so it takes raw positions like the paper's (1 = raw inputs, the paper's).
    #[arg(long, default_value_t = 1.0)]
    pub obs_scale: f32,
    /// Robustness training: per episode, draw `V_max,T, σ, c, λ ~ N(μ, (REL·μ)²)` as the
    /// robustness experiment does (e.g. 0.1), from the stream `(seed, episode | 1 << 62)`.
    #[arg(long)]
    pub robust_training: Option<f64>,
    /// Reward shaping (not in the paper; 0 = the paper's global reward): subtract this much per
    /// step, per herder pair, while two herders pursue the same target, i.e. the window's
    /// reward fed to the learner is `Σ_k (r_k − P·(n − 1)(1 − CM_k))`. The logged cumulative
    /// reward stays the paper's.
    #[arg(long, default_value_t = 0.0)]
    pub same_target_penalty: f64,
    /// Reward fed to the learner: global (eq. `reward_nhmt` over all targets, shared by every
    /// herder: the paper's) or sensed (each herder's sum over the m̂ targets it sensed when it
    /// chose; the same as global when m̂ = m; not in the paper). With sensed, the
    /// `--same-target-penalty` falls on each herder whose own target another herder also pursues.
    /// Or cell: each herder's share of the global reward, the targets in its Voronoi cell (the
    /// targets nearer to it than to any other herder; the herders' shares add up to the global
    /// reward; not in the paper), with the penalty as for sensed. Or impulse: each herder's
    /// first-order difference reward (`MultiStep::impulse_rewards`: the change in the global
    /// reward's rate that its own repulsion causes, noise-free; not in the paper), with the
    /// penalty as for sensed. Or straggler-impulse: the same with each target weighted by its
    /// distance outside the goal (`MultiStep::straggler_impulse_rewards`; not in the paper).
    #[arg(long, default_value = "global")]
    pub reward: String,
    /// Evaluate with this many herders (default: the training n).
    #[arg(long)]
    pub eval_herders: Option<usize>,
    /// Evaluate with this many targets (default: the training m).
    #[arg(long)]
    pub eval_targets: Option<usize>,
    /// Evaluate from an initial disc of this radius (default: the training one).
    #[arg(long)]
    pub eval_ic_radius: Option<f64>,
    /// Evaluate with this horizon (default: the training N_h).
    #[arg(long)]
    pub eval_horizon: Option<u64>,
    /// Evaluate with the switching margin of `validate --switch-margin` (the
    /// `HysteresisSelector`; not in the paper; not with --sticky).
    #[arg(long)]
    #[serde(default)]
    pub eval_switch_margin: Option<f64>,
    /// For the first K episodes the herders act with the `--init` network frozen (ε-greedy at
    /// the agent's ε, from the stream `(seed, episode | BEHAVIOUR)`, and with
    /// `--behaviour-switch-margin`) while the agent learns from those transitions off-policy: a
    /// value warm-up, and a test of whether a fine-tune degrades through its own changing
    /// behaviour or through what it learns from good data (not in the paper; 0 = off).
    #[arg(long, default_value_t = 0)]
    #[serde(default)]
    pub behaviour_init_episodes: u64,
    /// The switching margin of the frozen behaviour of `--behaviour-init-episodes` (as
    /// `validate --switch-margin`: keep the last target while it is sensed, outside the goal
    /// and within X·(max Q − min Q) of the best; 0 = greedy).
    #[arg(long, default_value_t = 0.0)]
    #[serde(default)]
    pub behaviour_switch_margin: f64,
    /// With `--behaviour-init-episodes`: act with this heuristic selector (`validate
    /// --selector` names, e.g. local-voronoi) instead of the `--init` network, ε-greedy as
    /// there; the agent learns from its transitions off-policy (learning from a rule's
    /// demonstrations; not in the paper). `--init` is then optional.
    #[arg(long)]
    #[serde(default)]
    pub behaviour_selector: Option<String>,
    /// Learn from Monte Carlo returns instead of bootstrapped targets: each herder's transitions
    /// are held until the episode ends, then stored with the reward replaced by its discounted
    /// return-to-go (γ = `--gamma` per decision) and marked terminal, so the regression fits the
    /// behaviour's own Q-function (with `--behaviour-init-episodes`: one step of policy
    /// improvement over the frozen network; not in the paper).
    #[arg(long, default_value_t = false)]
    #[serde(default)]
    pub mc_returns: bool,
    /// Also keep every evaluated network as `<out>/<name>-ep<N>.safetensors`.
    #[arg(long, default_value_t = false)]
    pub save_every_eval: bool,
    /// Also keep the network every this many episodes as `<out>/<name>-ep<N>.safetensors`,
    /// evaluated or not (0: off): with `--eval-every 0`, the checkpoints that `--save-every-eval`
    /// writes, the same bytes, without the evaluations' time.
    #[arg(long, default_value_t = 0)]
    #[serde(default)]
    pub save_every: u64,
    /// Start from these weights (a selection network of the same shape) instead of a random
    /// initialisation: fine-tuning, e.g. at a smaller `--nw`.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// The driving network (safetensors, authors' conventions); default: the shipped one.
    #[arg(long)]
    pub driver: Option<PathBuf>,
    /// Every this many episodes, evaluate the greedy network with the validation protocol
    /// (n_w = 1) and keep the best one (0 disables; then the last network is the result).
    #[arg(long, default_value_t = 200)]
    pub eval_every: u64,
    /// Which evaluation's network is kept: fastest (the highest success rate, then the lowest
    /// mean τ*) or most-cooperative (the highest mean CM among the evaluations that succeed in
    /// at least --eval-keep-min-success of their episodes, then the lowest τ*; below it, as
    /// fastest; not in the paper).
    #[arg(long, value_enum, default_value_t = EvalKeep::Fastest)]
    #[serde(default)]
    pub eval_keep: EvalKeep,
    /// The success rate an evaluation needs for `--eval-keep most-cooperative` to rank it by
    /// its CM, in [0, 1].
    #[arg(long, default_value_t = 1.0)]
    #[serde(default = "default_eval_keep_min_success")]
    pub eval_keep_min_success: f64,
    /// Keep instead the network at the episode where the mean cumulative reward of the last W
    /// training episodes (fewer at the start) was highest, as the paper authors' agent
    /// template saves its model whenever that average improves (not in the paper, which does
    /// not say which network it reports; 0 = off; needs `--eval-every 0`).
    #[arg(long, default_value_t = 0)]
    #[serde(default)]
    pub keep_best_training_average: u64,
    /// Episodes per evaluation.
    #[arg(long, default_value_t = 30)]
    pub eval_episodes: u64,
    /// Seed of the evaluation episodes (apart from the validation seeds).
    #[arg(long, default_value_t = 1_000_000)]
    pub eval_seed: u64,
    /// Evaluation episodes in flight at once when the evaluated pair is a plain learned pair
    /// (lockstep, batched forwards: the same results; `validate --lanes`); 0 runs them one at a
    /// time.
    #[arg(long, default_value_t = crate::env::lockstep::DEFAULT_LANES)]
    #[serde(default = "default_eval_lanes")]
    pub eval_lanes: usize,
    /// Threads of each greedy evaluation (its episodes are split across them; every
    /// episode has its own random stream, so the results are the same for any number; 0: all
    /// cores).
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
    #[arg(long, default_value = "runs/selection")]
    pub out: PathBuf,
    /// Write into a non-empty --out, overwriting the files of the run that is there.
    #[arg(long, default_value_t = false)]
    pub force: bool,
    /// Base name of the weights file.
    #[arg(long, default_value = "selection")]
    pub name: String,
    /// Also write the trained network and its sidecar here.
    #[arg(long)]
    pub ship_to: Option<PathBuf>,
    /// Save a full checkpoint (agent, replay buffer, every counter and RNG position, the
    /// evaluation history) into `<out>/resume/` every this many episodes, and always when the
    /// run stops (0: only then). `--resume <out>` continues from the latest one.
    #[arg(long, default_value_t = 20)]
    pub checkpoint_every: u64,
    /// Continue the run in this directory from its latest checkpoint, with the run's own
    /// flags (only --max-seconds and --torch-threads may be given beside it). The resumed run
    /// ends with the same networks, byte for byte, as the uninterrupted one.
    #[arg(long)]
    #[serde(skip)]
    pub resume: Option<PathBuf>,
}

// Defaults of flags added after runs were checkpointed (session 8): a checkpoint's stored
// arguments lack them.
/// With `--step-threads 2`, says on stderr how many of the invocation's gradient steps ran on
/// two threads (`DqnAgent::two_thread_steps`).
pub(crate) fn report_two_thread_steps(step_threads: u8, agent: &DqnAgent) {
    if step_threads == 2 {
        let (two, steps) = agent.two_thread_steps();
        eprintln!(
            "--step-threads 2: {two} of this invocation's {steps} gradient steps ran on two threads"
        );
    }
}

pub(crate) fn one_u8() -> u8 {
    1
}

pub(crate) fn one() -> usize {
    1
}

fn default_eval_lanes() -> usize {
    crate::env::lockstep::DEFAULT_LANES
}

fn default_exploration_schedule() -> String {
    "exponential".into()
}
fn default_target_update_unit() -> String {
    "episodes".into()
}

/// What a resumed invocation chooses for itself ([`resume_selection`],
/// [`driving::resume_driving`]); everything else (the flags, the driver, every counter and RNG)
/// comes from the run's checkpoint. The defaults are the trainers' own: no time budget, one
/// libtorch thread, one thread per gradient step.
///
/// ```
/// use shepherd_rl::training::ResumeOptions;
/// let o = ResumeOptions { max_seconds: Some(600.0), ..ResumeOptions::default() };
/// assert_eq!((o.torch_threads, o.step_threads), (1, 1));
/// ```
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct ResumeOptions {
    /// This invocation's time budget in seconds (the run's own `--max-seconds` is not
    /// reused); `None`: until the run's end.
    #[arg(long)]
    pub max_seconds: Option<f64>,
    /// libtorch intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub torch_threads: i32,
    /// Threads of each gradient step (1 or 2; the same results; two only where they
    /// measure faster).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub step_threads: u8,
}

impl Default for ResumeOptions {
    fn default() -> Self {
        ResumeOptions {
            max_seconds: None,
            torch_threads: 1,
            step_threads: 1,
        }
    }
}

impl ResumeOptions {
    /// These options over a run's own arguments.
    fn apply(&self, max_seconds: &mut Option<f64>, torch: &mut i32, step: &mut u8) {
        *max_seconds = self.max_seconds;
        *torch = self.torch_threads;
        *step = self.step_threads;
    }
}

/// The flags a `--resume` command line may hold.
#[derive(Parser, Debug, Clone)]
pub(crate) struct ResumeArgs {
    /// The run directory.
    #[arg(long)]
    pub(crate) resume: PathBuf,
    /// This invocation's own choices.
    #[command(flatten)]
    pub(crate) options: ResumeOptions,
}

fn default_eval_keep_min_success() -> f64 {
    1.0
}

/// What a selection trainer's checkpoint holds beside the agent (`state.json`); non-finite
/// numbers are stored as `null`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SelectionState {
    args: SelectionArgs,
    provenance: Provenance,
    episodes_done: u64,
    successes: u64,
    rewards: Vec<f64>,
    cms: Vec<f64>,
    evals: Vec<(u64, f64, Option<f64>, Option<f64>)>,
    best: Option<BestRecord>,
    wall_s: f64,
    invocations: u64,
}

pub(crate) fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The best greedy evaluation seen so far during a training run, with the network's weights
/// (safetensors, `net.0`, `net.2`, … names). Ordered by success rate, then by lower mean τ*.
/// (With `--keep-best-training-average`, `success_rate` holds the training episodes' moving
/// average of cumulative reward and `settling_time` is ∞.)
#[derive(Debug, Clone)]
pub struct BestNetwork {
    /// Training episodes done when it was evaluated.
    pub episode: u64,
    /// Its evaluation success rate.
    pub success_rate: f64,
    /// Its mean τ* over successes (∞ if none).
    pub settling_time: f64,
    /// Its mean CM (`None` with one herder, or when the rule did not look at it).
    pub cm: Option<f64>,
    /// The weights.
    pub weights: Vec<u8>,
}

impl BestNetwork {
    /// Keeps `mlp` in `best` if its evaluation (success rate, then mean τ*, NaN = none) beats
    /// the current one; returns whether it did.
    /// When it does and `save_to` is given, the weights are also written there at once
    /// (atomically), so a run stopped early still leaves its best network on disk.
    pub fn consider(
        best: &mut Option<BestNetwork>,
        episode: u64,
        success_rate: f64,
        settling_time: f64,
        mlp: &PlainMlp,
        save_to: Option<&Path>,
    ) -> anyhow::Result<bool> {
        let score = EvalScore {
            success_rate,
            settling_time,
            cm: None,
        };
        Self::consider_by(best, episode, score, EvalKeep::Fastest, 1.0, mlp, save_to)
    }

    /// [`BestNetwork::consider`] under the keep rule `keep` (with its minimum success rate
    /// `min_success`, see [`EvalKeep::prefers`]); `score.settling_time` NaN = no success.
    pub fn consider_by(
        best: &mut Option<BestNetwork>,
        episode: u64,
        score: EvalScore,
        keep: EvalKeep,
        min_success: f64,
        mlp: &PlainMlp,
        save_to: Option<&Path>,
    ) -> anyhow::Result<bool> {
        let score = EvalScore {
            settling_time: if score.settling_time.is_nan() {
                f64::INFINITY
            } else {
                score.settling_time
            },
            ..score
        };
        let better = best.as_ref().is_none_or(|b| {
            let kept = EvalScore {
                success_rate: b.success_rate,
                settling_time: b.settling_time,
                cm: b.cm,
            };
            keep.prefers(&score, &kept, min_success)
        });
        if better {
            *best = Some(BestNetwork {
                episode,
                success_rate: score.success_rate,
                settling_time: score.settling_time,
                cm: score.cm,
                weights: safetensors_bytes(mlp)?,
            });
            if let (Some(path), Some(b)) = (save_to, best.as_ref()) {
                crate::dqn::checkpoint::write_atomic(path, &b.weights)?;
            }
        }
        Ok(better)
    }
}

/// What a checkpoint's state records of a [`BestNetwork`]: episode, success rate, τ\* (`None`
/// when no evaluation succeeded); the weights are saved beside it as [`BEST_FILE`].
pub(crate) type BestRecord = (u64, f64, Option<f64>);

/// The best-so-far weights' file in a trainer's checkpoint directory.
pub(crate) const BEST_FILE: &str = "best.safetensors";

impl BestNetwork {
    /// The record of `best` a checkpoint stores.
    pub(crate) fn record(best: &Option<BestNetwork>) -> Option<BestRecord> {
        best.as_ref()
            .map(|b| (b.episode, b.success_rate, finite(b.settling_time)))
    }

    /// `best` back from a checkpoint: its record and the weights saved beside it.
    pub(crate) fn restore<S>(
        record: Option<BestRecord>,
        r: &Resumed<S>,
    ) -> anyhow::Result<Option<BestNetwork>> {
        let Some((episode, success_rate, tau)) = record else {
            return Ok(None);
        };
        let weights = r
            .file(BEST_FILE)?
            .ok_or_else(|| anyhow::anyhow!("{} lacks {BEST_FILE}", r.dir.display()))?;
        Ok(Some(BestNetwork {
            episode,
            success_rate,
            settling_time: tau.unwrap_or(f64::INFINITY),
            cm: None,
            weights,
        }))
    }

    /// Saves a trainer's checkpoint after `episodes_done` episodes, `best`'s weights beside it.
    pub(crate) fn save_checkpoint<S: Serialize>(
        ckpts: &Checkpoints,
        episodes_done: u64,
        agent: &DqnAgent,
        state: &S,
        best: &Option<BestNetwork>,
    ) -> anyhow::Result<()> {
        let files: Vec<(&str, &[u8])> = best
            .as_ref()
            .map(|b| (BEST_FILE, b.weights.as_slice()))
            .into_iter()
            .collect();
        ckpts.save(episodes_done, agent, state, &files)
    }
}

/// Refuses a checkpoint whose agent was built with another configuration than `config`.
pub(crate) fn check_resumed_config<S>(r: &Resumed<S>, config: &DqnConfig) -> anyhow::Result<()> {
    if r.agent.config() != config {
        anyhow::bail!(
            "the checkpoint in {} was made with another agent configuration",
            r.dir.display()
        );
    }
    Ok(())
}

/// `mlp` as safetensors with dqn-core's tensor names (`net.0`, `net.2`, …).
pub fn safetensors_bytes(mlp: &PlainMlp) -> anyhow::Result<Vec<u8>> {
    let names: Vec<String> = (0..mlp.layers().len())
        .map(|i| format!("net.{}", 2 * i))
        .collect();
    Ok(mlp.to_safetensors_bytes(&names)?)
}

/// How the shipped network of a run was chosen; flattened into the run's JSON sidecar.
#[derive(Debug, Clone, Serialize)]
pub struct Selection {
    /// "best greedy evaluation (…)" or "last network".
    pub selected: String,
    /// Training episodes done when the selected network was evaluated.
    pub best_eval_episode: Option<u64>,
    /// Its evaluation success rate.
    pub best_eval_success: Option<f64>,
    /// Its mean τ* over successes.
    pub best_eval_settling_time: Option<f64>,
    /// Its mean CM, when the keep rule looked at it (`--eval-keep most-cooperative`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub best_eval_cm: Option<f64>,
}

impl Selection {
    /// Describes `best` (evaluated as `how`), or the last network when there is none.
    pub fn of(best: &Option<BestNetwork>, how: String) -> Self {
        Selection {
            selected: if best.is_some() {
                how
            } else {
                "last network".into()
            },
            best_eval_episode: best.as_ref().map(|b| b.episode),
            best_eval_success: best.as_ref().map(|b| b.success_rate),
            best_eval_settling_time: best.as_ref().map(|b| b.settling_time),
            best_eval_cm: best.as_ref().and_then(|b| b.cm),
        }
    }
}

/// `--keep-best-training-average W`: the result is the network at the episode where the mean
/// cumulative reward of the last W training episodes (fewer at the start) was highest, as the
/// paper authors' agent template saves its model whenever that average improves. The kept
/// network is a [`BestNetwork`] whose `success_rate` holds that mean.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TrainingAverage {
    window: u64,
}

impl TrainingAverage {
    /// The rule for `window` (0: off), refused beside evaluations (`eval_every > 0`), which
    /// would be a second way of choosing the result.
    pub(crate) fn new(window: u64, eval_every: u64) -> anyhow::Result<Option<Self>> {
        if window > 0 && eval_every > 0 {
            anyhow::bail!(
                "--keep-best-training-average and --eval-every {eval_every} are two ways of \
                 choosing the result; give --eval-every 0 with it"
            );
        }
        Ok((window > 0).then_some(TrainingAverage { window }))
    }

    /// After episode `episode` (1-based), with every episode's cumulative reward so far in
    /// `rewards`: keeps the network (`mlp`, built only then) in `best` and writes it to
    /// `save_to` if the mean of the last W beats the kept one's (strictly: the template's
    /// `avg_score > best_score`).
    pub(crate) fn consider<I>(
        &self,
        best: &mut Option<BestNetwork>,
        episode: u64,
        rewards: I,
        mlp: impl FnOnce() -> anyhow::Result<PlainMlp>,
        save_to: &Path,
    ) -> anyhow::Result<()>
    where
        I: DoubleEndedIterator<Item = f64> + ExactSizeIterator,
    {
        let w = (self.window as usize).min(rewards.len());
        if w == 0 {
            return Ok(());
        }
        let mean = rewards.rev().take(w).sum::<f64>() / w as f64;
        if best.as_ref().is_none_or(|b| mean > b.success_rate) {
            BestNetwork::consider(best, episode, mean, f64::NAN, &mlp()?, Some(save_to))?;
        }
        Ok(())
    }

    /// The sidecar's description of the result: under `rule`, the kept network; without it
    /// [`Selection::of`] `best` as `evaluated` describes its evaluations.
    pub(crate) fn selection(
        rule: Option<Self>,
        best: &Option<BestNetwork>,
        evaluated: impl FnOnce() -> String,
    ) -> Selection {
        match rule {
            Some(rule) => Selection {
                selected: format!(
                    "best mean cumulative reward over the last {} training episodes",
                    rule.window
                ),
                best_eval_episode: best.as_ref().map(|b| b.episode),
                best_eval_success: None,
                best_eval_settling_time: None,
                best_eval_cm: None,
            },
            None => Selection::of(best, evaluated()),
        }
    }

    /// The kept network's moving average, for the sidecar.
    pub(crate) fn kept(rule: Option<Self>, best: &Option<BestNetwork>) -> Option<f64> {
        rule.and(best.as_ref().map(|b| b.success_rate))
    }
}

/// Writes a run's result: the selected network (`best`'s weights, else the last network's
/// safetensors bytes `last_weights`) as `<out>/<name>.safetensors`, the sidecar `json` as `<out>/run.json`,
/// and with `ship_to` both again as `<dir>/<name>.safetensors` + `<dir>/<name>.json`.
/// Returns the path of the result weights.
pub fn write_result(
    out: &Path,
    name: &str,
    best: &Option<BestNetwork>,
    last_weights: &[u8],
    json: &str,
    ship_to: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    use crate::dqn::checkpoint::write_atomic;
    let result = out.join(format!("{name}.safetensors"));
    let weights = best.as_ref().map_or(last_weights, |b| b.weights.as_slice());
    write_atomic(&result, weights)?;
    write_atomic(&out.join("run.json"), json.as_bytes())?;
    if let Some(dir) = ship_to {
        fs::create_dir_all(dir)?;
        write_atomic(&dir.join(format!("{name}.safetensors")), weights)?;
        write_atomic(&dir.join(format!("{name}.json")), json.as_bytes())?;
    }
    Ok(result)
}

/// The `--same-target-penalty` shaping of one decision's window reward: `reward` minus
/// `penalty` per step of the window (`steps`) per collision, where the collisions are the
/// herders pursuing a target another herder already pursues, `(n − 1)(1 − CM_k)`.
///
/// ```
/// use shepherd_rl::training::same_target_shaping;
/// assert_eq!(same_target_shaping(-50.0, 2.0, &[Some(4), Some(4)], 100), -250.0);
/// assert_eq!(same_target_shaping(-50.0, 2.0, &[Some(4), Some(1)], 100), -50.0);
/// assert_eq!(same_target_shaping(-50.0, 2.0, &[Some(4), None], 100), -50.0);
/// assert_eq!(same_target_shaping(-50.0, 2.0, &[Some(1); 3], 10), -90.0); // 2 collisions
/// assert_eq!(same_target_shaping(-50.0, 2.0, &[Some(1)], 10), -50.0); // one herder
/// ```
pub fn same_target_shaping(
    reward: f64,
    penalty: f64,
    choices: &[Option<usize>],
    steps: u64,
) -> f64 {
    match CooperationTracker::step_value(choices) {
        Some(cm) if penalty != 0.0 => {
            let collisions = (choices.len() - 1) as f64 * (1.0 - cm);
            reward - penalty * collisions * steps as f64
        }
        _ => reward,
    }
}

/// The `--same-target-penalty` shaping of herder `j`'s own window reward (used with
/// `--reward sensed`): `reward` minus `penalty` per step of the window if another herder pursues
/// the same target as `j`. With two herders it is [`same_target_shaping`] for each of them.
///
/// ```
/// use shepherd_rl::training::own_target_shaping;
/// let c = [Some(4), Some(4), Some(1)];
/// assert_eq!(own_target_shaping(-50.0, 2.0, &c, 0, 10), -70.0);
/// assert_eq!(own_target_shaping(-50.0, 2.0, &c, 2, 10), -50.0);
/// assert_eq!(own_target_shaping(-50.0, 2.0, &[None, None], 0, 10), -50.0);
/// ```
pub fn own_target_shaping(
    reward: f64,
    penalty: f64,
    choices: &[Option<usize>],
    j: usize,
    steps: u64,
) -> f64 {
    let shared = choices.get(j).copied().flatten().is_some_and(|t| {
        choices
            .iter()
            .enumerate()
            .any(|(k, c)| k != j && *c == Some(t))
    });
    if shared && penalty != 0.0 {
        reward - penalty * steps as f64
    } else {
        reward
    }
}

/// What one training run did.
#[derive(Debug, Clone, Serialize)]
pub struct SelectionRun {
    /// Episodes run.
    pub episodes: u64,
    /// Wall seconds.
    pub wall_s: f64,
    /// Decisions observed (all herders).
    pub decisions: u64,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Trains a selection network with the given driving network (a fresh run into `args.out`).
pub fn train_selection(args: &SelectionArgs, driver_mlp: PlainMlp) -> anyhow::Result<SelectionRun> {
    train_selection_until(args, driver_mlp, &StopSignal::never())
}

/// [`train_selection`] that also stops (like `--max-seconds`) once `stop` is raised.
pub fn train_selection_until(
    args: &SelectionArgs,
    driver_mlp: PlainMlp,
    stop: &StopSignal,
) -> anyhow::Result<SelectionRun> {
    crate::cli::with_out_dir(&args.out, args.force, || {
        run_selection(args, driver_mlp, None, stop)
    })
}

/// Continues the run in `out` from its latest checkpoint ([`Checkpoints`]) with the run's
/// own arguments and driving network, and this invocation's `options` (its time budget and
/// thread counts). The networks it ends with are byte-identical to those of the
/// uninterrupted run.
pub fn resume_selection(
    out: &Path,
    options: &ResumeOptions,
    stop: &StopSignal,
) -> anyhow::Result<SelectionRun> {
    let ckpts = Checkpoints::of(out);
    let resumed: Resumed<SelectionState> = ckpts.load()?;
    let mut args = resumed.state.args.clone();
    args.out = out.to_path_buf();
    options.apply(
        &mut args.max_seconds,
        &mut args.torch_threads,
        &mut args.step_threads,
    );
    let driver = load_driver(&args)?;
    run_selection(&args, driver, Some(resumed), stop)
}

/// The `--driver` network of `args`, or the shipped one.
pub(crate) fn load_driver(args: &SelectionArgs) -> anyhow::Result<PlainMlp> {
    use anyhow::Context;
    Ok(match &args.driver {
        Some(p) => PlainMlp::from_safetensors_file(p)
            .with_context(|| format!("loading --driver {}", p.display()))?,
        None => crate::policy::pretrained::driving_network()?,
    })
}

fn run_selection(
    args: &SelectionArgs,
    driver_mlp: PlainMlp,
    resumed: Option<Resumed<SelectionState>>,
    stop: &StopSignal,
) -> anyhow::Result<SelectionRun> {
    let provenance = Provenance::capture();
    tch::set_num_threads(args.torch_threads);
    let cfg = args.env_config()?;
    let driver = MlpDriver::new(driver_mlp, cfg.model.v_max_h)?;
    train_with_driver(args, cfg, driver, provenance, resumed, stop)
}

impl SelectionArgs {
    /// The training environment's configuration these flags give (the 2h5t scenario's, or
    /// 10h100t's with `--unbounded`, with the flags' sizes, horizon, window and model), checked
    /// ([`EnvConfig::validate`]): the trainer builds its environments from it, and `train_all`
    /// calls it for every selection stage before the first stage starts.
    ///
    /// ```
    /// use clap::Parser;
    /// use shepherd_rl::training::SelectionArgs;
    /// let ok = SelectionArgs::parse_from(["train_selection", "--herders", "2"]);
    /// assert_eq!((ok.env_config()?.herders, ok.env_config()?.targets), (2, 5));
    /// let none = SelectionArgs::parse_from(["train_selection", "--nw", "0"]);
    /// assert!(none.env_config().is_err());
    /// # Ok::<(), anyhow::Error>(())
    /// ```
    pub fn env_config(&self) -> anyhow::Result<EnvConfig> {
        let base = if self.unbounded {
            Scenario::Large10h100t.config()
        } else {
            Scenario::Cooperative2h5t.config()
        };
        let cfg = EnvConfig {
            herders: self.herders,
            targets: self.targets,
            m_hat: self.sensed_targets.unwrap_or(self.targets),
            n_hat: self.sensed_herders.unwrap_or(self.herders),
            sensing: crate::env::Sensing::parse(&self.sensing)?,
            target_order: crate::env::TargetOrder::parse(&self.target_order)?,
            horizon: self.horizon,
            settle_steps: self.settle_steps,
            selection_window: self.nw,
            k5: self.k5,
            model: self.model.apply(base.model)?,
            ..base
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// The agent's configuration these flags give, checked ([`DqnConfig::validate`]): the
    /// trainer builds its agent from it, and `train_all` calls it for every selection stage
    /// before the first stage starts, so a bad flag passed on to a late stage (e.g. an ε ramp
    /// too long to count) is refused up front, naming the flag.
    ///
    /// ```
    /// use clap::Parser;
    /// use shepherd_rl::training::SelectionArgs;
    /// let ok = SelectionArgs::parse_from(["train_selection"]);
    /// assert_eq!(ok.dqn_config()?.batch_size, 32);
    /// let slow = SelectionArgs::parse_from([
    ///     "train_selection", "--exploration-schedule", "linear", "--exploration-decay", "1e-300",
    /// ]);
    /// assert!(slow.dqn_config().is_err());
    /// # Ok::<(), anyhow::Error>(())
    /// ```
    pub fn dqn_config(&self) -> anyhow::Result<DqnConfig> {
        use anyhow::Context as _;
        let target_update_interval =
            conventions::target_update_interval(self.target_update_interval)?;
        let config = DqnConfig {
            learning_rate: self.learning_rate,
            buffer_size: self.buffer_size,
            learning_starts: self.learning_starts,
            batch_size: self.batch_size,
            gamma: self.gamma,
            train_freq: self.train_freq,
            gradient_steps: self.gradient_steps,
            exploration: match self.exploration_schedule.as_str() {
                "exponential" => Exploration::Exponential {
                    initial: self.exploration_initial,
                    final_eps: self.exploration_final,
                    decay: self.exploration_decay,
                },
                "linear" => Exploration::linear_by(
                    self.exploration_initial,
                    self.exploration_final,
                    self.exploration_decay,
                )
                .context("--exploration-decay, --exploration-initial, --exploration-final")?,
                other => {
                    anyhow::bail!(
                        "unknown --exploration-schedule '{other}' (exponential or linear)"
                    )
                }
            },
            hidden_sizes: self.hidden.clone(),
            loss: conventions::loss(&self.loss)?,
            max_grad_norm: None,
            double_dqn: self.double_dqn,
            seed: self.seed,
            target_update_unit: match self.target_update_unit.as_str() {
                "episodes" => TargetUpdateUnit::Manual,
                "gradient-steps" => TargetUpdateUnit::GradientSteps,
                other => {
                    anyhow::bail!(
                        "unknown --target-update-unit '{other}' (episodes or gradient-steps)"
                    )
                }
            },
            target_update_interval,
            ..DqnConfig::default()
        };
        self.conventions.finish(config)
    }
}

fn train_with_driver<D: DrivingController + Clone + Sync + 'static>(
    args: &SelectionArgs,
    cfg: EnvConfig,
    driver: D,
    provenance: Provenance,
    resumed: Option<Resumed<SelectionState>>,
    stop: &StopSignal,
) -> anyhow::Result<SelectionRun> {
    let radii = args.ic_radii.clone().unwrap_or_default();
    if radii.iter().any(|r| !r.is_finite() || *r <= 0.0) {
        anyhow::bail!("--ic-radii must be finite and > 0, got {radii:?}");
    }
    // One environment per initial-condition radius (just `cfg`'s when none is given).
    let mut envs = if radii.is_empty() {
        vec![ShepherdingEnv::new(cfg, driver.clone())?]
    } else {
        radii
            .iter()
            .map(|&radius| {
                let mut c = cfg;
                c.set_disc_radius(radius);
                ShepherdingEnv::new(c, driver.clone())
            })
            .collect::<Result<Vec<_>, _>>()?
    };
    let penalty = args.same_target_penalty;
    if !penalty.is_finite() || penalty < 0.0 {
        anyhow::bail!("--same-target-penalty must be finite and >= 0, got {penalty}");
    }
    let obs_dim = cfg.observation_len();
    let reward_scale = args.reward_scale.unwrap_or(1.0 / args.nw as f64);
    let config = args.dqn_config()?;
    let scale = args.obs_scale;
    if !scale.is_finite() || scale <= 0.0 {
        anyhow::bail!("--obs-scale must be finite and > 0, got {scale}");
    }
    // Every herder's observation as the agent sees it (times obs_scale), computed once.
    let scaled = |mut obs: Vec<Vec<f32>>| -> Vec<Vec<f32>> {
        obs.iter_mut().flatten().for_each(|x| *x *= scale);
        obs
    };
    let mut eval_cfg = EnvConfig {
        selection_window: 1,
        herders: args.eval_herders.unwrap_or(cfg.herders),
        targets: args.eval_targets.unwrap_or(cfg.targets),
        horizon: args.eval_horizon.unwrap_or(cfg.horizon),
        ..cfg
    };
    if let Some(radius) = args.eval_ic_radius {
        eval_cfg.set_disc_radius(radius);
    }
    eval_cfg.validate()?;
    if args.sticky && args.eval_switch_margin.is_some() {
        anyhow::bail!("--eval-switch-margin and --sticky are two different rules; give one");
    }
    let training_average = TrainingAverage::new(args.keep_best_training_average, args.eval_every)?;
    let keep_min_success = EvalKeep::check_min_success(args.eval_keep_min_success)?;
    if args.eval_keep != EvalKeep::Fastest && args.eval_every == 0 {
        anyhow::bail!("--eval-keep chooses among the evaluations: give --eval-every too");
    }
    // Which per-herder reward feeds the learner: None = the global one.
    let per_herder_reward = match args.reward.as_str() {
        "global" => None,
        "sensed" => Some(OwnReward::Sensed),
        "cell" => Some(OwnReward::Cell),
        "impulse" => Some(OwnReward::Impulse),
        "straggler-impulse" => Some(OwnReward::StragglerImpulse),
        other => anyhow::bail!(
            "unknown --reward '{other}' (global, sensed, cell, impulse or straggler-impulse)"
        ),
    };
    // The frozen behaviour of --behaviour-init-episodes: a network (it takes raw positions) or a
    // heuristic selector.
    let mut behaviour = if args.behaviour_init_episodes > 0 {
        let m = args.behaviour_switch_margin;
        if !(m.is_finite() && (0.0..=1.0).contains(&m)) {
            anyhow::bail!("--behaviour-switch-margin must be in [0, 1], got {m}");
        }
        if args.sticky {
            anyhow::bail!("--behaviour-init-episodes and --sticky are two different rules");
        }
        match (&args.behaviour_selector, &args.init) {
            (Some(name), _) => Some(Behaviour::Rule(
                crate::policy::selectors::SelectorKind::parse(name)?.build(args.seed),
            )),
            (None, Some(p)) => Some(Behaviour::Net(
                PlainMlp::from_safetensors_file(p)?.with_input_scale(1.0 / scale)?,
            )),
            (None, None) => anyhow::bail!(
                "--behaviour-init-episodes needs --init (the network to act with) or --behaviour-selector"
            ),
        }
    } else {
        if args.behaviour_selector.is_some() {
            anyhow::bail!("--behaviour-selector needs --behaviour-init-episodes");
        }
        None
    };
    // Every flag is checked above: nothing is written into --out before.
    let ckpts = Checkpoints::of(&args.out);
    let csv_path = args.out.join("episodes.csv");
    let mut agent;
    let mut csv;
    let mut state;
    let mut best: Option<BestNetwork> = None;
    match resumed {
        Some(r) => {
            check_resumed_config(&r, &config)?;
            if r.agent.obs_dim() != obs_dim {
                anyhow::bail!(
                    "the checkpoint in {} has another observation",
                    r.dir.display()
                );
            }
            best = BestNetwork::restore(r.state.best, &r)?;
            if args.eval_keep == EvalKeep::MostCooperative {
                // The kept network's CM is its evaluation's, in the history.
                if let Some(b) = best.as_mut() {
                    b.cm = r
                        .state
                        .evals
                        .iter()
                        .find(|e| e.0 == b.episode)
                        .and_then(|e| e.3);
                }
            }
            csv = crate::resume::truncate_rows(&csv_path, r.state.episodes_done)?;
            agent = r.agent;
            state = r.state;
            state.invocations += 1;
            eprintln!(
                "resuming {} after {} episodes ({} decisions)",
                args.out.display(),
                state.episodes_done,
                agent.num_steps()
            );
        }
        None => {
            agent = DqnAgent::new(obs_dim, cfg.m_hat, config.clone())?;
            if let Some(p) = &args.init {
                use anyhow::Context;
                // The file takes raw positions; the agent sees them times obs_scale.
                let raw = PlainMlp::from_safetensors_file(p)
                    .with_context(|| format!("loading --init {}", p.display()))?;
                agent.load_weights_from_bytes(&safetensors_bytes(
                    &raw.with_input_scale(1.0 / scale)?,
                )?)?;
            }
            csv = fs::File::create(&csv_path)?;
            crate::resume::append_line(
                &mut csv,
                "episode,steps,success,settling_time,cumulative_reward,cm,epsilon,wall_s",
            )?;
            state = SelectionState {
                args: args.clone(),
                provenance: provenance.clone(),
                episodes_done: 0,
                successes: 0,
                rewards: Vec::new(),
                cms: Vec::new(),
                evals: Vec::new(),
                best: None,
                wall_s: 0.0,
                invocations: 1,
            };
        }
    }
    // The exported network takes raw positions.
    let export = |agent: &DqnAgent| -> anyhow::Result<PlainMlp> {
        Ok(agent.to_plain_mlp()?.with_input_scale(scale)?)
    };
    // `--save-every` and `--save-every-eval`: the network after episode `ep` as
    // `<out>/<name>-ep<ep>.safetensors`.
    let keep_network = |ep: u64, mlp: &PlainMlp| -> anyhow::Result<()> {
        let path = args.out.join(format!("{}-ep{ep}.safetensors", args.name));
        crate::dqn::checkpoint::write_atomic(&path, &safetensors_bytes(mlp)?)?;
        Ok(())
    };
    let bar = indicatif::ProgressBar::new(args.episodes);
    bar.set_style(indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} ep ({eta} left)  {msg}",
    )?);
    bar.set_position(state.episodes_done);
    let start = Instant::now();
    let wall_before = state.wall_s;
    let wall = |start: &Instant| wall_before + start.elapsed().as_secs_f64();
    let mut actions = vec![0usize; cfg.herders];
    // Saves the checkpoint of the state after `state.episodes_done` episodes.
    agent.set_step_threads(usize::from(args.step_threads))?;
    let checkpoint = |agent: &DqnAgent,
                      state: &mut SelectionState,
                      best: &Option<BestNetwork>,
                      wall_s: f64|
     -> anyhow::Result<()> {
        state.best = BestNetwork::record(best);
        state.wall_s = wall_s;
        BestNetwork::save_checkpoint(&ckpts, state.episodes_done, agent, &*state, best)
    };
    for ep in state.episodes_done..args.episodes {
        if args
            .max_seconds
            .is_some_and(|s| start.elapsed().as_secs_f64() > s)
            || stop.raised()
        {
            break;
        }
        let n_envs = envs.len();
        let env = &mut envs[ep as usize % n_envs];
        let params = crate::env::protocol::robustness_params(
            &cfg.model,
            args.robust_training,
            args.seed,
            ep,
            crate::env::stream::ROBUST_TRAINING,
        )?;
        let mut obs = scaled(env.reset_with(episode_rng(args.seed, ep), params)?.0);
        let mut frozen = behaviour
            .as_mut()
            .filter(|_| ep < args.behaviour_init_episodes);
        let mut behaviour_rng = episode_rng(args.seed, ep | crate::env::stream::BEHAVIOUR);
        // --mc-returns: each herder's transitions of this episode, stored when it ends.
        let mut held: Vec<Vec<Transition>> = vec![Vec::new(); cfg.herders];
        let last = loop {
            for (j, (a, o)) in actions.iter_mut().zip(&obs).enumerate() {
                *a = match (
                    args.sticky.then(|| held_slot(env, j)).flatten(),
                    frozen.as_deref_mut(),
                ) {
                    (Some(slot), _) => slot,
                    (None, Some(b)) => {
                        let eps = agent.exploration_rate();
                        if behaviour_rng.random::<f64>() < eps {
                            behaviour_rng.random_range(0..cfg.m_hat)
                        } else {
                            match b {
                                Behaviour::Net(net) => margin_choice(
                                    net,
                                    o,
                                    held_slot(env, j),
                                    args.behaviour_switch_margin,
                                )?,
                                Behaviour::Rule(rule) => rule_choice(rule.as_mut(), env, j),
                            }
                        }
                    }
                    (None, None) => agent.act(o)?,
                };
            }
            let k0 = env.info().step;
            let s = env.step(&actions)?;
            let next_obs = scaled(s.obs);
            let steps = s.info.step - k0;
            let global = same_target_shaping(s.reward, penalty, env.choices(), steps);
            for (j, o) in obs.iter().enumerate() {
                let shaped = match per_herder_reward {
                    None => global,
                    Some(kind) => {
                        let own = match kind {
                            OwnReward::Sensed => s.sensed_rewards[j],
                            OwnReward::Cell => s.cell_rewards[j],
                            OwnReward::Impulse => s.impulse_rewards[j],
                            OwnReward::StragglerImpulse => s.straggler_impulse_rewards[j],
                        };
                        own_target_shaping(own, penalty, env.choices(), j, steps)
                    }
                };
                let t = Transition {
                    obs: o.clone(),
                    action: actions[j],
                    reward: (shaped * reward_scale) as f32,
                    next_obs: next_obs[j].clone(),
                    terminated: s.terminated,
                    truncated: s.truncated,
                };
                if args.mc_returns {
                    held[j].push(t);
                } else {
                    agent.observe(t)?;
                }
            }
            let done = s.terminated || s.truncated;
            if done && args.mc_returns {
                for herder in held.iter_mut() {
                    to_monte_carlo(herder, args.gamma);
                    for t in herder.drain(..) {
                        agent.observe(t)?;
                    }
                }
            }
            obs = next_obs;
            if done {
                break s.info;
            }
        };
        if config.target_update_unit == TargetUpdateUnit::Manual
            && (ep + 1) % args.target_update_interval == 0
        {
            agent.update_target()?;
        }
        state.successes += last.settling_time.is_some() as u64;
        crate::resume::append_line(
            &mut csv,
            &format!(
                "{},{},{},{},{:.3},{},{},{:.2}",
                ep,
                last.step,
                last.settling_time.is_some() as u8,
                last.settling_time.map_or(String::new(), |t| t.to_string()),
                last.cumulative_reward,
                last.cm.map_or(String::new(), |c| format!("{c:.4}")),
                agent.exploration_rate(),
                wall(&start)
            ),
        )?;
        state.rewards.push(last.cumulative_reward);
        if let Some(c) = last.cm {
            state.cms.push(c);
        }
        if let Some(rule) = &training_average {
            rule.consider(
                &mut best,
                ep + 1,
                state.rewards.iter().copied(),
                || export(&agent),
                &args
                    .out
                    .join(format!("{}-best-so-far.safetensors", args.name)),
            )?;
        }
        bar.set_message(format!(
            "R {:>10.0} steps {:>5} cm {} succ {:.2} eps {:.4}",
            last.cumulative_reward,
            last.step,
            last.cm.map_or("-".into(), |c| format!("{c:.2}")),
            state.successes as f64 / (ep + 1) as f64,
            agent.exploration_rate()
        ));
        bar.inc(1);
        let evaluated = args.eval_every > 0 && (ep + 1) % args.eval_every == 0;
        let saved_by_eval = evaluated && args.save_every_eval;
        if args.save_every > 0 && (ep + 1) % args.save_every == 0 && !saved_by_eval {
            keep_network(ep + 1, &export(&agent)?)?;
        }
        if evaluated {
            let mlp = export(&agent)?;
            let net = MlpSelector::new(mlp.clone(), cfg.n_hat, cfg.m_hat)?;
            let hysteresis = args
                .eval_switch_margin
                .map(|x| HysteresisSelector::new(mlp.clone(), cfg.n_hat, cfg.m_hat, x))
                .transpose()?;
            let sticky = args.sticky;
            let selector = move || -> Box<dyn TargetSelector> {
                match (&hysteresis, sticky) {
                    (Some(h), _) => Box::new(h.clone()),
                    (None, true) => Box::new(Sticky::new(net.clone())),
                    (None, false) => Box::new(net.clone()),
                }
            };
            let v = ValidationConfig {
                episodes: args.eval_episodes,
                seed: args.eval_seed,
                threads: args.eval_threads,
                lanes: args.eval_lanes,
                ..ValidationConfig::default()
            };
            // A plain learned pair runs in lockstep (the same records, batched forwards).
            let s = validate(&eval_cfg, &v, |_| (selector(), driver.clone()), || {})?;
            state
                .evals
                .push((ep + 1, s.success_rate, finite(s.settling_time_mean), s.cm));
            if args.save_every_eval {
                keep_network(ep + 1, &mlp)?;
            }
            let better = BestNetwork::consider_by(
                &mut best,
                ep + 1,
                EvalScore {
                    success_rate: s.success_rate,
                    settling_time: s.settling_time_mean,
                    cm: s.cm.filter(|_| args.eval_keep == EvalKeep::MostCooperative),
                },
                args.eval_keep,
                keep_min_success,
                &mlp,
                Some(
                    &args
                        .out
                        .join(format!("{}-best-so-far.safetensors", args.name)),
                ),
            )?;
            bar.suspend(|| {
                eprintln!(
                    "eval after {} episodes: success {:.2}, tau* {}, CM {}{}",
                    ep + 1,
                    s.success_rate,
                    crate::cli::num(s.settling_time_mean, 0),
                    s.cm.map_or("–".into(), |c| format!("{c:.2}")),
                    if better { "  (best so far)" } else { "" }
                )
            });
        }
        state.episodes_done = ep + 1;
        if args.checkpoint_every > 0 && state.episodes_done % args.checkpoint_every == 0 {
            checkpoint(&agent, &mut state, &best, wall(&start))?;
        }
    }
    bar.finish();
    let wall_s = wall(&start);
    checkpoint(&agent, &mut state, &best, wall_s)?;
    let (rewards, cms) = (&state.rewards, &state.cms);
    let episodes = rewards.len() as u64;
    let ckpt = args.out.join(format!("{}-last", args.name));
    agent.save(&ckpt)?;
    let mut files = Vec::new();
    let pts = |v: &[f64]| {
        v.iter()
            .enumerate()
            .map(|(i, &r)| (i as f64, r))
            .collect::<Vec<_>>()
    };
    let title = format!(
        "Selection training (n = {}, m = {})",
        cfg.herders, cfg.targets
    );
    files.extend(
        Figure::new(&title, "Episode", "Cumulative reward")
            .with(Series::raw(pts(rewards), (180, 200, 230)))
            .with(Series::line(
                "moving average (100)",
                pts(&moving_average(rewards, 100)),
                BLUE,
            ))
            .save(args.out.join("learning_curve"))?,
    );
    if !cms.is_empty() {
        files.extend(
            Figure::new(&title, "Episode", "Cooperative metric CM")
                .with(Series::raw(pts(cms), (240, 200, 180)))
                .with(Series::line(
                    "moving average (100)",
                    pts(&moving_average(cms, 100)),
                    ORANGE,
                ))
                .save(args.out.join("cooperative_metric"))?,
        );
    }
    #[derive(Serialize)]
    struct Run<'a> {
        what: String,
        provenance: &'a Provenance,
        args: &'a SelectionArgs,
        dqn_config: &'a DqnConfig,
        env_config: &'a EnvConfig,
        reward_scale: f64,
        seed: u64,
        episodes: u64,
        decisions: u64,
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
        what: format!(
            "target-selection network (n = {}, m = {}, n̂ = {}, m̂ = {})",
            cfg.herders, cfg.targets, cfg.n_hat, cfg.m_hat
        ),
        provenance: &provenance,
        args,
        dqn_config: &config,
        env_config: &cfg,
        reward_scale,
        seed: args.seed,
        episodes,
        decisions: agent.num_steps(),
        gradient_steps: agent.num_updates(),
        wall_s,
        weights: format!("{}.safetensors", args.name),
        selection: TrainingAverage::selection(training_average, &best, || {
            format!(
                "best greedy evaluation (n_w = 1, {} episodes, seed {}, every {} training episodes{})",
                args.eval_episodes,
                args.eval_seed,
                args.eval_every,
                match args.eval_keep {
                    // (The sidecars of the shipped recipe's stages read as before.)
                    EvalKeep::Fastest => String::new(),
                    k => format!("; {}", k.describe(keep_min_success)),
                }
            )
        }),
        best_training_average: TrainingAverage::kept(training_average, &best),
        evaluations: &state.evals,
        invocations: state.invocations,
        first_provenance: &state.provenance,
    };
    let json = serde_json::to_string_pretty(&run)?;
    let result = write_result(
        &args.out,
        args.name.as_str(),
        &best,
        &safetensors_bytes(&export(&agent)?)?,
        &json,
        args.ship_to.as_deref(),
    )?;
    files.insert(0, result);
    report_two_thread_steps(args.step_threads, &agent);
    Ok(SelectionRun {
        episodes,
        wall_s,
        decisions: agent.num_steps(),
        files,
    })
}

/// `--mc-returns`: one herder's transitions of an episode, in order, get their discounted
/// return-to-go `G_t = r_t + γ·G_{t+1}` as reward and become terminal (no bootstrap).
fn to_monte_carlo(ts: &mut [Transition], gamma: f64) {
    let mut g = 0.0f64;
    for t in ts.iter_mut().rev() {
        g = f64::from(t.reward) + gamma * g;
        t.reward = g as f32;
        (t.terminated, t.truncated) = (true, false);
    }
}

/// The `HysteresisSelector` rule on one observation: the held slot while its Q-value is within
/// `margin`·(max Q − min Q) of the best, else the best slot.
fn margin_choice(
    net: &PlainMlp,
    obs: &[f32],
    held: Option<usize>,
    margin: f64,
) -> anyhow::Result<usize> {
    let q = net.forward(obs)?;
    Ok(held
        .filter(|&k| crate::env::learned::within_switch_margin(&q, k, margin as f32))
        .unwrap_or_else(|| crate::env::plain_mlp::argmax(&q)))
}

/// The slot (in herder `j`'s sensed list) of the target it chose last, if that target is still
/// sensed and outside the goal region: what the `Sticky` rule keeps.
/// Which per-herder reward of [`MultiStep`](crate::env::MultiStep) `--reward` feeds the learner.
#[derive(Debug, Clone, Copy)]
enum OwnReward {
    Sensed,
    Cell,
    Impulse,
    StragglerImpulse,
}

/// The acting policy of `--behaviour-init-episodes`.
enum Behaviour {
    /// The `--init` network (with the behaviour margin).
    Net(PlainMlp),
    /// A heuristic selector (`--behaviour-selector`).
    Rule(Box<dyn crate::env::TargetSelector>),
}

/// The sensed slot that `rule` picks for herder `j` in `env`'s current state (slot 0 if it picks
/// nothing or a target that herder does not sense).
fn rule_choice<D: DrivingController>(
    rule: &mut dyn crate::env::TargetSelector,
    env: &ShepherdingEnv<D>,
    j: usize,
) -> usize {
    let view = crate::env::HerderView {
        herder: j,
        state: env.state(),
        params: env.params(),
        obs: &env.observations()[j],
        visible_targets: env.visible_targets(j),
        visible_herders: env.visible_herders(j),
    };
    rule.select(&view)
        .and_then(|t| env.visible_targets(j).iter().position(|&v| v == t))
        .unwrap_or(0)
}

fn held_slot<D: DrivingController>(env: &ShepherdingEnv<D>, j: usize) -> Option<usize> {
    let t = env.choices().get(j).copied().flatten()?;
    let slot = env.visible_targets(j).iter().position(|&v| v == t)?;
    let outside = env
        .state()
        .targets
        .get(t)
        .is_some_and(|p| p.norm() > env.params().rho_g);
    outside.then_some(slot)
}

/// The `main` of the selection trainers: parses [`SelectionArgs`] from the command line after
/// `preset` (so the user's flags override it), loads `--driver` (default: the shipped driving
/// network), trains, and prints a summary.
pub fn cli_main(preset: &[&str]) -> anyhow::Result<()> {
    let stop = StopSignal::install();
    let user: Vec<String> = std::env::args().skip(1).collect();
    let program: Vec<String> = std::env::args().take(1).collect();
    if user
        .iter()
        .any(|a| a == "--resume" || a.starts_with("--resume="))
    {
        // The run's own flags come from its checkpoint; the preset is not applied again.
        let r = ResumeArgs::parse_from(program.iter().chain(&user));
        let run = resume_selection(&r.resume, &r.options, &stop)?;
        println!(
            "resumed {}: {} episodes in all, {} decisions, {:.1} s; wrote {:?}",
            r.resume.display(),
            run.episodes,
            run.decisions,
            run.wall_s,
            run.files
        );
        return Ok(());
    }
    let mut argv = program;
    argv.extend(preset.iter().map(|s| s.to_string()));
    argv.extend(user);
    let args = SelectionArgs::parse_from(argv);
    let driver = load_driver(&args)?;
    let run = train_selection_until(&args, driver, &stop)?;
    println!(
        "{} (n = {}): {} episodes, {} decisions, {:.1} s; wrote {:?}",
        args.name, args.herders, run.episodes, run.decisions, run.wall_s, run.files
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monte_carlo_returns_are_the_discounted_returns_to_go() {
        let t = |r: f32, truncated: bool| Transition {
            obs: vec![0.0],
            action: 0,
            reward: r,
            next_obs: vec![0.0],
            terminated: false,
            truncated,
        };
        let mut ts = vec![t(1.0, false), t(2.0, false), t(4.0, true)];
        to_monte_carlo(&mut ts, 0.5);
        let g: Vec<f32> = ts.iter().map(|t| t.reward).collect();
        assert_eq!(g, [1.0 + 0.5 * (2.0 + 0.5 * 4.0), 2.0 + 0.5 * 4.0, 4.0]);
        assert!(ts.iter().all(|t| t.terminated && !t.truncated));
    }
}
