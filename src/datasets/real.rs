//! What every real-dataset loader shares: the options common to all kinds, frame sources
//! (a point-cloud file, a crop of a global map, an image), the projected-frame cache, the
//! scan that finds bad files before a run (`skip_bad`), and [`RealDataset`], the
//! [`Dataset`] the loaders build.
//!
//! Loading is lazy: opening a dataset reads only the layout (folders, pose files, gt.csv);
//! pixels are made on demand. A run first *prepares* the dataset: every frame is loaded in
//! parallel (one global map in memory at a time), projected, and written to the cache
//! `<cache_dir>/<entry>/<key>.f32`, keyed by the SHA-256 of the source file's content, the
//! projection parameters and (for crops) the pose, so a second run reads 64×64 frames
//! instead of re-projecting clouds. File hashes are kept in `<cache_dir>/<entry>/hashes.tsv`
//! with the size and modification time they were computed at: while those are unchanged a
//! second run does not even read the source file of a cached frame (nor load a global map).
//! Processes that prepare one entry at once (the shards or lanes of a protocol started
//! together) take turns on the lock `<cache_dir>/<entry>/.lock`, so the first projects
//! every frame and the others read its cache. Bad files found by the scan stop the run
//! with an error naming them, or with `skip_bad = true` are left out of the manifest and
//! listed.
use crate::data::{
    Dataset, DomainInfo, Frame, FrameId, FrameMeta, FrameShape, Split, TrajectoryInfo, VisitInfo, VisitRole,
};
use crate::error::{Error, Result};
use crate::formats::poses::Rigid;
use crate::formats::{self, FormatError, NonFinite, PointCloud};
use crate::output::sha256_hex;
use crate::projection::{DepthNormalization, Projection};
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// Version of the frame-making code: part of every cache key.
const LOADER_VERSION: &str = "real-frames v1";

/// Options every real-dataset kind takes (besides its own), with their defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Common {
    /// Dataset root, resolved against the directory of `datasets.toml`.
    pub root: PathBuf,
    /// Leave bad files out (and list them) instead of stopping with an error.
    pub skip_bad: bool,
    pub non_finite: NonFinite,
    /// Frame size (channels are always 3: range replicated, or RGB).
    pub height: usize,
    pub width: usize,
    /// Spherical projection: points farther than this are dropped (docs/formats.md: 30 m).
    pub max_range_m: f64,
    pub normalization: DepthNormalization,
    /// Where projected frames are cached; `""` turns the cache off.
    pub cache_dir: PathBuf,
    /// A miniature written by `bench mini` (reports label its results synthetic).
    pub miniature: bool,
}

/// Keys of [`Common`] in a dataset entry.
const COMMON_KEYS: &[&str] =
    &["root", "skip_bad", "non_finite", "height", "width", "max_range_m", "normalization", "cache_dir", "miniature"];

impl Common {
    /// Takes the common keys out of `table` (the rest is the kind's own configuration).
    pub fn take(table: &mut toml::Table, base: &Path) -> std::result::Result<Common, String> {
        let mut t = toml::Table::new();
        for k in COMMON_KEYS {
            if let Some(v) = table.remove(*k) {
                t.insert(k.to_string(), v);
            }
        }
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Raw {
            root: Option<PathBuf>,
            #[serde(default)]
            skip_bad: bool,
            #[serde(default)]
            non_finite: NonFinite,
            height: Option<usize>,
            width: Option<usize>,
            max_range_m: Option<f64>,
            #[serde(default)]
            normalization: DepthNormalization,
            cache_dir: Option<PathBuf>,
            #[serde(default)]
            miniature: bool,
        }
        let raw: Raw = t.try_into().map_err(|e: toml::de::Error| e.message().to_string())?;
        let root = raw.root.ok_or("missing `root` (the folder of the dataset)")?;
        let root = if root.is_absolute() { root } else { base.join(root) };
        let cache_dir = match raw.cache_dir {
            Some(p) if p.as_os_str().is_empty() => PathBuf::new(),
            Some(p) if p.is_absolute() => p,
            Some(p) => base.join(p),
            None => base.join(".cache").join("frames"),
        };
        let (height, width) = (raw.height.unwrap_or(64), raw.width.unwrap_or(64));
        if !(2..=4096).contains(&height) || !(2..=4096).contains(&width) {
            return Err(format!("height and width must be in 2..=4096 (got {height}×{width})"));
        }
        let max_range_m = raw.max_range_m.unwrap_or(30.0);
        if !(max_range_m > 0.0 && max_range_m.is_finite()) {
            return Err("max_range_m must be a positive number".into());
        }
        Ok(Common {
            root,
            skip_bad: raw.skip_bad,
            non_finite: raw.non_finite,
            height,
            width,
            max_range_m,
            normalization: raw.normalization,
            cache_dir,
            miniature: raw.miniature,
        })
    }

