//! Evaluation of one domain and split: describe references and queries, retrieve exactly,
//! score recall@k and weighted recall. The harness scores; learners only describe.
use crate::data::{Dataset, FrameId, Split, VisitRole};
use crate::error::{Error, Result};
use crate::learner::{Descriptors, Learner, Similarity};
use crate::metrics::{queries_with_positives, recall_at_k, weighted_recall};
use crate::retrieval::{top_k_inner_product, top_k_pairwise, top_k_rerank, TopK};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Frames described per call of `Learner::describe` (bounds memory during evaluation).
pub const DESCRIBE_CHUNK: usize = 256;

/// The two evaluation splits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalSplit {
    /// Train trajectories of the domain already streamed: retention.
    Seen,
    /// Held-out trajectories of the domain: generalization.
    Test,
}

impl EvalSplit {
    /// Name used in CSVs.
    pub fn as_str(&self) -> &'static str {
        match self {
            EvalSplit::Seen => "seen",
            EvalSplit::Test => "test",
        }
    }
}

/// References, queries and ground truth of one domain and split.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSet {
    pub domain: String,
    pub split: EvalSplit,
    pub trajectories: Vec<String>,
    pub references: Vec<FrameId>,
    pub queries: Vec<FrameId>,
    /// Positives of each query, as indices into `references`.
    pub positives: Vec<Vec<u32>>,
}

impl EvalSet {
    /// The set over the named trajectories of `domain`: reference visits are the map,
    /// query visits the queries; positives from the dataset's ground truth.
    pub fn build(
        dataset: &dyn Dataset,
        domain: &str,
        split: EvalSplit,
        trajectories: &[String],
        radius_m: f64,
    ) -> Self {
        let mut references = Vec::new();
        let mut queries = Vec::new();
        for t in dataset.trajectories().iter().filter(|t| t.domain == domain && trajectories.contains(&t.name)) {
            references.extend(t.frames_with_role(VisitRole::Reference));
            queries.extend(t.frames_with_role(VisitRole::Query));
        }
        let positives = dataset.positives(&queries, &references, radius_m);
        EvalSet {
            domain: domain.to_string(),
            split,
            trajectories: trajectories.to_vec(),
            references,
            queries,
            positives,
        }
    }

    /// Test set of a domain: all its held-out trajectories.
    pub fn test(dataset: &dyn Dataset, domain: &str, radius_m: f64) -> Self {
        let names: Vec<String> = dataset
            .trajectories()
            .iter()
            .filter(|t| t.domain == domain && t.split == Split::Test)
            .map(|t| t.name.clone())
            .collect();
        Self::build(dataset, domain, EvalSplit::Test, &names, radius_m)
    }

    /// Number of queries that have at least one positive.
    pub fn scored_queries(&self) -> usize {
        queries_with_positives(&self.positives)
    }
}

/// What one query got: the paper's §VII per-query view (confidence maps).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QueryOutcome {
    /// Score of the top-ranked reference (the learner's similarity).
    pub top1_score: f32,
    /// Whether the top-ranked reference is a positive.
    pub correct: bool,
    /// Whether the query has a positive at all (only those are scored).
    pub scored: bool,
    /// Cosine between the query's descriptor and that of the reference frame nearest to it
    /// in position (the place's reference): how alike the method sees the two views of one
    /// place.
    pub confidence: f32,
}

pub use crate::learner::cosine;

/// Per query, the index of the reference nearest to it in position (first on ties).
pub fn nearest_references(dataset: &dyn Dataset, queries: &[FrameId], references: &[FrameId]) -> Vec<Option<usize>> {
    use rayon::prelude::*;
    let refs: Vec<_> = references.iter().map(|&r| dataset.meta(r)).collect();
    queries
        .par_iter()
        .map(|&q| {
            let m = dataset.meta(q);
            refs.iter()
                .enumerate()
                .map(|(i, r)| (i, r.distance(m)))
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
                .map(|(i, _)| i)
        })
        .collect()
}

/// Result of evaluating one set.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOutcome {
    /// recall@1..k (None when no query has a positive).
    pub recall: Option<Vec<f64>>,
    /// Weighted recall (None with `recall`).
    pub wr: Option<f64>,
    pub scored_queries: usize,
    pub top_k: TopK,
    /// One per query, in the set's query order.
    pub per_query: Vec<QueryOutcome>,
    /// `seen` sets: each trajectory's queries against its own references alone (see
    /// [`per_trajectory`]); empty for `test` sets.
    pub per_trajectory: Vec<TrajectoryOutcome>,
    pub inference: Duration,
    pub retrieval: Duration,
}

/// WR of one trajectory's query visits against that trajectory's own reference visits:
/// the cell of the trajectory-level R matrix. Its query and reference sets stay the same
/// whatever else was streamed, so a change of it is the model's alone (the domain's `seen`
/// WR ranks against every streamed trajectory's references, a set that grows).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryOutcome {
    pub trajectory: String,
    /// Queries with a positive among the trajectory's references.
    pub queries: usize,
    pub wr: f64,
}

