//! Benchmark and evaluation harness for lifelong place recognition.
//!
//! Data flows one way: dataset → protocol (stream of segments) → runner → learner →
//! descriptors → retrieval → metrics → CSV → report. See `ARCHITECTURE.md`.
pub mod aggregate;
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
pub use lifelong_bioslam as bioslam;
pub use lifelong_core::{data, error, gpl, learner, method, projection, resample};
pub use lifelong_nn as nn;

/// What a method implementation needs, in one import.
///
/// # A complete new method in one file
///
/// ```
/// use lifelong_bench::prelude::*;
/// use serde::{Deserialize, Serialize};
///
/// /// Mean of each image column: a tiny training-free descriptor.
/// pub struct ColumnMean { width: usize }
///
/// /// Parameters of `column-mean` (none are needed; one is shown for the pattern).
/// #[derive(Debug, Clone, Default, Serialize, Deserialize)]
/// #[serde(deny_unknown_fields, default)]
/// pub struct ColumnMeanParams { pub center: bool }
///
/// impl MethodParams for ColumnMeanParams {
///     const DOCS: &'static [(&'static str, &'static str)] =
///         &[("center", "subtract the mean before normalizing")];
/// }
///
/// impl Method for ColumnMean {
///     type Params = ColumnMeanParams;
///     const NAME: &'static str = "column-mean";
///     const SUMMARY: &'static str = "mean of each image column, L2-normalized";
///     fn build(_p: ColumnMeanParams, ctx: &BuildCtx) -> Result<Self> {
///         Ok(ColumnMean { width: ctx.shape.width })
///     }
/// }
///
/// impl Learner for ColumnMean {
///     fn name(&self) -> &str { Self::NAME }
///     fn descriptor_dim(&self) -> usize { self.width }
///     fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
///         let mut d = Descriptors::zeros(frames.len(), self.width);
///         for (row, f) in frames.iter().enumerate() {
///             let s = f.shape;
///             for c in 0..s.channels { for y in 0..s.height { for x in 0..s.width {
///                 d.row_mut(row)[x] += f.at(c, y, x);
///             }}}
///         }
///         d.normalize_rows();
///         Ok(d)
///     }
///     fn save_state(&self) -> Result<Option<Vec<u8>>> { Ok(Some(Vec::new())) }
///     fn load_state(&mut self, _bytes: &[u8]) -> Result<()> { Ok(()) }
/// }
///
/// // Registered in one line, next to the built-in methods:
/// let registry = Registry::builtin().with::<ColumnMean>();
/// assert!(registry.get("column-mean").is_some());
/// ```
pub mod prelude {
    pub use crate::data::{DomainInfo, Frame, FrameMeta, FrameShape, Segment};
    pub use crate::error::{Error, Result};
    pub use crate::learner::{
        Descriptors, EpochStats, Learner, MemoryActivity, MemoryQuantity, MemoryShare, Similarity, TrainCtx,
    };
    pub use crate::method::{BuildCtx, Method, MethodParams};
    pub use crate::registry::Registry;
}
