//! The structure-of-arrays batch engine (`shepherd_sim::batch`): its determinism (an episode's
//! bits depend on its own stream only, whatever the batch and the ISA), its step against the
//! fast and exact engines with the same normals injected, its normal sampler (accuracy against
//! `libm`, moments, Kolmogorov–Smirnov against Φ, independence), the Ornstein–Uhlenbeck laws of
//! a free target, the invariants of `tests/invariants.rs`, and its typed errors.
//!
//! The step bound against the exact engine is the one derived at the top of `tests/fast.rs`:
//! with the same normals the batch step is bit for bit the fast step (checked below), which is
//! within `(1 + Δt)·c·Δt·n·2e-15·2 + 16ε(1 + |value|)` per coordinate of the exact step.

use proptest::prelude::*;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use shepherd_sim::batch::{BatchSimulator, BatchState, sample_normals, sample_normals_with};
use shepherd_sim::fast::Isa;
use shepherd_sim::proptest::{Rollout, conventions, params_spread, rollout, state_anywhere};
use shepherd_sim::{
    Boundary, Engine, InitialCondition, InteractionEval, ModelParams, SimError, Simulator,
    SpeedClamp, State, Vec2,
};

const EPS: f64 = f64::EPSILON;

/// The batch engine sums every pair: the tests use the exact sum for every engine.
fn exact_sum(p: ModelParams) -> ModelParams {
    ModelParams {
        interaction: InteractionEval::Exact,
        ..p
    }
}

fn bits(states: &[State]) -> Vec<u64> {
    states.iter().flat_map(State::bit_pattern).collect()
}

fn episodes(e: usize, n: usize, m: usize, half: f64, seed: u64) -> (Vec<State>, Vec<ChaCha8Rng>) {
    let ic = InitialCondition::Square { half_width: half };
    let mut rngs: Vec<ChaCha8Rng> = (0..e as u64)
        .map(|i| ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1000).wrapping_add(i)))
        .collect();
    let states = rngs
        .iter_mut()
        .map(|r| State::sample(n, m, &ic, &ic, r).unwrap())
        .collect();
    (states, rngs)
}

fn controls_for(e: usize, n: usize, step: usize) -> Vec<Vec2> {
    (0..e * n)
        .map(|i| {
            Vec2::new(
                ((i + step) % 7) as f64 - 3.0,
                2.0 - ((i * 3 + step) % 5) as f64,
            )
        })
        .collect()
}

/// Runs `steps` batch steps with `isa`; returns the final states.
fn run_batch(
    p: ModelParams,
    isa: Isa,
    states: &[State],
    rngs: &mut [ChaCha8Rng],
    steps: usize,
    controls: impl Fn(usize) -> Vec<Vec2>,
) -> Vec<State> {
    let mut sim = BatchSimulator::new(p).unwrap();
    assert!(sim.set_isa(isa));
    let mut b = BatchState::from_states(states).unwrap();
    for k in 0..steps {
        sim.step(&mut b, &controls(k), rngs).unwrap();
    }
    b.to_states()
}

/// Every ISA gives the portable bits: the sampler, and whole trajectories under every
/// convention (box or not, both speed clamps, both integrators).
#[test]
fn isa_variants_agree_bit_for_bit() {
    let isas = Isa::available();
    eprintln!("available: {isas:?}");
    let mut z0 = vec![Vec2::zeros(); 1000];
    sample_normals_with(Isa::Portable, &mut ChaCha8Rng::seed_from_u64(9), &mut z0);
    for &isa in &isas {
        let mut z = vec![Vec2::zeros(); 1000];
        sample_normals_with(isa, &mut ChaCha8Rng::seed_from_u64(9), &mut z);
        let b = |v: &[Vec2]| {
            v.iter()
                .flat_map(|p| [p.x.to_bits(), p.y.to_bits()])
                .collect::<Vec<_>>()
        };
        assert_eq!(b(&z), b(&z0), "{isa:?} sampler");
    }
    for boundary in [Boundary::Clamp, Boundary::Unbounded] {
        for speed_clamp in [SpeedClamp::PerComponent, SpeedClamp::Norm] {
            for integrator in [
                shepherd_sim::Integrator::Explicit,
                shepherd_sim::Integrator::SemiImplicit,
            ] {
                let p = ModelParams {
                    boundary,
                    speed_clamp,
                    integrator,
                    l: 6.0,
                    rho_g: 1.0,
                    ..Default::default()
                };
                let (s0, r0) = episodes(37, 3, 7, 5.0, 1);
                let run = |isa| {
                    let mut r = r0.clone();
                    bits(&run_batch(p, isa, &s0, &mut r, 30, |k| {
                        controls_for(37, 3, k)
                    }))
                };
                let reference = run(Isa::Portable);
                for &isa in &isas {
                    assert_eq!(run(isa), reference, "{isa:?} {p:?}");
                }
            }
        }
    }
}

