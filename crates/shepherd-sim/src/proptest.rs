//! [proptest](https://docs.rs/proptest) strategies for the simulator's inputs (feature `proptest-support`), so that code
//! built on this crate — a controller, a selector, an environment — can be property-tested
//! against the same parameters, states and commands as the crate's own invariant tests
//! (`tests/invariants.rs`, which use these strategies).
//!
//! ```toml
//! [dev-dependencies]
//! shepherd-sim = { version = "0.1", features = ["proptest-support"] }
//! proptest = "1"
//! ```
//!
//! Valid inputs (every value accepted by [`ModelParams::validate`], [`State::check`] and
//! [`Simulator::step`](crate::Simulator::step)):
//! - [`params`], [`params_spread`]: models with every positive field log-uniform over decades
//!   around 1 and every convention ([`conventions`]); [`paper_params`]: the paper's Table with
//!   random conventions.
//! - [`state`]: herders, targets and velocities in a square, with some herders exactly on
//!   targets and on each other (the kernel's degenerate cases); [`state_anywhere`]: coordinates
//!   over the whole accepted range, up to `±`[`MAX_COORDINATE`].
//! - [`command`], [`commands`]: herder commands, mostly moderate, sometimes huge (up to `1e250`,
//!   where a norm overflows); the simulator bounds them.
//! - [`rollout`]: a model, a state inside `±1.5 L` and a few steps of commands, with a seed.
//!
//! Invalid inputs, for error paths, each with the name the error must carry ([`Invalid`]):
//! [`invalid_params`], [`invalid_state`], [`invalid_commands`].
//!
//! A user-style property — "my controller never drives a herder out of the box", on the
//! unbounded plane so that the simulator's clamp cannot hide a bad controller (the same test is
//! in `tests/user_controller.rs`):
//!
//! ```
//! use proptest::prelude::*;
//! use proptest::test_runner::TestRunner;
//! use shepherd_sim::rand::SeedableRng;
//! use shepherd_sim::{Boundary, ModelParams, Simulator, State, Vec2, proptest as strategies};
//!
//! /// Aims just behind the target, at a point kept inside the box, with gain 5 (≤ 1/Δt).
//! fn my_controller(h: Vec2, t: Vec2, l: f64) -> Vec2 {
//!     let behind = t + t.try_normalize(0.0).unwrap_or_else(Vec2::zeros) * 1.5;
//!     (behind.map(|c| c.clamp(-l, l)) - h) * 5.0
//! }
//!
//! let cases = (strategies::paper_params(), any::<u64>()).prop_flat_map(|(p, seed)| {
//!     let p = ModelParams { boundary: Boundary::Unbounded, ..p };
//!     (Just(p), strategies::state(1..4, 1..6, p.l), Just(seed))
//! });
//! let mut runner = TestRunner::new(ProptestConfig::with_cases(32));
//! runner
//!     .run(&cases, |(p, mut s, seed): (ModelParams, State, u64)| {
//!         let mut sim = Simulator::new(p).unwrap();
//!         let mut rng = shepherd_sim::rand_chacha::ChaCha8Rng::seed_from_u64(seed);
//!         for _ in 0..50 {
//!             let u: Vec<Vec2> = s.herders.iter().map(|&h| my_controller(h, s.targets[0], p.l)).collect();
//!             sim.step(&mut s, &u, &mut rng).unwrap();
//!             prop_assert!(s.herders.iter().all(|h| h.x.abs() <= p.l && h.y.abs() <= p.l));
//!         }
//!         Ok(())
//!     })
//!     .unwrap();
//! ```
//!
//! The strategies are plain `impl Strategy` values: combine them with `prop_map`,
//! `prop_flat_map` and tuples as usual.

use ::proptest::collection::{SizeRange, vec};
use ::proptest::prelude::*;
use ::proptest::sample::Index;

use crate::{
    Boundary, Integrator, InteractionEval, MAX_COORDINATE, ModelParams, SpeedClamp, State, Vec2,
};

/// An input that the simulator must reject, with the name its error must carry.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid<T> {
    /// The input.
    pub value: T,
    /// The field (or parameter) the error must name: it occurs in the error's `Display`.
    pub culprit: &'static str,
}

/// Log-uniform in `[lo, hi]` (`0 < lo < hi < ∞`).
pub fn log_uniform(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    (lo.ln()..hi.ln()).prop_map(f64::exp)
}

