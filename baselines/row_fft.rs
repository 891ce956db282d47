//! `row-fft`: magnitude of the DFT along each image row. A circular column shift (a yaw
//! rotation of the panorama) only changes the phases, so the descriptor is yaw-invariant.
use super::{channel_mean, describe_each};
use crate::data::{Frame, FrameShape};
use crate::error::{Error, Result};
use crate::learner::{Descriptors, Learner};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::resample::area_resample;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Parameters of `row-fft`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RowFftParams {
    /// Number of rows after area-averaging the height (the width is never resampled, so
    /// the invariance to whole-column shifts is exact).
    pub rows: usize,
    /// Number of DFT magnitudes kept per row, |F_0| … |F_{harmonics−1}| (at most W/2 + 1).
    pub harmonics: usize,
    /// Drop |F_0| (the row mean).
    pub drop_dc: bool,
}

impl Default for RowFftParams {
    fn default() -> Self {
        RowFftParams { rows: 32, harmonics: 16, drop_dc: false }
    }
}

impl MethodParams for RowFftParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("rows", "rows after area-averaging the height (the width is kept: exact yaw invariance)"),
        ("harmonics", "DFT magnitudes kept per row, from the DC term up (≤ W/2 + 1)"),
        ("drop_dc", "drop the DC magnitude (row mean) of each row"),
    ];

    fn check(&self) -> std::result::Result<(), String> {
        if self.rows == 0 || self.harmonics == 0 {
            return Err("rows and harmonics must be ≥ 1".into());
        }
        if self.drop_dc && self.harmonics < 2 {
            return Err("drop_dc needs harmonics ≥ 2".into());
        }
        Ok(())
    }
}

/// The `row-fft` descriptor.
pub struct RowFft {
    params: RowFftParams,
    shape: FrameShape,
    fft: Arc<dyn Fft<f32>>,
}

impl Method for RowFft {
    type Params = RowFftParams;
    const NAME: &'static str = "row-fft";
    const SUMMARY: &'static str = "DFT magnitude along each row: yaw-invariant, training-free";
    const SEED_INDEPENDENT: bool = true;

    /// one FFT per row (its measured ratio to `finetune`'s cost, rounded).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::training_free(0.01)
    }
    fn build(params: RowFftParams, ctx: &BuildCtx) -> Result<Self> {
        let max = ctx.shape.width / 2 + 1;
        if params.harmonics > max {
            return Err(Error::Method {
                method: Self::NAME.into(),
                message: format!(
                    "harmonics = {} exceeds W/2 + 1 = {max} for frames of width {}",
                    params.harmonics, ctx.shape.width
                ),
            });
        }
        let fft = FftPlanner::new().plan_fft_forward(ctx.shape.width);
        Ok(RowFft { params, shape: ctx.shape, fft })
    }
}

impl RowFft {
    fn describe_one(&self, f: &Frame) -> Vec<f32> {
        let s = f.shape;
        let plane = area_resample(&channel_mean(f), s.height, s.width, self.params.rows, s.width);
        let first = usize::from(self.params.drop_dc);
        let mut out = Vec::with_capacity(self.descriptor_dim());
        let mut buf = vec![Complex32::new(0.0, 0.0); s.width];
        for row in plane.chunks(s.width) {
            for (b, &v) in buf.iter_mut().zip(row) {
                *b = Complex32::new(v, 0.0);
            }
            self.fft.process(&mut buf);
            out.extend(buf[first..self.params.harmonics].iter().map(|c| c.norm()));
        }
        crate::learner::normalize_l2(&mut out);
        out
    }
}

impl Learner for RowFft {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.params.rows * (self.params.harmonics - usize::from(self.params.drop_dc))
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        describe_each(Self::NAME, self.shape, self.descriptor_dim(), frames, |f| self.describe_one(f))
    }

    training_free!();
}
