//! Herdability charts (issue 15): success, τ* and CM of policy pairs over a grid of herder
//! numbers n × target numbers m, with the minimum n that reaches 90 % success for each m.
//!
//! ```text
//! cargo run --release --example herdability -- --out out/herdability            # the default grid
//! cargo run --release --example herdability -- --herders 1,2,3,5,8,10,15,20 --targets 1,2,5,10,20,50,100,200  # the full one
//! cargo run --release --example herdability -- --quick --out out/herd-quick      # CI's small grid
//! cargo run --release --example herdability -- --shard 2/4 --out out/herd        # one shard of four
//! cargo run --release --example herdability -- --merge out/herd/shard-*.json --out out/herd
//! ```
//!
//! - Cells: every `--policies` × `--herders` × `--targets`; a policy is `learned` (the shipped
//!   driving and selection networks), or a heuristic selector (`p2p`, `voronoi`, `farthest`,
//!   `local-voronoi`, …) with the local driving rule (`SELECTOR+learned` for the learned driver).
//! - Initial conditions: the 10h100t law (unbounded plane, radius-uniform disc, N_h 20,000), the
//!   disc radius `--radius-at-100 · √(m/100)` (the target density of 10h100t) or `--fixed-radius R`.
//! - Episode i of every cell uses the validation stream (seed, i): any `--shard K/N` split, merged
//!   with `--merge`, equals the unsharded run (apart from wall times). Finished units (chunks of
//!   `--chunk` episodes) are kept in `<out>/units/`; rerunning the same command skips them.
//! - Outputs in `--out`: `shard-K-of-N.json`; and when the run is whole (or `--merge`):
//!   `herdability.json` and `.csv` (every cell), `min_herders.csv`, `run.json` (command, commit,
//!   wall time) and the figures `success_<policy>`, `tau_<policy>`, `min_herders` (SVG + PNG).
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use shepherd_rl::env::Sensing;
use shepherd_rl::herdability::{
    Charts, DiscRadius, GridConfig, Shard, merge, read_shard, run_shard, write_json,
};
use shepherd_rl::plot::{self, Figure, Heatmap, Series};
use shepherd_rl::sim::RadiusLaw;

#[derive(Parser, Debug)]
#[command(about = "Herdability charts: success over a grid of herder and target numbers")]
struct Args {
    /// Policy pairs, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "learned,p2p,voronoi")]
    policies: Vec<String>,
    /// Herder numbers n.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,5,10")]
    herders: Vec<usize>,
    /// Target numbers m.
    #[arg(long, value_delimiter = ',', default_value = "1,2,5,10,20,50")]
    targets: Vec<usize>,
    /// Episodes per cell.
    #[arg(long, default_value_t = 50)]
    episodes: u64,
    /// Seed; episode i of every cell uses the stream (seed, i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Disc radius at m = 100; the radius grows as √m (the target density of 10h100t).
    #[arg(long, default_value_t = 60.0)]
    radius_at_100: f64,
    /// The same disc radius for every m instead (the density axis).
    #[arg(long)]
    fixed_radius: Option<f64>,
    /// Initial positions: radius (r ~ U(0, R), 10h100t's) or area (area-uniform disc).
    #[arg(long, default_value = "radius")]
    ic: String,
    /// Horizon N_h.
    #[arg(long, default_value_t = 20_000)]
    horizon: u64,
    /// What each herder senses: nearest (the paper's), outside-goal or own-outside-goal.
    #[arg(long, default_value = "nearest")]
    sensing: String,
    /// Episodes per unit of work (sharding and restart granularity).
    #[arg(long, default_value_t = 10)]
    chunk: u64,
    /// Simulator engine: exact (the reference bits, default), fast (the vectorised kernel) or
    /// batch (the structure-of-arrays engine, its own normal sampler); fast and batch give the
    /// same statistics within sampling noise (docs/PERFORMANCE.md).
    #[arg(long, default_value = "exact")]
    engine: String,
    /// Episodes in flight per unit for the learned pair (lockstep, batched forwards, the same
    /// results); 0 runs them one at a time.
    #[arg(long, default_value_t = shepherd_rl::env::lockstep::DEFAULT_LANES)]
    lanes: usize,
    /// The CI grid: n ∈ {1, 2, 4}, m ∈ {2, 5, 10}, 4 episodes, N_h 4000.
    #[arg(long, default_value_t = false)]
    quick: bool,
    /// Run only shard K of N (1-based).
    #[arg(long)]
    shard: Option<String>,
    /// Merge these shard files instead of running.
    #[arg(long, num_args = 1..)]
    merge: Vec<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/herdability")]
    out: PathBuf,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Skip the figures.
    #[arg(long, default_value_t = false)]
    no_figures: bool,
}

