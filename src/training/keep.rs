//! Which of a training run's greedy evaluations is kept (`--eval-keep`): the fastest of the
//! most successful (the rule of every shipped stage), or the most cooperative of those that
//! succeed often enough (a rule for the CM goal; not in the paper, which reports no rule).

use serde::{Deserialize, Serialize};

/// One greedy evaluation of a network, as the keep rule compares them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalScore {
    /// Fraction of the evaluation's episodes that succeeded.
    pub success_rate: f64,
    /// Mean settling time τ\* over the successes (∞ when none succeeded).
    pub settling_time: f64,
    /// Mean cooperative metric CM over the episodes (`None` with one herder).
    pub cm: Option<f64>,
}

/// The rule by which a trainer keeps one of its greedy evaluations' networks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EvalKeep {
    /// The highest success rate, then the lowest mean τ\* (every shipped stage's rule).
    #[default]
    Fastest,
    /// Among the evaluations whose success rate reaches the trainer's minimum
    /// (`--eval-keep-min-success`, by default every episode), the highest mean CM, then the
    /// lowest τ\*; any of them beats every other evaluation, which are ranked as
    /// [`EvalKeep::Fastest`] ranks them (so a run that never reaches the minimum still keeps
    /// its best). An evaluation without CM (one herder) never reaches it.
    MostCooperative,
}

impl EvalKeep {
    /// Whether `new` is to be kept instead of `old` (ties keep `old`, the earlier one).
    ///
    /// ```
    /// use shepherd_rl::training::keep::{EvalKeep, EvalScore};
    ///
    /// let early = EvalScore { success_rate: 1.0, settling_time: 1800.0, cm: Some(0.60) };
    /// let late = EvalScore { success_rate: 1.0, settling_time: 2200.0, cm: Some(0.93) };
    /// let slip = EvalScore { success_rate: 0.99, settling_time: 2100.0, cm: Some(0.95) };
    /// assert!(!EvalKeep::Fastest.prefers(&late, &early, 1.0));
    /// assert!(EvalKeep::MostCooperative.prefers(&late, &early, 1.0));
    /// // One failure in 100 keeps it below a minimum of 100 %, not below 99 %.
    /// assert!(!EvalKeep::MostCooperative.prefers(&slip, &late, 1.0));
    /// assert!(EvalKeep::MostCooperative.prefers(&slip, &late, 0.99));
    /// ```
    pub fn prefers(self, new: &EvalScore, old: &EvalScore, min_success: f64) -> bool {
        let fastest = || {
            new.success_rate > old.success_rate
                || (new.success_rate == old.success_rate && new.settling_time < old.settling_time)
        };
        match self {
            EvalKeep::Fastest => fastest(),
            EvalKeep::MostCooperative => {
                let cooperative = |s: &EvalScore| s.cm.filter(|_| s.success_rate >= min_success);
                match (cooperative(new), cooperative(old)) {
                    (Some(a), Some(b)) => {
                        a > b || (a == b && new.settling_time < old.settling_time)
                    }
                    (Some(_), None) => true,
                    (None, Some(_)) => false,
                    (None, None) => fastest(),
                }
            }
        }
    }

    /// Checks a minimum success rate for [`EvalKeep::prefers`]: a number in [0, 1].
    pub fn check_min_success(min_success: f64) -> anyhow::Result<f64> {
        if (0.0..=1.0).contains(&min_success) {
            Ok(min_success)
        } else {
            anyhow::bail!("--eval-keep-min-success must be in [0, 1], got {min_success}")
        }
    }

    /// The rule's name as `--eval-keep` takes it (`fastest`, `most-cooperative`).
    ///
    /// ```
    /// use shepherd_rl::training::keep::EvalKeep;
    /// assert_eq!(EvalKeep::MostCooperative.name(), "most-cooperative");
    /// ```
    pub fn name(self) -> String {
        clap::ValueEnum::to_possible_value(&self)
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }

    /// How the kept network was chosen, for a run's sidecar.
    pub fn describe(self, min_success: f64) -> String {
        match self {
            EvalKeep::Fastest => "highest success rate, then lowest mean tau*".into(),
            EvalKeep::MostCooperative => format!(
                "highest mean CM among those with success rate >= {min_success}, then lowest mean tau*"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn score(success_rate: f64, settling_time: f64, cm: Option<f64>) -> EvalScore {
        EvalScore {
            success_rate,
            settling_time,
            cm,
        }
    }

    #[test]
    fn below_the_minimum_the_rule_is_the_fastest_one() {
        let k = EvalKeep::MostCooperative;
        let a = score(0.9, 3000.0, Some(0.9));
        let b = score(0.95, 3500.0, Some(0.2));
        assert!(k.prefers(&b, &a, 1.0));
        assert!(!k.prefers(&a, &b, 1.0));
        // Without CM (one herder) the minimum is never reached.
        let one = score(1.0, 4000.0, None);
        assert!(k.prefers(&one, &b, 1.0));
        assert!(!k.prefers(&one, &score(1.0, 1.0, Some(0.0)), 1.0));
    }

    #[test]
    fn out_of_range_minimums_are_refused() {
        for bad in [f64::NAN, -0.1, 1.5, f64::INFINITY] {
            let e = EvalKeep::check_min_success(bad).unwrap_err().to_string();
            assert!(e.contains("--eval-keep-min-success"), "{e}");
        }
        assert_eq!(EvalKeep::check_min_success(0.99).unwrap(), 0.99);
    }

    fn arb_score() -> impl Strategy<Value = EvalScore> {
        (
            0u32..=4,
            prop_oneof![Just(f64::INFINITY), 500.0..5000.0f64],
            prop::option::of(0u32..=4),
        )
            .prop_map(|(s, t, c)| score(s as f64 / 4.0, t, c.map(|c| c as f64 / 4.0)))
    }

    proptest! {
        /// Each rule is a strict order: never both ways, never an evaluation over itself, and
        /// transitive, so the kept network does not depend on how the evaluations are grouped.
        #[test]
        fn each_rule_is_a_strict_order(a in arb_score(), b in arb_score(), c in arb_score(),
                                       min in prop_oneof![Just(0.5), Just(1.0)]) {
            for k in [EvalKeep::Fastest, EvalKeep::MostCooperative] {
                prop_assert!(!k.prefers(&a, &a, min));
                prop_assert!(!(k.prefers(&a, &b, min) && k.prefers(&b, &a, min)));
                if k.prefers(&a, &b, min) && k.prefers(&b, &c, min) {
                    prop_assert!(k.prefers(&a, &c, min));
                }
            }
        }
    }
}
