//! The spherical projection: one function for every point cloud (synthetic LiDAR and real
//! loaders), as specified in docs/formats.md.
//!
//! For a point p in the sensor frame (x forward, y left, z up): depth d = ‖p‖,
//! yaw = −atan2(y, x), pitch = asin(z / d); column u = ⌊½(yaw/π + 1)·W⌋, row
//! v = ⌊(1 − (pitch + π/2)/π)·H⌋, both clamped; the nearest point in a pixel wins; empty
//! pixels are 0. The pitch range is the full sphere (the authors' SphereVLAD convention),
//! so the rows are the Driscoll–Healy grid of bandwidth H/2. Points beyond `max_range`
//! are dropped first.
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// How depths become pixel values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DepthNormalization {
    /// d / max_range, clamped to [0, 1] (default).
    #[default]
    Fixed,
    /// Per-image min–max of the occupied pixels (what SphereVLAD does).
    MinMax,
}

/// Parameters of the projection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    pub height: usize,
    pub width: usize,
    /// Metres; farther points are dropped (paper §VI-A: 30 m).
    pub max_range: f64,
    pub normalization: DepthNormalization,
}

impl Default for Projection {
    fn default() -> Self {
        Projection { height: 64, width: 64, max_range: 30.0, normalization: DepthNormalization::Fixed }
    }
}

impl Projection {
    /// Pixel (row, column) of a direction, or None for the zero vector.
    pub fn pixel(&self, p: [f64; 3]) -> Option<(usize, usize)> {
        let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if d <= 0.0 || !d.is_finite() {
            return None;
        }
        let yaw = -p[1].atan2(p[0]);
        let pitch = (p[2] / d).clamp(-1.0, 1.0).asin();
        let u = (0.5 * (yaw / PI + 1.0) * self.width as f64).floor();
        let v = ((1.0 - (pitch + PI / 2.0) / PI) * self.height as f64).floor();
        let u = (u.max(0.0) as usize).min(self.width - 1);
        let v = (v.max(0.0) as usize).min(self.height - 1);
        Some((v, u))
    }

    /// Nearest depth per pixel (0 where empty), before normalization, row-major H×W.
    pub fn depth_image(&self, points: &[[f32; 3]]) -> Vec<f32> {
        let mut depth = vec![f32::INFINITY; self.height * self.width];
        for p in points {
            let q = [p[0] as f64, p[1] as f64, p[2] as f64];
            let d = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            if !(d > 0.0 && d <= self.max_range) {
                continue;
            }
            if let Some((v, u)) = self.pixel(q) {
                let px = &mut depth[v * self.width + u];
                if (d as f32) < *px {
                    *px = d as f32;
                }
            }
        }
        depth.iter_mut().filter(|d| d.is_infinite()).for_each(|d| *d = 0.0);
        depth
    }

    /// The range image: one normalized H×W plane repeated in `channels` channels.
    pub fn project(&self, points: &[[f32; 3]], channels: usize) -> Vec<f32> {
        let plane = self.normalize(self.depth_image(points));
        let mut out = Vec::with_capacity(plane.len() * channels);
        for _ in 0..channels {
            out.extend_from_slice(&plane);
        }
        out
    }