/// Episode `e`'s trajectory depends on its own state, commands and stream only: stepped in a
/// batch of 37, alone, and in a shuffled batch of other companions (another size of padding),
/// it has the same bits.
#[test]
fn an_episode_depends_on_its_own_stream_only() {
    let p = ModelParams::default();
    let (n, m, steps) = (2, 5, 40);
    let (s0, r0) = episodes(37, n, m, 4.0, 2);
    // Commands per episode, whatever its place in the batch.
    let cmd = |e: usize, k: usize| controls_for(37, n, k)[e * n..(e + 1) * n].to_vec();
    let together = {
        let mut r = r0.clone();
        run_batch(p, Isa::detected(), &s0, &mut r, steps, |k| {
            controls_for(37, n, k)
        })
    };
    for e in [0, 5, 17, 36] {
        let mut r = vec![r0[e].clone()];
        let alone = run_batch(p, Isa::detected(), &s0[e..=e], &mut r, steps, |k| cmd(e, k));
        assert_eq!(bits(&alone), bits(&together[e..=e]), "episode {e} alone");
    }
    // Episodes 36, 3, 20, 11, … in that order, 19 of them.
    let order: Vec<usize> = (0..19).map(|i| (36 + i * 17) % 37).collect();
    let states: Vec<State> = order.iter().map(|&e| s0[e].clone()).collect();
    let mut rngs: Vec<ChaCha8Rng> = order.iter().map(|&e| r0[e].clone()).collect();
    let shuffled = run_batch(p, Isa::detected(), &states, &mut rngs, steps, |k| {
        order.iter().flat_map(|&e| cmd(e, k)).collect()
    });
    for (i, &e) in order.iter().enumerate() {
        assert_eq!(
            bits(&shuffled[i..=i]),
            bits(&together[e..=e]),
            "episode {e} shuffled"
        );
    }
}

/// One batch step consumes exactly 3 words per target from each episode's stream, and its
/// normals are those of `sample_normals` on that stream.
#[test]
fn step_draws_the_sampler_normals() {
    let p = exact_sum(ModelParams::default());
    let (s0, r0) = episodes(20, 2, 6, 5.0, 3);
    let u = controls_for(20, 2, 0);
    let mut drawn = BatchState::from_states(&s0).unwrap();
    let mut r = r0.clone();
    let mut sim = BatchSimulator::new(p).unwrap();
    sim.step(&mut drawn, &u, &mut r).unwrap();
    let mut normals = Vec::new();
    for (rng0, after) in r0.iter().zip(&r) {
        let mut rng = rng0.clone();
        let mut z = vec![Vec2::zeros(); 6];
        sample_normals(&mut rng, &mut z);
        normals.extend(z);
        assert_eq!(rng.get_word_pos(), after.get_word_pos());
        assert_eq!(after.get_word_pos() - rng0.get_word_pos(), 3 * 6);
    }
    let mut given = BatchState::from_states(&s0).unwrap();
    sim.step_with_normals(&mut given, &u, &normals).unwrap();
    assert_eq!(bits(&drawn.to_states()), bits(&given.to_states()));
}

