//! Train every shipped network from random initialisation with one command, then validate them.
//!
//! ```text
//! cargo run --release --example train_all -- --out runs/all
//! cargo run --release --example train_all -- --resume runs/all     # after a kill or Ctrl-C
//! ```
//!
//! A resumed run follows the plan it started with (`<out>/recipe.json`: every stage's command
//! line), so `--resume` takes neither `--recipe`, `--selection-driver`, `--driving-polish`,
//! the `--paper-*` options, `--seed` nor `--quick`.
//! `--seed K` adds K to every trainer's seed (`recipe::shift_training_seeds`): the same recipe
//! from another random initialisation, validated on the same Table seeds.
//!
//! The recipe is `shepherd_rl::training::recipe::shipped` (docs/REPRODUCTION.md §3): driving
//! stage 1, a wide-domain stage 2, a refinement, two means of its checkpoints and the one with
//! fewer 1h1t failures (`select_driver`); the 1h5t selection network; a cooperative base run, a
//! shaped fine-tune, two fine-tunes with that driver and the
//! mean of 33 of their checkpoints. Independent stages run side by side (`--jobs`, default 2),
//! each into `<out>/<stage>/`, resumable from its own checkpoints. The three networks are
//! validated like the Table (1h1t, 1h5t, 2h5t and 2h5t robustness on seeds `--table-seeds`,
//! `--table-episodes` each), one stage per row and seed that starts as soon as its networks
//! exist (`shepherd_rl::training::table`), and `<out>/report.json` lists every stage's
//! command, seed, wall time, start and end (`started_s`, `finished_s`: the timeline) and
//! selected checkpoint beside the Table. `--quick` runs every
//! stage for a few short episodes (CI: it checks the plumbing, not the networks).
//! The selection network and the first two cooperative stages train under the final driver
//! (`--selection-driver chosen`, the default since session 23: from scratch it meets every
//! Table goal); `--selection-driver stage2` trains them under driving stage 2's network, as
//! the shipped networks were made.
//!
//! `--recipe fast` is the shipped recipe with a shorter selection stage (10,000 episodes
//! instead of 15,000) and two shorter cooperative fine-tunes (2000 episodes instead of 3000,
//! side by side once the selection stage is done), the cooperative network the mean of 23
//! checkpoints instead of 33, which the shaped stage and the fine-tunes keep without evaluating
//! them (`--eval-every 0 --save-every 200`, the same bytes) (`recipe::Length::Fast`;
//! docs/REPRODUCTION.md §3, session 34).
//!
//! `--driving-polish K` (shipped and fast recipes; default 0, the recipe as it was) refines
//! the chosen driver K more times (the refinement's run from it with training seeds 0…K−1,
//! side by side, each averaged over its episodes 100–300) and keeps whichever of the first
//! choice and those K means fails least in 10,000 1h1t episodes, for models where the first
//! driver misses the 1h1t goal (`recipe::ShippedOptions::driving_polish`; at λ = 1.5:
//! docs/REPRODUCTION.md §3, session 36).
//!
//! `--recipe paper` trains the paper's way instead (`shepherd_rl::training::recipe::paper`):
//! the driving network, then the 1h5t and 2h5t networks with it, the Table's hyperparameters,
//! RMSprop, MSE, target copies every 1000 gradient steps, linear ε per gradient step, one
//! gradient step per decision of the herders (`--paper-gradient-step-per transition`: one per
//! herder transition, the recipe until session 26), no cooperation shaping, no averaging, the
//! last network of each run; `--paper-exploration-decay 5e-7` lets ε fall at the authors' code's
//! rate instead of the paper's 1e-5 per gradient step, and `--paper-driver FILE` trains and
//! validates the 1h5t and 2h5t stages under FILE instead of the paper's own driving stage;
//! `--paper-target-copy table-episodes` reads the Table's C (1 and 10) in episodes;
//! `--paper-driving-buffer-size N` and `--paper-driving-exploration-decay D` change the
//! paper's driving stage (its replay capacity; a linear ε ramp per gradient step as in the
//! authors' template), two departures that let it learn (docs/REPRODUCTION.md §3), and
//! `--paper-driving-eval-every N` keeps its best greedy evaluation instead of its last network
//! (`--paper-driving-eval-p2p-episodes K`: judged also as P2P's driver at 2h5t);
//! `--paper-driving-ic-half-widths 50,100` and `--paper-driving-horizon 4000` train it also on
//! far-away starts, as the shipped recipe's driving stage 2 does;
//! `--paper-cooperative-eval-every N --paper-cooperative-eval-episodes E
//! --paper-cooperative-eval-keep most-cooperative` keeps the 2h5t stage's most cooperative
//! greedy evaluation that succeeds in every episode instead of its last network, and
//! `--paper-cooperative-episodes K` trains it for K episodes instead of the Table's 10,000.
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use anyhow::Result;
use clap::Parser;
use serde::Deserialize;
use serde::Serialize;
use shepherd_rl::dqn::checkpoint::write_atomic;
use shepherd_rl::model_args::ModelArgs;
use shepherd_rl::provenance::Provenance;
use shepherd_rl::resume::StopSignal;
use shepherd_rl::sim::ModelParams;
use shepherd_rl::training::recipe::{self, Size, StageReport};
use shepherd_rl::training::table;

