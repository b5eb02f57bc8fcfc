//! `Engine::Fast`: its kernel weight against `½(1 − tanh x)`, one fast step against one exact
//! step from the same state and RNG, and its instruction-set variants against each other.
//!
//! The step bound. Both engines draw the same normals and share every operation except the
//! force, so they differ by the force's difference `Δf`, carried through the update. Per pair,
//! the fast weight is within `1e-15` of the exact one (below, `weight_matches_tanh_on_a_dense_grid`),
//! and the exact `d·(w/r)` and the fast `d·(1/((1 + e)·r))` round differently by a few ulps of
//! `w ≤ 1`, so each component of `Δf` is at most `n·(1e-15 + 4ε) ≤ n·2e-15`. The velocity is
//! `v + (c·f − ζv)·Δt + noise`, so `|Δv| ≤ c·Δt·|Δf|` plus its own rounding (a few ulps of the
//! operands); the speed bound is a projection (1-Lipschitz) and the box clamp too; the position
//! moves by `Δt·v_old` (explicit: identical in both) or `Δt·v_new` (semi-implicit). Hence per
//! coordinate `|Δ| ≤ (1 + Δt)·c·Δt·n·2e-15 · 2 + 16ε·(1 + |value|)` (the factor 2 covering the
//! rounding of the norm bound's rescaling), which the proptest below checks.

use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_sim::fast::{
    Isa, interaction_field_fast, kernel_weight_fast, logistic_weight, pair_repulsion_fast,
};
use shepherd_sim::kernel::kernel_weight;
use shepherd_sim::proptest::{Rollout, params_spread, rollout};
use shepherd_sim::{Engine, InitialCondition, ModelParams, Simulator, State, Vec2};

const EPS: f64 = f64::EPSILON;

fn bits(s: &State) -> Vec<u64> {
    s.bit_pattern()
}

/// `1/(1 + e^{2x})` vs `½(1 − tanh x)` within `1e-15` on a grid of 1.6 million points over
/// `[−400, 400]` (denser near 0, where the weight changes), plus the extremes; in `[0, 1]`,
/// non-increasing, exactly 0 from `2x ≥ 40`, exactly 1 far left, never NaN.
#[test]
fn weight_matches_tanh_on_a_dense_grid() {
    let mut worst = (0.0f64, 0.0f64);
    let mut prev = 1.0f64;
    let grid = (0..=800_000)
        .map(|i| -400.0 + i as f64 * 1e-3)
        .chain((0..=800_000).map(|i| -20.0 + i as f64 * 5e-5));
    for x in grid {
        let (w, e) = (logistic_weight(x), 0.5 * (1.0 - x.tanh()));
        let err = (w - e).abs();
        if err > worst.0 {
            worst = (err, x);
        }
        assert!(err <= 1e-15, "x = {x}: fast {w} vs tanh {e}");
        assert!((0.0..=1.0).contains(&w), "x = {x}: {w}");
    }
    eprintln!("worst |fast − tanh| = {:e} at x = {}", worst.0, worst.1);
    // Monotone along a sorted grid.
    for i in 0..=800_000 {
        let w = logistic_weight(-400.0 + i as f64 * 1e-3);
        assert!(w <= prev, "not non-increasing at step {i}");
        prev = w;
    }
    for x in [20.0, 20.5, 354.0, 1e10, 1e300, f64::MAX, f64::INFINITY] {
        assert_eq!(logistic_weight(x), 0.0, "{x}");
    }
    for x in [-40.0, -1e10, -f64::MAX, f64::NEG_INFINITY] {
        assert_eq!(logistic_weight(x), 1.0, "{x}");
    }
    assert_eq!(logistic_weight(0.0), 0.5);
    assert!(!logistic_weight(f64::NAN).is_nan());
    // Through the distance form, with the paper's β, λ.
    for i in 0..100_000 {
        let d = i as f64 * 1e-3;
        let (w, e) = (kernel_weight_fast(d, 5.0, 2.5), kernel_weight(d, 5.0, 2.5));
        assert!((w - e).abs() <= 1e-15, "d = {d}: {w} vs {e}");
    }
}