/// Every normal is within `1e-14` of `√(−2 ln u)·(cos θ, sin θ)` evaluated with `libm`, from
/// the words the module docs define.
#[test]
fn sampler_matches_the_box_muller_formula() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut words = rng.clone();
    let mut z = vec![Vec2::zeros(); 200_000];
    sample_normals(&mut rng, &mut z);
    let mut worst = 0.0f64;
    for v in &z {
        let w = words.next_u64();
        let a = words.next_u32();
        let u = 1.0 - (w >> 12) as f64 * 2f64.powi(-52);
        let theta = 4.0 * ((a as f64 + 0.5) * 2f64.powi(-32) - 0.5) * std::f64::consts::FRAC_PI_2;
        let r = (-2.0 * u.ln()).sqrt();
        let (x, y) = (r * theta.cos(), r * theta.sin());
        let err = (x - v.x).abs().max((y - v.y).abs());
        worst = worst.max(err);
        assert!(err <= 1e-14, "{v:?} vs ({x}, {y})");
    }
    eprintln!("worst |batch − libm| = {worst:e}");
    // The extremes of `u`: 1 (radius 0) and 2^−52 (radius √(104 ln 2) ≈ 8.49).
    assert!(z.iter().all(|v| v.norm() <= 8.5));
}

/// `Φ(x)` to ~1e-7 (Numerical Recipes' `erfcc`, fractional error < 1.2e-7): ample for a KS
/// test at `n = 10⁶` (critical distance ≈ 1.6e-3).
fn phi(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 {
        1.0 - 0.5 * erfc
    } else {
        0.5 * erfc
    }
}

fn ks_distance(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len() as f64;
    xs.iter().enumerate().fold(0.0f64, |d, (i, &x)| {
        let f = phi(x);
        d.max((f - i as f64 / n).abs())
            .max(((i + 1) as f64 / n - f).abs())
    })
}

/// 10⁶ pairs: mean, variance, skewness and excess kurtosis of each coordinate within 5
/// standard errors of N(0, 1)'s; the KS distance to Φ below the 0.1 % critical value
/// (1.95/√n); `x` and `y` uncorrelated, and so are `x²` and `y²` and consecutive draws
/// (a dependence Box–Muller could leave would show there).
#[test]
fn sampler_statistics() {
    let n = 1_000_000;
    let mut z = vec![Vec2::zeros(); n];
    // Two streams, so that the words cross block boundaries in both phases.
    sample_normals(&mut ChaCha8Rng::seed_from_u64(21), &mut z[..n / 2]);
    sample_normals(&mut ChaCha8Rng::seed_from_u64(22), &mut z[n / 2..]);
    let nf = n as f64;
    let se = |var_of_stat: f64| (var_of_stat / nf).sqrt();
    for (name, xs) in [
        ("x", z.iter().map(|v| v.x).collect::<Vec<_>>()),
        ("y", z.iter().map(|v| v.y).collect::<Vec<_>>()),
    ] {
        let mean = xs.iter().sum::<f64>() / nf;
        let m2 = xs.iter().map(|x| x * x).sum::<f64>() / nf;
        let m3 = xs.iter().map(|x| x.powi(3)).sum::<f64>() / nf;
        let m4 = xs.iter().map(|x| x.powi(4)).sum::<f64>() / nf;
        eprintln!(
            "{name}: mean {mean:.2e}, var {m2:.5}, skew {m3:.2e}, kurt {:.4}",
            m4 - 3.0
        );
        assert!(mean.abs() < 5.0 * se(1.0), "{name} mean {mean}");
        assert!((m2 - 1.0).abs() < 5.0 * se(2.0), "{name} variance {m2}");
        assert!(m3.abs() < 5.0 * se(15.0), "{name} skewness {m3}");
        assert!((m4 - 3.0).abs() < 5.0 * se(96.0), "{name} kurtosis {m4}");
        let d = ks_distance(xs);
        eprintln!(
            "{name}: KS distance {d:.2e} (0.1 % critical {:.2e})",
            1.95 / nf.sqrt()
        );
        assert!(d < 1.95 / nf.sqrt(), "{name} KS {d}");
    }
    let corr = |a: &dyn Fn(usize) -> f64, b: &dyn Fn(usize) -> f64, len: usize| {
        let (ma, mb) = (
            (0..len).map(a).sum::<f64>() / len as f64,
            (0..len).map(b).sum::<f64>() / len as f64,
        );
        let cov = (0..len).map(|i| (a(i) - ma) * (b(i) - mb)).sum::<f64>();
        let va = (0..len).map(|i| (a(i) - ma).powi(2)).sum::<f64>();
        let vb = (0..len).map(|i| (b(i) - mb).powi(2)).sum::<f64>();
        cov / (va * vb).sqrt()
    };
    let lim = 5.0 / nf.sqrt();
    let c_xy = corr(&|i| z[i].x, &|i| z[i].y, n);
    let c_sq = corr(&|i| z[i].x * z[i].x, &|i| z[i].y * z[i].y, n);
    let c_lag = corr(&|i| z[i].x, &|i| z[i + 1].x, n - 1);
    let c_lag_y = corr(&|i| z[i].y, &|i| z[i + 1].x, n - 1);
    eprintln!("corr x,y {c_xy:.2e}; x²,y² {c_sq:.2e}; lag 1 {c_lag:.2e}, {c_lag_y:.2e}");
    for c in [c_xy, c_sq, c_lag, c_lag_y] {
        assert!(c.abs() < lim, "correlation {c}");
    }
    // The radius² is Exp(1/2): P(r² > 2 ln 10) = 0.1 (in the 2D sense, x and y jointly).
    let frac = z
        .iter()
        .filter(|v| v.norm_squared() > 2.0 * 10f64.ln())
        .count() as f64
        / nf;
    assert!(
        (frac - 0.1).abs() < 5.0 * (0.09 / nf).sqrt(),
        "P(r² > 2 ln 10) = {frac}"
    );
}

