//! Learned rollouts with the shipped networks: `validate` on one thread, the shipped cooperative
//! selector and driving network on every herder, for each instruction set the CPU runs
//! (`plain_mlp::Isa`: all give bit-identical episodes, which the bench asserts).
//!
//! - `rollout/2h5t/<isa>`: 8 episodes of the paper's 2h5t validation law (each ends at success,
//!   about 2000 steps), seed 0. Throughput in episode-steps.
//! - `rollout/10h100t/<isa>`: 1 episode of `--scenario 10h100t`, horizon capped at 1000 steps.
//!
//! `cargo bench -p shepherd-policy --bench rollout -- --noplot`
use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use shepherd_env::plain_mlp::Isa;
use shepherd_env::{MlpDriver, MlpSelector, Scenario, ValidationConfig, validate};
use shepherd_policy::pretrained;

fn rollout(c: &mut Criterion) {
    let mut g = c.benchmark_group("rollout");
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(6));
    for (name, episodes, horizon) in [("2h5t", 8, None), ("10h100t", 1, Some(1000))] {
        let mut cfg = Scenario::parse(name).unwrap().config();
        if let Some(h) = horizon {
            cfg.horizon = h;
        }
        let v = ValidationConfig {
            episodes,
            seed: 0,
            threads: 1,
            ..Default::default()
        };
        let mut reference = None;
        for isa in Isa::available() {
            let sel = MlpSelector::new(
                pretrained::cooperative_network()
                    .unwrap()
                    .with_isa(isa)
                    .unwrap(),
                2,
                5,
            )
            .unwrap();
            let drv = MlpDriver::new(
                pretrained::driving_network()
                    .unwrap()
                    .with_isa(isa)
                    .unwrap(),
                cfg.model.v_max_h,
            )
            .unwrap();
            let run = || validate(&cfg, &v, |_| (sel.clone(), drv.clone()), || {}).unwrap();
            let first = run();
            match &reference {
                None => reference = Some(first.records.clone()),
                Some(r) => assert_eq!(r, &first.records, "{isa:?} changed an episode"),
            }
            g.throughput(Throughput::Elements(
                first.records.iter().map(|r| r.steps).sum(),
            ));
            g.bench_function(BenchmarkId::new(name, format!("{isa:?}")), |b| {
                b.iter(|| black_box(run().success_rate))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, rollout);
criterion_main!(benches);
