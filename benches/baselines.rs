//! Throughput of the place-recognition baselines (issue: bow, cohog, scan-context,
//! regionvlad, next to netvlad's inner-product path): descriptors per second on 200
//! synthetic-city frames (64 × 64, rendered from `datasets.toml`'s `synthetic-city`), and
//! query-vs-database matches per second against a 10k-row database through the harness's
//! retrieval (`evaluation::retrieve`, top-25). The database is tiled from the descriptors
//! of 500 distinct frames (matching cost depends on the rows' content, not on their being
//! distinct). Queries: 1000, except `cohog` (its O(regions²) pair score): 20 queries.
//!
//! Run: `cargo bench --bench baselines`. It prints one summary line per method at the end.
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use lifelong_bench::data::{Dataset, Frame, FrameId, Segment};
use lifelong_bench::datasets::DatasetsFile;
use lifelong_bench::evaluation::retrieve;
use lifelong_bench::learner::{Descriptors, Learner, TrainCtx};
use lifelong_bench::method::BuildCtx;
use lifelong_bench::registry::Registry;
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

const DB: usize = 10_000;

fn frames() -> Vec<Frame> {
    let file = DatasetsFile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets.toml")).unwrap();
    let world = file.open_synthetic("synthetic-city").unwrap();
    let n = world.metas().len();
    // 500 frames spread over the whole world (every area).
    let ids: Vec<FrameId> = (0..500).map(|i| FrameId((i * n / 500) as u32)).collect();
    world.load_frames(&ids).unwrap()
}

fn build(name: &str, frames: &[Frame]) -> Box<dyn Learner> {
    let spec = Registry::builtin().get(name).unwrap().clone();
    let ctx = BuildCtx { seed: 0, shape: frames[0].shape };
    let mut l = spec.build(&toml::Table::new(), &ctx).unwrap();
    // One training epoch on a 200-frame segment: bow learns its vocabulary, regionvlad
    // fits its words (the CNN stays nearly untrained; its speed does not depend on that).
    let segment = Segment {
        index: 0,
        index_in_trajectory: 0,
        domain: frames[0].meta.domain.clone(),
        trajectory: frames[0].meta.trajectory.clone(),
        frames: frames[..200].to_vec(),
        positive_radius_m: 3.0,
        negative_radius_m: 10.0,
    };
    let mut tc = TrainCtx::new(0, 0, 1, 1, 3.0, 10.0);
    l.train_epoch(&segment, &mut tc).unwrap();
    l
}

fn tile(d: &Descriptors, rows: usize) -> Descriptors {
    let data: Vec<f32> = (0..rows).flat_map(|i| d.row(i % d.rows).to_vec()).collect();
    Descriptors::from_vec(rows, d.dim, data).unwrap()
}

fn baselines(c: &mut Criterion) {
    let frames = frames();
    let mut summary = Vec::new();
    for name in ["bow", "cohog", "scan-context", "regionvlad", "netvlad"] {
        let l = build(name, &frames);
        let mut g = c.benchmark_group(name);
        g.sample_size(10);
        g.throughput(Throughput::Elements(200));
        g.bench_function("describe_200", |b| b.iter(|| black_box(l.describe(&frames[..200]).unwrap())));
        let all = l.describe(&frames).unwrap();
        let db = tile(&all, DB);
        let nq = if name == "cohog" { 20 } else { 1000 };
        let queries = tile(&all, nq);
        g.throughput(Throughput::Elements((nq * DB) as u64));
        g.bench_function(format!("match_{nq}_x_10k"), |b| {
            b.iter(|| black_box(retrieve(l.as_ref(), &queries, &db, 25).unwrap()))
        });
        g.finish();
        // Median of three warm runs (criterion's own estimates are above).
        let median = |f: &dyn Fn()| {
            let mut t: Vec<f64> = (0..3)
                .map(|_| {
                    let s = Instant::now();
                    f();
                    s.elapsed().as_secs_f64()
                })
                .collect();
            t.sort_by(f64::total_cmp);
            t[1]
        };
        let describe = 200.0 / median(&|| drop(black_box(l.describe(&frames[..200]).unwrap())));
        let matches = (nq * DB) as f64 / median(&|| drop(black_box(retrieve(l.as_ref(), &queries, &db, 25).unwrap())));
        summary.push(format!(
            "{name:>13}: {describe:>8.0} descriptors/s, {matches:>12.0} matches/s ({nq} queries × 10k, dim {})",
            l.descriptor_dim()
        ));
    }
    println!("\nbaselines throughput (2 threads unless RAYON_NUM_THREADS says otherwise):");
    summary.iter().for_each(|s| println!("{s}"));
}

criterion_group!(benches, baselines);
criterion_main!(benches);
