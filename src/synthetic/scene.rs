//! Scenes of primitives over a ground plane, and a ray caster accelerated by a uniform
//! 2-D grid over the plane (2-D DDA traversal, Amanatides & Woo 1987).
use serde::{Deserialize, Serialize};

/// A 3-vector.
pub type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Geometric primitives. Yaw rotates about the vertical axis through the centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// Oriented box: centre (x, y), vertical extent z0..z1, half extents along its own x, y.
    Box { x: f64, y: f64, z0: f64, z1: f64, hx: f64, hy: f64, yaw: f64 },
    /// Vertical cylinder.
    Cylinder { x: f64, y: f64, radius: f64, z0: f64, z1: f64 },
    /// Axis-aligned ellipsoid.
    Ellipsoid { c: V3, r: V3 },
    /// Triangular prism (pitched roof): base rectangle ±hx × ±hy at height z0, ridge along
    /// its own x at height z1.
    Prism { x: f64, y: f64, z0: f64, z1: f64, hx: f64, hy: f64, yaw: f64 },
}

/// Surface kinds, for the camera's procedural textures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Surface {
    /// Building wall with a window grid.
    Facade,
    /// Plain painted or concrete surface.
    Plain,
    /// Tree crown (leaf noise).
    Leaves,
    /// Bark, poles.
    Bark,
    /// Roof tiles.
    Roof,
    /// Car body.
    Car,
}

/// One object of a scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Object {
    pub shape: Shape,
    pub surface: Surface,
    /// Base colour (linear RGB in [0,1]).
    pub albedo: [f32; 3],
    /// Stable id (seeds textures and which windows are lit).
    pub id: u32,
}

impl Object {
    /// x–y bounding box (min x, min y, max x, max y) and top height.
    fn bounds(&self) -> ([f64; 4], f64) {
        match self.shape {
            Shape::Box { x, y, z1, hx, hy, .. } | Shape::Prism { x, y, z1, hx, hy, .. } => {
                let r = hx.hypot(hy);
                ([x - r, y - r, x + r, y + r], z1)
            }
            Shape::Cylinder { x, y, radius, z1, .. } => ([x - radius, y - radius, x + radius, y + radius], z1),
            Shape::Ellipsoid { c, r } => ([c[0] - r[0], c[1] - r[1], c[0] + r[0], c[1] + r[1]], c[2] + r[2]),
        }
    }
}

/// A ray hit: distance along the (unit) direction, surface normal, object index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f64,
    pub normal: V3,
    /// Index into the scene's objects; `None` for the ground plane.
    pub object: Option<u32>,
}

/// Rotates (x, y) by −yaw (world → object frame), given (sin, cos) of yaw.
#[inline]
fn to_local(dx: f64, dy: f64, (s, c): (f64, f64)) -> (f64, f64) {
    (c * dx + s * dy, -s * dx + c * dy)
}

/// Rotates (x, y) by +yaw (object → world frame), given (sin, cos) of yaw.
#[inline]
fn to_world(lx: f64, ly: f64, (s, c): (f64, f64)) -> (f64, f64) {
    (c * lx - s * ly, s * lx + c * ly)
}

/// (sin, cos) of a shape's yaw (identity for shapes without one).
fn trig(shape: &Shape) -> (f64, f64) {
    match *shape {
        Shape::Box { yaw, .. } | Shape::Prism { yaw, .. } => yaw.sin_cos(),
        _ => (0.0, 1.0),
    }
}

/// Convex polytope clipping (Cyrus–Beck) with planes n·p ≤ d in the object frame.
fn clip(o: V3, d: V3, planes: &[(V3, f64)], tmax: f64) -> Option<(f64, V3)> {
    let (mut t0, mut t1) = (0.0f64, tmax);
    let mut n_enter = [0.0; 3];
    for &(n, dist) in planes {
        let denom = dot(n, d);
        let num = dist - dot(n, o);
        if denom.abs() < 1e-12 {
            if num < 0.0 {
                return None;
            }
            continue;
        }
        let t = num / denom;
        if denom < 0.0 {
            if t > t0 {
                t0 = t;
                n_enter = n;
            }
        } else if t < t1 {
            t1 = t;
        }
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 1e-9 && t0 < tmax).then_some((t0, n_enter))
}

