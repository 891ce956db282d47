//! `synthetic-city` and `synthetic-campus` as [`Dataset`]s: layout of trajectories and
//! visits, frame rendering, and the on-disk cache written by `bench gen`.
//!
//! Every frame is a pure function of (seed, trajectory, visit, index): the world, the
//! per-visit transients (cars, pedestrians), lighting and sensor noise are all drawn from
//! generators derived from those keys.
use super::city;
use super::scene::{Object, Scene, Shape, Surface};
use super::sensors::{camera_frame, lidar_frame, LidarConfig, Lighting};
use super::world::{parked_cars, rng_for, visit_poses, Area, Pose, VisitPlan};
use crate::data::{
    Dataset, DomainInfo, Frame, FrameId, FrameMeta, FrameShape, Split, TrajectoryInfo, VisitInfo, VisitRole,
};
use crate::error::{Error, Result};
use crate::projection::{DepthNormalization, Projection};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Version of the generator: bump whenever a frame's pixels would change.
pub const GENERATOR_VERSION: u32 = 3;

/// Which world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WorldKind {
    City,
    Campus,
}

/// Configuration of a synthetic world (a `datasets.toml` entry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyntheticConfig {
    pub seed: u64,
    /// Multiplies the number of trajectories (and grows the areas with √scale): 0.1 for
    /// tests, 1 for the default protocols, ≥ 10 towards paper scale.
    pub scale: f64,
    /// Train trajectories per City area / train routes of the campus.
    pub train_trajectories: usize,
    /// Held-out trajectories per City area / test routes of the campus.
    pub test_trajectories: usize,
    /// City only: query visits per trajectory besides the reference visit (the campus
    /// always has 8 visits: {day, night} × {forward, back} × 2).
    pub query_visits: usize,
    pub frames_per_visit: usize,
    pub spacing_m: f64,
    /// Query visits drive up to this far left or right of the reference line, metres.
    pub lateral_offset_m: f64,
    /// Query visits carry the sensor up to this much higher or lower than 1.8 m.
    pub height_jitter_m: f64,
    /// City only: every second query visit drives the route in the opposite direction.
    pub reversed_visits: bool,
    /// Probability that a parking slot holds a car in a given visit.
    pub car_occupancy: f64,
    /// Objects that differ between visits (bushes, bins, people, signs), per 100 m of
    /// route, 3–9 m beside it: the "small changes" knob of the calibration.
    pub clutter_per_100m: f64,
    /// Blocks per side of each area (0: the style's default).
    pub blocks: usize,
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub lidar: LidarConfig,
    pub normalization: DepthNormalization,
    /// Where `bench gen` writes rendered frames (relative to datasets.toml).
    pub cache_dir: PathBuf,
}

impl SyntheticConfig {
    /// Defaults of each world (docs/synthetic.md sizes).
    pub fn defaults(kind: WorldKind) -> Self {
        let city = kind == WorldKind::City;
        SyntheticConfig {
            seed: 1,
            scale: 1.0,
            train_trajectories: if city { 8 } else { 7 },
            test_trajectories: 3,
            query_visits: 2,
            frames_per_visit: 100,
            spacing_m: if city { 5.0 } else { 4.0 },
            lateral_offset_m: 1.5,
            height_jitter_m: 0.0,
            reversed_visits: true,
            car_occupancy: 0.6,
            clutter_per_100m: 8.0,
            blocks: 0,
            channels: 3,
            height: 64,
            width: 64,
            lidar: LidarConfig::default(),
            normalization: DepthNormalization::Fixed,
            cache_dir: PathBuf::from(".cache"),
        }
    }

    /// Parses a `datasets.toml` entry over the world's defaults.
    pub fn from_table(kind: WorldKind, table: toml::Table) -> std::result::Result<Self, String> {
        let mut base = toml::Table::try_from(Self::defaults(kind)).map_err(|e| e.to_string())?;
        for (k, v) in table {
            match (base.get_mut(&k), v) {
                (Some(toml::Value::Table(b)), toml::Value::Table(over)) => b.extend(over),
                (_, v) => {
                    base.insert(k, v);
                }
            }
        }
        let cfg: Self = base.try_into().map_err(|e: toml::de::Error| e.message().to_string())?;
        cfg.check()?;
        Ok(cfg)
    }

