//! Choosing a driving network among candidates by a large greedy evaluation, as a library call;
//! `examples/select_driver.rs` is its command line.
//!
//! The driving network's rare failures (a herder stalling on top of a far target, or a target
//! slipping out of the goal region at the end) happen in about 1 to 40 of 10,000 1h1t episodes,
//! too few for a trainer's 1000-episode evaluation to tell candidates apart. `select_driver`
//! validates every candidate on many episodes of a seed apart from the validation seeds (0–99)
//! and the trainers' evaluation seed (1,000,000), and keeps the one with the fewest failures
//! (ties: the lower mean settling time, then the earlier candidate).
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use serde::{Deserialize, Serialize};

use crate::dqn::checkpoint::write_atomic;
use crate::env::plain_mlp::PlainMlp;
use crate::env::{FirstVisible, MlpDriver, Scenario, ValidationConfig, validate};
use crate::provenance::Provenance;

/// What to choose among and how.
#[derive(Parser, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[command(about = "Keep the driving network with the fewest 1h1t failures among candidates")]
pub struct SelectDriverArgs {
    /// The candidate driving networks (safetensors, 6-…-25).
    #[arg(required = true)]
    pub candidates: Vec<PathBuf>,
    /// Where to write the chosen network (and `<stem>.json` beside it: every candidate's
    /// evaluation and the chosen one's own sidecar).
    #[arg(long)]
    pub out: PathBuf,
    /// 1h1t episodes per candidate.
    #[arg(long, default_value_t = 10_000)]
    pub episodes: u64,
    /// Seed of the evaluation episodes (apart from validation seeds 0–99 and the trainers'
    /// evaluation seed 1,000,000).
    #[arg(long, default_value_t = 2_000_000)]
    pub seed: u64,
    /// Worker threads (the choice does not depend on them).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub model: crate::model_args::ModelArgs,
}

/// One candidate's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateEvaluation {
    /// The candidate.
    pub path: PathBuf,
    /// Episodes that failed.
    pub failures: u64,
    /// Success rate.
    pub success_rate: f64,
    /// Mean settling time of the successful episodes (steps).
    pub settling_time_mean: f64,
}

/// The `main` of `examples/select_driver.rs`.
pub fn cli_main() -> Result<()> {
    let args = SelectDriverArgs::parse();
    println!("{}", select_driver(&args)?);
    Ok(())
}

/// Evaluates every candidate, writes the chosen one to `args.out` with its sidecar, and
/// returns a one-line summary.
pub fn select_driver(args: &SelectDriverArgs) -> Result<String> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    let provenance = Provenance::capture();
    let start = Instant::now();
    let mut cfg = Scenario::Driving1h1t.config();
    cfg.model = args.model.apply(cfg.model)?;
    let v_max_h = cfg.model.v_max_h;
    let v = ValidationConfig {
        episodes: args.episodes,
        seed: args.seed,
        threads: args.threads,
        ..ValidationConfig::default()
    };
    let mut evaluations = Vec::new();
    for p in &args.candidates {
        let mlp = PlainMlp::from_safetensors_file(p)
            .with_context(|| format!("loading {}", p.display()))?;
        let driver = MlpDriver::new(mlp, v_max_h)
            .with_context(|| format!("{} is not a driving network", p.display()))?;
        let s = validate(&cfg, &v, |_| (FirstVisible, driver.clone()), || {})?;
        evaluations.push(CandidateEvaluation {
            path: p.clone(),
            failures: s.episodes - s.successes,
            success_rate: s.success_rate,
            settling_time_mean: s.settling_time_mean,
        });
    }
    let best = choose(&evaluations);
    let chosen = &evaluations[best];
    let bytes =
        fs::read(&chosen.path).with_context(|| format!("reading {}", chosen.path.display()))?;
    let own_sidecar = chosen.path.with_extension("json");
    let lineage: Option<serde_json::Value> = match fs::read_to_string(&own_sidecar) {
        Ok(t) => Some(
            serde_json::from_str(&t)
                .with_context(|| format!("parsing {}", own_sidecar.display()))?,
        ),
        Err(_) => None,
    };
    #[derive(Serialize)]
    struct Sidecar<'a> {
        what: String,
        provenance: &'a Provenance,
        args: &'a SelectDriverArgs,
        evaluations: &'a [CandidateEvaluation],
        chosen: &'a Path,
        /// The chosen network's own sidecar (`<stem>.json` beside it), when it has one.
        chosen_sidecar: Option<serde_json::Value>,
        wall_s: f64,
    }
    let sidecar = Sidecar {
        what: format!(
            "the candidate with the fewest failures in {} 1h1t episodes of seed {} \
             (examples/select_driver.rs)",
            args.episodes, args.seed
        ),
        provenance: &provenance,
        args,
        evaluations: &evaluations,
        chosen: &chosen.path,
        chosen_sidecar: lineage,
        wall_s: start.elapsed().as_secs_f64(),
    };
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir)?;
    }
    write_atomic(&args.out, &bytes)?;
    write_atomic(
        &args.out.with_extension("json"),
        serde_json::to_string_pretty(&sidecar)?.as_bytes(),
    )?;
    let each: Vec<String> = evaluations
        .iter()
        .map(|e| format!("{} {} failures", e.path.display(), e.failures))
        .collect();
    Ok(format!(
        "{} of {} episodes each -> chose {} -> {}",
        each.join(", "),
        args.episodes,
        chosen.path.display(),
        args.out.display()
    ))
}

/// The index of the candidate with the fewest failures; ties go to the lower mean settling
/// time (NaN, no success at all, counts as the highest), then to the earlier candidate.
pub fn choose(evaluations: &[CandidateEvaluation]) -> usize {
    let key = |e: &CandidateEvaluation| {
        let tau = if e.settling_time_mean.is_nan() {
            f64::INFINITY
        } else {
            e.settling_time_mean
        };
        (e.failures, tau)
    };
    let mut best = 0;
    for (i, e) in evaluations.iter().enumerate().skip(1) {
        let (f, t) = key(e);
        let (bf, bt) = key(&evaluations[best]);
        if f < bf || (f == bf && t < bt) {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(failures: u64, tau: f64) -> CandidateEvaluation {
        CandidateEvaluation {
            path: PathBuf::new(),
            failures,
            success_rate: 0.0,
            settling_time_mean: tau,
        }
    }

    #[test]
    fn fewest_failures_then_lowest_settling_time_then_first() {
        assert_eq!(choose(&[e(3, 500.0), e(0, 600.0), e(1, 400.0)]), 1);
        assert_eq!(choose(&[e(2, 500.0), e(2, 490.0)]), 1);
        assert_eq!(choose(&[e(2, 500.0), e(2, 500.0)]), 0);
        assert_eq!(choose(&[e(0, f64::NAN), e(0, 900.0)]), 1);
    }
}
