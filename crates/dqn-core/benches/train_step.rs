//! Criterion benches: one DQN gradient step (sample + target + loss + backward + Adam) for the
//! paper's two network shapes, and a batch-1 forward pass through tch and through the
//! torch-free `plain_mlp` path.
//!
//! Uses ONE libtorch thread (`tch::set_num_threads(1)`) unless `DQN_BENCH_THREADS` is set.
//! `DQN_BENCH_CLOCK=cpu` measures the benchmark thread's CPU time
//! (`CLOCK_THREAD_CPUTIME_ID`, Linux) instead of wall time, which is robust against other
//! processes competing for the cores (with one libtorch thread all work runs on the calling
//! thread; the two-step-thread group, `set_step_threads(2)`, runs in wall-clock mode only).
//! `DQN_BENCH_FTZ=1` turns on `flush_denormals`.
//! Compare with `benches/train_step_pytorch.py` (same step in PyTorch, same two clocks).
//!
//! ```text
//! CARGO_TARGET_DIR=target-dqn cargo bench -p dqn-core --bench train_step
//! DQN_BENCH_CLOCK=cpu CARGO_TARGET_DIR=target-dqn cargo bench -p dqn-core --bench train_step
//! ```
use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{BenchmarkId, Criterion, Throughput};
use dqn_core::{DqnAgent, DqnConfig, Exploration, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn threads() -> i32 {
    std::env::var("DQN_BENCH_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

fn flush_denormals() -> bool {
    std::env::var("DQN_BENCH_FTZ").is_ok_and(|s| s == "1")
}

/// An agent with a pre-filled buffer; config mirrors the Python script (SB3 defaults: Huber
/// loss, Adam lr 1e-4, grad-norm clip 10, no Double DQN).
fn agent(obs_dim: usize, hidden: &[usize], n_actions: usize, batch: usize) -> DqnAgent {
    agent_eps(obs_dim, hidden, n_actions, batch, 0.1)
}

fn agent_eps(
    obs_dim: usize,
    hidden: &[usize],
    n_actions: usize,
    batch: usize,
    epsilon: f64,
) -> DqnAgent {
    let cfg = DqnConfig {
        buffer_size: 10_000,
        learning_starts: batch,
        batch_size: batch,
        hidden_sizes: hidden.to_vec(),
        exploration: Exploration::Constant { epsilon },
        flush_denormals: flush_denormals(),
        seed: 0,
        ..DqnConfig::default()
    };
    let mut agent = DqnAgent::new(obs_dim, n_actions, cfg).expect("agent");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..10_000 {
        let obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let next_obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        agent
            .push(Transition {
                obs,
                action: rng.random_range(0..n_actions),
                reward: rng.random_range(-1.0..1.0),
                next_obs,
                terminated: rng.random_bool(0.05),
                truncated: false,
            })
            .expect("push");
    }
    agent
}

/// One gradient step per iteration; with `step_threads` 2 ([`DqnAgent::set_step_threads`],
/// same bits, a helper thread) only in wall-clock mode, since the work is then split over two
/// threads: compare with `train_step_threads1` of the same run.
fn bench_train_step<M: Measurement>(c: &mut Criterion<M>, clock: &str, step_threads: usize) {
    tch::set_num_threads(threads());
    let two = if step_threads == 2 {
        "_step_threads2"
    } else {
        ""
    };
    let mut g = c.benchmark_group(format!("train_step_threads{}{two}{clock}", threads()));
    for (name, obs, hidden, act, batch) in [
        ("6-128-64-25_b64", 6, vec![128, 64], 25, 64),
        ("12-512-256-5_b32", 12, vec![512, 256], 5, 32),
    ] {
        let mut a = agent(obs, &hidden, act, batch);
        a.set_step_threads(step_threads).expect("step threads");
        // warm-up so that allocator caches and oneDNN primitives are primed
        for _ in 0..50 {
            a.train_step().expect("step");
        }
        g.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| black_box(a.train_step().expect("step")))
        });
    }
    g.finish();
}

fn bench_forward<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    tch::set_num_threads(threads());
    let mut g = c.benchmark_group(format!("forward_b1_threads{}{clock}", threads()));
    for (name, obs, hidden, act) in [
        ("6-128-64-25", 6, vec![128, 64], 25),
        ("12-512-256-5", 12, vec![512, 256], 5),
    ] {
        let a = agent(obs, &hidden, act, 32);
        let x: Vec<f32> = (0..obs).map(|i| (i as f32 * 0.37).sin()).collect();
        g.bench_function(BenchmarkId::new("tch_greedy_action", name), |b| {
            b.iter(|| black_box(a.greedy_action(black_box(&x)).expect("fwd")))
        });
        // `act` with ε = 0: the same greedy forward pass into tensors made once.
        let mut greedy = agent_eps(obs, &hidden, act, 32, 0.0);
        g.bench_function(BenchmarkId::new("tch_act_eps0", name), |b| {
            b.iter(|| black_box(greedy.act(black_box(&x)).expect("act")))
        });
        let plain = a.to_plain_mlp().expect("export");
        let mut scratch = dqn_core::plain_mlp::Scratch::default();
        g.bench_function(BenchmarkId::new("plain_argmax", name), |b| {
            b.iter(|| black_box(plain.argmax_with(black_box(&x), &mut scratch).expect("fwd")))
        });
    }
    g.finish();
}

#[repr(C)]
struct Timespec {
    tv_sec: i64,
    tv_nsec: i64,
}

unsafe extern "C" {
    fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
}

/// `CLOCK_THREAD_CPUTIME_ID` on Linux.
const CLOCK_THREAD_CPUTIME_ID: i32 = 3;

/// CPU time of the calling thread, in ns (`clock_gettime(CLOCK_THREAD_CPUTIME_ID)`, the clock
/// behind Python's `time.thread_time`; Linux x86-64/aarch64 layout of `timespec`).
fn thread_cpu_ns() -> u64 {
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the call only writes into it.
    let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Criterion measurement: CPU time of the benchmark thread.
struct ThreadCpu;

struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, ns: f64, values: &mut [f64]) -> &'static str {
        let (f, unit) = if ns < 1e3 {
            (1.0, "ns")
        } else if ns < 1e6 {
            (1e-3, "µs")
        } else {
            (1e-6, "ms")
        };
        values.iter_mut().for_each(|v| *v *= f);
        unit
    }
    fn scale_throughputs(&self, _: f64, _: &Throughput, _: &mut [f64]) -> &'static str {
        ""
    }
    fn scale_for_machines(&self, _: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for ThreadCpu {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, i: u64) -> u64 {
        thread_cpu_ns().saturating_sub(i)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

fn main() {
    if std::env::var("DQN_BENCH_CLOCK").is_ok_and(|s| s == "cpu") {
        let mut c = Criterion::default()
            .with_measurement(ThreadCpu)
            .configure_from_args();
        bench_train_step(&mut c, "_cputime", 1);
        bench_forward(&mut c, "_cputime");
        c.final_summary();
    } else {
        let mut c = Criterion::default().configure_from_args();
        bench_train_step(&mut c, "", 1);
        bench_train_step(&mut c, "", 2);
        bench_forward(&mut c, "");
        c.final_summary();
    }
}
