//! The validation protocol: determinism, per-episode streams, threads, robustness, aggregation.

use std::sync::atomic::{AtomicUsize, Ordering};

use shepherd_env::validation::mean_std;
use shepherd_env::{
    DrivingController, EnvConfig, EnvError, EpisodeRecord, HerderView, Scenario, ShepherdingEnv,
    TargetSelector, ValidationConfig, ValidationSummary, episode_rng, validate,
};
use shepherd_sim::Vec2;

/// Pushes the target from 2 units behind it (continuous command, saturated by the simulator).
#[derive(Debug, Clone, Copy)]
struct Behind;
impl DrivingController for Behind {
    fn command(&mut self, h: Vec2, t: Vec2, _v: Vec2) -> Vec2 {
        let aim = if t.norm() > 0.0 {
            t + t.normalize() * 2.0
        } else {
            t
        };
        (aim - h) * 4.0
    }
}

/// Chases the sensed target farthest from the goal, idles when all are in.
#[derive(Debug, Clone, Copy)]
struct FarthestOut;
impl TargetSelector for FarthestOut {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let rho = view.params.rho_g;
        view.visible_targets
            .iter()
            .copied()
            .filter(|&i| view.state.targets[i].norm() > rho)
            .max_by(|&a, &b| {
                view.state.targets[a]
                    .norm()
                    .total_cmp(&view.state.targets[b].norm())
            })
    }
}

fn cfg() -> EnvConfig {
    EnvConfig {
        targets: 3,
        m_hat: 3,
        horizon: 2000,
        settle_steps: 50,
        ..Scenario::Cooperative2h5t.config()
    }
}

fn run(cfg: &EnvConfig, v: &ValidationConfig) -> ValidationSummary {
    validate(cfg, v, |_| (FarthestOut, Behind), || {}).unwrap()
}

/// Equal except for the wall-clock time.
fn assert_same(a: &ValidationSummary, b: &ValidationSummary) {
    let mut b = b.clone();
    b.wall_s = a.wall_s;
    // NaN != NaN: compare the debug strings, which are exact for f64.
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}

#[test]
fn validate_is_deterministic_and_thread_independent() {
    let c = cfg();
    let v = ValidationConfig {
        episodes: 8,
        seed: 5,
        threads: 1,
        ..Default::default()
    };
    let a = run(&c, &v);
    assert_eq!(a.episodes, 8);
    assert_eq!(a.records.len(), 8);
    for (i, r) in a.records.iter().enumerate() {
        assert_eq!(r.episode, i as u64, "records in episode order");
        assert!(r.trajectory.is_none());
        assert!(r.cm.is_some(), "two herders: CM defined");
    }
    assert!(a.successes > 0, "the heuristic should succeed sometimes");
    assert!(a.settling_time_mean.is_finite());
    let b = run(&c, &v);
    assert_same(&a, &b);
    let two = run(&c, &ValidationConfig { threads: 2, ..v });
    assert_same(&a, &two);
    let default_pool = run(&c, &ValidationConfig { threads: 0, ..v });
    assert_same(&a, &default_pool);
    // Another seed gives other episodes.
    let other = run(&c, &ValidationConfig { seed: 6, ..v });
    assert_ne!(a.records, other.records);
}

#[test]
fn any_episode_reruns_alone() {
    let c = cfg();
    let v = ValidationConfig {
        episodes: 6,
        seed: 11,
        threads: 2,
        capture_every: Some(200),
        capture_episodes: 6,
        ..Default::default()
    };
    let all = run(&c, &v);
    // A prefix run gives the same first episodes.
    let prefix = run(
        &c,
        &ValidationConfig {
            episodes: 3,
            capture_episodes: 3,
            ..v
        },
    );
    assert_eq!(&prefix.records[..], &all.records[..3]);
    // Each episode by hand, out of order.
    for i in [4u64, 0, 5, 2] {
        let mut env = ShepherdingEnv::new(c, Behind).unwrap();
        env.capture_trajectory(Some(200));
        env.reset_with(episode_rng(11, i), None).unwrap();
        let rec = env.run_episode(&mut FarthestOut, i).unwrap();
        assert_eq!(rec, all.records[i as usize], "episode {i}");
        let t = rec.trajectory.as_ref().unwrap();
        assert_eq!(t.steps.first(), Some(&0));
        assert_eq!(t.steps.last(), Some(&rec.steps), "last state captured");
        assert!(t.steps.iter().all(|&k| k % 200 == 0 || k == rec.steps));
    }
}

