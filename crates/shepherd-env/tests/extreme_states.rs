//! The range the environments guarantee: states within `±shepherd_sim::MAX_COORDINATE` (1e30)
//! give finite `f32` observations before and after steps; a state beyond it (positions beyond
//! `f32` range used to give inf observations) is refused by `reset_to` with an error naming the
//! field.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_env::shepherd_sim::{MAX_COORDINATE, ModelParams, SimError, State, Vec2};
use shepherd_env::{DrivingConfig, DrivingEnv, EnvError, Scenario, ShepherdingEnv};

struct Chase;
impl shepherd_env::DrivingController for Chase {
    fn command(&mut self, herder: Vec2, target: Vec2, _velocity: Vec2) -> Vec2 {
        target - herder
    }
}

fn finite(obs: &[f32]) -> bool {
    obs.iter().all(|x| x.is_finite())
}

#[test]
fn observations_are_finite_across_the_accepted_range() {
    let mut env = DrivingEnv::new(DrivingConfig {
        model: ModelParams::unbounded(),
        ..Default::default()
    })
    .unwrap();
    for (h, t) in [
        (-MAX_COORDINATE, MAX_COORDINATE),
        (MAX_COORDINATE, -MAX_COORDINATE),
        (0.0, MAX_COORDINATE),
    ] {
        let s = State::at_rest(vec![Vec2::new(h, -h)], vec![Vec2::new(t, t)]).unwrap();
        let (obs, _) = env.reset_to(s, ChaCha8Rng::seed_from_u64(0)).unwrap();
        assert!(finite(&obs), "{obs:?}");
        for a in 0..5 {
            let step = env.step(a).unwrap();
            assert!(finite(&step.obs), "{:?}", step.obs);
        }
    }

    let mut cfg = Scenario::Cooperative2h5t.config();
    cfg.model = ModelParams::unbounded();
    let mut env = ShepherdingEnv::new(cfg, Chase).unwrap();
    let m = MAX_COORDINATE;
    let s = State::at_rest(
        vec![Vec2::new(-m, -m), Vec2::new(m, 0.0)],
        vec![
            Vec2::new(m, m),
            Vec2::new(-m, m),
            Vec2::zeros(),
            Vec2::new(1.0, -m),
            Vec2::new(m, -m),
        ],
    )
    .unwrap();
    let (obs, _) = env.reset_to(s, ChaCha8Rng::seed_from_u64(0)).unwrap();
    assert!(obs.iter().all(|o| finite(o)), "{obs:?}");
    for _ in 0..3 {
        let step = env.step(&[0, 4]).unwrap();
        assert!(step.reward.is_finite());
        assert!(env.observations().iter().all(|o| finite(o)));
    }
}

#[test]
fn states_beyond_the_range_are_refused_by_name() {
    let mut env = DrivingEnv::new(DrivingConfig::default()).unwrap();
    let beyond_f32 = State {
        herders: vec![Vec2::zeros()],
        targets: vec![Vec2::new(0.0, 1e39)],
        velocities: vec![Vec2::zeros()],
    };
    let e = env
        .reset_to(beyond_f32, ChaCha8Rng::seed_from_u64(0))
        .unwrap_err();
    assert!(
        matches!(
            e,
            EnvError::Sim(SimError::OutOfRange {
                field: "targets",
                index: 0,
                ..
            })
        ),
        "{e}"
    );
    assert!(e.to_string().contains("targets"), "{e}");

    let mut env = ShepherdingEnv::new(Scenario::Cooperative2h5t.config(), Chase).unwrap();
    let mut s = State::at_rest(vec![Vec2::zeros(); 2], vec![Vec2::zeros(); 5]).unwrap();
    s.herders[1] = Vec2::new(-1e308, 0.0);
    s.targets[3] = Vec2::new(1e308, 0.0);
    let e = env.reset_to(s, ChaCha8Rng::seed_from_u64(0)).unwrap_err();
    assert!(
        matches!(
            e,
            EnvError::Sim(SimError::OutOfRange {
                field: "herders",
                index: 1,
                ..
            })
        ),
        "{e}"
    );
}
