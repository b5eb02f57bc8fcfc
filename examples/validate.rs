//! Validate a two-layer policy (driver + selector) on one of the paper's scenarios.
//!
//! ```text
//! cargo run --release --example validate -- --scenario 1h1t --driver path/to/llc_dqn.safetensors --episodes 1000 --seed 0 --json out.json
//! cargo run --release --example validate -- --scenario 2h5t --selector p2p --driver heuristic
//! ```
//!
//! - `--scenario 1h1t|1h5t|2h5t|10h100t` sets n, m, N_h, N_t, n̂, m̂ and the boundary as in the paper;
//!   `--herders N --targets M` override the sizes (m̂ and n̂ are kept, capped by m and n).
//! - `--driver learned|heuristic|<file.safetensors>`: the shipped driving network, the local
//!   driving rule, or a 6→…→25 network in the authors' conventions.
//! - `--selector learned|independent|first|p2p|farthest|closest|voronoi|random|<file.safetensors>`:
//!   `learned` is the shipped selection network for the scenario (cooperative n̂ = 2 when n ≥ 2),
//!   `independent` runs the shipped 1h5t network on every herder, `first` always chases the first
//!   sensed target (the default for 1h1t); a file's n̂ is read from its shape (2(n̂ + m̂) inputs, m̂ outputs).
//! - `--episodes N` (1000), `--seed S`, `--robust`, `--nw N` (1), `--horizon N_h`, `--ic radius|area`,
//!   `--threads N`.
//! - `--json PATH`, `--csv PATH` (one row per episode, with its target switches: how often the
//!   herders changed target, the chattering of `n_w = 1`), `--failures PATH` (the failed episodes' trajectories),
//!   `--outside-csv PATH` (targets outside the goal every 100 steps, per episode); a progress bar on stderr and a one-line summary on stdout.
//! - `--require-success X`, `--require-tau MIN,MAX` and `--require-cm X` turn the run into a check (exit code 3 if missed).
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use shepherd_rl::dqn::checkpoint::write_atomic;
use shepherd_rl::env::plain_mlp::PlainMlp;
use shepherd_rl::env::{
    DrivingController, FirstVisible, HysteresisSelector, MlpDriver, MlpSelector, Scenario, Sensing,
    Sticky, TargetOrder, TargetSelector, ValidationConfig, validate,
};
use shepherd_rl::model_args::ModelArgs;
use shepherd_rl::policy::{LocalDrivingRule, SelectorKind};
use shepherd_rl::sim::{InitialCondition, RadiusLaw};

