//! The retrieval benchmark behind `bench bench-retrieval` (throughput and peak memory).
use crate::error::{Error, Result};
use crate::learner::Descriptors;
use crate::retrieval::top_k_inner_product;
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// Random L2-normalized rows (deterministic for `seed`).
pub fn random_unit_rows(rows: usize, dim: usize, seed: u64) -> Descriptors {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut d = Descriptors::zeros(rows, dim);
    d.data.iter_mut().for_each(|v| *v = rng.random_range(-1.0f32..1.0));
    d.normalize_rows();
    d
}

/// Measured figures of one search.
#[derive(Debug, Clone)]
pub struct BenchResult {
    pub queries: usize,
    pub refs: usize,
    pub dim: usize,
    pub k: usize,
    pub seconds: f64,
    pub peak_rss_bytes: Option<u64>,
}

impl std::fmt::Display for BenchResult {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let flops = 2.0 * self.queries as f64 * self.refs as f64 * self.dim as f64;
        write!(
            f,
            "exact top-{} over {} queries x {} references x {} dims on {} threads: {:.2} s, {:.0} queries/s, {:.1} GFLOP/s, process peak RSS {}",
            self.k,
            self.queries,
            self.refs,
            self.dim,
            rayon::current_num_threads(),
            self.seconds,
            self.queries as f64 / self.seconds,
            flops / self.seconds / 1e9,
            self.peak_rss_bytes.map(|b| format!("{:.0} MiB", b as f64 / (1024.0 * 1024.0))).unwrap_or_else(|| "unknown".into())
        )
    }
}

/// Builds random descriptors and times one exact search.
pub fn run(queries: usize, refs: usize, dim: usize, k: usize) -> Result<BenchResult> {
    if queries == 0 || refs == 0 || dim == 0 || k == 0 {
        return Err(Error::Invalid("queries, refs, dim and k must all be ≥ 1".into()));
    }
    let q = random_unit_rows(queries, dim, 1);
    let r = random_unit_rows(refs, dim, 2);
    let t = Instant::now();
    let top = top_k_inner_product(&q, &r, k)?;
    let seconds = t.elapsed().as_secs_f64();
    std::hint::black_box(&top);
    Ok(BenchResult { queries, refs, dim, k, seconds, peak_rss_bytes: crate::resources::peak_rss_bytes() })
}
