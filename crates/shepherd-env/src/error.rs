//! Typed errors of the environments.

use shepherd_sim::SimError;

/// Everything that can go wrong when building or stepping an environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The simulator rejected parameters or inputs.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A configuration field is invalid.
    #[error("invalid `{field}`: {reason}")]
    Config {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// An action is out of range.
    #[error("action {action} is out of range (0..{n_actions})")]
    Action {
        /// Given action.
        action: usize,
        /// Number of actions.
        n_actions: usize,
    },
    /// The number of actions does not match the number of herders.
    #[error("expected {expected} actions (one per herder), got {got}")]
    ActionCount {
        /// Herders.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// `step` was called before `reset` or after the episode ended.
    #[error("step called on an environment that needs reset")]
    NeedsReset,
    /// A learned controller's network does not fit its inputs/outputs.
    #[error("network shape: {0}")]
    Network(String),
    /// The plain-Rust MLP failed (loading or forward).
    #[error(transparent)]
    Mlp(#[from] plain_mlp::MlpError),
}

pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> EnvError {
    EnvError::Config {
        field,
        reason: reason.into(),
    }
}

/// The checks both environments' configurations share: the model, both initial laws (valid,
/// inside the domain), a horizon and a settling window of at least one step.
pub(crate) fn check_episode_setup(
    model: &shepherd_sim::ModelParams,
    herder_ic: &shepherd_sim::InitialCondition,
    target_ic: &shepherd_sim::InitialCondition,
    horizon: u64,
    settle_steps: u64,
) -> Result<(), EnvError> {
    model.validate()?;
    herder_ic.validate()?;
    target_ic.validate()?;
    ic_inside_domain("herder_ic", herder_ic, model)?;
    ic_inside_domain("target_ic", target_ic, model)?;
    if horizon == 0 {
        return Err(config("horizon", "must be > 0"));
    }
    if settle_steps == 0 {
        return Err(config("settle_steps", "must be > 0"));
    }
    Ok(())
}

/// Refuses an initial-condition law that can draw positions outside a clamped domain
/// `[−l, l]²` (they would be clamped in silence at the first step).
pub(crate) fn ic_inside_domain(
    field: &'static str,
    ic: &shepherd_sim::InitialCondition,
    model: &shepherd_sim::ModelParams,
) -> Result<(), EnvError> {
    let extent = ic.max_coordinate();
    if model.boundary == shepherd_sim::Boundary::Clamp && extent > model.l {
        return Err(config(
            field,
            format!(
                "draws positions up to {extent} from the goal, outside the domain's half-width l = {}",
                model.l
            ),
        ));
    }
    Ok(())
}
