//! Redraw a training run's learning curves from its `episodes.csv` (any of the trainers):
//! cumulative reward per episode with its moving average, and the cooperative metric when the
//! file has a `cm` column. Writes SVG + PNG.
//!
//! ```text
//! cargo run --release --example plot_run -- runs/driving --title "Driving training (n = 1, m = 1)"
//! ```
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use shepherd_rl::plot::{BLUE, Figure, ORANGE, Series, moving_average};

#[derive(Parser, Debug)]
#[command(about = "Redraw a training run's learning curves from episodes.csv")]
struct Args {
    /// The run directory (holding episodes.csv).
    run: PathBuf,
    /// Figure title.
    #[arg(long, default_value = "Training")]
    title: String,
    /// Moving-average window (episodes).
    #[arg(long, default_value_t = 100)]
    window: usize,
    /// Output stem for the reward curve (default: <run>/learning_curve).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Output stem for the CM curve (default: <run>/cooperative_metric).
    #[arg(long)]
    cm_out: Option<PathBuf>,
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    let path = args.run.join("episodes.csv");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {path:?}"))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let Some(reward_col) = col("cumulative_reward") else {
        bail!("{path:?} has no cumulative_reward column");
    };
    let cm_col = col("cm");
    let (mut rewards, mut cms) = (Vec::new(), Vec::new());
    for (k, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        // Row k + 2 of the file (the header is row 1); a run killed mid-write may leave a short
        // last row: report it, never index past it.
        let reward = f
            .get(reward_col)
            .and_then(|s| s.parse::<f64>().ok())
            .with_context(|| {
                format!(
                    "{path:?} row {}: malformed (no number in column cumulative_reward): {line:?}",
                    k + 2
                )
            })?;
        rewards.push(reward);
        if let Some(c) = cm_col
            && let Some(v) = f.get(c).and_then(|s| s.parse::<f64>().ok())
        {
            cms.push(v);
        }
    }
    let pts = |v: &[f64]| -> Vec<(f64, f64)> {
        v.iter().enumerate().map(|(i, &y)| (i as f64, y)).collect()
    };
    let avg = format!("moving average ({})", args.window);
    let mut files = Figure::new(&args.title, "Episode", "Cumulative reward")
        .with(Series::raw(pts(&rewards), (180, 200, 230)))
        .with(Series::line(
            &avg,
            pts(&moving_average(&rewards, args.window)),
            BLUE,
        ))
        .save(args.out.unwrap_or_else(|| args.run.join("learning_curve")))?;
    if !cms.is_empty() {
        files.extend(
            Figure::new(&args.title, "Episode", "Cooperative metric CM")
                .with(Series::raw(pts(&cms), (240, 200, 180)))
                .with(Series::line(
                    &avg,
                    pts(&moving_average(&cms, args.window)),
                    ORANGE,
                ))
                .save(
                    args.cm_out
                        .unwrap_or_else(|| args.run.join("cooperative_metric")),
                )?,
        );
    }
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}