    /// The spherical projection these options describe.
    pub fn projection(&self) -> Projection {
        Projection {
            height: self.height,
            width: self.width,
            max_range: self.max_range_m,
            normalization: self.normalization,
        }
    }

    /// `root/rel`, or an error naming it when it does not exist.
    pub fn require(&self, rel: &str) -> std::result::Result<PathBuf, String> {
        let p = self.root.join(rel);
        if p.exists() {
            Ok(p)
        } else {
            Err(format!(
                "{} does not exist (expected by the layout in docs/real-data.md; is `root` right?)",
                p.display()
            ))
        }
    }
}

/// Point-cloud file encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudFormat {
    Pcd,
    KittiBin,
}

/// Where the pixels of one frame come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A point-cloud file; `to_sensor` moves its points into the sensor frame first.
    Cloud { path: PathBuf, format: CloudFormat, to_sensor: Option<Rigid> },
    /// The points of global map `map` within `radius_m` of the pose, moved into its frame.
    Crop { map: usize, pose: Rigid, radius_m: f64 },
    /// An image file, resampled to the frame size by area averaging.
    Image { path: PathBuf },
}

impl Source {
    /// The file this frame is read from (the map's file for crops).
    pub fn file<'a>(&'a self, maps: &'a [GlobalMap]) -> &'a Path {
        match self {
            Source::Cloud { path, .. } | Source::Image { path } => path,
            Source::Crop { map, .. } => &maps[*map].path,
        }
    }
}

/// A global point-cloud map (ALITA's CloudGlobal.pcd), loaded once when a frame needs it.
pub struct GlobalMap {
    pub path: PathBuf,
    loaded: OnceLock<std::result::Result<Arc<MapIndex>, FormatError>>,
}

impl GlobalMap {
    pub fn new(path: PathBuf) -> Self {
        GlobalMap { path, loaded: OnceLock::new() }
    }
}

/// Points of a map bucketed on an x–y grid, for fast crops.
pub struct MapIndex {
    points: Vec<[f32; 3]>,
    cell: f64,
    grid: HashMap<(i64, i64), Vec<u32>>,
}

impl MapIndex {
    fn new(points: Vec<[f32; 3]>, cell: f64) -> Self {
        let mut grid: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            grid.entry(((p[0] as f64 / cell).floor() as i64, (p[1] as f64 / cell).floor() as i64))
                .or_default()
                .push(i as u32);
        }
        MapIndex { points, cell, grid }
    }

    /// Points within `r` (3-D) of `c`, in the map's frame.
    pub fn crop(&self, c: [f64; 3], r: f64) -> Vec<[f32; 3]> {
        let k = (r / self.cell).ceil() as i64;
        let (cx, cy) = ((c[0] / self.cell).floor() as i64, (c[1] / self.cell).floor() as i64);
        let mut out = Vec::new();
        for dx in -k..=k {
            for dy in -k..=k {
                if let Some(b) = self.grid.get(&(cx + dx, cy + dy)) {
                    for &i in b {
                        let p = self.points[i as usize];
                        let d2: f64 = (0..3).map(|a| (p[a] as f64 - c[a]).powi(2)).sum();
                        if d2 <= r * r {
                            out.push(p);
                        }
                    }
                }
            }
        }
        out
    }
}

