//! The sensing options of `SelectionObserver` against brute-force restatements.

use proptest::prelude::*;
use shepherd_env::shepherd_sim::{State, Vec2};
use shepherd_env::{SelectionObserver, Sensing, TargetOrder};

const RHO_G: f64 = 5.0;

fn state(herders: &[(f64, f64)], targets: &[(f64, f64)]) -> State {
    State::at_rest(
        herders.iter().map(|&(x, y)| Vec2::new(x, y)).collect(),
        targets.iter().map(|&(x, y)| Vec2::new(x, y)).collect(),
    )
    .unwrap()
}

/// Ids sorted by squared distance to `h`, then id.
fn by_distance(s: &State, h: Vec2, ids: impl Iterator<Item = usize>) -> Vec<usize> {
    let mut v: Vec<usize> = ids.collect();
    v.sort_by(|&a, &b| {
        (s.targets[a] - h)
            .norm_squared()
            .total_cmp(&(s.targets[b] - h).norm_squared())
            .then(a.cmp(&b))
    });
    v
}

/// Brute-force restatement of each sensing rule's target set for herder `j`, in index order.
fn expected(s: &State, j: usize, m_hat: usize, sensing: Sensing) -> Vec<usize> {
    let h = s.herders[j];
    let m = s.targets.len();
    let outside = |i: &usize| s.targets[*i].norm() > RHO_G;
    let mut out = match sensing {
        Sensing::Nearest => by_distance(s, h, 0..m),
        Sensing::NearestOutsideGoal => {
            let mut v = by_distance(s, h, (0..m).filter(outside));
            v.extend(by_distance(s, h, (0..m).filter(|i| !outside(i))));
            v
        }
        Sensing::NearestOwnOutsideGoal | Sensing::OwnFarthestOutsideGoal => {
            let other = (0..s.herders.len())
                .filter(|&k| k != j)
                .min_by(|&a, &b| {
                    (s.herders[a] - h)
                        .norm_squared()
                        .total_cmp(&(s.herders[b] - h).norm_squared())
                        .then(a.cmp(&b))
                })
                .map(|k| s.herders[k]);
            let mut cand = by_distance(s, h, (0..m).filter(outside));
            cand.truncate(shepherd_env::observation::OWN_CANDIDATES.max(m_hat));
            if let Some(o) = other {
                let not_own = |i: usize| (s.targets[i] - h).norm() > (s.targets[i] - o).norm();
                if sensing == Sensing::OwnFarthestOutsideGoal {
                    cand.sort_by(|&a, &b| {
                        not_own(a).cmp(&not_own(b)).then_with(|| {
                            if not_own(a) {
                                std::cmp::Ordering::Equal
                            } else {
                                s.targets[b].norm().total_cmp(&s.targets[a].norm())
                            }
                        })
                    });
                } else {
                    cand.sort_by_key(|&i| not_own(i));
                }
            }
            cand.truncate(m_hat);
            cand.extend(by_distance(s, h, (0..m).filter(|i| !outside(i))));
            cand
        }
    };
    out.truncate(m_hat);
    out.sort_unstable();
    out
}

fn coords(n: std::ops::Range<usize>) -> impl Strategy<Value = Vec<(f64, f64)>> {
    prop::collection::vec((-40.0f64..40.0, -40.0f64..40.0), n)
}

