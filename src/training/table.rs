//! The validation Table of a recipe's three networks, one row and seed per stage.
//!
//! `train_all` appends these stages to its recipe ([`table_stages`]), so that each row starts
//! as soon as the networks it validates exist: the 1h1t rows once the driving network is
//! chosen, the 2h5t rows once the cooperative network is averaged, both while the 1h5t
//! selection stage (the recipe's longest) is still training beside them. Each stage is one
//! `validate` run ([`TableRowArgs::command`] is its command line) and writes its row as JSON.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::recipe::{Stage, Task};
use crate::dqn::checkpoint::write_atomic;
use crate::env::plain_mlp::PlainMlp;
use crate::env::{
    FirstVisible, MlpDriver, MlpSelector, Scenario, ValidationConfig, ValidationSummary, validate,
};
use crate::model_args::ModelArgs;

/// A row of the Table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TableRowKind {
    /// 1h1t, the driving network with the first (only) target.
    Driving,
    /// 1h5t (1h m t with `--targets m`), the selection network.
    Selection,
    /// 2h5t, the cooperative network.
    Cooperative,
    /// 2h5t with V_max,T, σ, c and λ drawn per episode from N(μ, (0.1 μ)²) (the paper's
    /// robustness row, `validate --robust`).
    Robustness,
}

impl TableRowKind {
    /// The four rows, in the Table's order.
    pub const ALL: [TableRowKind; 4] = [
        TableRowKind::Driving,
        TableRowKind::Selection,
        TableRowKind::Cooperative,
        TableRowKind::Robustness,
    ];

    fn scenario(self) -> Scenario {
        match self {
            TableRowKind::Driving => Scenario::Driving1h1t,
            TableRowKind::Selection => Scenario::Selection1h5t,
            TableRowKind::Cooperative | TableRowKind::Robustness => Scenario::Cooperative2h5t,
        }
    }

    /// The recipe stage whose network the row's selector is (none for 1h1t).
    fn selector_stage(self) -> Option<&'static str> {
        match self {
            TableRowKind::Driving => None,
            TableRowKind::Selection => Some("selection"),
            TableRowKind::Cooperative | TableRowKind::Robustness => Some("cooperative"),
        }
    }

    fn name(self) -> &'static str {
        match self {
            TableRowKind::Driving => "driving",
            TableRowKind::Selection => "selection",
            TableRowKind::Cooperative => "cooperative",
            TableRowKind::Robustness => "robustness",
        }
    }

    fn goal(self) -> &'static str {
        match self {
            TableRowKind::Driving => "100 %, τ* ≤ 682",
            TableRowKind::Selection => "≥ 95 %",
            TableRowKind::Cooperative => "100 %, τ* ≤ 3197, CM ≥ 0.9",
            TableRowKind::Robustness => "≥ 99.8 %",
        }
    }

    /// The row's label, with the selection networks' number of targets `m`.
    fn label(self, m: usize) -> String {
        match self {
            TableRowKind::Driving => "1h1t driving".into(),
            TableRowKind::Selection => format!("1h{m}t selection"),
            TableRowKind::Cooperative => format!("2h{m}t cooperative"),
            TableRowKind::Robustness => format!("2h{m}t robustness"),
        }
    }
}

/// One Table row on one seed: a `validate` run of a recipe's networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableRowArgs {
    /// Which row.
    pub row: TableRowKind,
    /// The driving network.
    pub driver: PathBuf,
    /// The selection network (every row but 1h1t).
    pub selector: Option<PathBuf>,
    /// Validation seed.
    pub seed: u64,
    /// Validation episodes.
    pub episodes: u64,
    /// Worker threads (the row does not depend on them).
    pub threads: usize,
    /// Targets m of the selection rows (default: the paper's 5).
    pub targets: Option<usize>,
    /// The model the networks were trained for.
    pub model: ModelArgs,
    /// Where the row is written (JSON, a [`TableRow`]).
    pub out: PathBuf,
}

/// A row's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    /// Its label (`1h1t driving`, `1h5t selection`, …).
    pub row: String,
    /// Validation seed.
    pub seed: u64,
    /// The paper's goal for it.
    pub goal: String,
    /// Fraction of successful episodes.
    pub success_rate: f64,
    /// Mean settling time τ* of the successful episodes (none if none succeeded).
    pub settling_time_mean: Option<f64>,
    /// Mean cooperation metric (2h rows).
    pub cm: Option<f64>,
    /// Episodes.
    pub episodes: u64,
}

impl TableRow {
    /// `1h5t selection      seed 0: success 96.5 %, τ* 4120, CM – (1000 episodes; goal ≥ 95 %)`.
    pub fn line(&self) -> String {
        format!(
            "{:<18} seed {}: success {:.1} %, τ* {}, CM {} ({} episodes; goal {})",
            self.row,
            self.seed,
            100.0 * self.success_rate,
            self.settling_time_mean
                .map_or("–".into(), |t| format!("{t:.0}")),
            self.cm.map_or("–".into(), |c| format!("{c:.3}")),
            self.episodes,
            self.goal
        )
    }
}

