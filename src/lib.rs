//! Benchmark and evaluation harness for lifelong place recognition.
//!
//! Data flows one way: dataset → protocol (stream of segments) → runner → learner →
//! descriptors → retrieval → metrics → CSV → report. See `ARCHITECTURE.md`.
pub mod aggregate;
pub mod bioslam;
pub mod calibration;
pub mod conformance;
pub mod datasets;
pub mod evaluation;
pub mod external;
pub mod formats;
pub mod metrics;
pub mod output;
pub mod protocol;
pub mod report;
pub mod resources;
pub mod retrieval;
pub mod rundir;
pub mod runner;
pub mod synthetic;

pub mod perf;
pub mod registry;

// The crates below the harness, under the paths the harness and its users name them by.
/// The re-implemented baselines (the `baselines/` folder: crate `lifelong-baselines`).
pub use lifelong_baselines as baselines;
pub use lifelong_core::{data, error, gpl, learner, method, projection, resample};
pub use lifelong_nn as nn;

/// What a method implementation needs, in one import.
pub mod prelude {
    pub use crate::data::{DomainInfo, Frame, FrameMeta, FrameShape, Segment};
    pub use crate::error::{Error, Result};
    pub use crate::learner::{
        Descriptors, EpochStats, Learner, MemoryActivity, MemoryQuantity, MemoryShare, Similarity, TrainCtx,
    };
    pub use crate::method::{BuildCtx, Method, MethodParams};
    pub use crate::registry::Registry;
}
