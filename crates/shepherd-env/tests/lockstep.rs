//! `validate_lockstep` (many episodes in flight, one batched selection forward per step) gives
//! exactly `validate`'s records with the same learned pair, whatever the lanes and threads.

use shepherd_env::plain_mlp::{Isa, PlainMlp};
use shepherd_env::{
    DrivingController, EnvError, MlpDriver, MlpSelector, Scenario, Sticky, TargetSelector,
    ValidationConfig, plain_pair, validate, validate_lockstep,
};

fn pair(n_hat: usize, m_hat: usize, seed: u64) -> (MlpSelector, MlpDriver) {
    let sel = PlainMlp::seeded_uniform(&[2 * (n_hat + m_hat), 96, 80, m_hat], seed).unwrap();
    let drv = PlainMlp::seeded_uniform(&[6, 32, 25], seed + 1).unwrap();
    (
        MlpSelector::new(sel, n_hat, m_hat).unwrap(),
        MlpDriver::new(drv, 5.0).unwrap(),
    )
}

#[test]
fn lockstep_gives_validate_s_records() {
    for (scenario, horizon) in [("2h5t", 150), ("1h5t", 120), ("10h100t", 40)] {
        let mut cfg = Scenario::parse(scenario).unwrap().config();
        cfg.horizon = horizon;
        let (sel, drv) = pair(cfg.n_hat, cfg.m_hat, 7);
        let v = ValidationConfig {
            episodes: 9,
            seed: 4,
            threads: 1,
            capture_every: Some(10),
            capture_episodes: 2,
            lanes: 0, // one episode at a time: the reference
            ..Default::default()
        };
        let want = validate(&cfg, &v, |_| (sel.clone(), drv.clone()), || {}).unwrap();
        // `validate` itself runs a plain pair in lockstep when lanes > 0, through a Box too.
        for lanes in [1, 5] {
            let boxed = |_| -> (Box<dyn TargetSelector>, Box<dyn DrivingController>) {
                (Box::new(sel.clone()), Box::new(drv.clone()))
            };
            let got = validate(&cfg, &ValidationConfig { lanes, ..v }, boxed, || {}).unwrap();
            assert_eq!(
                got.records, want.records,
                "{scenario}, validate, {lanes} lanes"
            );
        }
        for (lanes, threads) in [(1, 1), (3, 1), (64, 1), (2, 2)] {
            let got = validate_lockstep(
                &cfg,
                &ValidationConfig { threads, ..v },
                &sel,
                &drv,
                lanes,
                || {},
            )
            .unwrap();
            assert_eq!(
                got.records, want.records,
                "{scenario}, {lanes} lanes, {threads} threads"
            );
        }
    }
}

#[test]
fn lockstep_gives_validate_s_records_robust_and_every_isa() {
    let mut cfg = Scenario::parse("2h5t").unwrap().config();
    cfg.horizon = 100;
    let v = ValidationConfig {
        episodes: 5,
        seed: 11,
        threads: 1,
        robust: Some(0.1),
        lanes: 0,
        ..Default::default()
    };
    let (sel, drv) = pair(2, 5, 3);
    let want = validate(&cfg, &v, |_| (sel.clone(), drv.clone()), || {}).unwrap();
    for isa in Isa::available() {
        let s = MlpSelector::new(sel.network().clone().with_isa(isa).unwrap(), 2, 5).unwrap();
        let got = validate_lockstep(&cfg, &v, &s, &drv, 4, || {}).unwrap();
        assert_eq!(got.records, want.records, "{isa:?}");
    }
}

#[test]
fn lockstep_refuses_bad_arguments() {
    let cfg = Scenario::parse("2h5t").unwrap().config();
    let v = ValidationConfig {
        episodes: 1,
        ..Default::default()
    };
    let (sel, drv) = pair(2, 5, 1);
    let e = validate_lockstep(&cfg, &v, &sel, &drv, 0, || {}).unwrap_err();
    assert!(e.to_string().contains("lanes"), "{e}");
    let (sel1, _) = pair(1, 5, 1);
    assert!(matches!(
        validate_lockstep(&cfg, &v, &sel1, &drv, 4, || {}),
        Err(EnvError::Network(_))
    ));
    let none = ValidationConfig { episodes: 0, ..v };
    let e = validate_lockstep(&cfg, &none, &sel, &drv, 4, || {}).unwrap_err();
    assert!(e.to_string().contains("episodes"), "{e}");
}

