//! Reproduce the paper's validation table (and figures) with the networks shipped in
//! `shepherd-policy` and the heuristic baselines, and print it beside the paper's numbers.
//!
//! ```text
//! cargo run --release --example reproduce                 # 1000 episodes per row
//! cargo run --release --example reproduce -- --quick      # 100 episodes per row
//! cargo run --release --example reproduce -- --authors ../shared/reference/authors-policies
//! ```
//!
//! Every row uses the validation protocol: radius-uniform initial positions in the disc of radius
//! L/2, n_w = 1, episode i on the RNG stream (seed, i). A row whose network is not shipped with this
//! build is listed as such, not run. `--authors DIR` adds rows with the paper authors' own networks
//! (`llc_dqn.safetensors`, `hlc_dqn.safetensors`), read from DIR at run time.
//! Then the large-scale scenario of Fig. 6 (n = 10 herders, m = 100 targets on the unbounded plane,
//! each herder sensing its 5 nearest targets and its nearest other herder; `--large-episodes`
//! episodes per policy): the shipped cooperative pair with the paper's sensing and with the
//! outside-goal sensing option and with the own-outside-goal sensing plus sticky targets, the
//! shipped large-scale network (trained by imitation of the local Voronoi rule; own-outside-goal
//! sensing, farthest-first order; not the paper's method), the local Voronoi rule (local information only) with the shipped
//! driver, and P2P with the local driving rule. Fig. 6 shows each one's first successful episode.
//! Writes `table.json`, `table.md` and figures (SVG + PNG) into `--out`: `radii_2h5t` (Fig. 5),
//! `trajectory_1h1t` (Fig. 3's inset), and for each large-scale policy `fig6a_<tag>` (initial
//! positions), `fig6b_<tag>` (final positions) and `fig6c_<tag>` (targets' radii, mean ± std).
use std::fs;
use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use shepherd_rl::dqn::checkpoint::write_atomic;
use shepherd_rl::env::plain_mlp::PlainMlp;
use shepherd_rl::env::{
    DrivingController, EnvConfig, FirstVisible, MlpDriver, MlpSelector, Scenario, Sensing,
    ShepherdingEnv, Sticky, TargetOrder, TargetSelector, ValidationConfig, ValidationSummary,
    episode_rng, validate,
};
use shepherd_rl::plot::{BLACK, BLUE, Figure, MAGENTA, Series};
use shepherd_rl::policy::{LocalDrivingRule, LocalVoronoi, P2P, pretrained};

#[derive(Parser, Debug)]
#[command(about = "Reproduce the paper's validation table with the shipped policies")]
struct Args {
    /// Episodes per row.
    #[arg(long, default_value_t = 1000)]
    episodes: u64,
    /// 100 episodes per row.
    #[arg(long, default_value_t = false)]
    quick: bool,
    /// Validation seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Directory with the authors' networks (adds rows that use them).
    #[arg(long)]
    authors: Option<PathBuf>,
    /// Episodes of the large-scale scenario (n = 10, m = 100, unbounded plane; Fig. 6) per
    /// policy (0 skips it; `--quick` runs 2).
    #[arg(long, default_value_t = 100)]
    large_episodes: u64,
    /// Output directory.
    #[arg(long, default_value = "out/reproduce")]
    out: PathBuf,
    /// Simulator engine: exact (the reference bits, default), fast (the vectorised kernel) or
    /// batch (the structure-of-arrays engine, its own normal sampler); fast and batch give the
    /// same statistics within sampling noise (docs/PERFORMANCE.md).
    #[arg(long, default_value = "exact")]
    engine: String,
    /// Episodes in flight per thread in the rows of a plain learned pair (selection and driving
    /// network, nothing else): they run in lockstep with one batched forward per network per
    /// step, the same records as one at a time (`validate_lockstep`); 0 runs them one at a time.
    #[arg(long, default_value_t = shepherd_rl::env::lockstep::DEFAULT_LANES)]
    lanes: usize,
}

#[derive(Serialize, Clone)]
struct Row {
    row: String,
    paper: String,
    ours: Option<String>,
    success_rate: Option<f64>,
    settling_time_mean: Option<f64>,
    settling_time_std: Option<f64>,
    cm: Option<f64>,
    episodes: u64,
    wall_s: Option<f64>,
    note: String,
}