    fn check(&self) -> std::result::Result<(), String> {
        self.lidar.check()?;
        if !(self.scale > 0.0 && self.scale.is_finite()) {
            return Err("scale must be > 0".into());
        }
        if self.train_trajectories == 0 || self.frames_per_visit < 2 || self.query_visits == 0 {
            return Err("train_trajectories ≥ 1, query_visits ≥ 1 and frames_per_visit ≥ 2 are required".into());
        }
        if !(self.spacing_m > 0.0 && self.lateral_offset_m >= 0.0 && (0.0..=1.0).contains(&self.car_occupancy)) {
            return Err("spacing_m > 0, lateral_offset_m ≥ 0 and car_occupancy in [0, 1] are required".into());
        }
        if self.channels == 0 || self.height < 2 || self.width < 2 {
            return Err("frame size must be at least 1×2×2".into());
        }
        Ok(())
    }

    fn scaled(&self, n: usize) -> usize {
        ((n as f64 * self.scale).round() as usize).max(1)
    }
}

/// What a frame is rendered with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sensor {
    Lidar,
    Camera(Lighting),
}

/// Render plan of one visit.
pub(crate) struct VisitRender {
    pub area: usize,
    pub sensor: Sensor,
    pub poses: Vec<Pose>,
    /// Index into `transients`.
    pub transients: usize,
    /// Mixed into the per-frame noise seed.
    pub key: u64,
}

/// Where rendered frames are stored (the on-disk cache of `bench gen`, `cache::Cache`):
/// the dataset reads a frame from it instead of rendering it. Defined here so that the
/// dataset does not depend on the cache module (the cache depends on the dataset).
pub trait StoredFrames: Send + Sync {
    /// Frame `id` with the dataset's `shape` (`dataset` names it in errors).
    fn read(&self, shape: FrameShape, dataset: &str, id: FrameId) -> Result<Vec<f32>>;
}

/// A synthetic world as a dataset.
pub struct SyntheticDataset {
    name: String,
    kind: WorldKind,
    config: SyntheticConfig,
    pub(crate) areas: Vec<Area>,
    area_domains: Vec<String>,
    domains: Vec<DomainInfo>,
    trajectories: Vec<TrajectoryInfo>,
    metas: Vec<FrameMeta>,
    pub(crate) transients: Vec<Scene>,
    pub(crate) visits: Vec<VisitRender>,
    /// For each frame: (index into `visits`, index in the visit).
    pub(crate) locate: Vec<(usize, usize)>,
    lidar_dirs: Vec<[f64; 3]>,
    lidar_pixels: Vec<u32>,
    pub(crate) cache: Option<Box<dyn StoredFrames>>,
    base_dir: PathBuf,
    /// Hash of a few rendered probe frames: part of the cache key, so any change of the
    /// generator's code that changes pixels also changes the key (even if
    /// `GENERATOR_VERSION` was not bumped).
    probe: String,
}

/// Objects that differ between visits, beside a route: people, bushes, bins, sign posts.
fn clutter(poly: &[[f64; 2]], seed: u64, key: u64, per_100m: f64, id_base: u32) -> Vec<Object> {
    let mut rng = rng_for(seed, &[0x9ED, key]);
    let total = super::world::polyline_length(poly);
    let n = (total / 100.0 * per_100m).round() as usize;
    (0..n)
        .map(|k| {
            let p = super::world::along(poly, rng.random_range(0.0..total));
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let off = side * rng.random_range(3.0..9.0);
            let (x, y) = (p.x + off * p.yaw.sin(), p.y - off * p.yaw.cos());
            let shade = rng.random_range(0.2f32..0.8);
            let (shape, surface, albedo) = match rng.random_range(0..4) {
                0 => (
                    Shape::Cylinder { x, y, radius: 0.3, z0: 0.0, z1: rng.random_range(1.6..1.9) },
                    Surface::Car,
                    [shade, 0.3, 0.5],
                ),
                1 => {
                    let r = rng.random_range(0.6..1.5);
                    (Shape::Ellipsoid { c: [x, y, r * 0.7], r: [r, r, r * 0.8] }, Surface::Leaves, [0.2, 0.4, 0.15])
                }
                2 => (
                    Shape::Box { x, y, z0: 0.0, z1: 1.1, hx: 0.35, hy: 0.35, yaw: rng.random_range(0.0..3.0) },
                    Surface::Plain,
                    [0.2, shade, 0.25],
                ),
                _ => (Shape::Cylinder { x, y, radius: 0.06, z0: 0.0, z1: 2.6 }, Surface::Bark, [0.7, 0.7, 0.7]),
            };
            Object { shape, surface, albedo, id: id_base + k as u32 }
        })
        .collect()
}