fn scene(seed: u64, n: usize, m: usize, half: f64) -> (Vec<Vec2>, Vec<Vec2>) {
    let ic = InitialCondition::Square { half_width: half };
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let mut s = State::sample(n, m, &ic, &ic, &mut r).unwrap();
    // Coincident pairs (zero force) and a far herder.
    if n > 1 && m > 2 {
        s.targets[1] = s.herders[0];
        s.herders[n - 1] = Vec2::new(1e30, -1e30);
    }
    (s.herders, s.targets)
}

/// Every instruction-set variant this CPU runs gives the same bits as the portable one, and the
/// same as the scalar pair function summed in herder order: the kernel field, and whole fast
/// trajectories through `step` and `step_batch`.
#[test]
fn isa_variants_agree_bit_for_bit() {
    let isas = Isa::available();
    eprintln!("available: {isas:?}");
    for (seed, n, m, half) in [
        (1, 2, 5, 3.0),
        (2, 10, 100, 10.0),
        (3, 7, 13, 50.0),
        (4, 1, 1, 1.0),
    ] {
        let (hs, ts) = scene(seed, n, m, half);
        for (beta, lambda) in [(5.0, 2.5), (0.01, 30.0), (1e3, 1e-3)] {
            let scalar: Vec<Vec2> = ts
                .iter()
                .map(|&t| {
                    hs.iter().fold(Vec2::zeros(), |acc, &h| {
                        acc + pair_repulsion_fast(t, h, lambda, 2.0 * beta / lambda)
                    })
                })
                .collect();
            for &isa in &isas {
                let mut f = Vec::new();
                interaction_field_fast(isa, &hs, &ts, beta, lambda, &mut f);
                for (a, b) in f.iter().zip(&scalar) {
                    assert_eq!(
                        (a.x.to_bits(), a.y.to_bits()),
                        (b.x.to_bits(), b.y.to_bits()),
                        "{isa:?} n {n} m {m} β {beta} λ {lambda}"
                    );
                }
            }
        }
    }
    // Whole trajectories, single and batched (mixed sizes, one large enough for the cell list).
    let run = |isa: Isa, batched: bool| {
        let mut sim = Simulator::new(ModelParams::default())
            .unwrap()
            .with_engine(Engine::Fast);
        assert!(sim.set_isa(isa));
        let ic = InitialCondition::Square { half_width: 5.0 };
        let sizes = [(2, 5), (3, 9), (0, 4), (2, 0), (40, 200), (1, 17)];
        let mut rngs: Vec<ChaCha8Rng> = (0..sizes.len() as u64)
            .map(ChaCha8Rng::seed_from_u64)
            .collect();
        let mut states: Vec<State> = sizes
            .iter()
            .zip(rngs.iter_mut())
            .map(|(&(n, m), r)| State::sample(n, m, &ic, &ic, r).unwrap())
            .collect();
        let total: usize = sizes.iter().map(|s| s.0).sum();
        let u: Vec<Vec2> = (0..total)
            .map(|j| Vec2::new(1.0 - j as f64 * 0.1, 0.5))
            .collect();
        for _ in 0..20 {
            if batched {
                sim.step_batch(&mut states, &u, &mut rngs).unwrap();
            } else {
                let mut off = 0;
                for (s, r) in states.iter_mut().zip(rngs.iter_mut()) {
                    let n = s.num_herders();
                    sim.step(s, &u[off..off + n], r).unwrap();
                    off += n;
                }
            }
        }
        states.iter().flat_map(bits).collect::<Vec<u64>>()
    };
    let reference = run(Isa::Portable, false);
    for &isa in &isas {
        assert_eq!(run(isa, false), reference, "{isa:?} step");
        assert_eq!(run(isa, true), reference, "{isa:?} step_batch");
    }
}