#[test]
fn capture_only_for_the_first_episodes() {
    let v = ValidationConfig {
        episodes: 4,
        seed: 1,
        threads: 1,
        capture_every: Some(100),
        capture_episodes: 2,
        ..Default::default()
    };
    let s = run(&cfg(), &v);
    let captured: Vec<bool> = s.records.iter().map(|r| r.trajectory.is_some()).collect();
    assert_eq!(captured, vec![true, true, false, false]);
}

#[test]
fn robust_mode_keeps_initial_positions_and_changes_parameters() {
    let c = cfg();
    let n = 6;
    let v = ValidationConfig {
        episodes: n,
        seed: 3,
        threads: 2,
        capture_every: Some(1_000_000),
        capture_episodes: n,
        ..Default::default()
    };
    let nominal = run(&c, &v);
    let robust = run(
        &c,
        &ValidationConfig {
            robust: Some(0.1),
            ..v
        },
    );
    let mut differ = 0;
    for (a, b) in nominal.records.iter().zip(&robust.records) {
        let (ta, tb) = (
            a.trajectory.as_ref().unwrap(),
            b.trajectory.as_ref().unwrap(),
        );
        assert_eq!(ta.steps[0], 0);
        assert_eq!(tb.steps[0], 0);
        assert_eq!(ta.herders[0], tb.herders[0], "same initial herders");
        assert_eq!(ta.targets[0], tb.targets[0], "same initial targets");
        if ta.targets.last() != tb.targets.last() || a.steps != b.steps {
            differ += 1;
        }
    }
    assert_eq!(differ, n, "the perturbed parameters change every episode");
    // Robust mode is deterministic, and episode i uses the parameters drawn from stream i | 2^63.
    let again = run(
        &c,
        &ValidationConfig {
            robust: Some(0.1),
            threads: 1,
            ..v
        },
    );
    assert_same(&robust, &again);
    for i in [0u64, 4] {
        let p = c
            .model
            .perturbed(0.1, &mut episode_rng(3, i | 1 << 63))
            .unwrap();
        assert_ne!(p, c.model);
        assert_eq!(
            (p.dt, p.rho_g, p.v_max_h),
            (c.model.dt, c.model.rho_g, c.model.v_max_h)
        );
        let mut env = ShepherdingEnv::new(c, Behind).unwrap();
        env.capture_trajectory(Some(1_000_000));
        env.reset_with(episode_rng(3, i), Some(p)).unwrap();
        assert_eq!(env.params(), &p);
        let rec = env.run_episode(&mut FarthestOut, i).unwrap();
        assert_eq!(rec, robust.records[i as usize]);
    }
    // rel_std = 0 is the nominal run.
    let zero = run(
        &c,
        &ValidationConfig {
            robust: Some(0.0),
            ..v
        },
    );
    assert_eq!(zero.records, nominal.records);
}

