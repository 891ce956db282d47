//! `bench bench-train`: time training steps and inference of the GPL network on a fixed
//! synthetic batch, with the same shapes as the PyTorch reference
//! (`benches/reference/gpl_reference.py`): batch of `batch` frames 3×64×64 forming
//! `batch / 2` positive pairs (rows 2i, 2i+1), every other row a negative.
use crate::data::FrameShape;
use crate::gpl::{Gpl, GplConfig};
use crate::nn::graph::Tuple;
use crate::nn::optim::{Adam, AdamConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Timings of one benchmark run.
#[derive(Debug, Clone)]
pub struct TrainBench {
    pub network: String,
    pub batch: usize,
    pub threads: usize,
    pub step_ms: Vec<f64>,
    pub infer_200_ms: Vec<f64>,
    pub parameters: usize,
}

/// "median M (min m, n <unit>)" of a list of timings.
pub(crate) fn stats(v: &[f64], unit: &str) -> String {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    format!("median {:.1} (min {:.1}, {} {unit})", s[s.len() / 2], s[0], s.len())
}

impl std::fmt::Display for TrainBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "network {} ({} parameters), batch {}, {} threads",
            self.network, self.parameters, self.batch, self.threads
        )?;
        writeln!(f, "train_step_ms {}", stats(&self.step_ms, "steps"))?;
        write!(f, "infer_200_ms {}", stats(&self.infer_200_ms, "runs"))
    }
}

/// The in-batch tuples of the benchmark batch.
pub fn bench_tuples(batch: usize) -> Vec<Tuple> {
    (0..batch)
        .map(|i| Tuple {
            anchor: i,
            positives: vec![i ^ 1],
            negatives: (0..batch).filter(|&j| j / 2 != i / 2).collect(),
        })
        .collect()
}

/// Runs `steps` training steps (after 2 warm-up steps) and `infer_runs` inferences of 200
/// frames on the current rayon pool.
pub fn run(spherical: bool, batch: usize, steps: usize, infer_runs: usize) -> TrainBench {
    let shape = FrameShape::default();
    let cfg = GplConfig { spherical, ..GplConfig::default() };
    let mut net = Gpl::new(&cfg, shape, 0).expect("default network");
    let mut adam = Adam::new(AdamConfig::default(), &net.store);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let frames: Vec<Vec<f32>> = (0..200).map(|_| (0..shape.len()).map(|_| rng.random::<f32>()).collect()).collect();
    let batch_frames = crate::gpl::train::Batch { inputs: frames[..batch].to_vec(), tuples: bench_tuples(batch) };
    let mut step_ms = Vec::new();
    for i in 0..steps + 2 {
        let t = Instant::now();
        crate::gpl::train::triplet_step(&mut net, &mut adam, &batch_frames, 0.5, false);
        if i >= 2 {
            step_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let refs: Vec<&[f32]> = frames.iter().map(|v| v.as_slice()).collect();
    let mut infer = Vec::new();
    for _ in 0..infer_runs {
        let t = Instant::now();
        std::hint::black_box(net.descriptors(&refs));
        infer.push(t.elapsed().as_secs_f64() * 1e3);
    }
    TrainBench {
        network: if spherical { "gpl (E + spherical conv + NetVLAD)".into() } else { "E + NetVLAD".into() },
        batch,
        threads: rayon::current_num_threads(),
        step_ms,
        infer_200_ms: infer,
        parameters: net.store.numel(),
    }
}
