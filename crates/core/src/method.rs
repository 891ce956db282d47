//! What the registry needs of a method: its parameter struct ([`MethodParams`]), how to
//! build it ([`Method`], [`BuildCtx`]) and what an epoch is expected to cost
//! ([`CostPrior`], for the progress display). The registry itself (name → constructor)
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

/// The first of `values` that is negative or not finite, as a message naming it.
pub fn nonnegative(values: &[(&str, f32)]) -> std::result::Result<(), String> {
    match values.iter().find(|(_, v)| !(*v >= 0.0 && v.is_finite())) {
        Some((name, v)) => Err(format!("{name} must be finite and ≥ 0, got {v}")),
        None => Ok(()),
    }
}
