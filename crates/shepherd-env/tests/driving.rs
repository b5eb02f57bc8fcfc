//! The driving environment: observation layout, action map, reward, episode end, and no NaN.

use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_env::actions::{BINS_PER_AXIS, NUM_DRIVING_ACTIONS, bin, driving_command};
use shepherd_env::{DrivingConfig, DrivingEnv, EnvError};
use shepherd_sim::{InitialCondition, ModelParams, RadiusLaw, State, Vec2};

const BINS: [f64; 5] = [-5.0, -2.5, 0.0, 2.5, 5.0];

fn obs_of(s: &State) -> [f32; 6] {
    let (t, v, h) = (s.targets[0], s.velocities[0], s.herders[0]);
    [
        t.x as f32, t.y as f32, v.x as f32, v.y as f32, h.x as f32, h.y as f32,
    ]
}

/// A tiny disc around the goal, and a ring far from it.
fn near_goal() -> InitialCondition {
    InitialCondition::Disc {
        radius: 1e-9,
        law: RadiusLaw::RadiusUniform,
    }
}
fn ring(inner: f64, outer: f64) -> InitialCondition {
    InitialCondition::Annulus { inner, outer }
}

/// A driving config with (almost) no noise, so hand-made episodes are predictable.
fn quiet(horizon: u64, settle_steps: u64) -> DrivingConfig {
    DrivingConfig {
        model: ModelParams {
            sigma: 1e-12,
            ..ModelParams::default()
        },
        horizon,
        settle_steps,
        ..DrivingConfig::default()
    }
}

#[test]
fn action_map_covers_all_25_actions() {
    assert_eq!(NUM_DRIVING_ACTIONS, 25);
    assert_eq!(BINS_PER_AXIS, 5);
    assert_eq!(DrivingEnv::N_ACTIONS, 25);
    for (i, b) in BINS.iter().enumerate() {
        assert_eq!(bin(i, 5.0), *b);
    }
    let mut seen = std::collections::HashSet::new();
    for a in 0..25 {
        let u = driving_command(a, 5.0).unwrap();
        assert_eq!((u.x, u.y), (BINS[a / 5], BINS[a % 5]), "action {a}");
        seen.insert((u.x.to_bits(), u.y.to_bits()));
    }
    assert_eq!(seen.len(), 25, "the map is injective");
    assert_eq!(driving_command(12, 5.0).unwrap(), Vec2::zeros());
    assert_eq!(driving_command(0, 5.0).unwrap(), Vec2::new(-5.0, -5.0));
    assert_eq!(driving_command(4, 5.0).unwrap(), Vec2::new(-5.0, 5.0));
    assert_eq!(driving_command(20, 5.0).unwrap(), Vec2::new(5.0, -5.0));
    // Bins scale with V_max,H.
    assert_eq!(driving_command(23, 2.0).unwrap(), Vec2::new(2.0, 1.0));
}

#[test]
fn out_of_range_action_is_a_typed_error() {
    for a in [25, 26, 1000, usize::MAX] {
        match driving_command(a, 5.0) {
            Err(EnvError::Action { action, n_actions }) => {
                assert_eq!((action, n_actions), (a, 25));
            }
            other => panic!("{other:?}"),
        }
    }
    let mut env = DrivingEnv::new(DrivingConfig::default()).unwrap();
    env.reset(3).unwrap();
    let before = env.state().clone();
    let info_before = env.info();
    match env.step(25) {
        Err(EnvError::Action { action, n_actions }) => assert_eq!((action, n_actions), (25, 25)),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        env.state(),
        &before,
        "a rejected action does not move anything"
    );
    assert_eq!(env.info(), info_before);
    // The episode goes on.
    env.step(24).unwrap();
}

#[test]
fn observation_is_t_v_h_after_reset_and_steps() {
    let mut env = DrivingEnv::new(DrivingConfig::default()).unwrap();
    assert_eq!(DrivingEnv::OBS_LEN, 6);
    for seed in 0..5 {
        let (obs, info) = env.reset(seed).unwrap();
        let s = env.state().clone();
        assert_eq!(obs, obs_of(&s));
        assert_eq!(&obs[2..4], &[0.0, 0.0], "targets start at rest");
        assert_eq!(info.step, 0);
        assert_eq!(info.cm, None);
        assert_eq!(info.cumulative_reward, 0.0);
        for k in 1..=30u64 {
            let a = ((seed + k) * 7 % 25) as usize;
            let step = env.step(a).unwrap();
            assert_eq!(step.obs, obs_of(env.state()));
            assert_eq!(step.obs, env.observation());
            assert_eq!(step.info.step, k);
        }
        // The velocity is really in slots 2..4 (it is non-zero after noisy steps).
        assert_ne!(&env.observation()[2..4], &[0.0, 0.0]);
    }
}

