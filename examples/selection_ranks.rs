//! How a selection network chooses among its sensed targets, decision by decision: the rank of
//! the chosen target by distance from the goal (0 = farthest) and by distance from the herder
//! (0 = nearest), how often it is nearer to the herder than to its nearest other herder ("own"),
//! how often it is already inside the goal, and how often a herder's choice changes from one
//! step to the next (switches). The diagnostic of docs/REPRODUCTION.md §4.
//!
//! ```text
//! cargo run --release --example selection_ranks -- --episodes 2 --sensing nearest
//! cargo run --release --example selection_ranks -- --selector runs/x/cooperative.safetensors --sensing outside-goal
//! ```
use anyhow::{Context, Result};
use clap::Parser;
use shepherd_rl::env::plain_mlp::PlainMlp;
use shepherd_rl::env::{
    HerderView, MlpDriver, MlpSelector, Scenario, Sensing, ShepherdingEnv, TargetOrder,
    TargetSelector, episode_rng,
};

#[derive(Parser, Debug)]
#[command(about = "Rank statistics of a selection network's choices at large scale")]
struct Args {
    /// Herders.
    #[arg(long, default_value_t = 10)]
    herders: usize,
    /// Targets.
    #[arg(long, default_value_t = 100)]
    targets: usize,
    /// Radius of the initial disc.
    #[arg(long, default_value_t = 60.0)]
    ic_radius: f64,
    /// Episodes (full horizon of 20,000 steps unless they succeed).
    #[arg(long, default_value_t = 2)]
    episodes: u64,
    /// Seed; episode i uses the stream (seed, i) as in validate.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// nearest (the paper's), outside-goal or own-outside-goal.
    #[arg(long, default_value = "nearest")]
    sensing: String,
    /// index (the paper's) or farthest-first.
    #[arg(long, default_value = "index")]
    target_order: String,
    /// A cooperative selection network (n̂ = 2, m̂ = 5), or `local-voronoi` (the heuristic, for
    /// comparison); default: the shipped network.
    #[arg(long)]
    selector: Option<String>,
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    let mut cfg = Scenario::Large10h100t.config();
    cfg.herders = args.herders;
    cfg.targets = args.targets;
    cfg.set_disc_radius(args.ic_radius);
    cfg.sensing = Sensing::parse(&args.sensing)?;
    cfg.target_order = TargetOrder::parse(&args.target_order)?;
    let mut selector: Box<dyn TargetSelector> = match args.selector.as_deref() {
        Some("local-voronoi") => Box::new(shepherd_rl::policy::LocalVoronoi),
        Some(p) => Box::new(MlpSelector::new(
            PlainMlp::from_safetensors_file(p).with_context(|| format!("loading {p}"))?,
            cfg.n_hat,
            cfg.m_hat,
        )?),
        None => Box::new(MlpSelector::new(
            shepherd_rl::policy::pretrained::cooperative_network()?,
            cfg.n_hat,
            cfg.m_hat,
        )?),
    };
    let driver = MlpDriver::new(
        shepherd_rl::policy::pretrained::driving_network()?,
        cfg.model.v_max_h,
    )?;
    let mut env = ShepherdingEnv::new(cfg, driver)?;
    let (mut by_goal, mut by_herder) = (vec![0u64; cfg.m_hat], vec![0u64; cfg.m_hat]);
    let (mut own, mut inside, mut total) = (0u64, 0u64, 0u64);
    let (mut switches, mut held) = (0u64, 0u64);
    for ep in 0..args.episodes {
        env.reset_with(episode_rng(args.seed, ep), None)?;
        let params = *env.params();
        let mut previous: Vec<Option<usize>> = vec![None; cfg.herders];
        while !env.is_done() {
            env.refresh_observations();
            let s = env.state().clone();
            let mut choices = vec![None; cfg.herders];
            for (j, choice) in choices.iter_mut().enumerate() {
                let h = s.herders[j];
                // The nearest other herder (what the observation senses with n̂ = 2).
                let other = (0..cfg.herders)
                    .filter(|&k| k != j)
                    .min_by(|&a, &b| {
                        (s.herders[a] - h)
                            .norm_squared()
                            .total_cmp(&(s.herders[b] - h).norm_squared())
                    })
                    .context("needs two herders")?;
                let visible = env.visible_targets(j).to_vec();
                let obs = env.observations()[j].clone();
                let view = HerderView {
                    herder: j,
                    state: &s,
                    params: &params,
                    obs: &obs,
                    visible_targets: &visible,
                    visible_herders: &[other],
                };
                *choice = selector.select(&view);
                let Some(c) = *choice else { continue };
                let (rc, dc) = (s.targets[c].norm(), (s.targets[c] - h).norm());
                by_goal[visible
                    .iter()
                    .filter(|&&i| s.targets[i].norm() > rc)
                    .count()] += 1;
                by_herder[visible
                    .iter()
                    .filter(|&&i| (s.targets[i] - h).norm() < dc)
                    .count()] += 1;
                own += (dc <= (s.targets[c] - s.herders[other]).norm()) as u64;
                inside += (rc <= params.rho_g) as u64;
                total += 1;
            }
            for (p, c) in previous.iter().zip(&choices) {
                if let (Some(p), Some(c)) = (p, c) {
                    held += 1;
                    switches += (p != c) as u64;
                }
            }
            env.advance(&choices)?;
            previous = choices;
        }
        let info = env.info();
        println!(
            "episode {ep}: steps {}, success {}, CM {:.3}",
            info.step,
            info.settling_time.is_some(),
            info.cm.unwrap_or(f64::NAN)
        );
    }
    let pct = |v: &[u64]| {
        v.iter()
            .map(|&x| format!("{:.1}", 100.0 * x as f64 / total.max(1) as f64))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    println!("{total} choices");
    println!(
        "rank by distance from the goal (0 = farthest), %: {}",
        pct(&by_goal)
    );
    println!(
        "rank by distance from the herder (0 = nearest), %: {}",
        pct(&by_herder)
    );
    println!(
        "own (nearer to the herder than to its nearest other herder): {:.1} %; inside the goal: {:.1} %",
        100.0 * own as f64 / total.max(1) as f64,
        100.0 * inside as f64 / total.max(1) as f64
    );
    println!(
        "switches (choice differs from the same herder's previous step): {:.2} %",
        100.0 * switches as f64 / held.max(1) as f64
    );
    Ok(())
}
