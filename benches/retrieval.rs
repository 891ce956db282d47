//! Exact top-25 retrieval throughput at 10k queries × 100k references × 256 dims.
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use lifelong_bench::perf::retrieval::random_unit_rows;
use lifelong_bench::retrieval::top_k_inner_product;
use std::hint::black_box;

fn retrieval(c: &mut Criterion) {
    let (nq, nr, dim, k) = (10_000, 100_000, 256, 25);
    let q = random_unit_rows(nq, dim, 1);
    let r = random_unit_rows(nr, dim, 2);
    let mut g = c.benchmark_group("retrieval");
    g.sample_size(10);
    g.throughput(Throughput::Elements(nq as u64));
    g.bench_function("top25_10k_x_100k_x_256", |b| b.iter(|| black_box(top_k_inner_product(&q, &r, k).unwrap())));
    g.finish();
    // One more timed search, printed as queries/s and GFLOP/s.
    let t = std::time::Instant::now();
    black_box(top_k_inner_product(&q, &r, k).unwrap());
    let secs = t.elapsed().as_secs_f64();
    let flops = 2.0 * nq as f64 * nr as f64 * dim as f64;
    println!("retrieval top-{k} {nq}x{nr}x{dim}: {:.0} queries/s, {:.1} GFLOP/s", nq as f64 / secs, flops / secs / 1e9);
}

criterion_group!(benches, retrieval);
criterion_main!(benches);
