//! Protocols of the paper's runs: the driving training's initial conditions, and the
//! robustness experiment's per-episode parameter draw.

use shepherd_sim::{InitialCondition, ModelParams, SimError};

use crate::rng::episode_rng;

/// The model of episode `episode` in the robustness experiment: with `rel_std`, `model`
/// perturbed by [`ModelParams::perturbed`] on the stream `(seed, episode | tag)` (a
/// [`crate::stream`] tag, so the episode's own stream is untouched); without, `None` (nominal).
///
/// ```
/// use shepherd_env::{protocol::robustness_params, stream};
/// let nominal = shepherd_sim::ModelParams::default();
/// assert_eq!(robustness_params(&nominal, None, 0, 3, stream::ROBUST_VALIDATION).unwrap(), None);
/// let a = robustness_params(&nominal, Some(0.1), 0, 3, stream::ROBUST_VALIDATION).unwrap();
/// let b = robustness_params(&nominal, Some(0.1), 0, 3, stream::ROBUST_VALIDATION).unwrap();
/// assert!(a.is_some() && a == b && a != Some(nominal));
/// assert!(robustness_params(&nominal, Some(-1.0), 0, 3, stream::ROBUST_VALIDATION).is_err());
/// ```
pub fn robustness_params(
    model: &ModelParams,
    rel_std: Option<f64>,
    seed: u64,
    episode: u64,
    tag: u64,
) -> Result<Option<ModelParams>, SimError> {
    rel_std
        .map(|rel| model.perturbed(rel, &mut episode_rng(seed, episode | tag)))
        .transpose()
}

/// Driving training: episode `e`'s target is uniform in quadrant `e mod 4` of `[−L, L]²` (so the
/// four quadrants are equally represented) and the herder uniform on the plane, independently.
/// Returns `(herder_ic, target_ic, quadrant)`.
pub fn driving_training_ics(episode: u64, l: f64) -> (InitialCondition, InitialCondition, u8) {
    let q = (episode % 4) as u8;
    (
        InitialCondition::Square { half_width: l },
        InitialCondition::Quadrant {
            quadrant: q,
            half_width: l,
        },
        q,
    )
}
