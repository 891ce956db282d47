//! `cohog` (Zaffar et al., "CoHOG: A Light-Weight, Compute-Efficient, and Training-Free
//! Visual Place Recognition Technique for Changing Environments", RA-L 2020).
//!
//! Two pipelines:
//! - **`preset = "authors"`: the paper's method as the authors' code computes it**, step
//!   for step, at their sizes (512 × 512, 16-px cells, 961 regions, entropy at 100 × 100
//!   with disk 5, ET = 0.4): [`authors`] lists the steps and the few remaining differences.
//!   Use it to compare with published CoHOG numbers. It costs ≈ 961² × 32 multiply-adds
//!   per pair: fine for a few hundred images, too slow for the synthetic protocols.
//! - **The default: our variant at the frame's native size**, the one the protocols run
//!   (on 64 × 64 panoramas, 512 × 512 adds no detail and costs ≈ 400× per pair). It keeps
//!   the method's idea (HOG regions, entropy-selected query regions, best-match cosine)
//!   and changes these steps, each a choice of ours:
//!   1. gray = mean over channels (theirs: OpenCV's luma), resized by area averaging
//!      (theirs: bilinear) to `size` × `size`, 8 bits;
//!   2. HOG by imageproc: no gamma (theirs: 255 √(g / max)), centred 3-tap gradients and the
//!      Euclidean magnitude (theirs: 5 × 5 Sobel, |0.5 gx + 0.5 gy|), imageproc's binning
//!      and block normalization; cells of `cell` px, 2 × 2-cell blocks at a stride of one
//!      cell, (size/cell − 1)² regions of 4·`bins` values;
//!   3. entropy map: the frame resized (area) to `entropy_size`, rank entropy over a disk
//!      of `entropy_radius` (skimage's `filters.rank.entropy`, as theirs), resized back by
//!      area (theirs: bilinear);
//!   4. goodness: mean entropy / 8 ≥ `et` as theirs, but a region whose HOG block is zero
//!      is never selected, and when fewer than `min_regions` pass, the `min_regions`
//!      regions of highest entropy are taken (range images are smooth and often select
//!      nothing at ET = 0.4; theirs divides by zero there);
//!   5. score: the mean over the query's selected regions of the best cosine with any
//!      reference region (theirs, with binary goodness).
//!
//! The variant's defaults: 64 × 64, 8-px cells (49 regions of 32 values), entropy at
//! 64 × 64 with radius 3: the same cell-to-image and disk-to-image ratios as theirs within
//! 2×.
//!
//! Descriptor row (both): the regions' HOG blocks (row-major over the block grid), then
//! one 0/1 selection flag per region.
pub mod authors;

use super::{channel_mean, describe_each};
use crate::data::{Frame, FrameShape};
use crate::error::{Error, Result};
use crate::learner::{Descriptors, Learner, Similarity};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::resample::area_resample;
use image::GrayImage;
use imageproc::hog::{hog, HogOptions};
use serde::{Deserialize, Serialize};

/// Parameters of `cohog`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CohogParams {
    pub size: usize,
    pub cell: usize,
    pub bins: usize,
    pub et: f32,
    pub entropy_size: usize,
    pub entropy_radius: usize,
    pub min_regions: usize,
    pub preset: String,
}

impl Default for CohogParams {
    fn default() -> Self {
        CohogParams {
            size: 64,
            cell: 8,
            bins: 8,
            et: 0.4,
            entropy_size: 64,
            entropy_radius: 3,
            min_regions: 10,
            preset: String::new(),
        }
    }
}

impl MethodParams for CohogParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("size", "working size: the image is resized to size × size (authors: 512)"),
        ("cell", "HOG cell side in px (authors: 16); blocks are 2 × 2 cells at a stride of 1 cell"),
        ("bins", "signed orientation bins per cell (authors: 8)"),
        ("et", "entropy threshold on mean entropy / 8 bits for a good query region (authors: 0.4)"),
        ("entropy_size", "side of the copy the entropy map is computed on (authors: 100)"),
        ("entropy_radius", "disk radius of the rank entropy, px of that copy (authors: 5)"),
        ("min_regions", "fallback: the highest-entropy regions taken when fewer pass et (0: none)"),
        ("preset", "`authors`: the authors' pipeline step for step at their sizes (512, 16-px cells, entropy 100 / disk 5; see cohog::authors); empty: our native-size variant with the parameters as given"),
    ];

    fn check(&self) -> std::result::Result<(), String> {
        let p = self.resolved()?;
        if p.cell == 0 || p.bins == 0 || p.entropy_size == 0 {
            return Err("cell, bins and entropy_size must be ≥ 1".into());
        }
        if !p.size.is_multiple_of(p.cell) || p.size / p.cell < 2 {
            return Err(format!("size {} must be a multiple of cell {} with at least 2 cells", p.size, p.cell));
        }
        if !(0.0..=1.0).contains(&p.et) {
            return Err(format!("et = {} is outside [0, 1]", p.et));
        }
        Ok(())
    }
}

