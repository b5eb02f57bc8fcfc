//! `validate_lockstep` (many episodes in flight, one batched selection forward per step) gives
//! exactly `validate`'s records with the same learned pair, whatever the lanes and threads.

use shepherd_env::plain_mlp::{Isa, PlainMlp};
use shepherd_env::{
    EnvError, MlpDriver, MlpSelector, Scenario, ValidationConfig, validate, validate_lockstep,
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
            ..Default::default()
        };
        let want = validate(&cfg, &v, |_| (sel.clone(), drv.clone()), || {}).unwrap();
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
