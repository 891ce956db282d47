//! `datasets.toml`: named dataset entries, and opening an entry as a [`Dataset`].
//!
//! Each top-level table is one dataset: `kind` selects the implementation, the other keys
//! are that kind's configuration (unknown keys are errors). Relative paths are resolved
//! against the directory of `datasets.toml`.
pub mod inspect;
pub mod layouts;
pub mod miniature;
pub mod real;
pub mod toy;

use crate::data::Dataset;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Kinds of dataset this build can open, with a one-line description.
pub const KINDS: &[(&str, &str)] = &[
    ("toy", "tiny analytic pillar world, built in code (tests, smoke runs; not a benchmark)"),
    ("synthetic-city", "procedural city, 3 areas of different 3-D structure, LiDAR (docs/synthetic.md)"),
    ("synthetic-campus", "procedural campus, LiDAR + day + night panoramas on the same poses (docs/synthetic.md)"),
    ("alita-urban", "ALITA City: Traj_NN/{CloudGlobal.pcd, poses.csv}, local clouds cropped from the global maps"),
    ("alita-campus", "ALITA Campus: 10 routes × 8 visits, LiDAR crops + day/night panoramas"),
    ("gpr", "GPR competition: training folders of PCD submaps + poses_6d.npy, val_k DATABASE/QUERY"),
    ("kitti", "KITTI odometry: sequences/NN/velodyne/*.bin, poses/NN.txt; revisits are the queries"),
    ("image-pairs", "any image place-recognition set: ref/, query/, gt.csv (positives from gt.csv)"),
    ("nordland", "Nordland railway: one folder per season, same file name = same place; route sections as domains"),
];

/// Kinds of real datasets (read from disk; docs/real-data.md).
pub const REAL_KINDS: &[&str] = &["alita-urban", "alita-campus", "gpr", "kitti", "image-pairs", "nordland"];

/// What opening a dataset may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OpenMode {
    /// Read-only: never writes (frames of generated worlds render on demand).
    Inspect,
    /// For a run: generated worlds render their cache first if it is missing or stale.
    Prepare { quiet: bool },
}

/// A parsed `datasets.toml`.
#[derive(Debug, Clone)]
pub struct DatasetsFile {
    path: PathBuf,
    source: String,
    entries: toml::Table,
}

/// 1-based line of the `[name]` header of an entry, for error messages.
fn header_line(source: &str, name: &str) -> Option<usize> {
    let plain = format!("[{name}]");
    let quoted = format!("[\"{name}\"]");
    source
        .lines()
        .position(|l| {
            let l = l.trim();
            l == plain || l == quoted
        })
        .map(|i| i + 1)
}

impl DatasetsFile {
    /// Reads and parses a datasets file.
    pub fn load(path: &Path) -> Result<Self> {
        let source = std::fs::read_to_string(path).map_err(|e| Error::DatasetsFile {
            path: path.to_path_buf(),
            message: format!("cannot read it ({e}); point the protocol's `datasets_file` at an existing datasets.toml"),
        })?;
        let entries: toml::Table = toml::from_str(&source)
            .map_err(|e| Error::DatasetsFile { path: path.to_path_buf(), message: e.to_string() })?;
        for (name, v) in &entries {
            if !v.is_table() {
                return Err(Error::DatasetsFile {
                    path: path.to_path_buf(),
                    message: format!("`{name}` must be a table `[{name}]` with a `kind` key"),
                });
            }
        }
        Ok(DatasetsFile { path: path.to_path_buf(), source, entries })
    }

    /// Path of the file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Names of all entries, in file order.
    pub fn names(&self) -> Vec<&str> {
        self.entries.keys().map(|s| s.as_str()).collect()
    }

    /// The resolved configuration of entry `name` (as written; kinds fill defaults on open).
    pub fn entry(&self, name: &str) -> Option<&toml::Table> {
        self.entries.get(name).and_then(|v| v.as_table())
    }

    fn error(&self, name: &str, message: String) -> Error {
        let at = header_line(&self.source, name).map(|l| format!(" (line {l})")).unwrap_or_default();
        Error::DatasetsFile { path: self.path.clone(), message: format!("entry `{name}`{at}: {message}") }
    }

    /// Opens entry `name` read-only.
    pub fn open(&self, name: &str) -> Result<Box<dyn Dataset>> {
        self.open_with(name, OpenMode::Inspect)
    }

    /// The `kind` of entry `name` and the rest of its keys (the kind's configuration).
    fn kind_and_config(&self, name: &str) -> Result<(String, toml::Table)> {
        let entry = self.entry(name).ok_or_else(|| {
            self.error(name, format!("no such dataset; entries in this file: {}", self.names().join(", ")))
        })?;
        let mut config = entry.clone();
        match config.remove("kind") {
            Some(toml::Value::String(k)) => Ok((k, config)),
            Some(_) => Err(self.error(name, "`kind` must be a string".into())),
            None => Err(self.error(name, "missing `kind` (e.g. kind = \"toy\")".into())),
        }
    }

