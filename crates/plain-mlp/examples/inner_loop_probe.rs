//! What the batched kernel's inner loop could cost: the same per-input work (a broadcast, 8
//! loads of 8 weights from a 16 KiB L1-resident tile, 8 multiplies, 8 adds into 8 AVX
//! accumulators) over a sorted sparse list of inputs, alone, in cycles per input. The clock is
//! estimated first from a chain of dependent integer adds (one cycle each), unless given on the
//! command line in GHz. Compare with the kernel's measured cost (docs/PERFORMANCE.md
//! "Lockstep rollouts").
//!
//! `cargo run --release -p plain-mlp --example inner_loop_probe [-- GHZ]`
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn run(reps: usize, idx: &[u32], x: &[f32], panel: &[f32], acc_store: &mut [f32]) {
    use std::arch::x86_64::*;
    for _ in 0..reps {
        // SAFETY: `acc_store` holds 64 values, `panel` 64 × 64, every `i < 64 <= x.len()`.
        unsafe {
            let mut a = [_mm256_setzero_ps(); 8];
            for (k, a) in a.iter_mut().enumerate() {
                *a = _mm256_loadu_ps(acc_store.as_ptr().add(8 * k));
            }
            for &i in idx {
                let i = i as usize;
                let xi = _mm256_broadcast_ss(&*x.as_ptr().add(i));
                let p = panel.as_ptr().add(i * 64);
                for (k, a) in a.iter_mut().enumerate() {
                    *a = _mm256_add_ps(*a, _mm256_mul_ps(xi, _mm256_loadu_ps(p.add(8 * k))));
                }
            }
            for (k, a) in a.iter().enumerate() {
                _mm256_storeu_ps(acc_store.as_mut_ptr().add(8 * k), *a);
            }
        }
    }
}

/// The clock in GHz, from 10⁹ dependent integer adds (one cycle each on any x86-64 core).
#[cfg(target_arch = "x86_64")]
fn clock_ghz() -> f64 {
    let iterations: u64 = 250_000_000;
    let t = std::time::Instant::now();
    let mut a: u64 = 0;
    // SAFETY: register-only arithmetic.
    unsafe {
        std::arch::asm!(
            "2:",
            "add {a}, 1",
            "add {a}, 1",
            "add {a}, 1",
            "add {a}, 1",
            "dec {n}",
            "jnz 2b",
            a = inout(reg) a,
            n = inout(reg) iterations => _,
            options(nomem, nostack),
        );
    }
    assert_eq!(a, 4 * iterations);
    4.0 * iterations as f64 / t.elapsed().as_secs_f64() * 1e-9
}

#[cfg(not(target_arch = "x86_64"))]
fn clock_ghz() -> f64 {
    f64::NAN
}

fn main() {
    let ghz: f64 = std::env::args()
        .nth(1)
        .map(|a| a.parse().expect("a clock in GHz"))
        .unwrap_or_else(clock_ghz);
    println!("clock {ghz:.2} GHz");
    #[cfg(target_arch = "x86_64")]
    {
        if !std::arch::is_x86_feature_detected!("avx") {
            println!("no AVX on this CPU");
            return;
        }
        let mut next = plain_mlp::lcg_uniform(5);
        // About half of 64 inputs non-zero, in increasing order (one tile of one row).
        let idx: Vec<u32> = (0..64u32).filter(|_| next() > 0.0).collect();
        let x = vec![1e-3f32; 64];
        let panel = vec![1e-3f32; 64 * 64];
        let mut acc = vec![0f32; 64];
        let reps = 2_000_000;
        let t = std::time::Instant::now();
        // SAFETY: AVX was detected above.
        unsafe { run(reps, &idx, &x, &panel, &mut acc) };
        let dt = t.elapsed().as_secs_f64();
        println!(
            "{} inputs per pass: {:.2} cycles per input at {ghz:.2} GHz (accumulator {})",
            idx.len(),
            dt * ghz * 1e9 / (reps * idx.len()) as f64,
            acc[0]
        );
    }
    #[cfg(not(target_arch = "x86_64"))]
    println!("x86_64 only (clock {ghz} GHz)");
}