/// Free targets (no herders, no box, the speed clamp out of reach) in `E` episodes of `m` targets:
/// `(var, msd at lags)` as in `tests/statistics.rs`.
fn free_targets(dt: f64, lags: &[usize], seed: u64) -> (ModelParams, f64, Vec<f64>) {
    let p = ModelParams {
        dt,
        boundary: Boundary::Unbounded,
        v_max_t: 1e9,
        ..Default::default()
    };
    let (e, m) = (200, 100);
    let a = 1.0 - p.zeta * p.dt;
    let sd = (p.sigma * p.sigma * p.dt / (1.0 - a * a)).sqrt();
    let mut init = ChaCha8Rng::seed_from_u64(seed ^ 0x5157);
    let states: Vec<State> = (0..e)
        .map(|_| {
            let mut s = State::at_rest(vec![], vec![Vec2::zeros(); m]).unwrap();
            for v in &mut s.velocities {
                let (x, y): (f64, f64) = (init.sample(StandardNormal), init.sample(StandardNormal));
                *v = Vec2::new(x, y) * sd;
            }
            s
        })
        .collect();
    let mut b = BatchState::from_states(&states).unwrap();
    let mut rngs: Vec<ChaCha8Rng> = (0..e as u64)
        .map(|i| ChaCha8Rng::seed_from_u64(seed * 7919 + i))
        .collect();
    let mut sim = BatchSimulator::new(p).unwrap();
    let steps = *lags.iter().max().unwrap();
    let (mut sum_v2, mut msd) = (0.0, vec![0.0; lags.len()]);
    let mut out = states.clone();
    for k in 1..=steps {
        sim.step(&mut b, &[], &mut rngs).unwrap();
        b.write_states(&mut out).unwrap();
        sum_v2 += out
            .iter()
            .flat_map(|s| s.velocities.iter())
            .map(|v| v.norm_squared())
            .sum::<f64>();
        if let Some(i) = lags.iter().position(|&l| l == k) {
            msd[i] = out
                .iter()
                .flat_map(|s| s.targets.iter())
                .map(|t| t.norm_squared())
                .sum::<f64>()
                / (2 * e * m) as f64;
        }
    }
    (p, sum_v2 / (2 * e * m * steps) as f64, msd)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn discrete_var(p: &ModelParams) -> f64 {
    let a = 1.0 - p.zeta * p.dt;
    p.sigma * p.sigma * p.dt / (1.0 - a * a)
}

fn discrete_msd(p: &ModelParams, k: usize) -> f64 {
    let a = 1.0 - p.zeta * p.dt;
    let s: f64 = (1..k).map(|l| (k - l) as f64 * a.powi(l as i32)).sum();
    p.dt * p.dt * discrete_var(p) * (k as f64 + 2.0 * s)
}

/// The Ornstein–Uhlenbeck laws of `tests/statistics.rs`, against the batch engine: at
/// `Δt = 0.01` the stationary variance within 2 % of `σ²/(2ζ)` and the MSD within 3 % of the
/// continuous law; at the paper's `Δt = 0.05` the discrete (AR(1)) laws within 1 % / 3 %.
#[test]
fn free_target_is_ornstein_uhlenbeck() {
    let lags = [1, 50, 200, 500, 1000];
    let (p, var, msd) = free_targets(0.01, &lags, 1);
    eprintln!("dt 0.01: var {var}, msd {msd:?}");
    assert!(rel(var, 0.5) < 0.02, "variance {var}");
    assert!(rel(var, discrete_var(&p)) < 0.01);
    for (&k, &d) in lags.iter().zip(&msd) {
        let t = k as f64 * p.dt;
        let ou = (p.zeta * t - 1.0 + (-p.zeta * t).exp()) * p.sigma * p.sigma / p.zeta.powi(3);
        assert!(rel(d, ou) < 0.03, "MSD at t = {t}: {d} vs OU {ou}");
        assert!(rel(d, discrete_msd(&p, k)) < 0.03);
    }
    let lags = [1, 10, 40, 100, 200];
    let (p, var, msd) = free_targets(0.05, &lags, 2);
    eprintln!("dt 0.05: var {var}, msd {msd:?}");
    assert!(rel(var, discrete_var(&p)) < 0.01, "variance {var}");
    for (&k, &d) in lags.iter().zip(&msd) {
        assert!(rel(d, discrete_msd(&p, k)) < 0.03, "MSD at k = {k}: {d}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// With the normals the exact engine draws (two `StandardNormal`s per target, x then y)
    /// injected, one batch step is bit for bit `Engine::Fast`'s step, and within the bound of
    /// `tests/fast.rs` of the exact step, for every convention and parameters over 3 decades.
    #[test]
    fn injected_normals_give_the_fast_step(
        Rollout { params: p, state: s0, commands: us, seed } in rollout(params_spread(3.0), 0..=8usize, 0..=24usize, 1..2usize),
        copies in 1usize..4,
    ) {
        let p = exact_sum(p);
        let (n, m) = (s0.num_herders(), s0.num_targets());
        let states = vec![s0.clone(); copies];
        let mut normals = Vec::new();
        let mut rngs = Vec::new();
        for c in 0..copies as u64 {
            let r = ChaCha8Rng::seed_from_u64(seed.wrapping_add(c));
            let mut d = r.clone();
            for _ in 0..m {
                let (x, y): (f64, f64) = (d.sample(StandardNormal), d.sample(StandardNormal));
                normals.push(Vec2::new(x, y));
            }
            rngs.push(r);
        }
        let controls: Vec<Vec2> = (0..copies).flat_map(|_| us[0].iter().copied()).collect();
        let mut b = BatchState::from_states(&states).unwrap();
        let mut sim = BatchSimulator::new(p).unwrap();
        sim.step_with_normals(&mut b, &controls, &normals).unwrap();
        let got = b.to_states();
        let mut fast = Simulator::new(p).unwrap().with_engine(Engine::Fast);
        let mut exact = Simulator::new(p).unwrap();
        for (c, r) in rngs.iter().enumerate() {
            let (mut a, mut f) = (s0.clone(), s0.clone());
            fast.step(&mut f, &us[0], &mut r.clone()).unwrap();
            exact.step(&mut a, &us[0], &mut r.clone()).unwrap();
            prop_assert_eq!(f.bit_pattern(), got[c].bit_pattern());
            let df = 2.0 * p.c * p.dt * n as f64 * 2e-15 * (1.0 + p.dt);
            let pairs = a.targets.iter().zip(&got[c].targets).chain(a.velocities.iter().zip(&got[c].velocities));
            for (x, y) in pairs {
                for (u, v) in [(x.x, y.x), (x.y, y.y)] {
                    let tol = df + 16.0 * EPS * (1.0 + u.abs());
                    prop_assert!((u - v).abs() <= tol, "exact {} vs batch {}", u, v);
                }
            }
            prop_assert_eq!(&a.herders, &got[c].herders);
        }
    }

    /// The invariants of `tests/invariants.rs`: speed bounds, the box, the herders'
    /// displacement, and a finite state after every step.
    #[test]
    fn clamps_hold_and_everything_stays_finite(
        Rollout { params: p, state: s0, commands: us, seed } in rollout(params_spread(6.0), 0..=8usize, 0..=24usize, 1..6usize),
    ) {
        let p = exact_sum(p);
        let mut b = BatchState::from_states(std::slice::from_ref(&s0)).unwrap();
        let mut sim = BatchSimulator::new(p).unwrap();
        let mut rng = [ChaCha8Rng::seed_from_u64(seed)];
        for u in &us {
            let before = b.episode(0).unwrap();
            sim.step(&mut b, u, &mut rng).unwrap();
            let s = b.episode(0).unwrap();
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
            let inside = |h: &Vec2| p.boundary == Boundary::Unbounded || (h.x.abs() <= p.l && h.y.abs() <= p.l);
            for (h0, h1) in before.herders.iter().zip(&s.herders).filter(|(h0, _)| inside(h0)) {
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

    /// A state anywhere within ±MAX_COORDINATE steps to a finite state; a later step from a
    /// state that drifted beyond the bound is refused (`OutOfRange`), never NaN.
    #[test]
    fn states_anywhere_in_range_step_to_finite_states(
        conv in conventions(),
        s in state_anywhere(0..6, 0..10),
        us in prop::collection::vec(prop::collection::vec(shepherd_sim::proptest::command(), 6), 1..4),
        seed in any::<u64>(),
    ) {
        let (boundary, speed_clamp, integrator, _) = conv;
        let p = exact_sum(ModelParams { boundary, speed_clamp, integrator, ..Default::default() });
        let mut sim = BatchSimulator::new(p).unwrap();
        let mut b = BatchState::from_states(std::slice::from_ref(&s)).unwrap();
        let mut rng = [ChaCha8Rng::seed_from_u64(seed)];
        let n = s.num_herders();
        for (k, u) in us.iter().enumerate() {
            match sim.step(&mut b, &u[..n], &mut rng) {
                Ok(()) => {
                    let s = b.episode(0).unwrap();
                    let finite = s.herders.iter().chain(&s.targets).chain(&s.velocities).all(|v| v.x.is_finite() && v.y.is_finite());
                    prop_assert!(finite, "{:?}", s);
                }
                Err(e) => prop_assert!(k > 0 && matches!(e, SimError::OutOfRange { .. }), "step {}: {}", k, e),
            }
        }
    }

    /// `from_states` → `to_states` is the identity, bit for bit (signed zeros included).
    #[test]
    fn round_trip_is_exact(states in prop::collection::vec(shepherd_sim::proptest::state(3, 4, 50.0), 0..20)) {
        let b = BatchState::from_states(&states).unwrap();
        prop_assert_eq!(b.episodes(), states.len());
        prop_assert_eq!(bits(&b.to_states()), bits(&states));
    }
}

/// Typed errors, never panics, and on error nothing moves and nothing is drawn.
#[test]
fn errors_are_typed_and_leave_everything_untouched() {
    let cut = ModelParams {
        interaction: InteractionEval::Cutoff { tolerance: 1e-12 },
        ..Default::default()
    };
    assert!(matches!(
        BatchSimulator::new(cut),
        Err(SimError::Inconsistent(_))
    ));
    let bad = ModelParams {
        dt: f64::NAN,
        ..Default::default()
    };
    assert!(matches!(
        BatchSimulator::new(bad),
        Err(SimError::NotFinite { field: "dt", .. })
    ));
    let mut sim = BatchSimulator::new(ModelParams::default()).unwrap();
    assert!(sim.set_params(cut).is_err());
    assert_eq!(*sim.params(), ModelParams::default());

    let (s0, r0) = episodes(5, 2, 5, 5.0, 4);
    // Mixed sizes, invalid states.
    let mut mixed = s0.clone();
    mixed[3].targets.pop();
    mixed[3].velocities.pop();
    assert!(matches!(
        BatchState::from_states(&mixed),
        Err(SimError::SizeMismatch {
            field: "targets",
            expected: 5,
            got: 4
        })
    ));
    let mut nan = s0.clone();
    nan[1].velocities[2].x = f64::NAN;
    assert!(matches!(
        BatchState::from_states(&nan),
        Err(SimError::NonFiniteValue {
            field: "velocities",
            index: 2
        })
    ));
    let mut b = BatchState::from_states(&s0).unwrap();
    assert!(b.set_episode(5, &s0[0]).is_err());
    assert!(b.set_episode(0, &nan[1]).is_err());
    assert!(b.episode(5).is_none());
    let mut out = s0.clone();
    assert!(b.write_states(&mut out[1..]).is_err());

    let before = bits(&b.to_states());
    let mut r = r0.clone();
    let pos = |r: &[ChaCha8Rng]| r.iter().map(|x| x.get_word_pos()).collect::<Vec<_>>();
    let u = controls_for(5, 2, 0);
    let mut nan_u = u.clone();
    nan_u[7].y = f64::INFINITY;
    let cases: Vec<(Result<(), SimError>, &str)> = vec![
        (sim.step(&mut b, &u[1..], &mut r), "controls"),
        (sim.step(&mut b, &u, &mut r[1..]), "rngs"),
        (sim.step(&mut b, &nan_u, &mut r), "controls"),
        (
            sim.step_with_normals(&mut b, &u, &[Vec2::zeros(); 24]),
            "normals",
        ),
        (
            sim.step_with_normals(&mut b, &u, &[Vec2::new(f64::NAN, 0.0); 25]),
            "normals",
        ),
    ];
    for (res, field) in cases {
        let e = res.unwrap_err();
        let named = match &e {
            SimError::SizeMismatch { field, .. } | SimError::NonFiniteValue { field, .. } => *field,
            _ => "",
        };
        assert_eq!(named, field, "{e}");
    }
    assert!(matches!(
        sim.step(&mut b, &nan_u, &mut r),
        Err(SimError::NonFiniteValue {
            field: "controls",
            index: 7
        })
    ));
    assert_eq!(bits(&b.to_states()), before);
    assert_eq!(pos(&r), pos(&r0));
    // Auto above its threshold: refused, with the cell list's sizes.
    let mut auto = BatchSimulator::new(ModelParams {
        interaction: InteractionEval::Auto { threshold: 9 },
        ..Default::default()
    })
    .unwrap();
    assert!(matches!(
        auto.step(&mut b, &u, &mut r),
        Err(SimError::Inconsistent(_))
    ));
    // A state beyond the range (drifted there on the unbounded plane): refused by name.
    let far = State::at_rest(vec![Vec2::new(1e30, 0.0)], vec![Vec2::new(-1e30, 0.0)]).unwrap();
    let mut far_v = far.clone();
    far_v.velocities[0] = Vec2::new(-1e30, 0.0);
    let mut fb = BatchState::from_states(&[far.clone(), far_v]).unwrap();
    let mut unb = BatchSimulator::new(ModelParams::unbounded()).unwrap();
    let mut rr = [ChaCha8Rng::seed_from_u64(0), ChaCha8Rng::seed_from_u64(1)];
    let uu = [Vec2::new(5.0, 0.0), Vec2::zeros()];
    unb.step(&mut fb, &uu, &mut rr).unwrap();
    let e = unb.step(&mut fb, &uu, &mut rr).unwrap_err();
    // Episode 1's target moved from −1e30 by −1e30·Δt (its initial velocity): index e·m + k = 1.
    assert!(
        matches!(
            e,
            SimError::OutOfRange {
                field: "targets",
                index: 1,
                ..
            }
        ),
        "{e}"
    );
    // Empty batches and empty episodes step.
    let mut empty = BatchState::from_states(&[]).unwrap();
    sim.step::<ChaCha8Rng>(&mut empty, &[], &mut []).unwrap();
    let (s1, mut r1) = episodes(3, 0, 0, 1.0, 5);
    let mut b1 = BatchState::from_states(&s1).unwrap();
    sim.step(&mut b1, &[], &mut r1).unwrap();
}

/// `Engine::Batch` through `Simulator`: `step` is the batch engine's step of a batch of one,
/// `step_batch` (also with episodes of different sizes) is each episode's own batch step, bit
/// for bit; and the batch engine's refusal of the cell list reaches `step` as a typed error.
#[test]
fn engine_batch_through_simulator_is_the_batch_engine() {
    let p = exact_sum(ModelParams::default());
    let mut sim = Simulator::new(p).unwrap().with_engine(Engine::Batch);
    let (states, rngs) = episodes(3, 2, 5, 20.0, 11);
    let (more, more_rngs) = episodes(2, 3, 7, 20.0, 12);
    // One at a time through the batch engine, each episode alone.
    let alone = |states: &[State], rngs: &[ChaCha8Rng], steps: usize| -> Vec<State> {
        states
            .iter()
            .zip(rngs)
            .map(|(s, r)| {
                let n = s.num_herders();
                let mut r = [r.clone()];
                run_batch(
                    p,
                    Isa::detected(),
                    std::slice::from_ref(s),
                    &mut r,
                    steps,
                    |k| controls_for(1, n, k),
                )
                .remove(0)
            })
            .collect()
    };
    // `step`, episode by episode.
    let mut via_step = states.clone();
    let mut r = rngs.clone();
    for k in 0..20 {
        for (s, rng) in via_step.iter_mut().zip(&mut r) {
            sim.step(s, &controls_for(1, 2, k), rng).unwrap();
        }
    }
    assert_eq!(bits(&via_step), bits(&alone(&states, &rngs, 20)));
    // `step_batch` over mixed sizes: (2, 5) ×3 then (3, 7) ×2.
    let mut all: Vec<State> = states.iter().chain(&more).cloned().collect();
    let mut all_rngs: Vec<ChaCha8Rng> = rngs.iter().chain(&more_rngs).cloned().collect();
    for k in 0..20 {
        let c: Vec<Vec2> = all
            .iter()
            .flat_map(|s| controls_for(1, s.num_herders(), k))
            .collect();
        sim.step_batch(&mut all, &c, &mut all_rngs).unwrap();
    }
    let mut expected = alone(&states, &rngs, 20);
    expected.extend(alone(&more, &more_rngs, 20));
    assert_eq!(bits(&all), bits(&expected));
    // Uniform sizes go through one batch: the same bits (an episode depends on its own stream).
    let mut same = states.clone();
    let mut same_rngs = rngs.clone();
    for k in 0..20 {
        let c = controls_for(1, 2, k).repeat(3);
        sim.step_batch(&mut same, &c, &mut same_rngs).unwrap();
    }
    assert_eq!(bits(&same), bits(&alone(&states, &rngs, 20)));
    // The cell list is refused with a typed error, and nothing moves.
    let cutoff = ModelParams {
        interaction: InteractionEval::Cutoff { tolerance: 1e-12 },
        ..ModelParams::default()
    };
    let mut sim = Simulator::new(cutoff).unwrap().with_engine(Engine::Batch);
    let mut s = states[0].clone();
    let before = s.bit_pattern();
    let mut rng = rngs[0].clone();
    assert!(matches!(
        sim.step(&mut s, &controls_for(1, 2, 0), &mut rng),
        Err(SimError::Inconsistent(_))
    ));
    assert_eq!(s.bit_pattern(), before);
}
