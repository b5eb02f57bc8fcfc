//! Per-episode records and trajectory capture.

use serde::{Deserialize, Serialize};
use shepherd_sim::State;

/// Decimated positions of every agent, for plots.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Capture every this many steps (state 0 and the last state always included).
    pub every: u64,
    /// Step index of each frame.
    pub steps: Vec<u64>,
    /// Herder positions per frame.
    pub herders: Vec<Vec<[f64; 2]>>,
    /// Target positions per frame.
    pub targets: Vec<Vec<[f64; 2]>>,
}

impl Trajectory {
    /// An empty capture with decimation `every` (≥ 1).
    pub fn new(every: u64) -> Self {
        Trajectory {
            every: every.max(1),
            ..Default::default()
        }
    }

    /// Records state `k` if due (or if `force`).
    pub fn record(&mut self, k: u64, state: &State, force: bool) {
        if (k.is_multiple_of(self.every) || force) && self.steps.last() != Some(&k) {
            self.steps.push(k);
            self.herders
                .push(state.herders.iter().map(|p| [p.x, p.y]).collect());
            self.targets
                .push(state.targets.iter().map(|p| [p.x, p.y]).collect());
        }
    }
}

/// What one episode did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Episode index.
    pub episode: u64,
    /// A finite settling time exists.
    pub success: bool,
    /// `τ*` in steps, if successful.
    pub settling_time: Option<u64>,
    /// Cooperative metric (`None` for one herder).
    pub cm: Option<f64>,
    /// Steps simulated.
    pub steps: u64,
    /// Sum of the rewards.
    pub cumulative_reward: f64,
    /// Target switches, summed over the herders: the steps at which a herder pursued another
    /// target than at its previous step with a target (keeping the same one, or pursuing none,
    /// is not a switch). With `n_w = 1` a herder that alternates between two targets switches
    /// almost every step: the chattering that stalls a push. Records written before this field
    /// existed read as 0.
    #[serde(default)]
    pub target_switches: u64,
    /// Decimated trajectory, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<Trajectory>,
}
