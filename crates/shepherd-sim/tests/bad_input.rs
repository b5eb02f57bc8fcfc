//! Every public constructor and entry point with NaN, ±inf, negative, zero and mismatched sizes:
//! a typed error naming the culprit, never a panic.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_sim::sensing::{NearestScratch, nearest_herders, nearest_targets};
use shepherd_sim::{
    Boundary, InitialCondition, InteractionEval, ModelParams, RadiusLaw, SimError, Simulator,
    State, Vec2,
};

const BAD: [f64; 5] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 0.0];

fn field_of(e: &SimError) -> Option<&'static str> {
    match e {
        SimError::NotFinite { field, .. } | SimError::NotPositive { field, .. } => Some(field),
        SimError::SizeMismatch { field, .. } | SimError::NonFiniteValue { field, .. } => {
            Some(field)
        }
        SimError::OutOfRange { field, .. } => Some(field),
        SimError::Inconsistent(_) => None,
    }
}

fn expect_field(r: Result<impl std::fmt::Debug, SimError>, field: &str, bad: f64) {
    let e = r.expect_err(&format!("{field} = {bad} accepted"));
    assert_eq!(field_of(&e), Some(field), "{field} = {bad}: {e}");
    let finite = bad.is_finite();
    assert_eq!(matches!(e, SimError::NotPositive { .. }), finite, "{e}");
    assert_eq!(matches!(e, SimError::NotFinite { .. }), !finite, "{e}");
    assert!(e.to_string().contains(field));
}

#[test]
fn every_model_field_is_validated_by_every_constructor() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for (field, set) in shepherd_sim::proptest::PARAM_FIELDS {
        for bad in BAD {
            let mut p = ModelParams::default();
            set(&mut p, bad);
            expect_field(p.validate(), field, bad);
            expect_field(Simulator::new(p), field, bad);
            let mut sim = Simulator::new(ModelParams::default()).unwrap();
            expect_field(sim.set_params(p), field, bad);
            assert_eq!(
                *sim.params(),
                ModelParams::default(),
                "set_params kept a bad model"
            );
            expect_field(p.perturbed(0.1, &mut rng), field, bad);
        }
    }
}

#[test]
fn inconsistent_models_are_rejected() {
    let d = ModelParams::default();
    for rho_g in [d.l, d.l * 2.0] {
        let e = Simulator::new(ModelParams { rho_g, ..d }).unwrap_err();
        assert!(
            matches!(e, SimError::Inconsistent(ref s) if s.contains("rho_g")),
            "{e}"
        );
    }
    for tolerance in BAD {
        let p = ModelParams {
            interaction: InteractionEval::Cutoff { tolerance },
            ..d
        };
        expect_field(Simulator::new(p), "interaction.tolerance", tolerance);
    }
    for tolerance in [0.5, 1.0, 1e300] {
        let p = ModelParams {
            interaction: InteractionEval::Cutoff { tolerance },
            ..d
        };
        assert!(matches!(Simulator::new(p), Err(SimError::Inconsistent(_))));
    }
    // The smallest positive tolerance is valid and gives a finite cutoff.
    let p = ModelParams {
        interaction: InteractionEval::Cutoff { tolerance: 5e-324 },
        ..d
    };
    assert!(Simulator::new(p).is_ok() && p.cutoff_radius(5e-324).is_finite());
}

#[test]
fn deserialised_models_are_validated_on_use() {
    let p: ModelParams = serde_json::from_str(r#"{"dt": -0.1, "boundary": "Unbounded"}"#).unwrap();
    assert_eq!((p.l, p.boundary), (100.0, Boundary::Unbounded)); // missing fields: defaults
    expect_field(Simulator::new(p), "dt", -0.1);
    let json = serde_json::to_string(&ModelParams::default()).unwrap();
    assert_eq!(
        serde_json::from_str::<ModelParams>(&json).unwrap(),
        ModelParams::default()
    );
}

#[test]
fn perturbed_rejects_bad_rel_std() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.1] {
        expect_field(
            ModelParams::default().perturbed(bad, &mut rng),
            "rel_std",
            bad,
        );
    }
    // Overflowing standard deviation: typed error, no panic.
    let big = ModelParams {
        c: 1e300,
        ..Default::default()
    };
    assert!(big.perturbed(1e10, &mut rng).is_err());
    // Zero spread: the nominal model back.
    assert_eq!(
        ModelParams::default().perturbed(0.0, &mut rng).unwrap(),
        ModelParams::default()
    );
    // Robustness draws are strictly positive even with a huge spread.
    for _ in 0..200 {
        let p = ModelParams::default().perturbed(3.0, &mut rng).unwrap();
        assert!(p.v_max_t > 0.0 && p.sigma > 0.0 && p.c > 0.0 && p.lambda > 0.0);
    }
}

