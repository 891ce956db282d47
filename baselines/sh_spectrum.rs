//! `sh-spectrum`: training-free rotation-invariant spectrum of the spherical-harmonic
//! transform. Each channel of the panorama is read as a function on the sphere sampled on
//! the Driscoll–Healy grid (rows = colatitude, columns = azimuth), analyzed up to degree
//! B − 1, and described by its energy per degree, sqrt(Σ_m f_lm²). A yaw rotation (a
//! circular column shift) only mixes the coefficients of each degree among themselves, so
//! the descriptor is exactly invariant to it (tests/integration/invariance.rs).
//!
//! Frames whose side is not 2B are area-resampled to 2B×2B first (exact invariance then
//! holds for shifts by whole resampled columns); the default B = W/2 uses the frame as is.
use crate::data::{Frame, FrameShape};
use crate::error::Result;
use crate::learner::{Descriptors, Learner};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::nn::sht::{degree_power, Sht};
use crate::resample::area_resample;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of `sh-spectrum`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShSpectrumParams {
    /// Bandwidth B (grid 2B×2B); 0: half the frame width.
    pub bandwidth: usize,
    /// Compress the per-degree energies with ln(1 + 10·e) before normalization.
    pub log: bool,
    /// Skip degree 0 (the channel mean).
    pub drop_dc: bool,
}

impl Default for ShSpectrumParams {
    fn default() -> Self {
        ShSpectrumParams { bandwidth: 0, log: true, drop_dc: false }
    }
}

impl MethodParams for ShSpectrumParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("bandwidth", "bandwidth B of the transform (grid 2B×2B); 0 = half the frame width"),
        ("log", "compress per-degree energies with ln(1 + 10·e)"),
        ("drop_dc", "drop degree 0 (the channel mean)"),
    ];

    fn check(&self) -> std::result::Result<(), String> {
        if self.bandwidth > 64 {
            return Err(format!("bandwidth {} is above 64 (grid 128×128)", self.bandwidth));
        }
        Ok(())
    }
}

/// The `sh-spectrum` descriptor.
pub struct ShSpectrum {
    params: ShSpectrumParams,
    shape: FrameShape,
    sht: Sht,
}

impl Method for ShSpectrum {
    type Params = ShSpectrumParams;
    const NAME: &'static str = "sh-spectrum";
    const SUMMARY: &'static str = "per-channel energy per degree of the spherical-harmonic transform (yaw-invariant)";
    const SEED_INDEPENDENT: bool = true;

    /// a spherical-harmonic transform per frame (its measured ratio to `finetune`'s cost, rounded).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::training_free(0.15)
    }
    fn build(params: ShSpectrumParams, ctx: &BuildCtx) -> Result<Self> {
        let b = if params.bandwidth == 0 { (ctx.shape.width / 2).max(1) } else { params.bandwidth };
        Ok(ShSpectrum { params, shape: ctx.shape, sht: Sht::new(b) })
    }
}

impl ShSpectrum {
    fn degrees(&self) -> usize {
        self.sht.bandwidth - usize::from(self.params.drop_dc)
    }

    /// Descriptors of a chunk of frames: every channel's grid stacked into one matrix, one
    /// matrix product with the analysis matrix (a GEMM, not one GEMV per channel).
    fn describe_chunk(&self, frames: &[Frame]) -> Vec<f32> {
        let b = self.sht.bandwidth;
        let n = 2 * b;
        let (g, nc) = (n * n, b * b);
        let mut grids = Vec::with_capacity(frames.len() * self.shape.channels * g);
        for f in frames {
            let s = f.shape;
            let plane = s.height * s.width;
            for c in 0..s.channels {
                let ch = &f.data[c * plane..(c + 1) * plane];
                if s.height == n && s.width == n {
                    grids.extend_from_slice(ch);
                } else {
                    grids.extend(area_resample(ch, s.height, s.width, n, n));
                }
            }
        }
        let rows = grids.len() / g;
        let mut coeffs = vec![0.0f32; rows * nc];
        crate::nn::kernels::gemm(&mut coeffs, rows, nc, g, &grids, false, &self.sht.analysis.data, false, false);
        let skip = usize::from(self.params.drop_dc);
        let mut out = Vec::with_capacity(frames.len() * self.descriptor_dim());
        for per_frame in coeffs.chunks(self.shape.channels * nc) {
            let mut d = Vec::with_capacity(self.descriptor_dim());
            for ch in per_frame.chunks(nc) {
                let power = degree_power(ch, b);
                d.extend(power[skip..].iter().map(|&p| {
                    let e = p.max(0.0).sqrt();
                    if self.params.log {
                        (1.0 + 10.0 * e).ln()
                    } else {
                        e
                    }
                }));
            }
            crate::learner::normalize_l2(&mut d);
            out.extend(d);
        }
        out
    }
}

impl Learner for ShSpectrum {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.shape.channels * self.degrees()
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        super::check_shapes(Self::NAME, "describe", self.shape, frames)?;
        let rows: Vec<Vec<f32>> = frames.par_chunks(32).map(|c| self.describe_chunk(c)).collect();
        Descriptors::from_vec(frames.len(), self.descriptor_dim(), rows.concat())
    }

    training_free!();
}
