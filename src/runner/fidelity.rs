//! Replay fidelity (`memory.csv`, at each segment end): for a learner with a generative
//! replay ([`Learner::replay_probe`]), how well its decoded replay samples still show their
//! places to the current descriptor, and how varied they are.
//!
//! - `replay_wr` (per trajectory): WR of the decodings of the trajectory's traces as
//!   queries against the trajectory's own reference visits (the `seen` split's), with the
//!   learner's current descriptor; ground truth by the traces' positions and the
//!   protocol's positive radius. Next to it `real_wr`, the same trajectory's real query
//!   visits against the same references (the trajectory-level R matrix's cell of this
//!   segment end). A collapsed decoder localizes at chance. Both also per domain (the
//!   means over its trajectories).
//! - `decoded_l2` (per domain): mean pairwise L2 distance between the domain's decoded
//!   images; `real_l2` the same over (up to [`DIVERSITY_FRAMES`] evenly spaced) reference
//!   frames of the domain's streamed trajectories. A collapsed decoder's is ≈ 0.
use super::RunCtx;
use crate::data::{ground_truth_by_radius, Frame, FrameMeta};
use crate::error::Result;
use crate::evaluation::{check_descriptors, describe_frames, retrieve, EvalSet, EvalSplit};
use crate::learner::Learner;
use crate::metrics::{recall_at_k, weighted_recall};

/// Frames the real diversity is measured on, per domain.
pub const DIVERSITY_FRAMES: usize = 64;

/// Mean pairwise L2 distance between the rows (None for fewer than two).
pub fn mean_pairwise_l2(rows: &[&[f32]]) -> Option<f64> {
    let n = rows.len();
    if n < 2 {
        return None;
    }
    let mut sum = 0.0f64;
    for i in 0..n {
        for j in i + 1..n {
            sum += rows[i].iter().zip(rows[j]).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>().sqrt();
        }
    }
    Some(sum / (n * (n - 1) / 2) as f64)
}

/// One measured quantity: (quantity, group kind, group, value), a row of `memory.csv`.
pub type Measure = (String, String, String, f64);

/// Measures the learner's replay fidelity now (see the module documentation): `streamed`
/// holds the train trajectories streamed so far per protocol domain, `real_wr` a
/// trajectory's own WR at this segment end (its trajectory-level R matrix cell). Empty
/// for a learner without a probe.
pub fn measure(
    ctx: &RunCtx,
    learner: &dyn Learner,
    streamed: &[Vec<String>],
    real_wr: impl Fn(&str) -> Option<f64>,
) -> Result<Vec<Measure>> {
    let probe = learner.replay_probe()?;
    if probe.is_empty() {
        return Ok(Vec::new());
    }
    let p = &ctx.protocol;
    let ds = ctx.dataset.as_ref();
    let mut rows: Vec<Measure> = Vec::new();
    let mut row = |quantity: &str, kind: &str, group: &str, value: f64| {
        rows.push((quantity.into(), kind.into(), group.into(), value));
    };
    // Trajectories in first-seen order.
    let trajectories = first_seen(probe.iter().map(|f| (f.meta.domain.as_str(), f.meta.trajectory.as_str())));
    // Per domain, the means over its trajectories of both WRs.
    let mut per_domain: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    for (domain, traj) in &trajectories {
        let Some(j) = p.domains.iter().position(|d| d == domain) else { continue };
        if !streamed[j].iter().any(|t| t == traj) {
            continue;
        }
        let set = EvalSet::build(ds, domain, EvalSplit::Seen, &[traj.to_string()], p.positive_radius_m);
        if set.references.is_empty() {
            continue;
        }
        let frames: Vec<Frame> = probe.iter().filter(|f| f.meta.trajectory == *traj).cloned().collect();
        let refs = describe_frames(learner, ds, &set.references)?;
        let queries = learner.describe(&frames)?;
        check_descriptors(learner, &queries, frames.len())?;
        let qm: Vec<&FrameMeta> = frames.iter().map(|f| &f.meta).collect();
        let rm: Vec<&FrameMeta> = set.references.iter().map(|&r| ds.meta(r)).collect();
        let positives = ground_truth_by_radius(&qm, &rm, p.positive_radius_m);
        let top = retrieve(learner, &queries, &refs, p.recall_k)?;
        let real = real_wr(traj);
        let Some(recall) = recall_at_k(&top.rankings(frames.len()), &positives, p.recall_k) else { continue };
        let wr = weighted_recall(&recall);
        row("replay_wr", "trajectory", traj, wr);
        if let Some(r) = real {
            row("real_wr", "trajectory", traj, r);
        }
        match per_domain.iter_mut().find(|d| d.0 == *domain) {
            Some(d) => {
                d.1.push(wr);
                d.2.extend(real);
            }
            None => per_domain.push((domain.to_string(), vec![wr], real.into_iter().collect())),
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    for (domain, replay, real) in &per_domain {
        row("replay_wr", "domain", domain, mean(replay));
        if !real.is_empty() {
            row("real_wr", "domain", domain, mean(real));
        }
    }
    for domain in first_seen(trajectories.iter().map(|t| t.0)) {
        let decoded: Vec<&[f32]> = probe.iter().filter(|f| f.meta.domain == domain).map(|f| &f.data[..]).collect();
        if let Some(v) = mean_pairwise_l2(&decoded) {
            row("decoded_l2", "domain", domain, v);
        }
        let Some(j) = p.domains.iter().position(|d| d == domain) else { continue };
        let set = EvalSet::build(ds, domain, EvalSplit::Seen, &streamed[j], p.positive_radius_m);
        let n = set.references.len();
        if n >= 2 {
            let picked: Vec<_> =
                (0..DIVERSITY_FRAMES.min(n)).map(|k| set.references[k * n / DIVERSITY_FRAMES.min(n)]).collect();
            let real = ds.load_frames(&picked)?;
            let real: Vec<&[f32]> = real.iter().map(|f| &f.data[..]).collect();
            if let Some(v) = mean_pairwise_l2(&real) {
                row("real_l2", "domain", domain, v);
            }
        }
    }
    Ok(rows)
}

/// The distinct items in order of first appearance (the dynamic memory's traces can
/// interleave domains: lidar, day, lidar is two domains, not three).
fn first_seen<T: PartialEq>(items: impl Iterator<Item = T>) -> Vec<T> {
    let mut out = Vec::new();
    for i in items {
        if !out.contains(&i) {
            out.push(i);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domains_are_listed_once_in_first_seen_order() {
        let got = first_seen(["lidar", "day", "lidar", "night", "day"].into_iter());
        assert_eq!(got, ["lidar", "day", "night"]);
        assert!(first_seen(std::iter::empty::<&str>()).is_empty());
    }

    /// Three points on a line at 0, 3 and 4: pairwise 3, 4, 1, mean 8/3; identical images
    /// (a collapsed decoder's) have none.
    #[test]
    fn mean_pairwise_l2_by_hand() {
        let (a, b, c) = ([0.0f32, 0.0], [3.0f32, 0.0], [4.0f32, 0.0]);
        assert!((mean_pairwise_l2(&[&a, &b, &c]).unwrap() - 8.0 / 3.0).abs() < 1e-12);
        assert_eq!(mean_pairwise_l2(&[&b, &b, &b]), Some(0.0));
        assert_eq!(mean_pairwise_l2(&[&a]), None);
    }
}