/// Nearest intersection of a ray with one shape, within (ε, tmax).
pub fn intersect(shape: &Shape, o: V3, d: V3, tmax: f64) -> Option<(f64, V3)> {
    intersect_trig(shape, trig(shape), o, d, tmax)
}

/// [`intersect`] with the shape's (sin, cos) of yaw precomputed.
#[inline]
fn intersect_trig(shape: &Shape, yaw: (f64, f64), o: V3, d: V3, tmax: f64) -> Option<(f64, V3)> {
    match *shape {
        Shape::Box { x, y, z0, z1, hx, hy, .. } => {
            let (lx, ly) = to_local(o[0] - x, o[1] - y, yaw);
            let (dx, dy) = to_local(d[0], d[1], yaw);
            let (lo, ld) = ([lx, ly, o[2]], [dx, dy, d[2]]);
            let lo_b = [-hx, -hy, z0];
            let hi_b = [hx, hy, z1];
            let (mut t0, mut t1, mut axis, mut sign) = (0.0f64, tmax, 3usize, 0.0);
            for a in 0..3 {
                if ld[a].abs() < 1e-12 {
                    if lo[a] < lo_b[a] || lo[a] > hi_b[a] {
                        return None;
                    }
                    continue;
                }
                let inv = 1.0 / ld[a];
                let (mut ta, mut tb) = ((lo_b[a] - lo[a]) * inv, (hi_b[a] - lo[a]) * inv);
                let mut s = -1.0;
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                    s = 1.0;
                }
                if ta > t0 {
                    t0 = ta;
                    axis = a;
                    sign = s;
                }
                t1 = t1.min(tb);
                if t0 > t1 {
                    return None;
                }
            }
            if axis == 3 || t0 <= 1e-9 || t0 >= tmax {
                return None;
            }
            let mut n = [0.0; 3];
            n[axis] = sign;
            let (nx, ny) = to_world(n[0], n[1], yaw);
            Some((t0, [nx, ny, n[2]]))
        }
        Shape::Cylinder { x, y, radius, z0, z1 } => {
            let (fx, fy) = (o[0] - x, o[1] - y);
            let a = d[0] * d[0] + d[1] * d[1];
            let mut best: Option<(f64, V3)> = None;
            if a > 1e-12 {
                let b = fx * d[0] + fy * d[1];
                let disc = b * b - a * (fx * fx + fy * fy - radius * radius);
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    let z = o[2] + t * d[2];
                    if t > 1e-9 && t < tmax && (z0..=z1).contains(&z) {
                        best = Some((t, [(fx + t * d[0]) / radius, (fy + t * d[1]) / radius, 0.0]));
                    }
                }
            }
            if d[2] < 0.0 && o[2] > z1 {
                let t = (z1 - o[2]) / d[2];
                let (px, py) = (fx + t * d[0], fy + t * d[1]);
                if px * px + py * py <= radius * radius && t < best.map_or(tmax, |b| b.0) {
                    best = Some((t, [0.0, 0.0, 1.0]));
                }
            }
            best
        }
        Shape::Ellipsoid { c, r } => {
            let lo = [(o[0] - c[0]) / r[0], (o[1] - c[1]) / r[1], (o[2] - c[2]) / r[2]];
            let ld = [d[0] / r[0], d[1] / r[1], d[2] / r[2]];
            let a = dot(ld, ld);
            let b = dot(lo, ld);
            let disc = b * b - a * (dot(lo, lo) - 1.0);
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / a;
            if t <= 1e-9 || t >= tmax {
                return None;
            }
            let p = [lo[0] + t * ld[0], lo[1] + t * ld[1], lo[2] + t * ld[2]];
            let n = [p[0] / r[0], p[1] / r[1], p[2] / r[2]];
            let len = dot(n, n).sqrt();
            Some((t, [n[0] / len, n[1] / len, n[2] / len]))
        }
        Shape::Prism { x, y, z0, z1, hx, hy, .. } => {
            let (lx, ly) = to_local(o[0] - x, o[1] - y, yaw);
            let (dx, dy) = to_local(d[0], d[1], yaw);
            let h = z1 - z0;
            // Roof planes through the eaves (±hy, z0) and the ridge (0, z1).
            let l = (h * h + hy * hy).sqrt();
            let (ny, nz) = (h / l, hy / l);
            let planes = [
                ([1.0, 0.0, 0.0], hx),
                ([-1.0, 0.0, 0.0], hx),
                ([0.0, 0.0, -1.0], -z0),
                ([0.0, ny, nz], ny * 0.0 + nz * z1),
                ([0.0, -ny, nz], nz * z1),
            ];
            let (t, n) = clip([lx, ly, o[2]], [dx, dy, d[2]], &planes, tmax)?;
            let (wx, wy) = to_world(n[0], n[1], yaw);
            Some((t, [wx, wy, n[2]]))
        }
    }
}

