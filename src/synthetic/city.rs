//! The areas of synthetic-city and the campus of synthetic-campus: procedural layouts whose
//! 3-D structure differs as in the paper (docs/synthetic.md).
//!
//! - `commercial` (City area1): 80 m blocks, tall buildings (15–60 m) close to the street,
//!   few trees, parked cars.
//! - `park` (City area2): open lawns with many trees of varied size, curved paths, few low
//!   pavilions.
//! - `residential` (City area3): identical small houses (3.5 m walls, pitched roofs to 7 m)
//!   at a regular 15 m pitch along every street, set back 20 m behind low picket fences, a
//!   front-yard tree at the same spot of about 60 % of the lots: highly repetitive
//!   (perceptual aliasing). Generator v1 had houses of random height 11 m from the street
//!   behind 1.2 m fences: training on area3 then re-taught area1's street-canyon structure
//!   and `netvlad` did not forget area1 at all (v2, with 2 m hedges, hardly more); v3 is this.
//! - `campus`: buildings of varied footprint and facade (blocks, L shapes, courtyards),
//!   trees, lamp posts along the paths.
use super::scene::{Object, Scene, Shape, Surface};
use super::world::{rng_for, Area, StreetGrid, Strip};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Grid cell size of the scenes' acceleration structure, metres.
const GRID_CELL_M: f64 = 8.0;

struct Builder {
    objects: Vec<Object>,
    lamps: Vec<[f64; 3]>,
    car_slots: Vec<[f64; 3]>,
}

impl Builder {
    fn push(&mut self, shape: Shape, surface: Surface, albedo: [f32; 3]) {
        let id = self.objects.len() as u32;
        self.objects.push(Object { shape, surface, albedo, id });
    }

    fn tree(&mut self, rng: &mut ChaCha8Rng, x: f64, y: f64, scale: f64) {
        let trunk_h = rng.random_range(1.8..3.5) * scale;
        let r = rng.random_range(1.5..4.5) * scale;
        let rz = r * rng.random_range(0.7..1.2);
        self.push(
            Shape::Cylinder { x, y, radius: 0.2 + 0.1 * scale, z0: 0.0, z1: trunk_h + rz * 0.5 },
            Surface::Bark,
            [0.35, 0.25, 0.15],
        );
        let g = rng.random_range(0.0..0.15) as f32;
        self.push(
            Shape::Ellipsoid { c: [x, y, trunk_h + rz * 0.8], r: [r, r * rng.random_range(0.8..1.2), rz] },
            Surface::Leaves,
            [0.15 + g, 0.38 + g, 0.12],
        );
    }

    fn lamp(&mut self, x: f64, y: f64) {
        self.push(Shape::Cylinder { x, y, radius: 0.12, z0: 0.0, z1: 5.0 }, Surface::Bark, [0.3, 0.3, 0.32]);
        self.lamps.push([x, y, 5.2]);
    }

    /// Lamps, trees and parking slots along every street of the grid.
    fn street_furniture(
        &mut self,
        rng: &mut ChaCha8Rng,
        grid: &StreetGrid,
        offset: f64,
        lamp_every: f64,
        tree_p: f64,
        car_offset: Option<f64>,
    ) {
        for s in grid.strips(0.0) {
            let (dx, dy) = (s.b[0] - s.a[0], s.b[1] - s.a[1]);
            let len = dx.hypot(dy);
            let (ux, uy) = (dx / len, dy / len);
            let yaw = uy.atan2(ux);
            for side in [-1.0, 1.0] {
                let (nx, ny) = (-uy * side, ux * side);
                let mut t = 12.0;
                while t < len - 12.0 {
                    let (px, py) = (s.a[0] + ux * t, s.a[1] + uy * t);
                    if (t / lamp_every).fract() < 6.0 / lamp_every {
                        self.lamp(px + nx * offset, py + ny * offset);
                    } else if rng.random_bool(tree_p) {
                        self.tree(rng, px + nx * offset, py + ny * offset, 0.7);
                    }
                    if let Some(co) = car_offset {
                        self.car_slots.push([px + nx * co, py + ny * co, yaw]);
                    }
                    t += 6.0;
                }
            }
        }
    }

