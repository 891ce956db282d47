//! Seeded k-means (k-means++ initialization, Lloyd iterations) on f32 rows. Used for the
//! NetVLAD centroids, BioSLAM's memory consolidation and the vocabularies of the baselines.
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Points per block of the assignment's matrix products.
const BLOCK: usize = 64;

/// Result of [`kmeans`]: K×D centroids (row-major) and the cluster of every point.
#[derive(Debug, Clone, PartialEq)]
pub struct KMeans {
    pub k: usize,
    pub dim: usize,
    pub centroids: Vec<f32>,
    pub labels: Vec<usize>,
    /// Sum of squared distances of the points to their centroids.
    pub inertia: f64,
}

use crate::kernels::sq_dist as dist2;

/// k-means of the `points.len() / dim` rows of `points` into `k` clusters (k is lowered to
/// the number of points). Deterministic for a given generator state. Empty clusters are
/// re-seeded with the point farthest from its centroid.
pub fn kmeans(points: &[f32], dim: usize, k: usize, iterations: usize, rng: &mut ChaCha8Rng) -> KMeans {
    let n = points.len() / dim;
    let k = k.min(n).max(1);
    let row = |i: usize| &points[i * dim..(i + 1) * dim];
    if n == 0 {
        return KMeans { k, dim, centroids: vec![0.0; k * dim], labels: vec![], inertia: 0.0 };
    }
    // k-means++ seeding.
    let mut centroids: Vec<f32> = row(rng.random_range(0..n)).to_vec();
    let mut d2: Vec<f32> = (0..n).map(|i| dist2(row(i), &centroids[..dim])).collect();
    while centroids.len() < k * dim {
        let total: f64 = d2.iter().map(|&v| v as f64).sum();
        let pick = if total <= 0.0 {
            rng.random_range(0..n)
        } else {
            let mut r = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, &v) in d2.iter().enumerate() {
                r -= v as f64;
                if r <= 0.0 {
                    pick = i;
                    break;
                }
            }
            pick
        };
        let c = row(pick).to_vec();
        d2.par_iter_mut().enumerate().for_each(|(i, d)| *d = d.min(dist2(row(i), &c)));
        centroids.extend_from_slice(&c);
    }
    let mut labels = vec![0usize; n];
    // ‖x‖² of every point, for the matrix-product form of the assignment step.
    let norms: Vec<f32> = (0..n).into_par_iter().map(|i| row(i).iter().map(|v| v * v).sum()).collect();
    let mut dots = vec![0.0f32; n * k];
    for _ in 0..iterations.max(1) {
        // Assignment: argmin_c ‖x‖² − 2 x·c + ‖c‖², the dot products as matrix products over
        // fixed blocks of points (parallel, and the same sums whatever the thread count).
        dots.par_chunks_mut(BLOCK * k).enumerate().for_each(|(b, d)| {
            let rows = d.len() / k;
            let pts = &points[b * BLOCK * dim..(b * BLOCK + rows) * dim];
            crate::kernels::gemm(d, rows, k, dim, pts, false, &centroids, true, false);
        });
        let cn: Vec<f32> = centroids.chunks(dim).map(|c| c.iter().map(|v| v * v).sum()).collect();
        let (next, mut far): (Vec<usize>, Vec<f32>) = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut best = (0usize, f32::INFINITY);
                for (c, &cc) in cn.iter().enumerate() {
                    let d = norms[i] - 2.0 * dots[i * k + c] + cc;
                    if d < best.1 {
                        best = (c, d);
                    }
                }
                best
            })
            .unzip();
        let mut changed = next != labels;
        labels = next;
        let mut counts = vec![0usize; k];
        labels.iter().for_each(|&l| counts[l] += 1);
        // Per cluster, its members summed in point order (parallel over clusters).
        let mut sums = vec![0.0f64; k * dim];
        sums.par_chunks_mut(dim).enumerate().for_each(|(c, s)| {
            for (i, _) in labels.iter().enumerate().filter(|(_, &l)| l == c) {
                for (s, v) in s.iter_mut().zip(row(i)) {
                    *s += *v as f64;
                }
            }
        });
        for c in 0..k {
            if counts[c] == 0 {
                // Re-seed with the point farthest from its centroid (distances of this
                // iteration's assignment; the last one on ties), which then leaves the race.
                let pick = (0..n).max_by(|&a, &b| far[a].total_cmp(&far[b])).unwrap_or(0);
                far[pick] = f32::NEG_INFINITY;
                centroids[c * dim..(c + 1) * dim].copy_from_slice(row(pick));
                labels[pick] = c;
                changed = true;
            } else {
                for (dst, s) in centroids[c * dim..(c + 1) * dim].iter_mut().zip(&sums[c * dim..(c + 1) * dim]) {
                    *dst = (*s / counts[c] as f64) as f32;
                }
            }
        }
        if !changed {
            break;
        }
    }
    let per_point: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| dist2(row(i), &centroids[labels[i] * dim..(labels[i] + 1) * dim]) as f64)
        .collect();
    let inertia = per_point.iter().sum();
    KMeans { k, dim, centroids, labels, inertia }
}

impl KMeans {
    /// Exactly `k` centroids (row-major): when there were fewer points than clusters, the
    /// first centroid is repeated (NetVLAD and VLAD vocabularies need a fixed size).
    pub fn centroids_padded_to(self, k: usize) -> Vec<f32> {
        let mut cents = self.centroids;
        while cents.len() < k * self.dim {
            let extra = cents[..self.dim].to_vec();
            cents.extend_from_slice(&extra);
        }
        cents
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn finds_separated_clusters() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let centers = [[0.0f32, 0.0], [10.0, 0.0], [0.0, 10.0]];
        let mut pts = Vec::new();
        for i in 0..90 {
            let c = centers[i % 3];
            pts.push(c[0] + rng.random_range(-0.5..0.5));
            pts.push(c[1] + rng.random_range(-0.5..0.5));
        }
        let km = kmeans(&pts, 2, 3, 50, &mut ChaCha8Rng::seed_from_u64(1));
        // Points of the same true cluster share a label, different true clusters differ.
        for i in 0..90 {
            assert_eq!(km.labels[i], km.labels[i % 3], "point {i}");
        }
        assert_ne!(km.labels[0], km.labels[1]);
        assert_ne!(km.labels[1], km.labels[2]);
        assert_ne!(km.labels[0], km.labels[2]);
        assert!(km.inertia < 90.0 * 0.5, "inertia {}", km.inertia);
        // Deterministic.
        assert_eq!(km, kmeans(&pts, 2, 3, 50, &mut ChaCha8Rng::seed_from_u64(1)));
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        // 300 points of 97 dims: several assignment blocks, uneven last block.
        let pts: Vec<f32> = (0..300 * 97).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| kmeans(&pts, 97, 7, 20, &mut ChaCha8Rng::seed_from_u64(2)))
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
        assert_eq!(one.centroids.len(), 7 * 97);
    }
}
