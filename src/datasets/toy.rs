//! `toy`: a tiny 2.5-D world of vertical pillars rendered analytically as range panoramas.
//!
//! It exists so the harness runs end to end with no download and no generator (tests, the
//! smoke protocol). It is not a benchmark: its numbers are labelled `toy` and mean nothing
//! about real data. The pixel convention is the spherical projection's (docs/formats.md):
//! column u looks along sensor yaw −atan2(y, x) = ((u + ½)/W·2 − 1)·π, row v at pitch
//! π/2 − (v + ½)·π/H, depth / max range, 0 for no return; column 0 faces backwards and
//! the heading is the middle column, as the projection formula puts yaw 0 there.
//!
//! Each domain has a style that changes its 3-D structure: `dense` (large tall blocks),
//! `sparse` (few thin poles and trees), `grid` (identical pillars on a regular lattice:
//! perceptual aliasing). Each trajectory has a reference visit and query visits with a
//! lateral offset, a phase shift, reversed direction (every second query visit) and
//! transient "cars". Every frame is a pure function of (seed, trajectory, visit, index).
use crate::data::{
    Dataset, DomainInfo, Frame, FrameId, FrameMeta, FrameShape, Split, TrajectoryInfo, VisitInfo, VisitRole,
};
use crate::error::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Sensor height above the ground, metres.
const SENSOR_HEIGHT_M: f64 = 1.8;

/// Configuration of a toy dataset entry in `datasets.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ToyConfig {
    pub seed: u64,
    /// Domain names, in the dataset's order.
    pub domains: Vec<String>,
    /// Style of each domain (`dense`, `sparse`, `grid`), cycled if shorter than `domains`.
    pub styles: Vec<String>,
    pub train_trajectories: usize,
    pub test_trajectories: usize,
    pub frames_per_visit: usize,
    /// Query visits per trajectory (besides the reference visit).
    pub query_visits: usize,
    /// Distance between consecutive frames, metres.
    pub spacing_m: f64,
    /// Lateral offset of query visits, metres.
    pub lateral_offset_m: f64,
    pub max_range_m: f64,
    /// Amplitude of the uniform range noise on returns (fraction of max range).
    pub noise: f64,
    pub channels: usize,
    pub height: usize,
    pub width: usize,
}

impl Default for ToyConfig {
    fn default() -> Self {
        ToyConfig {
            seed: 0,
            domains: vec!["area1".into(), "area2".into(), "area3".into()],
            styles: vec!["dense".into(), "sparse".into(), "grid".into()],
            train_trajectories: 2,
            test_trajectories: 1,
            frames_per_visit: 24,
            query_visits: 2,
            spacing_m: 2.0,
            lateral_offset_m: 1.0,
            max_range_m: 30.0,
            noise: 0.01,
            channels: 3,
            height: 32,
            width: 32,
        }
    }
}

