//! Place-recognition and continual-learning metrics: pure functions, formulas cited.
//!
//! Conventions. `R[i][j]` is the weighted recall on domain j after training on domains
//! 0..=i of the stream (T domains). Continual-learning metrics differ between libraries;
//! ours are, with their sources:
//! - ACC = (1/T) Σ_j R[T−1][j]   (Lopez-Paz & Ranzato 2017, GEM, "average accuracy").
//! - BWT = 1/(T−1) Σ_{j<T−1} (R[T−1][j] − R[j][j])   (GEM, backward transfer).
//! - FWT = 1/(T−1) Σ_{j>0} (R[j−1][j] − b_j), b_j the untrained model on j   (GEM).
//! - Forgetting = 1/(T−1) Σ_{j<T−1} (max_{l∈[j, T−2]} R[l][j] − R[T−1][j])
//!   (Chaudhry et al. 2018, RWalk, forgetting measure at the last task).
//! - Learning accuracy LA = (1/T) Σ_j R[j][j]   (Riemer et al. 2019, MER).
//! - AUC: trapezoidal area under a per-epoch curve divided by its epoch span, so it is the
//!   curve's time-average and stays in [0,1] for WR curves.
//!
//! A metric whose inputs are not all defined (a cell of R missing) is `None`, never a guess.

/// Weights of weighted recall over r@1..r@6 (paper §VI-C): 0.5 for k = 1, 0.1 otherwise.
pub const WR_WEIGHTS: [f64; 6] = [0.5, 0.1, 0.1, 0.1, 0.1, 0.1];

/// recall@k for k = 1..=k_max: the fraction of queries that have at least one positive
/// whose top k retrieved references contain a positive.
///
/// `ranked[q]` lists reference indices best first (possibly fewer than k_max, when there
/// are fewer references); `positives[q]` lists the positives of query q (any order).
/// Queries without positives are left out. Returns None when no query has a positive.
pub fn recall_at_k(ranked: &[Vec<u32>], positives: &[Vec<u32>], k_max: usize) -> Option<Vec<f64>> {
    assert_eq!(ranked.len(), positives.len(), "one ranking and one positive list per query");
    let mut hits = vec![0usize; k_max];
    let mut counted = 0usize;
    for (r, p) in ranked.iter().zip(positives) {
        if p.is_empty() {
            continue;
        }
        counted += 1;
        if let Some(first) = r.iter().take(k_max).position(|i| p.contains(i)) {
            // A hit at rank `first` counts for every k > first.
            for h in hits.iter_mut().skip(first) {
                *h += 1;
            }
        }
    }
    (counted > 0).then(|| hits.iter().map(|&h| h as f64 / counted as f64).collect())
}

/// Number of queries with at least one positive (the denominator of recall@k).
pub fn queries_with_positives(positives: &[Vec<u32>]) -> usize {
    positives.iter().filter(|p| !p.is_empty()).count()
}

/// Weighted recall WR = 0.5·r@1 + 0.1·(r@2 + … + r@6) (paper §VI-C). Needs k ≥ 6.
pub fn weighted_recall(recall: &[f64]) -> f64 {
    assert!(recall.len() >= 6, "weighted recall needs recall@1..6, got {} values", recall.len());
    WR_WEIGHTS.iter().zip(recall).map(|(w, r)| w * r).sum()
}

/// The trajectory-level R matrix from its cells `(after_segment, after_trajectory,
/// trajectory, wr)` (one cell's rows of `trajectory_r.csv`): trajectories in stream order
/// (first seen as `after_trajectory`); row i holds, after the last segment of trajectory
/// i, the WR of every trajectory streamed so far (column j ≤ i).
pub fn trajectory_matrix<'a>(cells: &[(i64, &'a str, &'a str, f64)]) -> (Vec<&'a str>, RMatrix) {
    let mut order: Vec<&str> = Vec::new();
    for c in cells {
        if !order.contains(&c.1) {
            order.push(c.1);
        }
    }
    let mut m = RMatrix::new(order.len());
    for (i, t) in order.iter().enumerate() {
        // The state after the trajectory's last segment.
        let Some(last) = cells.iter().filter(|c| c.1 == *t).map(|c| c.0).max() else { continue };
        for c in cells.iter().filter(|c| c.0 == last) {
            if let Some(j) = order.iter().position(|o| *o == c.2) {
                if j <= i {
                    m.set(i, j, c.3);
                }
            }
        }
    }
    (order, m)
}