    /// Identical trees every `every` metres on both sides of every street: an avenue, the
    /// park's repetitive near field.
    fn avenue(&mut self, grid: &StreetGrid, offset: f64, every: f64) {
        for s in grid.strips(0.0) {
            let (dx, dy) = (s.b[0] - s.a[0], s.b[1] - s.a[1]);
            let len = dx.hypot(dy);
            let (ux, uy) = (dx / len, dy / len);
            for side in [-1.0, 1.0] {
                let (nx, ny) = (-uy * side, ux * side);
                let mut t = 9.0;
                while t < len - 9.0 {
                    let (x, y) = (s.a[0] + ux * t + nx * offset, s.a[1] + uy * t + ny * offset);
                    self.push(
                        Shape::Cylinder { x, y, radius: 0.25, z0: 0.0, z1: 3.5 },
                        Surface::Bark,
                        [0.35, 0.25, 0.15],
                    );
                    self.push(
                        Shape::Ellipsoid { c: [x, y, 4.5], r: [2.6, 2.6, 2.2] },
                        Surface::Leaves,
                        [0.2, 0.42, 0.15],
                    );
                    t += every;
                }
            }
        }
    }

    fn finish(self, grid: StreetGrid, roads: Vec<Strip>, paths: Vec<Strip>, sidewalk_m: f64) -> Area {
        Area {
            scene: Scene::new(self.objects, GRID_CELL_M),
            lamps: self.lamps,
            roads,
            paths,
            sidewalk_m,
            car_slots: self.car_slots,
            grid,
        }
    }
}

const FACADES: [[f32; 3]; 6] =
    [[0.62, 0.58, 0.52], [0.45, 0.3, 0.25], [0.7, 0.7, 0.72], [0.35, 0.4, 0.5], [0.55, 0.45, 0.35], [0.8, 0.78, 0.7]];

/// Buildings along the four sides of a block, set back from the street centre lines.
fn frontage(
    b: &mut Builder,
    rng: &mut ChaCha8Rng,
    block: [f64; 4],
    front: f64,
    width: (f64, f64),
    depth: (f64, f64),
    height: (f64, f64),
) {
    let [x0, y0, x1, y1] = block;
    let sides: [([f64; 2], [f64; 2]); 4] = [
        ([x0, y0 + front], [1.0, 0.0]),
        ([x1 - front, y0], [0.0, 1.0]),
        ([x1, y1 - front], [-1.0, 0.0]),
        ([x0 + front, y1], [0.0, -1.0]),
    ];
    let len = x1 - x0 - 2.0 * front;
    for (start, dir) in sides {
        let inward = [-dir[1], dir[0]];
        let mut t = 0.0;
        while t < len {
            let w = rng.random_range(width.0..width.1).min(len - t);
            if w < 6.0 {
                break;
            }
            let d = rng.random_range(depth.0..depth.1);
            let setback = rng.random_range(0.0..2.0);
            let h = height.0 * (height.1 / height.0).powf(rng.random_range(0.0..1.0));
            let cx = start[0] + dir[0] * (t + w / 2.0) + inward[0] * (setback + d / 2.0);
            let cy = start[1] + dir[1] * (t + w / 2.0) + inward[1] * (setback + d / 2.0);
            let yaw = dir[1].atan2(dir[0]);
            b.push(
                Shape::Box { x: cx, y: cy, z0: 0.0, z1: h, hx: w / 2.0, hy: d / 2.0, yaw },
                Surface::Facade,
                FACADES[rng.random_range(0..FACADES.len())],
            );
            t += w + rng.random_range(0.0..4.0);
        }
    }
}

/// City area1: commercial.
pub fn commercial(seed: u64, origin: [f64; 2], blocks: usize) -> Area {
    let mut rng = rng_for(seed, &[0xA1]);
    let grid = StreetGrid { origin, block: 80.0, n: blocks };
    let mut b = Builder { objects: Vec::new(), lamps: Vec::new(), car_slots: Vec::new() };
    for blk in grid.blocks() {
        frontage(&mut b, &mut rng, blk, 10.0, (12.0, 30.0), (15.0, 28.0), (15.0, 60.0));
    }
    b.street_furniture(&mut rng, &grid, 8.5, 30.0, 0.15, Some(5.5));
    let roads = grid.strips(7.0);
    b.finish(grid, roads, Vec::new(), 3.0)
}