impl SyntheticDataset {
    /// Builds the world's layout (frames render lazily or come from the cache).
    pub fn new(name: &str, kind: WorldKind, config: SyntheticConfig, base_dir: &Path) -> Result<Self> {
        let err = |m: String| Error::Dataset { dataset: name.into(), message: m };
        config.check().map_err(err)?;
        let grow = config.scale.sqrt().max(1.0);
        let blocks =
            |default: usize| if config.blocks > 0 { config.blocks } else { ((default as f64) * grow).round() as usize };
        let (areas, area_domains): (Vec<Area>, Vec<String>) = match kind {
            WorldKind::City => (
                vec![
                    city::commercial(config.seed, [0.0, 0.0], blocks(5)),
                    city::park(config.seed, [10_000.0, 0.0], blocks(4)),
                    city::residential(config.seed, [20_000.0, 0.0], blocks(6)),
                ],
                vec!["area1".into(), "area2".into(), "area3".into()],
            ),
            WorldKind::Campus => (vec![city::campus(config.seed, [0.0, 0.0], blocks(5))], vec!["campus".into()]),
        };
        let mut ds = SyntheticDataset {
            name: name.to_string(),
            kind,
            config,
            areas,
            area_domains,
            domains: Vec::new(),
            trajectories: Vec::new(),
            metas: Vec::new(),
            transients: Vec::new(),
            visits: Vec::new(),
            locate: Vec::new(),
            lidar_dirs: Vec::new(),
            lidar_pixels: Vec::new(),
            cache: None,
            base_dir: base_dir.to_path_buf(),
            probe: String::new(),
        };
        ds.lidar_dirs = ds.config.lidar.directions();
        ds.lidar_pixels = super::sensors::direction_pixels(&ds.projection(), &ds.lidar_dirs);
        match kind {
            WorldKind::City => ds.layout_city(),
            WorldKind::Campus => ds.layout_campus(),
        }
        ds.probe = ds.probe_hash()?;
        Ok(ds)
    }

    fn plan(&self, rng: &mut rand_chacha::ChaCha8Rng, reference: bool, reversed: bool) -> VisitPlan {
        use super::sensors::SENSOR_HEIGHT_M;
        if reference {
            return VisitPlan { lateral: 0.0, phase: 0.0, reversed: false, sensor_height: SENSOR_HEIGHT_M };
        }
        let (l, j) = (self.config.lateral_offset_m, self.config.height_jitter_m);
        VisitPlan {
            lateral: if l > 0.0 { rng.random_range(-l..=l) } else { 0.0 },
            phase: rng.random_range(0.0..self.config.spacing_m),
            reversed,
            sensor_height: SENSOR_HEIGHT_M + if j > 0.0 { rng.random_range(-j..=j) } else { 0.0 },
        }
    }

    /// Adds one trajectory with its visits; `visits` = (plan, role, sensor, transient scene).
    #[allow(clippy::too_many_arguments)]
    fn add_trajectory(
        &mut self,
        name: String,
        domain: &str,
        split: Split,
        area: usize,
        poly: &[[f64; 2]],
        key_base: u64,
        visits: Vec<(u32, VisitPlan, VisitRole, Sensor, usize)>,
    ) {
        let mut infos = Vec::new();
        for (v, plan, role, sensor, transients) in visits {
            let poses = visit_poses(poly, self.config.frames_per_visit, self.config.spacing_m, plan);
            let vi = self.visits.len();
            let key = key_base << 8 | v as u64;
            let mut ids = Vec::new();
            for (i, p) in poses.iter().enumerate() {
                let id = FrameId(self.metas.len() as u32);
                self.metas.push(FrameMeta {
                    id,
                    domain: domain.to_string(),
                    trajectory: name.clone(),
                    visit: v,
                    index: i as u32,
                    position: [p.x, p.y, 0.0],
                    yaw: p.yaw,
                    timestamp: v as f64 * 1.0e5 + i as f64,
                });
                self.locate.push((vi, i));
                ids.push(id);
            }
            self.visits.push(VisitRender { area, sensor, poses, transients, key });
            infos.push(VisitInfo { visit: v, role, frames: ids });
        }
        self.trajectories.push(TrajectoryInfo { name, domain: domain.to_string(), split, visits: infos });
    }