/// The T×T matrix R[i][j]: WR on domain j after training on domains 0..=i.
#[derive(Debug, Clone, PartialEq)]
pub struct RMatrix {
    t: usize,
    cells: Vec<Option<f64>>,
}

impl RMatrix {
    /// An empty T×T matrix.
    pub fn new(t: usize) -> Self {
        RMatrix { t, cells: vec![None; t * t] }
    }

    /// Builds from full rows (every cell defined).
    pub fn from_rows(rows: &[Vec<f64>]) -> Self {
        let t = rows.len();
        let mut m = RMatrix::new(t);
        for (i, row) in rows.iter().enumerate() {
            assert_eq!(row.len(), t, "R must be square");
            for (j, &v) in row.iter().enumerate() {
                m.set(i, j, v);
            }
        }
        m
    }

    /// Number of domains T.
    pub fn size(&self) -> usize {
        self.t
    }

    /// Sets R[i][j].
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.cells[i * self.t + j] = Some(v);
    }

    /// R[i][j], if measured.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        self.cells[i * self.t + j]
    }

    /// ACC = mean_j R[T−1][j].
    pub fn acc(&self) -> Option<f64> {
        let t = self.t;
        mean((0..t).map(|j| self.get(t.checked_sub(1)?, j)))
    }

    /// BWT = mean_{j<T−1} (R[T−1][j] − R[j][j]); None for T < 2.
    pub fn bwt(&self) -> Option<f64> {
        let last = self.t.checked_sub(1)?;
        mean((0..last).map(|j| Some(self.get(last, j)? - self.get(j, j)?)))
    }

    /// FWT = mean_{j>0} (R[j−1][j] − b_j), `baseline[j]` = b_j; None for T < 2.
    pub fn fwt(&self, baseline: &[f64]) -> Option<f64> {
        assert_eq!(baseline.len(), self.t, "one baseline value per domain");
        mean((1..self.t).map(|j| Some(self.get(j - 1, j)? - baseline[j])))
    }

    /// Forgetting = mean_{j<T−1} (max_{l∈[j,T−2]} R[l][j] − R[T−1][j]); None for T < 2.
    pub fn forgetting(&self) -> Option<f64> {
        let last = self.t.checked_sub(1)?;
        mean((0..last).map(|j| {
            let best = (j..last)
                .map(|l| self.get(l, j))
                .collect::<Option<Vec<f64>>>()?
                .into_iter()
                .fold(f64::NEG_INFINITY, f64::max);
            Some(best - self.get(last, j)?)
        }))
    }

    /// Learning accuracy LA = mean_j R[j][j].
    pub fn learning_accuracy(&self) -> Option<f64> {
        mean((0..self.t).map(|j| self.get(j, j)))
    }
}

/// Mean of values that must all be defined; None if any is missing or there are none.
fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values.collect::<Option<Vec<f64>>>()?;
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Time-average of a curve: trapezoidal area over `x` divided by the span x_last − x_first.
/// None for fewer than two points or a zero span. `x` must be increasing.
pub fn normalized_auc(x: &[f64], y: &[f64]) -> Option<f64> {
    assert_eq!(x.len(), y.len(), "x and y must have the same length");
    if x.len() < 2 {
        return None;
    }
    let span = x[x.len() - 1] - x[0];
    if span <= 0.0 {
        return None;
    }
    let area: f64 = x.windows(2).zip(y.windows(2)).map(|(xs, ys)| (xs[1] - xs[0]) * (ys[0] + ys[1]) / 2.0).sum();
    Some(area / span)
}