/// City area2: park.
pub fn park(seed: u64, origin: [f64; 2], blocks: usize) -> Area {
    let mut rng = rng_for(seed, &[0xA2]);
    let grid = StreetGrid { origin, block: 100.0, n: blocks };
    let mut b = Builder { objects: Vec::new(), lamps: Vec::new(), car_slots: Vec::new() };
    let mut paths = Vec::new();
    for blk in grid.blocks() {
        let [x0, y0, x1, y1] = blk;
        // A curved path across the lawn, as a chain of short strips.
        let phase = rng.random_range(0.0..std::f64::consts::TAU);
        let pts: Vec<[f64; 2]> = (0..=10)
            .map(|k| {
                let t = k as f64 / 10.0;
                [x0 + 10.0 + t * (x1 - x0 - 20.0), (y0 + y1) / 2.0 + 25.0 * (t * std::f64::consts::TAU + phase).sin()]
            })
            .collect();
        for w in pts.windows(2) {
            paths.push(Strip { a: w[0], b: w[1], half_width: 1.5 });
        }
        let trees = rng.random_range(25..45);
        for _ in 0..trees {
            let (x, y) = (rng.random_range(x0 + 9.0..x1 - 9.0), rng.random_range(y0 + 9.0..y1 - 9.0));
            if paths.iter().rev().take(10).all(|s| s.distance([x, y]) > 3.0) {
                let scale = rng.random_range(0.6..1.6);
                b.tree(&mut rng, x, y, scale);
            }
        }
        if rng.random_bool(0.4) {
            let (x, y) = (rng.random_range(x0 + 20.0..x1 - 20.0), rng.random_range(y0 + 20.0..y1 - 20.0));
            b.push(
                Shape::Box {
                    x,
                    y,
                    z0: 0.0,
                    z1: rng.random_range(3.5..6.0),
                    hx: rng.random_range(3.0..6.0),
                    hy: rng.random_range(2.5..5.0),
                    yaw: rng.random_range(0.0..std::f64::consts::PI),
                },
                Surface::Plain,
                [0.6, 0.55, 0.45],
            );
        }
    }
    b.street_furniture(&mut rng, &grid, 6.5, 36.0, 0.0, Some(4.0));
    b.avenue(&grid, 9.0, 11.0);
    let roads = grid.strips(5.0);
    b.finish(grid, roads, paths, 1.5)
}

/// City area3: residential (repetitive houses).
pub fn residential(seed: u64, origin: [f64; 2], blocks: usize) -> Area {
    let mut rng = rng_for(seed, &[0xA3]);
    let grid = StreetGrid { origin, block: 60.0, n: blocks };
    let mut b = Builder { objects: Vec::new(), lamps: Vec::new(), car_slots: Vec::new() };
    let walls = [[0.85, 0.82, 0.75], [0.75, 0.7, 0.6], [0.8, 0.8, 0.82]];
    let roofs = [[0.45, 0.2, 0.15], [0.3, 0.3, 0.32]];
    for blk in grid.blocks() {
        let [x0, y0, x1, y1] = blk;
        let sides: [([f64; 2], [f64; 2]); 4] =
            [([x0, y0], [1.0, 0.0]), ([x1, y0], [0.0, 1.0]), ([x1, y1], [-1.0, 0.0]), ([x0, y1], [0.0, -1.0])];
        for (start, dir) in sides {
            let inward = [-dir[1], dir[0]];
            let yaw = dir[1].atan2(dir[0]);
            let mut t = 12.0;
            while t <= 60.0 - 12.0 {
                let at = |along: f64, inw: f64| {
                    [start[0] + dir[0] * along + inward[0] * inw, start[1] + dir[1] * along + inward[1] * inw]
                };
                let c = at(t, 24.0);
                // Identical houses (aliasing): one wall and roof height everywhere.
                let (wall, total) = (3.5, 7.0);
                b.push(
                    Shape::Box { x: c[0], y: c[1], z0: 0.0, z1: wall, hx: 4.5, hy: 4.0, yaw },
                    Surface::Facade,
                    walls[rng.random_range(0..walls.len())],
                );
                b.push(
                    Shape::Prism { x: c[0], y: c[1], z0: wall, z1: total, hx: 4.8, hy: 4.4, yaw },
                    Surface::Roof,
                    roofs[rng.random_range(0..roofs.len())],
                );
                // A low picket fence along the street.
                let f = at(t, 8.5);
                b.push(
                    Shape::Box { x: f[0], y: f[1], z0: 0.0, z1: 0.8, hx: 6.0, hy: 0.05, yaw },
                    Surface::Plain,
                    [0.9, 0.9, 0.88],
                );
                // Front yards: a tree between fence and house, at the same spot of a lot.
                if rng.random_bool(0.6) {
                    let y = at(t + 5.0, 13.5);
                    b.tree(&mut rng, y[0], y[1], 0.8);
                }
                t += 15.0;
            }
        }
    }
    b.street_furniture(&mut rng, &grid, 6.5, 30.0, 0.0, Some(4.5));
    let roads = grid.strips(5.0);
    b.finish(grid, roads, Vec::new(), 2.0)
}

