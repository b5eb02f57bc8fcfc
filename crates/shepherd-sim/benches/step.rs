//! Steps per second of [`Simulator::step`] at the sizes, and of batched stepping.
//!
//! Two layouts per size: `spread` (the paper's validation law, herders and targets uniform in
//! radius over a disc of radius L/2 = 50: most pairs are far apart and the kernel saturates) and
//! `close` (everyone in a square of half-width 3, every pair inside the interaction length: the
//! kernel's `tanh` is evaluated at its costliest). Each iteration is one step, herders stay put
//! (zero command), and every `RESET` = 100 steps the state is restored to its initial layout
//! (amortised copy, < 1 % of the time), so the targets cannot drift off and the layout stays
//! representative throughout. At 100 × 10,000 a third layout, `fenced` (see [`fenced`]): the
//! packed crowd inside a herder ring where a P2P episode spends most of its time (every pair
//! within the cutoff).
//!
//! Every case runs with both engines: ids `NxM/layout` (exact) and `NxM/layout/fast`; the batch
//! case also with the structure-of-arrays engine (`shepherd_sim::batch`), id `…/layout/batch`.
//!
//! `cargo bench -p shepherd-sim --bench step`; throughput is reported in target-steps
//! (`Elements`), steps/s = target-steps/s ÷ m.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_sim::batch::{BatchSimulator, BatchState};
use shepherd_sim::{Engine, InitialCondition, ModelParams, Simulator, State, Vec2};
use std::hint::black_box;
use std::time::Duration;

const RESET: u32 = 100;

fn layout(name: &str) -> InitialCondition {
    match name {
        "spread" => InitialCondition::validation(100.0),
        _ => InitialCondition::Square { half_width: 3.0 },
    }
}

/// The late phase of a P2P episode at 100 × 10,000 (disc radius 190), as measured at steps
/// 10,000–20,000 of `validate --scenario 10h100t --herders 100 --targets 10000 --ic-radius 190
/// --driver heuristic --selector p2p` episode 0: the targets packed around the goal's centre
/// (median radius 0.8, 90 % within 1.3) and the herders idle on the goal's edge (radius 5.0), so
/// every target has every herder within the cutoff (≈ 980,000 of the 10⁶ pairs). Here: `m`
/// targets area-uniform in a disc of radius 1.2, `n` herders evenly on the circle of radius 5.
fn fenced(n: usize, m: usize, rng: &mut ChaCha8Rng) -> State {
    let crowd = InitialCondition::Disc {
        radius: 1.2,
        law: shepherd_sim::RadiusLaw::AreaUniform,
    };
    let mut s = State::sample(n, m, &crowd, &crowd, rng).unwrap();
    for (j, h) in s.herders.iter_mut().enumerate() {
        let a = j as f64 * std::f64::consts::TAU / n as f64;
        *h = Vec2::new(5.0 * a.cos(), 5.0 * a.sin());
    }
    s
}

/// `layout` for the exact engine (the ids of earlier runs), `layout/fast` for the fast one.
fn id(lay: &str, engine: Engine) -> String {
    match engine {
        Engine::Exact => lay.to_string(),
        Engine::Fast => format!("{lay}/fast"),
        Engine::Batch => format!("{lay}/batch-via-simulator"),
    }
}

fn bench_single(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(2));
    for &(n, m) in &[(1usize, 1usize), (2, 5), (10, 100), (100, 10_000)] {
        let layouts: &[&str] = if m == 10_000 {
            &["spread", "close", "fenced"]
        } else {
            &["spread", "close"]
        };
        for (lay, engine) in layouts
            .iter()
            .flat_map(|&l| [(l, Engine::Exact), (l, Engine::Fast)])
        {
            // 10,000 targets cannot all be within λ of 100 herders: `close` is a 100 × 100 square.
            let ic = if (n, m) == (100, 10_000) && lay == "close" {
                InitialCondition::Square { half_width: 50.0 }
            } else {
                layout(lay)
            };
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut sim = Simulator::new(ModelParams::default())
                .unwrap()
                .with_engine(engine);
            let s0 = if lay == "fenced" {
                fenced(n, m, &mut rng)
            } else {
                State::sample(n, m, &ic, &ic, &mut rng).unwrap()
            };
            let mut s = s0.clone();
            let u = vec![Vec2::zeros(); n];
            let mut k = 0u32;
            g.throughput(Throughput::Elements(m as u64));
            g.bench_function(BenchmarkId::new(format!("{n}x{m}"), id(lay, engine)), |b| {
                b.iter(|| {
                    k += 1;
                    if k.is_multiple_of(RESET) {
                        s.clone_from(&s0);
                    }
                    sim.step(black_box(&mut s), black_box(&u), &mut rng)
                        .unwrap()
                })
            });
        }
    }
    g.finish();
}

fn bench_batch(c: &mut Criterion) {
    let mut g = c.benchmark_group("step_batch");
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(2));
    let (episodes, n, m) = (256usize, 2usize, 5usize);
    for (lay, engine) in ["spread", "close"]
        .into_iter()
        .flat_map(|l| [(l, Engine::Exact), (l, Engine::Fast)])
    {
        let ic = layout(lay);
        let mut sim = Simulator::new(ModelParams::default())
            .unwrap()
            .with_engine(engine);
        let mut rngs: Vec<ChaCha8Rng> = (0..episodes as u64)
            .map(ChaCha8Rng::seed_from_u64)
            .collect();
        let states0: Vec<State> = rngs
            .iter_mut()
            .map(|r| State::sample(n, m, &ic, &ic, r).unwrap())
            .collect();
        let mut states = states0.clone();
        let u = vec![Vec2::zeros(); episodes * n];
        let mut k = 0u32;
        g.throughput(Throughput::Elements((episodes * m) as u64));
        g.bench_function(
            BenchmarkId::new(format!("{episodes}x(2x5)"), id(lay, engine)),
            |b| {
                b.iter(|| {
                    k += 1;
                    if k.is_multiple_of(RESET) {
                        states.clone_from(&states0);
                    }
                    sim.step_batch(black_box(&mut states), black_box(&u), &mut rngs)
                        .unwrap()
                })
            },
        );
        if engine == Engine::Fast {
            let mut rngs: Vec<ChaCha8Rng> = (0..episodes as u64)
                .map(ChaCha8Rng::seed_from_u64)
                .collect();
            let batch0 = BatchState::from_states(&states0).unwrap();
            let mut batch = batch0.clone();
            let mut sim = BatchSimulator::new(ModelParams::default()).unwrap();
            let mut k = 0u32;
            g.bench_function(
                BenchmarkId::new(format!("{episodes}x(2x5)"), format!("{lay}/batch")),
                |b| {
                    b.iter(|| {
                        k += 1;
                        if k.is_multiple_of(RESET) {
                            batch.clone_from(&batch0);
                        }
                        sim.step(black_box(&mut batch), black_box(&u), &mut rngs)
                            .unwrap()
                    })
                },
            );
        }
    }
    g.finish();
}

criterion_group!(benches, bench_single, bench_batch);
criterion_main!(benches);
