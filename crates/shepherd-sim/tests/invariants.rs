//! Property tests of the invariants over random states and parameters.

use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_sim::fast::{kernel_weight_fast, pair_repulsion_fast};
use shepherd_sim::kernel::{kernel_weight, pair_repulsion};
use shepherd_sim::{
    Boundary, Engine, InteractionEval, MAX_COORDINATE, ModelParams, SimError, Simulator,
    SpeedClamp, State, Vec2,
};

// The crate's own strategies (feature `proptest-support`), so that what users property-test
// with is what the invariants below are tested on.
use shepherd_sim::proptest::{
    Rollout, conventions, log_uniform, params_spread, point, rollout, state_anywhere,
};

/// A model over `10^±e`, a state of up to `nmax` herders and `mmax` targets inside `±1.5 L`
/// (outside the box too, some agents coincident) and 1 to 5 steps of commands.
fn params_and_state(e: f64, nmax: usize, mmax: usize) -> impl Strategy<Value = Rollout> {
    rollout(params_spread(e), 0..=nmax, 0..=mmax, 1..6)
}

fn bits(s: &State) -> Vec<u64> {
    s.bit_pattern()
}

const EPS: f64 = f64::EPSILON;

/// The tests that step run with both per-episode engines (`Engine::Fast` steps the same model;
/// `Engine::Batch` has its own invariant tests in `tests/batch.rs`).
const ENGINES: [Engine; 2] = [Engine::Exact, Engine::Fast];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Speed bounds, the box, and the herders' per-step displacement hold after every step; and
    /// nothing is ever NaN or inf, for parameters spread over 12 orders of magnitude,
    /// coincident agents and huge commands.
    #[test]
    fn clamps_hold_and_everything_stays_finite(Rollout { params: p, state: s0, commands: us, seed } in params_and_state(6.0, 8, 24)) {
      for engine in ENGINES {
        let mut sim = Simulator::new(p).unwrap().with_engine(engine);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut s = s0.clone();
        for u in &us {
            let h_before = s.herders.clone();
            sim.step(&mut s, u, &mut rng).unwrap();
            prop_assert!(s.check().is_ok(), "non-finite state {:?}", s);
            for v in &s.velocities {
                match p.speed_clamp {
                    SpeedClamp::PerComponent => prop_assert!(v.x.abs() <= p.v_max_t && v.y.abs() <= p.v_max_t),
                    SpeedClamp::Norm => prop_assert!(v.norm() <= p.v_max_t * (1.0 + 4.0 * EPS)),
                }
            }
            if p.boundary == Boundary::Clamp {
                for q in s.herders.iter().chain(&s.targets) {
                    prop_assert!(q.x.abs() <= p.l && q.y.abs() <= p.l);
                }
            }
            // A herder that started outside the box is pulled into it by the clamp: skip those.
            let inside = |h: &Vec2| p.boundary == Boundary::Unbounded || (h.x.abs() <= p.l && h.y.abs() <= p.l);
            for (h0, h1) in h_before.iter().zip(&s.herders).filter(|(h0, _)| inside(h0)) {
                let d = h1 - h0;
                let step = p.v_max_h * p.dt;
                let slack = 4.0 * EPS * (h0.abs().max() + step);
                match p.speed_clamp {
                    SpeedClamp::PerComponent => prop_assert!(d.x.abs() <= step + slack && d.y.abs() <= step + slack),
                    SpeedClamp::Norm => prop_assert!(d.norm() <= step * (1.0 + 4.0 * EPS) + 2.0 * slack),
                }
            }
        }
      }
    }

    /// The kernel weight is in [0, 1] and non-increasing in distance.
    #[test]
    fn kernel_weight_in_unit_interval_and_non_increasing(
        d1 in prop_oneof![0.0..20.0, log_uniform(1e-12, 1e12)],
        d2 in prop_oneof![0.0..20.0, log_uniform(1e-12, 1e12)],
        beta in log_uniform(1e-6, 1e6),
        lambda in log_uniform(1e-6, 1e6),
    ) {
        let (a, b) = if d1 <= d2 { (d1, d2) } else { (d2, d1) };
        let (wa, wb) = (kernel_weight(a, beta, lambda), kernel_weight(b, beta, lambda));
        prop_assert!((0.0..=1.0).contains(&wa) && (0.0..=1.0).contains(&wb));
        prop_assert!(wa >= wb, "w({a}) = {wa} < w({b}) = {wb}");
        // The fast engine's weight too.
        let (fa, fb) = (kernel_weight_fast(a, beta, lambda), kernel_weight_fast(b, beta, lambda));
        prop_assert!((0.0..=1.0).contains(&fa) && (0.0..=1.0).contains(&fb));
        prop_assert!(fa >= fb, "fast w({a}) = {fa} < w({b}) = {fb}");
    }

    /// A lone herder pushes a target straight away from itself, with magnitude ≤ 1; on top of
    /// the target it pushes with zero force.
    #[test]
    fn lone_herder_pushes_away(t in point(100.0), h in point(100.0), beta in log_uniform(1e-3, 1e3), lambda in log_uniform(1e-3, 1e3)) {
      for engine in ENGINES {
        let pair = |t, h| match engine {
            Engine::Exact => pair_repulsion(t, h, beta, lambda),
            Engine::Fast | Engine::Batch => pair_repulsion_fast(t, h, lambda, 2.0 * beta / lambda),
        };
        let f = pair(t, h);
        let d = t - h;
        prop_assert!(f.x.is_finite() && f.y.is_finite());
        prop_assert!(f.norm() <= 1.0 + 4.0 * EPS);
        prop_assert!(f.dot(&d) >= 0.0);
        // Parallel to `d` (compared after rescaling: the fast weight can be ~1e-180 far away,
        // where `f.norm()` would underflow to 0, while the exact `tanh` rounds it to 0).
        let g = if f.amax() > 0.0 { f / f.amax() } else { f };
        prop_assert!((g.x * d.y - g.y * d.x).abs() <= 8.0 * EPS * g.norm() * d.norm());
        prop_assert_eq!(pair(t, t), Vec2::zeros());
        let mut sim = Simulator::new(ModelParams { beta, lambda, ..Default::default() }).unwrap().with_engine(engine);
        let mut field = Vec::new();
        sim.interaction_field(&[h], &[t], &mut field);
        prop_assert_eq!(field[0], f);
      }
    }

    /// The drift `−ζV + c·i^HT` commutes with translations and rotations of the whole scene.
    #[test]
    fn drift_is_translation_and_rotation_equivariant(
        t in point(50.0), v in point(1.0), hs in prop::collection::vec(point(50.0), 0..8),
        a in point(100.0), theta in 0.0..std::f64::consts::TAU,
        beta in 0.1f64..20.0, lambda in 0.5f64..10.0, c in 0.1f64..100.0, zeta in 0.1f64..10.0,
    ) {
        prop_assume!(hs.iter().all(|h| (t - h).norm() > 1e-2));
        let sim = Simulator::new(ModelParams { beta, lambda, c, zeta, ..Default::default() }).unwrap();
        let f = sim.drift(t, v, &hs);
        let tol = 1e-9 * (1.0 + c * hs.len() as f64 * (1.0 + beta / lambda));
        let moved: Vec<Vec2> = hs.iter().map(|h| h + a).collect();
        prop_assert!((sim.drift(t + a, v, &moved) - f).amax() <= tol);
        let r = nalgebra::Rotation2::new(theta);
        let turned: Vec<Vec2> = hs.iter().map(|h| r * h).collect();
        prop_assert!((sim.drift(r * t, r * v, &turned) - r * f).amax() <= tol);
    }

    /// The same seed gives bit-identical trajectories (see also `other_seed_other_trajectory`).
    #[test]
    fn determinism_per_seed(Rollout { params: p, state: s0, commands: us, seed } in params_and_state(3.0, 5, 12)) {
        prop_assume!(s0.num_targets() > 0);
        let run = |seed: u64, engine: Engine| {
            let mut sim = Simulator::new(p).unwrap().with_engine(engine);
            let mut s = s0.clone();
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for u in &us {
                sim.step(&mut s, u, &mut rng).unwrap();
            }
            bits(&s)
        };
        for engine in ENGINES {
            prop_assert_eq!(run(seed, engine), run(seed, engine));
        }
    }

    /// Batched stepping equals stepping each episode alone, bit for bit (episodes of different
    /// sizes, some large enough for the cell list).
    #[test]
    fn batched_equals_single(
        p in params_spread(2.0),
        episodes in prop::collection::vec((0usize..6, 0usize..20, any::<bool>(), any::<u64>()), 1..6),
        steps in 1usize..4,
    ) {
        let mut states = Vec::new();
        let mut rngs = Vec::new();
        for &(n, m, big, seed) in &episodes {
            let (n, m) = if big { (n + 30, m + 200) } else { (n, m) };
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            let ic = shepherd_sim::InitialCondition::Square { half_width: p.l.min(40.0) };
            states.push(State::sample(n, m, &ic, &ic, &mut r).unwrap());
            rngs.push(r);
        }
        let total: usize = states.iter().map(State::num_herders).sum();
        let controls: Vec<Vec2> = (0..total).map(|j| Vec2::new(j as f64 - 3.0, 2.0 - j as f64 * 0.5)).collect();
        let (states0, rngs0) = (states, rngs);
      for engine in ENGINES {
        let (mut states, mut rngs) = (states0.clone(), rngs0.clone());
        let (mut single, mut single_rngs) = (states.clone(), rngs.clone());
        let mut sim = Simulator::new(p).unwrap().with_engine(engine);
        for _ in 0..steps {
            sim.step_batch(&mut states, &controls, &mut rngs).unwrap();
            let mut off = 0;
            for (s, r) in single.iter_mut().zip(single_rngs.iter_mut()) {
                let n = s.num_herders();
                sim.step(s, &controls[off..off + n], r).unwrap();
                off += n;
            }
        }
        for (a, b) in states.iter().zip(&single) {
            prop_assert_eq!(bits(a), bits(b), "{:?}", engine);
        }
      }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// The bound the crate guarantees: a state with coordinates anywhere within
    /// ±MAX_COORDINATE (herders at −1e30 and targets at +1e30 included) steps to a finite state,
    /// with the paper's scales and every convention, and huge commands; a later step from a
    /// state that drifted beyond the bound is refused.
    #[test]
    fn states_anywhere_in_range_step_to_finite_states(
        conv in conventions(),
        s in state_anywhere(0..6, 0..10),
        us in prop::collection::vec(prop::collection::vec(shepherd_sim::proptest::command(), 6), 1..4),
        seed in any::<u64>(),
    ) {
        let (boundary, speed_clamp, integrator, interaction) = conv;
        let p = ModelParams { boundary, speed_clamp, integrator, interaction, ..Default::default() };
      for engine in ENGINES {
        let mut sim = Simulator::new(p).unwrap().with_engine(engine);
        let mut s = s.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = s.num_herders();
        let finite = |s: &State| s.herders.iter().chain(&s.targets).chain(&s.velocities).all(|v| v.x.is_finite() && v.y.is_finite());
        for (k, u) in us.iter().enumerate() {
            match sim.step(&mut s, &u[..n], &mut rng) {
                Ok(()) => prop_assert!(finite(&s), "{:?}", s),
                // A step can carry an agent at the bound beyond it (a target at 1e30 with a
                // velocity of 1e30); the next step is then refused, never NaN.
                Err(e) => prop_assert!(k > 0 && matches!(e, SimError::OutOfRange { .. }), "step {k}: {e}"),
            }
        }
      }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// The cell-list sum equals the exact sum within 1e-9 (the dropped force is below
    /// `tolerance` = 1e-12 per herder), for crowded, spread and far-apart herders.
    #[test]
    fn cell_list_equals_exact_sum(
        n in 1usize..120,
        m in 1usize..300,
        spread in log_uniform(1.0, 1e4),
        far in prop::collection::vec(log_uniform(1e3, 1e300), 0..3),
        beta in 1.0f64..20.0, lambda in 0.5f64..5.0, seed in any::<u64>(),
    ) {
        let ic = shepherd_sim::InitialCondition::Square { half_width: spread };
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let mut s = State::sample(n, m, &ic, &ic, &mut r).unwrap();
        for (j, x) in far.iter().enumerate() {
            s.herders[j % n] = Vec2::new(*x, -*x * 0.5);
        }
        let base = ModelParams { beta, lambda, boundary: Boundary::Unbounded, ..Default::default() };
      for engine in ENGINES {
        let mut exact = Simulator::new(ModelParams { interaction: InteractionEval::Exact, ..base }).unwrap().with_engine(engine);
        let mut cut = Simulator::new(ModelParams { interaction: InteractionEval::Cutoff { tolerance: 1e-12 }, ..base }).unwrap().with_engine(engine);
        let (mut fe, mut fc) = (Vec::new(), Vec::new());
        exact.interaction_field(&s.herders, &s.targets, &mut fe);
        cut.interaction_field(&s.herders, &s.targets, &mut fc);
        for (a, b) in fe.iter().zip(&fc) {
            prop_assert!((a - b).amax() <= 1e-9, "exact {a:?} vs cell list {b:?}");
            prop_assert!((a - b).norm() <= n as f64 * 1e-12 + 1e-13);
        }
        // And one step through each path agrees to the same order (clamps are 1-Lipschitz);
        // a herder beyond MAX_COORDINATE is refused by both (the field above is unchecked).
        let (mut se, mut sc) = (s.clone(), s.clone());
        let u = vec![Vec2::zeros(); n];
        let re = exact.step(&mut se, &u, &mut ChaCha8Rng::seed_from_u64(seed));
        let rc = cut.step(&mut sc, &u, &mut ChaCha8Rng::seed_from_u64(seed));
        // (Judged on the herders as placed: with `far.len() > n` a later value overwrites one.)
        if s.herders.iter().any(|h| h.amax() > MAX_COORDINATE) {
            prop_assert!(matches!(re, Err(SimError::OutOfRange { field: "herders", .. })), "{re:?}");
            prop_assert_eq!(rc, re);
            continue;
        }
        re.unwrap();
        rc.unwrap();
        for (a, b) in se.velocities.iter().zip(&sc.velocities) {
            prop_assert!((a - b).amax() <= 1e-9 * base.c * base.dt);
        }
      }
    }
}

/// `interaction_field` is bit-identical to the force inside `step` (zero velocity, σ tiny: the
/// step's velocity is then `c·f·Δt + noise`, so compare through a noiseless reconstruction).
#[test]
fn interaction_field_matches_step_force() {
    for (engine, (n, m)) in ENGINES
        .into_iter()
        .flat_map(|e| [(2, 5), (60, 500), (1, 5000)].map(|nm| (e, nm)))
    {
        let p = ModelParams {
            boundary: Boundary::Unbounded,
            v_max_t: 1e9,
            ..Default::default()
        };
        let ic = shepherd_sim::InitialCondition::Square { half_width: 20.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut s = State::sample(n, m, &ic, &ic, &mut rng).unwrap();
        let mut sim = Simulator::new(p).unwrap().with_engine(engine);
        let mut f = Vec::new();
        sim.interaction_field(&s.herders, &s.targets, &mut f);
        // Same noise draws as the step will make.
        let mut noise_rng = rng.clone();
        let noise: Vec<Vec2> = (0..m)
            .map(|_| {
                use rand::Rng;
                let x: f64 = noise_rng.sample(rand_distr::StandardNormal);
                let y: f64 = noise_rng.sample(rand_distr::StandardNormal);
                Vec2::new(x, y)
            })
            .collect();
        sim.step(&mut s, &vec![Vec2::zeros(); n], &mut rng).unwrap();
        for i in 0..m {
            let v0 = Vec2::zeros();
            let v = v0 + (f[i] * p.c - v0 * p.zeta) * p.dt + noise[i] * (p.sigma * p.dt.sqrt());
            assert_eq!(v, s.velocities[i], "target {i} of {n}x{m}, {engine:?}");
        }
    }
}

/// A different seed gives a different trajectory (with the paper's parameters: with extreme ones
/// every velocity can sit on its clamp, so this is not a property of all models).
#[test]
fn other_seed_other_trajectory() {
    let ic = shepherd_sim::InitialCondition::validation(100.0);
    let run = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut s = State::sample(2, 5, &ic, &ic, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        let mut sim = Simulator::new(ModelParams::default()).unwrap();
        for _ in 0..10 {
            sim.step(&mut s, &[Vec2::new(1.0, 0.0); 2], &mut rng)
                .unwrap();
        }
        bits(&s)
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

/// The inputs that overflowed the cell list's neighbourhood arithmetic in the debug profile
/// ("attempt to subtract with overflow": a target's cell coordinate saturated to `i64::MIN`
/// when the only herder sits at 1e20 or 1.69e161, far from every target): the force is the
/// exact one (zero), in every profile.
#[test]
fn cell_list_with_a_far_herder_does_not_overflow() {
    for far in [1e20, 7.75e77, 1.69e161] {
        let mut r = ChaCha8Rng::seed_from_u64(3);
        let ic = shepherd_sim::InitialCondition::Square { half_width: 50.0 };
        let mut s = State::sample(1, 5000, &ic, &ic, &mut r).unwrap();
        s.herders[0] = Vec2::new(far, -far * 0.5);
        let base = ModelParams {
            boundary: Boundary::Unbounded,
            ..Default::default()
        };
        for engine in ENGINES {
            let mut exact = Simulator::new(ModelParams {
                interaction: InteractionEval::Exact,
                ..base
            })
            .unwrap()
            .with_engine(engine);
            // Auto: 1 · 5000 > 4096 → the cell list
            let mut auto = Simulator::new(base).unwrap().with_engine(engine);
            let mut s = s.clone();
            let mut r = r.clone();
            let (mut fe, mut fa) = (Vec::new(), Vec::new());
            exact.interaction_field(&s.herders, &s.targets, &mut fe);
            auto.interaction_field(&s.herders, &s.targets, &mut fa);
            for (a, b) in fe.iter().zip(&fa) {
                assert!(
                    (a - b).amax() <= 1e-9,
                    "far {far}: exact {a:?} vs cell list {b:?}"
                );
            }
            let u = vec![Vec2::zeros(); 1];
            let stepped = auto.step(&mut s, &u, &mut r);
            if far > MAX_COORDINATE {
                assert!(matches!(stepped, Err(SimError::OutOfRange { .. })));
            } else {
                stepped.unwrap();
            }
        }
    }
}