#[derive(Parser, Debug, Serialize)]
#[command(about = "Train the three networks from scratch (the shipped recipe), then validate")]
struct Args {
    /// Output directory (refused if it exists and is not empty, unless --force or --resume).
    #[arg(long, default_value = "runs/all")]
    out: PathBuf,
    /// Write into a non-empty --out, starting every stage again.
    #[arg(long, default_value_t = false)]
    force: bool,
    /// Continue the recipe in this directory: finished stages are skipped, interrupted
    /// trainers resume from their checkpoints.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Stages run at once where the recipe allows (one core each).
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// The recipe: shipped (the shipped networks', REPRODUCTION §3), fast (the same with a
    /// 10,000-episode selection stage and two 2000-episode cooperative fine-tunes side by
    /// side: about 20 % less wall time) or paper (the paper's method as written plus the
    /// authors' agent conventions where it is silent; no cooperation shaping, no averaging).
    /// (default: shipped; a resumed run follows the plan it started with).
    #[arg(long)]
    recipe: Option<String>,
    /// The shipped recipe's driver of the selection and first two cooperative stages: chosen
    /// (the final driver, which the Table validates; they wait for it) or stage2 (driving
    /// stage 2's network, as the shipped networks' chain did; they start beside the refinement)
    /// [default: chosen].
    #[arg(long, value_enum)]
    selection_driver: Option<recipe::SelectionDriver>,
    /// The shipped and fast recipes' driver polish rounds: K more runs of the refinement from
    /// the chosen driver (training seeds 0…K−1, one core each), each averaged over its
    /// episodes 100-300, and the driver whichever of the first choice and those K means fails
    /// least in 10,000 1h1t episodes (not in the shipped chain; for models where the first
    /// driver misses the 1h1t goal, e.g. λ = 1.5: docs/REPRODUCTION.md §3, session 36)
    /// [default: 0, the recipe as it was].
    #[arg(long)]
    driving_polish: Option<u32>,
    /// The paper recipe's gradient steps, where the paper is silent: one per decision of all
    /// the herders (`--train-freq 2` at 2h5t) or one per herder transition (the paper recipe
    /// until session 26) [default: decision].
    #[arg(long, value_enum)]
    paper_gradient_step_per: Option<recipe::GradientStepPer>,
    /// The paper recipe's ε fall per gradient step in its 1h5t and 2h5t stages (linear, to
    /// 0.01): 5e-7 is the rate in the authors' agent code [default: the paper's 1e-5].
    #[arg(long)]
    paper_exploration_decay: Option<f64>,
    /// What the paper's target-update C counts in the paper recipe: authors (a copy every 1000
    /// gradient steps, as the authors' code) or table-episodes (the Table's C = 1 and 10 in
    /// episodes) [default: authors].
    #[arg(long, value_enum)]
    paper_target_copy: Option<recipe::TargetCopy>,
    /// The paper recipe's driving stage with this replay capacity instead of the Table's
    /// 10,000 transitions (a departure from the paper, e.g. 100000) [default: 10000].
    #[arg(long)]
    paper_driving_buffer_size: Option<usize>,
    /// The paper recipe's driving stage with ε falling linearly by this much per gradient
    /// step from 0.1 to 0.01, as the authors' agent template does (5e-7) [default: the Table's
    /// constant 0.1].
    #[arg(long)]
    paper_driving_exploration_decay: Option<f64>,
    /// The paper recipe's driving stage keeps the network of its best greedy evaluation (100
    /// episodes every this many training episodes, e.g. 50 as the shipped recipe's stage 1)
    /// instead of its last network [default: the last network, the paper's].
    #[arg(long)]
    paper_driving_eval_every: Option<u64>,
    /// With --paper-driving-eval-every: each evaluation also runs this many P2P episodes at
    /// 2h5t with the network as driver, and the best mean of the two success rates is kept (the
    /// shipped recipe's driving stage 2 rule) [default: the 1h1t evaluation alone].
    #[arg(long)]
    paper_driving_eval_p2p_episodes: Option<u64>,
    /// The paper recipe's driving stage draws its training episodes' initial positions in
    /// squares of these half-widths, cycled every four episodes (e.g. 50,100 as the shipped
    /// recipe's stage 2) [default: one square of half-width 50, L/2].
    #[arg(long, value_delimiter = ',')]
    paper_driving_ic_half_widths: Option<Vec<f64>>,
    /// The paper recipe's driving stage's training horizon N_h (e.g. 4000, so that episodes
    /// that start far away can finish; its evaluations keep the validation protocol's 2000)
    /// [default: the paper's 2000].
    #[arg(long)]
    paper_driving_horizon: Option<u64>,
    /// The paper recipe's 2h5t stage evaluates its greedy network every this many training
    /// episodes and keeps one of them (--paper-cooperative-eval-keep) instead of its last
    /// network [default: the last network, the paper's].
    #[arg(long)]
    paper_cooperative_eval_every: Option<u64>,
    /// With --paper-cooperative-eval-every: episodes per evaluation [default: 30].
    #[arg(long)]
    paper_cooperative_eval_episodes: Option<u64>,
    /// With --paper-cooperative-eval-every: which evaluation is kept, fastest (the highest
    /// success rate, then the lowest mean τ*) or most-cooperative (the highest mean CM among
    /// those that succeed in every episode) [default: fastest].
    #[arg(long, value_enum)]
    paper_cooperative_eval_keep: Option<shepherd_rl::training::keep::EvalKeep>,
    /// The paper recipe's 2h5t stage's training episodes [default: the Table's 10,000].
    #[arg(long)]
    paper_cooperative_episodes: Option<u64>,
    /// The paper recipe under this driving network instead of its own driving stage (copied
    /// into <out>/driving/ with its sidecar; the 1h5t and 2h5t stages and the Table use it),
    /// e.g. crates/shepherd-policy/pretrained/driving.safetensors.
    #[arg(long)]
    paper_driver: Option<PathBuf>,
    /// Added to every trainer stage's training seed (the recipe's own are 0, 1 and 2): the
    /// same recipe from another random initialisation, validated on the same Table seeds
    /// [default: 0, the recipe as documented].
    #[arg(long)]
    seed: Option<u64>,
    /// Every stage a few short episodes (checks the plumbing; the networks are useless).
    #[arg(long, default_value_t = false)]
    quick: bool,
    /// Validation episodes per Table row and seed (0: no Table) [default: 1000; 10 with --quick,
    /// whose useless networks would run every episode to the horizon].
    #[arg(long)]
    table_episodes: Option<u64>,
    /// Validation seeds of the Table.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    table_seeds: Vec<u64>,
    /// Threads of each Table stage (one row on one seed; the stages run `--jobs` at once).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Targets m of the selection networks (default: the paper's 5): every selection stage
    /// trains with it and the Table's 1h5t and 2h5t rows become 1h<m>t and 2h<m>t.
    #[arg(long)]
    targets: Option<usize>,
    /// The model's parameters, passed on to every stage and used by the Table.
    #[command(flatten)]
    model: ModelArgs,
}