/// One frame before ids are assigned: where it sits in the dataset and where its pixels are.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub domain: String,
    pub trajectory: String,
    pub split: Split,
    pub visit: u32,
    pub role: VisitRole,
    pub position: [f64; 3],
    pub yaw: f64,
    pub timestamp: f64,
    pub source: Source,
    /// Image-pairs only: names of the reference files this query matches (gt.csv).
    pub matches: Vec<String>,
    /// Name by which gt.csv refers to this frame (image-pairs), else empty.
    pub key: String,
}

/// What a layout reader produces: the frames, domains with their modality, the maps, and
/// the problems found while reading the layout (files left out under `skip_bad`).
pub struct Layout {
    pub candidates: Vec<Candidate>,
    pub domains: Vec<(String, String)>,
    pub maps: Vec<GlobalMap>,
    pub problems: Vec<String>,
    /// Positives come from gt.csv (`matches`) instead of a radius.
    pub table_positives: bool,
}

/// A real dataset: the manifest from a layout, frames made on demand and cached.
pub struct RealDataset {
    name: String,
    kind: String,
    common: Common,
    fingerprint: String,
    domains: Vec<DomainInfo>,
    trajectories: Vec<TrajectoryInfo>,
    metas: Vec<FrameMeta>,
    sources: Vec<Source>,
    maps: Vec<GlobalMap>,
    /// Image pairs: for each query frame, the ids of its matching references.
    gt: Option<HashMap<FrameId, Vec<FrameId>>>,
    /// Files left out (`skip_bad`) or problems noticed, one line each.
    problems: Vec<String>,
    /// Content hash of each source file with the size and modification time it was
    /// computed at (kept in `<cache>/<entry>/hashes.tsv`, so a second run need not read a
    /// file whose frame is cached).
    hashes: Mutex<HashMap<PathBuf, (u64, i128, String)>>,
    /// Frames this value projected or decoded (not read from the cache).
    frames_made: AtomicUsize,
}

impl RealDataset {
    /// Builds the dataset from a layout: assigns dense ids in (domain, split, trajectory,
    /// visit, file) order, as the layout listed them.
    pub fn new(name: &str, kind: &str, common: Common, fingerprint: String, layout: Layout) -> Result<Self> {
        let Layout { candidates, domains: domain_list, maps, problems, table_positives } = layout;
        if candidates.is_empty() {
            return Err(Error::Dataset {
                dataset: name.to_string(),
                message: format!("no frames found under {}", common.root.display()),
            });
        }
        let mut metas = Vec::with_capacity(candidates.len());
        let mut sources = Vec::with_capacity(candidates.len());
        let mut trajectories: Vec<TrajectoryInfo> = Vec::new();
        let mut by_key: HashMap<(String, String), FrameId> = HashMap::new();
        let mut index_in_visit: HashMap<(String, u32), u32> = HashMap::new();
        for c in &candidates {
            let id = FrameId(metas.len() as u32);
            let ti = match trajectories.iter().position(|t| t.name == c.trajectory) {
                Some(i) => i,
                None => {
                    trajectories.push(TrajectoryInfo {
                        name: c.trajectory.clone(),
                        domain: c.domain.clone(),
                        split: c.split,
                        visits: Vec::new(),
                    });
                    trajectories.len() - 1
                }
            };
            let t = &mut trajectories[ti];
            match t.visits.iter_mut().find(|v| v.visit == c.visit) {
                Some(v) => v.frames.push(id),
                None => t.visits.push(VisitInfo { visit: c.visit, role: c.role, frames: vec![id] }),
            }
            let idx = index_in_visit.entry((c.trajectory.clone(), c.visit)).or_insert(0);
            metas.push(FrameMeta {
                id,
                domain: c.domain.clone(),
                trajectory: c.trajectory.clone(),
                visit: c.visit,
                index: *idx,
                position: c.position,
                yaw: c.yaw,
                timestamp: c.timestamp,
            });
            *idx += 1;
            if !c.key.is_empty() {
                by_key.insert((c.domain.clone(), c.key.clone()), id);
            }
            sources.push(c.source.clone());
        }
        let gt = table_positives.then(|| {
            let mut gt = HashMap::new();
            for (i, c) in candidates.iter().enumerate() {
                if c.role == VisitRole::Query {
                    let refs: Vec<FrameId> =
                        c.matches.iter().filter_map(|m| by_key.get(&(c.domain.clone(), m.clone())).copied()).collect();
                    gt.insert(FrameId(i as u32), refs);
                }
            }
            gt
        });
        let domains = domain_list
            .into_iter()
            .enumerate()
            .map(|(i, (name, modality))| DomainInfo { name, modality, stream_index: i })
            .collect();
        Ok(RealDataset {
            name: name.to_string(),
            kind: kind.to_string(),
            common,
            fingerprint,
            domains,
            trajectories,
            metas,
            sources,
            maps,
            gt,
            problems,
            hashes: Mutex::new(HashMap::new()),
            frames_made: AtomicUsize::new(0),
        }
        .with_hash_index())
    }

