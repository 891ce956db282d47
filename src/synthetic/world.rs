//! What the two worlds share: deterministic random streams, the street/path grid, road
//! geometry for ground textures, random-walk trajectories and the poses of their visits.
use super::scene::{Object, Scene, Shape, Surface, V3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A generator for one purpose, derived from the world seed and a path of tags, so that
/// every part of the world is a pure function of (seed, what it is).
pub fn rng_for(seed: u64, tags: &[u64]) -> ChaCha8Rng {
    let mut h = seed ^ 0x243F_6A88_85A3_08D3;
    for &t in tags {
        h = (h ^ t).wrapping_mul(0x100_0000_01B3).rotate_left(29) ^ 0x9E37_79B9_7F4A_7C15;
        h = splitmix(h);
    }
    ChaCha8Rng::seed_from_u64(h)
}

/// SplitMix64 finalizer: a well-mixed 64-bit hash.
pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform value in [0, 1) from integer coordinates (procedural texture noise).
pub fn hash01(a: i64, b: i64, c: u64) -> f64 {
    (splitmix((a as u64).wrapping_mul(0x9E37_79B9) ^ (b as u64).wrapping_mul(0x85EB_CA6B) ^ c.rotate_left(17)) >> 11)
        as f64
        / (1u64 << 53) as f64
}

/// A straight piece of road or path, for ground textures.
#[derive(Debug, Clone, Copy)]
pub struct Strip {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub half_width: f64,
}

impl Strip {
    /// Distance from a point to the strip's centre line.
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        let (dx, dy) = (self.b[0] - self.a[0], self.b[1] - self.a[1]);
        let len2 = dx * dx + dy * dy;
        let t =
            if len2 > 0.0 { (((p[0] - self.a[0]) * dx + (p[1] - self.a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
        (p[0] - self.a[0] - t * dx).hypot(p[1] - self.a[1] - t * dy)
    }
}

/// Ground materials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ground {
    Road,
    Sidewalk,
    Path,
    Grass,
}

/// One area (or the whole campus): static scene, lights, ground layout, street graph.
pub struct Area {
    pub scene: Scene,
    /// Street-lamp positions (night lighting).
    pub lamps: Vec<V3>,
    pub roads: Vec<Strip>,
    pub paths: Vec<Strip>,
    /// Width of the sidewalk beyond each road's half-width.
    pub sidewalk_m: f64,
    /// Parking slots (x, y, yaw) where per-visit cars may stand.
    pub car_slots: Vec<[f64; 3]>,
    pub grid: StreetGrid,
}

impl Area {
    /// Ground material at a point.
    pub fn ground_at(&self, p: [f64; 2]) -> Ground {
        let mut best = Ground::Grass;
        for r in &self.roads {
            let d = r.distance(p);
            if d <= r.half_width {
                return Ground::Road;
            }
            if d <= r.half_width + self.sidewalk_m {
                best = Ground::Sidewalk;
            }
        }
        if best == Ground::Grass && self.paths.iter().any(|s| s.distance(p) <= s.half_width) {
            return Ground::Path;
        }
        best
    }
}

/// A square grid of streets: nodes (i, j) at origin + (i, j)·block.
#[derive(Debug, Clone, Copy)]
pub struct StreetGrid {
    pub origin: [f64; 2],
    pub block: f64,
    /// Blocks per side (nodes per side = n + 1).
    pub n: usize,
}

impl StreetGrid {
    /// World position of node (i, j).
    pub fn node(&self, i: i64, j: i64) -> [f64; 2] {
        [self.origin[0] + i as f64 * self.block, self.origin[1] + j as f64 * self.block]
    }

    /// Every street segment between neighbouring nodes.
    pub fn strips(&self, half_width: f64) -> Vec<Strip> {
        let n = self.n as i64;
        let mut out = Vec::new();
        for i in 0..=n {
            out.push(Strip { a: self.node(i, 0), b: self.node(i, n), half_width });
            out.push(Strip { a: self.node(0, i), b: self.node(n, i), half_width });
        }
        out
    }

    /// The blocks' interiors: (min x, min y, max x, max y) between street centre lines.
    pub fn blocks(&self) -> Vec<[f64; 4]> {
        let mut out = Vec::new();
        for i in 0..self.n as i64 {
            for j in 0..self.n as i64 {
                let a = self.node(i, j);
                out.push([a[0], a[1], a[0] + self.block, a[1] + self.block]);
            }
        }
        out
    }

    /// A random walk over the street graph (no U-turns) at least `length` metres long.
    pub fn random_walk(&self, rng: &mut ChaCha8Rng, length: f64) -> Vec<[f64; 2]> {
        let n = self.n as i64;
        let (mut i, mut j) = (rng.random_range(0..=n), rng.random_range(0..=n));
        let dirs = [(1i64, 0i64), (0, 1), (-1, 0), (0, -1)];
        let mut dir = rng.random_range(0..4usize);
        let mut pts = vec![self.node(i, j)];
        let mut walked = 0.0;
        while walked < length {
            // Straight ahead is likelier than a turn; never leave the grid, never turn back.
            let mut options: Vec<(usize, f64)> = Vec::new();
            for (k, w) in [(dir, 2.0), ((dir + 1) % 4, 1.0), ((dir + 3) % 4, 1.0)] {
                let (ni, nj) = (i + dirs[k].0, j + dirs[k].1);
                if (0..=n).contains(&ni) && (0..=n).contains(&nj) {
                    options.push((k, w));
                }
            }
            if options.is_empty() {
                options.push(((dir + 2) % 4, 1.0));
            }
            let total: f64 = options.iter().map(|o| o.1).sum();
            let mut pick = rng.random_range(0.0..total);
            let mut chosen = options[0].0;
            for (k, w) in &options {
                if pick < *w {
                    chosen = *k;
                    break;
                }
                pick -= w;
            }
            dir = chosen;
            i += dirs[dir].0;
            j += dirs[dir].1;
            pts.push(self.node(i, j));
            walked += self.block;
        }
        pts
    }
}

/// A sensor pose: position of the sensor's foot on the ground and heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// Height of the sensor above the ground, metres.
    pub z: f64,
}

/// Point and heading at arc length `s` along a polyline.
pub fn along(poly: &[[f64; 2]], s: f64) -> Pose {
    let mut left = s.max(0.0);
    for w in poly.windows(2) {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let len = dx.hypot(dy);
        if left <= len || std::ptr::eq(w, poly.windows(2).last().unwrap_or(w)) {
            let t = if len > 0.0 { (left / len).min(1.0) } else { 0.0 };
            return Pose { x: w[0][0] + t * dx, y: w[0][1] + t * dy, yaw: dy.atan2(dx), z: 0.0 };
        }
        left -= len;
    }
    Pose { x: poly[0][0], y: poly[0][1], yaw: 0.0, z: 0.0 }
}

/// Total length of a polyline.
pub fn polyline_length(poly: &[[f64; 2]]) -> f64 {
    poly.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// How one visit drives a route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisitPlan {
    /// Offset to the right of the route's centre line, metres.
    pub lateral: f64,
    /// Shift of the keyframes along the route, metres.
    pub phase: f64,
    pub reversed: bool,
    /// Height of the sensor above the ground for this visit (mounting, suspension, load).
    pub sensor_height: f64,
}

/// Keyframe poses of one visit: `frames` keyframes every `spacing` metres.
pub fn visit_poses(poly: &[[f64; 2]], frames: usize, spacing: f64, plan: VisitPlan) -> Vec<Pose> {
    let total = polyline_length(poly);
    let span = (frames.saturating_sub(1)) as f64 * spacing;
    let start = ((total - span) / 2.0).max(0.0);
    (0..frames)
        .map(|i| {
            let s = start + plan.phase + i as f64 * spacing;
            let s = if plan.reversed { 2.0 * start + span - s } else { s };
            let p = along(poly, s);
            let yaw = if plan.reversed { p.yaw + std::f64::consts::PI } else { p.yaw };
            // Right of the driving direction.
            let (rx, ry) = (yaw.sin(), -yaw.cos());
            Pose { x: p.x + plan.lateral * rx, y: p.y + plan.lateral * ry, yaw, z: plan.sensor_height }
        })
        .collect()
}

/// Cars standing in a random subset of parking `slots` (x, y, yaw) for one visit (a pure
/// function of the seed, the slots and the visit key).
pub fn parked_cars(slots: &[[f64; 3]], seed: u64, key: u64, occupancy: f64, id_base: u32) -> Vec<Object> {
    let mut rng = rng_for(seed, &[0xCA25, key]);
    let palette =
        [[0.7, 0.1, 0.1], [0.1, 0.2, 0.6], [0.8, 0.8, 0.8], [0.1, 0.1, 0.1], [0.5, 0.5, 0.55], [0.9, 0.75, 0.2]];
    let mut out = Vec::new();
    for (k, s) in slots.iter().enumerate() {
        if rng.random_bool(occupancy.clamp(0.0, 1.0)) {
            let c: [f32; 3] = palette[rng.random_range(0..palette.len())];
            out.push(Object {
                shape: Shape::Box {
                    x: s[0],
                    y: s[1],
                    z0: 0.0,
                    z1: rng.random_range(1.4..1.9),
                    hx: 2.3,
                    hy: 0.9,
                    yaw: s[2],
                },
                surface: Surface::Car,
                albedo: c,
                id: id_base + k as u32,
            });
        }
    }
    out
}