#[test]
fn initial_conditions_are_validated() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for bad in BAD {
        for (ic, field) in [
            (
                InitialCondition::Disc {
                    radius: bad,
                    law: RadiusLaw::RadiusUniform,
                },
                "disc.radius",
            ),
            (
                InitialCondition::Disc {
                    radius: bad,
                    law: RadiusLaw::AreaUniform,
                },
                "disc.radius",
            ),
            (
                InitialCondition::Quadrant {
                    quadrant: 1,
                    half_width: bad,
                },
                "quadrant.half_width",
            ),
            (
                InitialCondition::Square { half_width: bad },
                "square.half_width",
            ),
            (
                InitialCondition::Annulus {
                    inner: 0.0,
                    outer: bad,
                },
                "annulus.outer",
            ),
        ] {
            expect_field(ic.validate(), field, bad);
            let ok = InitialCondition::Square { half_width: 1.0 };
            expect_field(State::sample(2, 3, &ic, &ok, &mut rng), field, bad);
            expect_field(State::sample(2, 3, &ok, &ic, &mut rng), field, bad);
        }
        if !(bad == 0.0) {
            let ic = InitialCondition::Annulus {
                inner: bad,
                outer: 2.0,
            };
            assert!(
                matches!(ic.validate(), Err(SimError::Inconsistent(_))),
                "inner {bad}"
            );
        }
    }
    for ic in [
        InitialCondition::Quadrant {
            quadrant: 4,
            half_width: 1.0,
        },
        InitialCondition::Annulus {
            inner: 2.0,
            outer: 2.0,
        },
        InitialCondition::Annulus {
            inner: 3.0,
            outer: 2.0,
        },
    ] {
        assert!(
            matches!(ic.validate(), Err(SimError::Inconsistent(_))),
            "{ic:?}"
        );
    }
    // Zero agents is fine.
    let ic = InitialCondition::validation(100.0);
    assert_eq!(
        State::sample(0, 0, &ic, &ic, &mut rng).unwrap(),
        State::default()
    );
}

#[test]
fn states_are_validated() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let ok = vec![Vec2::zeros(), Vec2::new(1.0, 1.0)];
        let mut badv = ok.clone();
        badv[1].y = bad;
        assert_eq!(
            State::at_rest(badv.clone(), ok.clone()).unwrap_err(),
            SimError::NonFiniteValue {
                field: "herders",
                index: 1
            }
        );
        assert_eq!(
            State::at_rest(ok.clone(), badv.clone()).unwrap_err(),
            SimError::NonFiniteValue {
                field: "targets",
                index: 1
            }
        );
        let s = State {
            herders: ok.clone(),
            targets: ok.clone(),
            velocities: badv,
        };
        assert_eq!(
            s.check().unwrap_err(),
            SimError::NonFiniteValue {
                field: "velocities",
                index: 1
            }
        );
    }
    let s = State {
        herders: vec![],
        targets: vec![Vec2::zeros(); 3],
        velocities: vec![Vec2::zeros(); 2],
    };
    assert_eq!(
        s.check().unwrap_err(),
        SimError::SizeMismatch {
            field: "velocities",
            expected: 3,
            got: 2
        }
    );
}