    /// Problems found so far (files left out under `skip_bad`, frames without positives).
    pub fn problems(&self) -> &[String] {
        &self.problems
    }

    /// The kind of the entry (`kitti`, `image-pairs`, …).
    pub fn kind(&self) -> &str {
        &self.kind
    }

    /// Where the pixels of a frame come from.
    pub fn source(&self, id: FrameId) -> &Source {
        &self.sources[id.0 as usize]
    }

    fn err(&self, e: FormatError) -> Error {
        Error::Dataset { dataset: self.name.clone(), message: e.to_string() }
    }

    /// This entry's folder of the frame cache; `None` when the cache is off.
    fn cache_entry_dir(&self) -> Option<PathBuf> {
        (!self.common.cache_dir.as_os_str().is_empty()).then(|| self.common.cache_dir.join(&self.name))
    }

    fn hash_index_path(&self) -> Option<PathBuf> {
        self.cache_entry_dir().map(|d| d.join("hashes.tsv"))
    }

    fn with_hash_index(self) -> Self {
        self.read_hash_index();
        self
    }

    /// Reads `hashes.tsv` (size, mtime in ns, SHA-256, path per line) into the index,
    /// over what it holds (the file may be newer: another process wrote it); a damaged
    /// line is ignored.
    fn read_hash_index(&self) {
        let Some(text) = self.hash_index_path().and_then(|p| std::fs::read_to_string(p).ok()) else { return };
        let Ok(mut m) = self.hashes.lock() else { return };
        for l in text.lines() {
            let f: Vec<&str> = l.splitn(4, '\t').collect();
            if let [size, mtime, hash, path] = f[..] {
                if let (Ok(size), Ok(mtime)) = (size.parse::<u64>(), mtime.parse::<i128>()) {
                    m.insert(PathBuf::from(path), (size, mtime, hash.to_string()));
                }
            }
        }
    }

    /// How many frames this dataset made (projected or decoded) rather than read from the
    /// cache, since it was opened.
    pub fn frames_made(&self) -> usize {
        self.frames_made.load(Ordering::Relaxed)
    }

    fn save_hash_index(&self) {
        let (Some(p), Ok(m)) = (self.hash_index_path(), self.hashes.lock()) else { return };
        let mut rows: Vec<String> = m
            .iter()
            .map(|(path, (size, mtime, hash))| format!("{size}\t{mtime}\t{hash}\t{}", path.display()))
            .collect();
        rows.sort();
        rows.push(String::new());
        let _ = crate::output::write_atomic(&p, rows.join("\n").as_bytes());
    }

