//! `scan-context` (Kim & Kim, "Scan Context: Egocentric Spatial Descriptor for Place
//! Recognition within 3D Point Cloud Map", IROS 2018), on the harness's range images.
//!
//! Steps, as the authors' released code computes them (`irapkaist/scancontext`, its C++
//! module `Scancontext.cpp` / `Scancontext.h` as in `gisbi-kim/scancontext_tro`; our reading):
//! 1. **Back-projection** (ours: the authors take the LiDAR's points). Every occupied pixel
//!    (v, u) of the range image (the mean over channels; frames are `d / max_range` under
//!    the projection's `fixed` normalization, docs/formats.md) becomes a point at depth
//!    d = value·`max_range_m` along the pixel centre's direction: pitch = π/2 − (v + ½)·π/H,
//!    yaw = (2(u + ½)/W − 1)·π (the inverse of `projection::Projection::pixel`).
//! 2. **Scan context** (`makeScancontext`): a point of planar radius r and azimuth θ
//!    (degrees in [0, 360), the authors' `xy2theta`) is skipped when r > `max_radius_m`,
//!    else it falls in ring ⌈r / R · N_r⌉ and sector ⌈θ / 360 · N_s⌉, both clamped to
//!    [1, N] (1-based): a radius on a ring boundary belongs to the inner ring, r = 0 to the
//!    first. A bin holds the maximum of z + `lidar_height_m` over its points, negative
//!    values included; a bin without points holds 0.
//! 3. **Ring key** (`makeRingkeyFromScancontext`): the mean of each ring over its sectors,
//!    the retrieval key: the `candidates` references with the nearest ring keys (Euclidean:
//!    the authors' kd-tree search, exact here) are re-ranked by the distance
//!    ([`crate::learner::Similarity::Rerank`]); the rest follow in key order.
//! 4. **Distance** (`distanceBtnScanContext`): with `shift_search = "sector-key"` (the
//!    authors' code, default), the sector keys (each column's mean) are aligned first: the
//!    shift s₀ of the reference's columns minimizing ‖key_q − shift(key_r, s)‖, then the
//!    shifts s₀ ± 1 … ± round(0.05 · N_s) (their `SEARCH_RATIO` 0.1) are tried; with
//!    `"all"`, every shift (the IROS 2018 paper's exhaustive search). Shifting moves
//!    column c of the reference to c + s (their `circshift`). For each shift, 1 − the mean
//!    cosine of corresponding columns over the columns non-empty in both
//!    (`distDirectSC`); the smallest wins, ties to the smaller shift. Score = 1 − distance.
//!
//! Parameters: 20 rings × 60 sectors, 10 candidates and 2 m of LiDAR height as theirs;
//! `max_radius_m` = `max_range_m` = 30 m, the harness projection's range (theirs: 80 m,
//! the Velodyne's). Remaining differences, by reason: the points come from the range
//! image (one per pixel of the projection; the harness's frames carry images, not the
//! raw clouds), and no column pair being non-empty gives distance 1 here (theirs: 0/0).
//! Training-free. LiDAR only: [`Learner::begin_domain`] refuses a domain whose modality
//! is given and is not `lidar` (a camera panorama has no depth to back-project).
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
    pub shift_search: ShiftSearch,
}

