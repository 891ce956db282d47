//! `scan-context` (Kim & Kim, "Scan Context: Egocentric Spatial Descriptor for Place
//! Recognition within 3D Point Cloud Map", IROS 2018), on the harness's range images.
//!
//! Steps, as in the paper and the authors' code:
//! 1. **Back-projection.** Every occupied pixel (v, u) of the range image (the mean over
//!    channels; frames are `d / max_range` under the projection's `fixed` normalization,
//!    docs/formats.md) becomes a point at depth d = value·`max_range_m` along the pixel centre's
//!    direction: pitch = π/2 − (v + ½)·π/H, yaw = (2(u + ½)/W − 1)·π (the inverse of
//!    `projection::Projection::pixel`).
//! 2. **Scan context.** `rings` × `sectors` bins in polar coordinates of the x–y plane
//!    (ring by radius over [0, `max_radius_m`), sector by azimuth over [0, 2π)); each bin
//!    holds the maximum height z + `lidar_height_m` of its points (0 when empty, and
//!    heights below 0 count as 0, as the authors' code).
//! 3. **Ring key**: the mean of each ring over its sectors (rotation invariant), used as
//!    the retrieval key: the `candidates` references with the nearest ring keys
//!    (Euclidean; the authors use a kd-tree, we search exactly) are re-ranked by the full
//!    distance ([`crate::learner::Similarity::Rerank`]); the rest follow in key order.
//! 4. **Distance**: min over the circular column (sector) shifts of the reference of
//!    1 − the mean cosine of corresponding columns, over the columns non-empty in both
//!    (the authors' `num_effective_cols`); 1 when no column is. Score = 1 − distance.
//!
//! Defaults: 20 rings × 60 sectors and 10 candidates as the paper; `max_radius_m` = 30 m
//! and `max_range_m` = 30 m, the harness projection's range (the paper's 80 m is the
//! Velodyne's). Training-free. LiDAR only: [`Learner::begin_domain`] refuses a domain whose
//! modality is given and is not `lidar` (a camera panorama has no depth to back-project).
//!
//! Descriptor row: the `rings` ring key values, then the `rings × sectors` matrix,
//! row-major (ring by ring).
use super::{channel_mean, describe_each};
use crate::data::{DomainInfo, Frame, FrameShape};
use crate::error::{Error, Result};
use crate::learner::{Descriptors, Learner, Similarity};
use crate::method::{BuildCtx, Method, MethodParams};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Parameters of `scan-context`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScanContextParams {
    pub rings: usize,
    pub sectors: usize,
    pub max_radius_m: f64,
    pub max_range_m: f64,
    pub lidar_height_m: f64,
    pub candidates: usize,
}

impl Default for ScanContextParams {
    fn default() -> Self {
        ScanContextParams {
            rings: 20,
            sectors: 60,
            max_radius_m: 30.0,
            max_range_m: 30.0,
            lidar_height_m: 2.0,
            candidates: 10,
        }
    }
}

impl MethodParams for ScanContextParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("rings", "radial bins (paper: 20)"),
        ("sectors", "azimuthal bins (paper: 60)"),
        ("max_radius_m", "outer radius of the last ring, metres"),
        ("max_range_m", "range of a pixel value of 1 (the projection's max_range), metres"),
        ("lidar_height_m", "added to z so that the ground is about 0 (authors' code: 2 m)"),
        ("candidates", "references re-ranked after the ring-key search (paper: 10; 0 = all)"),
    ];

    fn check(&self) -> std::result::Result<(), String> {
        if self.rings == 0 || self.sectors == 0 {
            return Err("rings and sectors must be ≥ 1".into());
        }
        if !(self.max_radius_m > 0.0 && self.max_range_m > 0.0 && self.lidar_height_m.is_finite()) {
            return Err("max_radius_m and max_range_m must be > 0, lidar_height_m finite".into());
        }
        Ok(())
    }
}

/// The `scan-context` method.
pub struct ScanContext {
    params: ScanContextParams,
    shape: FrameShape,
}

impl Method for ScanContext {
    type Params = ScanContextParams;
    const NAME: &'static str = "scan-context";
    const SUMMARY: &'static str =
        "Scan Context (Kim & Kim 2018): ring × sector max height, ring-key prefilter, shift-searched column cosine";
    const SEED_INDEPENDENT: bool = true;

    /// the shift search dominates the evaluations (its measured ratio to `finetune`'s cost, rounded).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::training_free(0.15)
    }
    fn build(params: ScanContextParams, ctx: &BuildCtx) -> Result<Self> {
        Ok(ScanContext { params, shape: ctx.shape })
    }
}