/// Every convention the paper leaves open: boundary, speed clamp, integrator, and the
/// interaction evaluation (exact, always the cell list, or a cutoff tolerance in `[1e-300, 0.4]`).
pub fn conventions() -> impl Strategy<Value = (Boundary, SpeedClamp, Integrator, InteractionEval)> {
    (
        prop_oneof![Just(Boundary::Clamp), Just(Boundary::Unbounded)],
        prop_oneof![Just(SpeedClamp::PerComponent), Just(SpeedClamp::Norm)],
        prop_oneof![Just(Integrator::Explicit), Just(Integrator::SemiImplicit)],
        prop_oneof![
            Just(InteractionEval::Exact),
            Just(InteractionEval::Auto { threshold: 0 }),
            log_uniform(1e-300, 0.4).prop_map(|tolerance| InteractionEval::Cutoff { tolerance }),
        ],
    )
}

fn with_conventions(
    p: ModelParams,
    (boundary, speed_clamp, integrator, interaction): (
        Boundary,
        SpeedClamp,
        Integrator,
        InteractionEval,
    ),
) -> ModelParams {
    ModelParams {
        boundary,
        speed_clamp,
        integrator,
        interaction,
        ..p
    }
}

/// Valid models with the speed bounds, `σ`, `ζ`, `β`, `c` and `λ` each log-uniform over
/// `[10^-decades, 10^decades]`, `Δt` in `[1e-6, 10]`, `L` in `[1e-2, 1e4]`, `ρ_G` a fraction
/// `(0.001, 0.999)` of `L`, and random [`conventions`].
pub fn params_spread(decades: f64) -> impl Strategy<Value = ModelParams> {
    let w = 10f64.powf(decades);
    let wide = move || log_uniform(1.0 / w, w);
    (
        (
            log_uniform(1e-6, 10.0),
            log_uniform(1e-2, 1e4),
            0.001f64..0.999,
        ),
        (wide(), wide(), wide()),
        (wide(), wide(), wide()),
        wide(),
        conventions(),
    )
        .prop_map(
            |((dt, l, g), (v_max_t, v_max_h, sigma), (zeta, beta, c), lambda, conv)| {
                let p = ModelParams {
                    dt,
                    l,
                    rho_g: g * l,
                    v_max_t,
                    v_max_h,
                    sigma,
                    zeta,
                    beta,
                    c,
                    lambda,
                    ..ModelParams::default()
                };
                with_conventions(p, conv)
            },
        )
}

/// [`params_spread`] over 6 decades (what the crate's finiteness invariant is tested on).
pub fn params() -> impl Strategy<Value = ModelParams> {
    params_spread(6.0)
}

/// The paper's Table ([`ModelParams::default`]) with random [`conventions`].
pub fn paper_params() -> impl Strategy<Value = ModelParams> {
    conventions().prop_map(|c| with_conventions(ModelParams::default(), c))
}

/// A point uniform in `[−half_width, half_width]²`.
pub fn point(half_width: f64) -> impl Strategy<Value = Vec2> {
    (-half_width..half_width, -half_width..half_width).prop_map(|(x, y)| Vec2::new(x, y))
}

/// A valid state: `herders` herders and `targets` targets (sizes or ranges, e.g. `0..=8`) in
/// `[−half_width, half_width]²`, target velocities in `[−2, 2]²`, with up to 3 herders moved
/// exactly onto a target and up to 3 onto another herder.
///
/// To get states outside the box `[−L, L]²` too, pass `half_width > L`.
pub fn state(
    herders: impl Into<SizeRange>,
    targets: impl Into<SizeRange>,
    half_width: f64,
) -> impl Strategy<Value = State> {
    (
        vec(point(half_width), herders),
        vec((point(half_width), point(2.0)), targets),
        vec((any::<Index>(), any::<Index>()), 0..4),
    )
        .prop_map(|(mut h, tv, coincide)| {
            let (t, v): (Vec<Vec2>, Vec<Vec2>) = tv.into_iter().unzip();
            for (a, b) in coincide {
                if !h.is_empty() && !t.is_empty() {
                    let j = a.index(h.len());
                    h[j] = t[b.index(t.len())];
                }
                if h.len() >= 2 {
                    let (j, k) = (a.index(h.len()), b.index(h.len()));
                    h[k] = h[j];
                }
            }
            State {
                herders: h,
                targets: t,
                velocities: v,
            }
        })
}