type Make = Box<dyn Fn(u64) -> (Box<dyn TargetSelector>, Box<dyn DrivingController>) + Sync>;

fn net_driver(mlp: &PlainMlp) -> Box<dyn DrivingController> {
    Box::new(MlpDriver::new(mlp.clone(), 5.0).expect("checked driving network"))
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    let engine = shepherd_rl::cli::parse_engine(&args.engine)?;
    let episodes = if args.quick { 100 } else { args.episodes };
    fs::create_dir_all(&args.out)?;
    let driving = pretrained::driving_network();
    let selection = pretrained::selection_network();
    let cooperative = pretrained::cooperative_network();
    let large_scale = pretrained::large_scale_network();
    let multiscale = pretrained::multiscale_network();
    let authors = args.authors.as_ref().map(|d| {
        (
            PlainMlp::from_safetensors_file(d.join("llc_dqn.safetensors")),
            PlainMlp::from_safetensors_file(d.join("hlc_dqn.safetensors")),
        )
    });

    struct Spec {
        name: &'static str,
        paper: &'static str,
        scenario: Scenario,
        robust: bool,
        make: Result<Make, String>,
        /// Large-scale rows: the tag of their Fig. 6 files.
        fig6: Option<&'static str>,
        /// Which targets each herder senses.
        sensing: Sensing,
        /// In which order the sensed targets are listed.
        order: TargetOrder,
    }
    let missing = |e: &dyn std::fmt::Display| e.to_string();
    let mut specs: Vec<Spec> = Vec::new();
    let drv = driving.as_ref().map_err(|e| missing(e));
    let sel = selection.as_ref().map_err(|e| missing(e));
    let coop = cooperative.as_ref().map_err(|e| missing(e));
    let large = large_scale.as_ref().map_err(|e| missing(e));
    let multi = multiscale.as_ref().map_err(|e| missing(e));
    let first = |d: &PlainMlp| -> Make {
        let d = d.clone();
        Box::new(move |_| {
            (
                Box::new(FirstVisible) as Box<dyn TargetSelector>,
                net_driver(&d),
            )
        })
    };
    let with_sel = |s: &PlainMlp, n_hat: usize, d: &PlainMlp| -> Make {
        let s = MlpSelector::new(s.clone(), n_hat, 5).expect("checked selection network");
        let d = d.clone();
        Box::new(move |_| {
            (
                Box::new(s.clone()) as Box<dyn TargetSelector>,
                net_driver(&d),
            )
        })
    };
    specs.push(Spec {
        name: "1h1t learned",
        paper: "100 %, 682 ± 320",
        scenario: Scenario::Driving1h1t,
        robust: false,
        fig6: None,
        sensing: Sensing::Nearest,
        order: TargetOrder::Index,
        make: drv.clone().map(&first),
    });
    specs.push(Spec {
        name: "1h5t learned",
        paper: "92.8 %, 10088 ± 3961",
        scenario: Scenario::Selection1h5t,
        robust: false,
        fig6: None,
        sensing: Sensing::Nearest,
        order: TargetOrder::Index,
        make: sel
            .clone()
            .and_then(|s| drv.clone().map(|d| with_sel(s, 1, d))),
    });
    specs.push(Spec {
        name: "2h5t independent (1h5t policy on each herder)",
        paper: "89.8 %, 10287 ± 4044, CM 0.03",
        scenario: Scenario::Cooperative2h5t,
        robust: false,
        fig6: None,
        sensing: Sensing::Nearest,
        order: TargetOrder::Index,
        make: sel
            .clone()
            .and_then(|s| drv.clone().map(|d| with_sel(s, 1, d))),
    });
    for (name, paper, robust) in [
        (
            "2h5t learned cooperative",
            "100 %, 3197 ± 1292, CM 0.94",
            false,
        ),
        (
            "2h5t learned cooperative, robustness",
            "99.8 %, 3278 ± 1338, CM 0.94",
            true,
        ),
    ] {
        specs.push(Spec {
            name,
            paper,
            scenario: Scenario::Cooperative2h5t,
            robust,
            fig6: None,
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            make: coop
                .clone()
                .and_then(|s| drv.clone().map(|d| with_sel(s, 2, d))),
        });
    }
    specs.push(Spec {
        name: "2h5t P2P + local driving rule",
        paper: "100 %, 2559 ± 941, CM 1.00",
        scenario: Scenario::Cooperative2h5t,
        robust: false,
        fig6: None,
        sensing: Sensing::Nearest,
        order: TargetOrder::Index,
        make: Ok(Box::new(|_| {
            (
                Box::new(P2P) as Box<dyn TargetSelector>,
                Box::new(LocalDrivingRule::default()) as Box<dyn DrivingController>,
            )
        })),
    });
    specs.push(Spec {
        name: "2h5t P2P + learned driving",
        paper: "(P2P row: 100 %, 2559 ± 941, CM 1.00)",
        scenario: Scenario::Cooperative2h5t,
        robust: false,
        fig6: None,
        sensing: Sensing::Nearest,
        order: TargetOrder::Index,
        make: drv.clone().map(|d| {
            let d = d.clone();
            Box::new(move |_: u64| (Box::new(P2P) as Box<dyn TargetSelector>, net_driver(&d)))
                as Make
        }),
    });
    for (name, robust) in [
        ("2h5t multiscale network (imitation; option)", false),
        (
            "2h5t multiscale network, robustness (imitation; option)",
            true,
        ),
    ] {
        specs.push(Spec {
            name,
            paper: "(the cooperative rows: 100 %, 3197 ± 1292, CM 0.94)",
            scenario: Scenario::Cooperative2h5t,
            robust,
            fig6: None,
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            make: multi
                .clone()
                .and_then(|s| drv.clone().map(|d| with_sel(s, 2, d))),
        });
    }
    if let Some((llc, hlc)) = &authors {
        let llc = llc.as_ref().map_err(|e| missing(e));
        let hlc = hlc.as_ref().map_err(|e| missing(e));
        specs.push(Spec {
            name: "1h1t authors' driving network",
            paper: "100 %, 682 ± 320",
            scenario: Scenario::Driving1h1t,
            robust: false,
            fig6: None,
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            make: llc.clone().map(&first),
        });
        specs.push(Spec {
            name: "2h5t authors' selection network + our driving network",
            paper: "(authors' pair: 100 %, 3197 ± 1292, CM 0.94)",
            scenario: Scenario::Cooperative2h5t,
            robust: false,
            fig6: None,
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            make: hlc
                .clone()
                .and_then(|s| drv.clone().map(|d| with_sel(s, 2, d))),
        });
        specs.push(Spec {
            name: "2h5t authors' pair",
            paper: "100 %, 3197 ± 1292, CM 0.94",
            scenario: Scenario::Cooperative2h5t,
            robust: false,
            fig6: None,
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            make: hlc
                .clone()
                .and_then(|s| llc.clone().map(|d| with_sel(s, 2, d))),
        });
    }

    let large_episodes = if args.quick {
        args.large_episodes.min(2)
    } else {
        args.large_episodes
    };
    if large_episodes > 0 {
        specs.push(Spec {
            name: "10h100t learned cooperative (n̂ = 2, m̂ = 5)",
            paper: "example of success (Fig. 6)",
            scenario: Scenario::Large10h100t,
            robust: false,
            fig6: Some("learned"),
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            make: coop
                .clone()
                .and_then(|s| drv.clone().map(|d| with_sel(s, 2, d))),
        });
        specs.push(Spec {
            name: "10h100t learned, outside-goal sensing (option)",
            paper: "-",
            scenario: Scenario::Large10h100t,
            robust: false,
            fig6: Some("learned_outside-goal"),
            sensing: Sensing::NearestOutsideGoal,
            order: TargetOrder::Index,
            make: coop
                .clone()
                .and_then(|s| drv.clone().map(|d| with_sel(s, 2, d))),
        });
        specs.push(Spec {
            name: "10h100t learned, own-outside-goal sensing + sticky (options)",
            paper: "-",
            scenario: Scenario::Large10h100t,
            robust: false,
            fig6: Some("learned_sticky"),
            sensing: Sensing::NearestOwnOutsideGoal,
            order: TargetOrder::Index,
            make: coop.clone().and_then(|s| {
                drv.clone().map(|d| -> Make {
                    let s = MlpSelector::new(s.clone(), 2, 5).expect("checked selection network");
                    let d = d.clone();
                    Box::new(move |_| {
                        (
                            Box::new(Sticky::new(s.clone())) as Box<dyn TargetSelector>,
                            net_driver(&d),
                        )
                    })
                })
            }),
        });
        specs.push(Spec {
            name: "10h100t large-scale network (imitation; options)",
            paper: "-",
            scenario: Scenario::Large10h100t,
            robust: false,
            fig6: Some("large-scale"),
            sensing: Sensing::NearestOwnOutsideGoal,
            order: TargetOrder::FarthestFromGoalFirst,
            make: large
                .clone()
                .and_then(|s| drv.clone().map(|d| with_sel(s, 2, d))),
        });
        specs.push(Spec {
            name: "10h100t multiscale network (imitation; options)",
            paper: "-",
            scenario: Scenario::Large10h100t,
            robust: false,
            fig6: Some("multiscale"),
            sensing: Sensing::NearestOwnOutsideGoal,
            order: TargetOrder::FarthestFromGoalFirst,
            make: multi
                .clone()
                .and_then(|s| drv.clone().map(|d| with_sel(s, 2, d))),
        });
        specs.push(Spec {
            name: "10h100t local Voronoi, outside-goal sensing",
            paper: "-",
            scenario: Scenario::Large10h100t,
            robust: false,
            fig6: Some("local-voronoi"),
            sensing: Sensing::NearestOutsideGoal,
            order: TargetOrder::Index,
            make: drv.clone().map(|d| -> Make {
                let d = d.clone();
                Box::new(move |_| {
                    (
                        Box::new(LocalVoronoi) as Box<dyn TargetSelector>,
                        net_driver(&d),
                    )
                })
            }),
        });
        specs.push(Spec {
            name: "10h100t P2P + local driving rule",
            paper: "-",
            scenario: Scenario::Large10h100t,
            robust: false,
            fig6: Some("p2p"),
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            make: Ok(Box::new(|_| {
                (
                    Box::new(P2P) as Box<dyn TargetSelector>,
                    Box::new(LocalDrivingRule::default()) as Box<dyn DrivingController>,
                )
            })),
        });
    }

    let mut rows = Vec::new();
    let mut radii_done = false;
    for spec in &specs {
        let mut cfg: EnvConfig = spec.scenario.config();
        cfg.sensing = spec.sensing;
        cfg.target_order = spec.order;
        let row = match &spec.make {
            Err(e) => Row {
                row: spec.name.into(),
                paper: spec.paper.into(),
                ours: None,
                success_rate: None,
                settling_time_mean: None,
                settling_time_std: None,
                cm: None,
                episodes: 0,
                wall_s: None,
                note: format!("not run: {e}"),
            },
            Ok(make) => {
                if spec.name.contains("independent") || spec.name.starts_with("1h5t") {
                    cfg.n_hat = 1;
                }
                let capture = spec.scenario == Scenario::Cooperative2h5t && !radii_done
                    || spec.scenario == Scenario::Driving1h1t
                    || spec.fig6.is_some();
                let episodes = if spec.fig6.is_some() {
                    large_episodes
                } else {
                    episodes
                };
                let v = ValidationConfig {
                    engine,
                    episodes,
                    seed: args.seed,
                    robust: spec.robust.then_some(0.1),
                    threads: args.threads,
                    capture_every: capture.then_some(5),
                    capture_episodes: if capture && spec.fig6.is_none() { 1 } else { 0 },
                    lanes: args.lanes,
                };
                let bar = ProgressBar::new(episodes);
                bar.set_style(ProgressStyle::with_template(&format!(
                    "{:<48} [{{bar:30}}] {{pos}}/{{len}} ({{eta}} left)",
                    spec.name
                ))?);
                // A plain learned pair runs in lockstep (`--lanes`), the same records.
                let s: ValidationSummary = validate(&cfg, &v, make, || bar.inc(1))?;
                bar.finish_and_clear();
                if let Some(tag) = spec.fig6 {
                    // Fig. 6 shows the first successful episode (episode 0 if none succeeded),
                    // rerun alone on its own stream (seed, i) with its trajectory captured.
                    let i = s.records.iter().position(|r| r.success).unwrap_or(0) as u64;
                    let (mut selector, driver) = make(i);
                    let mut env = ShepherdingEnv::new(cfg, driver)?;
                    env.set_engine(engine);
                    env.capture_trajectory(Some(20));
                    env.reset_with(episode_rng(args.seed, i), None)?;
                    let rec = env.run_episode(&mut selector, i)?;
                    if let Some(t) = rec.trajectory.as_ref() {
                        fig6(tag, i, rec.success, t, &cfg, &args.out);
                    }
                } else if let Some(t) = s.records.first().and_then(|r| r.trajectory.as_ref()) {
                    figures(spec.scenario, t, &cfg, &args.out)?;
                    radii_done |= spec.scenario == Scenario::Cooperative2h5t;
                }
                // τ* is a mean over successes: "–" when there is none.
                let tau = if s.successes > 0 {
                    format!("{:.0} ± {:.0}", s.settling_time_mean, s.settling_time_std)
                } else {
                    "–".into()
                };
                let ours = format!(
                    "{:.1} %, {tau}{}",
                    100.0 * s.success_rate,
                    s.cm.map_or(String::new(), |c| format!(", CM {c:.2}"))
                );
                eprintln!("{:<48} {ours}  ({:.1} s)", spec.name, s.wall_s);
                Row {
                    row: spec.name.into(),
                    paper: spec.paper.into(),
                    ours: Some(ours),
                    success_rate: Some(s.success_rate),
                    settling_time_mean: Some(s.settling_time_mean),
                    settling_time_std: Some(s.settling_time_std),
                    cm: s.cm,
                    episodes,
                    wall_s: Some(s.wall_s),
                    note: String::new(),
                }
            }
        };
        rows.push(row);
    }
    let mut md = format!(
        "Validation, {episodes} episodes per row (10h100t rows: {large_episodes}), seed {}, n_w = 1, radius-uniform disc of radius L/2 (10h100t: radius 60, N_h 20,000, unbounded plane).\n\n| row | paper | ours | episodes | wall s |\n|---|---|---|---:|---:|\n",
        args.seed
    );
    if engine != shepherd_rl::sim::Engine::Exact {
        md.insert_str(
            0,
            &format!(
                "Simulator engine: {0} (`--engine {0}`; not the reference bits).\n\n",
                args.engine
            ),
        );
    }
    for r in &rows {
        md += &format!(
            "| {} | {} | {} | {} | {} |\n",
            r.row,
            r.paper,
            r.ours.clone().unwrap_or_else(|| r.note.clone()),
            r.episodes,
            r.wall_s.map_or("-".into(), |w| format!("{w:.1}"))
        );
    }
    // The files first: a reader that closes stdout early (SIGPIPE) cannot cost them.
    write_atomic(&args.out.join("table.md"), md.as_bytes())?;
    write_atomic(
        &args.out.join("table.json"),
        serde_json::to_string_pretty(&rows)?.as_bytes(),
    )?;
    println!("{md}");
    Ok(())
}