    /// SHA-256 of a file's content, and the bytes when they had to be read: the hash is
    /// reused while the file's size and modification time are unchanged.
    fn content_hash(&self, path: &Path) -> std::result::Result<(String, Option<Vec<u8>>), FormatError> {
        let meta = std::fs::metadata(path).map_err(|e| FormatError::new(path, format!("cannot read it: {e}")))?;
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map(|d| d.as_nanos() as i128)
            .unwrap_or(-1);
        if let Some((size, mt, h)) = self.hashes.lock().ok().and_then(|m| m.get(path).cloned()) {
            if size == meta.len() && mt == mtime && mtime >= 0 {
                return Ok((h, None));
            }
        }
        let bytes = formats::read_file(path)?;
        let h = sha256_hex(&bytes);
        if let Ok(mut m) = self.hashes.lock() {
            m.insert(path.to_path_buf(), (bytes.len() as u64, mtime, h.clone()));
        }
        Ok((h, Some(bytes)))
    }

    fn map(&self, i: usize) -> std::result::Result<Arc<MapIndex>, FormatError> {
        let m = &self.maps[i];
        m.loaded
            .get_or_init(|| {
                let bytes = formats::read_file(&m.path)?;
                let cloud = formats::pcd::read(&m.path, &bytes)?;
                let cloud = formats::check_finite(&m.path, cloud, self.common.non_finite)?;
                if cloud.is_empty() {
                    return Err(FormatError::new(&m.path, "the global map has no points"));
                }
                Ok(Arc::new(MapIndex::new(cloud.points, 10.0)))
            })
            .clone()
    }

    /// Releases a loaded global map (the scan keeps one in memory at a time).
    fn release_map(&mut self, i: usize) {
        self.maps[i].loaded = OnceLock::new();
    }

    fn params_text(&self) -> String {
        let c = &self.common;
        format!("{LOADER_VERSION} {}x{} r{} {:?}", c.height, c.width, c.max_range_m, c.normalization)
    }

    /// The cache key of a frame, and the source file's bytes when hashing had to read them.
    fn key_and_input(&self, id: FrameId) -> std::result::Result<(String, Option<Vec<u8>>), FormatError> {
        let mut h = Sha256::new();
        h.update(self.params_text().as_bytes());
        let src = &self.sources[id.0 as usize];
        let bytes = match src {
            Source::Cloud { path, to_sensor, .. } => {
                let (hash, b) = self.content_hash(path)?;
                h.update(hash.as_bytes());
                h.update(format!("{to_sensor:?}").as_bytes());
                b
            }
            Source::Image { path } => {
                let (hash, b) = self.content_hash(path)?;
                h.update(hash.as_bytes());
                h.update(b"image");
                b
            }
            Source::Crop { map, pose, radius_m } => {
                h.update(self.content_hash(&self.maps[*map].path)?.0.as_bytes());
                h.update(format!("{pose:?} {radius_m}").as_bytes());
                None
            }
        };
        Ok((h.finalize().iter().map(|b| format!("{b:02x}")).collect(), bytes))
    }

    fn cache_path(&self, key: &str) -> Option<PathBuf> {
        self.cache_entry_dir().map(|d| d.join(format!("{key}.f32")))
    }

