//! The cooperative metric `CM`.

use serde::{Deserialize, Serialize};

/// Accumulates `CM`, the paper's "proportion of steps in an episode during which herders choose
/// to pursue different targets".
///
/// Per step, with `n` herders of which some pursue a target (`None` = pursuing nothing):
/// `CM_k = (n − 1 − collisions)/(n − 1)`, where `collisions = (#pursuing) − (#distinct targets)`.
/// For `n = 2` this is 1 when they chase different targets (or one chases nothing) and 0 when
/// they chase the same one; for `n > 2` it equals `(distinct − 1)/(n − 1)` whenever every herder
/// pursues something. `CM` is the mean over steps; undefined (`None`) for `n < 2`.
///
/// ```
/// use shepherd_env::CooperationTracker;
/// let mut cm = CooperationTracker::default();
/// cm.observe(&[Some(0), Some(1)]);
/// cm.observe(&[Some(2), Some(2)]);
/// assert_eq!(cm.value(), Some(0.5));
/// ```
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CooperationTracker {
    sum: f64,
    steps: u64,
}

impl CooperationTracker {
    /// Records one step's choices (one entry per herder).
    pub fn observe(&mut self, choices: &[Option<usize>]) {
        if let Some(v) = Self::step_value(choices) {
            self.sum += v;
            self.steps += 1;
        }
    }

    /// One step's `CM_k` for these choices (`None` for fewer than two herders).
    ///
    /// ```
    /// use shepherd_env::CooperationTracker;
    /// assert_eq!(CooperationTracker::step_value(&[Some(3), Some(3)]), Some(0.0));
    /// assert_eq!(CooperationTracker::step_value(&[Some(3), None]), Some(1.0));
    /// assert_eq!(CooperationTracker::step_value(&[Some(1), Some(1), Some(2)]), Some(0.5));
    /// assert_eq!(CooperationTracker::step_value(&[Some(1)]), None);
    /// ```
    pub fn step_value(choices: &[Option<usize>]) -> Option<f64> {
        let n = choices.len();
        if n < 2 {
            return None;
        }
        let mut pursuing = 0usize;
        let mut distinct = 0usize;
        for (i, c) in choices.iter().enumerate() {
            if let Some(t) = c {
                pursuing += 1;
                if !choices[..i].contains(&Some(*t)) {
                    distinct += 1;
                }
            }
        }
        let collisions = pursuing - distinct;
        Some((n - 1 - collisions) as f64 / (n - 1) as f64)
    }

    /// Mean over the observed steps (`None` before any step, or for a single herder).
    pub fn value(&self) -> Option<f64> {
        (self.steps > 0).then(|| self.sum / self.steps as f64)
    }
}
