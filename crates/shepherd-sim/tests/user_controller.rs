//! How a user of this crate property-tests their own controller with the crate's strategies
//! (feature `proptest-support`): "my controller never drives a herder out of the box".
//!
//! The model runs on the unbounded plane, so the simulator's box clamp cannot hide a controller
//! that overshoots; the herders start inside the box `[−L, L]²`, and the targets move freely.

use proptest::prelude::*;
use shepherd_sim::rand::SeedableRng;
use shepherd_sim::rand_chacha::ChaCha8Rng;
use shepherd_sim::{Boundary, ModelParams, Simulator, State, Vec2, proptest as strategies};

/// The controller under test: aim just behind the nearest target (seen from the goal), at a
/// point kept inside the box, with a proportional gain `k ≤ 1/Δt` (so no step overshoots its aim).
fn my_controller(h: Vec2, targets: &[Vec2], p: &ModelParams) -> Vec2 {
    let Some(t) = targets
        .iter()
        .min_by(|a, b| (*a - h).norm_squared().total_cmp(&(*b - h).norm_squared()))
    else {
        return Vec2::zeros();
    };
    let behind = t + t.try_normalize(0.0).unwrap_or_else(Vec2::zeros) * 1.5;
    let aim = behind.map(|c| c.clamp(-p.l, p.l));
    (aim - h) * (1.0 / p.dt).min(5.0)
}

/// The paper's model (random conventions) on the unbounded plane, herders and targets inside
/// the box, a seed.
fn cases() -> impl Strategy<Value = (ModelParams, State, u64)> {
    (strategies::paper_params(), any::<u64>()).prop_flat_map(|(p, seed)| {
        let p = ModelParams {
            boundary: Boundary::Unbounded,
            ..p
        };
        (Just(p), strategies::state(1..6, 0..10, p.l), Just(seed))
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn my_controller_never_drives_a_herder_out_of_the_box((p, mut s, seed) in cases()) {
        let mut sim = Simulator::new(p).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut u = Vec::new();
        for _ in 0..200 {
            u.clear();
            u.extend(s.herders.iter().map(|&h| my_controller(h, &s.targets, &p)));
            sim.step(&mut s, &u, &mut rng).unwrap();
            for (j, h) in s.herders.iter().enumerate() {
                prop_assert!(h.x.abs() <= p.l && h.y.abs() <= p.l, "herder {} left the box at {:?}", j, h);
            }
        }
    }
}

/// The property has teeth: a controller that aims behind the target without keeping the aim in
/// the box drives a herder out (a target near the edge is enough).
#[test]
fn an_unclamped_aim_leaves_the_box() {
    let p = ModelParams::unbounded();
    let mut sim = Simulator::new(p).unwrap();
    let mut s = State::at_rest(vec![Vec2::new(90.0, 0.0)], vec![Vec2::new(99.5, 0.0)]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let naive = |h: Vec2, t: Vec2| (t + t.normalize() * 1.5 - h) * 5.0;
    let mut left = false;
    for _ in 0..200 {
        let u = [naive(s.herders[0], s.targets[0])];
        sim.step(&mut s, &u, &mut rng).unwrap();
        left |= s.herders[0].x.abs() > p.l || s.herders[0].y.abs() > p.l;
    }
    assert!(left);
}
