//! Diagnostic: train the GPL network on the first segments of a protocol and print the
//! loss and descriptor spread per epoch. `cargo run --release --example train_probe -- protocols/city.toml`
//! (arguments: protocol, `sph`|`nosph`, lr, epochs; `SEGMENT=i` trains on segment i).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use lifelong_bench::data::Segment;
use lifelong_bench::gpl::train::{make_batch, plan_epoch, positive_lists, triplet_step, TrainConfig};
use lifelong_bench::gpl::{Gpl, GplConfig};
use lifelong_bench::nn::optim::{Adam, AdamConfig};
use lifelong_bench::registry::Registry;
use lifelong_bench::runner::{prepare, RunOptions};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let ctx = prepare(args[1].as_ref(), Registry::builtin(), RunOptions { quiet: true, ..RunOptions::default() })?;
    let spherical = args.get(2).map(|s| s != "nosph").unwrap_or(true);
    let lr: f32 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1e-3);
    let epochs: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(20);
    // SEGMENT=i: the protocol stream's segment i (default the first).
    let at: usize = std::env::var("SEGMENT").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    let seg = ctx.stream.get(at).ok_or_else(|| anyhow::anyhow!("the stream has {} segments", ctx.stream.len()))?;
    let frames = ctx.dataset.load_frames(&seg.frames)?;
    let segment = Segment {
        index: 0,
        index_in_trajectory: 0,
        domain: seg.domain.clone(),
        trajectory: seg.trajectory.clone(),
        frames,
        positive_radius_m: 3.0,
        negative_radius_m: 10.0,
    };
    let alpha: f32 = std::env::var("ALPHA").ok().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let clusters: usize = std::env::var("K").ok().and_then(|s| s.parse().ok()).unwrap_or(16);
    let mut net =
        Gpl::new(&GplConfig { spherical, alpha, clusters, ..GplConfig::default() }, segment.frames[0].shape, 0)?;
    let refs: Vec<&[f32]> = segment.frames.iter().map(|f| f.data.as_slice()).collect();
    // INIT_SEGMENT=j: the NetVLAD centroids by k-means on segment j's features instead
    // (as a sequential learner keeps the first segment's).
    match std::env::var("INIT_SEGMENT").ok().and_then(|s| s.parse::<usize>().ok()) {
        Some(j) => {
            let other = ctx.dataset.load_frames(&ctx.stream[j].frames)?;
            let orefs: Vec<&[f32]> = other.iter().map(|f| f.data.as_slice()).collect();
            net.init_centroids(&orefs, 20000, 0);
        }
        None => net.init_centroids(&refs, 20000, 0),
    }
    let mut cfg = TrainConfig { lr, ..TrainConfig::default() };
    if std::env::var("NOAUG").is_ok() {
        cfg.augment.yaw = false;
        cfg.augment.noise = 0.0;
        cfg.augment.jitter_rows = 0;
    }
    if std::env::var("SQ").is_ok() {
        cfg.squared = true;
    }
    if std::env::var("HARDEST").is_ok() {
        cfg.mining = lifelong_bench::gpl::train::Mining::Hardest;
    }
    if std::env::var("NOYAW").is_ok() {
        cfg.augment.yaw = false;
    }
    let mut adam = Adam::new(AdamConfig { lr, ..AdamConfig::default() }, &net.store);
    let metas: Vec<_> = segment.frames.iter().map(|f| &f.meta).collect();
    let lists = positive_lists(&metas, 3.0);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    println!("{} frames, {} with positives", segment.frames.len(), lists.iter().filter(|l| !l.is_empty()).count());
    for e in 0..epochs {
        let t0 = std::time::Instant::now();
        let plan = plan_epoch(&lists, cfg.batch, &mut rng);
        let mut tot = 0.0;
        for rows in &plan {
            let mut b = make_batch(&segment.frames.iter().collect::<Vec<_>>(), rows, &cfg, 3.0, 10.0, &mut rng);
            if std::env::var("XXX").is_ok() {
                b.tuples = b
                    .tuples
                    .iter()
                    .flat_map(|t| {
                        t.negatives.iter().map(move |&n| lifelong_bench::nn::Tuple {
                            anchor: t.anchor,
                            positives: t.positives.clone(),
                            negatives: vec![n],
                        })
                    })
                    .collect();
            }
            tot += triplet_step(&mut net, &mut adam, &b, cfg.margin, cfg.squared);
        }
        let step_ms = t0.elapsed().as_secs_f64() * 1e3 / plan.len() as f64;
        let d = net.descriptors(&refs);
        let dim = net.descriptor_dim();
        let n = refs.len();
        let mut mean = vec![0.0f32; dim];
        for r in d.chunks(dim) {
            for (m, v) in mean.iter_mut().zip(r) {
                *m += v / n as f32;
            }
        }
        let spread: f32 =
            d.chunks(dim).map(|r| r.iter().zip(&mean).map(|(a, b)| (a - b) * (a - b)).sum::<f32>()).sum::<f32>()
                / n as f32;
        let z = net.codes(&refs[..8]);
        let zpos = z.iter().filter(|v| **v > 0.0).count() as f32 / z.len() as f32;
        println!(
            "epoch {e}: loss {:.4} spread {spread:.5} z>0 {zpos:.3} step {step_ms:.1} ms",
            tot / plan.len() as f32
        );
    }
    Ok(())
}