#[derive(Parser, Debug)]
#[command(about = "Validate a driver + selector on a shepherding scenario")]
struct Args {
    /// 1h1t, 1h5t, 2h5t or 10h100t.
    #[arg(long, default_value = "1h1t")]
    scenario: String,
    /// Override the number of herders.
    #[arg(long)]
    herders: Option<usize>,
    /// Override the number of targets.
    #[arg(long)]
    targets: Option<usize>,
    /// learned, heuristic, or a .safetensors file.
    #[arg(long, default_value = "learned")]
    driver: String,
    /// learned, independent, large-scale (the network trained by imitation for large flocks; not
    /// the paper's), multiscale (trained by imitation for both scales; not the paper's: pass
    /// --sensing own-outside-goal --target-order farthest-first at 10 x 100, the paper's sensing
    /// and order at 2h5t), first, p2p, farthest, closest, voronoi, random, local-farthest,
    /// local-voronoi, or a .safetensors file (default: first for 1h1t, learned otherwise).
    #[arg(long)]
    selector: Option<String>,
    /// Episodes.
    #[arg(long, default_value_t = 1000)]
    episodes: u64,
    /// Seed; episode i uses the stream (seed, i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Per-episode parameter perturbation (V_max,T, σ, c, λ ~ N(μ, (0.1μ)²)).
    #[arg(long, default_value_t = false)]
    robust: bool,
    /// Selection window n_w.
    #[arg(long, default_value_t = 1)]
    nw: u64,
    /// Override the horizon N_h (default: the scenario's).
    #[arg(long)]
    horizon: Option<u64>,
    /// Radius of the initial disc of herders and targets (default: the scenario's; 10h100t: 60).
    #[arg(long)]
    ic_radius: Option<f64>,
    /// Initial positions: radius (r ~ U(0, L/2)) or area (area-uniform disc).
    #[arg(long, default_value = "radius")]
    ic: String,
    /// Which targets each herder senses: nearest (the paper's m̂ nearest), outside-goal (the m̂
    /// nearest outside the goal region, topped up from inside), own-outside-goal or
    /// own-farthest-outside-goal (not in the paper). Default: nearest; with `--selector
    /// large-scale`, own-outside-goal (what that network was trained with).
    #[arg(long)]
    sensing: Option<String>,
    /// Keep each herder's target while it is still sensed and outside the goal, re-selecting
    /// only then (a commitment rule; not in the paper, which re-selects every n_w steps).
    #[arg(long, default_value_t = false)]
    sticky: bool,
    /// Learned selectors only: keep the last target while its Q-value is within this fraction
    /// (0–1) of the sensed Q-values' spread from the best (HysteresisSelector; not in the paper).
    #[arg(long)]
    switch_margin: Option<f64>,
    /// Order of the sensed targets in the observation: index (the paper's) or farthest-first
    /// (descending distance from the goal; not in the paper; for networks trained with it).
    /// Default: index; with `--selector large-scale`, farthest-first.
    #[arg(long)]
    target_order: Option<String>,
    /// Simulator engine: exact (the reference trajectories), fast (the vectorised logistic
    /// kernel with the crate's own exp) or batch (the structure-of-arrays engine with its own
    /// normal sampler: other random numbers); fast and batch are not bit-identical, see
    /// shepherd_sim::Engine.
    #[arg(long, default_value = "exact")]
    engine: String,
    /// Episodes in flight per thread when the selector and driver are both networks (and no
    /// --sticky/--switch-margin): they run in lockstep, one batched forward per network per step,
    /// with the same results as one at a time (`shepherd_env::validate_lockstep`); 0 runs them
    /// one at a time.
    #[arg(long, default_value_t = shepherd_rl::env::lockstep::DEFAULT_LANES)]
    lanes: usize,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Write the summary as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write one row per episode as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the failed episodes' trajectories (every 100 steps, and the last state) as JSON here.
    #[arg(long)]
    failures: Option<PathBuf>,
    /// Write, for every episode, the number of targets outside the goal and their mean distance
    /// beyond it every 100 steps (and at the last state) as CSV here: where an episode's time
    /// goes (the bulk or the last stragglers).
    #[arg(long)]
    outside_csv: Option<PathBuf>,
    /// Fail (exit 3) if the success rate is below this.
    #[arg(long)]
    require_success: Option<f64>,
    /// Fail (exit 3) if the mean settling time is outside MIN,MAX.
    #[arg(long, value_delimiter = ',')]
    require_tau: Option<Vec<f64>>,
    /// Fail (exit 3) if the cooperative metric CM is below this (or undefined: one herder).
    #[arg(long)]
    require_cm: Option<f64>,
    /// The model's parameters (default: the paper's Table).
    #[command(flatten)]
    model: ModelArgs,
}

#[derive(Serialize)]
struct Summary {
    scenario: String,
    driver: String,
    selector: String,
    herders: usize,
    targets: usize,
    n_hat: usize,
    m_hat: usize,
    horizon: u64,
    nw: u64,
    ic: String,
    ic_radius: Option<f64>,
    sensing: String,
    target_order: String,
    sticky: bool,
    switch_margin: Option<f64>,
    engine: String,
    /// The nominal model (the paper's unless --sigma, --lambda, … were given).
    model: shepherd_rl::sim::ModelParams,
    robust: bool,
    episodes: u64,
    seed: u64,
    success_rate: f64,
    settling_time_mean: f64,
    settling_time_std: f64,
    cm: Option<f64>,
    mean_steps: f64,
    /// Target switches per 1000 herder-steps over all episodes (`EpisodeRecord::target_switches`
    /// summed, over herders × steps summed): how much the herders chatter.
    switches_per_1000_herder_steps: f64,
    wall_s: f64,
    command: String,
    commit: String,
}