    /// Makes the pixels of one frame (no cache).
    fn make(&self, id: FrameId, input: Option<Vec<u8>>) -> std::result::Result<Vec<f32>, FormatError> {
        let proj = self.common.projection();
        match &self.sources[id.0 as usize] {
            Source::Cloud { path, format, to_sensor } => {
                let bytes = match input {
                    Some(b) => b,
                    None => formats::read_file(path)?,
                };
                let cloud = match format {
                    CloudFormat::Pcd => formats::pcd::read(path, &bytes)?,
                    CloudFormat::KittiBin => formats::kitti::read_bin(path, &bytes)?,
                };
                let mut cloud = formats::check_finite(path, cloud, self.common.non_finite)?;
                if cloud.is_empty() {
                    return Err(FormatError::new(path, "empty point cloud (no points)"));
                }
                if let Some(t) = to_sensor {
                    move_points(&mut cloud, t);
                }
                Ok(proj.project(&cloud.points, 3))
            }
            Source::Crop { map, pose, radius_m } => {
                let m = self.map(*map)?;
                let local: Vec<[f32; 3]> = m
                    .crop(pose.translation, *radius_m)
                    .into_iter()
                    .map(|p| pose.apply_inverse([p[0] as f64, p[1] as f64, p[2] as f64]).map(|v| v as f32))
                    .collect();
                if local.is_empty() {
                    return Err(FormatError::new(
                        &self.maps[*map].path,
                        format!("no map points within {radius_m} m of the pose at {:?}", pose.translation),
                    ));
                }
                Ok(proj.project(&local, 3))
            }
            Source::Image { path } => {
                let bytes = match input {
                    Some(b) => b,
                    None => formats::read_file(path)?,
                };
                decode_image(path, &bytes, self.common.height, self.common.width)
            }
        }
    }

    /// Loads a frame through the cache: read it if present, else make it and write it.
    fn load_cached(&self, id: FrameId) -> std::result::Result<Vec<f32>, FormatError> {
        let (key, input) = self.key_and_input(id)?;
        let n = 3 * self.common.height * self.common.width;
        let path = self.cache_path(&key);
        if let Some(p) = &path {
            if let Ok(b) = std::fs::read(p) {
                if b.len() == 4 * n {
                    return Ok(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect());
                }
            }
        }
        let data = self.make(id, input)?;
        self.frames_made.fetch_add(1, Ordering::Relaxed);
        if let Some(p) = &path {
            let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
            // A cache that cannot be written only costs time: the frame is still returned.
            let _ = crate::output::write_atomic(p, &bytes);
        }
        Ok(data)
    }

    /// Loads every frame once (in parallel, one global map at a time), filling the cache.
    /// Returns, per frame, the error it gave (None when it loaded). Holds the cache's lock
    /// throughout (see the module doc), and reads the hash index again once it has it.
    pub fn scan(&mut self, progress: bool) -> Vec<Option<FormatError>> {
        let _lock = self.cache_entry_dir().and_then(|dir| {
            std::fs::create_dir_all(&dir).ok()?;
            crate::output::lock_dir(&dir, &self.name, !progress)
        });
        self.read_hash_index();
        let n = self.metas.len();
        let mut errors: Vec<Option<FormatError>> = vec![None; n];
        // Group frames by the map they crop from (usize::MAX: no map).
        let mut groups: Vec<(usize, Vec<usize>)> = Vec::new();
        for (i, s) in self.sources.iter().enumerate() {
            let m = if let Source::Crop { map, .. } = s { *map } else { usize::MAX };
            match groups.iter_mut().find(|g| g.0 == m) {
                Some(g) => g.1.push(i),
                None => groups.push((m, vec![i])),
            }
        }
        let mut done = 0usize;
        for (m, ids) in groups {
            let results: Vec<(usize, Option<FormatError>)> =
                ids.par_iter().map(|&i| (i, self.load_cached(FrameId(i as u32)).err())).collect();
            for (i, e) in results {
                errors[i] = e;
            }
            if m != usize::MAX {
                self.release_map(m);
            }
            done += 1;
            if progress {
                eprint!("\r{}: checked {done} source groups", self.name);
            }
        }
        if progress {
            eprintln!();
        }
        self.save_hash_index();
        errors
    }

