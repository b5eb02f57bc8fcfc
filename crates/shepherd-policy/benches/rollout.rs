//! Learned rollouts with the shipped networks: `validate` on one thread, the shipped cooperative
//! selector and driving network on every herder, for each instruction set the CPU runs
//! (`plain_mlp::Isa`: all give bit-identical episodes, which the bench asserts).
//!
//! - `rollout/2h5t/<isa>`: 32 episodes of the paper's 2h5t validation law (each ends at success,
//!   about 2000 steps), seed 0, one at a time (`validate`). Throughput in episode-steps.
//! - `rollout/2h5t-lockstep/<isa>`: the same 32 episodes, all in flight at once
//!   (`validate_lockstep`, one batched selection forward per step; the same records, asserted).
//! - `rollout/10h100t/<isa>`: 1 episode of `--scenario 10h100t`, horizon capped at 1000 steps.
//! - `rollout/10h100t-lockstep/<isa>`: 4 such episodes in flight at once (its one-at-a-time
//!   throughput is `rollout/10h100t`'s: the episodes are alike).
//!
//! `cargo bench -p shepherd-policy --bench rollout -- --noplot`
use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use shepherd_env::plain_mlp::Isa;
use shepherd_env::{
    MlpDriver, MlpSelector, Scenario, ValidationConfig, validate, validate_lockstep,
};
use shepherd_policy::pretrained;

fn rollout(c: &mut Criterion) {
    let mut g = c.benchmark_group("rollout");
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(6));
    for (name, episodes, horizon) in [("2h5t", 32, None), ("10h100t", 1, Some(1000))] {
        let mut cfg = Scenario::parse(name).unwrap().config();
        if let Some(h) = horizon {
            cfg.horizon = h;
        }
        let v = ValidationConfig {
            episodes,
            seed: 0,
            threads: 1,
            lanes: 0, // one episode at a time, each ISA's kernel per row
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
            // The lockstep path: 10h100t runs 4 episodes at once (one would be one batch of 10).
            let vl = ValidationConfig {
                episodes: if name == "2h5t" { episodes } else { 4 },
                ..v
            };
            let lock = || validate_lockstep(&cfg, &vl, &sel, &drv, 32, || {}).unwrap();
            let first_lock = lock();
            assert_eq!(
                &first_lock.records[..first.records.len()],
                &first.records[..],
                "{isa:?}: lockstep changed an episode"
            );
            g.throughput(Throughput::Elements(
                first_lock.records.iter().map(|r| r.steps).sum(),
            ));
            g.bench_function(
                BenchmarkId::new(format!("{name}-lockstep"), format!("{isa:?}")),
                |b| b.iter(|| black_box(lock().success_rate)),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, rollout);
criterion_main!(benches);
