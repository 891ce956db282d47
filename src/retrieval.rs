//! Exact top-k retrieval.
//!
//! Inner product over L2-normalized rows by blocked matrix products (faer), chunked over
//! queries and references so memory stays bounded (≈ `QUERY_BLOCK × REF_BLOCK` floats per
//! worker) for 100k × 100k searches. A method with its own pairwise scorer goes through
//! [`top_k_pairwise`] instead. Order: score descending, ties broken by the lower reference
//! index, so results do not depend on the number of threads.
use crate::error::{Error, Result};
use crate::learner::Descriptors;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Queries per block (one rayon task each).
pub const QUERY_BLOCK: usize = 256;
/// References per block of one matrix product.
pub const REF_BLOCK: usize = 4096;

/// The top k references of every query: indices and scores, best first.
#[derive(Debug, Clone, PartialEq)]
pub struct TopK {
    /// k actually kept: min(k, number of references).
    pub k: usize,
    /// `queries × k` reference indices, row-major.
    pub indices: Vec<u32>,
    /// `queries × k` scores, row-major.
    pub scores: Vec<f32>,
}

impl TopK {
    /// Number of queries.
    pub fn queries(&self) -> usize {
        self.indices.len().checked_div(self.k).unwrap_or(0)
    }

    /// Ranked reference indices of query `q`.
    pub fn ranking(&self, q: usize) -> &[u32] {
        &self.indices[q * self.k..(q + 1) * self.k]
    }

    /// Ranked scores of query `q`.
    pub fn ranked_scores(&self, q: usize) -> &[f32] {
        &self.scores[q * self.k..(q + 1) * self.k]
    }

    /// Rankings as owned vectors (the input of `metrics::recall_at_k`).
    pub fn rankings(&self, queries: usize) -> Vec<Vec<u32>> {
        if self.k == 0 {
            return vec![Vec::new(); queries];
        }
        (0..queries).map(|q| self.ranking(q).to_vec()).collect()
    }
}

/// A fixed-size list of the best (score, index) pairs seen so far, best first.
struct Best {
    k: usize,
    items: Vec<(f32, u32)>,
}

impl Best {
    fn new(k: usize) -> Self {
        Best { k, items: Vec::with_capacity(k + 1) }
    }

    /// Offers a candidate; candidates must arrive in increasing index order, so an equal
    /// score never displaces an earlier (lower) index.
    #[inline]
    fn offer(&mut self, score: f32, index: u32) {
        if self.k == 0 {
            return;
        }
        let score = if score.is_nan() { f32::NEG_INFINITY } else { score };
        if self.items.len() == self.k && score <= self.items[self.k - 1].0 {
            return;
        }
        let pos = self.items.partition_point(|&(s, _)| s >= score);
        self.items.insert(pos, (score, index));
        self.items.truncate(self.k);
    }
}

fn check_dims(queries: &Descriptors, refs: &Descriptors) -> Result<()> {
    if queries.dim != refs.dim {
        return Err(Error::Invalid(format!(
            "query descriptors have dimension {}, references {}",
            queries.dim, refs.dim
        )));
    }
    Ok(())
}

fn collect(k: usize, per_query: Vec<Best>) -> TopK {
    let mut indices = Vec::with_capacity(per_query.len() * k);
    let mut scores = Vec::with_capacity(per_query.len() * k);
    for b in per_query {
        debug_assert_eq!(b.items.len(), k);
        for (s, i) in b.items {
            scores.push(s);
            indices.push(i);
        }
    }
    TopK { k, indices, scores }
}