impl CohogParams {
    /// The parameters with the preset applied. A preset owns the values it sets: giving one
    /// of them a non-default value as well is an error.
    pub fn resolved(&self) -> std::result::Result<CohogParams, String> {
        match self.preset.as_str() {
            "" => Ok(self.clone()),
            "authors" => {
                let d = CohogParams::default();
                if (self.size, self.cell, self.bins, self.entropy_size, self.entropy_radius, self.min_regions)
                    != (d.size, d.cell, d.bins, d.entropy_size, d.entropy_radius, d.min_regions)
                {
                    return Err("preset `authors` sets size, cell, bins, entropy_size, entropy_radius and min_regions (none): give only `et` with it".into());
                }
                Ok(CohogParams {
                    size: authors::SIZE,
                    cell: authors::CELL,
                    bins: authors::BINS,
                    entropy_size: authors::ENTROPY_SIZE,
                    entropy_radius: authors::ENTROPY_RADIUS,
                    min_regions: 0,
                    ..self.clone()
                })
            }
            other => Err(format!("preset = `{other}`: expected `authors` or none")),
        }
    }
}

/// The `cohog` method.
pub struct Cohog {
    params: CohogParams,
    shape: FrameShape,
}

impl Method for Cohog {
    type Params = CohogParams;
    const NAME: &'static str = "cohog";
    const SUMMARY: &'static str =
        "CoHOG (Zaffar et al. 2020): HOG block regions, entropy-selected query regions, best-match cosine; training-free";
    const SEED_INDEPENDENT: bool = true;

    /// region matching in every evaluation (its measured ratio to `finetune`'s cost, rounded).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::training_free(1.5)
    }
    fn build(params: CohogParams, ctx: &BuildCtx) -> Result<Self> {
        let params = params.resolved().map_err(|message| Error::Method { method: Self::NAME.into(), message })?;
        Ok(Cohog { params, shape: ctx.shape })
    }
}

/// Rank entropy in bits of an 8-bit image over a disk of `radius` (pixels outside the
/// image not counted): skimage's `filters.rank.entropy(image, disk(radius))`.
pub fn rank_entropy(image: &[u8], height: usize, width: usize, radius: usize) -> Vec<f32> {
    let r = radius as isize;
    let offsets: Vec<(isize, isize)> = (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dy, dx)))
        .filter(|(dy, dx)| dy * dy + dx * dx <= r * r)
        .collect();
    let mut out = vec![0.0f32; height * width];
    let mut hist = [0u32; 256];
    for y in 0..height as isize {
        for x in 0..width as isize {
            let mut n = 0u32;
            for &(dy, dx) in &offsets {
                let (yy, xx) = (y + dy, x + dx);
                if yy >= 0 && xx >= 0 && (yy as usize) < height && (xx as usize) < width {
                    hist[image[yy as usize * width + xx as usize] as usize] += 1;
                    n += 1;
                }
            }
            let mut e = 0.0f64;
            for &(dy, dx) in &offsets {
                let (yy, xx) = (y + dy, x + dx);
                if yy >= 0 && xx >= 0 && (yy as usize) < height && (xx as usize) < width {
                    let h = &mut hist[image[yy as usize * width + xx as usize] as usize];
                    if *h > 0 {
                        let p = *h as f64 / n as f64;
                        e -= p * p.log2();
                        *h = 0; // each level counted once, and the histogram is left clean
                    }
                }
            }
            out[y as usize * width + x as usize] = e as f32;
        }
    }
    out
}

fn to_u8(plane: &[f32]) -> Vec<u8> {
    plane.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect()
}

