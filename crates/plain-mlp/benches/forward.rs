//! One greedy forward pass (`argmax_with`, reusable scratch) through the paper's three network
//! shapes: driving 6-128-64-25, selection 12-512-256-5 (n̂ = 1, m̂ = 5) and cooperative
//! selection 14-512-256-5 (n̂ = 2, m̂ = 5). Weights are uniform in ±0.5/√fan_in (PyTorch's
//! default scale), inputs are positions and velocities in the paper's raw units (|x| ≤ 50).
//!
//! Each shape is timed with every instruction set the CPU runs (`argmax/<shape>/<isa>`; all give
//! bit-identical outputs).
//!
//! `cargo bench -p plain-mlp --bench forward`

use criterion::Throughput;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use plain_mlp::{BatchScratch, Isa, PlainMlp, Scratch};
use std::hint::black_box;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("argmax");
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(2));
    for shape in [
        &[6, 128, 64, 25][..],
        &[12, 512, 256, 5],
        &[14, 512, 256, 5],
    ] {
        let net = PlainMlp::seeded_uniform(shape, 7).unwrap();
        let mut next = plain_mlp::lcg_uniform(11);
        let inputs: Vec<Vec<f32>> = (0..64)
            .map(|_| (0..shape[0]).map(|_| next() * 100.0).collect())
            .collect();
        let mut scratch = Scratch::default();
        let name = shape
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join("-");
        for isa in Isa::available() {
            let mlp = net.clone().with_isa(isa).unwrap();
            let mut i = 0;
            g.bench_function(BenchmarkId::new(&name, format!("{isa:?}")), |b| {
                b.iter(|| {
                    i = (i + 1) % inputs.len();
                    black_box(
                        mlp.argmax_with(black_box(&inputs[i]), &mut scratch)
                            .unwrap(),
                    )
                })
            });
        }
    }
    g.finish();

    // 64 rows: one at a time (`rows`) against one batched call (`batch`), per row.
    let mut g = c.benchmark_group("argmax64");
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(2));
    g.throughput(Throughput::Elements(64));
    for shape in [&[6, 128, 64, 25][..], &[14, 512, 256, 5]] {
        let net = PlainMlp::seeded_uniform(shape, 7).unwrap();
        let mut next = plain_mlp::lcg_uniform(11);
        let xs: Vec<f32> = (0..64 * shape[0]).map(|_| next() * 100.0).collect();
        let name = shape
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join("-");
        for isa in Isa::available() {
            let mlp = net.clone().with_isa(isa).unwrap();
            let mut scratch = Scratch::default();
            let mut out = vec![0usize; 64];
            g.bench_function(
                BenchmarkId::new(format!("{name}/rows"), format!("{isa:?}")),
                |b| {
                    b.iter(|| {
                        for (o, x) in out.iter_mut().zip(xs.chunks_exact(shape[0])) {
                            *o = mlp.argmax_with(black_box(x), &mut scratch).unwrap();
                        }
                        black_box(&out);
                    })
                },
            );
            let mut bs = BatchScratch::default();
            g.bench_function(
                BenchmarkId::new(format!("{name}/batch"), format!("{isa:?}")),
                |b| {
                    b.iter(|| {
                        mlp.argmax_batch_with(black_box(&xs), &mut out, &mut bs)
                            .unwrap();
                        black_box(&out);
                    })
                },
            );
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