/// synthetic-campus: varied buildings, courtyards, trees and lamps along walkways.
pub fn campus(seed: u64, origin: [f64; 2], blocks: usize) -> Area {
    let mut rng = rng_for(seed, &[0xCA]);
    let grid = StreetGrid { origin, block: 70.0, n: blocks };
    let mut b = Builder { objects: Vec::new(), lamps: Vec::new(), car_slots: Vec::new() };
    for blk in grid.blocks() {
        let [x0, y0, x1, y1] = blk;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let color = FACADES[rng.random_range(0..FACADES.len())];
        let h = rng.random_range(8.0..25.0);
        match rng.random_range(0..4) {
            0 => {
                let (hx, hy) = (rng.random_range(10.0..22.0), rng.random_range(8.0..20.0));
                b.push(
                    Shape::Box { x: cx, y: cy, z0: 0.0, z1: h, hx, hy, yaw: rng.random_range(-0.3..0.3) },
                    Surface::Facade,
                    color,
                );
            }
            1 => {
                // L shape.
                b.push(
                    Shape::Box { x: cx - 8.0, y: cy, z0: 0.0, z1: h, hx: 6.0, hy: 20.0, yaw: 0.0 },
                    Surface::Facade,
                    color,
                );
                b.push(
                    Shape::Box { x: cx + 4.0, y: cy - 14.0, z0: 0.0, z1: h * 0.7, hx: 16.0, hy: 6.0, yaw: 0.0 },
                    Surface::Facade,
                    color,
                );
            }
            2 => {
                // Courtyard ring.
                for (dx, dy, hx, hy) in
                    [(0.0, 18.0, 22.0, 4.0), (0.0, -18.0, 22.0, 4.0), (18.0, 0.0, 4.0, 14.0), (-18.0, 0.0, 4.0, 14.0)]
                {
                    b.push(
                        Shape::Box { x: cx + dx, y: cy + dy, z0: 0.0, z1: h * 0.6, hx, hy, yaw: 0.0 },
                        Surface::Facade,
                        color,
                    );
                }
                b.tree(&mut rng, cx, cy, 1.2);
            }
            _ => {
                // Two pavilions and a lawn with trees.
                b.push(
                    Shape::Box { x: cx - 12.0, y: cy + 10.0, z0: 0.0, z1: h * 0.5, hx: 8.0, hy: 6.0, yaw: 0.4 },
                    Surface::Facade,
                    color,
                );
                b.push(
                    Shape::Box { x: cx + 12.0, y: cy - 10.0, z0: 0.0, z1: h * 0.4, hx: 7.0, hy: 9.0, yaw: -0.2 },
                    Surface::Facade,
                    color,
                );
                for _ in 0..6 {
                    let (x, y) = (rng.random_range(x0 + 8.0..x1 - 8.0), rng.random_range(y0 + 8.0..y1 - 8.0));
                    let scale = rng.random_range(0.6..1.3);
                    b.tree(&mut rng, x, y, scale);
                }
            }
        }
    }
    b.street_furniture(&mut rng, &grid, 5.0, 20.0, 0.35, None);
    let roads = grid.strips(3.0);
    b.finish(grid, Vec::new(), roads, 0.0)
}