#[test]
fn each_action_moves_the_herder_by_its_bin() {
    let cfg = DrivingConfig {
        herder_ic: InitialCondition::Square { half_width: 10.0 },
        ..DrivingConfig::default()
    };
    let mut env = DrivingEnv::new(cfg).unwrap();
    env.reset(11).unwrap();
    let h0 = env.state().herders[0];
    let dt = cfg.model.dt;
    for a in 0..25 {
        let mut e = env.clone();
        let step = e.step(a).unwrap();
        let u = Vec2::new(BINS[a / 5], BINS[a % 5]);
        let h1 = h0 + u * dt;
        assert_eq!(e.state().herders[0], h1, "action {a}");
        assert_eq!(&step.obs[4..], &[h1.x as f32, h1.y as f32]);
    }
}

#[test]
fn step_reward_is_the_driving_reward_on_the_new_state() {
    let cfg = DrivingConfig::default();
    let mut env = DrivingEnv::new(cfg).unwrap();
    env.reset(5).unwrap();
    let mut sum = 0.0;
    for k in 0..50 {
        let step = env.step((k * 3) % 25).unwrap();
        let s = env.state();
        let want = cfg
            .reward
            .reward(s.herders[0], s.targets[0], cfg.model.rho_g);
        assert_eq!(step.reward, want);
        sum += step.reward;
        assert_eq!(step.info.cumulative_reward, sum);
    }
}

#[test]
fn reset_is_deterministic_and_reset_with_uses_its_laws() {
    let mut a = DrivingEnv::new(DrivingConfig::default()).unwrap();
    let mut b = a.clone();
    assert_eq!(a.reset(9).unwrap(), b.reset(9).unwrap());
    for _ in 0..20 {
        assert_eq!(a.step(17).unwrap(), b.step(17).unwrap());
    }
    // `reset(seed)` is `reset_with(seed_from_u64(seed), configured laws)`.
    let cfg = *a.config();
    let r1 = a.reset(4).unwrap();
    let r2 = b
        .reset_with(ChaCha8Rng::seed_from_u64(4), &cfg.herder_ic, &cfg.target_ic)
        .unwrap();
    assert_eq!(r1, r2);
    // Other laws are honoured.
    b.reset_with(
        ChaCha8Rng::seed_from_u64(4),
        &ring(80.0, 90.0),
        &near_goal(),
    )
    .unwrap();
    let s = b.state();
    assert!((80.0..=90.0).contains(&s.herders[0].norm()));
    assert!(s.targets[0].norm() <= 1e-9);
}

#[test]
fn step_before_reset_needs_reset() {
    let mut env = DrivingEnv::new(DrivingConfig::default()).unwrap();
    assert!(matches!(env.step(0), Err(EnvError::NeedsReset)));
}

#[test]
fn immediate_success_terminates_after_n_t_steps() {
    // Target at the goal, herder far away standing still: states 0..=N_t in the goal.
    let mut env = DrivingEnv::new(quiet(50, 10)).unwrap();
    let (_, info) = env
        .reset_with(
            ChaCha8Rng::seed_from_u64(1),
            &ring(80.0, 90.0),
            &near_goal(),
        )
        .unwrap();
    assert_eq!(info.settling_time, None);
    for k in 1..=10 {
        let s = env.step(12).unwrap();
        assert_eq!(s.info.step, k);
        assert!(!s.truncated);
        if k < 10 {
            assert!(!s.terminated, "k = {k}");
            assert_eq!(s.info.settling_time, None);
        } else {
            assert!(s.terminated);
            assert_eq!(s.info.settling_time, Some(0));
        }
    }
    assert!(matches!(env.step(12), Err(EnvError::NeedsReset)));
    // A reset starts over.
    env.reset(0).unwrap();
    env.step(12).unwrap();
}

#[test]
fn settling_exactly_at_the_horizon_is_terminated_not_truncated() {
    let mut env = DrivingEnv::new(quiet(10, 10)).unwrap();
    env.reset_with(
        ChaCha8Rng::seed_from_u64(1),
        &ring(80.0, 90.0),
        &near_goal(),
    )
    .unwrap();
    let last = (0..10).map(|_| env.step(12).unwrap()).last().unwrap();
    assert_eq!(last.info.step, 10);
    assert!(last.terminated && !last.truncated);
    assert_eq!(last.info.settling_time, Some(0));
}