#[test]
fn validate_rejects_bad_inputs() {
    let c = cfg();
    for bad in [f64::NAN, -0.1, f64::INFINITY] {
        let v = ValidationConfig {
            episodes: 1,
            robust: Some(bad),
            ..Default::default()
        };
        match validate(&c, &v, |_| (FarthestOut, Behind), || {}) {
            Err(EnvError::Config { field, .. }) => assert_eq!(field, "robust"),
            other => panic!("{other:?}"),
        }
    }
    let v = ValidationConfig {
        episodes: 1,
        ..Default::default()
    };
    match validate(
        &EnvConfig { m_hat: 9, ..c },
        &v,
        |_| (FarthestOut, Behind),
        || {},
    ) {
        Err(EnvError::Config { field, .. }) => assert_eq!(field, "m_hat"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn progress_is_called_once_per_episode_and_make_gets_each_index() {
    let calls = AtomicUsize::new(0);
    let made = std::sync::Mutex::new(Vec::new());
    let v = ValidationConfig {
        episodes: 5,
        seed: 0,
        threads: 2,
        ..Default::default()
    };
    let c = EnvConfig {
        horizon: 50,
        ..cfg()
    };
    validate(
        &c,
        &v,
        |i| {
            made.lock().unwrap().push(i);
            (FarthestOut, Behind)
        },
        || {
            calls.fetch_add(1, Ordering::Relaxed);
        },
    )
    .unwrap();
    assert_eq!(calls.load(Ordering::Relaxed), 5);
    let mut m = made.into_inner().unwrap();
    m.sort_unstable();
    assert_eq!(m, vec![0, 1, 2, 3, 4]);
}

#[test]
fn mean_std_is_the_population_statistic() {
    let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
    assert_eq!(m, 2.5);
    assert_eq!(s, 1.25f64.sqrt());
    assert_eq!(mean_std(&[7.0]), (7.0, 0.0));
    let (m, s) = mean_std(&[]);
    assert!(m.is_nan() && s.is_nan());
    let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
    assert_eq!((m, s), (5.0, 2.0));
}

fn rec(episode: u64, tau: Option<u64>, cm: Option<f64>, steps: u64) -> EpisodeRecord {
    EpisodeRecord {
        episode,
        success: tau.is_some(),
        settling_time: tau,
        cm,
        steps,
        cumulative_reward: -1.0,
        target_switches: 0,
        trajectory: None,
    }
}

#[test]
fn summary_aggregates_over_the_right_episodes() {
    let s = ValidationSummary::from_records(
        vec![
            rec(0, Some(100), Some(1.0), 300),
            rec(1, None, None, 2000),
            rec(2, Some(300), Some(0.5), 500),
            rec(3, None, Some(0.0), 2000),
        ],
        1.5,
    );
    assert_eq!((s.episodes, s.successes), (4, 2));
    assert_eq!(s.success_rate, 0.5);
    assert_eq!(s.settling_time_mean, 200.0, "τ* over successes only");
    assert_eq!(s.settling_time_std, 100.0);
    assert_eq!(s.cm, Some(0.5), "CM over episodes where it is defined");
    assert_eq!(s.mean_steps, 1200.0);
    assert_eq!(s.wall_s, 1.5);
    let none = ValidationSummary::from_records(vec![rec(0, None, None, 10)], 0.0);
    assert_eq!(none.success_rate, 0.0);
    assert!(none.settling_time_mean.is_nan() && none.settling_time_std.is_nan());
    assert_eq!(none.cm, None);
    let empty = ValidationSummary::from_records(vec![], 0.0);
    assert!(empty.success_rate.is_nan());
    assert_eq!(empty.mean_steps, 0.0);
}

#[test]
fn records_and_configs_round_trip_through_json() {
    let c = cfg();
    let back: EnvConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
    let v = ValidationConfig {
        episodes: 2,
        seed: 4,
        threads: 1,
        capture_every: Some(500),
        capture_episodes: 1,
        ..Default::default()
    };
    let s = run(&EnvConfig { horizon: 600, ..c }, &v);
    let json = serde_json::to_string(&s.records).unwrap();
    let back: Vec<EpisodeRecord> = serde_json::from_str(&json).unwrap();
    // serde_json's default float parser is not exact to the last bit: compare floats loosely.
    assert_eq!(back.len(), s.records.len());
    for (b, r) in back.iter().zip(&s.records) {
        assert_eq!(
            (b.episode, b.success, b.settling_time, b.cm, b.steps),
            (r.episode, r.success, r.settling_time, r.cm, r.steps)
        );
        approx::assert_relative_eq!(
            b.cumulative_reward,
            r.cumulative_reward,
            max_relative = 1e-15
        );
        assert_eq!(b.trajectory.is_some(), r.trajectory.is_some());
        if let (Some(bt), Some(rt)) = (&b.trajectory, &r.trajectory) {
            assert_eq!((bt.every, &bt.steps), (rt.every, &rt.steps));
            let flat = |t: &shepherd_env::Trajectory| -> Vec<f64> {
                t.herders
                    .iter()
                    .chain(&t.targets)
                    .flatten()
                    .flatten()
                    .copied()
                    .collect()
            };
            for (x, y) in flat(bt).iter().zip(flat(rt)) {
                approx::assert_relative_eq!(*x, y, max_relative = 1e-15);
            }
        }
    }
    assert!(
        !json.contains("\"trajectory\":null"),
        "absent trajectories are skipped"
    );
    let back: ValidationConfig = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
    assert_eq!(back, v);
    // A summary without successes has NaN statistics, which JSON writes as null.
    let none = ValidationSummary::from_records(vec![rec(0, None, None, 10)], 0.0);
    let json = serde_json::to_string(&none).unwrap();
    assert!(json.contains("\"settling_time_mean\":null"));
    let back: ValidationSummary = serde_json::from_str(&json).expect("null reads back as NaN");
    assert!(back.settling_time_mean.is_nan() && back.settling_time_std.is_nan());
    assert_eq!((back.episodes, back.successes), (1, 0));
    let empty = ValidationSummary::from_records(vec![], 0.0);
    let back: ValidationSummary =
        serde_json::from_str(&serde_json::to_string(&empty).unwrap()).unwrap();
    assert!(back.success_rate.is_nan());
}

/// Zero episodes is refused, naming the field (it used to return a NaN success rate).
#[test]
fn zero_episodes_are_refused() {
    let v = ValidationConfig {
        episodes: 0,
        threads: 1,
        ..Default::default()
    };
    let e = validate(&cfg(), &v, |_| (FarthestOut, Behind), || {}).unwrap_err();
    assert!(e.to_string().contains("episodes"), "{e}");
}

/// `run_episode` before a reset (and after the episode ended) errors like `step` does.
#[test]
fn run_episode_needs_a_reset() {
    let mut env = shepherd_env::ShepherdingEnv::new(cfg(), Behind).unwrap();
    assert!(matches!(
        env.run_episode(&mut FarthestOut, 0),
        Err(shepherd_env::EnvError::NeedsReset)
    ));
    env.reset(1).unwrap();
    env.run_episode(&mut FarthestOut, 0).unwrap();
    assert!(matches!(
        env.run_episode(&mut FarthestOut, 0),
        Err(shepherd_env::EnvError::NeedsReset)
    ));
}

/// Absurd sizes are refused with an error naming the field, before anything is allocated.
#[test]
fn absurd_sizes_are_refused() {
    let v = ValidationConfig {
        episodes: u64::MAX,
        threads: 1,
        ..Default::default()
    };
    let e = validate(&cfg(), &v, |_| (FarthestOut, Behind), || {}).unwrap_err();
    assert!(e.to_string().contains("episodes"), "{e}");
    for (c, field) in [
        (
            EnvConfig {
                targets: usize::MAX,
                ..cfg()
            },
            "targets",
        ),
        (
            EnvConfig {
                targets: 100_000_000_000,
                ..cfg()
            },
            "targets",
        ),
        (
            EnvConfig {
                herders: usize::MAX,
                ..cfg()
            },
            "herders",
        ),
    ] {
        let e = c.validate().unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
}

/// Herder 0 takes target `k mod 2` at step `k` (after `idle_first` steps of none), herder 1
/// always target 2.
struct Alternating {
    k: u64,
    idle_first: u64,
}
impl TargetSelector for Alternating {
    fn select(&mut self, _view: &HerderView<'_>) -> Option<usize> {
        unreachable!("select_all is overridden")
    }
    fn select_all(&mut self, _views: &[HerderView<'_>], out: &mut [Option<usize>]) {
        out[0] = (self.k >= self.idle_first).then_some((self.k % 2) as usize);
        out[1] = Some(2);
        self.k += 1;
    }
}

/// `target_switches` counts the steps at which a herder's target changes: a herder that
/// alternates switches at every step but its first with a target, one that keeps its target
/// never, steps with no target are not switches, and a reset starts the count again.
#[test]
fn target_switches_count_changes_of_target() {
    let cfg = EnvConfig {
        horizon: 40,
        ..cfg()
    };
    let mut env = ShepherdingEnv::new(cfg, Behind).unwrap();
    for (idle_first, switches) in [(0, 39), (10, 29), (40, 0)] {
        env.reset(7).unwrap();
        let r = env
            .run_episode(&mut Alternating { k: 0, idle_first }, 0)
            .unwrap();
        assert_eq!(r.steps, 40);
        assert_eq!(r.target_switches, switches, "idle for {idle_first} steps");
    }
}