/// The points of a range image (channel mean, values in [0, 1] of `max_range`), sensor frame.
pub fn back_project(plane: &[f32], height: usize, width: usize, max_range: f64) -> Vec<[f64; 3]> {
    let mut points = Vec::new();
    for v in 0..height {
        let pitch = PI / 2.0 - (v as f64 + 0.5) * PI / height as f64;
        for u in 0..width {
            let value = plane[v * width + u] as f64;
            if value <= 0.0 {
                continue;
            }
            let yaw = (2.0 * (u as f64 + 0.5) / width as f64 - 1.0) * PI;
            let d = value * max_range;
            // yaw = −atan2(y, x): the azimuth of the point is −yaw.
            let (s, c) = (-yaw).sin_cos();
            points.push([d * pitch.cos() * c, d * pitch.cos() * s, d * pitch.sin()]);
        }
    }
    points
}

impl ScanContext {
    /// The rings × sectors matrix of a point cloud, row-major.
    pub fn context_of_points(&self, points: &[[f64; 3]]) -> Vec<f32> {
        let p = &self.params;
        let mut sc = vec![0.0f32; p.rings * p.sectors];
        for q in points {
            let r = (q[0] * q[0] + q[1] * q[1]).sqrt();
            if r >= p.max_radius_m || r <= 0.0 || r.is_nan() {
                continue;
            }
            let angle = q[1].atan2(q[0]).rem_euclid(2.0 * PI);
            let ring = ((r / p.max_radius_m) * p.rings as f64) as usize;
            let sector = ((angle / (2.0 * PI)) * p.sectors as f64) as usize;
            let cell = &mut sc[ring.min(p.rings - 1) * p.sectors + sector.min(p.sectors - 1)];
            *cell = cell.max((q[2] + p.lidar_height_m).max(0.0) as f32);
        }
        sc
    }

    /// Descriptor row of a point cloud: ring key then matrix.
    pub fn describe_points(&self, points: &[[f64; 3]]) -> Vec<f32> {
        let p = &self.params;
        let sc = self.context_of_points(points);
        let mut out: Vec<f32> = sc.chunks(p.sectors).map(|ring| ring.iter().sum::<f32>() / p.sectors as f32).collect();
        out.extend_from_slice(&sc);
        out
    }

    fn describe_one(&self, f: &Frame) -> Vec<f32> {
        let s = f.shape;
        self.describe_points(&back_project(&channel_mean(f), s.height, s.width, self.params.max_range_m))
    }

    /// The Scan Context distance of two matrices (rings × sectors, row-major): min over
    /// column shifts of `b` of 1 − mean cosine of the columns non-empty in both.
    pub fn distance(&self, a: &[f32], b: &[f32]) -> f32 {
        let (rings, sectors) = (self.params.rings, self.params.sectors);
        let column_norms = |m: &[f32]| -> Vec<f32> {
            (0..sectors).map(|j| (0..rings).map(|i| m[i * sectors + j].powi(2)).sum::<f32>().sqrt()).collect()
        };
        let (na, nb) = (column_norms(a), column_norms(b));
        let mut best = 1.0f32;
        for shift in 0..sectors {
            let (mut sum, mut effective) = (0.0f32, 0usize);
            for j in 0..sectors {
                let jb = (j + shift) % sectors;
                if na[j] == 0.0 || nb[jb] == 0.0 {
                    continue;
                }
                let dot: f32 = (0..rings).map(|i| a[i * sectors + j] * b[i * sectors + jb]).sum();
                sum += dot / (na[j] * nb[jb]);
                effective += 1;
            }
            if effective > 0 {
                best = best.min(1.0 - sum / effective as f32);
            }
        }
        best
    }
}

