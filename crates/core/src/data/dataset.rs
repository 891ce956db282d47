//! The `Dataset` trait every world and real loader implements.
use super::{DomainInfo, Frame, FrameId, FrameMeta, FrameShape, TrajectoryInfo};
use crate::error::Result;
use rayon::prelude::*;
use sha2::{Digest, Sha256};

/// A dataset: domains, trajectories with visits and splits, and frames loaded lazily by id.
///
/// Metadata of every frame is held in memory (≈100 bytes per frame); pixels are produced
/// on demand by [`Dataset::load_frame`], so a 100k-frame dataset does not sit in RAM.
pub trait Dataset: Send + Sync {
    /// Name of the dataset entry (from `datasets.toml`).
    fn name(&self) -> &str;

    /// Channels × height × width of every frame of this dataset.
    fn frame_shape(&self) -> FrameShape;

    /// Domains in the dataset's own order (the protocol chooses the stream order).
    fn domains(&self) -> Vec<DomainInfo>;

    /// Every trajectory of every domain.
    fn trajectories(&self) -> &[TrajectoryInfo];

    /// Metadata of every frame, indexed by `FrameId.0`.
    fn metas(&self) -> &[FrameMeta];

    /// Loads (renders, reads, decodes) the pixels of one frame.
    fn load_frame(&self, id: FrameId) -> Result<Frame>;

    /// Loads many frames, in the order given, in parallel.
    fn load_frames(&self, ids: &[FrameId]) -> Result<Vec<Frame>> {
        ids.par_iter().map(|&id| self.load_frame(id)).collect()
    }

    /// Metadata of one frame.
    fn meta(&self, id: FrameId) -> &FrameMeta {
        &self.metas()[id.0 as usize]
    }

    /// Text that identifies the dataset's configuration (generator parameters, paths).
    fn config_fingerprint(&self) -> String;

    /// Hash of the manifest: configuration, shape and every frame's metadata.
    fn manifest_hash(&self) -> String {
        let mut h = Sha256::new();
        h.update(self.config_fingerprint().as_bytes());
        h.update(self.frame_shape().to_string().as_bytes());
        for m in self.metas() {
            h.update(m.id.0.to_le_bytes());
            h.update(m.domain.as_bytes());
            h.update(m.trajectory.as_bytes());
            h.update(m.visit.to_le_bytes());
            h.update(m.index.to_le_bytes());
            for p in m.position {
                h.update(p.to_le_bytes());
            }
            h.update(m.yaw.to_le_bytes());
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// For each query, the indices (into `references`) of its positives.
    ///
    /// Metric ground truth by default: references within `radius_m` of the query.
    /// Datasets without metric poses (image pairs) override this with their own table.
    fn positives(&self, queries: &[FrameId], references: &[FrameId], radius_m: f64) -> Vec<Vec<u32>> {
        positives_by_radius(self.metas(), queries, references, radius_m)
    }
}

/// The metric ground truth of [`Dataset::positives`] over frames given by id into `metas`.
pub fn positives_by_radius(
    metas: &[FrameMeta],
    queries: &[FrameId],
    references: &[FrameId],
    radius_m: f64,
) -> Vec<Vec<u32>> {
    let q: Vec<&FrameMeta> = queries.iter().map(|id| &metas[id.0 as usize]).collect();
    let r: Vec<&FrameMeta> = references.iter().map(|id| &metas[id.0 as usize]).collect();
    ground_truth_by_radius(&q, &r, radius_m)
}

/// For each query, the sorted indices of references within `radius_m` (Euclidean, 3-D).
///
/// Buckets the references on a uniform x–y grid of cell size `radius_m`, so the cost is
/// linear in the number of frames for well-spread data.
pub fn ground_truth_by_radius(queries: &[&FrameMeta], references: &[&FrameMeta], radius_m: f64) -> Vec<Vec<u32>> {
    use std::collections::HashMap;
    let cell = radius_m.max(1e-9);
    let key = |p: &[f64; 3]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
    for (i, r) in references.iter().enumerate() {
        grid.entry(key(&r.position)).or_default().push(i as u32);
    }
    queries
        .par_iter()
        .map(|q| {
            let (cx, cy) = key(&q.position);
            let mut out = Vec::new();
            for dx in -1..=1 {
                for dy in -1..=1 {
                    if let Some(bucket) = grid.get(&(cx + dx, cy + dy)) {
                        out.extend(bucket.iter().copied().filter(|&i| q.distance(references[i as usize]) <= radius_m));
                    }
                }
            }
            out.sort_unstable();
            out
        })
        .collect()
}
