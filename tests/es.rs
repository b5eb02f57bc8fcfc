//! `shepherd_rl::training::es`: the evolution-strategies fine-tune is deterministic whatever the
//! thread count, moves only the tuned layers, and refuses bad configs by field name.

use shepherd_rl::env::{EnvConfig, MlpDriver, Scenario};
use shepherd_rl::mlp::PlainMlp;
use shepherd_rl::training::es::{EsConfig, EsIteration, es_finetune};

fn config(threads: usize) -> EsConfig {
    let env = EnvConfig {
        horizon: 400,
        ..Scenario::Cooperative2h5t.config()
    };
    EsConfig {
        env,
        population: 2,
        episodes_per_member: 1,
        iterations: 2,
        threads,
        ..Default::default()
    }
}

fn run(cfg: &EsConfig) -> (PlainMlp, Vec<EsIteration>) {
    let init = shepherd_rl::policy::pretrained::cooperative_network().unwrap();
    let driver = MlpDriver::new(
        shepherd_rl::policy::pretrained::driving_network().unwrap(),
        cfg.env.model.v_max_h,
    )
    .unwrap();
    let mut log = Vec::new();
    let net = es_finetune(cfg, &init, &driver, |r, _| {
        log.push(r.clone());
        Ok(true)
    })
    .unwrap();
    (net, log)
}

#[test]
fn es_is_deterministic_across_threads_and_tunes_only_the_last_layer() {
    let init = shepherd_rl::policy::pretrained::cooperative_network().unwrap();
    let (a, log_a) = run(&config(1));
    let (b, log_b) = run(&config(2));
    assert_eq!(a, b, "same seed, 1 vs 2 threads: the same network");
    assert_eq!(log_a.len(), 2);
    for (x, y) in log_a.iter().zip(&log_b) {
        assert_eq!(x.center_cost.to_bits(), y.center_cost.to_bits());
        assert_eq!(x.population_cost.to_bits(), y.population_cost.to_bits());
    }
    let (l0, l1) = (init.layers(), a.layers());
    assert_eq!(l0[..2], l1[..2], "hidden layers untouched with layers = 1");
    assert_ne!(l0[2], l1[2], "the output layer moved");
    let (c, _) = run(&EsConfig {
        seed: 1,
        ..config(1)
    });
    assert_ne!(a, c, "another seed perturbs differently");
}

#[test]
fn bad_configs_are_refused_by_field() {
    for (cfg, field) in [
        (
            EsConfig {
                noise_std: f64::NAN,
                ..config(1)
            },
            "noise_std",
        ),
        (
            EsConfig {
                learning_rate: -1.0,
                ..config(1)
            },
            "learning_rate",
        ),
        (
            EsConfig {
                population: 0,
                ..config(1)
            },
            "population",
        ),
        (
            EsConfig {
                switch_margin: 1.5,
                ..config(1)
            },
            "switch_margin",
        ),
        (
            EsConfig {
                episodes_per_member: 0,
                ..config(1)
            },
            "episodes_per_member",
        ),
    ] {
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
}
