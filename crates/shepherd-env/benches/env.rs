//! Environment throughput: what a trainer and a validation run pay per simulation step.
//!
//! - `driving_step`: one `DrivingEnv::step` (simulator step, observation, reward, termination;
//!   the action cycles through the 25, resetting when an episode ends).
//! - `validation/<scenario>`: `validate` on one thread over 8 episodes with N_h capped at 1000,
//!   with networks of the paper's shapes (random weights: the cost depends on the shapes, not on
//!   the values) — the per-step cost of a validation row: sensing, one selection forward and one
//!   driving forward per herder, the simulator step, τ* and CM bookkeeping. Throughput is in
//!   episode-steps (`Elements`).
//!
//! `cargo bench -p shepherd-env --bench env`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use shepherd_env::plain_mlp::PlainMlp;
use shepherd_env::{
    DrivingConfig, DrivingEnv, FirstVisible, MlpDriver, MlpSelector, Scenario, ValidationConfig,
    validate,
};
use std::hint::black_box;
use std::time::Duration;

fn net(shape: &[usize], seed: u64) -> PlainMlp {
    PlainMlp::seeded_uniform(shape, seed).unwrap()
}

fn driving(c: &mut Criterion) {
    let mut env = DrivingEnv::new(DrivingConfig::default()).unwrap();
    env.reset(0).unwrap();
    let mut a = 0usize;
    let mut episode = 0u64;
    c.bench_function("driving_step", |b| {
        b.iter(|| {
            a = (a + 7) % 25;
            let s = env.step(black_box(a)).unwrap();
            if s.terminated || s.truncated {
                episode += 1;
                env.reset(episode).unwrap();
            }
            black_box(s.reward)
        })
    });
}

fn validation(c: &mut Criterion) {
    let mut g = c.benchmark_group("validation");
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(4));
    let driver = MlpDriver::new(net(&[6, 128, 64, 25], 1), 5.0).unwrap();
    for scenario in [
        Scenario::Driving1h1t,
        Scenario::Selection1h5t,
        Scenario::Cooperative2h5t,
    ] {
        let mut cfg = scenario.config();
        cfg.horizon = 1000;
        let v = ValidationConfig {
            episodes: 8,
            seed: 0,
            threads: 1,
            lanes: 0, // one episode at a time (the per-step cost of `validate`'s classic path)
            ..Default::default()
        };
        // Episode-steps of one call (episodes may end early), measured once up front.
        let steps = |s: &shepherd_env::ValidationSummary| -> u64 {
            s.records.iter().map(|r| r.steps).sum()
        };
        let (n, m) = (cfg.n_hat, cfg.m_hat);
        let run = || {
            if scenario == Scenario::Driving1h1t {
                validate(&cfg, &v, |_| (FirstVisible, driver.clone()), || {}).unwrap()
            } else {
                let sel = MlpSelector::new(net(&[2 * (n + m), 512, 256, m], 2), n, m).unwrap();
                validate(&cfg, &v, |_| (sel.clone(), driver.clone()), || {}).unwrap()
            }
        };
        g.throughput(Throughput::Elements(steps(&run())));
        g.bench_function(BenchmarkId::from_parameter(scenario.name()), |b| {
            b.iter(|| black_box(run().success_rate))
        });
    }
    g.finish();
}

criterion_group!(benches, driving, validation);
criterion_main!(benches);