fn figures(
    scenario: Scenario,
    t: &shepherd_rl::env::Trajectory,
    cfg: &EnvConfig,
    out: &std::path::Path,
) -> Result<()> {
    let rho = cfg.model.rho_g;
    let norm = |p: [f64; 2]| (p[0] * p[0] + p[1] * p[1]).sqrt();
    let last = *t.steps.last().unwrap_or(&0) as f64;
    let circle = goal_circle(rho);
    let result = if scenario == Scenario::Driving1h1t {
        let mut fig = Figure::new("1h1t validation episode 0: trajectories", "x", "y");
        fig.equal_aspect = true;
        fig.size = (700, 700);
        let herder: Vec<(f64, f64)> = t.herders.iter().map(|f| (f[0][0], f[0][1])).collect();
        let target: Vec<(f64, f64)> = t.targets.iter().map(|f| (f[0][0], f[0][1])).collect();
        let mut h = Series::line("herder", herder, BLUE);
        h.dots = true;
        let mut g = Series::line("target", target, MAGENTA);
        g.dots = true;
        fig.with(h)
            .with(g)
            .with(Series::line("goal region", circle, BLACK))
            .save(out.join("trajectory_1h1t"))
    } else {
        let mut fig = Figure::new(
            format!("{} validation episode 0: radii", scenario.name()),
            "Steps",
            "Radii",
        );
        for j in 0..cfg.herders {
            let pts = t
                .steps
                .iter()
                .zip(&t.herders)
                .map(|(&k, f)| (k as f64, norm(f[j])))
                .collect();
            fig = fig.with(Series::line(if j == 0 { "herders" } else { "" }, pts, BLUE));
        }
        for i in 0..cfg.targets {
            let pts = t
                .steps
                .iter()
                .zip(&t.targets)
                .map(|(&k, f)| (k as f64, norm(f[i])))
                .collect();
            fig = fig.with(Series::line(
                if i == 0 { "targets" } else { "" },
                pts,
                MAGENTA,
            ));
        }
        let mut g = Series::line("ρ_G", vec![(0.0, rho), (last, rho)], BLACK);
        g.thin = true;
        fig.with(g)
            .save(out.join(format!("radii_{}", scenario.name())))
    };
    if let Err(e) = result {
        eprintln!("figure not written: {e}");
    }
    Ok(())
}

