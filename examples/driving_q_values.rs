//! What a driving network's Q-values say about the reward it was trained on.
//!
//! ```text
//! cargo run --release --example driving_q_values -- \
//!     --driver crates/shepherd-policy/pretrained/driving.safetensors,../shared/reference/authors-policies/llc_dqn.safetensors
//! ```
//!
//! A DQN trained to convergence predicts, in each state, the discounted return its own greedy
//! policy then collects: max_a Q(s, a) ≈ G(s) = Σ_k γ^k r_{k+1}. So a network's Q-values can be
//! checked against rollouts of its own policy under each reading of the reward, without its
//! training code. For `--states` states (herder and target at rest, each on the validation disc:
//! radius uniform in [0, `--radius`], angle uniform; state i from the stream (`--seed`, i)),
//! each network's max-Q is set beside the mean over `--rollouts` rollouts (stream (`--seed`,
//! 2^40 + i·rollouts + k); the paper's horizon and its termination after N_t steps in the goal,
//! or `--horizon` and `--settle-steps`)
//! of G under the paper's text weights (k1 = 0.5 on |T − H|, k2 = 1 on |T|) and under its
//! equation's (1 on |T − H|, 0.5 on |T|), both along the same trajectory. States are grouped by
//! the target's distance from the goal. Prints one table; `--out FILE.json` writes every state.
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use rand::Rng;
use serde::Serialize;
use shepherd_rl::env::{
    DrivingConfig, DrivingEnv, DrivingReward, driving_observation, episode_rng,
};
use shepherd_rl::mlp::PlainMlp;
use shepherd_rl::sim::{State, Vec2};

