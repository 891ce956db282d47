//! The published layouts of the real datasets (docs/real-data.md), read into a [`Layout`]:
//! `image-pairs`, `nordland`, `kitti`, `gpr`, `alita-urban`, `alita-campus`. Each function takes the
//! entry's common options and its own keys (unknown keys are errors) and returns the
//! frames with their domain, trajectory, split, visit, role, position and source.
use super::real::{list_dirs, list_files, revisit_roles, Candidate, CloudFormat, Common, GlobalMap, Layout, Source};
use crate::data::{Split, VisitRole};
use crate::formats::poses::{read_pose_csv, Rigid, StampedPose};
use crate::formats::{self, npy};
use serde::Deserialize;
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

mod alita_campus;
mod alita_urban;
mod gpr;
mod image_pairs;
mod kitti;
mod nordland;

pub use alita_campus::{alita_campus, CAMPUS_VISITS};
pub use alita_urban::alita_urban;
pub use gpr::gpr;
pub use image_pairs::image_pairs;
pub use kitti::kitti;
pub use nordland::nordland;

pub(super) type R<T> = std::result::Result<T, String>;

pub(super) fn own<T: serde::de::DeserializeOwned>(rest: toml::Table) -> R<T> {
    rest.try_into().map_err(|e: toml::de::Error| e.message().to_string())
}

pub(super) fn text(path: &Path) -> R<String> {
    let b = formats::read_file(path).map_err(|e| e.to_string())?;
    String::from_utf8(b).map_err(|_| format!("{}: not UTF-8 text", path.display()))
}

pub(super) fn cand(
    domain: &str,
    trajectory: &str,
    split: Split,
    visit: u32,
    role: VisitRole,
    source: Source,
) -> Candidate {
    Candidate {
        domain: domain.to_string(),
        trajectory: trajectory.to_string(),
        split,
        visit,
        role,
        position: [0.0; 3],
        yaw: 0.0,
        timestamp: 0.0,
        source,
        matches: Vec::new(),
        key: String::new(),
    }
}

pub(super) fn name_of(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default()
}

/// Indices of the test trajectories among `n` in a domain: the last ⌈f·n⌉ (at least one
/// when n ≥ 2, none when n = 1).
pub(super) fn test_indices(n: usize, fraction: f64) -> HashSet<usize> {
    let k = if n < 2 { 0 } else { ((fraction * n as f64).ceil() as usize).clamp(1, n - 1) };
    (n - k..n).collect()
}

/// The poses of a pose CSV file (the ALITA layouts).
pub(super) fn poses_of(path: &Path) -> R<Vec<StampedPose>> {
    read_pose_csv(path, &text(path)?).map_err(|e| e.to_string())
}
