//! Hand-made configurations pinning every heuristic selector's choice.

use proptest::prelude::*;
use shepherd_env::HerderView;
use shepherd_policy::{
    ClosestToHerder, FarthestFromGoal, P2P, PolicyError, RandomSelector, SelectorKind,
    TargetSelector, Voronoi, selector_by_name,
};
use shepherd_sim::{ModelParams, State, Vec2};

fn state(herders: &[(f64, f64)], targets: &[(f64, f64)]) -> State {
    State::at_rest(
        herders.iter().map(|&(x, y)| Vec2::new(x, y)).collect(),
        targets.iter().map(|&(x, y)| Vec2::new(x, y)).collect(),
    )
    .unwrap()
}

/// Herder `j`'s choice (global info only; the observation slices are left empty).
fn pick<S: TargetSelector + ?Sized>(sel: &mut S, s: &State, j: usize) -> Option<usize> {
    let params = ModelParams::default(); // rho_g = 5
    let view = HerderView {
        herder: j,
        state: s,
        params: &params,
        obs: &[],
        visible_targets: &[],
        visible_herders: &[],
    };
    sel.select(&view)
}

/// The point at `deg` degrees and radius `r` around the goal.
fn polar(r: f64, deg: f64) -> (f64, f64) {
    let a = deg.to_radians();
    (r * a.cos(), r * a.sin())
}

// ---------------------------------------------------------------- farthest

#[test]
fn farthest_picks_max_distance_lowest_index_on_ties() {
    // 1 and 2 are both at distance 20: the lower index wins.
    let s = state(
        &[(0.0, 0.0)],
        &[(10.0, 0.0), (0.0, -20.0), (-20.0, 0.0), (1.0, 1.0)],
    );
    assert_eq!(pick(&mut FarthestFromGoal, &s, 0), Some(1));
}

#[test]
fn farthest_ignores_targets_in_goal_including_its_edge() {
    // |T_0| = 5 = rho_g: inside (|T| <= rho_g), not chased, even though farther than nothing.
    let s = state(&[(30.0, 0.0)], &[(5.0, 0.0), (0.0, 5.5), (3.0, 3.0)]);
    assert_eq!(pick(&mut FarthestFromGoal, &s, 0), Some(1));
    let s = state(&[(30.0, 0.0)], &[(5.0, 0.0), (0.0, -4.0), (3.0, 3.0)]);
    assert_eq!(pick(&mut FarthestFromGoal, &s, 0), None);
}

// ---------------------------------------------------------------- closest

#[test]
fn closest_picks_nearest_to_herder_lowest_index_on_ties() {
    // Herder at (10, 0): targets 0 and 1 both at distance 10; target 2 (distance 7) is in the goal.
    let s = state(&[(10.0, 0.0)], &[(20.0, 0.0), (10.0, -10.0), (3.0, 0.0)]);
    assert_eq!(pick(&mut ClosestToHerder, &s, 0), Some(0));
    let s = state(&[(10.0, 0.0)], &[(0.0, 0.5), (30.0, 0.0), (10.0, 9.0)]);
    assert_eq!(pick(&mut ClosestToHerder, &s, 0), Some(2));
}

#[test]
fn closest_uses_the_querying_herder() {
    let s = state(&[(10.0, 0.0), (-10.0, 0.0)], &[(20.0, 0.0), (-20.0, 0.0)]);
    assert_eq!(pick(&mut ClosestToHerder, &s, 0), Some(0));
    assert_eq!(pick(&mut ClosestToHerder, &s, 1), Some(1));
    // Out-of-range herder index: no choice, no panic.
    assert_eq!(pick(&mut ClosestToHerder, &s, 7), None);
}

#[test]
fn closest_all_in_goal_is_none() {
    let s = state(&[(10.0, 0.0)], &[(1.0, 0.0), (0.0, -2.0)]);
    assert_eq!(pick(&mut ClosestToHerder, &s, 0), None);
}