impl Cohog {
    /// Regions per side of the block grid.
    fn side(&self) -> usize {
        self.params.size / self.params.cell - 1
    }

    fn regions(&self) -> usize {
        self.side() * self.side()
    }

    fn region_dim(&self) -> usize {
        4 * self.params.bins
    }

    /// Descriptor row of a grayscale plane in [0, 1].
    pub fn describe_plane(&self, plane: &[f32], height: usize, width: usize) -> Vec<f32> {
        let p = &self.params;
        let n = p.size;
        let work = to_u8(&area_resample(plane, height, width, n, n));
        let image = GrayImage::from_raw(n as u32, n as u32, work).expect("n × n buffer");
        let options =
            HogOptions { orientations: p.bins, signed: true, cell_side: p.cell, block_side: 2, block_stride: 1 };
        let mut row = hog(&image, options).expect("size checked to be a multiple of cell");
        debug_assert_eq!(row.len(), self.regions() * self.region_dim());

        let small = to_u8(&area_resample(plane, height, width, p.entropy_size, p.entropy_size));
        let entropy = rank_entropy(&small, p.entropy_size, p.entropy_size, p.entropy_radius);
        let entropy = area_resample(&entropy, p.entropy_size, p.entropy_size, n, n);
        let side = self.side();
        let d = self.region_dim();
        let mut candidates: Vec<(f32, usize)> = Vec::with_capacity(self.regions());
        for a in 0..side {
            for b in 0..side {
                let i = a * side + b;
                if row[i * d..(i + 1) * d].iter().all(|&v| v == 0.0) {
                    continue;
                }
                let mut sum = 0.0f64;
                for y in a * p.cell..(a + 2) * p.cell {
                    sum += entropy[y * n + b * p.cell..y * n + (b + 2) * p.cell].iter().map(|&v| v as f64).sum::<f64>();
                }
                let goodness = (sum / (4 * p.cell * p.cell) as f64 / 8.0) as f32;
                candidates.push((goodness, i));
            }
        }
        let mut flags = vec![0.0f32; self.regions()];
        let good: Vec<usize> = candidates.iter().filter(|c| c.0 >= p.et).map(|c| c.1).collect();
        if good.len() >= p.min_regions.min(candidates.len()) {
            good.iter().for_each(|&i| flags[i] = 1.0);
        } else {
            candidates.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
            candidates.iter().take(p.min_regions).for_each(|c| flags[c.1] = 1.0);
        }
        row.extend_from_slice(&flags);
        row
    }

    /// Number of selected query regions of a descriptor row.
    pub fn selected(&self, row: &[f32]) -> usize {
        row[self.regions() * self.region_dim()..].iter().filter(|&&g| g > 0.0).count()
    }
}

