//! The core of lifelong-bench that every method builds on: the data model (frames,
//! segments, datasets), the `Learner` trait and what the registry needs of a method
//! (`method`), the GPL network with its training and shared parameters (`gpl`), the
//! typed errors, and the geometry helpers (`projection`, `resample`).
//!
//! It names no method: the baselines (crate `lifelong-baselines`) and BioSLAM depend on
//! it, and only the harness's registry names them all.
pub use lifelong_nn as nn;

pub mod data;
pub mod error;
pub mod gpl;
pub mod learner;
pub mod method;
pub mod projection;
pub mod resample;