/// A coordinate anywhere in the accepted range: `0`, `±MAX_COORDINATE`, or `±` log-uniform
/// over `[1e-300, MAX_COORDINATE]`.
pub fn coordinate_anywhere() -> impl Strategy<Value = f64> {
    prop_oneof![
        1 => Just(0.0),
        1 => Just(MAX_COORDINATE),
        1 => Just(-MAX_COORDINATE),
        8 => (log_uniform(1e-300, MAX_COORDINATE), any::<bool>())
            .prop_map(|(v, neg)| if neg { -v } else { v }),
    ]
}

/// A valid state whose positions and velocities are spread over the whole range the
/// simulator accepts ([`coordinate_anywhere`], up to `±`[`MAX_COORDINATE`]): the extreme end of
/// what [`Simulator::step`](crate::Simulator::step) must step to a finite state.
pub fn state_anywhere(
    herders: impl Into<SizeRange>,
    targets: impl Into<SizeRange>,
) -> impl Strategy<Value = State> {
    let p = || (coordinate_anywhere(), coordinate_anywhere()).prop_map(|(x, y)| Vec2::new(x, y));
    (vec(p(), herders), vec((p(), p()), targets)).prop_map(|(herders, tv)| {
        let (targets, velocities) = tv.into_iter().unzip();
        State {
            herders,
            targets,
            velocities,
        }
    })
}

/// One herder command: 4 in 5 in `[−50, 50]²`, 1 in 5 of magnitude log-uniform in
/// `[1e-3, 1e250]` in a uniform direction (the norm of such a vector can overflow).
pub fn command() -> impl Strategy<Value = Vec2> {
    prop_oneof![
        4 => point(50.0),
        1 => (log_uniform(1e-3, 1e250), 0.0..std::f64::consts::TAU)
            .prop_map(|(r, a)| Vec2::new(r * a.cos(), r * a.sin())),
    ]
}

/// `n` commands ([`command`]), one per herder.
pub fn commands(n: usize) -> impl Strategy<Value = Vec<Vec2>> {
    vec(command(), n)
}

/// A model, a state and the commands of a few steps: what one property-test case steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// The model.
    pub params: ModelParams,
    /// The initial state (inside `[−1.5 L, 1.5 L]²`).
    pub state: State,
    /// One command per herder for each step.
    pub commands: Vec<Vec<Vec2>>,
    /// A seed for the step noise.
    pub seed: u64,
}

/// A [`Rollout`]: a model from `params`, a [`state`] of `herders` and `targets` agents inside
/// `±1.5 L` (partly outside the box), and `steps` steps of [`commands`].
pub fn rollout(
    params: impl Strategy<Value = ModelParams>,
    herders: impl Into<SizeRange>,
    targets: impl Into<SizeRange>,
    steps: impl Into<SizeRange>,
) -> impl Strategy<Value = Rollout> {
    let (herders, targets, steps) = (herders.into(), targets.into(), steps.into());
    params.prop_flat_map(move |p| {
        let steps = steps.clone();
        state(herders.clone(), targets.clone(), 1.5 * p.l).prop_flat_map(move |s| {
            let n = s.num_herders();
            (
                Just(p),
                Just(s),
                vec(commands(n), steps.clone()),
                any::<u64>(),
            )
                .prop_map(|(params, state, commands, seed)| Rollout {
                    params,
                    state,
                    commands,
                    seed,
                })
        })
    })
}

/// A value no parameter may take: NaN, ±inf, negative or zero.
fn bad_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        log_uniform(1e-300, 1e300).prop_map(|v| -v),
    ]
}

/// Sets one model parameter to a value (an entry of [`PARAM_FIELDS`]).
pub type Setter = fn(&mut ModelParams, f64);

/// Every scalar model parameter that must be finite and positive, by the name its error
/// carries, with a setter: what [`invalid_params`] corrupts, and what tests of the error paths
/// iterate over.
pub const PARAM_FIELDS: [(&str, Setter); 10] = [
    ("dt", |p, v| p.dt = v),
    ("l", |p, v| p.l = v),
    ("v_max_t", |p, v| p.v_max_t = v),
    ("v_max_h", |p, v| p.v_max_h = v),
    ("rho_g", |p, v| p.rho_g = v),
    ("sigma", |p, v| p.sigma = v),
    ("zeta", |p, v| p.zeta = v),
    ("beta", |p, v| p.beta = v),
    ("c", |p, v| p.c = v),
    ("lambda", |p, v| p.lambda = v),
];