// ---------------------------------------------------------------- random

#[test]
fn random_is_uniform_over_outside_targets_and_deterministic() {
    // Targets 1 and 3 are in the goal.
    let s = state(
        &[(0.0, 0.0)],
        &[
            (10.0, 0.0),
            (1.0, 0.0),
            (0.0, 20.0),
            (0.0, -3.0),
            (-30.0, 0.0),
        ],
    );
    let mut a = RandomSelector::new(42);
    let mut b = RandomSelector::new(42);
    let mut counts = [0usize; 5];
    for _ in 0..3000 {
        let x = pick(&mut a, &s, 0).unwrap();
        assert_eq!(Some(x), pick(&mut b, &s, 0), "same seed, same choices");
        counts[x] += 1;
    }
    assert_eq!(counts[1], 0);
    assert_eq!(counts[3], 0);
    for i in [0, 2, 4] {
        assert!((900..1100).contains(&counts[i]), "counts {counts:?}");
    }
    // Another seed gives another sequence.
    let mut c = RandomSelector::new(43);
    let seq_a: Vec<_> = (0..20).map(|_| pick(&mut a, &s, 0)).collect();
    let seq_c: Vec<_> = (0..20).map(|_| pick(&mut c, &s, 0)).collect();
    assert_ne!(seq_a, seq_c);
}

#[test]
fn random_all_in_goal_is_none_and_draws_nothing() {
    let s = state(&[(10.0, 0.0)], &[(1.0, 0.0), (0.0, -2.0)]);
    let mut a = RandomSelector::new(1);
    let before = a.rng.clone();
    assert_eq!(pick(&mut a, &s, 0), None);
    assert_eq!(a.rng, before);
}

// ---------------------------------------------------------------- voronoi

#[test]
fn voronoi_each_herder_chases_farthest_of_its_own() {
    // Herders at (±10, 0). Target 3 at (0, 25) is equidistant: it belongs to herder 0 (lowest index)
    // and is its farthest. Target 4 is in the goal.
    let s = state(
        &[(10.0, 0.0), (-10.0, 0.0)],
        &[
            (20.0, 0.0),
            (15.0, 5.0),
            (-30.0, 0.0),
            (0.0, 25.0),
            (-2.0, 0.0),
        ],
    );
    assert_eq!(pick(&mut Voronoi, &s, 0), Some(3));
    assert_eq!(pick(&mut Voronoi, &s, 1), Some(2));
    // Not the global rule: the global farthest (target 2, |T| = 30) is not herder 0's.
    assert_eq!(pick(&mut FarthestFromGoal, &s, 0), Some(2));
}

#[test]
fn voronoi_herder_owning_nothing_idles() {
    let s = state(
        &[(10.0, 0.0), (-10.0, 0.0)],
        &[(20.0, 0.0), (15.0, 5.0), (-3.0, 0.0)],
    );
    assert_eq!(pick(&mut Voronoi, &s, 0), Some(0));
    assert_eq!(pick(&mut Voronoi, &s, 1), None); // its only target is in the goal
}

#[test]
fn voronoi_ties_between_targets_lowest_index() {
    let s = state(&[(0.0, 0.0)], &[(0.0, 20.0), (20.0, 0.0)]);
    assert_eq!(pick(&mut Voronoi, &s, 0), Some(0));
}

// ---------------------------------------------------------------- P2P

#[test]
fn p2p_two_herders_half_planes() {
    // Herders at 0° and 90°: bisectors at 45° and 225°; herder 0 owns [-135°, 45°].
    let h = [(10.0, 0.0), (0.0, 10.0)];
    let t = [
        polar(20.0, 44.0),   // 0: herder 0
        polar(30.0, 46.0),   // 1: herder 1
        polar(40.0, -130.0), // 2: herder 0
        polar(50.0, -140.0), // 3: herder 1 (220°)
        polar(4.0, 0.0),     // 4: in the goal
    ];
    let s = state(&h, &t);
    assert_eq!(pick(&mut P2P, &s, 0), Some(2));
    assert_eq!(pick(&mut P2P, &s, 1), Some(3));
}

