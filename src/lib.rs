//! Benchmark and evaluation harness for lifelong place recognition.
//!
//! Data flows one way: dataset → protocol (stream of segments) → runner → learner →
//! descriptors → retrieval → metrics → CSV → report. See `ARCHITECTURE.md`.
pub mod aggregate;
pub mod bioslam;
pub mod calibration;
pub mod conformance;
pub mod data;
pub mod datasets;
pub mod error;
pub mod evaluation;
pub mod external;
pub mod formats;
pub mod gpl;
pub mod learner;
pub mod methods;
pub mod metrics;
pub use lifelong_nn as nn;
pub mod output;
pub mod projection;
pub mod protocol;
pub mod report;
pub mod resample;
pub mod resources;
pub mod retrieval;
pub mod runner;
pub mod synthetic;

/// The re-implemented baselines (the `baselines/` folder of the repository).
#[path = "../baselines/mod.rs"]
pub mod baselines;

/// What a method implementation needs, in one import.
pub mod prelude {
    pub use crate::data::{DomainInfo, Frame, FrameMeta, FrameShape, Segment};
    pub use crate::error::{Error, Result};
    pub use crate::learner::{
        Descriptors, EpochStats, Learner, MemoryActivity, MemoryQuantity, MemoryShare, Similarity, TrainCtx,
    };
    pub use crate::methods::{BuildCtx, Method, MethodParams, Registry};
}
