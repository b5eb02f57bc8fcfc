//! Where cooperation is lost: the cooperative metric CM of a two-herder selector, broken down by
//! how many targets are outside the goal region at the step, and by the herders' distance.
//!
//! ```text
//! cargo run --release --example cm_breakdown -- --selector learned --episodes 200
//! cargo run --release --example cm_breakdown -- --selector ../shared/reference/authors-policies/hlc_dqn.safetensors
//! ```
//!
//! Runs the 2h5t validation protocol (n_w = 1, N_h 10,000; episode i on stream (seed, i)) and
//! prints, for each number of targets outside the goal (0–5), the share of steps spent there and
//! CM over those steps (the share in which the two herders chase different targets); then the
//! same by herder–herder distance. `--json PATH` writes both tables.
use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::{Context, Result};
use clap::Parser;
use serde::Serialize;
use shepherd_rl::dqn::checkpoint::write_atomic;
use shepherd_rl::env::{
    HerderView, MlpDriver, MlpSelector, Scenario, TargetSelector, ValidationConfig,
    plain_mlp::PlainMlp, validate,
};

#[derive(Parser, Debug)]
#[command(about = "CM of a two-herder selector by number of targets outside the goal")]
struct Args {
    /// learned (the shipped cooperative network) or a .safetensors file (2(n̂ + m̂) → m̂, n̂ = 2).
    #[arg(long, default_value = "learned")]
    selector: String,
    /// learned (the shipped driving network) or a .safetensors file.
    #[arg(long, default_value = "learned")]
    driver: String,
    /// Episodes.
    #[arg(long, default_value_t = 200)]
    episodes: u64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the tables as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Distance bins (upper edges) for the herder–herder table.
const DIST_EDGES: [f64; 6] = [5.0, 10.0, 20.0, 40.0, 80.0, f64::INFINITY];

#[derive(Default, Clone, Copy, Serialize)]
struct Cell {
    steps: u64,
    different: u64,
}

#[derive(Default, Clone, Serialize)]
struct Tables {
    by_outside: [Cell; 6],
    by_distance: [Cell; 6],
}

impl Tables {
    /// Adds `other`'s counts cell by cell.
    fn add(&mut self, other: &Tables) {
        let pairs = self
            .by_outside
            .iter_mut()
            .zip(&other.by_outside)
            .chain(self.by_distance.iter_mut().zip(&other.by_distance));
        for (a, b) in pairs {
            a.steps += b.steps;
            a.different += b.different;
        }
    }
}

/// Wraps the network selector; at herder 1's query compares with herder 0's choice this step.
struct Recording<'a> {
    inner: MlpSelector,
    first: Option<usize>,
    tables: &'a Mutex<Tables>,
    local: Tables,
}

impl TargetSelector for Recording<'_> {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let c = self.inner.select(view);
        if view.herder == 0 {
            self.first = c;
        } else {
            let rho = view.params.rho_g;
            let outside = view.state.targets.iter().filter(|t| t.norm() > rho).count();
            let d = (view.state.herders[0] - view.state.herders[1]).norm();
            let bin = DIST_EDGES.iter().position(|&e| d < e).unwrap_or(5);
            let diff = (c != self.first) as u64;
            for cell in [
                &mut self.local.by_outside[outside.min(5)],
                &mut self.local.by_distance[bin],
            ] {
                cell.steps += 1;
                cell.different += diff;
            }
        }
        c
    }
}

impl Drop for Recording<'_> {
    fn drop(&mut self) {
        let mut t = self
            .tables
            .lock()
            .expect("no panics while holding the lock");
        t.add(&self.local);
    }
}

fn load(
    name: &str,
    shipped: fn() -> Result<PlainMlp, shepherd_rl::policy::pretrained::PretrainedError>,
) -> Result<PlainMlp> {
    if name == "learned" {
        Ok(shipped()?)
    } else {
        PlainMlp::from_safetensors_file(name).with_context(|| format!("loading '{name}'"))
    }
}

fn main() {
    shepherd_rl::cli::main(run);
}

fn run() -> Result<()> {
    let args = Args::parse();
    let cfg = Scenario::Cooperative2h5t.config();
    let selector = MlpSelector::new(
        load(
            &args.selector,
            shepherd_rl::policy::pretrained::cooperative_network,
        )?,
        cfg.n_hat,
        cfg.m_hat,
    )?;
    let driver = MlpDriver::new(
        load(
            &args.driver,
            shepherd_rl::policy::pretrained::driving_network,
        )?,
        cfg.model.v_max_h,
    )?;
    let tables = Mutex::new(Tables::default());
    let v = ValidationConfig {
        episodes: args.episodes,
        seed: args.seed,
        ..ValidationConfig::default()
    };
    let s = validate(
        &cfg,
        &v,
        |_| {
            (
                Recording {
                    inner: selector.clone(),
                    first: None,
                    tables: &tables,
                    local: Tables::default(),
                },
                driver.clone(),
            )
        },
        || {},
    )?;
    let t = tables.into_inner().expect("workers done");
    // The file first: a reader that closes stdout early (SIGPIPE) cannot cost it.
    if let Some(p) = &args.json {
        write_atomic(p, serde_json::to_string_pretty(&t)?.as_bytes())
            .with_context(|| format!("writing {}", p.display()))?;
    }
    println!(
        "{} episodes: success {:.1} %, tau* {}, CM {}",
        s.episodes,
        100.0 * s.success_rate,
        shepherd_rl::cli::num(s.settling_time_mean, 0),
        shepherd_rl::cli::num(s.cm.unwrap_or(f64::NAN), 3)
    );
    let total: u64 = t.by_outside.iter().map(|c| c.steps).sum();
    let row = |label: String, c: &Cell| {
        println!(
            "{label:>22}: {:>5.1} % of steps, CM {}",
            100.0 * c.steps as f64 / total.max(1) as f64,
            if c.steps > 0 {
                format!("{:.3}", c.different as f64 / c.steps as f64)
            } else {
                "-".into()
            }
        )
    };
    for (k, c) in t.by_outside.iter().enumerate() {
        row(format!("{k} targets outside"), c);
    }
    let mut lo = 0.0;
    for (e, c) in DIST_EDGES.iter().zip(&t.by_distance) {
        row(format!("herders {lo:.0}–{e:.0} apart"), c);
        lo = *e;
    }
    Ok(())
}