/// A scene: objects bucketed on a uniform x–y grid, over the ground plane z = 0.
#[derive(Debug, Clone)]
pub struct Scene {
    pub objects: Vec<Object>,
    trig: Vec<(f64, f64)>,
    /// Top height of each object (prunes rays passing above it).
    tops: Vec<f64>,
    /// Bottom height of each object (prunes rays passing below it).
    bottoms: Vec<f64>,
    cell: f64,
    origin: [f64; 2],
    dims: [usize; 2],
    cells: Vec<Vec<u32>>,
    top: f64,
}

impl Scene {
    /// Buckets `objects` on a grid of `cell`-metre cells.
    pub fn new(objects: Vec<Object>, cell: f64) -> Self {
        let mut bb = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        let mut top = 0.0f64;
        for o in &objects {
            let (b, t) = o.bounds();
            bb = [bb[0].min(b[0]), bb[1].min(b[1]), bb[2].max(b[2]), bb[3].max(b[3])];
            top = top.max(t);
        }
        if objects.is_empty() {
            bb = [0.0, 0.0, cell, cell];
        }
        let dims =
            [(((bb[2] - bb[0]) / cell).ceil() as usize).max(1), (((bb[3] - bb[1]) / cell).ceil() as usize).max(1)];
        let mut cells = vec![Vec::new(); dims[0] * dims[1]];
        for (i, o) in objects.iter().enumerate() {
            let (b, _) = o.bounds();
            let cx0 = (((b[0] - bb[0]) / cell).floor() as usize).min(dims[0] - 1);
            let cy0 = (((b[1] - bb[1]) / cell).floor() as usize).min(dims[1] - 1);
            let cx1 = (((b[2] - bb[0]) / cell).floor() as usize).min(dims[0] - 1);
            let cy1 = (((b[3] - bb[1]) / cell).floor() as usize).min(dims[1] - 1);
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    cells[cy * dims[0] + cx].push(i as u32);
                }
            }
        }
        let trig = objects.iter().map(|o| trig(&o.shape)).collect();
        let tops = objects.iter().map(|o| o.bounds().1).collect();
        let bottoms = objects
            .iter()
            .map(|o| match o.shape {
                Shape::Box { z0, .. } | Shape::Cylinder { z0, .. } | Shape::Prism { z0, .. } => z0,
                Shape::Ellipsoid { c, r } => c[2] - r[2],
            })
            .collect();
        Scene { objects, trig, tops, bottoms, cell, origin: [bb[0], bb[1]], dims, cells, top }
    }

    /// Height of the tallest object.
    pub fn top(&self) -> f64 {
        self.top
    }

    /// Nearest object hit along a unit direction within `tmax` (ground excluded).
    pub fn cast_objects(&self, o: V3, d: V3, tmax: f64) -> Option<Hit> {
        let c = d[0].hypot(d[1]);
        let mut tmax = tmax;
        if d[2] > 0.0 {
            // Above every object and going up: nothing to hit.
            tmax = tmax.min((self.top - o[2]).max(0.0) / d[2]);
        }
        thread_local! {
            // Reused across the rays of a thread: camera frames cast tens of thousands.
            static CELLS: std::cell::RefCell<Vec<(f64, u32)>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        CELLS.with_borrow_mut(|cells| {
            if c < 1e-12 {
                // A vertical ray stays in the cell below it.
                self.cells_along([o[0], o[1]], [1.0, 0.0], 0.0, cells);
                cells.truncate(1);
                cells.iter_mut().for_each(|x| x.0 = f64::INFINITY);
            } else {
                self.cells_along([o[0], o[1]], [d[0] / c, d[1] / c], tmax * c, cells);
            }
            self.first_hit(cells, o, d, tmax)
        })
    }

    /// First object hit along `d` within `limit`, visiting `cells` (from [`Self::cells_along`])
    /// in order and stopping once a hit lies inside the current cell. Objects spanning several
    /// cells are tested once (mailbox); objects entirely above or below the ray's height in a
    /// cell are skipped.
    fn first_hit(&self, cells: &[(f64, u32)], o: V3, d: V3, mut limit: f64) -> Option<Hit> {
        let c = d[0].hypot(d[1]);
        let slope = if c > 1e-12 { d[2] / c } else { 0.0 };
        let mut best = None;
        let mut tested = [u32::MAX; 16];
        let mut slot = 0usize;
        let mut entry = 0.0;
        for &(exit, cell) in cells {
            // Cells are in traversal order: this one starts no earlier than the last exit.
            if entry > limit * c {
                break;
            }
            // In this cell a rising ray is at least this high, a falling one at most.
            let z_min = if d[2] > 0.0 { o[2] + entry * slope } else { f64::NEG_INFINITY };
            let z_max = if d[2] < 0.0 { o[2] + entry * slope } else { f64::INFINITY };
            entry = exit;
            for &i in &self.cells[cell as usize] {
                if self.tops[i as usize] < z_min || self.bottoms[i as usize] > z_max || tested.contains(&i) {
                    continue;
                }
                tested[slot] = i;
                slot = (slot + 1) % tested.len();
                if let Some((t, n)) =
                    intersect_trig(&self.objects[i as usize].shape, self.trig[i as usize], o, d, limit)
                {
                    limit = t;
                    best = Some(Hit { t, normal: n, object: Some(i) });
                }
            }
            if limit * c <= exit {
                break;
            }
        }
        best
    }
}

