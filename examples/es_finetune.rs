//! Fine-tune a selection network's last layer by evolution strategies on the steps to settle
//! (issue 14; not the paper's method: an option, reported beside the DQN fine-tunes).
//!
//! ```text
//! cargo run --release --example es_finetune -- --herders 10 --targets 100 --ic-radius 30 \
//!     --population 8 --episodes-per-member 2 --iterations 40 --threads 2 --out runs/es-1
//! ```
//!
//! Each iteration scores the current network and `2·population` antithetic perturbations of its
//! last `--layers` layers on the same `--episodes-per-member` episodes (validation episodes
//! `t·E..(t+1)·E` of `--seed`, with `--sensing`, `--target-order` and the `--switch-margin` rule), then takes one
//! Adam step along the centred-rank ES gradient (`shepherd_rl::training::es`). Every
//! `--eval-every` iterations the network is validated on `--eval-episodes` held-out episodes of
//! `--eval-seed` (optionally another disc, `--eval-ic-radius`) and written to
//! `<out>/es-it<N>.safetensors`; the best evaluation so far is also `<out>/best.safetensors`.
//! `<out>/es.csv` has one row per iteration, `<out>/evals.csv` one per evaluation and
//! `<out>/run.json` (rewritten atomically after every evaluation) the command, commit, config,
//! evaluations and wall time. Not resumable: continue with `--init <out>/es-it<N>.safetensors`
//! (Adam's moments restart).

use std::fs;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use shepherd_rl::dqn::checkpoint::write_atomic;
use shepherd_rl::env::{EnvConfig, MlpDriver, Scenario, Sensing, TargetOrder};
use shepherd_rl::mlp::PlainMlp;
use shepherd_rl::training::es::{EsConfig, EsIteration, es_finetune, mean_episode_cost};

#[derive(Parser, Debug)]
#[command(about = "Evolution-strategies fine-tune of a selection network (issue 14)")]
struct Args {
    /// Selection network to start from (default: the shipped cooperative network).
    #[arg(long)]
    init: Option<PathBuf>,
    /// Driving network (default: the shipped one).
    #[arg(long)]
    driver: Option<PathBuf>,
    #[arg(long, default_value_t = 10)]
    herders: usize,
    #[arg(long, default_value_t = 100)]
    targets: usize,
    /// Radius of the initial disc of herders and targets (10h100t's protocol: 60).
    #[arg(long, default_value_t = 30.0)]
    ic_radius: f64,
    /// Horizon N_h of every episode.
    #[arg(long, default_value_t = 20_000)]
    horizon: u64,
    /// Which targets a herder senses (validate --sensing).
    #[arg(long, default_value = "own-outside-goal")]
    sensing: String,
    /// In which order the sensed targets are listed (validate --target-order; `farthest-first`
    /// for the shipped `large_scale` network).
    #[arg(long, default_value = "index")]
    target_order: String,
    /// Switching margin of the selector (validate --switch-margin).
    #[arg(long, default_value_t = 0.9)]
    switch_margin: f32,
    /// Antithetic pairs per iteration.
    #[arg(long, default_value_t = 8)]
    population: usize,
    /// Perturbation standard deviation (weight units).
    #[arg(long, default_value_t = 0.02)]
    noise_std: f64,
    /// Adam step size.
    #[arg(long, default_value_t = 2e-3)]
    learning_rate: f64,
    #[arg(long, default_value_t = 2)]
    episodes_per_member: u64,
    #[arg(long, default_value_t = 40)]
    iterations: u64,
    /// How many of the last layers are tuned.
    #[arg(long, default_value_t = 1)]
    layers: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 1)]
    threads: usize,
    #[arg(long, default_value_t = 5)]
    eval_every: u64,
    #[arg(long, default_value_t = 10)]
    eval_episodes: u64,
    #[arg(long, default_value_t = 1_000_000)]
    eval_seed: u64,
    /// Disc radius of the evaluation episodes (default: --ic-radius).
    #[arg(long)]
    eval_ic_radius: Option<f64>,
    #[command(flatten)]
    model: shepherd_rl::model_args::ModelArgs,
    #[arg(long)]
    out: PathBuf,
    /// Overwrite a non-empty --out.
    #[arg(long)]
    force: bool,
}

#[derive(Serialize, Clone)]
struct Eval {
    iteration: u64,
    file: String,
    mean_steps: f64,
    success: f64,
    wall_s: f64,
}

#[derive(Serialize)]
struct RunJson<'a> {
    what: &'static str,
    provenance: &'a shepherd_rl::provenance::Provenance,
    init: String,
    driver: String,
    config: &'a EsConfig,
    eval_config: &'a EnvConfig,
    eval_seed: u64,
    eval_episodes: u64,
    evals: &'a [Eval],
    best: Option<&'a Eval>,
    wall_s: f64,
}

