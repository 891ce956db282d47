//! What the registry needs of a method: its parameter struct ([`MethodParams`]), how to
//! build it ([`Method`], [`BuildCtx`]) and what an epoch is expected to cost
//! ([`CostPrior`], for the progress display) and to hold ([`MemoryPrior`], for the
//! runner's memory check before `--jobs N`). The registry itself (name → constructor)
//! is the harness's `registry` module, above every method.
use crate::data::FrameShape;
use crate::error::Result;
use crate::learner::Learner;
use serde::de::DeserializeOwned;
use serde::Serialize;

/// Parameters of a method: a serde struct with defaults and a validity check.
pub trait MethodParams: Serialize + DeserializeOwned + Default + Clone {
    /// One line of documentation per field: (name, doc).
    const DOCS: &'static [(&'static str, &'static str)];

    /// Turns a bad value into a clear message before training starts.
    fn check(&self) -> std::result::Result<(), String> {
        Ok(())
    }
}

/// What a constructor knows about the run it is built for.
#[derive(Debug, Clone)]
pub struct BuildCtx {
    /// Seed of the run cell.
    pub seed: u64,
    /// Frame shape of the dataset.
    pub shape: FrameShape,
}

/// A method the registry can build.
pub trait Method: Learner + Sized + 'static {
    /// Its parameter struct.
    type Params: MethodParams;
    /// Registry name, as written in protocol files (`kind = "..."`).
    const NAME: &'static str;
    /// One-line summary for `bench methods`.
    const SUMMARY: &'static str;
    /// The method's descriptors do not depend on the seed (training-free and
    /// deterministic): the runner then runs one cell per variant, for the protocol's first
    /// seed, and writes its rows for every other seed (`run.toml` lists these cells under
    /// `seed_independent`). The conformance test checks the claim.
    const SEED_INDEPENDENT: bool = false;
    /// Builds the learner from checked parameters.
    fn build(params: Self::Params, ctx: &BuildCtx) -> Result<Self>;
    /// What one epoch is expected to cost before any has been measured (the progress
    /// display's prior, `runner::progress`): `finetune`'s by default.
    fn cost_prior(_params: &Self::Params) -> CostPrior {
        CostPrior::default()
    }
    /// What one cell is expected to hold at its peak (the runner's check before it starts
    /// `--jobs N` cells side by side): by default [`MemoryPrior::learned`] when the method
    /// trains ([`CostPrior::per_epoch`] > 0), else [`MemoryPrior::training_free`].
    fn memory_prior(params: &Self::Params, shape: FrameShape) -> MemoryPrior {
        if Self::cost_prior(params).per_epoch > 0.0 {
            MemoryPrior::learned(shape)
        } else {
            MemoryPrior::training_free(shape)
        }
    }
}

/// A cell's expected peak resident memory beyond what the run's cells share (the process,
/// the datasets' frames and the evaluation sets): a fixed part and a part that grows with
/// the training frames streamed so far. Calibrated with `bench bench-memory` on the
/// synthetic protocols (docs/performance.md); an estimate, not a bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryPrior {
    /// Bytes that do not grow with the stream: network, optimizer, a batch's activations,
    /// the descriptors of an evaluation.
    pub fixed: u64,
    /// Bytes kept per training frame streamed (kept frames, traces never forgotten).
    pub per_streamed_frame: u64,
}

impl MemoryPrior {
    /// A method on the GPL network (`finetune` and the other learned baselines): 128 MiB
    /// and 2 048 frames' worth of f32 values (the activations of a batch and their
    /// gradients, Adam's moments).
    pub fn learned(shape: FrameShape) -> Self {
        MemoryPrior { fixed: (128 << 20) + 2048 * 4 * shape.len() as u64, per_streamed_frame: 0 }
    }

    /// A training-free method: 32 MiB and 256 frames' worth of values.
    pub fn training_free(shape: FrameShape) -> Self {
        MemoryPrior { fixed: (32 << 20) + 256 * 4 * shape.len() as u64, per_streamed_frame: 0 }
    }

    /// The cell's expected peak after `streamed` training frames.
    pub fn at(&self, streamed: u64) -> u64 {
        self.fixed + self.per_streamed_frame * streamed
    }
}

/// What a method is expected to cost before any of its epochs has been measured, relative
/// to `finetune` on the same frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostPrior {
    /// Seconds of a training epoch relative to `finetune`'s (0: nothing is trained).
    pub per_epoch: f64,
    /// Seconds to describe a frame (an evaluation) relative to `finetune`'s network,
    /// ranking included (CoHOG's region matching is part of its describing cost).
    pub per_frame_described: f64,
    /// An epoch passes over every segment streamed so far (`joint`'s cumulative schedule).
    pub cumulative: bool,
}

impl Default for CostPrior {
    /// A learned method like `finetune`.
    fn default() -> Self {
        CostPrior { per_epoch: 1.0, per_frame_described: 1.0, cumulative: false }
    }
}

impl CostPrior {
    /// A learned method that trains at `per_epoch` times `finetune`'s cost and describes
    /// at its cost.
    pub const fn times(per_epoch: f64) -> Self {
        CostPrior { per_epoch, per_frame_described: 1.0, cumulative: false }
    }

    /// A training-free method that describes a frame at `per_frame` times `finetune`'s cost.
    pub const fn training_free(per_frame: f64) -> Self {
        CostPrior { per_epoch: 0.0, per_frame_described: per_frame, cumulative: false }
    }
}

/// The first of `values` outside [0, 1] (or not a number), as a message naming it.
pub fn unit_interval(values: &[(&str, f32)]) -> std::result::Result<(), String> {
    match values.iter().find(|(_, v)| !(0.0..=1.0).contains(v)) {
        Some((name, v)) => Err(format!("{name} must be in [0, 1], got {v}")),
        None => Ok(()),
    }
}

/// The first of `values` that is negative or not finite, as a message naming it.
pub fn nonnegative(values: &[(&str, f32)]) -> std::result::Result<(), String> {
    match values.iter().find(|(_, v)| !(*v >= 0.0 && v.is_finite())) {
        Some((name, v)) => Err(format!("{name} must be finite and ≥ 0, got {v}")),
        None => Ok(()),
    }
}