impl Scene {
    /// The grid cells a horizontal ray from (x, y) along unit `h` crosses within horizontal
    /// distance `hmax`, in order, as (horizontal distance at which the ray leaves the cell,
    /// cell index). Shared by every beam of one LiDAR azimuth step.
    fn cells_along(&self, o: [f64; 2], h: [f64; 2], hmax: f64, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if self.objects.is_empty() {
            return;
        }
        let (gx0, gy0) = (self.origin[0], self.origin[1]);
        let (gx1, gy1) = (gx0 + self.dims[0] as f64 * self.cell, gy0 + self.dims[1] as f64 * self.cell);
        let (mut t0, mut t1) = (0.0f64, hmax);
        for (oa, da, lo, hi) in [(o[0], h[0], gx0, gx1), (o[1], h[1], gy0, gy1)] {
            if da.abs() < 1e-12 {
                if oa < lo || oa > hi {
                    return;
                }
            } else {
                let (mut a, mut b) = ((lo - oa) / da, (hi - oa) / da);
                if a > b {
                    std::mem::swap(&mut a, &mut b);
                }
                t0 = t0.max(a);
                t1 = t1.min(b);
            }
        }
        if t0 > t1 {
            return;
        }
        let mut cx = (((o[0] + t0 * h[0] - gx0) / self.cell).floor() as isize).clamp(0, self.dims[0] as isize - 1);
        let mut cy = (((o[1] + t0 * h[1] - gy0) / self.cell).floor() as isize).clamp(0, self.dims[1] as isize - 1);
        let step_x: isize = if h[0] > 0.0 { 1 } else { -1 };
        let step_y: isize = if h[1] > 0.0 { 1 } else { -1 };
        let next = |c: isize, step: isize, g0: f64, oa: f64, da: f64| -> f64 {
            if da.abs() < 1e-12 {
                return f64::INFINITY;
            }
            (g0 + (c + if step > 0 { 1 } else { 0 }) as f64 * self.cell - oa) / da
        };
        let mut tx = next(cx, step_x, gx0, o[0], h[0]);
        let mut ty = next(cy, step_y, gy0, o[1], h[1]);
        let dtx = if h[0].abs() < 1e-12 { f64::INFINITY } else { self.cell / h[0].abs() };
        let dty = if h[1].abs() < 1e-12 { f64::INFINITY } else { self.cell / h[1].abs() };
        loop {
            let exit = tx.min(ty);
            let idx = cy as usize * self.dims[0] + cx as usize;
            if !self.cells[idx].is_empty() {
                out.push((exit, idx as u32));
            }
            if exit > t1 {
                return;
            }
            if tx < ty {
                cx += step_x;
                tx += dtx;
                if cx < 0 || cx >= self.dims[0] as isize {
                    return;
                }
            } else {
                cy += step_y;
                ty += dty;
                if cy < 0 || cy >= self.dims[1] as isize {
                    return;
                }
            }
        }
    }
}