/// Which column shifts the distance tries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShiftSearch {
    /// Align the sector keys, then ± 5 % of the sectors around (the authors' code).
    SectorKey,
    /// Every shift (the IROS 2018 paper).
    All,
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
            shift_search: ShiftSearch::SectorKey,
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
        ("shift_search", "column shifts tried: `sector-key` (align the sector keys, then ± 5 % of the sectors: the authors' code) or `all` (the IROS 2018 paper)"),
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
    /// The rings × sectors matrix of a point cloud, row-major (`makeScancontext`).
    pub fn context_of_points(&self, points: &[[f64; 3]]) -> Vec<f32> {
        let p = &self.params;
        let mut sc = vec![f32::NEG_INFINITY; p.rings * p.sectors];
        for q in points {
            let r = (q[0] * q[0] + q[1] * q[1]).sqrt();
            if r > p.max_radius_m || r.is_nan() {
                continue;
            }
            let ring = one_based_bin(r / p.max_radius_m, p.rings);
            let sector = one_based_bin(xy2theta(q[0], q[1]) / 360.0, p.sectors);
            let cell = &mut sc[(ring - 1) * p.sectors + sector - 1];
            *cell = cell.max((q[2] + p.lidar_height_m) as f32);
        }
        sc.iter_mut().filter(|v| **v == f32::NEG_INFINITY).for_each(|v| *v = 0.0);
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

    /// `distDirectSC`: 1 − the mean cosine of column j of `a` and column j − `shift` of `b`
    /// (cyclically) over the columns non-empty in both; `None` when no pair is.
    fn direct(&self, a: &[f32], b: &[f32], na: &[f32], nb: &[f32], shift: usize) -> Option<f32> {
        let (rings, sectors) = (self.params.rings, self.params.sectors);
        let (mut sum, mut effective) = (0.0f32, 0usize);
        for j in 0..sectors {
            let jb = (j + sectors - shift) % sectors;
            if na[j] == 0.0 || nb[jb] == 0.0 {
                continue;
            }
            let dot: f32 = (0..rings).map(|i| a[i * sectors + j] * b[i * sectors + jb]).sum();
            sum += dot / (na[j] * nb[jb]);
            effective += 1;
        }
        (effective > 0).then(|| 1.0 - sum / effective as f32)
    }

    /// The shifts the distance tries, in increasing order (`distanceBtnScanContext`).
    pub fn shifts(&self, a: &[f32], b: &[f32]) -> Vec<usize> {
        let (rings, sectors) = (self.params.rings, self.params.sectors);
        if self.params.shift_search == ShiftSearch::All {
            return (0..sectors).collect();
        }
        let key = |m: &[f32]| -> Vec<f32> {
            (0..sectors).map(|j| (0..rings).map(|i| m[i * sectors + j]).sum::<f32>() / rings as f32).collect()
        };
        let (ka, kb) = (key(a), key(b));
        // `fastAlignUsingVkey`: the first shift of the smallest key difference.
        let mut s0 = 0;
        let mut best = f32::INFINITY;
        for s in 0..sectors {
            let d: f32 = (0..sectors).map(|j| (ka[j] - kb[(j + sectors - s) % sectors]).powi(2)).sum::<f32>().sqrt();
            if d < best {
                best = d;
                s0 = s;
            }
        }
        let radius = (0.5 * 0.1 * sectors as f64).round() as usize;
        let mut out = vec![s0];
        for i in 1..=radius {
            out.push((s0 + i) % sectors);
            out.push((s0 + sectors - i % sectors) % sectors);
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The Scan Context distance of two matrices (rings × sectors, row-major): the smallest
    /// [`Self::direct`] distance over [`Self::shifts`]; 1 when no column pair is non-empty.
    pub fn distance(&self, a: &[f32], b: &[f32]) -> f32 {
        let (rings, sectors) = (self.params.rings, self.params.sectors);
        let column_norms = |m: &[f32]| -> Vec<f32> {
            (0..sectors).map(|j| (0..rings).map(|i| m[i * sectors + j].powi(2)).sum::<f32>().sqrt()).collect()
        };
        let (na, nb) = (column_norms(a), column_norms(b));
        let mut best: Option<f32> = None;
        for s in self.shifts(a, b) {
            if let Some(d) = self.direct(a, b, &na, &nb, s) {
                if best.is_none_or(|b| d < b) {
                    best = Some(d);
                }
            }
        }
        best.unwrap_or(1.0)
    }
}

/// The authors' `xy2theta`: the azimuth of (x, y) in degrees, [0, 360), NaN at the origin.
pub fn xy2theta(x: f64, y: f64) -> f64 {
    let deg = 180.0 / PI;
    match (x >= 0.0, y >= 0.0) {
        (true, true) => deg * (y / x).atan(),
        (false, true) => 180.0 - deg * (y / -x).atan(),
        (false, false) => 180.0 + deg * (y / x).atan(),
        (true, false) => 360.0 - deg * (-y / x).atan(),
    }
}

/// The authors' bin of a fraction t of the range: ⌈t · n⌉ clamped to [1, n] (1-based); a
/// NaN (the origin's azimuth) goes to bin 1, as C's conversion of NaN then the clamp do.
fn one_based_bin(t: f64, n: usize) -> usize {
    let c = (t * n as f64).ceil();
    if c.is_nan() || c < 1.0 {
        1
    } else {
        (c as usize).min(n)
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
    fn bins_follow_the_authors_ceiling_rule_and_keep_negative_heights() {
        let sc = method(ScanContextParams { rings: 2, sectors: 4, max_radius_m: 10.0, ..Default::default() });
        // r = 5 exactly: ⌈5/10 · 2⌉ = 1 → the inner ring (a floor would give the outer one);
        // r = 10 exactly is kept (only r > R is skipped), ring 2; the origin goes to bin
        // (1, 1). θ = 90° (x = 0, y > 0): ⌈90/360 · 4⌉ = 1 → sector 1 (index 0), and θ = 180°
        // → sector 2. z = −3 + 2 m = −1 is kept.
        let m = sc.context_of_points(&[[0.0, 5.0, 1.0], [-10.0, 0.0, 0.0], [0.0, 0.0, -3.0]]);
        assert_eq!(m, vec![3.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        let neg = sc.context_of_points(&[[1.0, 1.0, -3.0]]);
        assert_eq!(neg[0], -1.0);
        assert!((xy2theta(1.0, 1.0) - 45.0).abs() < 1e-12);
        assert!((xy2theta(-1.0, 1.0) - 135.0).abs() < 1e-12);
        assert!((xy2theta(-1.0, -1.0) - 225.0).abs() < 1e-12);
        assert!((xy2theta(1.0, -1.0) - 315.0).abs() < 1e-12);
        assert!(xy2theta(0.0, 0.0).is_nan());
    }

    #[test]
    fn the_sector_key_aligns_first_and_searches_five_percent_around() {
        let sc = method(ScanContextParams::default());
        let a = sc.context_of_points(&cloud());
        // b's column c is a's column c + 7: comparing a's column j with b's column j − s
        // aligns them at s = 7; the search is 7 ± round(0.05 · 60) = 4..=10.
        let b: Vec<f32> = (0..20 * 60).map(|i| a[(i / 60) * 60 + (i % 60 + 7) % 60]).collect();
        assert_eq!(sc.shifts(&a, &b), (4..=10).collect::<Vec<_>>());
        assert!(sc.distance(&a, &b).abs() < 1e-6);
        // Near 0 the search wraps around: b = a gives 57, 58, 59, 0, 1, 2, 3 (sorted).
        assert_eq!(sc.shifts(&a, &a), vec![0, 1, 2, 3, 57, 58, 59]);
        let all = method(ScanContextParams { shift_search: ShiftSearch::All, ..Default::default() });
        assert_eq!(all.shifts(&a, &b).len(), 60);
        assert!(all.distance(&a, &b).abs() < 1e-6);
        // Hand example of distDirectSC: 1 ring × 2 sectors, columns (1) and (0) vs (1) and (1):
        // only column 0 is non-empty in both, cosine 1 → distance 0; against columns (−1), (1)
        // the cosine is −1 → distance 2.
        let tiny =
            method(ScanContextParams { rings: 1, sectors: 2, shift_search: ShiftSearch::All, ..Default::default() });
        assert_eq!(tiny.distance(&[1.0, 0.0], &[1.0, 1.0]), 0.0);
        assert_eq!(tiny.distance(&[1.0, 0.0], &[-1.0, -1.0]), 2.0);
        assert_eq!(tiny.distance(&[0.0, 0.0], &[1.0, 1.0]), 1.0, "no column pair: distance 1");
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
