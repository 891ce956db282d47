//! The re-implemented methods other than BioSLAM, one file each, all behind `Learner`.
//!
//! This folder is the crate `lifelong-baselines`: it depends on `lifelong-core` (the data
//! model, the `Learner` and `Method` traits, the GPL network and its shared parameters)
//! and on nothing else of the harness, so the arrows stay one-way; only the harness's
//! registry (`src/registry.rs`) names the baselines.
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

/// Learning rate of the methods whose tuning chose 3 × 10⁻⁴ (`finetune`, `netvlad`,
/// `regionvlad`, `si`, `gr`): on the development protocol it tied with 1 × 10⁻³ on the
/// `seen` ACC and forgot less, or (`netvlad`, `regionvlad`) led it; 1 × 10⁻⁴ learned too
/// little (docs/experiments/tuning.md). `joint`, `ewc` and `bioslam` keep
/// [`TrainConfig`]'s 1 × 10⁻³.
pub const TUNED_LR_3E4: f32 = 3e-4;

pub mod bow;
pub mod cohog;
pub mod continual;
pub mod er;
pub mod gr;
pub mod learned;
pub mod raw;
pub mod regionvlad;
pub mod row_fft;
pub mod scan_context;
pub mod sh_spectrum;

use lifelong_core::{data, error, gpl, learner, method, nn, resample};

use crate::data::{Frame, FrameShape};
use crate::error::Result;
use crate::learner::check_shapes;
use crate::learner::Descriptors;
use rayon::prelude::*;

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