/// Casts a fan of rays that share one horizontal direction `h` (the beams of one LiDAR
/// azimuth step, pitches given as (cos, sin)) against several scenes and the ground; the
/// grid is traversed once for the whole fan. `out[b]` receives the hit distance of beam b.
pub fn cast_fan(
    scenes: &[&Scene],
    o: V3,
    h: [f64; 2],
    pitches: &[(f64, f64)],
    tmax: f64,
    scratch: &mut Vec<(f64, u32)>,
    out: &mut [Option<f64>],
) {
    let top = scenes.iter().map(|s| s.top).fold(0.0f64, f64::max);
    // Per beam: the ground hit (if any) and the distance beyond which nothing can be hit.
    let mut limits = Vec::with_capacity(pitches.len());
    for (b, &(_, s)) in pitches.iter().enumerate() {
        let mut l = tmax;
        out[b] = None;
        if s < 0.0 && -o[2] / s < l {
            l = -o[2] / s;
            out[b] = Some(l);
        }
        if s > 0.0 {
            l = l.min(if o[2] < top { (top - o[2]) / s } else { 0.0 });
        }
        limits.push(l);
    }
    let hmax = pitches.iter().zip(&limits).map(|(&(c, _), &l)| l * c).fold(0.0f64, f64::max);
    for scene in scenes {
        scene.cells_along([o[0], o[1]], h, hmax, scratch);
        for (b, &(c, s)) in pitches.iter().enumerate() {
            if let Some(hit) = scene.first_hit(scratch, o, [c * h[0], c * h[1], s], limits[b]) {
                limits[b] = hit.t;
                out[b] = Some(hit.t);
            }
        }
    }
}