    /// Whether entry `name`'s numbers are synthetic: a built-in or generated world, or a
    /// miniature copy of a real layout (`miniature = true`); a real kind's entry is real.
    pub fn is_synthetic(&self, name: &str) -> Result<bool> {
        let (kind, config) = self.kind_and_config(name)?;
        let miniature = config.get("miniature").and_then(|v| v.as_bool()).unwrap_or(false);
        Ok(!REAL_KINDS.contains(&kind.as_str()) || miniature)
    }

    /// Opens entry `name` as a synthetic world (for `bench gen` and `bench preview`).
    pub fn open_synthetic(&self, name: &str) -> Result<crate::synthetic::dataset::SyntheticDataset> {
        use crate::synthetic::dataset::{SyntheticConfig, SyntheticDataset, WorldKind};
        let (kind, config) = self.kind_and_config(name)?;
        let kind = match kind.as_str() {
            "synthetic-city" => WorldKind::City,
            "synthetic-campus" => WorldKind::Campus,
            k => {
                return Err(self
                    .error(name, format!("`{k}` is not a generated world (kinds synthetic-city, synthetic-campus)")))
            }
        };
        let cfg = SyntheticConfig::from_table(kind, config).map_err(|m| self.error(name, m))?;
        SyntheticDataset::new(name, kind, cfg, self.base_dir()).map_err(|e| self.error(name, e.to_string()))
    }

    /// Opens entry `name`; `mode` says whether a generated world may write its cache.
    pub fn open_with(&self, name: &str, mode: OpenMode) -> Result<Box<dyn Dataset>> {
        let (kind, config) = self.kind_and_config(name)?;
        match kind.as_str() {
            "toy" => {
                let cfg: toy::ToyConfig =
                    config.try_into().map_err(|e: toml::de::Error| self.error(name, e.message().to_string()))?;
                let ds = toy::ToyDataset::new(name, cfg).map_err(|e| self.error(name, e.to_string()))?;
                Ok(Box::new(ds))
            }
            "synthetic-city" | "synthetic-campus" => {
                let mut ds = self.open_synthetic(name)?;
                if let OpenMode::Prepare { quiet } = mode {
                    if let Err(e) = crate::synthetic::cache::ensure(&mut ds, quiet) {
                        eprintln!("warning: {e}; frames will be rendered on demand (slower)");
                    }
                }
                Ok(Box::new(ds))
            }
            k if REAL_KINDS.contains(&k) => {
                let ds = self.open_real(name)?;
                match mode {
                    OpenMode::Inspect => Ok(Box::new(ds)),
                    OpenMode::Prepare { quiet } => {
                        let ds = ds.prepare(!quiet).map_err(|e| self.error(name, e.to_string()))?;
                        if !quiet {
                            for p in ds.problems() {
                                eprintln!("{name}: {p}");
                            }
                        }
                        Ok(Box::new(ds))
                    }
                }
            }
            k => Err(self.error(name, format!("unknown dataset kind `{k}`; available kinds: {}", kind_names()))),
        }
    }

    /// Opens entry `name` as a real dataset (layout read, no frame loaded yet).
    pub fn open_real(&self, name: &str) -> Result<real::RealDataset> {
        let (kind, mut config) = self.kind_and_config(name)?;
        let mut common = real::Common::take(&mut config, self.base_dir()).map_err(|m| self.error(name, m))?;
        let fingerprint = format!("{} {}", common.root.display(), toml::to_string(&config).unwrap_or_default());
        let mut problems = Vec::new();
        let layout = match kind.as_str() {
            "image-pairs" => layouts::image_pairs(&mut common, config, &mut problems),
            "nordland" => layouts::nordland(&common, config, &mut problems),
            "kitti" => layouts::kitti(&common, config),
            "gpr" => layouts::gpr(&common, config),
            "alita-urban" => layouts::alita_urban(&common, config),
            "alita-campus" => layouts::alita_campus(&common, config, &mut problems),
            k => return Err(self.error(name, format!("`{k}` is not a real-dataset kind ({})", REAL_KINDS.join(", ")))),
        }
        .map_err(|m| self.error(name, m))?;
        real::RealDataset::new(name, &kind, common, fingerprint, layout).map_err(|e| self.error(name, e.to_string()))
    }

    /// Overrides one key of entry `name` (command-line options such as `--scale`).
    pub fn set(&mut self, name: &str, key: &str, value: toml::Value) -> Result<()> {
        let path = self.path.clone();
        match self.entries.get_mut(name).and_then(|v| v.as_table_mut()) {
            Some(t) => {
                t.insert(key.to_string(), value);
                Ok(())
            }
            None => Err(Error::DatasetsFile { path, message: format!("no dataset entry `{name}`") }),
        }
    }

    /// Directory that relative paths of entries are resolved against.
    pub fn base_dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }
}

fn kind_names() -> String {
    KINDS.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", ")
}