impl TableRowArgs {
    /// The equivalent `validate` command line (with `--targets m` above 5, `validate` keeps
    /// m̂ = 5 where the Table, like the trainers, senses m̂ = m).
    pub fn command(&self) -> String {
        let mut argv = vec![
            "validate".to_string(),
            "--scenario".into(),
            self.row.scenario().name().into(),
            "--driver".into(),
            self.driver.display().to_string(),
        ];
        if let Some(s) = &self.selector {
            argv.extend(["--selector".into(), s.display().to_string()]);
        }
        if self.row.scenario() != Scenario::Driving1h1t
            && let Some(m) = self.targets
        {
            argv.extend(["--targets".into(), m.to_string()]);
        }
        if self.row == TableRowKind::Robustness {
            argv.push("--robust".into());
        }
        argv.extend(self.model.to_flags());
        argv.extend([
            "--episodes".into(),
            self.episodes.to_string(),
            "--seed".into(),
            self.seed.to_string(),
            "--threads".into(),
            self.threads.to_string(),
            "--json".into(),
            self.out.display().to_string(),
        ]);
        argv.join(" ")
    }
}

/// The Table's stages for a recipe written into `out` whose networks are the stages
/// `driving`, `selection` and `cooperative` (both recipes'): every row of
/// [`TableRowKind::ALL`] on every seed, `episodes` each, named `table-<row>-s<seed>`.
pub fn table_stages(
    out: &Path,
    seeds: &[u64],
    episodes: u64,
    threads: usize,
    targets: Option<usize>,
    model: &ModelArgs,
) -> Vec<Stage> {
    let mut stages = Vec::new();
    for &seed in seeds {
        for row in TableRowKind::ALL {
            let name = format!("table-{}-s{seed}", row.name());
            let selector = row
                .selector_stage()
                .map(|s| out.join(s).join(format!("{s}.safetensors")));
            let args = TableRowArgs {
                row,
                driver: out.join("driving").join("driving.safetensors"),
                selector,
                seed,
                episodes,
                threads,
                targets,
                model: model.clone(),
                out: out.join(&name).join("row.json"),
            };
            let mut needs = vec!["driving".to_string()];
            needs.extend(row.selector_stage().map(String::from));
            stages.push(Stage {
                name,
                needs,
                command: args.command(),
                task: Task::Table(Box::new(args)),
            });
        }
    }
    stages
}

/// Whether `stage` is one of [`table_stages`].
pub fn is_table_stage(stage: &Stage) -> bool {
    matches!(stage.task, Task::Table(_))
}

/// Runs one row and writes it to `args.out`; returns it.
pub fn table_row(args: &TableRowArgs) -> Result<TableRow> {
    let scenario = args.row.scenario();
    let mut cfg = scenario.config();
    cfg.model = args.model.apply(cfg.model)?;
    let m = args.targets.unwrap_or(cfg.targets);
    if scenario != Scenario::Driving1h1t {
        cfg.targets = m;
        cfg.m_hat = m;
    }
    let v = ValidationConfig {
        episodes: args.episodes,
        seed: args.seed,
        robust: (args.row == TableRowKind::Robustness).then_some(0.1),
        threads: args.threads,
        ..ValidationConfig::default()
    };
    let load = |p: &Path| {
        PlainMlp::from_safetensors_file(p).with_context(|| format!("reading {}", p.display()))
    };
    let driver = MlpDriver::new(load(&args.driver)?, cfg.model.v_max_h)?;
    let s: ValidationSummary = match &args.selector {
        None => validate(&cfg, &v, |_| (FirstVisible, driver.clone()), || {})?,
        Some(p) => {
            let sel = MlpSelector::new(load(p)?, cfg.n_hat, cfg.m_hat)?;
            // A plain learned pair: `validate` runs it in lockstep.
            validate(&cfg, &v, |_| (sel.clone(), driver.clone()), || {})?
        }
    };
    let row = TableRow {
        row: args.row.label(m),
        seed: args.seed,
        goal: args.row.goal().into(),
        success_rate: s.success_rate,
        settling_time_mean: s
            .settling_time_mean
            .is_finite()
            .then_some(s.settling_time_mean),
        cm: s.cm,
        episodes: s.episodes,
    };
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_atomic(&args.out, &serde_json::to_vec_pretty(&row)?)?;
    Ok(row)
}

/// Reads a row [`table_row`] wrote.
pub fn read_row(path: &Path) -> Result<TableRow> {
    super::read_json(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_and_seed_is_a_stage_that_waits_only_for_its_own_networks() {
        let out = Path::new("runs/x");
        let model = ModelArgs {
            sigma: Some(0.8),
            ..ModelArgs::default()
        };
        let stages = table_stages(out, &[0, 2], 50, 1, Some(4), &model);
        assert_eq!(stages.len(), 8);
        assert!(stages.iter().all(is_table_stage));
        let find = |n: &str| stages.iter().find(|s| s.name == n).unwrap();
        assert_eq!(find("table-driving-s0").needs, ["driving"]);
        assert_eq!(find("table-selection-s2").needs, ["driving", "selection"]);
        assert_eq!(
            find("table-robustness-s2").needs,
            ["driving", "cooperative"]
        );
        let c = &find("table-robustness-s2").command;
        for part in [
            "validate --scenario 2h5t",
            "--selector runs/x/cooperative/cooperative.safetensors",
            "--targets 4",
            "--robust",
            "--sigma 0.8",
            "--episodes 50 --seed 2",
            "--json runs/x/table-robustness-s2/row.json",
        ] {
            assert!(c.contains(part), "{part} in {c}");
        }
        let d = &find("table-driving-s0").command;
        assert!(!d.contains("--selector") && !d.contains("--targets"), "{d}");
        assert_eq!(TableRowKind::Selection.label(4), "1h4t selection");
    }
}