/// Exact top-k by inner product (cosine for L2-normalized rows).
pub fn top_k_inner_product(queries: &Descriptors, refs: &Descriptors, k: usize) -> Result<TopK> {
    check_dims(queries, refs)?;
    let k = k.min(refs.rows);
    let d = queries.dim;
    let blocks: Vec<Vec<Best>> = (0..queries.rows.div_ceil(QUERY_BLOCK))
        .into_par_iter()
        .map(|b| {
            let q0 = b * QUERY_BLOCK;
            let nq = QUERY_BLOCK.min(queries.rows - q0);
            let qmat = MatRef::from_row_major_slice(&queries.data[q0 * d..(q0 + nq) * d], nq, d);
            let mut best: Vec<Best> = (0..nq).map(|_| Best::new(k)).collect();
            let mut sim = vec![0.0f32; nq * REF_BLOCK.min(refs.rows.max(1))];
            for r0 in (0..refs.rows).step_by(REF_BLOCK) {
                let nr = REF_BLOCK.min(refs.rows - r0);
                let rmat = MatRef::from_row_major_slice(&refs.data[r0 * d..(r0 + nr) * d], nr, d);
                let out = MatMut::from_row_major_slice_mut(&mut sim[..nq * nr], nq, nr);
                matmul(out, Accum::Replace, qmat, rmat.transpose(), 1.0f32, Par::Seq);
                for (qi, bq) in best.iter_mut().enumerate() {
                    for (ri, &s) in sim[qi * nr..(qi + 1) * nr].iter().enumerate() {
                        bq.offer(s, (r0 + ri) as u32);
                    }
                }
            }
            best
        })
        .collect();
    Ok(collect(k, blocks.into_iter().flatten().collect()))
}

/// Exact top-k under a pairwise score function (higher = more similar).
pub fn top_k_pairwise(
    queries: &Descriptors,
    refs: &Descriptors,
    k: usize,
    score: &(dyn Fn(&[f32], &[f32]) -> f32 + Sync),
) -> Result<TopK> {
    check_dims(queries, refs)?;
    let k = k.min(refs.rows);
    let best: Vec<Best> = (0..queries.rows)
        .into_par_iter()
        .map(|q| {
            let mut b = Best::new(k);
            for r in 0..refs.rows {
                b.offer(score(queries.row(q), refs.row(r)), r as u32);
            }
            b
        })
        .collect();
    Ok(collect(k, best))
}

