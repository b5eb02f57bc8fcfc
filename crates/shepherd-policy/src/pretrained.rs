//! Networks trained by this project's own examples and shipped inside the crate
//! (`pretrained/*.safetensors`, embedded with `include_bytes!`), each with its JSON sidecar
//! (command, seed, config, git commit, episodes, wall time). No files and no libtorch at run time.
//!
//! | name | network | trained by |
//! | --- | --- | --- |
//! | `driving` | 6 → 128 → 64 → 25 | `cargo run --release --example train_driving` (two fine-tunes of one network), then their weights averaged by `--example average_networks` |
//! | `selection` | 12 → 512 → 256 → 5 (n̂ = 1, m̂ = 5) | `cargo run --release --example train_selection` |
//! | `cooperative` | 14 → 512 → 256 → 5 (n̂ = 2, m̂ = 5) | `cargo run --release --example train_cooperative` (a run, then three fine-tunes), then 33 of their checkpoints averaged by `--example average_networks` |
//! | `large_scale` | 14 → 512 → 256 → 5 (n̂ = 2, m̂ = 5) | `cargo run --release --example imitate` (DAgger imitation of the local Voronoi rule at 10 herders × 100 targets, with the shipped driver; **not the paper's method**: an option for large scale, run with the own-outside-goal sensing) |
//!
//! A network that was not shipped with this build is reported as [`PretrainedError::NotShipped`].
//!
//! ```
//! match shepherd_policy::pretrained::driver() {
//!     Ok(d) => assert_eq!(d.network().shape(), vec![6, 128, 64, 25]),
//!     Err(e) => println!("{e}"),
//! }
//! ```

use plain_mlp::PlainMlp;
use shepherd_env::{EnvError, MlpDriver, MlpSelector};
use shepherd_sim::ModelParams;

use crate::HierarchicalPolicy;

/// Errors of the shipped-network accessors.
#[derive(Debug, thiserror::Error)]
pub enum PretrainedError {
    /// This build carries no such network.
    #[error(
        "no pretrained '{0}' network was shipped with this build (train it with the matching example and commit it under crates/shepherd-policy/pretrained/)"
    )]
    NotShipped(&'static str),
    /// The embedded bytes do not load (should never happen for a released build).
    #[error(transparent)]
    Mlp(#[from] plain_mlp::MlpError),
    /// The network does not fit its role.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The policy could not be assembled.
    #[error(transparent)]
    Policy(#[from] crate::PolicyError),
}

macro_rules! shipped {
    ($cfg:ident, $name:literal) => {{
        #[cfg($cfg)]
        {
            Some((
                include_bytes!(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/pretrained/",
                    $name,
                    ".safetensors"
                ))
                .as_slice(),
                include_str!(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/pretrained/",
                    $name,
                    ".json"
                )),
            ))
        }
        #[cfg(not($cfg))]
        {
            None::<(&'static [u8], &'static str)>
        }
    }};
}

fn files(name: &'static str) -> Option<(&'static [u8], &'static str)> {
    match name {
        "driving" => shipped!(pretrained_driving, "driving"),
        "selection" => shipped!(pretrained_selection, "selection"),
        "cooperative" => shipped!(pretrained_cooperative, "cooperative"),
        "large_scale" => shipped!(pretrained_large_scale, "large_scale"),
        "multiscale" => shipped!(pretrained_multiscale, "multiscale"),
        _ => None,
    }
}

fn network(name: &'static str) -> Result<PlainMlp, PretrainedError> {
    let (bytes, _) = files(name).ok_or(PretrainedError::NotShipped(name))?;
    Ok(PlainMlp::from_safetensors_bytes(bytes)?)
}

/// Names of the networks shipped with this build.
pub fn available() -> Vec<&'static str> {
    [
        "driving",
        "selection",
        "cooperative",
        "large_scale",
        "multiscale",
    ]
    .into_iter()
    .filter(|n| files(n).is_some())
    .collect()
}

/// The JSON sidecar of a shipped network (how it was trained).
pub fn sidecar(name: &str) -> Option<&'static str> {
    match name {
        "driving" => files("driving"),
        "selection" => files("selection"),
        "cooperative" => files("cooperative"),
        "large_scale" => files("large_scale"),
        "multiscale" => files("multiscale"),
        _ => None,
    }
    .map(|(_, json)| json)
}

/// The driving network (6 → 128 → 64 → 25).
pub fn driving_network() -> Result<PlainMlp, PretrainedError> {
    network("driving")
}

/// The single-herder selection network (n̂ = 1, m̂ = 5).
pub fn selection_network() -> Result<PlainMlp, PretrainedError> {
    network("selection")
}

/// The cooperative selection network (n̂ = 2, m̂ = 5).
pub fn cooperative_network() -> Result<PlainMlp, PretrainedError> {
    network("cooperative")
}

/// The large-scale selection network (n̂ = 2, m̂ = 5; not the paper's method): trained by
/// imitation of the local Voronoi rule at 10 herders × 100 targets
/// ([`shepherd_env::Sensing::NearestOwnOutsideGoal`]), for large flocks. The paper's 2h5t
/// results are [`cooperative_network`]'s.
pub fn large_scale_network() -> Result<PlainMlp, PretrainedError> {
    network("large_scale")
}

/// The multiscale selection network (n̂ = 2, m̂ = 5; not the paper's method): trained by
/// imitation of the local Voronoi rule at 10 herders × 100 targets (as [`large_scale_network`])
/// and, on 2h5t episodes, of [`cooperative_network`]: one network for both scales. At 2h5t it
/// runs with the paper's sensing and order; at 10 × 100 with
/// [`shepherd_env::Sensing::NearestOwnOutsideGoal`] and
/// [`shepherd_env::TargetOrder::FarthestFromGoalFirst`] (what it was trained with there).
pub fn multiscale_network() -> Result<PlainMlp, PretrainedError> {
    network("multiscale")
}

/// The shipped driving controller for the paper's model (`V_max,H = 5`).
pub fn driver() -> Result<MlpDriver, PretrainedError> {
    Ok(MlpDriver::new(
        driving_network()?,
        ModelParams::default().v_max_h,
    )?)
}

/// The shipped single-herder selector.
pub fn selector() -> Result<MlpSelector, PretrainedError> {
    Ok(MlpSelector::new(selection_network()?, 1, 5)?)
}

/// The shipped cooperative selector (n̂ = 2, m̂ = 5).
pub fn cooperative_selector() -> Result<MlpSelector, PretrainedError> {
    Ok(MlpSelector::new(cooperative_network()?, 2, 5)?)
}

/// The learned two-layer policy in one call: the cooperative selector (n̂ = 2, m̂ = 5) and the
/// driving network, re-selecting every `n_w` steps — for any number of herders (≥ 2) and
/// targets (≥ 5), each herder sensing its 5 nearest targets and its nearest other herder.
pub fn hierarchical_policy(
    n_w: u64,
) -> Result<HierarchicalPolicy<MlpSelector, MlpDriver>, PretrainedError> {
    Ok(HierarchicalPolicy::new(
        cooperative_selector()?,
        driver()?,
        n_w,
        5,
        2,
    )?)
}
