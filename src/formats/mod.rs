//! Readers of the real datasets' file formats (docs/real-data.md), hardened against bad files.
//!
//! Every reader takes the file's bytes and its path and returns a value or a
//! [`FormatError`] naming the file and the line or byte offset. None of them panics on any
//! input, and none allocates more than a small multiple of the input's size, whatever a
//! header claims (the property tests in `tests/integration/formats.rs` feed them random and mutated
//! bytes).
//!
//! - [`pcd`]: PCD v0.5–0.7, `ascii`, `binary` and `binary_compressed` (LZF, [`lzf`]). Our
//!   own reader: `pcd-rs` 0.13 reads all three encodings of well-formed files (the tests
//!   check our reader against files it writes), but panics when a `binary_compressed`
//!   header declares more points than the stream holds (slice index out of range in its
//!   column transpose) and allocates the header's declared sizes before reading them.
//! - [`npy`]: NPY arrays through `npyz` (plain numeric dtypes, either byte order, C or
//!   Fortran order; pickles, object and structured dtypes refused), sizes checked against
//!   the file before anything is read.
//! - [`kitti`]: KITTI velodyne `.bin`, 3×4 pose lines and `calib.txt`.
//! - [`poses`]: pose CSVs (named or positional columns, quaternion or none) and the
//!   rotations (quaternion, Euler `xyz`) the loaders need.
pub mod kitti;
pub mod lzf;
pub mod npy;
pub mod pcd;
pub mod poses;

use std::path::{Path, PathBuf};

/// Where in a file a problem is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    Line(usize),
    Byte(usize),
}

/// A file that cannot be read as what it should be: which file, where, and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{}: {message}", path.display(), at.map(|a| match a { Location::Line(l) => format!(": line {l}"), Location::Byte(b) => format!(": byte {b}") }).unwrap_or_default())]
pub struct FormatError {
    pub path: PathBuf,
    pub at: Option<Location>,
    pub message: String,
}

impl FormatError {
    /// An error about the whole file.
    pub fn new(path: &Path, message: impl Into<String>) -> Self {
        FormatError { path: path.to_path_buf(), at: None, message: message.into() }
    }

    /// An error at a 1-based line.
    pub fn line(path: &Path, line: usize, message: impl Into<String>) -> Self {
        FormatError { path: path.to_path_buf(), at: Some(Location::Line(line)), message: message.into() }
    }

    /// An error at a byte offset.
    pub fn byte(path: &Path, offset: usize, message: impl Into<String>) -> Self {
        FormatError { path: path.to_path_buf(), at: Some(Location::Byte(offset)), message: message.into() }
    }
}

/// Result of the format readers.
pub type FormatResult<T> = std::result::Result<T, FormatError>;

/// Reads a whole file, as a [`FormatError`] naming it when it cannot.
pub fn read_file(path: &Path) -> FormatResult<Vec<u8>> {
    std::fs::read(path).map_err(|e| FormatError::new(path, format!("cannot read it: {e}")))
}

/// A point cloud: x, y, z per point (metres) and the intensity when the file has one.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    pub points: Vec<[f32; 3]>,
    pub intensity: Option<Vec<f32>>,
}

impl PointCloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// What to do with points whose coordinates are NaN or infinite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NonFinite {
    /// The file is an error, naming the first such point (default).
    #[default]
    Error,
    /// Such points are dropped (organized clouds mark missing returns with NaN).
    Drop,
}

/// Applies the non-finite policy to a cloud read from `path`.
pub fn check_finite(path: &Path, mut cloud: PointCloud, policy: NonFinite) -> FormatResult<PointCloud> {
    let bad = |p: &[f32; 3]| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite());
    match policy {
        NonFinite::Error => {
            if let Some(i) = cloud.points.iter().position(bad) {
                let p = cloud.points[i];
                return Err(FormatError::new(
                    path,
                    format!(
                        "point {i} has a non-finite coordinate ({}, {}, {}); set `non_finite = \"drop\"` on the dataset entry to drop such points",
                        p[0], p[1], p[2]
                    ),
                ));
            }
        }
        NonFinite::Drop => {
            if cloud.points.iter().any(bad) {
                let keep: Vec<bool> = cloud.points.iter().map(|p| !bad(p)).collect();
                let mut k = keep.iter();
                cloud.points.retain(|_| *k.next().unwrap_or(&false));
                if let Some(int) = cloud.intensity.as_mut() {
                    let mut k = keep.iter();
                    int.retain(|_| *k.next().unwrap_or(&false));
                }
            }
        }
    }
    Ok(cloud)
}