    fn route(&self, area: usize, tag: u64) -> Vec<[f64; 2]> {
        let mut rng = rng_for(self.config.seed, &[0x2047E, area as u64, tag]);
        let length = (self.config.frames_per_visit as f64 + 4.0) * self.config.spacing_m;
        self.areas[area].grid.random_walk(&mut rng, length)
    }

    /// Cars in the slots within 40 m of a route, for one visit.
    fn cars_near(&self, area: usize, poly: &[[f64; 2]], key: u64) -> Scene {
        let a = &self.areas[area];
        let near = |s: &[f64; 3]| {
            poly.windows(2)
                .any(|w| super::world::Strip { a: w[0], b: w[1], half_width: 0.0 }.distance([s[0], s[1]]) < 40.0)
        };
        let slots: Vec<[f64; 3]> = a.car_slots.iter().copied().filter(near).collect();
        let mut objects = parked_cars(&slots, self.config.seed, key, self.config.car_occupancy, 1 << 24);
        objects.extend(clutter(poly, self.config.seed, key, self.config.clutter_per_100m, 1 << 25));
        Scene::new(objects, 8.0)
    }

    fn layout_city(&mut self) {
        let (ntrain, ntest) =
            (self.config.scaled(self.config.train_trajectories), self.config.scaled(self.config.test_trajectories));
        for area in 0..self.areas.len() {
            let domain = self.area_domains[area].clone();
            self.domains.push(DomainInfo { name: domain.clone(), modality: "lidar".into(), stream_index: area });
            for t in 0..ntrain + ntest {
                let split = if t < ntrain { Split::Train } else { Split::Test };
                let name = match split {
                    Split::Train => format!("{domain}-train{t:02}"),
                    Split::Test => format!("{domain}-test{:02}", t - ntrain),
                };
                let poly = self.route(area, t as u64);
                let mut rng = rng_for(self.config.seed, &[0x715, area as u64, t as u64]);
                let mut visits = Vec::new();
                for v in 0..=self.config.query_visits as u32 {
                    let reversed = self.config.reversed_visits && v > 0 && v % 2 == 0;
                    let plan = self.plan(&mut rng, v == 0, reversed);
                    let tkey = ((area as u64) << 40) | ((t as u64) << 16) | v as u64;
                    self.transients.push(self.cars_near(area, &poly, tkey));
                    let role = if v == 0 { VisitRole::Reference } else { VisitRole::Query };
                    visits.push((v, plan, role, Sensor::Lidar, self.transients.len() - 1));
                }
                let key_base = ((area as u64) << 20) | t as u64;
                self.add_trajectory(name, &domain, split, area, &poly, key_base, visits);
            }
        }
    }

