//! Statistics of a free target (no herders, no boundary, speed clamp out of reach): an
//! Ornstein–Uhlenbeck velocity.
//!
//! Continuous model: `dV = −ζV dt + σ dW`, stationary variance `σ²/(2ζ)` per component, and
//! from a stationary start `⟨Δx²⟩(t) = (σ²/ζ³)(ζt − 1 + e^{−ζt})` per component.
//!
//! The explicit Euler–Maruyama chain `V_{k+1} = aV_k + σ√Δt·N`, `a = 1 − ζΔt`, is an AR(1)
//! process with stationary variance `s² = σ²Δt/(1 − a²) = σ²/(2ζ) · 1/(1 − ζΔt/2)` — for the
//! paper's `ζΔt = 0.05` that is **2.56 % above** `σ²/(2ζ)`, so the 2 % criterion is
//! checked at `Δt = 0.01` (0.50 % above) and the paper's `Δt` is checked against the exact
//! discrete law. With `x_k − x_0 = Δt Σ_{j<k} V_j` (explicit: position uses the old velocity),
//! `⟨(x_k − x_0)²⟩ = Δt² s² [k + 2 Σ_{l=1}^{k−1} (k − l) aˡ]`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use shepherd_sim::{Boundary, Engine, ModelParams, Simulator, State, Vec2};

struct Run {
    /// `⟨V²⟩` per component over all targets and steps.
    var: f64,
    /// `⟨(x_k − x_0)²⟩` per component at the requested lags.
    msd: Vec<f64>,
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

fn continuous_msd(p: &ModelParams, t: f64) -> f64 {
    let z = p.zeta;
    p.sigma * p.sigma / (z * z * z) * (z * t - 1.0 + (-z * t).exp())
}

fn free_targets(
    dt: f64,
    m: usize,
    lags: &[usize],
    seed: u64,
    engine: Engine,
) -> (ModelParams, Run) {
    let p = ModelParams {
        dt,
        boundary: Boundary::Unbounded,
        v_max_t: 1e9,
        ..Default::default()
    };
    let mut sim = Simulator::new(p).unwrap().with_engine(engine);
    let mut init = ChaCha8Rng::seed_from_u64(seed ^ 0x5157);
    let sd = discrete_var(&p).sqrt();
    let mut s = State::at_rest(vec![], vec![Vec2::zeros(); m]).unwrap();
    // Stationary start, so the MSD formula applies from k = 0.
    for v in &mut s.velocities {
        let (x, y): (f64, f64) = (init.sample(StandardNormal), init.sample(StandardNormal));
        *v = Vec2::new(x, y) * sd;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let steps = *lags.iter().max().unwrap();
    let (mut sum_v2, mut msd) = (0.0, vec![0.0; lags.len()]);
    for k in 1..=steps {
        sim.step(&mut s, &[], &mut rng).unwrap();
        sum_v2 += s.velocities.iter().map(|v| v.norm_squared()).sum::<f64>();
        if let Some(i) = lags.iter().position(|&l| l == k) {
            msd[i] = s.targets.iter().map(|t| t.norm_squared()).sum::<f64>() / (2 * m) as f64;
        }
    }
    let var = sum_v2 / (2 * m * steps) as f64;
    (p, Run { var, msd })
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// At `Δt = 0.01`: stationary variance within 2 % of `σ²/(2ζ)` and the MSD follows the
/// continuous OU formula within 3 %.
#[test]
fn free_target_is_ornstein_uhlenbeck() {
    let lags = [1, 50, 200, 500, 1000];
    for engine in [Engine::Exact, Engine::Fast] {
        let (p, r) = free_targets(0.01, 20_000, &lags, 1, engine);
        let ou_var = p.sigma * p.sigma / (2.0 * p.zeta);
        eprintln!(
            "dt 0.01: var {} (OU {ou_var}, discrete {}), msd {:?}",
            r.var,
            discrete_var(&p),
            r.msd
        );
        assert!(
            rel(r.var, ou_var) < 0.02,
            "variance {} vs σ²/(2ζ) = {ou_var}",
            r.var
        );
        assert!(
            rel(r.var, discrete_var(&p)) < 0.01,
            "variance {} vs discrete {}",
            r.var,
            discrete_var(&p)
        );
        for (&k, &msd) in lags.iter().zip(&r.msd) {
            let t = k as f64 * p.dt;
            let want = continuous_msd(&p, t);
            assert!(rel(msd, want) < 0.03, "MSD at t = {t}: {msd} vs OU {want}");
            assert!(
                rel(msd, discrete_msd(&p, k)) < 0.03,
                "MSD at k = {k}: {msd} vs discrete"
            );
        }
    }
}

/// At the paper's `Δt = 0.05`: the exact discrete (AR(1)) laws hold tightly, and the continuous
/// ones within the discretisation error (variance +2.56 %, MSD ≤ 4.3 % at one step).
#[test]
fn free_target_at_paper_dt_follows_discrete_laws() {
    let lags = [1, 10, 40, 100, 200];
    for engine in [Engine::Exact, Engine::Fast] {
        let (p, r) = free_targets(0.05, 20_000, &lags, 2, engine);
        eprintln!(
            "dt 0.05: var {} (discrete {}), msd {:?}",
            r.var,
            discrete_var(&p),
            r.msd
        );
        assert!(
            rel(r.var, discrete_var(&p)) < 0.01,
            "variance {} vs discrete {}",
            r.var,
            discrete_var(&p)
        );
        assert!((rel(discrete_var(&p), 0.5) - 0.02564).abs() < 1e-4);
        for (&k, &msd) in lags.iter().zip(&r.msd) {
            let t = k as f64 * p.dt;
            assert!(
                rel(msd, discrete_msd(&p, k)) < 0.03,
                "MSD at k = {k}: {msd} vs discrete {}",
                discrete_msd(&p, k)
            );
            assert!(
                rel(msd, continuous_msd(&p, t)) < 0.08,
                "MSD at t = {t}: {msd} vs OU"
            );
        }
    }
}
