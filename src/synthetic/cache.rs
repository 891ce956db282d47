//! The on-disk cache of a synthetic world (`bench gen`).
//!
//! Layout: `<cache_dir>/<dataset>-<manifest hash prefix>/` holding
//! - `<trajectory>__v<visit>.f32`: the visit's frames, one after the other, each
//!   `stored_channels × H × W` little-endian f32 (LiDAR stores its one distinct plane,
//!   cameras their channels);
//! - `poses.csv`: `id,domain,trajectory,visit,index,x,y,z,yaw,timestamp` of every frame;
//! - `manifest.json`: generator version, manifest hash, shape, and per file its frame
//!   count and SHA-256, written last.
//!
//! The directory name carries the hash of the generator's parameters and version, so a
//! changed configuration uses a new directory. On open every file is checked (size and
//! SHA-256); a missing, truncated or corrupt file is re-rendered, never read.
use super::dataset::{Sensor, StoredFrames, SyntheticDataset, GENERATOR_VERSION};
use crate::data::{Dataset, FrameId, FrameShape};
use crate::error::{Error, Result};
use crate::output::sha256_hex;
use crate::output::write_atomic;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct FileEntry {
    name: String,
    frames: usize,
    stored_channels: usize,
    sha256: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct Manifest {
    generator_version: u32,
    manifest_hash: String,
    shape: String,
    files: Vec<FileEntry>,
}

/// Opened cache files of a world.
pub struct Cache {
    dir: PathBuf,
    files: Vec<File>,
    stored: Vec<usize>,
    /// For each frame id: (file index, position in the file).
    place: Vec<(u32, u32)>,
}

/// What `ensure` did.
#[derive(Debug, Clone, Default)]
pub struct GenReport {
    pub dir: PathBuf,
    pub files_total: usize,
    pub files_rendered: usize,
    pub frames_rendered: usize,
    pub lidar_frames: usize,
    pub camera_frames: usize,
    pub lidar_seconds: f64,
    pub camera_seconds: f64,
    /// Files found corrupt or truncated and rendered again.
    pub repaired: Vec<String>,
}

impl std::fmt::Display for GenReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "cache {}: {} files, {} rendered now ({} frames)",
            self.dir.display(),
            self.files_total,
            self.files_rendered,
            self.frames_rendered
        )?;
        if self.lidar_frames > 0 {
            writeln!(
                f,
                "  lidar:  {} frames in {:.2} s = {:.0} frames/s",
                self.lidar_frames,
                self.lidar_seconds,
                self.lidar_frames as f64 / self.lidar_seconds.max(1e-9)
            )?;
        }
        if self.camera_frames > 0 {
            writeln!(
                f,
                "  camera: {} frames in {:.2} s = {:.0} frames/s",
                self.camera_frames,
                self.camera_seconds,
                self.camera_frames as f64 / self.camera_seconds.max(1e-9)
            )?;
        }
        for r in &self.repaired {
            writeln!(f, "  repaired (was corrupt or truncated): {r}")?;
        }
        Ok(())
    }
}

fn stored_channels(ds: &SyntheticDataset, id: FrameId) -> usize {
    match ds.sensor_of(id) {
        Sensor::Lidar => 1,
        Sensor::Camera(_) => ds.frame_shape().channels,
    }
}

/// The cache directory of a world.
pub fn cache_dir(ds: &SyntheticDataset) -> PathBuf {
    let root = if ds.config().cache_dir.is_absolute() {
        ds.config().cache_dir.clone()
    } else {
        ds.base_dir().join(&ds.config().cache_dir)
    };
    root.join(format!("{}-{}", ds.name(), &ds.manifest_hash()[..16]))
}

fn read_manifest(dir: &Path) -> Option<Manifest> {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).ok()?).ok()
}