/// An ISA the CPU lacks is refused, and the default is the widest available.
#[test]
fn isa_selection() {
    let mut sim = Simulator::new(ModelParams::default()).unwrap();
    assert_eq!(sim.engine(), Engine::Exact);
    assert!(Isa::available().contains(&sim.isa()));
    for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
        assert_eq!(sim.set_isa(isa), isa.is_available());
    }
    sim.set_engine(Engine::Fast);
    assert_eq!(sim.engine(), Engine::Fast);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// One fast step from a random valid state, with cloned RNGs, is within the bound derived
    /// at the top of this file of one exact step, per coordinate; and the fast engine's RNG
    /// consumption is the exact engine's (the RNGs end in the same state).
    #[test]
    fn fast_step_is_within_rounding_of_exact(Rollout { params: p, state: s0, commands: us, seed } in rollout(params_spread(3.0), 0..=8usize, 0..=24usize, 1..2usize)) {
        let mut exact = Simulator::new(p).unwrap();
        let mut fast = Simulator::new(p).unwrap().with_engine(Engine::Fast);
        let (mut a, mut b) = (s0.clone(), s0.clone());
        let mut ra = ChaCha8Rng::seed_from_u64(seed);
        let mut rb = ra.clone();
        exact.step(&mut a, &us[0], &mut ra).unwrap();
        fast.step(&mut b, &us[0], &mut rb).unwrap();
        prop_assert_eq!(ra.get_word_pos(), rb.get_word_pos());
        let n = s0.num_herders() as f64;
        let df = 2.0 * p.c * p.dt * n * 2e-15 * (1.0 + p.dt);
        let pairs = a.targets.iter().zip(&b.targets).chain(a.velocities.iter().zip(&b.velocities));
        for (x, y) in pairs {
            for (u, v) in [(x.x, y.x), (x.y, y.y)] {
                let tol = df + 16.0 * EPS * (1.0 + u.abs());
                prop_assert!((u - v).abs() <= tol, "exact {u} vs fast {v}: {} > {tol}", (u - v).abs());
            }
        }
        let hb = |s: &State| s.herders.iter().map(|h| (h.x.to_bits(), h.y.to_bits())).collect::<Vec<_>>();
        prop_assert_eq!(hb(&a), hb(&b));
    }
}

/// FNV-1a over the bit patterns of a sequence of states.
fn fnv(states: &[State]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for s in states {
        for w in bits(s) {
            for b in w.to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    h
}

/// The fast engine's cell list (large herds) is pinned to the bits of its first, scalar
/// implementation (recorded at f7ccc83, one target and one pair at a time in cell order): a
/// packed crowd with a herder fence around it, where almost every target has dozens of herders
/// within the cutoff, and a spread layout with targets outside the herders' grid; every ISA.
#[test]
fn fast_cell_list_keeps_its_bits() {
    let case = |packed: bool, isa: Isa| {
        let mut sim = Simulator::new(ModelParams::default())
            .unwrap()
            .with_engine(Engine::Fast);
        assert!(sim.set_isa(isa));
        let mut rng = ChaCha8Rng::seed_from_u64(if packed { 11 } else { 12 });
        let mut s = if packed {
            let inner = InitialCondition::Disc {
                radius: 9.0,
                law: shepherd_sim::RadiusLaw::AreaUniform,
            };
            let mut s = State::sample(60, 3000, &inner, &inner, &mut rng).unwrap();
            for (j, h) in s.herders.iter_mut().enumerate() {
                let a = j as f64 * std::f64::consts::TAU / 60.0;
                let r = if j % 3 == 0 { 4.0 } else { 10.5 };
                *h = Vec2::new(r * a.cos(), r * a.sin());
            }
            s
        } else {
            let ic = InitialCondition::Square { half_width: 60.0 };
            let mut s = State::sample(40, 2500, &ic, &ic, &mut rng).unwrap();
            s.targets[7] = Vec2::new(500.0, -400.0);
            s.targets[8] = s.herders[3];
            s
        };
        let mut out = Vec::new();
        for k in 0..15 {
            let u: Vec<Vec2> = (0..s.num_herders())
                .map(|j| Vec2::new((j as f64 * 0.7 + k as f64).sin() * 5.0, 1.0))
                .collect();
            sim.step(&mut s, &u, &mut rng).unwrap();
            out.push(s.clone());
        }
        fnv(&out)
    };
    for &isa in &Isa::available() {
        assert_eq!(case(true, isa), 0xbf32_2de2_0fc6_7043, "packed, {isa:?}");
        assert_eq!(case(false, isa), 0x455e_2d9a_dbe7_a197, "spread, {isa:?}");
    }
}