#[test]
fn step_rejects_bad_input_and_leaves_state_untouched() {
    let mut sim = Simulator::new(ModelParams::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let s0 = State::at_rest(vec![Vec2::zeros(); 2], vec![Vec2::new(1.0, 0.0); 3]).unwrap();
    let mut s = s0.clone();
    let rng0 = rng.clone();
    for u in [vec![], vec![Vec2::zeros()], vec![Vec2::zeros(); 3]] {
        assert_eq!(
            sim.step(&mut s, &u, &mut rng).unwrap_err(),
            SimError::SizeMismatch {
                field: "controls",
                expected: 2,
                got: u.len()
            }
        );
    }
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let u = [Vec2::zeros(), Vec2::new(0.0, bad)];
        assert_eq!(
            sim.step(&mut s, &u, &mut rng).unwrap_err(),
            SimError::NonFiniteValue {
                field: "controls",
                index: 1
            }
        );
    }
    let mut short = s0.clone();
    short.velocities.pop();
    assert_eq!(
        sim.step(&mut short, &[Vec2::zeros(); 2], &mut rng)
            .unwrap_err(),
        SimError::SizeMismatch {
            field: "velocities",
            expected: 3,
            got: 2
        }
    );
    assert_eq!(s, s0);
    assert_eq!(rng, rng0, "a rejected step drew random numbers");
}

#[test]
fn step_batch_rejects_bad_input_and_leaves_every_episode_untouched() {
    let mut sim = Simulator::new(ModelParams::default()).unwrap();
    let ic = InitialCondition::validation(100.0);
    let mut rngs: Vec<ChaCha8Rng> = (0..3).map(ChaCha8Rng::seed_from_u64).collect();
    let mut states: Vec<State> = rngs
        .iter_mut()
        .enumerate()
        .map(|(e, r)| State::sample(e + 1, 4, &ic, &ic, r).unwrap())
        .collect(); // n = 1, 2, 3: 6 commands in all
    let (s0, r0) = (states.clone(), rngs.clone());
    let u = vec![Vec2::zeros(); 6];
    assert_eq!(
        sim.step_batch(&mut states, &u[..5], &mut rngs).unwrap_err(),
        SimError::SizeMismatch {
            field: "controls",
            expected: 6,
            got: 5
        }
    );
    assert_eq!(
        sim.step_batch(&mut states, &u, &mut rngs[..2]).unwrap_err(),
        SimError::SizeMismatch {
            field: "rngs",
            expected: 3,
            got: 2
        }
    );
    let mut bad_u = u.clone();
    bad_u[5].x = f64::NAN; // last episode's last herder
    assert_eq!(
        sim.step_batch(&mut states, &bad_u, &mut rngs).unwrap_err(),
        SimError::NonFiniteValue {
            field: "controls",
            index: 2
        }
    );
    states[2].velocities.pop();
    assert!(matches!(
        sim.step_batch(&mut states, &u, &mut rngs).unwrap_err(),
        SimError::SizeMismatch {
            field: "velocities",
            ..
        }
    ));
    states[2].velocities.push(Vec2::zeros());
    assert_eq!((states.clone(), rngs.clone()), (s0, r0));
    // Empty batches are fine.
    sim.step_batch::<ChaCha8Rng>(&mut [], &[], &mut []).unwrap();
}

#[test]
fn sensing_rejects_bad_herder_index() {
    let s = State::at_rest(vec![Vec2::zeros(); 2], vec![Vec2::zeros(); 3]).unwrap();
    let (mut sc, mut out) = (NearestScratch::default(), Vec::new());
    assert!(matches!(
        nearest_targets(&s, 2, 1, &mut sc, &mut out),
        Err(SimError::Inconsistent(_))
    ));
    assert!(matches!(
        nearest_herders(&s, 9, 1, &mut sc, &mut out),
        Err(SimError::Inconsistent(_))
    ));
    nearest_herders(&s, 1, 5, &mut sc, &mut out).unwrap();
    assert_eq!(out, vec![0]);
    nearest_targets(&s, 1, 0, &mut sc, &mut out).unwrap();
    assert!(out.is_empty());
}

