//! What the report's qualitative figures need, recorded by the runner for the untrained
//! model and after each domain (the paper's §VII views):
//!
//! - per query of every domain's test set: top-1 score, whether it is correct, its position
//!   and the confidence (cosine between its descriptor and that of the reference nearest
//!   to it) → `queries.csv` (recorded in `cell::evaluate_all` from the evaluation itself);
//! - a similarity matrix (reference × query cosine) of one sampled trajectory per domain:
//!   the first test trajectory, its reference visit × its first query visit, each evenly
//!   subsampled to at most [`SIMILARITY_MAX`] frames → `similarity/…`;
//! - 2-D PCA of descriptors of every domain (the test references, evenly subsampled to at
//!   most [`PCA_PER_DOMAIN`] per domain), the PCA fitted on all domains together →
//!   `pca.csv`.
//!
//! Frames are described again for these views (a few hundred per domain), so a method
//! whose evaluation was reused (training-free ones) still gets them.
use super::RunCtx;
use crate::data::{FrameId, VisitRole};
use crate::error::{Error, Result};
use crate::evaluation::{cosine, describe_frames, EvalSet};
use crate::learner::Learner;
use serde::{Deserialize, Serialize};

/// Reference × query cosine of one sampled test trajectory (see `views`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimilarityView {
    pub epoch: u64,
    pub after_domain: String,
    pub eval_domain: String,
    pub trajectory: String,
    pub references: Vec<u32>,
    pub queries: Vec<u32>,
    /// Row-major references × queries.
    pub values: Vec<f32>,
}

/// 2-D PCA coordinates of one frame's descriptor (see `views`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PcaRow {
    pub epoch: u64,
    pub after_domain: String,
    pub eval_domain: String,
    pub trajectory: String,
    pub frame: u32,
    pub pc1: f64,
    pub pc2: f64,
}

/// The views recorded at one point of a cell's stream, in recording order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Views {
    pub similarity: Vec<SimilarityView>,
    pub pca: Vec<PcaRow>,
}

/// Most frames per side of a similarity matrix.
pub const SIMILARITY_MAX: usize = 100;
/// Most frames per domain in the PCA.
pub const PCA_PER_DOMAIN: usize = 100;

/// `n` evenly spaced items of `v` (all when shorter), first and order kept.
pub fn subsample<T: Copy>(v: &[T], n: usize) -> Vec<T> {
    if v.len() <= n || n == 0 {
        return if n == 0 { Vec::new() } else { v.to_vec() };
    }
    (0..n).map(|i| v[i * v.len() / n]).collect()
}

/// The similarity matrices and the PCA of all domains after `after` (a domain name, or
/// `none` for the untrained model), at the cell's global `epoch`.
pub fn record(
    ctx: &RunCtx,
    tests: &[std::sync::Arc<EvalSet>],
    learner: &dyn Learner,
    epoch: u64,
    after: &str,
) -> Result<Views> {
    let ds = ctx.dataset.as_ref();
    let mut views = Views::default();
    let mut pca_frames: Vec<(usize, FrameId)> = Vec::new();
    for (j, set) in tests.iter().enumerate() {
        let Some(traj) = set.trajectories.first() else { continue };
        let Some(t) = ds.trajectories().iter().find(|t| &t.name == traj && t.domain == set.domain) else { continue };
        let refs = t.frames_with_role(VisitRole::Reference);
        let queries = t.frames_with_role(VisitRole::Query);
        let first_visit = queries.iter().map(|&q| ds.meta(q).visit).min();
        let queries: Vec<FrameId> = queries.into_iter().filter(|&q| Some(ds.meta(q).visit) == first_visit).collect();
        let (refs, queries) = (subsample(&refs, SIMILARITY_MAX), subsample(&queries, SIMILARITY_MAX));
        if !refs.is_empty() && !queries.is_empty() {
            let dr = describe_frames(learner, ds, &refs)?;
            let dq = describe_frames(learner, ds, &queries)?;
            let mut values = Vec::with_capacity(refs.len() * queries.len());
            for r in 0..refs.len() {
                for q in 0..queries.len() {
                    values.push(cosine(dr.row(r), dq.row(q)));
                }
            }
            views.similarity.push(SimilarityView {
                epoch,
                after_domain: after.to_string(),
                eval_domain: set.domain.clone(),
                trajectory: traj.clone(),
                references: refs.iter().map(|f| f.0).collect(),
                queries: queries.iter().map(|f| f.0).collect(),
                values,
            });
        }
        pca_frames.extend(subsample(&set.references, PCA_PER_DOMAIN).into_iter().map(|f| (j, f)));
    }
    if pca_frames.len() >= 3 {
        let ids: Vec<FrameId> = pca_frames.iter().map(|p| p.1).collect();
        let d = describe_frames(learner, ds, &ids)?;
        let coords = pca_2d(&d.data, d.rows, d.dim).map_err(|m| Error::learner(learner.name(), "describe", m))?;
        for (i, &(j, f)) in pca_frames.iter().enumerate() {
            views.pca.push(PcaRow {
                epoch,
                after_domain: after.to_string(),
                eval_domain: tests[j].domain.clone(),
                trajectory: ds.meta(f).trajectory.clone(),
                frame: f.0,
                pc1: coords[i].0,
                pc2: coords[i].1,
            });
        }
    }
    Ok(views)
}