/// Mean and sample standard deviation (n − 1; None below two values).
pub fn mean_std(v: &[f64]) -> (f64, Option<f64>) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (mean, None);
    }
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
    (mean, Some(var.sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recall_by_hand() {
        // q0: first positive at rank 2 (index 1) → counts for k ≥ 2.
        // q1: positive at rank 1 → counts for every k.
        // q2: no positive in the top 3 → never.
        // q3: no positives at all → left out. Denominator 3.
        let ranked = vec![vec![5, 7, 1], vec![2, 0, 3], vec![4, 6, 8], vec![1, 2, 3]];
        let positives = vec![vec![7], vec![2, 9], vec![0], vec![]];
        let r = recall_at_k(&ranked, &positives, 3).unwrap();
        assert_eq!(r, vec![1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0]);
    }

    #[test]
    fn recall_none_without_positives() {
        assert_eq!(recall_at_k(&[vec![0]], &[vec![]], 1), None);
    }

    #[test]
    fn weighted_recall_by_hand() {
        // 0.5·0.4 + 0.1·(0.5 + 0.6 + 0.7 + 0.8 + 0.9) = 0.2 + 0.35 = 0.55; r@7 is ignored.
        let wr = weighted_recall(&[0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]);
        assert!((wr - 0.55).abs() < 1e-12, "{wr}");
    }

    fn example() -> RMatrix {
        // Rows: after domain i; columns: evaluated on domain j.
        RMatrix::from_rows(&[vec![0.8, 0.2, 0.1], vec![0.6, 0.7, 0.3], vec![0.5, 0.4, 0.9]])
    }

    #[test]
    fn continual_metrics_by_hand() {
        let r = example();
        // ACC = (0.5 + 0.4 + 0.9) / 3 = 0.6
        assert!((r.acc().unwrap() - 0.6).abs() < 1e-12);
        // BWT = ((0.5 − 0.8) + (0.4 − 0.7)) / 2 = −0.3
        assert!((r.bwt().unwrap() + 0.3).abs() < 1e-12);
        // FWT with b = [0.1, 0.1, 0.2]: ((0.2 − 0.1) + (0.3 − 0.2)) / 2 = 0.1
        assert!((r.fwt(&[0.1, 0.1, 0.2]).unwrap() - 0.1).abs() < 1e-12);
        // Forgetting: j=0: max(0.8, 0.6) − 0.5 = 0.3; j=1: max(0.7) − 0.4 = 0.3 → 0.3
        assert!((r.forgetting().unwrap() - 0.3).abs() < 1e-12);
        // LA = (0.8 + 0.7 + 0.9) / 3 = 0.8
        assert!((r.learning_accuracy().unwrap() - 0.8).abs() < 1e-12);
    }

    #[test]
    fn forgetting_uses_the_best_earlier_value_not_the_first() {
        // j=0 peaks after domain 1 (0.9), ends at 0.6 → 0.3; BWT only sees 0.6 − 0.5 = +0.1.
        let r = RMatrix::from_rows(&[vec![0.5, 0.0, 0.0], vec![0.9, 0.5, 0.0], vec![0.6, 0.5, 0.5]]);
        assert!((r.forgetting().unwrap() - (0.3 + 0.0) / 2.0).abs() < 1e-12);
        assert!((r.bwt().unwrap() - (0.1 + 0.0) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn missing_cells_give_none() {
        let mut r = RMatrix::new(2);
        r.set(0, 0, 0.5);
        r.set(1, 0, 0.4);
        assert_eq!(r.acc(), None);
        assert!((r.bwt().unwrap() + 0.1).abs() < 1e-12);
        assert_eq!(r.fwt(&[0.0, 0.0]), None);
        let single = RMatrix::from_rows(&[vec![0.7]]);
        assert_eq!(single.bwt(), None);
        assert_eq!(single.acc(), Some(0.7));
    }

    #[test]
    fn auc_by_hand() {
        // Trapezoids over x = 0, 1, 3: (0 + 1)/2·1 + (1 + 1)/2·2 = 2.5; span 3 → 5/6.
        let a = normalized_auc(&[0.0, 1.0, 3.0], &[0.0, 1.0, 1.0]).unwrap();
        assert!((a - 2.5 / 3.0).abs() < 1e-12);
        assert_eq!(normalized_auc(&[1.0], &[0.3]), None);
    }
}
