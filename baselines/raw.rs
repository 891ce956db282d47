//! `raw`: the downsampled image itself, L2-normalized. A training-free calibration floor.
use super::{channel_mean, describe_each};
use crate::data::{Frame, FrameShape};
use crate::error::Result;
use crate::learner::{Descriptors, Learner};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::resample::area_resample;
use serde::{Deserialize, Serialize};

/// Parameters of `raw`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawParams {
    /// Height of the downsampled image.
    pub height: usize,
    /// Width of the downsampled image.
    pub width: usize,
    /// `mean` (average the channels) or `all` (keep every channel).
    pub channels: String,
    /// Subtract the descriptor's mean before normalizing (zero-mean cosine).
    pub center: bool,
}

impl Default for RawParams {
    fn default() -> Self {
        RawParams { height: 16, width: 16, channels: "mean".into(), center: false }
    }
}

impl MethodParams for RawParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("height", "height of the downsampled image (area averaging)"),
        ("width", "width of the downsampled image (area averaging)"),
        ("channels", "`mean`: average the channels; `all`: keep each channel"),
        ("center", "subtract the descriptor mean before L2 normalization"),
    ];

    fn check(&self) -> std::result::Result<(), String> {
        if self.height == 0 || self.width == 0 {
            return Err(format!("height and width must be ≥ 1 (got {}×{})", self.height, self.width));
        }
        if self.channels != "mean" && self.channels != "all" {
            return Err(format!("channels must be `mean` or `all` (got `{}`)", self.channels));
        }
        Ok(())
    }
}

/// The `raw` descriptor.
pub struct Raw {
    params: RawParams,
    shape: FrameShape,
}

impl Method for Raw {
    type Params = RawParams;
    const NAME: &'static str = "raw";
    const SUMMARY: &'static str = "downsampled image, L2-normalized (training-free calibration)";
    const SEED_INDEPENDENT: bool = true;

    /// a downsampled image per frame (its measured ratio to `finetune`'s cost, rounded).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::training_free(0.01)
    }
    fn build(params: RawParams, ctx: &BuildCtx) -> Result<Self> {
        Ok(Raw { params, shape: ctx.shape })
    }
}

impl Raw {
    fn describe_one(&self, f: &Frame) -> Vec<f32> {
        let s = f.shape;
        let (h, w) = (self.params.height, self.params.width);
        let mut v = if self.params.channels == "mean" {
            area_resample(&channel_mean(f), s.height, s.width, h, w)
        } else {
            let plane = s.height * s.width;
            (0..s.channels)
                .flat_map(|c| area_resample(&f.data[c * plane..(c + 1) * plane], s.height, s.width, h, w))
                .collect()
        };
        if self.params.center {
            let m = v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
            v.iter_mut().for_each(|x| *x -= m as f32);
        }
        crate::learner::normalize_l2(&mut v);
        v
    }
}

impl Learner for Raw {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        let c = if self.params.channels == "mean" { 1 } else { self.shape.channels };
        c * self.params.height * self.params.width
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        describe_each(Self::NAME, self.shape, self.descriptor_dim(), frames, |f| self.describe_one(f))
    }

    training_free!();
}