/// Top-k by a prefilter then a re-ranking (Scan Context's ring-key search): the first
/// `key_dim` values of every row are a key; the `candidates` references whose keys are
/// nearest to the query's in Euclidean distance (the kd-tree search of the original, done
/// exactly here) are re-scored with `score` and ranked first, best first; the remaining
/// references follow in key-distance order. `candidates = 0` (or ≥ the number of
/// references) re-scores every reference, which is exactly [`top_k_pairwise`]. The scores
/// of the references after the shortlist are not theirs: they are placed below the last
/// re-scored one (floor − 1 − position), so that scores stay descending.
pub fn top_k_rerank(
    queries: &Descriptors,
    refs: &Descriptors,
    k: usize,
    key_dim: usize,
    candidates: usize,
    score: &(dyn Fn(&[f32], &[f32]) -> f32 + Sync),
) -> Result<TopK> {
    check_dims(queries, refs)?;
    if key_dim == 0 || key_dim > queries.dim {
        return Err(Error::Invalid(format!("re-ranking key of {key_dim} values in {}-dim descriptors", queries.dim)));
    }
    if candidates == 0 || candidates >= refs.rows {
        return top_k_pairwise(queries, refs, k, score);
    }
    let k = k.min(refs.rows);
    // ‖q − r‖² = ‖q‖² − (2 q·r − ‖r‖²): the nearest keys are the largest inner products of
    // [q, 1] with [2r, −‖r‖²].
    let augment = |d: &Descriptors, reference: bool| {
        let mut out = Descriptors::zeros(d.rows, key_dim + 1);
        for i in 0..d.rows {
            let key = &d.row(i)[..key_dim];
            let row = out.row_mut(i);
            if reference {
                row[..key_dim].iter_mut().zip(key).for_each(|(o, &v)| *o = 2.0 * v);
                row[key_dim] = -key.iter().map(|v| v * v).sum::<f32>();
            } else {
                row[..key_dim].copy_from_slice(key);
                row[key_dim] = 1.0;
            }
        }
        out
    };
    let depth = k.max(candidates);
    let pre = top_k_inner_product(&augment(queries, false), &augment(refs, true), depth)?;
    let best: Vec<Best> = (0..queries.rows)
        .into_par_iter()
        .map(|q| {
            let order = pre.ranking(q);
            let shortlist = &order[..candidates];
            let mut rescored: Vec<(f32, u32)> = shortlist
                .iter()
                .map(|&r| {
                    let s = score(queries.row(q), refs.row(r as usize));
                    (if s.is_nan() { f32::NEG_INFINITY } else { s }, r)
                })
                .collect();
            rescored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            // The rest keep their key order; their scores are placed below every re-scored one.
            let floor = rescored.last().map_or(0.0, |x| x.0);
            let rest = order[candidates..].iter().enumerate().map(|(i, &r)| (floor - 1.0 - i as f32, r));
            let mut b = Best::new(k);
            b.items = rescored.into_iter().chain(rest).take(k).collect();
            b
        })
        .collect();
    Ok(collect(k, best))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_example_with_ties() {
        // Query (1, 0); references: (0,1) → 0, (1,0) → 1, (0.6,0.8) → 0.6, (1,0) → 1 again.
        // Ranking: index 1 then 3 (tie, lower index first), then 2, then 0.
        let q = Descriptors::from_vec(1, 2, vec![1.0, 0.0]).unwrap();
        let r = Descriptors::from_vec(4, 2, vec![0.0, 1.0, 1.0, 0.0, 0.6, 0.8, 1.0, 0.0]).unwrap();
        let t = top_k_inner_product(&q, &r, 3).unwrap();
        assert_eq!(t.ranking(0), &[1, 3, 2]);
        assert_eq!(t.ranked_scores(0), &[1.0, 1.0, 0.6]);
        let p = top_k_pairwise(&q, &r, 10, &|a, b| a.iter().zip(b).map(|(x, y)| x * y).sum()).unwrap();
        assert_eq!(p.k, 4);
        assert_eq!(p.ranking(0), &[1, 3, 2, 0]);
    }

    #[test]
    fn dimension_mismatch_is_an_error() {
        let q = Descriptors::zeros(1, 2);
        let r = Descriptors::zeros(1, 3);
        assert!(top_k_inner_product(&q, &r, 1).is_err());
    }

    #[test]
    fn rerank_hand_example() {
        // Rows: [key, payload]. Query key 0, payload 5. Reference keys 0.1, 3, 0.2, 9, 0.3:
        // key order 0, 2, 4, 1, 3. Score −|payload difference|: payloads 1, 5, 4.5, 5, 4.
        let q = Descriptors::from_vec(1, 2, vec![0.0, 5.0]).unwrap();
        let r = Descriptors::from_vec(5, 2, vec![0.1, 1.0, 3.0, 5.0, 0.2, 4.5, 9.0, 5.0, 0.3, 4.0]).unwrap();
        let score = |a: &[f32], b: &[f32]| -(a[1] - b[1]).abs();
        // Three candidates (refs 0, 2, 4) re-scored: 2 (−0.5), 4 (−1), 0 (−4); then 1, 3 by key.
        let t = top_k_rerank(&q, &r, 5, 1, 3, &score).unwrap();
        assert_eq!(t.ranking(0), &[2, 4, 0, 1, 3]);
        assert_eq!(&t.ranked_scores(0)[..3], &[-0.5, -1.0, -4.0]);
        assert!(t.ranked_scores(0).windows(2).all(|w| w[0] > w[1]));
        // k below the shortlist keeps the best re-scored ones.
        assert_eq!(top_k_rerank(&q, &r, 2, 1, 3, &score).unwrap().ranking(0), &[2, 4]);
        // No shortlist: every pair is scored, refs 1 and 3 tie at 0 (lower index first).
        let all = top_k_rerank(&q, &r, 5, 1, 0, &score).unwrap();
        assert_eq!(all, top_k_pairwise(&q, &r, 5, &score).unwrap());
        assert_eq!(all.ranking(0), &[1, 3, 2, 4, 0]);
        assert!(top_k_rerank(&q, &r, 5, 3, 2, &score).is_err(), "key longer than the row");
    }
}