    fn layout_campus(&mut self) {
        let (ntrain, ntest) =
            (self.config.scaled(self.config.train_trajectories), self.config.scaled(self.config.test_trajectories));
        for (i, d) in ["lidar", "day", "night"].iter().enumerate() {
            self.domains.push(DomainInfo {
                name: d.to_string(),
                modality: if i == 0 { "lidar" } else { "rgb" }.into(),
                stream_index: i,
            });
        }
        for r in 0..ntrain + ntest {
            let split = if r < ntrain { Split::Train } else { Split::Test };
            let poly = self.route(0, r as u64);
            let mut rng = rng_for(self.config.seed, &[0xCA715, r as u64]);
            // Visit v: lighting v / 4 (day, night), direction (v / 2) % 2 (forward, back), repeat v % 2.
            let mut plans = Vec::new();
            for v in 0..8u32 {
                let reference = v == 0;
                plans.push(self.plan(&mut rng, reference, (v / 2) % 2 == 1));
                let key = ((r as u64) << 16) | v as u64;
                let objects = clutter(&poly, self.config.seed, key, self.config.clutter_per_100m, 1 << 24);
                self.transients.push(Scene::new(objects, 8.0));
            }
            let base = self.transients.len() - 8;
            let seed = self.config.seed;
            let sun = move |v: u32| {
                let mut srng = rng_for(seed, &[0x5E1, r as u64, v as u64]);
                let (el, az) =
                    (rng_range(&mut srng, 35.0, 55.0).to_radians(), rng_range(&mut srng, 100.0, 160.0).to_radians());
                [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
            };
            let lighting = |v: u32| {
                if v < 4 {
                    Lighting::Day { sun: sun(v) }
                } else {
                    Lighting::Night { windows_key: ((r as u64) << 8) | v as u64 }
                }
            };
            let role = |v: u32, reference: u32| if v == reference { VisitRole::Reference } else { VisitRole::Query };
            let lidar = (0..8).map(|v| (v, plans[v as usize], role(v, 0), Sensor::Lidar, base + v as usize)).collect();
            self.add_trajectory(format!("lidar-route{r:02}"), "lidar", split, 0, &poly, r as u64, lidar);
            let day = (0..4)
                .map(|v| (v, plans[v as usize], role(v, 0), Sensor::Camera(lighting(v)), base + v as usize))
                .collect();
            self.add_trajectory(format!("day-route{r:02}"), "day", split, 0, &poly, r as u64, day);
            let night = (4..8)
                .map(|v| (v, plans[v as usize], role(v, 4), Sensor::Camera(lighting(v)), base + v as usize))
                .collect();
            self.add_trajectory(format!("night-route{r:02}"), "night", split, 0, &poly, r as u64, night);
        }
    }

    /// SHA-256 of the middle frame of the first visit of each (area, sensor).
    fn probe_hash(&self) -> Result<String> {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let mut seen: Vec<(usize, std::mem::Discriminant<Sensor>)> = Vec::new();
        for (vi, v) in self.visits.iter().enumerate() {
            let kind = (v.area, std::mem::discriminant(&v.sensor));
            if seen.contains(&kind) {
                continue;
            }
            seen.push(kind);
            let i = v.poses.len() / 2;
            let id = self.locate.iter().position(|&(a, b)| a == vi && b == i).map(|p| FrameId(p as u32));
            if let Some(id) = id {
                for x in self.render(id)? {
                    h.update(x.to_le_bytes());
                }
            }
        }
        Ok(h.finalize().iter().take(8).map(|b| format!("{b:02x}")).collect())
    }

    /// The world's configuration.
    pub fn config(&self) -> &SyntheticConfig {
        &self.config
    }

    /// Which world this is.
    pub fn kind(&self) -> WorldKind {
        self.kind
    }

    /// Directory `cache_dir` is relative to.
    pub fn base_dir(&self) -> &Path {
        &self.base_dir
    }

    /// Renders one frame (ignores the cache): the reference implementation of its pixels.
    pub fn render(&self, id: FrameId) -> Result<Vec<f32>> {
        self.render_with(id, None)
    }

    /// Renders a frame's pose and visit with another sensor (`None`: its own).
    pub fn render_with(&self, id: FrameId, sensor: Option<Sensor>) -> Result<Vec<f32>> {
        let &(vi, i) = self.locate.get(id.0 as usize).ok_or_else(|| Error::Dataset {
            dataset: self.name.clone(),
            message: format!("no frame with id {}", id.0),
        })?;
        let v = &self.visits[vi];
        let sensor = sensor.unwrap_or(v.sensor);
        let area = &self.areas[v.area];
        let scenes = [&area.scene, &self.transients[v.transients]];
        let noise_seed = self.noise_seed(vi, i);
        let c = &self.config;
        Ok(match sensor {
            Sensor::Lidar => lidar_frame(
                &c.lidar,
                &self.lidar_dirs,
                &self.lidar_pixels,
                &self.projection(),
                &scenes,
                v.poses[i],
                noise_seed,
                c.channels,
            ),
            Sensor::Camera(lighting) => {
                let rgb = camera_frame(area, &scenes, v.poses[i], lighting, c.height, c.width, noise_seed);
                rgb_to_channels(rgb, c.channels, c.height * c.width)
            }
        })
    }

    /// The spherical projection of this world's LiDAR frames.
    pub fn projection(&self) -> Projection {
        let c = &self.config;
        Projection { height: c.height, width: c.width, max_range: c.lidar.max_range_m, normalization: c.normalization }
    }

    /// The LiDAR point cloud of a frame (sensor frame), whatever its domain's sensor.
    pub fn lidar_points(&self, id: FrameId) -> Vec<[f32; 3]> {
        let (vi, i) = self.locate[id.0 as usize];
        let v = &self.visits[vi];
        let scenes = [&self.areas[v.area].scene, &self.transients[v.transients]];
        super::sensors::lidar_points(&self.config.lidar, &self.lidar_dirs, &scenes, v.poses[i], self.noise_seed(vi, i))
    }

    fn noise_seed(&self, vi: usize, i: usize) -> u64 {
        super::world::splitmix(self.config.seed ^ (self.visits[vi].key << 20) ^ i as u64)
    }

    /// The sensor of a frame.
    pub fn sensor_of(&self, id: FrameId) -> Sensor {
        self.visits[self.locate[id.0 as usize].0].sensor
    }

    /// Frame counts per visit file: (file name, frame ids), the unit of the cache.
    pub fn visit_files(&self) -> Vec<(String, Vec<FrameId>)> {
        self.trajectories
            .iter()
            .flat_map(|t| t.visits.iter().map(move |v| (format!("{}__v{}.f32", t.name, v.visit), v.frames.clone())))
            .collect()
    }

    /// The area a trajectory's frames were rendered in.
    pub fn visits_area(&self, t: &TrajectoryInfo) -> Option<usize> {
        let id = t.visits.first()?.frames.first()?;
        Some(self.visits[self.locate[id.0 as usize].0].area)
    }

    /// Attaches an opened cache (`cache::ensure`): frames are read from it from now on.
    pub(crate) fn set_cache(&mut self, cache: Box<dyn StoredFrames>) {
        self.cache = Some(cache);
    }
}

fn rng_range(rng: &mut rand_chacha::ChaCha8Rng, a: f64, b: f64) -> f64 {
    rng.random_range(a..b)
}

/// RGB → the dataset's channel count (grey when 1 channel, RGB repeated past 3).
fn rgb_to_channels(rgb: Vec<f32>, channels: usize, plane: usize) -> Vec<f32> {
    if channels == 3 {
        return rgb;
    }
    let grey: Vec<f32> = (0..plane).map(|p| (rgb[p] + rgb[plane + p] + rgb[2 * plane + p]) / 3.0).collect();
    if channels == 1 {
        return grey;
    }
    (0..channels).flat_map(|c| if c < 3 { rgb[c * plane..(c + 1) * plane].to_vec() } else { grey.clone() }).collect()
}

impl Dataset for SyntheticDataset {
    fn name(&self) -> &str {
        &self.name
    }

    fn frame_shape(&self) -> FrameShape {
        FrameShape { channels: self.config.channels, height: self.config.height, width: self.config.width }
    }

    fn domains(&self) -> Vec<DomainInfo> {
        self.domains.clone()
    }

    fn trajectories(&self) -> &[TrajectoryInfo] {
        &self.trajectories
    }

    fn metas(&self) -> &[FrameMeta] {
        &self.metas
    }

    fn load_frame(&self, id: FrameId) -> Result<Frame> {
        let data = match &self.cache {
            Some(c) => c.read(self.frame_shape(), self.name(), id)?,
            None => self.render(id)?,
        };
        Ok(Frame { meta: self.metas[id.0 as usize].clone(), shape: self.frame_shape(), data })
    }

    fn config_fingerprint(&self) -> String {
        let mut cfg = self.config.clone();
        cfg.cache_dir = PathBuf::new();
        format!(
            "{:?} generator v{GENERATOR_VERSION} probe {} {}",
            self.kind,
            self.probe,
            toml::to_string(&cfg).unwrap_or_default()
        )
    }
}
