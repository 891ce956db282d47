//! The re-implemented methods other than BioSLAM, one file each, all behind `Learner`.
//!
//! This folder is compiled as the `baselines` module of the library crate (see
//! `src/lib.rs`), so the arrows stay one-way: baselines use the harness's data model and
//! trait; only the registry (`src/methods.rs`) names them.
/// The `Learner` methods of a training-free learner: its descriptors never change
/// (`revision`: the harness evaluates each set once), and there is nothing to checkpoint
/// (a resumed run restores it from an empty state).
macro_rules! training_free {
    () => {
        fn revision(&self) -> Option<u64> {
            Some(0)
        }

        fn save_state(&self) -> $crate::error::Result<Option<Vec<u8>>> {
            Ok(Some(Vec::new()))
        }

        fn load_state(&mut self, _bytes: &[u8]) -> $crate::error::Result<()> {
            Ok(())
        }
    };
}

pub mod bow;
pub mod cohog;
pub mod continual;
pub mod gr;
pub mod learned;
pub mod raw;
pub mod regionvlad;
pub mod row_fft;
pub mod scan_context;
pub mod sh_spectrum;

use crate::data::{Frame, FrameShape};
use crate::error::{Error, Result};
use crate::learner::Descriptors;
use rayon::prelude::*;

/// An error naming the method and call when a frame does not have the learner's shape.
pub(crate) fn check_shapes(method: &str, call: &str, shape: FrameShape, frames: &[Frame]) -> Result<()> {
    match frames.iter().find(|f| f.shape != shape) {
        Some(f) => Err(Error::learner(
            method,
            call,
            format!("frame of shape {} given to a learner built for {shape}", f.shape),
        )),
        None => Ok(()),
    }
}

/// Describes every frame independently (in parallel) with `one`, after checking that the
/// frames have the shape the learner was built for.
pub(crate) fn describe_each(
    method: &str,
    shape: FrameShape,
    dim: usize,
    frames: &[Frame],
    one: impl Fn(&Frame) -> Vec<f32> + Sync + Send,
) -> Result<Descriptors> {
    check_shapes(method, "describe", shape, frames)?;
    let rows: Vec<Vec<f32>> = frames.par_iter().map(&one).collect();
    Descriptors::from_vec(frames.len(), dim, rows.concat())
}

/// Mean over channels of a frame, as one H×W plane.
pub(crate) fn channel_mean(frame: &Frame) -> Vec<f32> {
    let s = frame.shape;
    let plane = s.height * s.width;
    let mut out = vec![0.0f32; plane];
    for c in 0..s.channels {
        for (o, v) in out.iter_mut().zip(&frame.data[c * plane..(c + 1) * plane]) {
            *o += v;
        }
    }
    let inv = 1.0 / s.channels.max(1) as f32;
    out.iter_mut().for_each(|v| *v *= inv);
    out
}
