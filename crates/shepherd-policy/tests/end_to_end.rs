//! Quick sanity of the heuristic pair on the paper's cooperative scenario.

use shepherd_env::{Scenario, ValidationConfig, validate};
use shepherd_policy::{FarthestFromGoal, LocalDrivingRule, P2P};

#[test]
fn p2p_with_local_rule_solves_2h5t() {
    let cfg = Scenario::Cooperative2h5t.config();
    let v = ValidationConfig {
        episodes: 20,
        seed: 0,
        ..Default::default()
    };
    let s = validate(&cfg, &v, |_| (P2P, LocalDrivingRule::default()), || {}).unwrap();
    eprintln!(
        "2h5t P2P + local rule, 20 episodes: success {:.2}, tau* {:.0} ± {:.0}, CM {:?}",
        s.success_rate, s.settling_time_mean, s.settling_time_std, s.cm
    );
    assert!(s.success_rate >= 0.8, "success rate {}", s.success_rate);
}

#[test]
fn farthest_with_local_rule_solves_1h1t() {
    let cfg = Scenario::Driving1h1t.config();
    let v = ValidationConfig {
        episodes: 20,
        seed: 0,
        ..Default::default()
    };
    let s = validate(
        &cfg,
        &v,
        |_| (FarthestFromGoal, LocalDrivingRule::default()),
        || {},
    )
    .unwrap();
    eprintln!(
        "1h1t farthest + local rule, 20 episodes: success {:.2}, tau* {:.0} ± {:.0}",
        s.success_rate, s.settling_time_mean, s.settling_time_std
    );
    assert!(s.success_rate >= 0.8, "success rate {}", s.success_rate);
}

/// The global heuristics skip the environment's sensing (`uses_sensing` is false); the same
/// selector with sensing forced on gives the same episodes, record for record, so skipping it
/// changes nothing but the time.
#[test]
fn global_selectors_give_the_same_episodes_without_sensing() {
    use shepherd_env::{HerderView, TargetSelector};
    use shepherd_policy::SelectorKind;
    struct Sensing(Box<dyn TargetSelector>);
    impl TargetSelector for Sensing {
        fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
            self.0.select(view)
        }
        fn select_all(&mut self, views: &[HerderView<'_>], out: &mut [Option<usize>]) {
            self.0.select_all(views, out)
        }
    }
    let mut cfg = Scenario::Cooperative2h5t.config();
    cfg.herders = 4;
    cfg.targets = 12;
    let v = ValidationConfig {
        episodes: 6,
        seed: 3,
        threads: 1,
        ..Default::default()
    };
    for kind in [
        SelectorKind::Farthest,
        SelectorKind::Closest,
        SelectorKind::Random,
        SelectorKind::Voronoi,
        SelectorKind::P2P,
    ] {
        assert!(!kind.build(0).uses_sensing(), "{kind}");
        let skip = validate(
            &cfg,
            &v,
            |i| (kind.build(i), LocalDrivingRule::default()),
            || {},
        );
        let sense = validate(
            &cfg,
            &v,
            |i| (Sensing(kind.build(i)), LocalDrivingRule::default()),
            || {},
        );
        assert_eq!(skip.unwrap().records, sense.unwrap().records, "{kind}");
    }
    for kind in [SelectorKind::LocalFarthest, SelectorKind::LocalVoronoi] {
        assert!(kind.build(0).uses_sensing(), "{kind}");
    }
}