proptest! {
    // Each case senses up to 320 targets by brute force; 64 cases keep the debug profile quick.
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Each sensing rule senses exactly its brute-force set, one herder at a time and for all
    /// herders at once (with and without the grid path, which starts at 256 targets).
    #[test]
    fn sensing_rules_match_brute_force(
        hs in coords(2..6),
        ts in coords(5..40),
        many in any::<bool>(),
        rule in 0usize..4,
    ) {
        let sensing = [
            Sensing::Nearest,
            Sensing::NearestOutsideGoal,
            Sensing::NearestOwnOutsideGoal,
            Sensing::OwnFarthestOutsideGoal,
        ][rule];
        let mut ts = ts;
        if many {
            // Past the grid threshold: repeat the targets shifted (distinct positions).
            let base = ts.clone();
            for r in 1..8 {
                ts.extend(base.iter().map(|&(x, y)| (x + 0.37 * r as f64, y - 0.21 * r as f64)));
            }
        }
        let s = state(&hs, &ts);
        let m_hat = 5.min(ts.len());
        let n = hs.len();
        let mut o = SelectionObserver::new(m_hat, 2).with_sensing(sensing, RHO_G);
        let (mut obs, mut tg, mut hd) = (vec![vec![]; n], vec![vec![]; n], vec![vec![]; n]);
        o.observe_all(&s, &mut obs, &mut tg, &mut hd);
        for j in 0..n {
            prop_assert_eq!(&tg[j], &expected(&s, j, m_hat, sensing), "herder {}", j);
            let (mut o1, mut t1, mut h1) = (Vec::new(), Vec::new(), Vec::new());
            o.observe(&s, j, &mut o1, &mut t1, &mut h1);
            prop_assert_eq!((&o1, &t1, &h1), (&obs[j], &tg[j], &hd[j]));
        }
    }

    /// `FarthestFromGoalFirst` lists the same targets, by descending |T| (ties: index), and the
    /// observation follows that order.
    #[test]
    fn farthest_first_reorders_the_same_targets(hs in coords(2..5), ts in coords(5..30)) {
        let s = state(&hs, &ts);
        let n = hs.len();
        let mut a = SelectionObserver::new(5, 2);
        let mut b = SelectionObserver::new(5, 2).with_order(TargetOrder::FarthestFromGoalFirst);
        let (mut oa, mut ta, mut ha) = (vec![vec![]; n], vec![vec![]; n], vec![vec![]; n]);
        let (mut ob, mut tb, mut hb) = (vec![vec![]; n], vec![vec![]; n], vec![vec![]; n]);
        a.observe_all(&s, &mut oa, &mut ta, &mut ha);
        b.observe_all(&s, &mut ob, &mut tb, &mut hb);
        for j in 0..n {
            let mut sorted = tb[j].clone();
            sorted.sort_unstable();
            prop_assert_eq!(&sorted, &ta[j]);
            for w in tb[j].windows(2) {
                let (r0, r1) = (s.targets[w[0]].norm(), s.targets[w[1]].norm());
                prop_assert!(r0 > r1 || (r0 == r1 && w[0] < w[1]));
            }
            for (slot, &i) in tb[j].iter().enumerate() {
                prop_assert_eq!(ob[j][2 * slot], s.targets[i].x as f32);
                prop_assert_eq!(ob[j][2 * slot + 1], s.targets[i].y as f32);
            }
            prop_assert_eq!(&ob[j][10..], &oa[j][10..]); // own and other herder unchanged
        }
    }
}

/// `MultiStep::sensed_rewards` is the paper's global reward for every herder when each senses
/// every target (m̂ = m), and a sum over its own m̂ targets, so never below the global one, when
/// m̂ < m.
#[test]
fn sensed_rewards_are_the_global_reward_when_every_target_is_sensed() {
    use shepherd_env::{DrivingController, EnvConfig, Scenario, ShepherdingEnv};
    struct Chase;
    impl DrivingController for Chase {
        fn command(&mut self, herder: Vec2, target: Vec2, _v: Vec2) -> Vec2 {
            (target * 1.1 - herder) * 10.0
        }
    }
    let full = EnvConfig {
        selection_window: 7,
        ..Scenario::Cooperative2h5t.config()
    };
    let mut env = ShepherdingEnv::new(full, Chase).unwrap();
    env.reset(5).unwrap();
    for a in [[0, 4], [1, 1], [3, 2]] {
        let s = env.step(&a).unwrap();
        assert_eq!(s.sensed_rewards, vec![s.reward; 2]);
    }
    let partial = EnvConfig {
        targets: 20,
        sensing: Sensing::NearestOutsideGoal,
        ..full
    };
    let mut env = ShepherdingEnv::new(partial, Chase).unwrap();
    env.reset(5).unwrap();
    let s = env.step(&[0, 4]).unwrap();
    for r in &s.sensed_rewards {
        assert!(*r >= s.reward && *r < 0.0, "{r} vs {}", s.reward);
    }
}