/// Makes sure every file of the cache exists and is intact (rendering what is missing),
/// then attaches the cache to the dataset.
///
/// Processes that prepare the same world at once (the lanes or shards of one protocol
/// started together) take turns: each holds an exclusive lock on `<cache dir>/.lock`
/// while it checks and renders, so the first renders and the others find its files
/// intact. The lock is the operating system's (released when its holder exits, however
/// it exits); where the file system cannot lock, every process checks and renders on its
/// own, as before (the files are written atomically, and renderings are identical).
pub fn ensure(ds: &mut SyntheticDataset, quiet: bool) -> Result<GenReport> {
    let dir = cache_dir(ds);
    let err = |m: String| Error::Dataset { dataset: ds.name().to_string(), message: m };
    std::fs::create_dir_all(&dir).map_err(|e| {
        err(format!(
            "cannot create the cache directory {} ({e}); set `cache_dir` in datasets.toml to a writable place",
            dir.display()
        ))
    })?;
    let _lock = crate::output::lock_dir(&dir, ds.name(), quiet);
    let hash = ds.manifest_hash();
    let shape = ds.frame_shape();
    let plane = shape.height * shape.width;
    let old = read_manifest(&dir).filter(|m| m.generator_version == GENERATOR_VERSION && m.manifest_hash == hash);
    let files = ds.visit_files();
    let mut entries = Vec::with_capacity(files.len());
    let mut todo = Vec::new();
    let mut report = GenReport { dir: dir.clone(), files_total: files.len(), ..Default::default() };
    for (name, ids) in &files {
        let stored = stored_channels(ds, ids[0]);
        let expected = ids.len() * stored * plane * 4;
        let known = old.as_ref().and_then(|m| m.files.iter().find(|f| &f.name == name)).cloned();
        let intact = known.as_ref().is_some_and(|k| {
            std::fs::read(dir.join(name)).ok().is_some_and(|b| b.len() == expected && sha256_hex(&b) == k.sha256)
        });
        match (intact, known) {
            (true, Some(k)) => entries.push(k),
            (_, known) => {
                if known.is_some() {
                    report.repaired.push(name.clone());
                }
                todo.push((name.clone(), ids.clone(), stored));
                entries.push(FileEntry {
                    name: name.clone(),
                    frames: ids.len(),
                    stored_channels: stored,
                    sha256: String::new(),
                });
            }
        }
    }
    if !todo.is_empty() {
        let frames: usize = todo.iter().map(|t| t.1.len()).sum();
        let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(frames as u64) };
        // The bar draws on a terminal only; in a log (nohup, a batch job, a pipe) a line
        // says why nothing else is printed for a while.
        if !quiet && bar.is_hidden() {
            eprintln!(
                "rendering {}: {frames} frames into {} (once; later runs read the cache)",
                ds.name(),
                dir.display()
            );
        }
        bar.set_style(
            ProgressStyle::with_template("rendering {msg} [{bar:40}] {pos}/{len} frames, ETA {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message(ds.name().to_string());
        for (name, ids, stored) in &todo {
            let t = Instant::now();
            let rendered: Vec<Vec<f32>> =
                ids.par_iter().map(|&id| ds.render(id).map(|v| v[..stored * plane].to_vec())).collect::<Result<_>>()?;
            let secs = t.elapsed().as_secs_f64();
            match ds.sensor_of(ids[0]) {
                Sensor::Lidar => {
                    report.lidar_frames += ids.len();
                    report.lidar_seconds += secs;
                }
                Sensor::Camera(_) => {
                    report.camera_frames += ids.len();
                    report.camera_seconds += secs;
                }
            }
            let mut bytes = Vec::with_capacity(ids.len() * stored * plane * 4);
            for f in &rendered {
                for v in f {
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
            }
            write_atomic(&dir.join(name), &bytes)?;
            if let Some(e) = entries.iter_mut().find(|e| &e.name == name) {
                e.sha256 = sha256_hex(&bytes);
            }
            report.files_rendered += 1;
            report.frames_rendered += ids.len();
            bar.inc(ids.len() as u64);
        }
        bar.finish_and_clear();
        let mut poses = String::from("id,domain,trajectory,visit,index,x,y,z,yaw,timestamp\n");
        for m in ds.metas() {
            poses.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{}\n",
                m.id.0,
                m.domain,
                m.trajectory,
                m.visit,
                m.index,
                m.position[0],
                m.position[1],
                m.position[2],
                m.yaw,
                m.timestamp
            ));
        }
        write_atomic(&dir.join("poses.csv"), poses.as_bytes())?;
        let manifest = Manifest {
            generator_version: GENERATOR_VERSION,
            manifest_hash: hash,
            shape: shape.to_string(),
            files: entries.clone(),
        };
        write_atomic(
            &dir.join("manifest.json"),
            &serde_json::to_vec_pretty(&manifest).map_err(|e| err(e.to_string()))?,
        )?;
    }
    let cache = open(ds, &dir, &entries)?;
    ds.set_cache(Box::new(cache));
    Ok(report)
}

fn open(ds: &SyntheticDataset, dir: &Path, entries: &[FileEntry]) -> Result<Cache> {
    let mut place = vec![(u32::MAX, 0u32); ds.metas().len()];
    let mut files = Vec::new();
    let mut stored = Vec::new();
    for (fi, (name, ids)) in ds.visit_files().into_iter().enumerate() {
        let entry = entries.iter().find(|e| e.name == name).ok_or_else(|| Error::Dataset {
            dataset: ds.name().into(),
            message: format!("cache manifest lacks {name}"),
        })?;
        files.push(File::open(dir.join(&name)).map_err(|e| Error::io(dir.join(&name), e))?);
        stored.push(entry.stored_channels);
        for (k, id) in ids.iter().enumerate() {
            place[id.0 as usize] = (fi as u32, k as u32);
        }
    }
    Ok(Cache { dir: dir.to_path_buf(), files, stored, place })
}

impl Cache {
    /// Directory of the cache.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl StoredFrames for Cache {
    /// Reads one frame, expanding stored channels to the dataset's.
    fn read(&self, shape: FrameShape, dataset: &str, id: FrameId) -> Result<Vec<f32>> {
        let plane = shape.height * shape.width;
        let (fi, k) = *self
            .place
            .get(id.0 as usize)
            .ok_or_else(|| Error::Dataset { dataset: dataset.into(), message: format!("no frame with id {}", id.0) })?;
        let stored = self.stored[fi as usize];
        let len = stored * plane * 4;
        let mut buf = vec![0u8; len];
        self.files[fi as usize].read_exact_at(&mut buf, k as u64 * len as u64).map_err(|e| Error::Dataset {
            dataset: dataset.into(),
            message: format!(
                "cache file of frame {} in {} is unreadable ({e}); run `bench gen {}` to repair it",
                id.0,
                self.dir.display(),
                dataset
            ),
        })?;
        let vals: Vec<f32> = buf.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if stored == shape.channels {
            return Ok(vals);
        }
        Ok((0..shape.channels).flat_map(|_| vals.iter().copied()).collect())
    }
}
