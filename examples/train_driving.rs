//! Train the driving (low-level) controller: one herder, one target (paper §"Driving sub-task").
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
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use rand::Rng;
use serde::Serialize;
use shepherd_rl::dqn::{DqnAgent, DqnConfig, Exploration, LossKind, TargetUpdateUnit, Transition};
use shepherd_rl::env::{
    DrivingConfig, DrivingEnv, EpisodeRecord, FirstVisible, MlpDriver, Scenario, ValidationConfig,
    episode_rng, protocol::driving_training_ics, validate,
};
use shepherd_rl::plot::{BLUE, Figure, Series, moving_average};
use shepherd_rl::policy::SelectorKind;
use shepherd_rl::provenance::Provenance;
use shepherd_rl::sim::{State, Vec2};
use shepherd_rl::training::{BestNetwork, Selection, write_result};

#[derive(Parser, Debug, Clone, Serialize)]
#[command(about = "Train the driving controller (n = 1, m = 1) with DQN")]
struct Args {
    /// Seed (environment streams, network init, exploration, replay sampling).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Maximum number of episodes E.
    #[arg(long, default_value_t = 2000)]
    episodes: u64,
    /// Stop after this many seconds of training (checkpoint, log and figures are still written).
    #[arg(long)]
    max_seconds: Option<f64>,
    /// Horizon N_h.
    #[arg(long, default_value_t = 2000)]
    horizon: u64,
    /// Settling steps N_t.
    #[arg(long, default_value_t = 200)]
    settle_steps: u64,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4)]
    learning_rate: f64,
    /// Minibatch size.
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// Discount γ.
    #[arg(long, default_value_t = 0.99)]
    gamma: f64,
    /// Multiplier on the reward fed to the learner (the logged cumulative reward stays unscaled).
    #[arg(long, default_value_t = 1.0)]
    reward_scale: f64,
    /// Constant exploration rate ε.
    #[arg(long, default_value_t = 0.1)]
    exploration_rate: f64,
    /// Replay capacity.
    #[arg(long, default_value_t = 10_000)]
    buffer_size: usize,
    /// Minimum replay size before learning.
    #[arg(long, default_value_t = 1_000)]
    learning_starts: usize,
    /// Synchronise the target network every C episodes (or steps, see --target-update-unit).
    #[arg(long, default_value_t = 1)]
    target_update_interval: u64,
    /// What C counts: episodes or steps.
    #[arg(long, default_value = "episodes")]
    target_update_unit: String,
    /// Environment steps per gradient update.
    #[arg(long, default_value_t = 1)]
    train_freq: usize,
    /// Gradient steps per update.
    #[arg(long, default_value_t = 1)]
    gradient_steps: usize,
    /// Loss: mse or huber.
    #[arg(long, default_value = "mse")]
    loss: String,
    /// Gradient-norm clipping (none if absent).
    #[arg(long)]
    max_grad_norm: Option<f64>,
    /// Double DQN targets.
    #[arg(long, default_value_t = false)]
    double_dqn: bool,
    /// Hidden layer sizes.
    #[arg(long, value_delimiter = ',', default_value = "128,64")]
    hidden: Vec<usize>,
    /// Half-width of the square in which initial positions are drawn (target: one quadrant of
    /// it, cycling; herder: all of it). Default L/2 = 50: the paper's "uniformly across the
    /// plane" read literally (L = 100) puts many targets more than N_h steps of herding away
    /// (the target moves at most 1 unit/s), so no episode sequence could meet the early stop.
    #[arg(long, default_value_t = 50.0)]
    ic_half_width: f64,
    /// Several half-widths, cycled every four episodes (one quadrant cycle each), e.g. `50,100`:
    /// training on a wider domain teaches the network the far-away states that multi-target
    /// episodes reach (a target pushed out to |T| ≈ 100 by the other herder). Overrides
    /// `--ic-half-width`.
    #[arg(long, value_delimiter = ',')]
    ic_half_widths: Option<Vec<f64>>,
    /// Start from these weights (a 6-…-25 safetensors, ours or the authors' naming) instead of a
    /// random initialisation: fine-tuning.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Start some episodes from recorded states instead: a `validate --failures` JSON (1h1t,
    /// trajectories every 100 steps), e.g. of a seed apart from the validation seeds. Every
    /// snapshot after step 0 is a candidate (herder and target positions, target at rest); the
    /// episode's stream `(seed, episode | 1 << 61)` picks one. Teaches the network the states
    /// where the previous one got stuck.
    #[arg(long)]
    start_states: Option<PathBuf>,
    /// With `--start-states`: every this-many-th episode starts from a recorded state.
    #[arg(long, default_value_t = 2)]
    start_state_every: u64,
    /// Early stop: consecutive successes required in each quadrant (0 disables early stopping).
    #[arg(long, default_value_t = 10)]
    per_quadrant: u64,
    /// Early stop: consecutive successes required overall.
    #[arg(long, default_value_t = 40)]
    consecutive: u64,
    /// Every this many episodes, evaluate the greedy network on the validation protocol
    /// (radius-uniform disc of radius L/2) and keep the best one (0 disables; then the last
    /// network is the result).
    #[arg(long, default_value_t = 50)]
    eval_every: u64,
    /// Episodes per evaluation.
    #[arg(long, default_value_t = 100)]
    eval_episodes: u64,
    /// Seed of the evaluation episodes (kept apart from validation seeds 0–99 by default).
    #[arg(long, default_value_t = 1_000_000)]
    eval_seed: u64,
    /// Also evaluate the greedy network as the driver of P2P on 2h5t (n_w = 1, N_h 10,000) for
    /// this many episodes, and keep the network with the best mean of the two success rates
    /// (0: the 1h1t evaluation alone decides).
    #[arg(long, default_value_t = 0)]
    eval_p2p_episodes: u64,
    /// libtorch intra-op threads.
    #[arg(long, default_value_t = 1)]
    torch_threads: i32,
    /// Output directory (refused if it exists and is not empty, unless --force).
    #[arg(long, default_value = "runs/driving")]
    out: PathBuf,
    /// Write into a non-empty --out, overwriting the files of the run that is there.
    #[arg(long, default_value_t = false)]
    force: bool,
    /// Also write the trained network and its sidecar here (e.g. crates/shepherd-policy/pretrained).
    #[arg(long)]
    ship_to: Option<PathBuf>,
}