/// The per-trajectory outcomes of a set from its descriptors: for each of its trajectories
/// (in the set's order), retrieval of its queries among its own references and their WR
/// (a trajectory none of whose queries has a positive among them is left out).
pub fn per_trajectory(
    learner: &dyn Learner,
    dataset: &dyn Dataset,
    set: &EvalSet,
    queries: &Descriptors,
    refs: &Descriptors,
    k: usize,
) -> Result<Vec<TrajectoryOutcome>> {
    let traj_of =
        |ids: &[FrameId]| -> Vec<String> { ids.iter().map(|&f| dataset.meta(f).trajectory.clone()).collect() };
    let (q_traj, r_traj) = (traj_of(&set.queries), traj_of(&set.references));
    let mut out = Vec::new();
    for t in &set.trajectories {
        let qs: Vec<usize> = (0..set.queries.len()).filter(|&q| &q_traj[q] == t).collect();
        let rs: Vec<usize> = (0..set.references.len()).filter(|&r| &r_traj[r] == t).collect();
        if qs.is_empty() || rs.is_empty() {
            continue;
        }
        // Reference index in the set → index among the trajectory's references.
        let mut local = vec![u32::MAX; set.references.len()];
        for (i, &r) in rs.iter().enumerate() {
            local[r] = i as u32;
        }
        let positives: Vec<Vec<u32>> = qs
            .iter()
            .map(|&q| set.positives[q].iter().map(|&r| local[r as usize]).filter(|&l| l != u32::MAX).collect())
            .collect();
        if queries_with_positives(&positives) == 0 {
            continue;
        }
        let top = retrieve(learner, &queries.select(&qs), &refs.select(&rs), k)?;
        let Some(recall) = recall_at_k(&top.rankings(qs.len()), &positives, k) else { continue };
        out.push(TrajectoryOutcome {
            trajectory: t.clone(),
            queries: queries_with_positives(&positives),
            wr: weighted_recall(&recall),
        });
    }
    Ok(out)
}

/// Describes `ids` in chunks and checks the learner's contract on every chunk.
pub fn describe_frames(learner: &dyn Learner, dataset: &dyn Dataset, ids: &[FrameId]) -> Result<Descriptors> {
    let dim = learner.descriptor_dim();
    let mut out = Descriptors::zeros(0, dim);
    for chunk in ids.chunks(DESCRIBE_CHUNK) {
        let frames = dataset.load_frames(chunk)?;
        let d = learner.describe(&frames)?;
        check_descriptors(learner, &d, frames.len())?;
        out.append(&d)?;
    }
    Ok(out)
}

/// The descriptor contract: one row per frame, declared dimension, finite values and,
/// for inner-product methods, unit L2 norm.
pub fn check_descriptors(learner: &dyn Learner, d: &Descriptors, frames: usize) -> Result<()> {
    let fail = |m: String| Err(Error::learner(learner.name(), "describe", m));
    if d.rows != frames {
        return fail(format!("returned {} descriptor rows for {frames} frames", d.rows));
    }
    if d.dim != learner.descriptor_dim() || d.data.len() != d.rows * d.dim {
        return fail(format!("returned {}-dim rows, declared dimension {}", d.dim, learner.descriptor_dim()));
    }
    if let Some(i) = d.data.iter().position(|v| !v.is_finite()) {
        return fail(format!("descriptor row {} has a non-finite value ({})", i / d.dim.max(1), d.data[i]));
    }
    if learner.similarity() == Similarity::InnerProduct {
        for r in 0..d.rows {
            let n: f64 = d.row(r).iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
            if (n - 1.0).abs() > 1e-3 {
                return fail(format!("descriptor row {r} has L2 norm {n:.6}, expected 1 (inner-product methods return L2-normalized rows)"));
            }
        }
    }
    Ok(())
}

/// Retrieval with the learner's similarity.
pub fn retrieve(learner: &dyn Learner, queries: &Descriptors, refs: &Descriptors, k: usize) -> Result<TopK> {
    match learner.similarity() {
        Similarity::InnerProduct => top_k_inner_product(queries, refs, k),
        Similarity::Pairwise => top_k_pairwise(queries, refs, k, &|q, r| learner.score_pair(q, r)),
        Similarity::Rerank { key_dim, candidates } => {
            top_k_rerank(queries, refs, k, key_dim, candidates, &|q, r| learner.score_pair(q, r))
        }
    }
}

/// Evaluates one set: describe, retrieve the top `k`, score.
pub fn evaluate(learner: &dyn Learner, dataset: &dyn Dataset, set: &EvalSet, k: usize) -> Result<EvalOutcome> {
    let t = Instant::now();
    let refs = describe_frames(learner, dataset, &set.references)?;
    let queries = describe_frames(learner, dataset, &set.queries)?;
    let inference = t.elapsed();
    let t = Instant::now();
    let top_k = retrieve(learner, &queries, &refs, k)?;
    let recall = recall_at_k(&top_k.rankings(set.queries.len()), &set.positives, k);
    let wr = recall.as_deref().map(weighted_recall);
    let nearest = nearest_references(dataset, &set.queries, &set.references);
    let per_query = (0..set.queries.len())
        .map(|q| {
            let (top1, score) = if top_k.k > 0 {
                (Some(top_k.indices[q * top_k.k]), top_k.scores[q * top_k.k])
            } else {
                (None, f32::NAN)
            };
            QueryOutcome {
                top1_score: score,
                correct: top1.is_some_and(|r| set.positives[q].contains(&r)),
                scored: !set.positives[q].is_empty(),
                confidence: nearest[q].map_or(f32::NAN, |r| cosine(queries.row(q), refs.row(r))),
            }
        })
        .collect();
    let per_trajectory = match set.split {
        EvalSplit::Seen => per_trajectory(learner, dataset, set, &queries, &refs, k)?,
        EvalSplit::Test => Vec::new(),
    };
    Ok(EvalOutcome {
        recall,
        wr,
        scored_queries: set.scored_queries(),
        top_k,
        per_query,
        per_trajectory,
        inference,
        retrieval: t.elapsed(),
    })
}