    /// Depth → [0, 1] by the chosen normalization (empty pixels stay 0).
    pub fn normalize(&self, mut depth: Vec<f32>) -> Vec<f32> {
        match self.normalization {
            DepthNormalization::Fixed => {
                let inv = 1.0 / self.max_range as f32;
                depth.iter_mut().for_each(|d| *d = (*d * inv).clamp(0.0, 1.0));
            }
            DepthNormalization::MinMax => {
                let occupied = depth.iter().copied().filter(|&d| d > 0.0);
                let (lo, hi) = occupied.fold((f32::INFINITY, 0.0f32), |(lo, hi), d| (lo.min(d), hi.max(d)));
                let span = hi - lo;
                for d in depth.iter_mut().filter(|d| **d > 0.0) {
                    // Occupied pixels map to (0, 1]; the nearest gets a small positive value so
                    // it stays distinguishable from "no return".
                    *d = if span > 0.0 { ((*d - lo) / span).max(1e-3) } else { 1.0 };
                }
            }
        }
        depth
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_ahead_is_the_middle_column_of_the_equator() {
        let p = Projection::default();
        // yaw 0 → u = ⌊0.5·64⌋ = 32; pitch 0 → v = ⌊0.5·64⌋ = 32.
        assert_eq!(p.pixel([5.0, 0.0, 0.0]), Some((32, 32)));
        // A point to the left (y > 0): yaw = −π/2 → u = ⌊0.25·64⌋ = 16.
        assert_eq!(p.pixel([0.0, 5.0, 0.0]), Some((32, 16)));
        // Straight up: pitch π/2 → v = 0; straight down → clamped to the last row.
        assert_eq!(p.pixel([0.0, 0.0, 3.0]).map(|x| x.0), Some(0));
        assert_eq!(p.pixel([0.0, 0.0, -3.0]).map(|x| x.0), Some(63));
    }

    #[test]
    fn nearest_point_wins_and_far_points_are_dropped() {
        let p = Projection::default();
        let img = p.depth_image(&[[10.0, 0.0, 0.0], [6.0, 0.0, 0.0], [8.0, 0.0, 0.0], [40.0, 1.0, 0.0]]);
        assert_eq!(img[32 * 64 + 32], 6.0);
        assert_eq!(img.iter().filter(|&&d| d > 0.0).count(), 1, "the 40 m point is beyond max_range");
        let norm = p.project(&[[6.0, 0.0, 0.0]], 3);
        assert_eq!(norm.len(), 3 * 64 * 64);
        assert!((norm[32 * 64 + 32] - 0.2).abs() < 1e-6 && (norm[2 * 4096 + 32 * 64 + 32] - 0.2).abs() < 1e-6);
    }

    #[test]
    fn rotating_by_one_column_shifts_the_image_by_one_column() {
        // Points at pixel centres' yaw so the floor is far from a boundary.
        let p = Projection::default();
        let mut pts = Vec::new();
        for i in 0..200 {
            let yaw = ((i * 7 % 64) as f64 + 0.5) / 64.0 * 2.0 * PI - PI;
            let pitch = ((i * 13 % 64) as f64 + 0.5) / 64.0 * PI - PI / 2.0;
            let r = 2.0 + (i % 17) as f64;
            let a = -yaw; // atan2(y, x) = −yaw
            pts.push([
                (r * pitch.cos() * a.cos()) as f32,
                (r * pitch.cos() * a.sin()) as f32,
                (r * pitch.sin()) as f32,
            ]);
        }
        let step = 2.0 * PI / 64.0;
        // Rotating the cloud by −step about z (clockwise seen from above) raises yaw by step.
        let rot: Vec<[f32; 3]> = pts
            .iter()
            .map(|q| {
                let (c, s) = ((-step).cos(), (-step).sin());
                let (x, y) = (q[0] as f64, q[1] as f64);
                [(c * x - s * y) as f32, (s * x + c * y) as f32, q[2]]
            })
            .collect();
        let a = p.depth_image(&pts);
        let b = p.depth_image(&rot);
        for v in 0..64 {
            for u in 0..64 {
                let (x, y) = (b[v * 64 + (u + 1) % 64], a[v * 64 + u]);
                assert!((x - y).abs() < 1e-5, "pixel ({v}, {u}): {x} vs {y}");
            }
        }
    }

    #[test]
    fn min_max_normalization() {
        let p = Projection { normalization: DepthNormalization::MinMax, ..Projection::default() };
        let img = p.project(&[[2.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, -10.0, 0.0]], 1);
        let mut occupied: Vec<f32> = img.iter().copied().filter(|&d| d > 0.0).collect();
        occupied.sort_by(f32::total_cmp);
        assert_eq!(occupied, vec![1e-3, 0.25, 1.0]);
    }
}
