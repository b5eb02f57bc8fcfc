//! Weight averaging ("model soup") as a library call; `examples/average_networks.rs` is its
//! command line.
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use serde::Deserialize;
use serde::Serialize;

use super::{read_json, safetensors_bytes};
use crate::dqn::checkpoint::write_atomic;
use crate::env::plain_mlp::PlainMlp;
use crate::provenance::Provenance;

/// What to average and where to write it.
#[derive(Parser, Debug, Clone, Serialize, Deserialize)]
#[command(about = "Average the weights of networks of one shape (a model soup)")]
pub struct AverageArgs {
    /// The networks (safetensors, same shape; ours or the authors' layer naming).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Where to write the mean network.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write it and its sidecar here as `<name>.safetensors` + `<name>.json`.
    #[arg(long)]
    pub ship_to: Option<PathBuf>,
    /// Further sidecars to keep with the result (e.g. of the networks the inputs were
    /// fine-tuned from, or of the driver they were trained with), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub lineage: Vec<PathBuf>,
    /// Base name with `--ship-to` (default: the stem of `--out`).
    #[arg(long)]
    pub name: Option<String>,
}

#[derive(Serialize)]
struct Input {
    path: PathBuf,
    bytes: usize,
    /// The input's own sidecar (a key of `sidecars`), when one was found.
    sidecar: Option<PathBuf>,
}

/// `run.json` in the network's folder, else `<stem>.json` beside it.
fn sidecar_of(path: &Path) -> Option<PathBuf> {
    [path.with_file_name("run.json"), path.with_extension("json")]
        .into_iter()
        .find(|c| c.is_file())
}

/// The `main` of `examples/average_networks.rs`.
pub fn cli_main() -> Result<()> {
    let args = AverageArgs::parse();
    let out = average_networks(&args)?;
    println!("{out}");
    Ok(())
}

/// Writes the element-wise mean of `args.inputs` to `args.out` with its sidecar (see the
/// example's docs); returns a one-line summary.
pub fn average_networks(args: &AverageArgs) -> Result<String> {
    let provenance = Provenance::capture();
    let start = Instant::now();
    let mut nets = Vec::new();
    let mut inputs = Vec::new();
    // Each sidecar once (checkpoints of one run share their run.json).
    let mut sidecars = BTreeMap::new();
    for p in &args.inputs {
        let bytes = fs::read(p).with_context(|| format!("reading {}", p.display()))?;
        nets.push(
            PlainMlp::from_safetensors_bytes(&bytes)
                .with_context(|| format!("loading {}", p.display()))?,
        );
        let sidecar = sidecar_of(p);
        if let Some(c) = sidecar.as_ref().filter(|c| !sidecars.contains_key(*c)) {
            sidecars.insert(c.clone(), read_json::<serde_json::Value>(c)?);
        }
        inputs.push(Input {
            path: p.clone(),
            bytes: bytes.len(),
            sidecar,
        });
    }
    for c in &args.lineage {
        sidecars.insert(c.clone(), read_json::<serde_json::Value>(c)?);
    }
    let mean = PlainMlp::average(&nets)?;
    let weights = safetensors_bytes(&mean)?;

    // The training summary of every input run, by its sidecar: what a trainer's sidecar has at
    // the top level, so every shipped sidecar answers "seed, episodes, config" the same way.
    let per_run = |key: &str| -> BTreeMap<PathBuf, serde_json::Value> {
        inputs
            .iter()
            .filter_map(|i| i.sidecar.as_ref())
            .filter_map(|c| Some((c.clone(), sidecars.get(c)?.get(key)?.clone())))
            .collect()
    };

    #[derive(Serialize)]
    struct Sidecar<'a> {
        what: String,
        provenance: &'a Provenance,
        shape: Vec<usize>,
        inputs: &'a [Input],
        /// Per input run (keyed by its sidecar): its seed, episodes, configs and wall time.
        seed: BTreeMap<PathBuf, serde_json::Value>,
        episodes: BTreeMap<PathBuf, serde_json::Value>,
        dqn_config: BTreeMap<PathBuf, serde_json::Value>,
        env_config: BTreeMap<PathBuf, serde_json::Value>,
        training_wall_s: BTreeMap<PathBuf, serde_json::Value>,
        sidecars: &'a BTreeMap<PathBuf, serde_json::Value>,
        /// Seconds this averaging took.
        wall_s: f64,
    }
    let sidecar = Sidecar {
        what: format!(
            "element-wise mean of the weights of {} networks (examples/average_networks.rs)",
            nets.len()
        ),
        provenance: &provenance,
        shape: mean.shape(),
        inputs: &inputs,
        seed: per_run("seed"),
        episodes: per_run("episodes"),
        dqn_config: per_run("dqn_config"),
        env_config: per_run("env_config"),
        training_wall_s: per_run("wall_s"),
        sidecars: &sidecars,
        wall_s: start.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&sidecar)?;
    let dir = args
        .out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(dir)?;
    let stem = args
        .out
        .file_stem()
        .and_then(|s| s.to_str())
        .context("--out needs a file name")?
        .to_string();
    write_atomic(&args.out, &weights)?;
    write_atomic(&args.out.with_extension("json"), json.as_bytes())?;
    if let Some(ship) = &args.ship_to {
        let name = args.name.clone().unwrap_or(stem);
        fs::create_dir_all(ship)?;
        write_atomic(&ship.join(format!("{name}.safetensors")), &weights)?;
        write_atomic(&ship.join(format!("{name}.json")), json.as_bytes())?;
    }
    Ok(format!(
        "mean of {} networks {:?} -> {} ({} bytes)",
        nets.len(),
        mean.shape(),
        args.out.display(),
        weights.len()
    ))
}
