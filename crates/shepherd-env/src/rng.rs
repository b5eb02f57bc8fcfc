//! Per-episode random streams.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The RNG of episode `index` under `seed`: ChaCha8 keyed by `seed`, on stream `index`.
/// Episodes are independent and any subset reruns identically, in any order or thread.
///
/// ```
/// use rand::Rng;
/// let a: u64 = shepherd_env::episode_rng(7, 3).random();
/// let b: u64 = shepherd_env::episode_rng(7, 3).random();
/// assert_eq!(a, b);
/// assert_ne!(a, shepherd_env::episode_rng(7, 4).random::<u64>());
/// ```
pub fn episode_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// Stream tags: OR-ed into an episode index to give a second, independent stream for the same
/// episode, so drawing extra randomness never shifts the episode's own stream (its initial
/// conditions and noise). Episode indices stay below `1 << 61`.
pub mod stream {
    /// The robustness experiment's parameter draw in validation: `(seed, i | ROBUST_VALIDATION)`.
    pub const ROBUST_VALIDATION: u64 = 1 << 63;
    /// The selection trainers' `--robust-training` parameter draw: `(seed, episode | ROBUST_TRAINING)`.
    pub const ROBUST_TRAINING: u64 = 1 << 62;
    /// `train_driving --start-states`: which recorded state an episode starts from.
    pub const START_STATE: u64 = 1 << 61;
    /// The selection trainers' `--behaviour-init-episodes` exploration draws:
    /// `(seed, episode | BEHAVIOUR)`.
    pub const BEHAVIOUR: u64 = (1 << 62) | (1 << 61);
    /// `es_finetune`'s weight perturbations: `(seed, (iteration · population + k) | PERTURBATION)`.
    pub const PERTURBATION: u64 = (1 << 63) | (1 << 61);
    /// `imitate`'s data-collection episodes: `(seed, (round · E + e) | IMITATION)` per scenario
    /// (the scenario's index in bits 56..60).
    pub const IMITATION: u64 = (1 << 63) | (1 << 62);
}