#[test]
fn validate_keeps_pairs_that_differ_per_episode_one_at_a_time() {
    let mut cfg = Scenario::parse("2h5t").unwrap().config();
    cfg.horizon = 80;
    let v = ValidationConfig {
        episodes: 6,
        seed: 2,
        threads: 1,
        ..Default::default()
    };
    let (a, drv) = pair(2, 5, 1);
    let (b, _) = pair(2, 5, 2);
    // A different network on odd episodes: no single pair, so no lockstep; each episode
    // still gets its own network.
    let mixed = |i: u64| {
        (
            if i.is_multiple_of(2) {
                a.clone()
            } else {
                b.clone()
            },
            drv.clone(),
        )
    };
    let got = validate(&cfg, &v, mixed, || {}).unwrap();
    let want = validate(&cfg, &ValidationConfig { lanes: 0, ..v }, mixed, || {}).unwrap();
    assert_eq!(got.records, want.records);
    let only_a = validate(
        &cfg,
        &ValidationConfig { lanes: 0, ..v },
        |_| (a.clone(), drv.clone()),
        || {},
    );
    assert_ne!(
        got.records,
        only_a.unwrap().records,
        "the odd episodes ran network b"
    );
    // A selection network for other sizes: one at a time as before (its herders idle), not
    // lockstep's size error.
    let (wrong, _) = pair(1, 5, 1);
    let got = validate(&cfg, &v, |_| (wrong.clone(), drv.clone()), || {}).unwrap();
    let want = validate(
        &cfg,
        &ValidationConfig { lanes: 0, ..v },
        |_| (wrong.clone(), drv.clone()),
        || {},
    );
    assert_eq!(got.records, want.unwrap().records);
}

#[test]
fn validate_picks_lockstep_for_one_plain_pair_only() {
    let cfg = Scenario::parse("2h5t").unwrap().config();
    let v = ValidationConfig {
        episodes: 4,
        ..Default::default()
    };
    let (a, drv) = pair(2, 5, 1);
    let (b, _) = pair(2, 5, 2);
    let (wrong, _) = pair(1, 5, 1);
    let got = plain_pair(&cfg, &v, &|_| (a.clone(), drv.clone()));
    assert_eq!(got, Some((a.clone(), drv.clone())));
    let boxed = |_| -> (Box<dyn TargetSelector>, Box<dyn DrivingController>) {
        (Box::new(a.clone()), Box::new(drv.clone()))
    };
    assert!(plain_pair(&cfg, &v, &boxed).is_some(), "through a Box");
    let mixed = |i: u64| (if i == 3 { b.clone() } else { a.clone() }, drv.clone());
    assert!(
        plain_pair(&cfg, &v, &mixed).is_none(),
        "another network on episode 3"
    );
    let sticky = |_| (Sticky::new(a.clone()), drv.clone());
    assert!(
        plain_pair(&cfg, &v, &sticky).is_none(),
        "sticky changes the choices"
    );
    assert!(
        plain_pair(&cfg, &v, &|_| (wrong.clone(), drv.clone())).is_none(),
        "other sizes"
    );
}

#[test]
fn validate_in_lockstep_calls_make_once_per_episode() {
    let mut cfg = Scenario::parse("2h5t").unwrap().config();
    cfg.horizon = 30;
    let v = ValidationConfig {
        episodes: 7,
        threads: 2,
        ..Default::default()
    };
    let (sel, drv) = pair(2, 5, 1);
    let made = std::sync::Mutex::new(Vec::new());
    let calls = std::sync::atomic::AtomicUsize::new(0);
    validate(
        &cfg,
        &v,
        |i| {
            made.lock().unwrap().push(i);
            (sel.clone(), drv.clone())
        },
        || {
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        },
    )
    .unwrap();
    let mut m = made.into_inner().unwrap();
    m.sort_unstable();
    assert_eq!(m, (0..7).collect::<Vec<u64>>());
    assert_eq!(calls.into_inner(), 7);
}