    /// The scan a run does first: with `skip_bad` bad frames are dropped (and listed in
    /// [`problems`](Self::problems)); without it the first bad file is the error.
    pub fn prepare(self, progress: bool) -> Result<RealDataset> {
        let mut me = self;
        let errors = me.scan(progress);
        let bad: Vec<usize> = errors.iter().enumerate().filter(|(_, e)| e.is_some()).map(|(i, _)| i).collect();
        if bad.is_empty() {
            return Ok(me);
        }
        if !me.common.skip_bad {
            let first = errors[bad[0]].clone().unwrap_or_else(|| FormatError::new(Path::new("?"), "?"));
            let more = if bad.len() > 1 { format!(" (and {} more bad frames)", bad.len() - 1) } else { String::new() };
            return Err(Error::Dataset {
                dataset: me.name.clone(),
                message: format!(
                    "{first}{more}; set `skip_bad = true` on the entry to leave bad files out and list them"
                ),
            });
        }
        let mut problems = std::mem::take(&mut me.problems);
        for &i in &bad {
            if let Some(e) = &errors[i] {
                problems.push(format!("skipped: {e}"));
            }
        }
        me.rebuild_without(&bad, problems)
    }

    /// The same dataset with the frames `bad` left out (ids renumbered densely).
    fn rebuild_without(self, bad: &[usize], problems: Vec<String>) -> Result<RealDataset> {
        let made = self.frames_made();
        let bad: std::collections::HashSet<usize> = bad.iter().copied().collect();
        let roles: HashMap<FrameId, VisitRole> = self
            .trajectories
            .iter()
            .flat_map(|t| t.visits.iter())
            .flat_map(|v| v.frames.iter().map(move |&id| (id, v.role)))
            .collect();
        let role_of = |id: FrameId| roles.get(&id).copied().unwrap_or(VisitRole::Reference);
        let split_of: HashMap<&str, Split> = self.trajectories.iter().map(|t| (t.name.as_str(), t.split)).collect();
        let gt_names: HashMap<FrameId, String> = self.metas.iter().map(|m| (m.id, format!("#{}", m.id.0))).collect();
        let mut candidates = Vec::new();
        for (i, m) in self.metas.iter().enumerate() {
            if bad.contains(&i) {
                continue;
            }
            let matches = self
                .gt
                .as_ref()
                .and_then(|g| g.get(&m.id))
                .map(|refs| {
                    refs.iter().filter(|r| !bad.contains(&(r.0 as usize))).map(|r| gt_names[r].clone()).collect()
                })
                .unwrap_or_default();
            candidates.push(Candidate {
                domain: m.domain.clone(),
                trajectory: m.trajectory.clone(),
                split: split_of[m.trajectory.as_str()],
                visit: m.visit,
                role: role_of(m.id),
                position: m.position,
                yaw: m.yaw,
                timestamp: m.timestamp,
                source: self.sources[i].clone(),
                matches,
                key: gt_names[&m.id].clone(),
            });
        }
        let layout = Layout {
            candidates,
            domains: self.domains.iter().map(|d| (d.name.clone(), d.modality.clone())).collect(),
            maps: self.maps.into_iter().map(|m| GlobalMap::new(m.path)).collect(),
            problems,
            table_positives: self.gt.is_some(),
        };
        let ds = RealDataset::new(&self.name, &self.kind, self.common, self.fingerprint, layout)?;
        ds.frames_made.store(made, Ordering::Relaxed);
        Ok(ds)
    }
}

fn move_points(cloud: &mut PointCloud, t: &Rigid) {
    for p in cloud.points.iter_mut() {
        *p = t.apply([p[0] as f64, p[1] as f64, p[2] as f64]).map(|v| v as f32);
    }
}

/// Decodes an image file and resamples it to 3 × `h` × `w` in [0, 1] (grey replicated).
pub fn decode_image(path: &Path, bytes: &[u8], h: usize, w: usize) -> std::result::Result<Vec<f32>, FormatError> {
    let img =
        image::load_from_memory(bytes).map_err(|e| FormatError::new(path, format!("image does not decode: {e}")))?;
    let (iw, ih) = (img.width() as usize, img.height() as usize);
    if iw == 0 || ih == 0 {
        return Err(FormatError::new(path, "image has no pixels"));
    }
    let rgb = img.to_rgb32f();
    let raw = rgb.as_raw();
    let mut out = Vec::with_capacity(3 * h * w);
    for c in 0..3 {
        let plane: Vec<f32> = (0..ih * iw).map(|i| raw[3 * i + c]).collect();
        if ih == h && iw == w {
            out.extend(plane);
        } else {
            out.extend(crate::resample::area_resample(&plane, ih, iw, h, w));
        }
    }
    Ok(out)
}