/// The best evaluation: highest success, then fewest steps; the earliest among equals.
fn best_eval(evals: &[Eval]) -> Option<&Eval> {
    evals
        .iter()
        .fold(None, |best: Option<&Eval>, e| match best {
            Some(b) if (e.success, -e.mean_steps) <= (b.success, -b.mean_steps) => Some(b),
            _ => Some(e),
        })
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    shepherd_rl::cli::prepare_out_dir(&args.out, args.force)?;
    let provenance = shepherd_rl::provenance::Provenance::capture();
    let init = match &args.init {
        Some(p) => PlainMlp::from_safetensors_file(p)
            .with_context(|| format!("loading --init {}", p.display()))?,
        None => shepherd_rl::policy::pretrained::cooperative_network()?,
    };
    let drv = match &args.driver {
        Some(p) => PlainMlp::from_safetensors_file(p)
            .with_context(|| format!("loading --driver {}", p.display()))?,
        None => shepherd_rl::policy::pretrained::driving_network()?,
    };
    let (inputs, m_hat) = (init.input_dim(), init.output_dim());
    if !inputs.is_multiple_of(2) || inputs / 2 <= m_hat {
        bail!(
            "--init is not a selection network (shape {:?})",
            init.shape()
        );
    }
    let mut env = Scenario::Large10h100t.config();
    env.model = args.model.apply(env.model)?;
    env.herders = args.herders;
    env.targets = args.targets;
    env.m_hat = m_hat;
    env.n_hat = inputs / 2 - m_hat;
    env.horizon = args.horizon;
    env.sensing = Sensing::parse(&args.sensing)?;
    env.target_order = TargetOrder::parse(&args.target_order)?;
    env.set_disc_radius(args.ic_radius);
    let mut eval_env = EnvConfig {
        selection_window: 1,
        ..env
    };
    eval_env.set_disc_radius(args.eval_ic_radius.unwrap_or(args.ic_radius));
    eval_env.validate()?;
    let driver = MlpDriver::new(drv, env.model.v_max_h)?;
    let cfg = EsConfig {
        env,
        switch_margin: args.switch_margin,
        population: args.population,
        noise_std: args.noise_std,
        learning_rate: args.learning_rate,
        episodes_per_member: args.episodes_per_member,
        iterations: args.iterations,
        layers: args.layers,
        seed: args.seed,
        threads: args.threads,
    };
    cfg.validate()?;
    let start = Instant::now();
    let mut csv = fs::File::create(args.out.join("es.csv"))?;
    writeln!(
        csv,
        "iteration,center_cost,center_success,population_cost,best_cost,wall_s"
    )?;
    let mut evals_csv = fs::File::create(args.out.join("evals.csv"))?;
    writeln!(evals_csv, "iteration,mean_steps,success,wall_s")?;
    let mut evals: Vec<Eval> = Vec::new();
    let eval_pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()?;
    let evaluate = |net: &PlainMlp| {
        mean_episode_cost(
            &eval_pool,
            net,
            &eval_env,
            args.switch_margin,
            &driver,
            args.eval_seed,
            args.eval_episodes,
        )
    };
    let names = |it: u64| format!("es-it{it}.safetensors");
    let mut record = |it: u64, net: &PlainMlp, evals: &mut Vec<Eval>| -> Result<()> {
        let (steps, success) = evaluate(net)?;
        let wall_s = start.elapsed().as_secs_f64();
        let bytes = shepherd_rl::training::safetensors_bytes(net)?;
        write_atomic(&args.out.join(names(it)), &bytes)?;
        evals.push(Eval {
            iteration: it,
            file: names(it),
            mean_steps: steps,
            success,
            wall_s,
        });
        writeln!(evals_csv, "{it},{steps:.1},{success:.3},{wall_s:.1}")?;
        eprintln!(
            "eval after {it} iterations: success {success:.2}, mean steps to settle {steps:.0}"
        );
        let best = best_eval(evals);
        if best.is_some_and(|b| b.iteration == it) {
            write_atomic(&args.out.join("best.safetensors"), &bytes)?;
        }
        let run = RunJson {
            what: "evolution-strategies fine-tune (examples/es_finetune.rs; not the paper's method)",
            provenance: &provenance,
            init: args
                .init
                .as_ref()
                .map_or("shipped cooperative network".into(), |p| {
                    p.display().to_string()
                }),
            driver: args
                .driver
                .as_ref()
                .map_or("shipped driving network".into(), |p| {
                    p.display().to_string()
                }),
            config: &cfg,
            eval_config: &eval_env,
            eval_seed: args.eval_seed,
            eval_episodes: args.eval_episodes,
            evals,
            best,
            wall_s,
        };
        write_atomic(
            &args.out.join("run.json"),
            serde_json::to_string_pretty(&run)?.as_bytes(),
        )?;
        Ok(())
    };
    record(0, &init, &mut evals)?;
    let bar = ProgressBar::new(args.iterations);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} iterations ({eta} left) {msg}",
    )?);
    es_finetune(&cfg, &init, &driver, |r: &EsIteration, net| {
        let wall = start.elapsed().as_secs_f64();
        writeln!(
            csv,
            "{},{:.1},{:.3},{:.1},{:.1},{:.1}",
            r.iteration, r.center_cost, r.center_success, r.population_cost, r.best_cost, wall
        )?;
        bar.inc(1);
        bar.set_message(format!("center {:.0}", r.center_cost));
        let done = r.iteration + 1;
        if args.eval_every > 0 && done.is_multiple_of(args.eval_every) {
            bar.suspend(|| record(done, net, &mut evals))?;
        }
        Ok(true)
    })?;
    bar.finish_and_clear();
    Ok(())
}
