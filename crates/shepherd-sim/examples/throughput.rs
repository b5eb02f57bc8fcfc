//! Steps per second by wall clock **and by on-CPU time** of this thread (from
//! `/proc/thread-self/schedstat`, Linux), for the benchmark's sizes and layouts. On a shared,
//! busy machine wall-clock figures (criterion's) understate a core's throughput; the CPU-time
//! figure is what one core delivers while it runs this thread. Same layouts as `benches/step.rs`.
//!
//! Every case runs with both engines (`exact`, the reference, and `fast`, see
//! `shepherd_sim::Engine`), back to back, so their ratio is measured under the same load; the
//! `step_batch` case also with the structure-of-arrays engine (`batch`,
//! `shepherd_sim::batch::BatchSimulator`, its own normal sampler).
//!
//! `cargo run --release -p shepherd-sim --example throughput [seconds per case] [case filter]`
//! (the filter keeps the cases whose name contains it, e.g. `step_batch`).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shepherd_sim::batch::{BatchSimulator, BatchState};
use shepherd_sim::{Engine, InitialCondition, ModelParams, Simulator, State, Vec2};
use std::hint::black_box;
use std::time::Instant;

/// Every `RESET` steps the state is restored to its initial layout (targets otherwise drift
/// away from the motionless herders, and a `close` layout would turn into a `spread` one).
const RESET: u32 = 100;

/// Nanoseconds this thread has spent on a CPU, if the kernel reports it.
fn cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

fn measure(secs: f64, mut step: impl FnMut()) -> (f64, Option<f64>, u64) {
    for _ in 0..100 {
        step();
    }
    let (t0, c0) = (Instant::now(), cpu_ns());
    let mut iters = 0u64;
    let mut batch = 1u64;
    while t0.elapsed().as_secs_f64() < secs {
        for _ in 0..batch {
            step();
        }
        iters += batch;
        batch = (batch * 2).min(1 << 16);
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = match (c0, cpu_ns()) {
        (Some(a), Some(b)) => Some((b - a) as f64 * 1e-9),
        _ => None,
    };
    (iters as f64 / wall, cpu.map(|c| iters as f64 / c), iters)
}

fn main() {
    let secs: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(2.0);
    let filter = std::env::args().nth(2).unwrap_or_default();
    let engines = [("exact", Engine::Exact), ("fast", Engine::Fast)];
    println!(
        "| case | engine | layout | steps/s (wall) | target-steps/s (wall) | steps/s (CPU) | target-steps/s (CPU) |"
    );
    println!("|---|---|---|---:|---:|---:|---:|");
    let row = |case: &str, eng: &str, lay: &str, m: usize, (w, c, _): (f64, Option<f64>, u64)| {
        let c = c.unwrap_or(f64::NAN);
        println!(
            "| {case} | {eng} | {lay} | {w:.3e} | {:.3e} | {c:.3e} | {:.3e} |",
            w * m as f64,
            c * m as f64
        );
    };
    for &(n, m) in &[(1usize, 1usize), (2, 5), (10, 100), (100, 10_000)] {
        let case = format!("step ({n}, {m})");
        if !case.contains(&filter) {
            continue;
        }
        for (lay, &(eng, engine)) in ["spread", "close"]
            .into_iter()
            .flat_map(|l| engines.iter().map(move |e| (l, e)))
        {
            let ic = match (lay, n) {
                ("spread", _) => InitialCondition::validation(100.0),
                (_, 100) => InitialCondition::Square { half_width: 50.0 },
                _ => InitialCondition::Square { half_width: 3.0 },
            };
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut sim = Simulator::new(ModelParams::default())
                .unwrap()
                .with_engine(engine);
            let s0 = State::sample(n, m, &ic, &ic, &mut rng).unwrap();
            let mut s = s0.clone();
            let u = vec![Vec2::zeros(); n];
            let mut k = 0u32;
            let r = measure(secs, || {
                k += 1;
                if k.is_multiple_of(RESET) {
                    s.clone_from(&s0); // keep the layout (targets drift off a still herd)
                }
                sim.step(black_box(&mut s), black_box(&u), &mut rng)
                    .unwrap()
            });
            row(&case, eng, lay, m, r);
        }
    }
    let (e, n, m) = (256usize, 2usize, 5usize);
    let case = format!("step_batch {e} × (2, 5)");
    for (lay, &(eng, engine)) in ["spread", "close"]
        .into_iter()
        .flat_map(|l| engines.iter().map(move |e| (l, e)))
        .filter(|_| case.contains(&filter))
    {
        let ic = if lay == "spread" {
            InitialCondition::validation(100.0)
        } else {
            InitialCondition::Square { half_width: 3.0 }
        };
        let mut sim = Simulator::new(ModelParams::default())
            .unwrap()
            .with_engine(engine);
        let mut rngs: Vec<ChaCha8Rng> = (0..e as u64).map(ChaCha8Rng::seed_from_u64).collect();
        let states0: Vec<State> = rngs
            .iter_mut()
            .map(|r| State::sample(n, m, &ic, &ic, r).unwrap())
            .collect();
        let mut states = states0.clone();
        let u = vec![Vec2::zeros(); e * n];
        let mut k = 0u32;
        let r = measure(secs, || {
            k += 1;
            if k.is_multiple_of(RESET) {
                states.clone_from(&states0);
            }
            sim.step_batch(black_box(&mut states), black_box(&u), &mut rngs)
                .unwrap()
        });
        row(&case, eng, lay, e * m, r);
        if eng == "fast" {
            // The third engine, on the same episodes and RNG seeds, right after the other two.
            let mut rngs: Vec<ChaCha8Rng> = (0..e as u64).map(ChaCha8Rng::seed_from_u64).collect();
            let batch0 = BatchState::from_states(&states0).unwrap();
            let mut batch = batch0.clone();
            let mut sim = BatchSimulator::new(ModelParams::default()).unwrap();
            let mut k = 0u32;
            let r = measure(secs, || {
                k += 1;
                if k.is_multiple_of(RESET) {
                    batch.clone_from(&batch0);
                }
                sim.step(black_box(&mut batch), black_box(&u), &mut rngs)
                    .unwrap()
            });
            row(&case, "batch", lay, e * m, r);
        }
    }
}
