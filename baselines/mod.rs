//! The re-implemented methods other than BioSLAM, one file each, all behind `Learner`.
//!
//! This folder is compiled as the `baselines` module of the library crate (see
//! `src/lib.rs`), so the arrows stay one-way: baselines use the harness's data model and
//! trait; only the registry (`src/methods.rs`) names them.
pub mod raw;
pub mod row_fft;

use crate::data::Frame;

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
