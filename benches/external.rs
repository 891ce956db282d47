//! Round trip of the external-method protocol: one `describe` call of 200 frames of
//! 3 × 64 × 64 (9.8 MB of f32 each way in) to a Python client that computes nothing
//! (PLACEHOLDER), i.e. the overhead beyond a client's own compute.
//! Run: `cargo bench --bench external` (needs python3); `EXT_CLIENT=<script.py>` times
//! another client instead.
use criterion::{criterion_group, criterion_main, Criterion};
use lifelong_bench::data::{test_frame, Frame, FrameId, FrameShape};
use lifelong_bench::method::BuildCtx;
use lifelong_bench::registry::Registry;

fn bench(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let shape = FrameShape { channels: 3, height: 64, width: 64 };
    let mut params = toml::Table::new();
    params.insert(
        "command".into(),
        toml::Value::Array(vec![
            toml::Value::String("python3".into()),
            toml::Value::String(
                std::env::var("EXT_CLIENT")
                    .unwrap_or_else(|_| root.join("benches/external_noop.py").display().to_string()),
            ),
        ]),
    );
    let learner = Registry::builtin().get("external").unwrap().build(&params, &BuildCtx { seed: 0, shape }).unwrap();
    let frames: Vec<Frame> = (0..200)
        .map(|i| {
            let mut f =
                test_frame(shape, (0..shape.len()).map(|k| ((k * 31 + i as usize) % 97) as f32 / 97.0).collect());
            (f.meta.id, f.meta.index) = (FrameId(i), i);
            f
        })
        .collect();
    let mut g = c.benchmark_group("external");
    g.sample_size(30);
    g.bench_function("describe_200_frames_3x64x64_noop_client", |b| b.iter(|| learner.describe(&frames).unwrap()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