/// Models that [`ModelParams::validate`] rejects, built from a valid one ([`params_spread`]
/// over 3 decades) by one defect: a field NaN, ±inf, zero or negative (culprit: the field's
/// name), a goal radius `ρ_G ≥ L` (culprit `rho_g`), or a cutoff tolerance outside `(0, 0.5)`
/// (culprit `tolerance`).
pub fn invalid_params() -> impl Strategy<Value = Invalid<ModelParams>> {
    let field =
        (params_spread(3.0), 0..PARAM_FIELDS.len(), bad_value()).prop_map(|(mut p, i, v)| {
            let (name, set) = PARAM_FIELDS[i];
            set(&mut p, v);
            Invalid {
                value: p,
                culprit: name,
            }
        });
    let goal = (params_spread(3.0), 1.0f64..10.0).prop_map(|(p, f)| Invalid {
        value: ModelParams {
            rho_g: p.l * f,
            ..p
        },
        culprit: "rho_g",
    });
    let tolerance =
        (params_spread(3.0), prop_oneof![bad_value(), 0.5f64..1e300]).prop_map(|(p, tolerance)| {
            Invalid {
                value: ModelParams {
                    interaction: InteractionEval::Cutoff { tolerance },
                    ..p
                },
                culprit: "tolerance",
            }
        });
    prop_oneof![4 => field, 1 => goal, 1 => tolerance]
}

fn non_finite() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

/// States that [`State::check`] and [`Simulator::step`](crate::Simulator::step) reject, built
/// from a valid [`state`] (1 to 4 herders, 1 to 8 targets) by one defect: one coordinate of a
/// herder, target or velocity NaN, ±inf, or finite beyond `±`[`MAX_COORDINATE`] (up to
/// `±1e308`; culprit `herders`, `targets` or `velocities`), or one velocity too few or too many
/// (culprit `velocities`).
pub fn invalid_state() -> impl Strategy<Value = Invalid<State>> {
    let coordinate = (
        state(1..=4, 1..=8, 100.0),
        0usize..3,
        any::<Index>(),
        any::<bool>(),
        prop_oneof![
            non_finite(),
            (
                log_uniform(MAX_COORDINATE * (1.0 + 1e-9), 1e308),
                any::<bool>()
            )
                .prop_map(|(v, neg)| if neg { -v } else { v }),
        ],
    )
        .prop_map(|(mut s, which, i, y, bad)| {
            let (culprit, v) = match which {
                0 => ("herders", &mut s.herders),
                1 => ("targets", &mut s.targets),
                _ => ("velocities", &mut s.velocities),
            };
            let k = i.index(v.len());
            if y {
                v[k].y = bad;
            } else {
                v[k].x = bad;
            }
            Invalid { value: s, culprit }
        });
    let length = (state(1..=4, 1..=8, 100.0), any::<bool>()).prop_map(|(mut s, more)| {
        if more {
            s.velocities.push(Vec2::zeros());
        } else {
            s.velocities.pop();
        }
        Invalid {
            value: s,
            culprit: "velocities",
        }
    });
    prop_oneof![3 => coordinate, 1 => length]
}

/// Commands for `n` herders that [`Simulator::step`](crate::Simulator::step) rejects (culprit
/// `controls`): a count other than `n` (0 to `n + 3`), or one component NaN or ±inf (when
/// `n > 0`).
pub fn invalid_commands(n: usize) -> impl Strategy<Value = Invalid<Vec<Vec2>>> {
    let count = (0..=n + 3)
        .prop_filter("a count other than n", move |&k| k != n)
        .prop_flat_map(commands)
        .prop_map(|value| Invalid {
            value,
            culprit: "controls",
        });
    let value = (
        commands(n.max(1)),
        any::<Index>(),
        any::<bool>(),
        non_finite(),
    )
        .prop_map(move |(mut u, i, y, bad)| {
            if n == 0 {
                // No herder: any command is one too many.
                return Invalid {
                    value: u,
                    culprit: "controls",
                };
            }
            let k = i.index(u.len());
            if y {
                u[k].y = bad;
            } else {
                u[k].x = bad;
            }
            Invalid {
                value: u,
                culprit: "controls",
            }
        });
    prop_oneof![count, value]
}
