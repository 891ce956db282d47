//! The data model: frames, their metadata, trajectories with visits, domains, segments.
//!
//! Everything here is plain data (serde-serializable, no references into a dataset), so it
//! can cross a process boundary unchanged: a subprocess learner receives exactly these.
mod dataset;

pub use dataset::{ground_truth_by_radius, positives_by_radius, Dataset};

use serde::{Deserialize, Serialize};

/// Default radius (metres) within which a reference is a positive for a query.
pub const DEFAULT_POSITIVE_RADIUS_M: f64 = 3.0;
/// Default radius (metres) beyond which a frame is a training negative.
pub const DEFAULT_NEGATIVE_RADIUS_M: f64 = 10.0;

/// Size of one frame tensor: channels × height × width, a property of the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct FrameShape {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
}

impl Default for FrameShape {
    /// 3×64×64, the panorama size of the paper.
    fn default() -> Self {
        FrameShape { channels: 3, height: 64, width: 64 }
    }
}

impl FrameShape {
    /// Number of f32 values in one frame.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// True when the shape holds no value.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl std::fmt::Display for FrameShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}x{}", self.channels, self.height, self.width)
    }
}

/// Global index of a frame in its dataset (dense: 0..n_frames).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct FrameId(pub u32);

/// Whether a trajectory is streamed for training or held out for testing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
}

/// Role of a visit in evaluation: the reference map or a query run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VisitRole {
    Reference,
    Query,
}

/// Everything known about a frame except its pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    pub id: FrameId,
    /// Name of the domain the frame belongs to (`area1`, `night`, ...).
    pub domain: String,
    /// Name of the trajectory (route) the frame belongs to, unique in the dataset.
    pub trajectory: String,
    /// Visit number within the trajectory (0 = first).
    pub visit: u32,
    /// Index of the frame within its visit.
    pub index: u32,
    /// Position x, y, z in metres, in one frame per dataset (frame indices for image-only data).
    pub position: [f64; 3],
    /// Heading in radians (column 0 of the panorama looks along it).
    pub yaw: f64,
    /// Timestamp in seconds.
    pub timestamp: f64,
}

impl FrameMeta {
    /// Euclidean distance between the positions of two frames.
    pub fn distance(&self, other: &FrameMeta) -> f64 {
        let d: f64 = (0..3).map(|i| (self.position[i] - other.position[i]).powi(2)).sum();
        d.sqrt()
    }
}

/// One observation: a C×H×W tensor (row-major, values in [0,1]) and its metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub meta: FrameMeta,
    pub shape: FrameShape,
    pub data: Vec<f32>,
}

impl Frame {
    /// The value at channel `c`, row `y`, column `x`.
    pub fn at(&self, c: usize, y: usize, x: usize) -> f32 {
        self.data[(c * self.shape.height + y) * self.shape.width + x]
    }
}

/// A visit of a trajectory: an ordered run of frames and its evaluation role.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisitInfo {
    pub visit: u32,
    pub role: VisitRole,
    pub frames: Vec<FrameId>,
}

/// A trajectory (route) of a domain, with all its visits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryInfo {
    pub name: String,
    pub domain: String,
    pub split: Split,
    pub visits: Vec<VisitInfo>,
}

impl TrajectoryInfo {
    /// Frames of every visit with the given role, in visit then frame order.
    pub fn frames_with_role(&self, role: VisitRole) -> Vec<FrameId> {
        self.visits.iter().filter(|v| v.role == role).flat_map(|v| v.frames.iter().copied()).collect()
    }

    /// All frames of the trajectory, in visit then frame order.
    pub fn all_frames(&self) -> Vec<FrameId> {
        self.visits.iter().flat_map(|v| v.frames.iter().copied()).collect()
    }
}

/// A named part of the stream (an area, a sensing condition).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DomainInfo {
    pub name: String,
    /// Sensor modality, e.g. `lidar`, `rgb`: informative only.
    pub modality: String,
    /// Position of the domain in the protocol's stream (0-based), set by the runner.
    pub stream_index: usize,
}

/// A contiguous run of frames of one train trajectory: the unit fed to learners.
///
/// A segment covers one stretch of the trajectory's reference visit and the frames of the
/// other visits nearest to that stretch, so that tuples (query, positives, negatives) can
/// be mined inside it. Learners never receive an earlier segment again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Index of the segment in the whole stream (0-based).
    pub index: usize,
    /// Index of the segment within its trajectory.
    pub index_in_trajectory: usize,
    pub domain: String,
    pub trajectory: String,
    pub frames: Vec<Frame>,
    /// Metres within which two frames show the same place.
    pub positive_radius_m: f64,
    /// Metres beyond which two frames are negatives for training.
    pub negative_radius_m: f64,
}

impl Segment {
    /// Indices (into `frames`) of the positives of frame `i`: other frames within the
    /// positive radius.
    pub fn positives_of(&self, i: usize) -> Vec<usize> {
        let m = &self.frames[i].meta;
        (0..self.frames.len())
            .filter(|&j| j != i && self.frames[j].meta.distance(m) <= self.positive_radius_m)
            .collect()
    }

    /// Indices (into `frames`) of the negatives of frame `i`: frames beyond the negative radius.
    pub fn negatives_of(&self, i: usize) -> Vec<usize> {
        let m = &self.frames[i].meta;
        (0..self.frames.len()).filter(|&j| self.frames[j].meta.distance(m) > self.negative_radius_m).collect()
    }
}

/// A frame of the given shape and values for unit tests (id 0, domain `d`, trajectory
/// `t`, at the origin). (Feature `test-support`.)
#[cfg(any(test, feature = "test-support"))]
pub fn test_frame(shape: FrameShape, data: Vec<f32>) -> Frame {
    let meta = FrameMeta {
        id: FrameId(0),
        domain: "d".into(),
        trajectory: "t".into(),
        visit: 0,
        index: 0,
        position: [0.0; 3],
        yaw: 0.0,
        timestamp: 0.0,
    };
    Frame { meta, shape, data }
}

/// A segment of `n` random 3×16×16 frames for unit tests of the learners: pairs of two
/// visits at each place, places 4 m apart along x (so each frame's positive is the other
/// visit's frame at its place), trajectory `t<index>`, offset `100 · index` m along y.
/// (Feature `test-support`: the learners' crates enable it for their tests.)
#[cfg(any(test, feature = "test-support"))]
pub fn test_segment(index: usize, n: usize, seed: u64) -> Segment {
    use rand::{Rng, SeedableRng};
    let shape = FrameShape { channels: 3, height: 16, width: 16 };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let frames = (0..n)
        .map(|i| Frame {
            meta: FrameMeta {
                id: FrameId(i as u32),
                domain: "a".into(),
                trajectory: format!("t{index}"),
                visit: (i % 2) as u32,
                index: (i / 2) as u32,
                position: [(i / 2) as f64 * 4.0, 100.0 * index as f64, 0.0],
                yaw: 0.0,
                timestamp: 0.0,
            },
            shape,
            data: (0..shape.len()).map(|_| rng.random::<f32>()).collect(),
        })
        .collect();
    Segment {
        index,
        index_in_trajectory: 0,
        domain: "a".into(),
        trajectory: format!("t{index}"),
        frames,
        positive_radius_m: 3.0,
        negative_radius_m: 10.0,
    }
}
