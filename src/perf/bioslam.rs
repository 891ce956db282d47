//! `bench bench-bioslam`: time BioSLAM's phases at the default sizes (3×64×64 frames,
//! batch 30, K = 16, N_max = 8, K_max = 64, M_d = 64) on synthetic 200-frame segments:
//! one training step with replay (through the `Learner` API, phases as the runner records
//! them), the rewards of a segment, and its consolidation + forgetting + refresh with a
//! full static memory (forgetting active).
use crate::bioslam::learner::{Bioslam, BioslamParams};
use crate::data::{Frame, FrameId, FrameMeta, FrameShape, Segment};
use crate::learner::{Learner, TrainCtx};
use crate::method::{BuildCtx, Method};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Measured timings (milliseconds).
#[derive(Debug, Clone)]
pub struct BioslamBench {
    pub threads: usize,
    /// Per training step: total, and its replay and optimization phases.
    pub step_ms: Vec<f64>,
    pub replay_ms: Vec<f64>,
    /// Per segment end: rewards, and consolidation + forgetting + refresh.
    pub rewards_ms: Vec<f64>,
    pub consolidation_ms: Vec<f64>,
    pub clusters: usize,
    pub traces: usize,
}

fn median(v: &[f64]) -> String {
    super::gpl::stats(v, "runs")
}

impl std::fmt::Display for BioslamBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "bioslam, default sizes, {} threads; static memory {} clusters, {} traces",
            self.threads, self.clusters, self.traces
        )?;
        writeln!(f, "train_step_ms (with replay) {}", median(&self.step_ms))?;
        writeln!(f, "  of which replay_ms {}", median(&self.replay_ms))?;
        writeln!(f, "rewards_200_frames_ms {}", median(&self.rewards_ms))?;
        write!(f, "consolidation_forgetting_refresh_200_frames_ms {}", median(&self.consolidation_ms))
    }
}

/// A segment of 200 smooth random frames: 100 places 5 m apart, visited twice.
fn segment(index: usize, rng: &mut ChaCha8Rng) -> Segment {
    let shape = FrameShape::default();
    let frames = (0..200)
        .map(|i| {
            let phase = rng.random_range(0.0..6.3f32);
            let data = (0..shape.len())
                .map(|k| {
                    let (x, y) = ((k % shape.width) as f32, ((k / shape.width) % shape.height) as f32);
                    (0.5 + 0.3 * (x * 0.2 + phase + (i / 2) as f32).sin() * (y * 0.1).cos() + 0.1 * rng.random::<f32>())
                        .clamp(0.0, 1.0)
                })
                .collect();
            Frame {
                meta: FrameMeta {
                    id: FrameId(i as u32),
                    domain: "bench".into(),
                    trajectory: format!("t{index}"),
                    visit: (i % 2) as u32,
                    index: (i / 2) as u32,
                    position: [1000.0 * index as f64 + 5.0 * (i / 2) as f64, 0.0, 0.0],
                    yaw: 0.0,
                    timestamp: 0.0,
                },
                shape,
                data,
            }
        })
        .collect();
    Segment {
        index,
        index_in_trajectory: 0,
        domain: "bench".into(),
        trajectory: format!("t{index}"),
        frames,
        positive_radius_m: 3.0,
        negative_radius_m: 10.0,
    }
}

fn phase(ctx: &TrainCtx, name: &str) -> f64 {
    ctx.phases().iter().filter(|(p, _)| p == name).map(|(_, d)| d.as_secs_f64() * 1e3).sum()
}

/// Fills the static memory past K_max, then measures `epochs` training epochs and `ends`
/// segment ends on the current rayon pool.
pub fn run(epochs: usize, ends: usize) -> crate::error::Result<BioslamBench> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut l = Bioslam::build(BioslamParams::default(), &BuildCtx { seed: 0, shape: FrameShape::default() })?;
    let first = segment(0, &mut rng);
    l.train_epoch(&first, &mut TrainCtx::new(0, 0, 1, 1, 3.0, 10.0))?;
    // 5 consolidations of 16 clusters: the memory holds K_max = 64 and forgets from now on.
    for s in 0..5 {
        l.end_segment(&segment(s, &mut rng), &mut TrainCtx::new(0, s, 1, 0, 3.0, 10.0))?;
    }
    let seg = segment(5, &mut rng);
    let (mut step_ms, mut replay_ms) = (Vec::new(), Vec::new());
    for e in 0..epochs {
        let mut ctx = TrainCtx::new(0, 5, 2 + e as u64, 1 + e as u32, 3.0, 10.0);
        l.train_epoch(&seg, &mut ctx)?;
        let steps = seg.frames.len().div_ceil(30) as f64;
        step_ms.push((phase(&ctx, "replay") + phase(&ctx, "optimization")) / steps);
        replay_ms.push(phase(&ctx, "replay") / steps);
    }
    let (mut rewards_ms, mut consolidation_ms) = (Vec::new(), Vec::new());
    for k in 0..ends {
        let mut ctx = TrainCtx::new(0, 6 + k, 100, 0, 3.0, 10.0);
        l.end_segment(&segment(6 + k, &mut rng), &mut ctx)?;
        rewards_ms.push(phase(&ctx, "rewards"));
        consolidation_ms.push(phase(&ctx, "consolidation"));
    }
    let m = l.memory().expect("bioslam reports memory");
    Ok(BioslamBench {
        threads: rayon::current_num_threads(),
        step_ms,
        replay_ms,
        rewards_ms,
        consolidation_ms,
        clusters: m.clusters,
        traces: m.static_traces,
    })
}
