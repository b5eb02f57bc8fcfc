//! The multi-herder environment: selection observation, window, errors, config validation, episode
//! end and `τ*` at the environment level, `CM`, and equivalence with [`DrivingEnv`].

use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_env::actions::driving_command;
use shepherd_env::reward::selection_reward;
use shepherd_env::{
    DrivingConfig, DrivingController, DrivingEnv, EnvConfig, EnvError, FirstVisible, MultiStep,
    Scenario, SelectionObserver, ShepherdingEnv, ValidationConfig, driving_observation,
    episode_rng, validate,
};
use shepherd_sim::{InitialCondition, ModelParams, RadiusLaw, State, Vec2};

// ---------------------------------------------------------------- helpers

/// Commands nothing: herders stay where they are.
#[derive(Debug, Clone, Copy)]
struct Still;
impl DrivingController for Still {
    fn command(&mut self, _: Vec2, _: Vec2, _: Vec2) -> Vec2 {
        Vec2::zeros()
    }
    fn idle(&mut self, _: Vec2, _: &ModelParams) -> Vec2 {
        Vec2::zeros()
    }
}

/// A discrete driving heuristic on the driving observation: aim 3 units behind the target (as
/// seen from the goal) and pick the nearest action bin per component.
fn heuristic_action(obs: &[f32; 6]) -> usize {
    let t = Vec2::new(obs[0] as f64, obs[1] as f64);
    let h = Vec2::new(obs[4] as f64, obs[5] as f64);
    let behind = if t.norm() > 0.0 {
        t + t.normalize() * 3.0
    } else {
        t
    };
    let d = (behind - h) * 2.0;
    let idx = |c: f64| ((c.clamp(-5.0, 5.0) / 2.5).round() + 2.0) as usize;
    idx(d.x) * 5 + idx(d.y)
}

/// [`heuristic_action`] as a driving controller (the same discrete action the driving
/// environment would be given).
#[derive(Debug, Clone, Copy)]
struct Discrete;
impl DrivingController for Discrete {
    fn command(&mut self, h: Vec2, t: Vec2, v: Vec2) -> Vec2 {
        driving_command(heuristic_action(&driving_observation(h, t, v)), 5.0).unwrap()
    }
}

fn v(x: f64, y: f64) -> Vec2 {
    Vec2::new(x, y)
}

fn flat(points: &[Vec2]) -> Vec<f32> {
    points
        .iter()
        .flat_map(|p| [p.x as f32, p.y as f32])
        .collect()
}

fn config_error(r: Result<impl std::fmt::Debug, EnvError>) -> &'static str {
    match r {
        Err(EnvError::Config { field, .. }) => field,
        other => panic!("expected a config error, got {other:?}"),
    }
}

/// `m_hat` nearest of `points` to `from` (excluding `exclude`), as a sorted index list, by
/// brute force.
fn nearest_sorted(from: Vec2, points: &[Vec2], k: usize, exclude: Option<usize>) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len()).filter(|&i| Some(i) != exclude).collect();
    idx.sort_by(|&a, &b| {
        (points[a] - from)
            .norm()
            .total_cmp(&(points[b] - from).norm())
            .then(a.cmp(&b))
    });
    idx.truncate(k);
    idx.sort_unstable();
    idx
}

// ---------------------------------------------------------------- selection observation

/// Herders and targets placed so that distance order differs from index order.
fn hand_made() -> State {
    State::at_rest(
        vec![v(0.0, 0.0), v(20.0, 0.0), v(5.0, 0.0), v(-1.0, 0.0)],
        vec![
            v(10.0, 0.0), // 0: d = 10
            v(0.0, 1.0),  // 1: d = 1
            v(30.0, 0.0), // 2: d = 30
            v(-2.0, 0.0), // 3: d = 2
            v(0.0, -0.5), // 4: d = 0.5 (nearest, largest index)
        ],
    )
    .unwrap()
}