/// Finite states beyond `MAX_COORDINATE` (a herder at −1e308 and a target at +1e308, whose
/// difference overflows to inf: the step used to give NaN; positions beyond `f32` range) are
/// refused with an error naming the field and agent, by `State::check` and by `step` (which
/// then changes nothing), in every interaction mode.
#[test]
fn extreme_finite_states_are_refused() {
    use shepherd_sim::MAX_COORDINATE;
    let cases = [
        (
            vec![Vec2::new(-1e308, 0.0)],
            vec![Vec2::new(1e308, 0.0)],
            vec![Vec2::zeros()],
            "herders",
            0,
        ),
        (
            vec![Vec2::zeros(); 2],
            vec![Vec2::zeros(), Vec2::new(0.0, 1e39)],
            vec![Vec2::zeros(); 2],
            "targets",
            1,
        ),
        (
            vec![Vec2::zeros()],
            vec![Vec2::zeros()],
            vec![Vec2::new(-f64::MAX, 0.0)],
            "velocities",
            0,
        ),
        (
            vec![Vec2::new(MAX_COORDINATE * 1.000001, 0.0)],
            vec![],
            vec![],
            "herders",
            0,
        ),
    ];
    for interaction in [
        InteractionEval::Exact,
        InteractionEval::Cutoff { tolerance: 1e-12 },
    ] {
        let p = ModelParams {
            boundary: Boundary::Unbounded,
            interaction,
            ..Default::default()
        };
        let mut sim = Simulator::new(p).unwrap();
        for (herders, targets, velocities, field, index) in cases.clone() {
            let s0 = State {
                herders,
                targets,
                velocities,
            };
            let e = s0.check().unwrap_err();
            assert!(
                matches!(e, SimError::OutOfRange { field: f, index: i, .. } if f == field && i == index),
                "{e}"
            );
            assert!(
                e.to_string().contains(field) && e.to_string().contains("MAX_COORDINATE"),
                "{e}"
            );
            let mut s = s0.clone();
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let u = vec![Vec2::zeros(); s.num_herders()];
            assert_eq!(sim.step(&mut s, &u, &mut rng).unwrap_err(), e);
            assert_eq!(s, s0);
            assert_eq!(
                sim.step_batch(
                    std::slice::from_mut(&mut s),
                    &u,
                    std::slice::from_mut(&mut rng)
                )
                .unwrap_err(),
                e
            );
        }
    }
    assert!(matches!(
        State::at_rest(vec![Vec2::new(-1e308, 0.0)], vec![Vec2::new(1e308, 0.0)]),
        Err(SimError::OutOfRange {
            field: "herders",
            index: 0,
            ..
        })
    ));
    // A disc too large for the range: sampling reports the first agent outside it.
    let huge = InitialCondition::Square { half_width: 1e300 };
    assert!(matches!(
        State::sample(1, 1, &huge, &huge, &mut ChaCha8Rng::seed_from_u64(0)),
        Err(SimError::OutOfRange {
            field: "herders",
            index: 0,
            ..
        })
    ));
}

