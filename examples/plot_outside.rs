//! Plot how many targets are outside the goal over time, for one or more `validate
//! --outside-csv` files (mean over their episodes; an episode that has ended counts 0).
//!
//! ```text
//! cargo run --release --example validate -- --scenario 10h100t --sensing own-outside-goal \
//!     --switch-margin 0.9 --episodes 20 --seed 0 --outside-csv out/i14/outside_learned_margin.csv
//! cargo run --release --example validate -- --scenario 10h100t --sensing own-outside-goal \
//!     --selector local-voronoi --episodes 20 --seed 0 --outside-csv out/i14/outside_local_voronoi.csv
//! cargo run --release --example plot_outside -- --out docs/figures/outside_10h100t \
//!     "learned + margin 0.9=out/i14/outside_learned_margin.csv" \
//!     "local Voronoi=out/i14/outside_local_voronoi.csv"
//! ```
//!
//! Writes `<out>.svg` and `<out>.png`, and prints, per input, the mean step at which at most
//! 80 / 50 / 20 / 5 / 0 targets were left outside, and the mean over episodes of
//! `Σ_steps Σ_i (|T_i| − ρ_G)⁺` at the CSV's 100-step resolution (≈ the paper's cumulative
//! selection reward divided by −k5).

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use shepherd_rl::plot::{BLACK, BLUE, Figure, MAGENTA, ORANGE, Series};

#[derive(Parser, Debug)]
#[command(about = "Targets outside the goal over time, from validate --outside-csv files")]
struct Args {
    /// `LABEL=PATH` pairs (PATH: a `validate --outside-csv` file).
    #[arg(required = true)]
    inputs: Vec<String>,
    /// Output stem (writes .svg and .png).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value = "Targets outside the goal (mean over episodes)")]
    title: String,
}

fn main() {
    shepherd_rl::cli::main(run);
}

/// Per episode, its (step, outside, mean excess) rows in order.
type Rows = BTreeMap<u64, Vec<(u64, f64, f64)>>;

fn read(path: &str) -> Result<Rows> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {path}"))?;
    let mut eps: Rows = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = || -> Option<(u64, u64, f64, f64)> {
            Some((
                f.first()?.parse().ok()?,
                f.get(1)?.parse().ok()?,
                f.get(2)?.parse().ok()?,
                f.get(3)?.parse().ok()?,
            ))
        };
        let Some((e, step, outside, excess)) = parse() else {
            bail!("{path}: row {}: malformed: {line:?}", i + 1);
        };
        eps.entry(e).or_default().push((step, outside, excess));
    }
    if eps.is_empty() {
        bail!("{path}: no rows");
    }
    Ok(eps)
}

fn run() -> Result<()> {
    let args = Args::parse();
    let colours = [BLUE, ORANGE, MAGENTA, BLACK];
    let mut fig = Figure::new(&args.title, "Step", "Targets outside the goal");
    let mut summaries = Vec::new();
    for (k, input) in args.inputs.iter().enumerate() {
        let Some((label, path)) = input.split_once('=') else {
            bail!("input {input:?} is not LABEL=PATH");
        };
        let eps = read(path)?;
        let last = eps
            .values()
            .filter_map(|v| v.last().map(|r| r.0))
            .max()
            .unwrap_or(0);
        // Mean over episodes at every 100 steps; an ended episode counts 0 from its last row.
        let at = |v: &[(u64, f64, f64)], step: u64| -> f64 {
            match v.iter().rev().find(|r| r.0 <= step) {
                Some(&(s, o, _)) if s == step || v.last().is_some_and(|l| l.0 > step) => o,
                _ => 0.0,
            }
        };
        // Σ_i (|T_i| − ρ_G)⁺ summed over the episode at 100-step resolution: ≈ the paper's
        // cumulative selection reward divided by −k5.
        let excess = eps
            .values()
            .map(|v| {
                v.windows(2)
                    .map(|w| w[0].1 * w[0].2 * (w[1].0 - w[0].0) as f64)
                    .sum::<f64>()
            })
            .sum::<f64>()
            / eps.len() as f64;
        let n = eps.len() as f64;
        let pts: Vec<(f64, f64)> = (0..=last / 100)
            .map(|i| {
                let step = i * 100;
                let mean = eps.values().map(|v| at(v, step)).sum::<f64>() / n;
                (step as f64, mean)
            })
            .collect();
        // Mean over the episodes that got there (with their count when not all did).
        let first_at = |k: f64| -> String {
            let hits: Vec<f64> = eps
                .values()
                .filter_map(|v| v.iter().find(|r| r.1 <= k).map(|r| r.0 as f64))
                .collect();
            match hits.len() {
                0 => "–".into(),
                h if h == eps.len() => format!("{:.0}", hits.iter().sum::<f64>() / h as f64),
                h => format!("{:.0} ({h} episodes)", hits.iter().sum::<f64>() / h as f64),
            }
        };
        summaries.push(format!(
            "{label}: {} episodes; mean step with at most 80 / 50 / 20 / 5 / 0 targets outside: {} / {} / {} / {} / {}; mean Σ excess over the episode {excess:.3e}",
            eps.len(),
            first_at(80.0),
            first_at(50.0),
            first_at(20.0),
            first_at(5.0),
            first_at(0.0)
        ));
        fig = fig.with(Series::line(label, pts, colours[k % colours.len()]));
    }
    let files = fig.save(&args.out)?;
    // Printed after the figure is written: a reader that closes stdout early (SIGPIPE) cannot
    // cost it.
    for line in summaries {
        println!("{line}");
    }
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}
