//! Trains a selection network to choose as a local rule does, by DAgger (issue 14; not the
//! paper's method, an option): `shepherd_rl::training::imitation`.
//!
//! ```text
//! cargo run --release --example imitate -- --out runs/imitate-1 --threads 2
//! cargo run --release --example validate -- --scenario 10h100t --sensing own-outside-goal \
//!     --selector runs/imitate-1/imitation.safetensors --episodes 100
//! ```
//!
//! Writes `<out>/round<R>.safetensors` after every round, `<out>/imitation.safetensors` (the
//! last round's network), `<out>/rounds.csv` and `<out>/run.json` (config, provenance, every
//! round's report and the held-out evaluation, wall time); every file atomically.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use shepherd_rl::dqn::checkpoint::write_atomic;
use shepherd_rl::env::{EnvConfig, MlpDriver, Scenario, Sensing, TargetOrder};
use shepherd_rl::mlp::PlainMlp;
use shepherd_rl::training::es::mean_episode_cost;
use shepherd_rl::training::imitation::{
    ImitationConfig, ImitationRound, ImitationScenario, imitate,
};

#[derive(Parser, Debug)]
#[command(about = "DAgger imitation of a local selection rule by a selection network (issue 14)")]
struct Args {
    /// Driving network (default: the shipped one).
    #[arg(long)]
    driver: Option<PathBuf>,
    /// The rule imitated (validate --selector names; the local ones use only what is sensed).
    #[arg(long, default_value = "local-voronoi")]
    teacher: String,
    #[arg(long, default_value_t = 10)]
    herders: usize,
    #[arg(long, default_value_t = 100)]
    targets: usize,
    /// Initial disc radii of the recorded episodes, one scenario each (10h100t's: 60).
    #[arg(long, value_delimiter = ',', default_value = "60")]
    ic_radii: Vec<f64>,
    /// Horizon N_h of the recorded episodes.
    #[arg(long, default_value_t = 20_000)]
    horizon: u64,
    /// Which targets a herder senses (validate --sensing).
    #[arg(long, default_value = "own-outside-goal")]
    sensing: String,
    /// In which order the sensed targets are listed (validate --target-order).
    #[arg(long, default_value = "index")]
    target_order: String,
    /// Also record 2h5t episodes (the paper's sensing) each round, this many.
    #[arg(long, default_value_t = 0)]
    episodes_2h5t: u64,
    /// The 2h5t episodes' teacher, if not --teacher: a selector name, `learned` (the shipped
    /// cooperative network) or a selection network's .safetensors file. With a network the 2h5t
    /// episodes list the sensed targets in the paper's (index) order, the network's own.
    #[arg(long)]
    teacher_2h5t: Option<String>,
    /// Episodes recorded per round and disc radius.
    #[arg(long, default_value_t = 8)]
    episodes_per_round: u64,
    /// Record every this many steps.
    #[arg(long, default_value_t = 10)]
    record_every: u64,
    /// DAgger rounds (round 0: the teacher acts).
    #[arg(long, default_value_t = 4)]
    rounds: u32,
    /// Passes over all data after each round.
    #[arg(long, default_value_t = 4)]
    epochs: u32,
    #[arg(long, default_value_t = 512)]
    batch_size: usize,
    #[arg(long, default_value_t = 1e-3)]
    learning_rate: f64,
    #[arg(long, value_delimiter = ',', default_value = "512,256")]
    hidden: Vec<usize>,
    /// Observations are scaled by this for training (folded into the first layer after).
    #[arg(long, default_value_t = 1.0 / 60.0)]
    input_scale: f32,
    /// Extra passes over all data after the last round, at a tenth of the learning rate.
    #[arg(long, default_value_t = 0)]
    final_epochs: u32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Held-out evaluation after every round: episodes of --herders x --targets from a disc of
    /// --eval-ic-radius, with --sensing and --target-order (0: none).
    #[arg(long, default_value_t = 10)]
    eval_episodes: u64,
    #[arg(long, default_value_t = 1_000_000)]
    eval_seed: u64,
    /// Disc radius of the held-out evaluation (10h100t's: 60).
    #[arg(long, default_value_t = 60.0)]
    eval_ic_radius: f64,
    #[command(flatten)]
    model: shepherd_rl::model_args::ModelArgs,
    #[arg(long)]
    out: PathBuf,
    /// Overwrite a non-empty --out.
    #[arg(long)]
    force: bool,
    /// Also write the last network and its sidecar as `<ship-to>/<name>.safetensors` and
    /// `<ship-to>/<name>.json` (needs the shipped driver, whose sidecar is embedded).
    #[arg(long)]
    ship_to: Option<PathBuf>,
    /// File name for --ship-to.
    #[arg(long, default_value = "large_scale")]
    name: String,
}