/// Fig. 6 for one large-scale episode: (a) initial and (b) final positions with the goal region,
/// (c) the targets' radii, mean line and ± std band, with ρ_G.
fn fig6(
    tag: &str,
    episode: u64,
    success: bool,
    t: &shepherd_rl::env::Trajectory,
    cfg: &EnvConfig,
    out: &std::path::Path,
) {
    let label = format!(
        "episode {episode}{}",
        if success { "" } else { ", not successful" }
    );
    let rho = cfg.model.rho_g;
    let circle = goal_circle(rho);
    let (Some(first), Some(last)) = (t.steps.first(), t.steps.last()) else {
        return;
    };
    let frames = [
        ("a", "initial", 0usize, *first),
        ("b", "final", t.steps.len() - 1, *last),
    ];
    let mut results = Vec::new();
    for (panel, what, f, k) in frames {
        let mut fig = Figure::new(
            format!("10h100t ({tag}), {label}: {what} positions (step {k})"),
            "x",
            "y",
        );
        fig.equal_aspect = true;
        fig.size = (700, 700);
        let pts = |v: &Vec<[f64; 2]>| v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
        let mut h = Series::line("herders", pts(&t.herders[f]), BLUE);
        h.dots = true;
        let mut g = Series::line("targets", pts(&t.targets[f]), MAGENTA);
        g.dots = true;
        results.push(
            fig.with(g)
                .with(h)
                .with(Series::line("goal region", circle.clone(), BLACK))
                .save(out.join(format!("fig6{panel}_{tag}"))),
        );
    }
    let stats: Vec<(f64, f64, f64)> = t
        .steps
        .iter()
        .zip(&t.targets)
        .map(|(&k, frame)| {
            let r: Vec<f64> = frame
                .iter()
                .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
                .collect();
            let (m, s) = shepherd_rl::env::validation::mean_std(&r);
            (k as f64, m, s)
        })
        .collect();
    let mut mean = Series::line(
        "targets' radius, mean ± std",
        stats.iter().map(|&(k, m, _)| (k, m)).collect(),
        MAGENTA,
    );
    mean.band = Some(stats.iter().map(|&(k, m, s)| (k, m - s, m + s)).collect());
    let mut g = Series::line("ρ_G", vec![(0.0, rho), (*last as f64, rho)], BLACK);
    g.thin = true;
    results.push(
        Figure::new(
            format!("10h100t ({tag}), {label}: targets' radii"),
            "Steps",
            "Targets' radii",
        )
        .with(mean)
        .with(g)
        .save(out.join(format!("fig6c_{tag}"))),
    );
    for r in results {
        if let Err(e) = r {
            eprintln!("figure not written: {e}");
        }
    }
}

/// The goal region's boundary, 101 points.
fn goal_circle(rho: f64) -> Vec<(f64, f64)> {
    (0..=100)
        .map(|k| {
            let a = k as f64 / 100.0 * std::f64::consts::TAU;
            (rho * a.cos(), rho * a.sin())
        })
        .collect()
}