impl ToyConfig {
    fn check(&self) -> std::result::Result<(), String> {
        if self.domains.is_empty() {
            return Err("`domains` must name at least one domain".into());
        }
        if self.styles.is_empty() {
            return Err("`styles` must not be empty".into());
        }
        if let Some(s) = self.styles.iter().find(|s| !["dense", "sparse", "grid"].contains(&s.as_str())) {
            return Err(format!("unknown style `{s}` (expected dense, sparse or grid)"));
        }
        if self.train_trajectories == 0 || self.frames_per_visit == 0 || self.query_visits == 0 {
            return Err("train_trajectories, frames_per_visit and query_visits must be ≥ 1".into());
        }
        if self.channels == 0 || self.height < 2 || self.width < 2 {
            return Err("frame size must be at least 1×2×2".into());
        }
        if !(self.spacing_m > 0.0 && self.max_range_m > 0.0 && self.noise >= 0.0) {
            return Err("spacing_m and max_range_m must be > 0, noise ≥ 0".into());
        }
        let mut names = self.domains.clone();
        names.sort();
        names.dedup();
        if names.len() != self.domains.len() {
            return Err("domain names must be unique".into());
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy)]
struct Pillar {
    x: f64,
    y: f64,
    radius: f64,
    height: f64,
}

/// Where a frame was taken: everything the renderer needs besides the world.
#[derive(Debug, Clone, Copy)]
struct Pose {
    x: f64,
    y: f64,
    yaw: f64,
}

struct ToyTrajectory {
    /// Static pillars of the trajectory's neighbourhood.
    world: Vec<Pillar>,
    /// Transient pillars ("cars") per visit.
    transients: Vec<Vec<Pillar>>,
    poses: Vec<Vec<Pose>>,
}

/// The toy dataset (see the module doc).
pub struct ToyDataset {
    name: String,
    config: ToyConfig,
    trajectories: Vec<TrajectoryInfo>,
    metas: Vec<FrameMeta>,
    worlds: Vec<ToyTrajectory>,
    /// For each frame id: (trajectory index, visit, index).
    locate: Vec<(usize, usize, usize)>,
}

fn path_y(x: f64, phase: f64) -> f64 {
    6.0 * (x / 20.0 + phase).sin()
}

fn path_heading(x: f64, phase: f64) -> f64 {
    (0.3 * (x / 20.0 + phase).cos()).atan()
}

fn build_world(style: &str, length: f64, phase: f64, rng: &mut ChaCha8Rng) -> Vec<Pillar> {
    let mut out = Vec::new();
    let (x0, x1) = (-30.0, length + 30.0);
    let off_road = |x: f64, y: f64, r: f64| (y - path_y(x, phase)).abs() > 4.0 + r;
    match style {
        "dense" => {
            let n = ((x1 - x0) * 0.35) as usize;
            while out.len() < n {
                let (x, y) = (rng.random_range(x0..x1), rng.random_range(-25.0..25.0));
                let radius = rng.random_range(1.5..5.0);
                if off_road(x, y, radius) {
                    out.push(Pillar { x, y, radius, height: rng.random_range(8.0..30.0) });
                }
            }
        }
        "sparse" => {
            let n = ((x1 - x0) * 0.15) as usize;
            while out.len() < n {
                let (x, y) = (rng.random_range(x0..x1), rng.random_range(-25.0..25.0));
                let radius = rng.random_range(0.2..1.2);
                if off_road(x, y, radius) {
                    out.push(Pillar { x, y, radius, height: rng.random_range(2.5..12.0) });
                }
            }
        }
        _ => {
            // grid: identical houses on both sides every 10 m, a few random ones.
            let mut x = x0;
            while x < x1 {
                for side in [-1.0, 1.0] {
                    let y = path_y(x, phase) + side * 8.0;
                    out.push(Pillar { x, y, radius: 2.0, height: 6.0 });
                }
                x += 10.0;
            }
            for _ in 0..((x1 - x0) * 0.02) as usize {
                let (x, y) = (rng.random_range(x0..x1), rng.random_range(-25.0..25.0));
                if off_road(x, y, 1.0) {
                    out.push(Pillar { x, y, radius: 0.8, height: rng.random_range(3.0..7.0) });
                }
            }
        }
    }
    out
}

impl ToyDataset {
    /// Builds the dataset's metadata and worlds (pixels are rendered on demand).
    pub fn new(name: &str, config: ToyConfig) -> Result<Self> {
        config.check().map_err(|message| Error::Dataset { dataset: name.into(), message })?;
        let mut trajectories = Vec::new();
        let mut worlds = Vec::new();
        let mut metas = Vec::new();
        let mut locate = Vec::new();
        let length = config.spacing_m * config.frames_per_visit as f64;
        for (d, domain) in config.domains.iter().enumerate() {
            let style = &config.styles[d % config.styles.len()];
            let n_traj = config.train_trajectories + config.test_trajectories;
            for t in 0..n_traj {
                let split = if t < config.train_trajectories { Split::Train } else { Split::Test };
                let tname = match split {
                    Split::Train => format!("{domain}-train{t}"),
                    Split::Test => format!("{domain}-test{}", t - config.train_trajectories),
                };
                let mut rng = ChaCha8Rng::seed_from_u64(
                    config.seed ^ (((d as u64) << 32) | t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                let phase = rng.random_range(0.0..2.0 * PI);
                let world = build_world(style, length, phase, &mut rng);
                // Each trajectory lives in its own region of the dataset's frame.
                let (ox, oy) = (d as f64 * 10_000.0, t as f64 * 1_000.0);
                let mut visits = Vec::new();
                let mut poses = Vec::new();
                let mut transients = Vec::new();
                for v in 0..=config.query_visits {
                    let reversed = v > 0 && v % 2 == 0;
                    let lateral = if v == 0 {
                        0.0
                    } else if v % 2 == 1 {
                        config.lateral_offset_m
                    } else {
                        -config.lateral_offset_m
                    };
                    let shift = if v == 0 { 0.0 } else { (0.37 * v as f64 * config.spacing_m) % config.spacing_m };
                    let mut vp = Vec::new();
                    let mut ids = Vec::new();
                    for i in 0..config.frames_per_visit {
                        let s = i as f64 * config.spacing_m + shift;
                        let x = if reversed { length - s } else { s };
                        let heading = path_heading(x, phase);
                        let y = path_y(x, phase) + lateral * heading.cos();
                        let yaw = if reversed { heading + PI } else { heading };
                        let id = FrameId(metas.len() as u32);
                        metas.push(FrameMeta {
                            id,
                            domain: domain.clone(),
                            trajectory: tname.clone(),
                            visit: v as u32,
                            index: i as u32,
                            position: [ox + x, oy + y, 0.0],
                            yaw,
                            timestamp: v as f64 * 1.0e4 + i as f64,
                        });
                        locate.push((worlds.len(), v, i));
                        vp.push(Pose { x, y, yaw });
                        ids.push(id);
                    }
                    let cars = (0..(length / 8.0) as usize)
                        .map(|_| {
                            let x = rng.random_range(0.0..length);
                            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                            Pillar { x, y: path_y(x, phase) + side * 3.2, radius: 1.0, height: 1.5 }
                        })
                        .collect();
                    transients.push(cars);
                    poses.push(vp);
                    visits.push(VisitInfo {
                        visit: v as u32,
                        role: if v == 0 { VisitRole::Reference } else { VisitRole::Query },
                        frames: ids,
                    });
                }
                trajectories.push(TrajectoryInfo { name: tname, domain: domain.clone(), split, visits });
                worlds.push(ToyTrajectory { world, transients, poses });
            }
        }
        Ok(ToyDataset { name: name.to_string(), config, trajectories, metas, worlds, locate })
    }

    fn render(&self, traj: &ToyTrajectory, visit: usize, pose: Pose, noise_seed: u64) -> Vec<f32> {
        let c = &self.config;
        let (h, w) = (c.height, c.width);
        let reach = c.max_range_m + 5.0;
        let pillars: Vec<&Pillar> = traj
            .world
            .iter()
            .chain(&traj.transients[visit])
            .filter(|p| (p.x - pose.x).hypot(p.y - pose.y) < reach + p.radius)
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(noise_seed);
        let mut plane = vec![0.0f32; h * w];
        let mut hits: Vec<(f64, f64)> = Vec::new();
        for u in 0..w {
            let yaw_img = ((u as f64 + 0.5) / w as f64 * 2.0 - 1.0) * PI;
            let theta = pose.yaw - yaw_img;
            let (dx, dy) = (theta.cos(), theta.sin());
            hits.clear();
            for p in &pillars {
                // Ray–circle intersection in the plane: |o + t·d − c|² = r².
                let (fx, fy) = (pose.x - p.x, pose.y - p.y);
                let b = fx * dx + fy * dy;
                let disc = b * b - (fx * fx + fy * fy - p.radius * p.radius);
                if disc >= 0.0 {
                    let t = -b - disc.sqrt();
                    if t > 0.0 {
                        hits.push((t, p.height));
                    }
                }
            }
            hits.sort_by(|a, b| a.0.total_cmp(&b.0));
            for v in 0..h {
                let pitch = PI / 2.0 - (v as f64 + 0.5) * PI / h as f64;
                let ground = if pitch < 0.0 { SENSOR_HEIGHT_M / (-pitch).tan() } else { f64::INFINITY };
                let mut range = None;
                for &(t, height) in &hits {
                    if t > ground {
                        break;
                    }
                    let z = SENSOR_HEIGHT_M + t * pitch.tan();
                    if (0.0..=height).contains(&z) {
                        range = Some(t / pitch.cos());
                        break;
                    }
                }
                if range.is_none() && ground.is_finite() {
                    range = Some(SENSOR_HEIGHT_M / (-pitch).sin());
                }
                if let Some(r) = range.filter(|&r| r <= c.max_range_m) {
                    let jitter = if c.noise > 0.0 { rng.random_range(-c.noise..=c.noise) } else { 0.0 };
                    plane[v * w + u] = ((r / c.max_range_m) + jitter).clamp(0.0, 1.0) as f32;
                }
            }
        }
        plane
    }
}

impl Dataset for ToyDataset {
    fn name(&self) -> &str {
        &self.name
    }

    fn frame_shape(&self) -> FrameShape {
        FrameShape { channels: self.config.channels, height: self.config.height, width: self.config.width }
    }

    fn domains(&self) -> Vec<DomainInfo> {
        self.config
            .domains
            .iter()
            .enumerate()
            .map(|(i, d)| DomainInfo { name: d.clone(), modality: "lidar".into(), stream_index: i })
            .collect()
    }

    fn trajectories(&self) -> &[TrajectoryInfo] {
        &self.trajectories
    }

    fn metas(&self) -> &[FrameMeta] {
        &self.metas
    }

    fn load_frame(&self, id: FrameId) -> Result<Frame> {
        let &(t, v, i) = self.locate.get(id.0 as usize).ok_or_else(|| Error::Dataset {
            dataset: self.name.clone(),
            message: format!("no frame with id {}", id.0),
        })?;
        let traj = &self.worlds[t];
        let noise_seed = self.config.seed.wrapping_mul(0xA24B_AED4_963E_E407) ^ id.0 as u64;
        let plane = self.render(traj, v, traj.poses[v][i], noise_seed);
        let shape = self.frame_shape();
        let data = (0..shape.channels).flat_map(|_| plane.iter().copied()).collect();
        Ok(Frame { meta: self.metas[id.0 as usize].clone(), shape, data })
    }

    fn config_fingerprint(&self) -> String {
        format!("toy v1 {}", toml::to_string(&self.config).unwrap_or_default())
    }
}