#[test]
fn horizon_truncates_and_in_goal_at_horizon_is_a_success() {
    // Target far out, herder far away: truncated, no τ*.
    let mut env = DrivingEnv::new(quiet(20, 10)).unwrap();
    env.reset_with(
        ChaCha8Rng::seed_from_u64(2),
        &ring(80.0, 90.0),
        &ring(30.0, 31.0),
    )
    .unwrap();
    for k in 1..=20 {
        let s = env.step(12).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, k == 20);
        assert_eq!(s.info.settling_time, None);
    }
    assert!(matches!(env.step(12), Err(EnvError::NeedsReset)));

    // N_t longer than the horizon: the in-goal streak reaches N_h, so τ* = 0 but truncated.
    let mut env = DrivingEnv::new(quiet(20, 200)).unwrap();
    env.reset_with(
        ChaCha8Rng::seed_from_u64(2),
        &ring(80.0, 90.0),
        &near_goal(),
    )
    .unwrap();
    let mut last = None;
    for _ in 0..20 {
        last = Some(env.step(12).unwrap());
    }
    let last = last.unwrap();
    assert!(last.truncated && !last.terminated);
    assert_eq!(last.info.settling_time, Some(0));
    assert!(matches!(env.step(12), Err(EnvError::NeedsReset)));
}

#[test]
fn invalid_driving_configs_are_rejected() {
    let bad = [
        (
            DrivingConfig {
                horizon: 0,
                ..DrivingConfig::default()
            },
            "horizon",
        ),
        (
            DrivingConfig {
                settle_steps: 0,
                ..DrivingConfig::default()
            },
            "settle_steps",
        ),
    ];
    for (cfg, name) in bad {
        match DrivingEnv::new(cfg) {
            Err(EnvError::Config { field, .. }) => assert_eq!(field, name),
            other => panic!("{other:?}"),
        }
    }
    let mut cfg = DrivingConfig::default();
    cfg.reward.target_in_goal = f64::NAN;
    match DrivingEnv::new(cfg) {
        Err(EnvError::Config { field, .. }) => assert_eq!(field, "reward.target_in_goal"),
        other => panic!("{other:?}"),
    }
    let mut cfg = DrivingConfig::default();
    cfg.model.dt = -1.0;
    assert!(matches!(DrivingEnv::new(cfg), Err(EnvError::Sim(_))));
    let cfg = DrivingConfig {
        target_ic: InitialCondition::Square { half_width: 0.0 },
        ..DrivingConfig::default()
    };
    assert!(matches!(DrivingEnv::new(cfg), Err(EnvError::Sim(_))));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Random seeds and random action sequences never give NaN/inf observations or rewards, and
    /// every position stays in the domain.
    #[test]
    fn no_nan_for_random_actions(
        seed in any::<u64>(),
        actions in proptest::collection::vec(0usize..25, 1..400),
    ) {
        let cfg = DrivingConfig { horizon: 300, ..DrivingConfig::default() };
        let mut env = DrivingEnv::new(cfg).unwrap();
        let (obs, _) = env.reset(seed).unwrap();
        prop_assert!(obs.iter().all(|x| x.is_finite()));
        for &a in &actions {
            let s = env.step(a).unwrap();
            prop_assert!(s.obs.iter().all(|x| x.is_finite()), "{:?}", s.obs);
            prop_assert!(s.reward.is_finite());
            prop_assert!(s.info.cumulative_reward.is_finite());
            prop_assert!(s.obs.iter().all(|x| x.abs() <= 100.0));
            prop_assert!(s.obs[2].abs() <= 1.0 && s.obs[3].abs() <= 1.0, "V bounded per component");
            if s.terminated || s.truncated {
                prop_assert!(s.info.step <= 300);
                env.reset(seed ^ 1).unwrap();
            }
        }
    }
}

#[test]
fn initial_laws_outside_a_clamped_domain_are_refused() {
    // The domain D = [−50, 50]²: the default laws (square of half-width 100) do not fit it.
    let model = ModelParams {
        l: 50.0,
        ..ModelParams::default()
    };
    let wide = DrivingConfig {
        model,
        ..DrivingConfig::default()
    };
    let e = DrivingEnv::new(wide).unwrap_err().to_string();
    assert!(e.contains("herder_ic") && e.contains("50"), "{e}");
    let fits = DrivingConfig {
        model,
        herder_ic: InitialCondition::Square { half_width: 50.0 },
        target_ic: InitialCondition::Square { half_width: 50.0 },
        ..DrivingConfig::default()
    };
    let mut env = DrivingEnv::new(fits).unwrap();
    assert!(env.reset(1).is_ok());
    // A law given at reset is checked too.
    let far = InitialCondition::Square { half_width: 60.0 };
    let rng = ChaCha8Rng::seed_from_u64(1);
    let e = env.reset_with(rng, &far, &far).unwrap_err().to_string();
    assert!(e.contains("herder_ic"), "{e}");
    // The validation scenarios' configs are checked the same way.
    let mut cfg = shepherd_env::Scenario::Driving1h1t.config();
    cfg.model.l = 40.0;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("herder_ic"), "{e}");
}