impl Dataset for RealDataset {
    fn name(&self) -> &str {
        &self.name
    }

    fn frame_shape(&self) -> FrameShape {
        FrameShape { channels: 3, height: self.common.height, width: self.common.width }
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
        let meta = self
            .metas
            .get(id.0 as usize)
            .ok_or_else(|| Error::Dataset { dataset: self.name.clone(), message: format!("no frame {}", id.0) })?
            .clone();
        let data = self.load_cached(id).map_err(|e| self.err(e))?;
        Ok(Frame { meta, shape: self.frame_shape(), data })
    }

    fn config_fingerprint(&self) -> String {
        format!("{} {} {}", self.kind, self.params_text(), self.fingerprint)
    }

    fn positives(&self, queries: &[FrameId], references: &[FrameId], radius_m: f64) -> Vec<Vec<u32>> {
        match &self.gt {
            None => crate::data::positives_by_radius(&self.metas, queries, references, radius_m),
            Some(gt) => {
                let index: HashMap<FrameId, u32> =
                    references.iter().enumerate().map(|(i, &id)| (id, i as u32)).collect();
                queries
                    .iter()
                    .map(|q| {
                        let mut v: Vec<u32> = gt
                            .get(q)
                            .map(|refs| refs.iter().filter_map(|r| index.get(r).copied()).collect())
                            .unwrap_or_default();
                        v.sort_unstable();
                        v
                    })
                    .collect()
            }
        }
    }
}

/// Marks revisits in one chronological run of frames: frame i is a query when an earlier
/// frame lies within `radius_m` and at least `min_gap_s` before it; the others are the
/// reference. Returns the role of each frame.
pub fn revisit_roles(positions: &[[f64; 3]], times: &[f64], radius_m: f64, min_gap_s: f64) -> Vec<VisitRole> {
    let cell = radius_m.max(1e-6);
    let key = |p: &[f64; 3]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    let mut roles = Vec::with_capacity(positions.len());
    for (i, p) in positions.iter().enumerate() {
        let (cx, cy) = key(p);
        let mut revisit = false;
        'outer: for dx in -1..=1 {
            for dy in -1..=1 {
                for &j in grid.get(&(cx + dx, cy + dy)).map(|v| v.as_slice()).unwrap_or(&[]) {
                    let d: f64 = (0..3).map(|a| (positions[j][a] - p[a]).powi(2)).sum::<f64>().sqrt();
                    if d <= radius_m && times[i] - times[j] >= min_gap_s {
                        revisit = true;
                        break 'outer;
                    }
                }
            }
        }
        roles.push(if revisit { VisitRole::Query } else { VisitRole::Reference });
        grid.entry((cx, cy)).or_default().push(i);
    }
    roles
}

/// Sorted file names in `dir` with one of the extensions (lower-case, without the dot).
pub fn list_files(dir: &Path, exts: &[&str]) -> std::result::Result<Vec<PathBuf>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("{}: cannot list it ({e})", dir.display()))?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .map(|e| exts.contains(&e.to_ascii_lowercase().as_str()))
                .unwrap_or(false)
        })
        .collect();
    out.sort();
    Ok(out)
}

/// Sorted sub-folders of `dir` whose name passes `keep`.
pub fn list_dirs(dir: &Path, keep: impl Fn(&str) -> bool) -> std::result::Result<Vec<PathBuf>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("{}: cannot list it ({e})", dir.display()))?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && p.file_name().and_then(|n| n.to_str()).map(&keep).unwrap_or(false))
        .collect();
    out.sort();
    Ok(out)
}