/// What the Table needs beyond the networks, saved beside the plan so that a resumed run
/// validates the model it trained.
#[derive(Serialize, Deserialize, Default)]
struct TableSpec {
    targets: Option<usize>,
    model: ModelArgs,
}
const TABLE_SPEC: &str = "table-spec.json";

/// The Table's stages: one per row and seed, each started as soon as the networks it
/// validates exist (the 1h5t rows wait for the selection stage, the others do not).
fn table_of(args: &Args, spec: &TableSpec) -> Vec<recipe::Stage> {
    table::table_stages(
        &args.out,
        &args.table_seeds,
        table_episodes(args),
        args.threads,
        spec.targets,
        &spec.model,
    )
}

impl Args {
    /// Whether any `--paper-*` option was given (they belong to a new `--recipe paper` plan).
    fn paper_options_given(&self) -> bool {
        self.paper_gradient_step_per.is_some()
            || self.paper_exploration_decay.is_some()
            || self.paper_driver.is_some()
            || self.paper_target_copy.is_some()
            || self.paper_driving_buffer_size.is_some()
            || self.paper_driving_exploration_decay.is_some()
            || self.paper_driving_eval_every.is_some()
            || self.paper_driving_eval_p2p_episodes.is_some()
            || self.paper_driving_ic_half_widths.is_some()
            || self.paper_driving_horizon.is_some()
            || self.paper_cooperative_eval_every.is_some()
            || self.paper_cooperative_eval_episodes.is_some()
            || self.paper_cooperative_eval_keep.is_some()
            || self.paper_cooperative_episodes.is_some()
    }
}