#[test]
fn p2p_two_herders_unequal_gap() {
    // Herders at 0° and 120°: bisectors at 60° and 240°: herder 0 owns [-120°, 60°] (π wide).
    let h = [polar(10.0, 0.0), polar(20.0, 120.0)];
    let own = |deg: f64, j: usize| {
        let (x, y) = polar(30.0, deg);
        P2P::sector_contains(&h.map(|(x, y)| Vec2::new(x, y)), j, Vec2::new(x, y))
    };
    for (deg, owner) in [
        (59.0, 0),
        (61.0, 1),
        (-119.0, 0),
        (-121.0, 1),
        (179.0, 1),
        (0.0, 0),
    ] {
        assert!(own(deg, owner), "{deg}° should be herder {owner}'s");
        assert!(
            !own(deg, 1 - owner),
            "{deg}° should not be herder {}'s",
            1 - owner
        );
    }
}

#[test]
fn p2p_target_on_bisector_goes_to_lower_index_herder() {
    // Herders at 0° and 90°: (30, 30) lies on the 45° bisector, (-30, -30) on the 225° one.
    let s = state(&[(10.0, 0.0), (0.0, 10.0)], &[(30.0, 30.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), Some(0));
    assert_eq!(pick(&mut P2P, &s, 1), None);
    let s = state(&[(10.0, 0.0), (0.0, 10.0)], &[(-30.0, -30.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), Some(0));
    assert_eq!(pick(&mut P2P, &s, 1), None);
    // Lower index, not lower angle: swap the herders.
    let s = state(&[(0.0, 10.0), (10.0, 0.0)], &[(30.0, 30.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), Some(0));
    assert_eq!(pick(&mut P2P, &s, 1), None);
    // Opposite herders at 0° and 180°: bisectors at ±90°.
    let s = state(&[(10.0, 0.0), (-3.0, 0.0)], &[(0.0, 30.0), (0.0, -30.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), Some(0));
    assert_eq!(pick(&mut P2P, &s, 1), None);
}

#[test]
fn p2p_three_herders_sectors() {
    // Herders at 0°, 90°, 180° (radii irrelevant): sectors [-90°, 45°], [45°, 135°], [135°, 270°].
    let h = [(10.0, 0.0), (0.0, 7.0), (-12.0, 0.0)];
    let t = [
        polar(20.0, -80.0),  // 0: A
        polar(30.0, 40.0),   // 1: A
        polar(25.0, 50.0),   // 2: B
        polar(35.0, 130.0),  // 3: B
        polar(15.0, 140.0),  // 4: C
        polar(45.0, -100.0), // 5: C
        polar(3.0, 0.0),     // 6: in the goal
    ];
    let s = state(&h, &t);
    assert_eq!(pick(&mut P2P, &s, 0), Some(1));
    assert_eq!(pick(&mut P2P, &s, 1), Some(3));
    assert_eq!(pick(&mut P2P, &s, 2), Some(5));
    // On the bisectors: 45° (A|B) -> A, 135° (B|C) -> B, -90° (C|A) -> A.
    let hv: Vec<Vec2> = h.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
    for (p, owner) in [
        (Vec2::new(30.0, 30.0), 0),
        (Vec2::new(-30.0, 30.0), 1),
        (Vec2::new(0.0, -30.0), 0),
    ] {
        for j in 0..3 {
            assert_eq!(
                P2P::sector_contains(&hv, j, p),
                j == owner,
                "{p:?} herder {j}"
            );
        }
    }
}

#[test]
fn p2p_ties_and_empty_sector() {
    // Two targets at the same distance in herder 0's sector: the lower index.
    let s = state(
        &[(10.0, 0.0), (-10.0, 0.0)],
        &[(0.0, -20.0), (20.0, 0.0), (-4.0, 0.0)],
    );
    // (0, -20) is on the bisector (-90°): herder 0's; (20, 0) too; both |T| = 20.
    assert_eq!(pick(&mut P2P, &s, 0), Some(0));
    // Herder 1's sector holds only target 2, which is in the goal.
    assert_eq!(pick(&mut P2P, &s, 1), None);
}

#[test]
fn p2p_all_in_goal_is_none() {
    let s = state(&[(10.0, 0.0), (-10.0, 0.0)], &[(1.0, 0.0), (-2.0, 0.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), None);
    assert_eq!(pick(&mut P2P, &s, 1), None);
}

#[test]
fn p2p_herder_at_goal_centre_has_angle_zero() {
    let s = state(&[(0.0, 0.0), (-10.0, 0.0)], &[(20.0, 1.0), (-20.0, 1.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), Some(0));
    assert_eq!(pick(&mut P2P, &s, 1), Some(1));
}

#[test]
fn p2p_coincident_herders_lower_index_takes_all() {
    let s = state(&[(10.0, 0.0), (20.0, 0.0)], &[(30.0, 0.0), (-20.0, 1.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), Some(0));
    let s = state(&[(10.0, 0.0), (20.0, 0.0)], &[(30.0, 0.0), (-40.0, 1.0)]);
    assert_eq!(pick(&mut P2P, &s, 0), Some(1));
    assert_eq!(pick(&mut P2P, &s, 1), None);
}

#[test]
fn p2p_out_of_range_herder_is_none() {
    let s = state(&[(10.0, 0.0)], &[(30.0, 0.0)]);
    assert_eq!(pick(&mut P2P, &s, 3), None);
    assert!(!P2P::sector_contains(&s.herders, 3, Vec2::new(1.0, 0.0)));
}

/// The literal sector construction of the docs: angles in (−π, π], herders sorted by (angle,
/// index), sector of the herder at rank r = [bisector with rank r−1, bisector with rank r+1].
/// Returns the owner of direction `phi`, or `None` when `phi` is within `eps` of a boundary.
fn reference_owner(herders: &[Vec2], phi: f64, eps: f64) -> Option<usize> {
    use std::f64::consts::TAU;
    let ang = |p: &Vec2| if p.norm() == 0.0 { 0.0 } else { p.y.atan2(p.x) };
    let mut order: Vec<(f64, usize)> = herders.iter().map(ang).zip(0..).collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let n = order.len();
    if n == 1 {
        return Some(order[0].1);
    }
    let wrap = |x: f64| x.rem_euclid(TAU);
    for r in 0..n {
        let (th, j) = order[r];
        let next = order[(r + 1) % n].0;
        let prev = order[(r + n - 1) % n].0;
        let gap_ccw = if r + 1 == n {
            next + TAU - th
        } else {
            next - th
        };
        let gap_cw = if r == 0 { th + TAU - prev } else { th - prev };
        let (lo, hi) = (-gap_cw / 2.0, gap_ccw / 2.0);
        // Offset counter-clockwise from the sector's start, in [0, 2π); the sector is [0, hi − lo].
        let from_start = wrap(phi - (th + lo));
        let width = hi - lo;
        if from_start < eps || from_start > TAU - eps || (from_start - width).abs() < eps {
            return None; // too close to a boundary to call
        }
        if from_start < width {
            return Some(j);
        }
    }
    None
}

proptest! {
    #[test]
    fn p2p_matches_the_literal_sector_construction(
        hs in prop::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 1..6),
        ts in prop::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 1..12),
    ) {
        let herders: Vec<Vec2> = hs.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
        for &(x, y) in &ts {
            let p = Vec2::new(x, y);
            prop_assume!(p.norm() > 1e-6);
            if let Some(owner) = reference_owner(&herders, y.atan2(x), 1e-9) {
                for j in 0..herders.len() {
                    prop_assert_eq!(P2P::sector_contains(&herders, j, p), j == owner);
                }
            }
        }
    }

    #[test]
    fn p2p_with_one_herder_is_the_global_rule(
        h in (-50.0f64..50.0, -50.0f64..50.0),
        ts in prop::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 1..12),
    ) {
        let s = state(&[h], &ts);
        prop_assert_eq!(pick(&mut P2P, &s, 0), pick(&mut FarthestFromGoal, &s, 0));
    }

    #[test]
    fn every_outside_target_has_exactly_one_p2p_owner(
        hs in prop::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 1..6),
        ts in prop::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 1..12),
    ) {
        let herders: Vec<Vec2> = hs.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
        for &(x, y) in &ts {
            let owners = (0..herders.len())
                .filter(|&j| P2P::sector_contains(&herders, j, Vec2::new(x, y)))
                .count();
            prop_assert_eq!(owners, 1);
        }
    }
}

// ---------------------------------------------------------------- names

#[test]
fn selector_kinds_parse_and_build() {
    for (k, name) in SelectorKind::ALL.iter().zip(SelectorKind::NAMES) {
        assert_eq!(SelectorKind::parse(name).unwrap(), *k);
        assert_eq!(k.name(), *name);
        assert_eq!(k.to_string(), *name);
        assert_eq!(name.parse::<SelectorKind>().unwrap(), *k);
    }
    let s = state(&[(10.0, 0.0), (-10.0, 0.0)], &[(20.0, 0.0), (-30.0, 0.0)]);
    let mut p2p = SelectorKind::P2P.build(0);
    assert_eq!(pick(p2p.as_mut(), &s, 0), Some(0));
    let mut far = selector_by_name("farthest", 0).unwrap();
    assert_eq!(pick(&mut far, &s, 0), Some(1));
}

#[test]
fn unknown_selector_name_lists_the_valid_ones() {
    let e = SelectorKind::parse("P2P").unwrap_err();
    assert!(matches!(
        e,
        PolicyError::UnknownName {
            kind: "selector",
            ..
        }
    ));
    let msg = e.to_string();
    for n in SelectorKind::NAMES {
        assert!(msg.contains(n), "{msg}");
    }
    assert!(msg.contains("'P2P'"), "{msg}");
    assert!(selector_by_name("", 0).is_err());
}

proptest! {
    /// The batched P2P (`select_all`, binary search over angles) equals `select` per herder,
    /// also with many herders, herders on one ray (equal angles) and targets on herders' rays.
    #[test]
    fn p2p_select_all_equals_select_per_herder(
        hs in prop::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 1..40),
        rays in prop::collection::vec((0usize..40, 0.5f64..3.0), 0..8),
        ts in prop::collection::vec((-60.0f64..60.0, -60.0f64..60.0), 1..60),
        on_rays in prop::collection::vec((0usize..40, 6.0f64..60.0), 0..8),
    ) {
        let mut herders: Vec<(f64, f64)> = hs.clone();
        for &(k, f) in &rays {
            let (x, y) = hs[k % hs.len()];
            herders.push((x * f, y * f)); // the same angle as herder k
        }
        let mut targets = ts.clone();
        for &(k, r) in &on_rays {
            let (x, y) = herders[k % herders.len()];
            let n = (x * x + y * y).sqrt().max(1e-9);
            targets.push((x / n * r, y / n * r));
        }
        let s = state(&herders, &targets);
        let params = ModelParams::default();
        let views: Vec<HerderView<'_>> = (0..herders.len())
            .map(|j| HerderView {
                herder: j,
                state: &s,
                params: &params,
                obs: &[],
                visible_targets: &[],
                visible_herders: &[],
            })
            .collect();
        let mut all = vec![Some(usize::MAX); herders.len()];
        P2P.select_all(&views, &mut all);
        for (j, got) in all.iter().enumerate() {
            prop_assert_eq!(*got, pick(&mut P2P, &s, j), "herder {}", j);
        }
    }
}