#[derive(Serialize)]
struct RunInfo {
    command: String,
    commit: String,
    shard: Option<String>,
    merged_from: Vec<PathBuf>,
    wall_s: f64,
    threads: usize,
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    let start = Instant::now();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let charts = if !args.merge.is_empty() {
        let shards = args
            .merge
            .iter()
            .map(|p| read_shard(p))
            .collect::<Result<Vec<_>, _>>()?;
        merge(&shards)?
    } else {
        let grid = grid(&args)?;
        grid.check()?;
        let shard = match &args.shard {
            Some(s) => Shard::parse(s)?,
            None => Shard::WHOLE,
        };
        let units = grid.units()?;
        let mine: u64 = units
            .iter()
            .enumerate()
            .filter(|(i, _)| shard.owns(*i))
            .map(|(_, u)| u.count)
            .sum();
        eprintln!(
            "herdability: {} cells ({} policies × {} × {}), {} units; shard {}/{} runs {mine} episodes",
            grid.cells().len(),
            grid.policies.len(),
            grid.herders.len(),
            grid.targets.len(),
            units.len(),
            shard.k,
            shard.of
        );
        let bar = ProgressBar::new(mine);
        bar.set_style(ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({eta} left)",
        )?);
        let units_dir = args.out.join("units");
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(args.threads)
            .build()?;
        let result = pool.install(|| run_shard(&grid, shard, Some(&units_dir), |k| bar.inc(k)))?;
        bar.finish_and_clear();
        let path = args
            .out
            .join(format!("shard-{}-of-{}.json", shard.k, shard.of));
        write_json(&path, &result)?;
        if shard.of > 1 {
            println!("wrote {}", path.display());
            println!(
                "shard {}/{} done in {:.1} s; merge with --merge {}/shard-*-of-{}.json",
                shard.k,
                shard.of,
                start.elapsed().as_secs_f64(),
                args.out.display(),
                shard.of
            );
            return Ok(());
        }
        merge(&[result])?
    };
    write_json(&args.out.join("herdability.json"), &charts)?;
    write_file(
        &args.out.join("herdability.csv"),
        charts.to_csv().as_bytes(),
    )?;
    let mut min_csv = String::from("policy,targets,min_herders_90\n");
    for p in &charts.grid.policies {
        for (m, n) in charts.minimum_herders(p, 0.9) {
            min_csv.push_str(&format!(
                "{p},{m},{}\n",
                n.map(|n| n.to_string()).unwrap_or_default()
            ));
        }
    }
    write_file(&args.out.join("min_herders.csv"), min_csv.as_bytes())?;
    let provenance = shepherd_rl::provenance::Provenance::capture();
    write_json(
        &args.out.join("run.json"),
        &RunInfo {
            command: provenance.command,
            commit: provenance.commit,
            shard: args.shard.clone(),
            merged_from: args.merge.clone(),
            wall_s: start.elapsed().as_secs_f64(),
            threads: args.threads,
        },
    )?;
    if !args.no_figures {
        figures(&charts, &args.out)?;
    }
    // Printed after every file is written: a reader that closes stdout early (SIGPIPE) cannot
    // cost one.
    print_table(&charts);
    println!(
        "wrote {}/herdability.json, .csv, min_herders.csv, run.json in {:.1} s",
        args.out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn grid(args: &Args) -> Result<GridConfig> {
    let mut g = GridConfig {
        policies: args.policies.clone(),
        herders: args.herders.clone(),
        targets: args.targets.clone(),
        episodes: args.episodes,
        seed: args.seed,
        radius: match args.fixed_radius {
            Some(r) => DiscRadius::Fixed(r),
            None => DiscRadius::Sqrt {
                radius_at_100: args.radius_at_100,
            },
        },
        law: match args.ic.as_str() {
            "radius" => RadiusLaw::RadiusUniform,
            "area" => RadiusLaw::AreaUniform,
            other => bail!("unknown --ic '{other}' (radius or area)"),
        },
        horizon: args.horizon,
        sensing: Sensing::parse(&args.sensing)?,
        chunk: args.chunk,
        engine: shepherd_rl::cli::parse_engine(&args.engine)?,
        lanes: args.lanes,
    };
    if args.quick {
        g.herders = vec![1, 2, 4];
        g.targets = vec![2, 5, 10];
        g.episodes = 4;
        g.horizon = 4000;
        g.chunk = 2;
    }
    Ok(g)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    shepherd_rl::dqn::checkpoint::write_atomic(path, bytes)
        .with_context(|| format!("writing {}", path.display()))
}

fn dash(x: Option<f64>, f: impl Fn(f64) -> String) -> String {
    x.map(f).unwrap_or_else(|| "–".into())
}

fn print_table(c: &Charts) {
    for p in &c.grid.policies {
        println!("\n{p}: success % (τ*) per n (rows) × m (columns)");
        print!("{:>5}", "n\\m");
        for m in &c.grid.targets {
            print!(" {m:>14}");
        }
        println!();
        for &n in &c.grid.herders {
            print!("{n:>5}");
            for &m in &c.grid.targets {
                let cell = c.cell(p, n, m).expect("every cell is merged");
                let s = if cell.not_applicable.is_some() {
                    "n/a".to_string()
                } else {
                    format!(
                        "{} ({})",
                        dash(cell.success_rate, |s| format!("{:.0}", 100.0 * s)),
                        dash(cell.settling_time_mean, |t| format!("{t:.0}"))
                    )
                };
                print!(" {s:>14}");
            }
            println!();
        }
        let mins: Vec<String> = c
            .minimum_herders(p, 0.9)
            .into_iter()
            .map(|(m, n)| format!("m={m}: {}", n.map(|n| n.to_string()).unwrap_or("–".into())))
            .collect();
        println!("minimum n for ≥ 90 % success: {}", mins.join(", "));
    }
}

const COLOURS: [(u8, u8, u8); 5] = [
    plot::BLUE,
    plot::MAGENTA,
    plot::ORANGE,
    (40, 150, 60),
    plot::BLACK,
];

fn figures(c: &Charts, out: &Path) -> Result<()> {
    if !plot::font_registered() {
        eprintln!("herdability: no TrueType font found; figures skipped (set SHEPHERD_FONT)");
        return Ok(());
    }
    let g = &c.grid;
    let columns: Vec<String> = g.targets.iter().map(|m| m.to_string()).collect();
    let rows: Vec<String> = g.herders.iter().map(|n| n.to_string()).collect();
    let density = match g.radius {
        DiscRadius::Sqrt { radius_at_100 } => format!("disc radius {radius_at_100}·√(m/100)"),
        DiscRadius::Fixed(r) => format!("disc radius {r}"),
    };
    for p in &g.policies {
        let grid_of = |f: &dyn Fn(&shepherd_rl::herdability::CellResult) -> Option<f64>| {
            g.herders
                .iter()
                .map(|&n| {
                    g.targets
                        .iter()
                        .map(|&m| c.cell(p, n, m).and_then(f))
                        .collect()
                })
                .collect::<Vec<Vec<Option<f64>>>>()
        };
        let missing: Vec<Vec<String>> = g
            .herders
            .iter()
            .map(|&n| {
                g.targets
                    .iter()
                    .map(|&m| match c.cell(p, n, m) {
                        Some(cell) if cell.not_applicable.is_some() => "n/a".into(),
                        _ => "–".into(),
                    })
                    .collect()
            })
            .collect();
        let success = Heatmap {
            title: format!(
                "{p}: success rate, {} episodes per cell, {density}",
                g.episodes
            ),
            x_label: "targets m".into(),
            y_label: "herders n".into(),
            columns: columns.clone(),
            rows: rows.clone(),
            values: grid_of(&|cell| cell.success_rate.map(|s| 100.0 * s)),
            missing: missing.clone(),
            range: (0.0, 100.0),
            colour_label: "success %".into(),
            reverse: false,
            format: |v| format!("{v:.0}"),
            size: (900, 640),
        };
        let stem = sanitize(p);
        success.save(out.join(format!("success_{stem}")))?;
        let taus = grid_of(&|cell| cell.settling_time_mean);
        let hi = taus
            .iter()
            .flatten()
            .flatten()
            .fold(0.0f64, |a, &b| a.max(b))
            .max(1.0);
        Heatmap {
            title: format!("{p}: mean settling time τ* (steps) over the successes"),
            values: taus,
            range: (0.0, hi),
            colour_label: "τ* (steps)".into(),
            reverse: true,
            format: |v| format!("{v:.0}"),
            ..success
        }
        .save(out.join(format!("tau_{stem}")))?;
    }
    let mut fig = Figure::new(
        format!("minimum herders for ≥ 90 % success ({density})"),
        "targets m",
        "minimum herders n",
    );
    for (i, p) in g.policies.iter().enumerate() {
        let pts: Vec<(f64, f64)> = c
            .minimum_herders(p, 0.9)
            .into_iter()
            .filter_map(|(m, n)| n.map(|n| (m as f64, n as f64)))
            .collect();
        fig = fig.with(Series::line(p.clone(), pts, COLOURS[i % COLOURS.len()]));
    }
    if fig.series.iter().any(|s| !s.points.is_empty()) {
        plot::save_log_log(&fig, out.join("min_herders"))?;
    }
    Ok(())
}

fn sanitize(p: &str) -> String {
    p.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