/// `--table-episodes`, or its default: 1000, or 10 for a `--quick` plumbing check.
fn table_episodes(args: &Args) -> u64 {
    args.table_episodes
        .unwrap_or(if args.quick { 10 } else { 1000 })
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let mut args = Args::parse();
    let provenance = Provenance::capture();
    let stop = StopSignal::install();
    let start = Instant::now();
    let resume = args.resume.is_some();
    if let Some(dir) = &args.resume {
        args.out = dir.clone();
    }
    let size = if args.quick { Size::Quick } else { Size::Full };

    // 1. The recipe, stage by stage: on --resume the plan the run started with.
    let planned = if resume {
        recipe::load_plan(&args.out)?
    } else {
        None
    };
    let spec_path = args.out.join(TABLE_SPEC);
    let stages = match planned {
        Some(mut stages) => {
            if args.recipe.is_some()
                || args.selection_driver.is_some()
                || args.driving_polish.is_some()
                || args.paper_options_given()
                || args.seed.is_some()
                || args.quick
                || args.targets.is_some()
                || !args.model.is_empty()
            {
                anyhow::bail!(
                    "--resume follows the plan in {}/recipe.json; drop --recipe, \
                     --selection-driver, --driving-polish, the --paper-* options, --seed, --quick, --targets \
                     and the model's flags",
                    args.out.display()
                );
            }
            let spec: TableSpec = match std::fs::read(&spec_path) {
                Ok(bytes) => serde_json::from_slice(&bytes)
                    .with_context(|| format!("parsing {}", spec_path.display()))?,
                // (A plan saved before the spec was: the paper's model, 5 targets.)
                Err(_) => TableSpec::default(),
            };
            // A plan saved before the Table was a part of it gets the flags' Table.
            if table_episodes(&args) > 0 && !stages.iter().any(table::is_table_stage) {
                stages.extend(table_of(&args, &spec));
            }
            stages
        }
        None => {
            let mut pass = recipe::Passthrough {
                all: args.model.to_flags(),
                selection: Vec::new(),
            };
            if let Some(m) = args.targets {
                pass.selection = vec!["--targets".into(), m.to_string()];
            }
            let mut stages = match args.recipe.as_deref().unwrap_or("shipped") {
                "shipped" | "fast" if args.paper_options_given() => {
                    anyhow::bail!(
                        "--paper-gradient-step-per, --paper-exploration-decay, \
                         --paper-target-copy, --paper-driver and the --paper-driving-* and \
                         --paper-cooperative-* options are options of --recipe paper"
                    )
                }
                name @ ("shipped" | "fast") => recipe::shipped_with(
                    &args.out,
                    size,
                    &pass,
                    &recipe::ShippedOptions {
                        selection_driver: args.selection_driver.unwrap_or_default(),
                        length: if name == "fast" {
                            recipe::Length::Fast
                        } else {
                            recipe::Length::Full
                        },
                        driving_polish: args.driving_polish.unwrap_or(0),
                    },
                )?,
                "paper" if args.selection_driver.is_some() => {
                    anyhow::bail!("--selection-driver is an option of --recipe shipped and fast")
                }
                "paper" if args.driving_polish.is_some() => {
                    anyhow::bail!("--driving-polish is an option of --recipe shipped and fast")
                }
                "paper" => recipe::paper_with(
                    &args.out,
                    size,
                    &pass,
                    &recipe::PaperOptions {
                        gradient_step_per: args.paper_gradient_step_per.unwrap_or_default(),
                        exploration_decay: args.paper_exploration_decay,
                        driver: args.paper_driver.clone(),
                        target_copy: args.paper_target_copy.unwrap_or_default(),
                        driving: recipe::DrivingDepartures {
                            buffer_size: args.paper_driving_buffer_size,
                            exploration_decay: args.paper_driving_exploration_decay,
                            eval_every: args.paper_driving_eval_every,
                            eval_p2p_episodes: args.paper_driving_eval_p2p_episodes,
                            ic_half_widths: args.paper_driving_ic_half_widths.clone(),
                            horizon: args.paper_driving_horizon,
                        },
                        cooperative: recipe::CooperativeDepartures {
                            eval_every: args.paper_cooperative_eval_every,
                            eval_episodes: args.paper_cooperative_eval_episodes,
                            keep: args.paper_cooperative_eval_keep,
                            episodes: args.paper_cooperative_episodes,
                        },
                    },
                )?,
                other => anyhow::bail!("unknown --recipe '{other}' (shipped, fast or paper)"),
            };
            recipe::shift_training_seeds(&mut stages, args.seed.unwrap_or(0))?;
            let spec = TableSpec {
                targets: args.targets,
                model: args.model.clone(),
            };
            // The model and the job count are checked before any stage starts.
            spec.model.apply(ModelParams::default())?;
            if args.jobs == 0 {
                anyhow::bail!("--jobs must be >= 1 (stages run at once), got 0");
            }
            // Only a plan that stands gets an output directory: a refused command (an unknown
            // recipe, a flag of the other recipe, an invalid model) leaves no trace on disk.
            if !resume {
                shepherd_rl::cli::prepare_out_dir(&args.out, args.force)?;
            }
            if table_episodes(&args) > 0 {
                stages.extend(table_of(&args, &spec));
            }
            // (A run started before plans were saved resumes from the flags given again.)
            recipe::save_plan(&args.out, &stages)?;
            write_atomic(&spec_path, &serde_json::to_vec_pretty(&spec)?)?;
            stages
        }
    };
    let reports = recipe::run(&stages, &args.out, args.jobs, resume, &stop)?;
    if reports.iter().any(Option::is_none) {
        println!(
            "train_all stopped before the end; continue with --resume {}",
            args.out.display()
        );
        return Ok(());
    }
    // 2. The Table, from its stages' rows.
    let mut table = Vec::new();
    let mut trained = Vec::new();
    for (stage, report) in stages.iter().zip(reports.into_iter().flatten()) {
        if table::is_table_stage(stage) {
            table.push(table::read_row(&report.result)?);
        } else {
            trained.push(report);
        }
    }
    // 3. The report.
    #[derive(Serialize)]
    struct Report<'a> {
        provenance: &'a Provenance,
        args: &'a Args,
        stages: &'a [StageReport],
        training_wall_s: f64,
        table: &'a [table::TableRow],
        wall_s: f64,
    }
    let training_wall_s = trained.iter().map(|r| r.wall_s).sum();
    let report = Report {
        provenance: &provenance,
        args: &args,
        stages: &trained,
        training_wall_s,
        table: &table,
        wall_s: start.elapsed().as_secs_f64(),
    };
    let path = args.out.join("report.json");
    write_atomic(&path, &serde_json::to_vec_pretty(&report)?)?;
    // Printed after report.json is written: a reader that closes stdout early (SIGPIPE) cannot
    // cost it.
    for row in &table {
        println!("{}", row.line());
    }
    println!(
        "train_all: {} stages ({:.0} s of stage time), this invocation {:.0} s; wrote {}",
        trained.len(),
        training_wall_s,
        start.elapsed().as_secs_f64(),
        path.display()
    );
    Ok(())
}