#[derive(Serialize)]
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

fn main() {
    shepherd_rl::cli::exit_on_error(run());
}

fn run() -> Result<()> {
    let args = Args::parse();
    let provenance = Provenance::capture();
    tch::set_num_threads(args.torch_threads);
    shepherd_rl::cli::prepare_out_dir(&args.out, args.force)?;

    let env_cfg = DrivingConfig {
        horizon: args.horizon,
        settle_steps: args.settle_steps,
        ..DrivingConfig::default()
    };
    let mut env = DrivingEnv::new(env_cfg)?;
    let config = DqnConfig {
        learning_rate: args.learning_rate,
        buffer_size: args.buffer_size,
        learning_starts: args.learning_starts,
        batch_size: args.batch_size,
        gamma: args.gamma,
        train_freq: args.train_freq,
        gradient_steps: args.gradient_steps,
        exploration: Exploration::Constant {
            epsilon: args.exploration_rate,
        },
        hidden_sizes: args.hidden.clone(),
        loss: match args.loss.as_str() {
            "mse" => LossKind::Mse,
            "huber" => LossKind::Huber,
            other => anyhow::bail!("unknown --loss '{other}' (mse or huber)"),
        },
        max_grad_norm: args.max_grad_norm,
        double_dqn: args.double_dqn,
        seed: args.seed,
        target_update_unit: match args.target_update_unit.as_str() {
            "episodes" => TargetUpdateUnit::Manual,
            "steps" => TargetUpdateUnit::Steps,
            other => anyhow::bail!("unknown --target-update-unit '{other}' (episodes or steps)"),
        },
        target_update_interval: args.target_update_interval.max(1) as usize,
        ..DqnConfig::default()
    };
    let mut agent = DqnAgent::new(DrivingEnv::OBS_LEN, DrivingEnv::N_ACTIONS, config.clone())?;
    if let Some(p) = &args.init {
        agent
            .load_weights(p)
            .with_context(|| format!("loading --init {}", p.display()))?;
    }
    let half_widths = args
        .ic_half_widths
        .clone()
        .unwrap_or_else(|| vec![args.ic_half_width]);
    if half_widths.is_empty() || half_widths.iter().any(|w| !w.is_finite() || *w <= 0.0) {
        anyhow::bail!("--ic-half-widths must be finite and > 0, got {half_widths:?}");
    }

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

    let bar = ProgressBar::new(args.episodes);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} ep  {msg}",
    )?);
    let mut csv = fs::File::create(args.out.join("episodes.csv"))?;
    writeln!(
        csv,
        "episode,quadrant,steps,success,settling_time,cumulative_reward,epsilon,wall_s"
    )?;
    let start = Instant::now();
    let mut rows = Vec::new();
    let mut streak = 0u64;
    let mut quadrant_streak = [0u64; 4];
    let mut stopped_at = None;
    let mut best: Option<BestNetwork> = None;
    let mut evals = Vec::new();
    for ep in 0..args.episodes {
        if args
            .max_seconds
            .is_some_and(|s| start.elapsed().as_secs_f64() > s)
        {
            break;
        }
        let (herder_ic, target_ic, q) =
            driving_training_ics(ep, half_widths[(ep / 4) as usize % half_widths.len()]);
        let (mut obs, _) = if !start_states.is_empty() && (ep + 1) % args.start_state_every == 0 {
            let mut pick = episode_rng(args.seed, ep | shepherd_rl::env::stream::START_STATE);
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
            && (ep + 1) % args.target_update_interval.max(1) == 0
        {
            agent.update_target()?;
        }
        let success = step.info.settling_time.is_some();
        streak = if success { streak + 1 } else { 0 };
        quadrant_streak[q as usize] = if success {
            quadrant_streak[q as usize] + 1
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
            wall_s: start.elapsed().as_secs_f64(),
        };
        writeln!(
            csv,
            "{},{},{},{},{},{:.3},{},{:.2}",
            row.episode,
            row.quadrant,
            row.steps,
            row.success as u8,
            row.settling_time.map_or(String::new(), |t| t.to_string()),
            row.cumulative_reward,
            row.epsilon,
            row.wall_s
        )?;
        bar.set_message(format!(
            "R {:>9.0}  steps {:>4}  streak {:>2}  loss {:.3e}",
            row.cumulative_reward,
            row.steps,
            streak,
            agent.last_loss().unwrap_or(f32::NAN)
        ));
        bar.inc(1);
        rows.push(row);
        if args.eval_every > 0 && (ep + 1) % args.eval_every == 0 {
            let mlp = agent.to_plain_mlp()?;
            let v = ValidationConfig {
                episodes: args.eval_episodes,
                seed: args.eval_seed,
                threads: 1,
                ..ValidationConfig::default()
            };
            let v_max_h = env_cfg.model.v_max_h;
            let s = validate(
                &Scenario::Driving1h1t.config(),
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
                    &Scenario::Cooperative2h5t.config(),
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
            evals.push((ep + 1, s.success_rate, s.settling_time_mean, p2p));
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
                    shepherd_rl::cli::num(s.settling_time_mean, 0),
                    p2p.map_or(String::new(), |p| format!(", P2P 2h5t success {p:.3}")),
                    if better { "  (best so far)" } else { "" }
                )
            });
        }
        if args.per_quadrant > 0
            && streak >= args.consecutive
            && quadrant_streak.iter().all(|&s| s >= args.per_quadrant)
        {
            stopped_at = Some(ep + 1);
            break;
        }
    }
    bar.finish();
    let wall_s = start.elapsed().as_secs_f64();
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
        args: &'a Args,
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
        evaluations: &'a [(u64, f64, f64, Option<f64>)],
    }
    let run = Run {
        what: "driving controller (n = 1, m = 1), trained by examples/train_driving.rs",
        provenance: &provenance,
        args: &args,
        dqn_config: &config,
        env_config: &env_cfg,
        seed: args.seed,
        episodes: episodes_run,
        early_stop_episode: stopped_at,
        env_steps: agent.num_steps(),
        gradient_steps: agent.num_updates(),
        wall_s,
        weights: "driving.safetensors".into(),
        selection: Selection::of(
            &best,
            format!(
                "best greedy evaluation ({} episodes, seed {}, every {} training episodes)",
                args.eval_episodes, args.eval_seed, args.eval_every
            ),
        ),
        evaluations: &evals,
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
    println!(
        "driving: {} episodes ({}), {} env steps, {:.1} s; early stop at {:?}; wrote {} and figures {:?}",
        episodes_run,
        if stopped_at.is_some() {
            "early stop"
        } else {
            "no early stop"
        },
        agent.num_steps(),
        wall_s,
        stopped_at,
        result.display(),
        files
    );
    Ok(())
}