impl Learner for ScanContext {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.params.rings * (1 + self.params.sectors)
    }

    fn similarity(&self) -> Similarity {
        Similarity::Rerank { key_dim: self.params.rings, candidates: self.params.candidates }
    }

    fn score_pair(&self, query: &[f32], reference: &[f32]) -> f32 {
        let r = self.params.rings;
        1.0 - self.distance(&query[r..], &reference[r..])
    }

    fn begin_domain(&mut self, domain: &DomainInfo) -> Result<()> {
        if !domain.modality.is_empty() && domain.modality != "lidar" {
            return Err(Error::learner(
                Self::NAME,
                "begin_domain",
                format!(
                    "domain `{}` is `{}`: Scan Context needs LiDAR range images (a camera panorama has no depth \
                     to back-project); leave it out of this protocol's methods",
                    domain.name, domain.modality
                ),
            ));
        }
        Ok(())
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        describe_each(Self::NAME, self.shape, self.descriptor_dim(), frames, |f| self.describe_one(f))
    }

    training_free!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use lifelong_core::projection::Projection;

    fn method(params: ScanContextParams) -> ScanContext {
        ScanContext { params, shape: FrameShape { channels: 1, height: 64, width: 64 } }
    }

    /// Points of a few boxes around the sensor, away from bin boundaries.
    fn cloud() -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for (i, (r, a, h)) in
            [(5.3, 0.21, 1.7), (9.1, 1.33, 4.2), (14.6, 2.95, 0.8), (22.2, 4.4, 6.3)].iter().enumerate()
        {
            for k in 0..5 {
                let a = a + 0.01 * k as f64;
                pts.push([r * a.cos(), r * a.sin(), h - 0.3 * i as f64]);
            }
        }
        pts
    }

    #[test]
    fn a_yaw_rotation_by_whole_sectors_leaves_the_distance_zero() {
        let sc = method(ScanContextParams::default());
        let a = sc.context_of_points(&cloud());
        for sectors in [1, 7, 33] {
            let t = sectors as f64 * 2.0 * PI / 60.0;
            let rotated: Vec<[f64; 3]> = cloud()
                .iter()
                .map(|p| [p[0] * t.cos() - p[1] * t.sin(), p[0] * t.sin() + p[1] * t.cos(), p[2]])
                .collect();
            let b = sc.context_of_points(&rotated);
            assert_ne!(a, b, "the rotation moved the bins");
            assert!(sc.distance(&a, &b).abs() < 1e-6, "distance {}", sc.distance(&a, &b));
        }
        // Clutter 1 m around the sensor in every sector: no shift aligns the columns any more.
        let mut other = cloud();
        other.extend((0..60).map(|s| {
            let a = (s as f64 + 0.5) * 2.0 * PI / 60.0;
            [a.cos(), a.sin(), 1.0]
        }));
        assert!(sc.distance(&a, &sc.context_of_points(&other)) > 0.05);
    }

    #[test]
    fn bins_hold_the_max_height_by_hand() {
        let sc = method(ScanContextParams { rings: 2, sectors: 4, max_radius_m: 10.0, ..Default::default() });
        // (3, 1): ring 0 (r 3.2 < 5), angle 0.32 rad → sector 0; two heights, the max wins.
        // (−1, 7): ring 1 (r 7.07), angle 1.71 rad → sector 1. (0, −20): beyond the radius.
        let m = sc.context_of_points(&[[3.0, 1.0, 0.5], [3.0, 1.0, -0.5], [-1.0, 7.0, 3.0], [0.0, -20.0, 9.0]]);
        assert_eq!(m, vec![2.5, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0]);
        let row = sc.describe_points(&[[3.0, 1.0, 0.5]]);
        assert_eq!(&row[..2], &[2.5 / 4.0, 0.0]);
    }

    #[test]
    fn back_projection_inverts_the_projection_to_within_a_pixel() {
        let proj = Projection::default();
        let points: Vec<[f32; 3]> = vec![[10.0, 3.0, -1.0], [-4.0, -7.0, 2.5], [0.5, 12.0, 0.0]];
        let plane = proj.project(&points, 1);
        let back = back_project(&plane, 64, 64, proj.max_range);
        assert_eq!(back.len(), 3);
        for p in &points {
            let d = ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) as f64).sqrt();
            // A pixel spans π/64 rad: the back-projected point is within d·π/64·√2 of it.
            let near = back.iter().any(|q| {
                let e =
                    ((q[0] - p[0] as f64).powi(2) + (q[1] - p[1] as f64).powi(2) + (q[2] - p[2] as f64).powi(2)).sqrt();
                e < d * PI / 64.0 * 1.5
            });
            assert!(near, "{p:?} not recovered from {back:?}");
        }
    }

    #[test]
    fn a_column_shift_of_the_image_is_a_sector_shift_when_they_align() {
        let sc = method(ScanContextParams { sectors: 64, ..Default::default() });
        let proj = Projection::default();
        let pts: Vec<[f32; 3]> = cloud().iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
        let plane = proj.project(&pts, 1);
        let shifted: Vec<f32> = (0..64 * 64).map(|i| plane[(i / 64) * 64 + (i % 64 + 5) % 64]).collect();
        let a = sc.describe_points(&back_project(&plane, 64, 64, 30.0));
        let b = sc.describe_points(&back_project(&shifted, 64, 64, 30.0));
        assert_ne!(a, b);
        assert!((sc.score_pair(&a, &b) - 1.0).abs() < 1e-5);
        assert_eq!(&a[..20], &b[..20], "the ring key is rotation invariant");
    }

    #[test]
    fn camera_domains_are_refused_with_the_reason() {
        let mut sc = method(ScanContextParams::default());
        let e =
            sc.begin_domain(&DomainInfo { name: "day".into(), modality: "rgb".into(), stream_index: 1 }).unwrap_err();
        assert!(e.to_string().contains("`day` is `rgb`"), "{e}");
        assert!(sc
            .begin_domain(&DomainInfo { name: "area1".into(), modality: "lidar".into(), stream_index: 0 })
            .is_ok());
    }
}