#[derive(Serialize, Clone)]
struct Eval {
    round: u32,
    mean_steps: f64,
    success: f64,
}

#[derive(Serialize)]
struct RunJson<'a> {
    what: &'static str,
    provenance: &'a shepherd_rl::provenance::Provenance,
    command: String,
    driver: String,
    config: &'a ImitationConfig,
    rounds: &'a [ImitationRound],
    evals: &'a [Eval],
    eval_config: &'a EnvConfig,
    eval_seed: u64,
    eval_episodes: u64,
    wall_s: f64,
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    if args.ship_to.is_some() && args.driver.is_some() {
        anyhow::bail!(
            "--ship-to needs the shipped driver (its sidecar completes the chain to random initialisation); drop --driver"
        );
    }
    shepherd_rl::cli::prepare_out_dir(&args.out, args.force)?;
    let provenance = shepherd_rl::provenance::Provenance::capture();
    let drv = match &args.driver {
        Some(p) => PlainMlp::from_safetensors_file(p)
            .with_context(|| format!("loading --driver {}", p.display()))?,
        None => shepherd_rl::policy::pretrained::driving_network()?,
    };
    let mut base = Scenario::Large10h100t.config();
    base.model = args.model.apply(base.model)?;
    base.herders = args.herders;
    base.targets = args.targets;
    base.horizon = args.horizon;
    base.sensing = Sensing::parse(&args.sensing)?;
    base.target_order = TargetOrder::parse(&args.target_order)?;
    let mut scenarios: Vec<ImitationScenario> = args
        .ic_radii
        .iter()
        .map(|&r| {
            let mut env = base;
            env.set_disc_radius(r);
            ImitationScenario {
                env,
                episodes_per_round: args.episodes_per_round,
                record_every: args.record_every,
                teacher: None,
            }
        })
        .collect();
    if args.episodes_2h5t > 0 {
        let mut env = Scenario::Cooperative2h5t.config();
        env.model = base.model;
        let network_teacher = args
            .teacher_2h5t
            .as_deref()
            .is_some_and(|t| shepherd_rl::policy::SelectorKind::parse(t).is_err());
        if !network_teacher {
            env.target_order = base.target_order;
        }
        scenarios.push(ImitationScenario {
            env,
            episodes_per_round: args.episodes_2h5t,
            record_every: 2,
            teacher: args.teacher_2h5t.clone(),
        });
    }
    let cfg = ImitationConfig {
        scenarios,
        teacher: args.teacher.clone(),
        rounds: args.rounds,
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        hidden: args.hidden.clone(),
        input_scale: args.input_scale,
        final_epochs: args.final_epochs,
        seed: args.seed,
        threads: args.threads,
    };
    cfg.validate()?;
    let driver = MlpDriver::new(drv, base.model.v_max_h)?;
    let mut eval_env = EnvConfig {
        selection_window: 1,
        ..base
    };
    eval_env.set_disc_radius(args.eval_ic_radius);
    eval_env.validate()?;
    let eval_pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.max(1))
        .build()?;
    let evaluate = |net: &PlainMlp| {
        mean_episode_cost(
            &eval_pool,
            net,
            &eval_env,
            0.0,
            &driver,
            args.eval_seed,
            args.eval_episodes,
        )
    };
    let start = Instant::now();
    let mut rounds: Vec<ImitationRound> = Vec::new();
    let mut evals: Vec<Eval> = Vec::new();
    let mut csv = String::from(
        "round,recorded,total,agreement,loss,train_accuracy,eval_mean_steps,eval_success,wall_s\n",
    );
    let bar = ProgressBar::new(u64::from(args.rounds));
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} rounds ({eta} left) {msg}",
    )?);
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    imitate(&cfg, &driver, |r, net| {
        let bytes = shepherd_rl::training::safetensors_bytes(net)?;
        write_atomic(
            &args.out.join(format!("round{}.safetensors", r.round)),
            &bytes,
        )?;
        write_atomic(&args.out.join("imitation.safetensors"), &bytes)?;
        let (steps, success) = if args.eval_episodes > 0 {
            let (steps, success) = evaluate(net)?;
            evals.push(Eval {
                round: r.round,
                mean_steps: steps,
                success,
            });
            (steps, success)
        } else {
            (f64::NAN, f64::NAN)
        };
        let wall_s = start.elapsed().as_secs_f64();
        csv.push_str(&format!(
            "{},{},{},{},{:.5},{:.4},{:.1},{:.3},{:.1}\n",
            r.round,
            r.recorded,
            r.total,
            r.agreement.map_or(String::new(), |a| format!("{a:.4}")),
            r.loss,
            r.train_accuracy,
            steps,
            success,
            wall_s
        ));
        write_atomic(&args.out.join("rounds.csv"), csv.as_bytes())?;
        rounds.push(r.clone());
        bar.suspend(|| {
            eprintln!(
                "round {}: {} decisions recorded ({} in all), agreement {}, loss {:.4}, train accuracy {:.3}, episode steps {:?}, eval success {success:.2}, mean steps {steps:.0}",
                r.round,
                r.recorded,
                r.total,
                r.agreement.map_or("–".into(), |a| format!("{a:.3}")),
                r.loss,
                r.train_accuracy,
                r.episode_steps
            )
        });
        let run = RunJson {
            what: "DAgger imitation of a local selection rule (examples/imitate.rs; not the paper's method)",
            provenance: &provenance,
            command: command.clone(),
            driver: args
                .driver
                .as_ref()
                .map_or("shipped driving network".into(), |p| {
                    p.display().to_string()
                }),
            config: &cfg,
            rounds: &rounds,
            evals: &evals,
            eval_config: &eval_env,
            eval_seed: args.eval_seed,
            eval_episodes: args.eval_episodes,
            wall_s,
        };
        write_atomic(
            &args.out.join("run.json"),
            serde_json::to_string_pretty(&run)?.as_bytes(),
        )?;
        bar.inc(1);
        Ok(true)
    })?;
    bar.finish();
    if let Some(dir) = &args.ship_to {
        let net = PlainMlp::from_safetensors_file(args.out.join("imitation.safetensors"))?;
        let driving: serde_json::Value = serde_json::from_str(
            shepherd_rl::policy::pretrained::sidecar("driving")
                .context("the shipped driving network has no sidecar")?,
        )?;
        // A network teacher's chain belongs to this network's: embed its sidecar too.
        let teacher_sidecar: Option<serde_json::Value> = match args.teacher_2h5t.as_deref() {
            Some(t) if shepherd_rl::policy::SelectorKind::parse(t).is_err() => {
                let text = if t == "learned" {
                    shepherd_rl::policy::pretrained::sidecar("cooperative")
                        .context("the shipped cooperative network has no sidecar")?
                        .to_string()
                } else {
                    let side = PathBuf::from(t).with_extension("json");
                    std::fs::read_to_string(&side).with_context(|| {
                        format!(
                            "--ship-to with the network teacher {t} needs its sidecar {}",
                            side.display()
                        )
                    })?
                };
                Some(serde_json::from_str(&text)?)
            }
            _ => None,
        };
        let what = match &args.teacher_2h5t {
            Some(t) => format!(
                "DAgger imitation by one selection network of the {} rule at {} x {} and of `{t}` on 2h5t episodes (examples/imitate.rs; not the paper's method: an option)",
                args.teacher, args.herders, args.targets
            ),
            None => "DAgger imitation of the local Voronoi rule by a selection network (examples/imitate.rs; not the paper's method: an option for large scale)".to_string(),
        };
        let mut sidecars = serde_json::json!({ "driving.json": driving });
        if let Some(t) = teacher_sidecar {
            sidecars["teacher_2h5t.json"] = t;
        }
        let sidecar = serde_json::json!({
            "what": what,
            "provenance": &provenance,
            "shape": net.shape(),
            "inputs": format!("the paper's cooperative observation (5 sensed targets, own position, nearest other herder; absolute coordinates, goal at the origin), sensed with --sensing {} --target-order {}", args.sensing, args.target_order),
            "seed": args.seed,
            "episodes": cfg.scenarios.iter().map(|s| s.episodes_per_round * rounds.len() as u64).sum::<u64>(),
            "config": &cfg,
            "rounds": &rounds,
            "evals": &evals,
            "eval_config": &eval_env,
            "eval_seed": args.eval_seed,
            "wall_s": start.elapsed().as_secs_f64(),
            "initialisation": format!("PlainMlp::seeded_uniform({:?}, {})", cfg.shape(), cfg.seed),
            "sidecars": sidecars,
        });
        std::fs::create_dir_all(dir)?;
        write_atomic(
            &dir.join(format!("{}.safetensors", args.name)),
            &shepherd_rl::training::safetensors_bytes(&net)?,
        )?;
        write_atomic(
            &dir.join(format!("{}.json", args.name)),
            serde_json::to_string_pretty(&sidecar)?.as_bytes(),
        )?;
        eprintln!(
            "shipped -> {}",
            dir.join(format!("{}.safetensors", args.name)).display()
        );
    }
    eprintln!(
        "done in {:.0} s -> {}",
        start.elapsed().as_secs_f64(),
        args.out.join("imitation.safetensors").display()
    );
    Ok(())
}