#[derive(Parser, Debug)]
#[command(about = "A driving network's max-Q against the discounted return of its own policy")]
struct Args {
    /// Driving networks (6-…-25 safetensors, ours or the authors' naming), comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    driver: Vec<PathBuf>,
    /// States to evaluate.
    #[arg(long, default_value_t = 400)]
    states: u64,
    /// Rollouts per state (the targets' noise makes G random).
    #[arg(long, default_value_t = 8)]
    rollouts: u64,
    /// Seed of the states and rollouts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Radius of the disc the herder and the target start in.
    #[arg(long, default_value_t = 50.0)]
    radius: f64,
    /// Horizon N_h of the rollouts (the paper's 2000).
    #[arg(long, default_value_t = 2000)]
    horizon: u64,
    /// The rollouts end after this many consecutive steps with the target in the goal (the
    /// paper's N_t = 200); more than `--horizon` reads the reward as never ending an episode
    /// early, to ask which termination a network's Q-values near the goal fit.
    #[arg(long, default_value_t = 200)]
    settle_steps: u64,
    /// Discount γ of the returns (the paper's 0.99).
    #[arg(long, default_value_t = 0.99)]
    gamma: f64,
    /// Write every state's values here (JSON).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The first random stream of the rollouts (the states' streams are 0, 1, …).
const ROLLOUT_STREAMS: u64 = 1 << 40;

#[derive(Serialize)]
struct Row {
    driver: String,
    state: u64,
    target_distance: f64,
    herder_distance: f64,
    max_q: f64,
    return_text_weights: f64,
    return_equation_weights: f64,
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    for (name, v) in [("--radius", args.radius), ("--gamma", args.gamma)] {
        if !v.is_finite() || v <= 0.0 {
            anyhow::bail!("{name} must be finite and > 0, got {v}");
        }
    }
    if args.gamma > 1.0 || args.states == 0 || args.rollouts == 0 {
        anyhow::bail!("--gamma must be in (0, 1], --states and --rollouts at least 1");
    }
    // The rollouts' streams 2^40 + i·rollouts + k must count without overflow and stay apart
    // from the states' streams 0..states.
    if args.states > ROLLOUT_STREAMS
        || args
            .states
            .checked_mul(args.rollouts)
            .and_then(|n| n.checked_add(ROLLOUT_STREAMS))
            .is_none()
    {
        anyhow::bail!(
            "--states {} × --rollouts {} is too many to give each its own random stream",
            args.states,
            args.rollouts
        );
    }
    let cfg = DrivingConfig {
        horizon: args.horizon,
        settle_steps: args.settle_steps,
        ..DrivingConfig::default()
    };
    let text = cfg.reward;
    let equation = DrivingReward {
        herder_target_distance: text.target_goal_distance,
        target_goal_distance: text.herder_target_distance,
        ..text
    };
    let rho_g = cfg.model.rho_g;
    // The states: herder first, then target, each at radius U(0, R) and a uniform angle.
    let states: Vec<(Vec2, Vec2)> = (0..args.states)
        .map(|i| {
            let mut rng = episode_rng(args.seed, i);
            let mut draw = || {
                let (r, a) = (
                    rng.random::<f64>() * args.radius,
                    rng.random::<f64>() * std::f64::consts::TAU,
                );
                Vec2::new(r * a.cos(), r * a.sin())
            };
            let h = draw();
            (h, draw())
        })
        .collect();
    let bar = ProgressBar::new(args.driver.len() as u64 * args.states);
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} states {eta}",
    )?);
    let mut rows = Vec::new();
    for path in &args.driver {
        let net = PlainMlp::from_safetensors_file(path)?;
        let mut env = DrivingEnv::new(cfg)?;
        for (i, &(h, t)) in states.iter().enumerate() {
            let i = i as u64;
            let start = State::at_rest(vec![h], vec![t])?;
            let q = net.forward(&driving_observation(h, t, Vec2::zeros()))?;
            let max_q = q.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
            let (mut g_text, mut g_eq) = (0.0, 0.0);
            for k in 0..args.rollouts {
                let stream = ROLLOUT_STREAMS + i * args.rollouts + k;
                let (mut obs, _) = env.reset_to(start.clone(), episode_rng(args.seed, stream))?;
                let mut discount = 1.0;
                loop {
                    let step = env.step(net.argmax(&obs)?)?;
                    let s = env.state();
                    g_text += discount * step.reward;
                    g_eq += discount * equation.reward(s.herders[0], s.targets[0], rho_g);
                    discount *= args.gamma;
                    obs = step.obs;
                    if step.terminated || step.truncated {
                        break;
                    }
                }
            }
            let n = args.rollouts as f64;
            rows.push(Row {
                driver: path.display().to_string(),
                state: i,
                target_distance: t.norm(),
                herder_distance: h.norm(),
                max_q,
                return_text_weights: g_text / n,
                return_equation_weights: g_eq / n,
            });
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    if let Some(out) = &args.out {
        shepherd_rl::dqn::checkpoint::write_atomic(out, &serde_json::to_vec_pretty(&rows)?)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    // The table: means per driver and group of target distances.
    let groups = [
        ("|T| <= rho_G", 0.0, rho_g),
        ("rho_G < |T| <= 25", rho_g, 25.0),
        ("|T| > 25", 25.0, f64::INFINITY),
    ];
    println!(
        "{:<60} {:<18} {:>5} {:>10} {:>10} {:>10} {:>8} {:>8}",
        "driver", "states", "n", "max Q", "G text", "G eq", "err text", "err eq"
    );
    for path in &args.driver {
        let name = path.display().to_string();
        for (label, lo, hi) in groups {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| r.driver == name && r.target_distance > lo && r.target_distance <= hi)
                .collect();
            if sel.is_empty() {
                continue;
            }
            let n = sel.len() as f64;
            let mean = |f: &dyn Fn(&Row) -> f64| sel.iter().map(|r| f(r)).sum::<f64>() / n;
            let q = mean(&|r| r.max_q);
            let (gt, ge) = (
                mean(&|r| r.return_text_weights),
                mean(&|r| r.return_equation_weights),
            );
            // Mean absolute gap per state, relative to the mean |G| of the group.
            let err =
                |g: &dyn Fn(&Row) -> f64| mean(&|r| (r.max_q - g(r)).abs()) / mean(&|r| g(r).abs());
            println!(
                "{:<60} {:<18} {:>5} {:>10.1} {:>10.1} {:>10.1} {:>7.1}% {:>7.1}%",
                name,
                label,
                sel.len(),
                q,
                gt,
                ge,
                100.0 * err(&|r| r.return_text_weights),
                100.0 * err(&|r| r.return_equation_weights)
            );
        }
    }
    Ok(())
}