/// 2-D PCA coordinates of the `n` rows (dimension `dim`) of `x`: the rows are centred and
/// projected on the two leading principal axes, through the eigen-decomposition of the
/// n × n Gram matrix (n is a few hundred, dim up to tens of thousands). The sign of each
/// axis is fixed so that its largest-magnitude coordinate is positive (deterministic).
pub fn pca_2d(x: &[f32], n: usize, dim: usize) -> std::result::Result<Vec<(f64, f64)>, String> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors, SelfAdjointEvdParams};
    use faer::{Mat, Par, Spec};
    if n == 0 {
        return Ok(Vec::new());
    }
    let mut mean = vec![0.0f64; dim];
    for r in 0..n {
        for (m, v) in mean.iter_mut().zip(&x[r * dim..(r + 1) * dim]) {
            *m += *v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let c: Vec<f64> = (0..n * dim).map(|i| x[i] as f64 - mean[i % dim]).collect();
    let gram = Mat::<f64>::from_fn(n, n, |i, j| {
        c[i * dim..(i + 1) * dim].iter().zip(&c[j * dim..(j + 1) * dim]).map(|(a, b)| a * b).sum()
    });
    let params: Spec<SelfAdjointEvdParams, f64> = Default::default();
    let mut s = faer::diag::Diag::<f64>::zeros(n);
    let mut u = Mat::<f64>::zeros(n, n);
    let mut buf = MemBuffer::new(self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::Yes, Par::Seq, params));
    self_adjoint_evd(gram.as_ref(), s.as_mut(), Some(u.as_mut()), Par::Seq, MemStack::new(&mut buf), params)
        .map_err(|e| format!("PCA eigen-decomposition failed: {e:?}"))?;
    // Eigenvalues ascending: the last two columns are the leading axes; coordinate of row
    // i on axis a = u[i][a] · sqrt(λ_a).
    let axis = |k: usize| -> Vec<f64> {
        if k >= n {
            return vec![0.0; n];
        }
        let col = n - 1 - k;
        let lambda = s[col].max(0.0).sqrt();
        let mut v: Vec<f64> = (0..n).map(|i| u[(i, col)] * lambda).collect();
        let big = v.iter().copied().fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a });
        if big < 0.0 {
            v.iter_mut().for_each(|x| *x = -*x);
        }
        v
    };
    let (a, b) = (axis(0), axis(1));
    Ok(a.into_iter().zip(b).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsample_is_even_and_keeps_order() {
        let v: Vec<u32> = (0..10).collect();
        assert_eq!(subsample(&v, 5), [0, 2, 4, 6, 8]);
        assert_eq!(subsample(&v, 20), v);
        assert_eq!(subsample(&v, 3), [0, 3, 6]);
        assert!(subsample(&v, 0).is_empty());
    }

    /// Points on a plane embedded in 6-D by an orthonormal pair: the PCA coordinates are the
    /// plane coordinates up to a rotation/reflection, so every pairwise distance is kept and
    /// the first axis carries the larger spread.
    #[test]
    fn pca_keeps_the_distances_of_planar_data() {
        let (e1, e2) = ([0.5f64, 0.5, 0.5, 0.5, 0.0, 0.0], [0.5f64, -0.5, 0.5, -0.5, 0.0, 0.0]);
        let pts: Vec<(f64, f64)> = (0..12).map(|i| (3.0 * (i as f64 - 5.5), ((i * 7) % 5) as f64 - 2.0)).collect();
        let mut x = Vec::new();
        for &(a, b) in &pts {
            for d in 0..6 {
                x.push((a * e1[d] + b * e2[d] + 1.0) as f32);
            }
        }
        let c = pca_2d(&x, pts.len(), 6).unwrap();
        for i in 0..pts.len() {
            for j in 0..pts.len() {
                let d0 = ((pts[i].0 - pts[j].0).powi(2) + (pts[i].1 - pts[j].1).powi(2)).sqrt();
                let d1 = ((c[i].0 - c[j].0).powi(2) + (c[i].1 - c[j].1).powi(2)).sqrt();
                assert!((d0 - d1).abs() < 1e-3, "{i},{j}: {d0} vs {d1}");
            }
        }
        let var = |f: &dyn Fn(&(f64, f64)) -> f64| c.iter().map(|p| f(p).powi(2)).sum::<f64>();
        assert!(var(&|p| p.0) > var(&|p| p.1));
        // Centred: the coordinates sum to zero.
        assert!(c.iter().map(|p| p.0).sum::<f64>().abs() < 1e-6 && c.iter().map(|p| p.1).sum::<f64>().abs() < 1e-6);
    }
}