#[test]
fn selection_observation_lists_nearest_in_ascending_index() {
    let s = hand_made();
    let mut o = SelectionObserver::new(3, 3);
    assert_eq!(o.len(), 12);
    assert!(!o.is_empty());
    let (mut obs, mut ts, mut hs) = (Vec::new(), Vec::new(), Vec::new());

    // Herder 0: targets by distance 4, 1, 3 -> listed 1, 3, 4; herders by distance 3, 2 -> 2, 3.
    o.observe(&s, 0, &mut obs, &mut ts, &mut hs);
    assert_eq!(ts, vec![1, 3, 4]);
    assert_eq!(hs, vec![2, 3]);
    let want = flat(&[
        s.targets[1],
        s.targets[3],
        s.targets[4],
        s.herders[0],
        s.herders[2],
        s.herders[3],
    ]);
    assert_eq!(obs, want);
    assert_eq!(
        obs,
        vec![
            0.0, 1.0, -2.0, 0.0, 0.0, -0.5, 0.0, 0.0, 5.0, 0.0, -1.0, 0.0
        ]
    );

    // Herder 3 at (−1, 0): targets by distance 3, 4, 1 -> 1, 3, 4; herders 0 (d 1), 2 (d 6).
    o.observe(&s, 3, &mut obs, &mut ts, &mut hs);
    assert_eq!(ts, vec![1, 3, 4]);
    assert_eq!(hs, vec![0, 2]);
    assert_eq!(
        obs,
        flat(&[
            s.targets[1],
            s.targets[3],
            s.targets[4],
            s.herders[3],
            s.herders[0],
            s.herders[2]
        ])
    );

    // Herder 1 at (20, 0): targets 2 (d 10), 0 (d 10)… ties go to the lower index: 0, 2, then 4
    // (d ≈ 20.006) vs 1 (d ≈ 20.02) vs 3 (d 22): 0, 2, 4. Herders: 2 (d 15), 0 (d 20).
    o.observe(&s, 1, &mut obs, &mut ts, &mut hs);
    assert_eq!(ts, vec![0, 2, 4]);
    assert_eq!(hs, vec![0, 2]);
    assert_eq!(&obs[6..8], &[20.0, 0.0], "own position after the targets");

    // Buffers are overwritten, not appended to.
    let mut o1 = SelectionObserver::new(1, 1);
    o1.observe(&s, 0, &mut obs, &mut ts, &mut hs);
    assert_eq!(obs, vec![0.0, -0.5, 0.0, 0.0]);
    assert_eq!(ts, vec![4]);
    assert!(hs.is_empty());
}

#[test]
fn environment_observations_match_the_observer() {
    let cfg = EnvConfig {
        herders: 4,
        targets: 5,
        n_hat: 3,
        m_hat: 3,
        ..Scenario::Cooperative2h5t.config()
    };
    assert_eq!(cfg.observation_len(), 12);
    let mut env = ShepherdingEnv::new(cfg, Discrete).unwrap();
    let (obs, info) = env
        .reset_to(hand_made(), ChaCha8Rng::seed_from_u64(0))
        .unwrap();
    assert_eq!(info.step, 0);
    assert_eq!(obs.len(), 4);
    assert_eq!(
        obs[0],
        vec![
            0.0, 1.0, -2.0, 0.0, 0.0, -0.5, 0.0, 0.0, 5.0, 0.0, -1.0, 0.0
        ]
    );
    assert_eq!(env.visible_targets(0), &[1, 3, 4]);
    assert_eq!(env.observations(), &obs[..]);
    let mut o = SelectionObserver::new(3, 3);
    let (mut b, mut ts, mut hs) = (Vec::new(), Vec::new(), Vec::new());
    for (j, oj) in obs.iter().enumerate() {
        o.observe(env.state(), j, &mut b, &mut ts, &mut hs);
        assert_eq!(&b, oj);
        assert_eq!(env.visible_targets(j), &ts[..]);
    }
    // Action index 0 of herder 0 is target 1 (the lowest sensed index), not the nearest (4).
    let mut e = env.clone();
    e.step(&[0, 0, 0, 0]).unwrap();
    let mut manual = env.clone();
    let v0 = env.visible_targets(0)[0];
    assert_eq!(v0, 1);
    let choices: Vec<_> = (0..4).map(|j| Some(env.visible_targets(j)[0])).collect();
    manual.advance(&choices).unwrap();
    assert_eq!(e.state(), manual.state());
    let mut nearest = env.clone();
    let mut c = choices.clone();
    c[0] = Some(4);
    nearest.advance(&c).unwrap();
    assert_ne!(e.state().herders[0], nearest.state().herders[0]);
}

