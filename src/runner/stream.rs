//! The lifelong stream: the protocol's domains in order, each domain's train trajectories
//! cut into segments.
use crate::data::{Dataset, FrameId, Split, VisitRole};
use crate::protocol::Protocol;

/// One segment of the stream, as frame ids (the runner loads the pixels when it is due).
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSegment {
    /// Index in the whole stream.
    pub index: usize,
    /// Index of its domain in the protocol's `domains`.
    pub domain_index: usize,
    pub domain: String,
    pub trajectory: String,
    pub index_in_trajectory: usize,
    pub frames: Vec<FrameId>,
    /// True for the last segment of its domain (the R matrix row is measured after it).
    pub last_of_domain: bool,
}

/// Cuts the protocol's stream into segments.
///
/// A trajectory's reference visit is cut into runs of `segment_length` frames (the whole
/// visit when 0); every frame of the other visits joins the run holding its nearest
/// reference frame, so each segment covers one stretch of road in every visit and tuples
/// can be mined inside it.
pub fn build_stream(dataset: &dyn Dataset, protocol: &Protocol) -> Vec<StreamSegment> {
    let mut out: Vec<StreamSegment> = Vec::new();
    for (di, domain) in protocol.domains.iter().enumerate() {
        let start = out.len();
        for traj in dataset.trajectories().iter().filter(|t| &t.domain == domain && t.split == Split::Train) {
            let refs = traj.frames_with_role(VisitRole::Reference);
            let anchors = if refs.is_empty() { traj.all_frames() } else { refs };
            if anchors.is_empty() {
                continue;
            }
            let len = if protocol.segment_length == 0 { anchors.len() } else { protocol.segment_length };
            let runs: Vec<Vec<FrameId>> = anchors.chunks(len).map(|c| c.to_vec()).collect();
            let mut members: Vec<Vec<FrameId>> = runs.clone();
            if runs.len() > 1 {
                for id in traj.all_frames().into_iter().filter(|id| !anchors.contains(id)) {
                    let m = dataset.meta(id);
                    let nearest = runs
                        .iter()
                        .enumerate()
                        .map(|(ri, run)| {
                            (ri, run.iter().map(|&a| dataset.meta(a).distance(m)).fold(f64::INFINITY, f64::min))
                        })
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .map(|(ri, _)| ri)
                        .unwrap_or(0);
                    members[nearest].push(id);
                }
            } else {
                members[0] = traj.all_frames();
            }
            for (si, mut frames) in members.into_iter().enumerate() {
                frames.sort_by_key(|id| (dataset.meta(*id).visit, dataset.meta(*id).index));
                out.push(StreamSegment {
                    index: out.len(),
                    domain_index: di,
                    domain: domain.clone(),
                    trajectory: traj.name.clone(),
                    index_in_trajectory: si,
                    frames,
                    last_of_domain: false,
                });
            }
        }
        if out.len() > start {
            let last = out.len() - 1;
            out[last].last_of_domain = true;
        }
    }
    out
}