impl Learner for Cohog {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.regions() * (self.region_dim() + 1)
    }

    fn similarity(&self) -> Similarity {
        Similarity::Pairwise
    }

    fn score_pair(&self, query: &[f32], reference: &[f32]) -> f32 {
        let (r, d) = (self.regions(), self.region_dim());
        let flags = &query[r * d..];
        let (mut sum, mut count) = (0.0f32, 0usize);
        for (i, _) in flags.iter().enumerate().filter(|(_, &g)| g > 0.0) {
            let q = &query[i * d..(i + 1) * d];
            let best = reference[..r * d]
                .chunks_exact(d)
                .map(|x| q.iter().zip(x).map(|(a, b)| a * b).sum::<f32>())
                .fold(f32::NEG_INFINITY, f32::max);
            sum += best;
            count += 1;
        }
        if count == 0 {
            0.0
        } else {
            sum / count as f32
        }
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        describe_each(Self::NAME, self.shape, self.descriptor_dim(), frames, |f| {
            if self.params.preset == "authors" {
                authors::describe(f, self.params.et)
            } else {
                self.describe_plane(&channel_mean(f), f.shape.height, f.shape.width)
            }
        })
    }

    training_free!();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn method(params: CohogParams) -> Cohog {
        Cohog { params, shape: FrameShape { channels: 1, height: 64, width: 64 } }
    }

    fn textured(seed: u32) -> Vec<f32> {
        (0..64 * 64)
            .map(|i| {
                let (y, x) = ((i / 64) as f32, (i % 64) as f32);
                let s = seed as f32;
                0.5 + 0.25 * (0.3 * x + 0.11 * s * y).sin()
                    + 0.2 * (0.23 * y * (1.0 + 0.1 * s) + 0.05 * x * x / 8.0).cos()
            })
            .collect()
    }

    #[test]
    fn an_image_scores_one_against_itself_and_less_against_another() {
        let c = method(CohogParams::default());
        let a = c.describe_plane(&textured(1), 64, 64);
        let b = c.describe_plane(&textured(7), 64, 64);
        assert!(c.selected(&a) >= 10);
        assert!((c.score_pair(&a, &a) - 1.0).abs() < 1e-5, "{}", c.score_pair(&a, &a));
        let s = c.score_pair(&a, &b);
        assert!(s < 0.99 && s > 0.0, "{s}");
    }

    #[test]
    fn a_constant_image_selects_no_region_and_scores_zero() {
        let c = method(CohogParams::default());
        let flat = c.describe_plane(&[0.3; 64 * 64], 64, 64);
        assert_eq!(c.selected(&flat), 0);
        let other = c.describe_plane(&textured(2), 64, 64);
        assert_eq!(c.score_pair(&flat, &flat), 0.0);
        assert_eq!(c.score_pair(&flat, &other), 0.0);
    }

    #[test]
    fn the_fallback_takes_the_highest_entropy_regions() {
        // A flat image with one textured 24 × 24 patch: at ET = 0.99 nothing passes, so the
        // min_regions regions of highest entropy are taken, all overlapping the patch.
        let mut plane = vec![0.5f32; 64 * 64];
        let tex = textured(3);
        for y in 8..32 {
            for x in 16..40 {
                plane[y * 64 + x] = tex[y * 64 + x];
            }
        }
        let c = method(CohogParams { et: 0.99, min_regions: 4, ..Default::default() });
        let row = c.describe_plane(&plane, 64, 64);
        assert_eq!(c.selected(&row), 4);
        let flags = &row[49 * 32..];
        for (i, _) in flags.iter().enumerate().filter(|(_, &g)| g > 0.0) {
            let (a, b) = (i / 7, i % 7);
            // Region (a, b) covers rows 8a..8a+16, columns 8b..8b+16.
            assert!(8 * a < 32 && 8 * a + 16 > 8 && 8 * b < 40 && 8 * b + 16 > 16, "region {a},{b}");
        }
        // ET = 0 keeps every region with a gradient.
        let all = method(CohogParams { et: 0.0, ..Default::default() }).describe_plane(&tex, 64, 64);
        assert_eq!(c.selected(&all), 49);
    }

    #[test]
    fn the_authors_preset_gives_961_regions_and_refuses_conflicts() {
        let p = CohogParams { preset: "authors".into(), ..Default::default() };
        let c =
            Cohog::build(p.clone(), &BuildCtx { seed: 0, shape: FrameShape { channels: 1, height: 64, width: 64 } })
                .unwrap();
        assert_eq!(c.regions(), 31 * 31);
        let f = crate::data::test_frame(c.shape, textured(4));
        let d = c.describe(&[f]).unwrap();
        assert_eq!(d.dim, c.descriptor_dim());
        assert!((c.score_pair(d.row(0), d.row(0)) - 1.0).abs() < 1e-5);
        assert!(CohogParams { size: 128, ..p }.check().unwrap_err().contains("preset `authors` sets"));
        assert!(CohogParams { preset: "fast".into(), ..Default::default() }.check().is_err());
    }

    #[test]
    fn rank_entropy_by_hand() {
        // 3 × 3 image, radius 1 (a plus of 5 pixels). Centre: values 1 (itself, up, left,
        // down) and 2 (right) → H = −(0.8·log2 0.8 + 0.2·log2 0.2) = 0.7219. Corner (0,0): itself and two
        // neighbours (0, 1, 1) → H = −(1/3 log2 1/3 + 2/3 log2 2/3) = 0.9183.
        let img = [0u8, 1, 0, 1, 1, 2, 0, 1, 0];
        let e = rank_entropy(&img, 3, 3, 1);
        assert!((e[4] - 0.7219).abs() < 1e-3, "{}", e[4]);
        assert!((e[0] - 0.9183).abs() < 1e-3, "{}", e[0]);
        assert_eq!(rank_entropy(&[7u8; 16], 4, 4, 2), vec![0.0; 16]);
    }
}