/// Extreme but finite states never panic: a herder far away (cell list grid over a huge,
/// thin box), every agent on one point, huge commands in both clamp modes.
#[test]
fn extreme_states_do_not_panic() {
    for clamp in [
        shepherd_sim::SpeedClamp::PerComponent,
        shepherd_sim::SpeedClamp::Norm,
    ] {
        for far in [1e6, 1e12, shepherd_sim::MAX_COORDINATE] {
            let p = ModelParams {
                interaction: InteractionEval::Cutoff { tolerance: 1e-12 },
                boundary: Boundary::Unbounded,
                speed_clamp: clamp,
                ..Default::default()
            };
            let mut sim = Simulator::new(p).unwrap();
            let h = vec![
                Vec2::zeros(),
                Vec2::new(far, 0.0),
                Vec2::new(-far, -far),
                Vec2::new(1.0, 0.0),
            ];
            let t = vec![Vec2::new(1.0, 0.0), Vec2::new(far, 0.5), Vec2::zeros()];
            let mut s = State::at_rest(h, t).unwrap();
            let u = [
                Vec2::new(f64::MAX, f64::MAX),
                Vec2::new(-1e200, 3.0),
                Vec2::zeros(),
                Vec2::new(1e-300, 0.0),
            ];
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            for _ in 0..3 {
                sim.step(&mut s, &u, &mut rng).unwrap();
            }
            // Herders 0 and 1 still move at full speed (the Norm clamp used to zero huge commands).
            let (full0, full1) = match clamp {
                // (5, 5) and (-5, 3)
                shepherd_sim::SpeedClamp::PerComponent => (p.v_max_h * 2f64.sqrt(), 34f64.sqrt()),
                shepherd_sim::SpeedClamp::Norm => (p.v_max_h, p.v_max_h),
            };
            let v_h0 = s.herders[0].norm() / (3.0 * p.dt);
            assert!(
                (v_h0 - full0).abs() < 1e-9,
                "{clamp:?}: herder speed {v_h0}"
            );
            if far <= 1e12 {
                let v_h1 = (s.herders[1] - Vec2::new(far, 0.0)).norm() / (3.0 * p.dt);
                assert!(
                    (v_h1 - full1).abs() < 1e-3,
                    "{clamp:?}: herder speed {v_h1}"
                );
            }
            assert!(
                s.targets
                    .iter()
                    .chain(&s.velocities)
                    .all(|v| v.x.is_finite() && v.y.is_finite())
            );
        }
    }
}

// The crate's strategies for invalid inputs (feature `proptest-support`): every one is refused
// with an error that names its culprit, and a refused step changes nothing.
mod strategies {
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use shepherd_sim::proptest::{
        Invalid, invalid_commands, invalid_params, invalid_state, paper_params, state,
    };
    use shepherd_sim::{ModelParams, Simulator, State};

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn invalid_params_are_refused(Invalid { value: p, culprit } in invalid_params()) {
            let e = p.validate().unwrap_err();
            prop_assert!(e.to_string().contains(culprit), "{culprit}: {e}");
            // (Compared as text: a NaN in the error is not `==` to itself.)
            prop_assert_eq!(Simulator::new(p).unwrap_err().to_string(), e.to_string());
            let mut sim = Simulator::new(ModelParams::default()).unwrap();
            prop_assert_eq!(sim.set_params(p).unwrap_err().to_string(), e.to_string());
            prop_assert_eq!(*sim.params(), ModelParams::default());
        }

        #[test]
        fn invalid_states_are_refused(
            Invalid { value: s0, culprit } in invalid_state(),
            p in paper_params(),
            seed in any::<u64>(),
        ) {
            let e = s0.check().unwrap_err();
            prop_assert!(e.to_string().contains(culprit), "{culprit}: {e}");
            let mut sim = Simulator::new(p).unwrap();
            let mut s = s0.clone();
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let rng0 = rng.clone();
            let u = vec![shepherd_sim::Vec2::zeros(); s.num_herders()];
            let e = sim.step(&mut s, &u, &mut rng).unwrap_err();
            prop_assert!(e.to_string().contains(culprit), "{culprit}: {e}");
            prop_assert!(bitwise_eq(&s, &s0));
            prop_assert_eq!(rng, rng0);
        }

        #[test]
        fn invalid_commands_are_refused(
            (s0, Invalid { value: u, culprit }) in state(0..5, 0..5, 100.0)
                .prop_flat_map(|s| { let n = s.num_herders(); (Just(s), invalid_commands(n)) }),
            p in paper_params(),
        ) {
            let mut sim = Simulator::new(p).unwrap();
            let mut s = s0.clone();
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let e = sim.step(&mut s, &u, &mut rng).unwrap_err();
            prop_assert!(e.to_string().contains(culprit), "{culprit}: {e}");
            prop_assert_eq!(s, s0);
        }
    }

    /// `==` on states with NaN is false; compare bits.
    fn bitwise_eq(a: &State, b: &State) -> bool {
        (a.herders.len(), a.targets.len(), a.velocities.len())
            == (b.herders.len(), b.targets.len(), b.velocities.len())
            && a.bit_pattern() == b.bit_pattern()
    }
}