#[derive(Clone)]
enum Driver {
    Net(MlpDriver),
    Rule(LocalDrivingRule),
}

#[derive(Clone)]
enum Selector {
    Net(MlpSelector),
    First,
    Heuristic(SelectorKind),
}

fn load_net(path: &str) -> Result<PlainMlp> {
    PlainMlp::from_safetensors_file(path).with_context(|| format!("loading network '{path}'"))
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    if let Some(r) = &args.require_tau
        && r.len() != 2
    {
        bail!("--require-tau takes MIN,MAX (two numbers), got {r:?}");
    }
    // Output paths are checked before the run, not after it.
    for p in [&args.json, &args.csv, &args.failures, &args.outside_csv]
        .into_iter()
        .flatten()
    {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty())
            && !dir.is_dir()
        {
            bail!(
                "cannot write {}: directory {} does not exist",
                p.display(),
                dir.display()
            );
        }
    }
    let scenario = Scenario::parse(&args.scenario)?;
    let mut cfg = scenario.config();
    cfg.model = args.model.apply(cfg.model)?;
    if let Some(n) = args.herders {
        cfg.herders = n;
        cfg.n_hat = cfg.n_hat.min(n.max(1));
    }
    if let Some(m) = args.targets {
        cfg.targets = m;
        cfg.m_hat = cfg.m_hat.min(m.max(1));
    }
    cfg.selection_window = args.nw;
    // The large-scale network runs with the sensing and order it was trained with, unless told.
    let large = args.selector.as_deref() == Some("large-scale");
    let (sensing, order) = if large {
        ("own-outside-goal", "farthest-first")
    } else {
        ("nearest", "index")
    };
    cfg.sensing = Sensing::parse(args.sensing.as_deref().unwrap_or(sensing))?;
    cfg.target_order = TargetOrder::parse(args.target_order.as_deref().unwrap_or(order))?;
    if let Some(h) = args.horizon {
        cfg.horizon = h;
    }
    let law = match args.ic.as_str() {
        "radius" => RadiusLaw::RadiusUniform,
        "area" => RadiusLaw::AreaUniform,
        other => bail!("unknown --ic '{other}' (radius or area)"),
    };
    for ic in [&mut cfg.herder_ic, &mut cfg.target_ic] {
        if let InitialCondition::Disc { law: l, .. } = ic {
            *l = law;
        }
    }
    if let Some(radius) = args.ic_radius {
        cfg.set_disc_radius(radius);
    }
    let v_max_h = cfg.model.v_max_h;
    let driver = match args.driver.as_str() {
        "heuristic" => Driver::Rule(LocalDrivingRule::for_lambda(5.0, cfg.model.lambda)?),
        "learned" => Driver::Net(MlpDriver::new(
            shepherd_rl::policy::pretrained::driving_network()?,
            v_max_h,
        )?),
        path => Driver::Net(MlpDriver::new(load_net(path)?, v_max_h)?),
    };
    let selector_name = args.selector.clone().unwrap_or_else(|| {
        if scenario == Scenario::Driving1h1t {
            "first"
        } else {
            "learned"
        }
        .to_string()
    });
    let net_selector = |mlp: PlainMlp, cfg: &mut shepherd_rl::env::EnvConfig| -> Result<Selector> {
        let m_hat = mlp.output_dim();
        let inputs = mlp.input_dim();
        if !inputs.is_multiple_of(2) || inputs / 2 <= m_hat {
            bail!(
                "a selection network needs 2(n̂ + m̂) inputs and m̂ outputs; got shape {:?}",
                mlp.shape()
            );
        }
        let n_hat = inputs / 2 - m_hat;
        if m_hat > cfg.targets || n_hat > cfg.herders {
            bail!(
                "the selection network senses m̂ = {m_hat} targets and n̂ = {n_hat} herders, but the scenario has m = {} and n = {}",
                cfg.targets,
                cfg.herders
            );
        }
        cfg.m_hat = m_hat;
        cfg.n_hat = n_hat;
        Ok(Selector::Net(MlpSelector::new(mlp, n_hat, m_hat)?))
    };
    let selector = match selector_name.as_str() {
        "first" => Selector::First,
        "learned" => {
            let net = if cfg.herders >= 2 {
                shepherd_rl::policy::pretrained::cooperative_network()?
            } else {
                shepherd_rl::policy::pretrained::selection_network()?
            };
            net_selector(net, &mut cfg)?
        }
        "large-scale" => net_selector(
            shepherd_rl::policy::pretrained::large_scale_network()?,
            &mut cfg,
        )?,
        "multiscale" => net_selector(
            shepherd_rl::policy::pretrained::multiscale_network()?,
            &mut cfg,
        )?,
        "independent" => net_selector(
            shepherd_rl::policy::pretrained::selection_network()?,
            &mut cfg,
        )?,
        name if name.ends_with(".safetensors") || std::path::Path::new(name).exists() => {
            net_selector(load_net(name)?, &mut cfg)?
        }
        name => Selector::Heuristic(SelectorKind::parse(name)?),
    };
    // Trajectories are kept (every 100 steps) for --failures and --outside-csv.
    let capture = args.failures.is_some() || args.outside_csv.is_some();
    let vcfg = ValidationConfig {
        episodes: args.episodes,
        seed: args.seed,
        robust: args.robust.then_some(0.1),
        threads: args.threads,
        capture_every: capture.then_some(100),
        capture_episodes: if capture { args.episodes } else { 0 },
        engine: shepherd_rl::cli::parse_engine(&args.engine)?,
        lanes: args.lanes,
    };
    let bar = ProgressBar::new(args.episodes);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({eta} left)",
    )?);
    if args.switch_margin.is_some() && args.sticky {
        bail!("--switch-margin and --sticky are two commitment rules; choose one");
    }
    let hysteresis = match (&selector, args.switch_margin) {
        (Selector::Net(n), Some(margin)) => {
            let (n_hat, m_hat) = n.sizes();
            Some(HysteresisSelector::new(
                n.network().clone(),
                n_hat,
                m_hat,
                margin,
            )?)
        }
        (_, Some(_)) => bail!("--switch-margin needs a learned selector (a network)"),
        _ => None,
    };
    let seed = args.seed;
    let sticky = args.sticky;
    let make = |i: u64| -> (Box<dyn TargetSelector>, Box<dyn DrivingController>) {
        let s: Box<dyn TargetSelector> = match (&selector, &hysteresis) {
            (_, Some(h)) => Box::new(h.clone()),
            (Selector::Net(n), None) => Box::new(n.clone()),
            (Selector::First, None) => Box::new(FirstVisible),
            (Selector::Heuristic(k), None) => k.build(seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        };
        let s: Box<dyn TargetSelector> = if sticky { Box::new(Sticky::new(s)) } else { s };
        let d: Box<dyn DrivingController> = match &driver {
            Driver::Net(n) => Box::new(n.clone()),
            Driver::Rule(r) => Box::new(*r),
        };
        (s, d)
    };
    // A plain learned pair runs in lockstep (`--lanes`), everything else one episode at a time.
    let summary = validate(&cfg, &vcfg, make, || bar.inc(1))?;
    bar.finish_and_clear();
    let provenance = shepherd_rl::provenance::Provenance::capture();
    let out = Summary {
        scenario: scenario.name().into(),
        driver: args.driver.clone(),
        selector: selector_name.clone(),
        herders: cfg.herders,
        targets: cfg.targets,
        n_hat: cfg.n_hat,
        m_hat: cfg.m_hat,
        horizon: cfg.horizon,
        nw: cfg.selection_window,
        ic: args.ic.clone(),
        ic_radius: args.ic_radius,
        sensing: cfg.sensing.name().into(),
        target_order: cfg.target_order.name().into(),
        sticky: args.sticky,
        switch_margin: args.switch_margin,
        engine: args.engine.clone(),
        model: cfg.model,
        robust: args.robust,
        episodes: summary.episodes,
        seed: args.seed,
        success_rate: summary.success_rate,
        settling_time_mean: summary.settling_time_mean,
        settling_time_std: summary.settling_time_std,
        cm: summary.cm,
        mean_steps: summary.mean_steps,
        switches_per_1000_herder_steps: {
            let switches: u64 = summary.records.iter().map(|r| r.target_switches).sum();
            let steps: u64 = summary.records.iter().map(|r| r.steps).sum();
            1000.0 * switches as f64 / (steps as f64 * cfg.herders as f64)
        },
        wall_s: summary.wall_s,
        command: provenance.command,
        commit: provenance.commit,
    };
    if let Some(p) = &args.json {
        write_atomic(p, serde_json::to_string_pretty(&out)?.as_bytes())
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.csv {
        let mut s = String::from("episode,success,settling_time,cm,steps,target_switches\n");
        for r in &summary.records {
            s += &format!(
                "{},{},{},{},{},{}\n",
                r.episode,
                r.success as u8,
                r.settling_time.map_or(String::new(), |t| t.to_string()),
                r.cm.map_or(String::new(), |c| format!("{c:.4}")),
                r.steps,
                r.target_switches
            );
        }
        write_atomic(p, s.as_bytes()).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.outside_csv {
        let rho_g = cfg.model.rho_g;
        let mut s = String::from("episode,step,outside,mean_excess\n");
        for r in &summary.records {
            let Some(t) = &r.trajectory else { continue };
            for (step, targets) in t.steps.iter().zip(&t.targets) {
                let excess: Vec<f64> = targets
                    .iter()
                    .map(|p| p[0].hypot(p[1]) - rho_g)
                    .filter(|&e| e > 0.0)
                    .collect();
                let mean = if excess.is_empty() {
                    0.0
                } else {
                    excess.iter().sum::<f64>() / excess.len() as f64
                };
                s.push_str(&format!(
                    "{},{step},{},{mean:.3}\n",
                    r.episode,
                    excess.len()
                ));
            }
        }
        write_atomic(p, s.as_bytes()).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.failures {
        let failures: Vec<_> = summary.records.iter().filter(|r| !r.success).collect();
        write_atomic(p, serde_json::to_string(&failures)?.as_bytes())
            .with_context(|| format!("writing {}", p.display()))?;
    }
    // The result files first: a reader that closes stdout early (SIGPIPE) cannot cost them.
    println!(
        "{}{}{} driver={} selector={}{} n={} m={} episodes={} seed={}: success {:.1} %, tau* {} ± {}, CM {}, {:.1} s",
        out.scenario,
        if args.robust { " robust" } else { "" },
        // The model flags given (e.g. " lambda=1.5"), so that a log of several runs says which is which.
        args.model
            .to_flags()
            .chunks(2)
            .map(|kv| format!(" {}={}", kv[0].trim_start_matches('-'), kv[1]))
            .collect::<String>(),
        out.driver,
        out.selector,
        if args.engine == "exact" {
            String::new()
        } else {
            format!(" engine={}", args.engine)
        },
        out.herders,
        out.targets,
        out.episodes,
        out.seed,
        100.0 * out.success_rate,
        shepherd_rl::cli::num(out.settling_time_mean, 0),
        shepherd_rl::cli::num(out.settling_time_std, 0),
        out.cm.map_or("–".into(), |c| format!("{c:.3}")),
        out.wall_s
    );
    let mut failed = Vec::new();
    if let Some(min) = args.require_success
        && (out.success_rate.is_nan() || out.success_rate < min)
    {
        failed.push(format!(
            "success rate {:.4} < required {min}",
            out.success_rate
        ));
    }
    if let Some(r) = &args.require_tau
        && !(r[0]..=r[1]).contains(&out.settling_time_mean)
    {
        failed.push(format!(
            "mean tau* {:.1} outside [{}, {}]",
            out.settling_time_mean, r[0], r[1]
        ));
    }
    if let Some(min) = args.require_cm
        && out.cm.is_none_or(|c| c.is_nan() || c < min)
    {
        failed.push(format!("CM {:?} < required {min}", out.cm));
    }
    if !failed.is_empty() {
        eprintln!("check failed: {}", failed.join("; "));
        std::process::exit(3);
    }
    Ok(())
}