/// Nearest hit among several scenes (static world + per-visit transients) and the ground.
pub fn cast(scenes: &[&Scene], o: V3, d: V3, tmax: f64) -> Option<(Hit, usize)> {
    let mut limit = tmax;
    let mut best = None;
    if d[2] < 0.0 {
        let tg = -o[2] / d[2];
        if tg < limit {
            limit = tg;
            best = Some((Hit { t: tg, normal: [0.0, 0.0, 1.0], object: None }, usize::MAX));
        }
    }
    for (si, s) in scenes.iter().enumerate() {
        if let Some(h) = s.cast_objects(o, d, limit) {
            limit = h.t;
            best = Some((h, si));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(shape: Shape) -> Object {
        Object { shape, surface: Surface::Plain, albedo: [0.5; 3], id: 0 }
    }

    #[test]
    fn shapes_hit_where_expected() {
        let d = [1.0, 0.0, 0.0];
        let o = [0.0, 0.0, 1.0];
        let bx = Shape::Box { x: 10.0, y: 0.0, z0: 0.0, z1: 5.0, hx: 2.0, hy: 2.0, yaw: 0.0 };
        let (t, n) = intersect(&bx, o, d, 100.0).unwrap();
        assert!((t - 8.0).abs() < 1e-9 && (n[0] + 1.0).abs() < 1e-9);
        // Rotated by 45°: the corner faces the ray at 10 − 2√2.
        let rot = Shape::Box { x: 10.0, y: 0.0, z0: 0.0, z1: 5.0, hx: 2.0, hy: 2.0, yaw: std::f64::consts::FRAC_PI_4 };
        let (t, _) = intersect(&rot, o, d, 100.0).unwrap();
        assert!((t - (10.0 - 2.0 * 2f64.sqrt())).abs() < 1e-9, "{t}");
        let cyl = Shape::Cylinder { x: 5.0, y: 0.0, radius: 1.0, z0: 0.0, z1: 3.0 };
        assert!((intersect(&cyl, o, d, 100.0).unwrap().0 - 4.0).abs() < 1e-9);
        let ell = Shape::Ellipsoid { c: [6.0, 0.0, 1.0], r: [2.0, 1.0, 1.0] };
        assert!((intersect(&ell, o, d, 100.0).unwrap().0 - 4.0).abs() < 1e-9);
        // Roof: eaves at z=2 (±3 m), ridge at z=5. A horizontal ray at z=3.5 meets the slope
        // where the half-width is 3·(5−3.5)/3 = 1.5 → t = 10 − 1.5 along the local y axis.
        let roof = Shape::Prism { x: 0.0, y: 10.0, z0: 2.0, z1: 5.0, hx: 4.0, hy: 3.0, yaw: 0.0 };
        let (t, n) = intersect(&roof, [0.0, 0.0, 3.5], [0.0, 1.0, 0.0], 100.0).unwrap();
        assert!((t - 8.5).abs() < 1e-9 && n[1] < 0.0 && n[2] > 0.0, "{t} {n:?}");
        assert!(intersect(&roof, [0.0, 0.0, 5.5], [0.0, 1.0, 0.0], 100.0).is_none());
    }

    #[test]
    fn grid_traversal_finds_the_nearest_of_many() {
        // A row of pillars along x; brute force and the grid must agree for many rays.
        let objects: Vec<Object> = (0..40)
            .map(|i| {
                obj(Shape::Cylinder {
                    x: i as f64 * 3.7 - 60.0,
                    y: ((i * 7) % 11) as f64 - 5.0,
                    radius: 0.8,
                    z0: 0.0,
                    z1: 4.0,
                })
            })
            .collect();
        let scene = Scene::new(objects.clone(), 4.0);
        for k in 0..720 {
            let a = k as f64 * std::f64::consts::TAU / 720.0;
            let d = [a.cos() * 0.99, a.sin() * 0.99, 0.141];
            let len = dot(d, d).sqrt();
            let d = [d[0] / len, d[1] / len, d[2] / len];
            let o = [0.3, 0.1, 1.0];
            let brute = objects
                .iter()
                .filter_map(|ob| intersect(&ob.shape, o, d, 80.0).map(|h| h.0))
                .fold(f64::INFINITY, f64::min);
            let grid = scene.cast_objects(o, d, 80.0).map_or(f64::INFINITY, |h| h.t);
            assert!(
                (brute - grid).abs() < 1e-9 || (brute.is_infinite() && grid.is_infinite()),
                "ray {k}: {brute} vs {grid}"
            );
        }
    }

    #[test]
    fn a_fan_equals_its_rays_cast_one_by_one() {
        let mut objects = Vec::new();
        for i in 0..60 {
            let (x, y) = ((i * 37 % 61) as f64 - 30.0, (i * 53 % 59) as f64 - 29.0);
            let shape = match i % 4 {
                0 => {
                    Shape::Box { x, y, z0: 0.0, z1: 3.0 + (i % 7) as f64 * 4.0, hx: 2.0, hy: 3.0, yaw: i as f64 * 0.3 }
                }
                1 => Shape::Cylinder { x, y, radius: 0.5, z0: 0.0, z1: 6.0 },
                2 => Shape::Ellipsoid { c: [x, y, 5.0], r: [2.0, 3.0, 1.5] },
                _ => Shape::Prism { x, y, z0: 3.0, z1: 6.0, hx: 3.0, hy: 2.0, yaw: i as f64 * 0.7 },
            };
            objects.push(obj(shape));
        }
        let scene = Scene::new(objects, 8.0);
        let pitches: Vec<(f64, f64)> = (0..33)
            .map(|b| {
                let p = (-50.0 + b as f64 * 100.0 / 32.0f64).to_radians();
                (p.cos(), p.sin())
            })
            .collect();
        let o = [0.4, -0.7, 1.8];
        let mut scratch = Vec::new();
        let mut out = vec![None; pitches.len()];
        for k in 0..256 {
            let a = k as f64 / 256.0 * std::f64::consts::TAU;
            let h = [a.cos(), a.sin()];
            cast_fan(&[&scene], o, h, &pitches, 30.0, &mut scratch, &mut out);
            for (b, &(c, s)) in pitches.iter().enumerate() {
                let single = cast(&[&scene], o, [c * h[0], c * h[1], s], 30.0).map(|(hit, _)| hit.t);
                match (out[b], single) {
                    (Some(x), Some(y)) => assert!((x - y).abs() < 1e-9, "azimuth {k} beam {b}: {x} vs {y}"),
                    (x, y) => assert_eq!(x, y, "azimuth {k} beam {b}"),
                }
            }
        }
    }

    #[test]
    fn ground_is_hit_when_nothing_is_in_the_way() {
        let scene = Scene::new(vec![], 4.0);
        let d = [0.6, 0.0, -0.8];
        let (h, _) = cast(&[&scene], [0.0, 0.0, 1.8], d, 50.0).unwrap();
        assert!((h.t - 2.25).abs() < 1e-9 && h.object.is_none());
    }
}