#[test]
fn large_scenario_senses_the_five_nearest_targets_and_nearest_herder() {
    let cfg = Scenario::Large10h100t.config();
    assert_eq!(
        (cfg.herders, cfg.targets, cfg.n_hat, cfg.m_hat),
        (10, 100, 2, 5)
    );
    let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
    for seed in 0..3 {
        env.reset(seed).unwrap();
        for round in 0..2 {
            let s = env.state().clone();
            for j in 0..10 {
                let h = s.herders[j];
                let want = nearest_sorted(h, &s.targets, 5, None);
                assert_eq!(env.visible_targets(j), &want[..], "seed {seed} herder {j}");
                let other = nearest_sorted(h, &s.herders, 1, Some(j));
                let pts: Vec<Vec2> = want
                    .iter()
                    .map(|&i| s.targets[i])
                    .chain([h, s.herders[other[0]]])
                    .collect();
                assert_eq!(env.observations()[j], flat(&pts));
                assert!(env.visible_targets(j).windows(2).all(|w| w[0] < w[1]));
            }
            if round == 0 {
                let a: Vec<usize> = (0..10).map(|j| j % 5).collect();
                let st = env.step(&a).unwrap();
                assert_eq!(st.obs, env.observations());
            }
        }
    }
}

fn sizes() -> impl Strategy<Value = (usize, usize, usize, usize, u64)> {
    (1usize..5, 1usize..10).prop_flat_map(|(n, m)| (Just(n), Just(m), 1..=n, 1..=m, any::<u64>()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// `n` observations of length `2(n̂ + m̂)`, of the `m̂` nearest targets in ascending index,
    /// before and after a step.
    #[test]
    fn observation_length_invariant((n, m, n_hat, m_hat, seed) in sizes(), a in 0usize..100) {
        let cfg = EnvConfig { herders: n, targets: m, n_hat, m_hat, ..Scenario::Cooperative2h5t.config() };
        let mut env = ShepherdingEnv::new(cfg, Discrete).unwrap();
        let (obs, _) = env.reset(seed).unwrap();
        for round in 0..2 {
            let obs = if round == 0 { obs.clone() } else {
                let actions: Vec<usize> = (0..n).map(|j| (a + j) % m_hat).collect();
                env.step(&actions).unwrap().obs
            };
            prop_assert_eq!(obs.len(), n);
            for (j, o) in obs.iter().enumerate() {
                prop_assert_eq!(o.len(), 2 * (n_hat + m_hat));
                prop_assert_eq!(o.len(), cfg.observation_len());
                prop_assert!(o.iter().all(|x| x.is_finite()));
                let s = env.state();
                let want = nearest_sorted(s.herders[j], &s.targets, m_hat, None);
                prop_assert_eq!(env.visible_targets(j), &want[..]);
                let h = s.herders[j];
                prop_assert_eq!(&o[2 * m_hat..2 * m_hat + 2], &[h.x as f32, h.y as f32][..]);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The herders' Voronoi-cell rewards partition the global reward: they add up to it, each
    /// is ≤ 0.
    #[test]
    fn cell_rewards_partition_the_global_reward((n, m, n_hat, m_hat, seed) in sizes(), a in 0usize..100) {
        let cfg = EnvConfig { herders: n, targets: m, n_hat, m_hat, selection_window: 7,
                              ..Scenario::Cooperative2h5t.config() };
        let mut env = ShepherdingEnv::new(cfg, Discrete).unwrap();
        env.reset(seed).unwrap();
        let actions: Vec<usize> = (0..n).map(|j| (a + j) % m_hat).collect();
        let s = env.step(&actions).unwrap();
        prop_assert_eq!(s.cell_rewards.len(), n);
        let sum: f64 = s.cell_rewards.iter().sum();
        prop_assert!((sum - s.reward).abs() <= 1e-9 * (1.0 + s.reward.abs()), "{} vs {}", sum, s.reward);
        prop_assert!(s.cell_rewards.iter().all(|&r| r <= 0.0));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The impulse reward is the first-order difference reward: with no speed bound binding,
    /// it equals `−k5 Σ_{i outside} T̂_i · (v_i − v_i^{−j})`, the global reward's rate with
    /// every herder minus its rate had herder `j` been absent (moved out of range), the same
    /// noise in both (one step, `n_w = 1`).
    #[test]
    fn impulse_rewards_are_the_counterfactual_rate_difference((n, m, n_hat, m_hat, seed) in sizes(), a in 0usize..100) {
        let mut cfg = EnvConfig { herders: n, targets: m, n_hat, m_hat, selection_window: 1,
                                  k5: 0.7, ..Scenario::Cooperative2h5t.config() };
        cfg.model.c = 1.0; // the impulse c·f·Δt stays far below the speed bound
        cfg.model.v_max_t = 1e3;
        cfg.set_disc_radius(12.0);
        cfg.validate().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let state = State::sample(n, m, &cfg.herder_ic, &cfg.target_ic, &mut rng).unwrap();
        let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
        env.reset_to(state.clone(), ChaCha8Rng::seed_from_u64(seed ^ 1)).unwrap();
        let actions: Vec<usize> = (0..n).map(|j| (a + j) % m_hat).collect();
        let s = env.step(&actions).unwrap();
        prop_assert_eq!(s.impulse_rewards.len(), n);
        let sim = |st: &State| {
            let mut st = st.clone();
            let mut sim = shepherd_sim::Simulator::new(cfg.model).unwrap();
            sim.step(&mut st, &vec![Vec2::zeros(); n], &mut ChaCha8Rng::seed_from_u64(seed ^ 1)).unwrap();
            st.velocities
        };
        let with_all = sim(&state);
        prop_assert_eq!(&with_all[..], &env.state().velocities[..]);
        for j in 0..n {
            let mut absent = state.clone();
            absent.herders[j] = v(1e9, 1e9);
            let without = sim(&absent);
            let want: f64 = state.targets.iter().enumerate()
                .filter(|(_, t)| t.norm() > cfg.model.rho_g)
                .map(|(i, t)| -cfg.k5 * (t / t.norm()).dot(&(with_all[i] - without[i])))
                .sum();
            let got = s.impulse_rewards[j];
            prop_assert!((got - want).abs() <= 1e-9 * (1.0 + want.abs()), "herder {}: {} vs {}", j, got, want);
            // The straggler weighting: each target's term times its distance outside the goal.
            let rho = cfg.model.rho_g;
            let want: f64 = state.targets.iter().enumerate()
                .filter(|(_, t)| t.norm() > rho)
                .map(|(i, t)| -cfg.k5 * (t.norm() - rho) * (t / t.norm()).dot(&(with_all[i] - without[i])))
                .sum();
            let got = s.straggler_impulse_rewards[j];
            prop_assert!((got - want).abs() <= 1e-9 * (1.0 + want.abs()), "herder {}: {} vs {}", j, got, want);
        }
    }
}

// ---------------------------------------------------------------- window and errors

#[test]
fn window_holds_the_decision_and_sums_the_reward() {
    let cfg = EnvConfig {
        selection_window: 7,
        horizon: 10,
        k5: 0.5,
        ..Scenario::Cooperative2h5t.config()
    };
    let mut env = ShepherdingEnv::new(cfg, Discrete).unwrap();
    env.reset(21).unwrap();
    let mut manual = env.clone();
    let choices = vec![
        Some(env.visible_targets(0)[1]),
        Some(env.visible_targets(1)[3]),
    ];
    let step = env.step(&[1, 3]).unwrap();
    let mut r = 0.0;
    for _ in 0..7 {
        r += manual.advance(&choices).unwrap();
    }
    assert_eq!(step.reward, r);
    assert_eq!(env.state(), manual.state());
    assert_eq!(step.info.step, 7);
    assert_eq!(step.info, manual.info());
    assert!(!step.terminated && !step.truncated);
    manual.refresh_observations();
    assert_eq!(step.obs, manual.observations());
    // The last of the summed rewards is the selection reward of the new state.
    let p = env.params();
    let mut one = env.clone();
    let last = one
        .advance(&[
            Some(env.visible_targets(0)[0]),
            Some(env.visible_targets(1)[0]),
        ])
        .unwrap();
    assert_eq!(last, selection_reward(&one.state().targets, p.rho_g, 0.5));

    // The second window is cut by the horizon after 3 steps: truncated.
    let choices = vec![
        Some(env.visible_targets(0)[4]),
        Some(env.visible_targets(1)[0]),
    ];
    let step = env.step(&[4, 0]).unwrap();
    let mut r = 0.0;
    for _ in 0..3 {
        r += manual.advance(&choices).unwrap();
    }
    assert!(manual.is_done());
    assert!(matches!(
        manual.advance(&choices),
        Err(EnvError::NeedsReset)
    ));
    assert_eq!(step.reward, r);
    assert_eq!(env.state(), manual.state());
    assert_eq!(step.info.step, 10);
    assert!(step.truncated && !step.terminated);
    assert!(env.is_done());
    assert!(matches!(env.step(&[0, 0]), Err(EnvError::NeedsReset)));
    assert_eq!(
        step.info.cumulative_reward,
        env.info().cumulative_reward,
        "info after the end is unchanged"
    );
}

#[test]
fn action_errors_are_typed() {
    let cfg = Scenario::Cooperative2h5t.config();
    let mut env = ShepherdingEnv::new(cfg, Discrete).unwrap();
    assert!(matches!(env.step(&[0, 0]), Err(EnvError::NeedsReset)));
    assert!(matches!(
        env.advance(&[None, None]),
        Err(EnvError::NeedsReset)
    ));
    env.reset(0).unwrap();
    let before = env.state().clone();
    match env.step(&[0, 5]) {
        Err(EnvError::Action { action, n_actions }) => assert_eq!((action, n_actions), (5, 5)),
        other => panic!("{other:?}"),
    }
    match env.step(&[0]) {
        Err(EnvError::ActionCount { expected, got }) => assert_eq!((expected, got), (2, 1)),
        other => panic!("{other:?}"),
    }
    match env.step(&[0, 1, 2]) {
        Err(EnvError::ActionCount { expected, got }) => assert_eq!((expected, got), (2, 3)),
        other => panic!("{other:?}"),
    }
    match env.advance(&[Some(0), Some(5)]) {
        Err(EnvError::Action { action, n_actions }) => assert_eq!((action, n_actions), (5, 5)),
        other => panic!("{other:?}"),
    }
    match env.advance(&[Some(0)]) {
        Err(EnvError::ActionCount { expected, got }) => assert_eq!((expected, got), (2, 1)),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        env.state(),
        &before,
        "rejected actions do not move anything"
    );
    assert_eq!(env.info().step, 0);
    // Idle herders are allowed.
    env.advance(&[None, Some(4)]).unwrap();
    env.step(&[4, 4]).unwrap();
}

#[test]
fn config_validation_names_the_field() {
    let base = Scenario::Cooperative2h5t.config();
    base.validate().unwrap();
    let cases: Vec<(EnvConfig, &str)> = vec![
        (EnvConfig { m_hat: 6, ..base }, "m_hat"),
        (EnvConfig { m_hat: 0, ..base }, "m_hat"),
        (EnvConfig { n_hat: 3, ..base }, "n_hat"),
        (EnvConfig { n_hat: 0, ..base }, "n_hat"),
        (EnvConfig { herders: 0, ..base }, "herders"),
        (EnvConfig { targets: 0, ..base }, "targets"),
        (EnvConfig { horizon: 0, ..base }, "horizon"),
        (
            EnvConfig {
                settle_steps: 0,
                ..base
            },
            "settle_steps",
        ),
        (
            EnvConfig {
                selection_window: 0,
                ..base
            },
            "selection_window",
        ),
        (
            EnvConfig {
                k5: f64::NAN,
                ..base
            },
            "k5",
        ),
        (
            EnvConfig {
                k5: f64::INFINITY,
                ..base
            },
            "k5",
        ),
        (EnvConfig { k5: -1.0, ..base }, "k5"),
    ];
    for (cfg, field) in cases {
        assert_eq!(config_error(cfg.validate()), field);
        assert_eq!(config_error(ShepherdingEnv::new(cfg, Still)), field);
    }
    let mut bad = base;
    bad.model.sigma = f64::NAN;
    assert!(matches!(bad.validate(), Err(EnvError::Sim(_))));
    let mut bad = base;
    bad.herder_ic = InitialCondition::Disc {
        radius: -1.0,
        law: RadiusLaw::RadiusUniform,
    };
    assert!(matches!(
        ShepherdingEnv::new(bad, Still),
        Err(EnvError::Sim(_))
    ));
    // Every scenario preset is valid, with parse/name round trips.
    for s in [
        Scenario::Driving1h1t,
        Scenario::Selection1h5t,
        Scenario::Cooperative2h5t,
        Scenario::Large10h100t,
    ] {
        s.config().validate().unwrap();
        assert_eq!(Scenario::parse(s.name()).unwrap(), s);
    }
    assert_eq!(config_error(Scenario::parse("3h3t")), "scenario");
}

#[test]
fn reset_to_checks_the_state() {
    let mut env = ShepherdingEnv::new(Scenario::Cooperative2h5t.config(), Still).unwrap();
    let wrong = State::at_rest(vec![v(1.0, 1.0)], vec![v(0.0, 0.0); 5]).unwrap();
    assert_eq!(
        config_error(env.reset_to(wrong, ChaCha8Rng::seed_from_u64(0))),
        "state"
    );
    let mut nan = State::at_rest(vec![v(1.0, 1.0); 2], vec![v(0.0, 0.0); 5]).unwrap();
    nan.velocities[3].x = f64::NAN;
    assert!(matches!(
        env.reset_to(nan, ChaCha8Rng::seed_from_u64(0)),
        Err(EnvError::Sim(_))
    ));
}

#[test]
fn reset_to_after_a_perturbed_episode_uses_the_nominal_model() {
    let cfg = Scenario::Cooperative2h5t.config();
    let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
    let perturbed = cfg
        .model
        .perturbed(0.1, &mut ChaCha8Rng::seed_from_u64(3))
        .unwrap();
    assert_ne!(perturbed, cfg.model);
    env.reset_with(ChaCha8Rng::seed_from_u64(0), Some(perturbed))
        .unwrap();
    assert_eq!(env.params(), &perturbed);
    let s = env.state().clone();
    env.reset_to(s.clone(), ChaCha8Rng::seed_from_u64(0))
        .unwrap();
    assert_eq!(
        env.params(),
        &cfg.model,
        "a new episode must not inherit the last one's model"
    );
    env.reset_with(ChaCha8Rng::seed_from_u64(0), Some(perturbed))
        .unwrap();
    env.reset(0).unwrap();
    assert_eq!(env.params(), &cfg.model);
}

// ---------------------------------------------------------------- episode end, τ*, CM

/// A small episode with one target near the goal boundary, diffusing in and out, and the herders
/// far away: lots of streaks that start and break.
fn boundary_config(n: usize, m: usize, settle_steps: u64, horizon: u64) -> EnvConfig {
    EnvConfig {
        herders: n,
        targets: m,
        n_hat: 1,
        m_hat: 1,
        horizon,
        settle_steps,
        selection_window: 1,
        herder_ic: InitialCondition::Annulus {
            inner: 70.0,
            outer: 80.0,
        },
        target_ic: InitialCondition::Annulus {
            inner: 3.0,
            outer: 6.0,
        },
        ..Scenario::Driving1h1t.config()
    }
}

/// `τ*` by its definition over the observed states.
fn tau_by_definition(n_t: u64, n_h: u64, flags: &[bool]) -> Option<u64> {
    let last = flags.len() as u64 - 1;
    (0..=last).find(|&tau| {
        let nf = (tau + n_t).min(n_h);
        nf <= last && (tau..=nf).all(|k| flags[k as usize])
    })
}

#[test]
fn terminated_truncated_and_settling_time_match_the_definition() {
    let (n_t, n_h) = (30, 150);
    let cfg = boundary_config(1, 1, n_t, n_h);
    let rho_g = cfg.model.rho_g;
    let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
    env.capture_trajectory(Some(1));
    let (mut terminated_n, mut horizon_success, mut failed, mut broke) = (0, 0, 0, 0);
    for seed in 0..120 {
        env.reset(seed).unwrap();
        let mut last: Option<MultiStep> = None;
        while !env.is_done() {
            let s = env.step(&[0]).unwrap();
            let done = s.terminated || s.truncated;
            assert!(!(s.terminated && s.truncated));
            assert_eq!(done, env.is_done());
            if !done {
                assert_eq!(s.info.settling_time, None, "τ* is only known at the end");
            }
            last = Some(s);
        }
        let last = last.unwrap();
        assert!(matches!(env.step(&[0]), Err(EnvError::NeedsReset)));
        let rec = env.record(seed);
        let traj = rec.trajectory.unwrap();
        assert_eq!(traj.steps, (0..=last.info.step).collect::<Vec<_>>());
        let flags: Vec<bool> = traj
            .targets
            .iter()
            .map(|f| f.iter().all(|p| v(p[0], p[1]).norm() <= rho_g))
            .collect();
        let want = tau_by_definition(n_t, n_h, &flags);
        assert_eq!(last.info.settling_time, want, "seed {seed}");
        assert_eq!(rec.settling_time, want);
        assert_eq!(rec.success, want.is_some());
        assert_eq!(rec.steps, last.info.step);
        let k = last.info.step;
        let streak = flags.iter().rev().take_while(|&&b| b).count() as u64;
        assert_eq!(last.terminated, streak > n_t, "seed {seed}");
        assert_eq!(last.truncated, !last.terminated && k == n_h);
        if last.terminated {
            assert_eq!(want, Some(k - n_t));
            terminated_n += 1;
        } else if want.is_some() {
            horizon_success += 1;
        } else {
            failed += 1;
        }
        // A streak that started and broke before the final one.
        if flags.windows(2).any(|w| w[0] && !w[1]) && want.is_some() {
            broke += 1;
        }
    }
    // The sample exercises every outcome.
    assert!(terminated_n > 0, "no terminated episodes");
    assert!(horizon_success > 0, "no successes at the horizon");
    assert!(failed > 0, "no failures");
    assert!(broke > 0, "no broken streak before a success");
}

#[test]
fn immediate_success_at_the_environment_level() {
    let mut cfg = boundary_config(1, 2, 10, 100);
    cfg.model.sigma = 1e-12;
    let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
    let s = State::at_rest(vec![v(80.0, 80.0)], vec![v(0.0, 0.0), v(3.0, 3.99)]).unwrap();
    let (_, info) = env.reset_to(s, ChaCha8Rng::seed_from_u64(0)).unwrap();
    assert_eq!(info.settling_time, None);
    for k in 1..=10 {
        let st = env.step(&[0]).unwrap();
        assert_eq!(st.terminated, k == 10);
        assert!(!st.truncated);
        assert_eq!(st.reward, 0.0, "all targets in the goal: no penalty");
    }
    assert_eq!(env.info().settling_time, Some(0));
    // One target just outside: never in the goal.
    let s = State::at_rest(vec![v(80.0, 80.0)], vec![v(0.0, 0.0), v(5.001, 0.0)]).unwrap();
    env.reset_to(s, ChaCha8Rng::seed_from_u64(0)).unwrap();
    let r = env.step(&[0]).unwrap().reward;
    approx::assert_relative_eq!(r, -0.001, epsilon = 1e-6);
    let rec = env
        .run_episode(&mut FirstVisible, 7)
        .expect("runs to the horizon");
    assert_eq!((rec.episode, rec.steps, rec.success), (7, 100, false));
    assert_eq!(rec.cm, None);
}

#[test]
fn settling_exactly_at_the_horizon_is_terminated_not_truncated() {
    let mut cfg = boundary_config(1, 1, 10, 10);
    cfg.model.sigma = 1e-12;
    let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
    let s = State::at_rest(vec![v(80.0, 80.0)], vec![v(1.0, 1.0)]).unwrap();
    env.reset_to(s, ChaCha8Rng::seed_from_u64(0)).unwrap();
    let last = (0..10).map(|_| env.step(&[0]).unwrap()).last().unwrap();
    assert_eq!(last.info.step, 10);
    assert!(last.terminated && !last.truncated);
    assert_eq!(last.info.settling_time, Some(0));
    // With a window longer than what is left, the decision stops at the end.
    let cfg = EnvConfig {
        selection_window: 100,
        ..cfg
    };
    let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
    let s = State::at_rest(vec![v(80.0, 80.0)], vec![v(1.0, 1.0)]).unwrap();
    env.reset_to(s, ChaCha8Rng::seed_from_u64(0)).unwrap();
    let st = env.step(&[0]).unwrap();
    assert_eq!(st.info.step, 10);
    assert!(st.terminated && !st.truncated);
}

#[test]
fn cm_at_the_environment_level() {
    let cfg = boundary_config(2, 5, 10, 100);
    let mut env = ShepherdingEnv::new(cfg, Still).unwrap();
    env.reset(0).unwrap();
    assert_eq!(env.info().cm, None, "no step yet");
    for c in [
        [Some(0), Some(1)],
        [Some(2), Some(2)],
        [Some(3), None],
        [Some(4), Some(4)],
    ] {
        env.advance(&c).unwrap();
    }
    assert_eq!(env.info().cm, Some(0.5));
    // One herder: undefined.
    let mut env = ShepherdingEnv::new(boundary_config(1, 5, 10, 100), Still).unwrap();
    env.reset(0).unwrap();
    env.advance(&[Some(1)]).unwrap();
    assert_eq!(env.info().cm, None);
}

// ---------------------------------------------------------------- equivalence with DrivingEnv

fn driving_1h1t() -> DrivingConfig {
    let s = Scenario::Driving1h1t.config();
    DrivingConfig {
        model: s.model,
        horizon: s.horizon,
        settle_steps: s.settle_steps,
        herder_ic: s.herder_ic,
        target_ic: s.target_ic,
        ..DrivingConfig::default()
    }
}

/// Runs both environments from the same RNG, step by step, and checks bit-identical states.
fn run_both(mut d: DrivingEnv, mut s: ShepherdingEnv<Discrete>) -> (u64, Option<u64>) {
    let mut obs = d.observation();
    assert_eq!(d.state(), s.state());
    loop {
        let a = heuristic_action(&obs);
        let ds = d.step(a).unwrap();
        let ss = s.step(&[0]).unwrap();
        assert_eq!(d.state(), s.state(), "step {}", ds.info.step);
        assert_eq!(ds.terminated, ss.terminated);
        assert_eq!(ds.truncated, ss.truncated);
        assert_eq!(ds.info.step, ss.info.step);
        assert_eq!(ds.info.settling_time, ss.info.settling_time);
        obs = ds.obs;
        if ds.terminated || ds.truncated {
            return (ds.info.step, ds.info.settling_time);
        }
    }
}

#[test]
fn driving_and_shepherding_envs_give_identical_trajectories() {
    let scfg = Scenario::Driving1h1t.config();
    let dcfg = driving_1h1t();
    let mut outcomes = Vec::new();
    for seed in 0..6 {
        let rng = episode_rng(17, seed);
        let mut d = DrivingEnv::new(dcfg).unwrap();
        d.reset_with(rng.clone(), &dcfg.herder_ic, &dcfg.target_ic)
            .unwrap();
        // Sampled from the same stream…
        let mut s = ShepherdingEnv::new(scfg, Discrete).unwrap();
        s.reset_with(rng.clone(), None).unwrap();
        let a = run_both(d.clone(), s);
        // …or handed the state and the rest of the stream.
        let mut rest = rng.clone();
        let st = State::sample(1, 1, &dcfg.herder_ic, &dcfg.target_ic, &mut rest).unwrap();
        let mut s = ShepherdingEnv::new(scfg, Discrete).unwrap();
        s.reset_to(st, rest).unwrap();
        let b = run_both(d, s);
        assert_eq!(a, b);
        outcomes.push(a);
    }
    assert!(
        outcomes.iter().any(|o| o.1.is_some()),
        "the heuristic should succeed sometimes: {outcomes:?}"
    );

    // And `validate` (FirstVisible + the same driver) gives the same episodes as DrivingEnv.
    let v = ValidationConfig {
        episodes: 4,
        seed: 17,
        threads: 1,
        ..Default::default()
    };
    let sum = validate(&scfg, &v, |_| (FirstVisible, Discrete), || {}).unwrap();
    for (i, r) in sum.records.iter().enumerate() {
        assert_eq!((r.steps, r.settling_time), outcomes[i], "episode {i}");
    }
}
