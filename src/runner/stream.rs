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
/// can be mined inside it. With `trajectories_per_domain` = N > 0 only the first N train
/// trajectories of each domain (dataset order) are streamed.
pub fn build_stream(dataset: &dyn Dataset, protocol: &Protocol) -> Vec<StreamSegment> {
    let mut out: Vec<StreamSegment> = Vec::new();
    for (di, domain) in protocol.domains.iter().enumerate() {
        let start = out.len();
        let limit = if protocol.trajectories_per_domain == 0 { usize::MAX } else { protocol.trajectories_per_domain };
        let trains = dataset.trajectories().iter().filter(|t| &t.domain == domain && t.split == Split::Train);
        for traj in trains.take(limit) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::toy::{ToyConfig, ToyDataset};
    use crate::registry::Registry;
    use std::path::Path;

    fn protocol(segment_length: usize) -> Protocol {
        let text = format!(
            "name = \"s\"\ndataset = \"t\"\ndomains = [\"b\", \"a\"]\nsegment_length = {segment_length}\nepochs_per_segment = 1\n[methods.raw]\n"
        );
        Protocol::parse(&text, Path::new("s.toml"), &Registry::builtin()).unwrap()
    }

    fn dataset() -> ToyDataset {
        let cfg = ToyConfig {
            domains: vec!["a".into(), "b".into()],
            frames_per_visit: 10,
            train_trajectories: 2,
            test_trajectories: 1,
            query_visits: 2,
            ..ToyConfig::default()
        };
        ToyDataset::new("t", cfg).unwrap()
    }

    #[test]
    fn whole_trajectories_in_protocol_order() {
        let ds = dataset();
        let s = build_stream(&ds, &protocol(0));
        let names: Vec<&str> = s.iter().map(|x| x.trajectory.as_str()).collect();
        assert_eq!(names, vec!["b-train0", "b-train1", "a-train0", "a-train1"], "protocol order, not dataset order");
        assert_eq!(s.iter().map(|x| x.last_of_domain).collect::<Vec<_>>(), vec![false, true, false, true]);
        assert!(s.iter().all(|x| x.frames.len() == 30), "all 3 visits × 10 frames");
    }

    #[test]
    fn trajectories_per_domain_streams_the_first_ones() {
        let ds = dataset();
        let mut p = protocol(4);
        p.trajectories_per_domain = 1;
        let s = build_stream(&ds, &p);
        let names: Vec<&str> = s.iter().map(|x| x.trajectory.as_str()).collect();
        // 10 reference frames in runs of 4, 4, 2: three segments of the first trajectory per domain.
        assert_eq!(names, vec!["b-train0"; 3].into_iter().chain(vec!["a-train0"; 3]).collect::<Vec<_>>());
        assert_eq!(s.iter().filter(|x| x.last_of_domain).map(|x| x.index).collect::<Vec<_>>(), vec![2, 5]);
        p.trajectories_per_domain = 5;
        assert_eq!(build_stream(&ds, &p), build_stream(&ds, &protocol(4)), "more than there are: all of them");
    }

    #[test]
    fn segments_cover_one_stretch_in_every_visit() {
        let ds = dataset();
        let s = build_stream(&ds, &protocol(4));
        // 10 reference frames in runs of 4, 4, 2 → 3 segments per trajectory.
        assert_eq!(s.len(), 4 * 3);
        for seg in &s {
            let refs: Vec<_> = seg.frames.iter().filter(|&&id| ds.meta(id).visit == 0).collect();
            // Every non-reference frame is within one frame spacing of a reference frame of its own segment.
            for &id in seg.frames.iter().filter(|&&id| ds.meta(id).visit != 0) {
                let d = refs.iter().map(|&&r| ds.meta(r).distance(ds.meta(id))).fold(f64::INFINITY, f64::min);
                assert!(d <= 2.0 * 2.0 + 1.0, "frame {id:?} is {d} m from its segment's reference stretch");
            }
        }
        // The segments of a trajectory partition all of its frames.
        let mut ids: Vec<_> = s.iter().filter(|x| x.trajectory == "a-train0").flat_map(|x| x.frames.clone()).collect();
        ids.sort();
        let mut all = ds.trajectories().iter().find(|t| t.name == "a-train0").unwrap().all_frames();
        all.sort();
        assert_eq!(ids, all);
    }
}
