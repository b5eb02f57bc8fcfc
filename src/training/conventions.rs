//! The DQN conventions the paper leaves open, as trainer flags shared by every trainer:
//! ours by default, the paper authors' agent's (RMSprop, minibatches without replacement, ε
//! and target copies counted in gradient steps; `../shared/reference/authors-policies/
//! README.md`) on request, e.g. by `train_all --recipe paper`.

use serde::{Deserialize, Serialize};

use crate::dqn::{DqnConfig, ExplorationClock, LossKind, OptimizerKind, ReplaySampling};

/// Optimiser, replay sampling and ε clock (flattened into each trainer's flags).
#[derive(clap::Args, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AgentConventions {
    /// Optimiser: adam (our choice; the paper does not say) or rmsprop (the paper authors'
    /// agent), PyTorch's default hyperparameters either way.
    #[arg(long, default_value = "adam")]
    pub optimizer: String,
    /// Minibatches with-replacement (Stable-Baselines3) or without-replacement (the authors'
    /// agent).
    #[arg(long, default_value = "with-replacement")]
    pub replay_sampling: String,
    /// What ticks the ε schedule: observations (every decision) or gradient-steps (the
    /// authors' agent).
    #[arg(long, default_value = "observations")]
    pub exploration_clock: String,
}

impl Default for AgentConventions {
    fn default() -> Self {
        AgentConventions {
            optimizer: "adam".into(),
            replay_sampling: "with-replacement".into(),
            exploration_clock: "observations".into(),
        }
    }
}

impl AgentConventions {
    /// Sets these conventions in `cfg`; an unknown name is an error naming its flag.
    ///
    /// ```
    /// use shepherd_rl::training::conventions::AgentConventions;
    /// let mut cfg = shepherd_rl::dqn::DqnConfig::default();
    /// let authors = AgentConventions { optimizer: "rmsprop".into(), ..Default::default() };
    /// authors.apply(&mut cfg).unwrap();
    /// assert_eq!(cfg.optimizer, shepherd_rl::dqn::OptimizerKind::RmsProp);
    /// let bad = AgentConventions { optimizer: "sgd".into(), ..Default::default() };
    /// assert!(bad.apply(&mut cfg).unwrap_err().to_string().contains("--optimizer"));
    /// ```
    pub fn apply(&self, cfg: &mut DqnConfig) -> anyhow::Result<()> {
        cfg.optimizer = match self.optimizer.as_str() {
            "adam" => OptimizerKind::Adam,
            "rmsprop" => OptimizerKind::RmsProp,
            other => anyhow::bail!("unknown --optimizer '{other}' (adam or rmsprop)"),
        };
        cfg.replay_sampling = match self.replay_sampling.as_str() {
            "with-replacement" => ReplaySampling::WithReplacement,
            "without-replacement" => ReplaySampling::WithoutReplacement,
            other => anyhow::bail!(
                "unknown --replay-sampling '{other}' (with-replacement or without-replacement)"
            ),
        };
        cfg.exploration_clock = match self.exploration_clock.as_str() {
            "observations" => ExplorationClock::Observations,
            "gradient-steps" => ExplorationClock::GradientSteps,
            other => anyhow::bail!(
                "unknown --exploration-clock '{other}' (observations or gradient-steps)"
            ),
        };
        Ok(())
    }
}

/// The trainers' `--loss` (mse or huber).
pub(crate) fn loss(name: &str) -> anyhow::Result<LossKind> {
    match name {
        "mse" => Ok(LossKind::Mse),
        "huber" => Ok(LossKind::Huber),
        other => anyhow::bail!("unknown --loss '{other}' (mse or huber)"),
    }
}

/// The trainers' `--target-update-interval` C: at least 1, and a `usize`.
pub(crate) fn target_update_interval(c: u64) -> anyhow::Result<usize> {
    if c == 0 {
        anyhow::bail!("--target-update-interval must be >= 1 (the target network's period), got 0");
    }
    usize::try_from(c)
        .map_err(|_| anyhow::anyhow!("--target-update-interval does not fit this machine's usize"))
}

impl AgentConventions {
    /// `config` with these conventions set ([`AgentConventions::apply`]) and checked
    /// ([`DqnConfig::validate`]): the last step of each trainer's `dqn_config`.
    pub(crate) fn finish(&self, mut config: DqnConfig) -> anyhow::Result<DqnConfig> {
        use anyhow::Context as _;
        self.apply(&mut config)?;
        config
            .validate()
            .context("the DQN configuration these flags give")?;
        Ok(config)
    }
}
