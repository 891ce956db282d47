//! `regionvlad` (Khaliq et al., "A Holistic Visual Place Recognition Approach Using
//! Lightweight CNNs for Significant ViewPoint and Appearance Changes", T-RO 2019).
//!
//! The CNN is the encoder E of the GPL network with `netvlad`'s three extra convolutions
//! (`context_convs = 3`, [`super::learned::VLAD_CONTEXT_CONVS`]), trained exactly like
//! `netvlad` (E + NetVLAD, triplet loss, naive sequential fine-tuning); at description time
//! its NetVLAD head is not used. Instead, as the paper:
//! 1. **Regions** of the feature map z = E(q) ([64, H/4, W/4], after ReLU): per channel, the
//!    8-connected components of the pixels with activation > 0; each region's energy is its
//!    mean activation in that channel.
//! 2. The `regions` (N, paper default here 32) regions of highest energy over all channels
//!    (ties: channel, then raster order of the first pixel) are kept; each is pooled over
//!    **all** channels: the mean 64-d feature vector over the region's pixels,
//!    L2-normalized (our choice: the paper pools and then VLAD-encodes; normalizing first
//!    keeps regions of different strength comparable).
//! 3. **VLAD** with hard assignment over a vocabulary of `words` (V, default 32) centroids:
//!    per word, the sum of the residuals of the regions assigned to it; signed square root
//!    of every value, then L2 over the whole V × 64 vector.
//! 4. The **vocabulary** is k-means (k-means++, 30 Lloyd iterations) on the regional
//!    descriptors of the latest segment, refit at every segment's end with the CNN as it
//!    is then (non-lifelong: CNN and vocabulary follow the latest segment). Before the first
//!    segment's end it is fitted at the first training epoch, on that segment with the
//!    untrained CNN; before any training every frame has the same constant descriptor.
use super::learned::{Reg, Scheme, Sequential};
use crate::data::{DomainInfo, Frame, FrameShape, Segment};
use crate::error::{Error, Result};
use crate::gpl::GplParams;
use crate::learner::{normalize_l2, Descriptors, EpochStats, Learner, TrainCtx};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::nn::kmeans::kmeans;
use lifelong_core::gpl_docs;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of `regionvlad`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RegionVladParams {
    #[serde(flatten)]
    pub net: GplParams,
    pub regions: usize,
    pub words: usize,
}

impl Default for RegionVladParams {
    fn default() -> Self {
        RegionVladParams {
            net: GplParams {
                context_convs: super::learned::VLAD_CONTEXT_CONVS,
                lr: crate::TUNED_LR_3E4,
                ..GplParams::default()
            },
            regions: 32,
            words: 32,
        }
    }
}

impl MethodParams for RegionVladParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!(
        ("regions", "N: regions of highest mean activation kept per frame"),
        ("words", "V: vocabulary size of the hard-assignment VLAD (k-means on the latest segment)"),
    );

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()?;
        if self.regions == 0 || self.words == 0 {
            return Err("regions and words must be ≥ 1".into());
        }
        Ok(())
    }
}

/// One region of a feature map: channel, energy (mean activation) and its pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    pub channel: usize,
    pub energy: f32,
    pub pixels: Vec<usize>,
}

/// The 8-connected components of the positive pixels of every channel of a [C, H, W]
/// map, each with its mean activation; in channel order, then by first pixel (raster).
pub fn regions_of(map: &[f32], channels: usize, height: usize, width: usize) -> Vec<Region> {
    let plane = height * width;
    let mut out = Vec::new();
    let mut label = vec![false; plane];
    let mut stack = Vec::new();
    for c in 0..channels {
        let m = &map[c * plane..(c + 1) * plane];
        label.iter_mut().for_each(|l| *l = false);
        for start in 0..plane {
            if m[start] <= 0.0 || label[start] {
                continue;
            }
            let mut pixels = Vec::new();
            label[start] = true;
            stack.push(start);
            while let Some(p) = stack.pop() {
                pixels.push(p);
                let (y, x) = ((p / width) as isize, (p % width) as isize);
                for dy in -1..=1isize {
                    for dx in -1..=1isize {
                        let (yy, xx) = (y + dy, x + dx);
                        if yy < 0 || xx < 0 || yy >= height as isize || xx >= width as isize {
                            continue;
                        }
                        let q = yy as usize * width + xx as usize;
                        if m[q] > 0.0 && !label[q] {
                            label[q] = true;
                            stack.push(q);
                        }
                    }
                }
            }
            pixels.sort_unstable();
            let energy = pixels.iter().map(|&p| m[p]).sum::<f32>() / pixels.len() as f32;
            out.push(Region { channel: c, energy, pixels });
        }
    }
    out
}

/// The `n` strongest regions of a [C, H, W] map, each pooled over all channels (mean
/// over its pixels) and L2-normalized: `≤ n` rows of C values.
pub fn regional_descriptors(map: &[f32], channels: usize, height: usize, width: usize, n: usize) -> Vec<Vec<f32>> {
    let mut regions = regions_of(map, channels, height, width);
    // Stable sort: ties keep channel, then raster order.
    regions.sort_by(|a, b| b.energy.total_cmp(&a.energy));
    let plane = height * width;
    regions
        .iter()
        .take(n)
        .map(|r| {
            let mut d: Vec<f32> = (0..channels)
                .map(|c| r.pixels.iter().map(|&p| map[c * plane + p]).sum::<f32>() / r.pixels.len() as f32)
                .collect();
            normalize_l2(&mut d);
            d
        })
        .collect()
}

/// Hard-assignment VLAD of regional descriptors over `words` (V × D, row-major): residual
/// sums per word, signed square root, L2. No region: the constant unit vector.
pub fn vlad(regions: &[Vec<f32>], words: &[f32], dim: usize) -> Vec<f32> {
    let v = words.len() / dim;
    let mut out = vec![0.0f32; v * dim];
    for r in regions {
        let word = (0..v)
            .map(|w| (w, words[w * dim..(w + 1) * dim].iter().zip(r).map(|(a, b)| (a - b) * (a - b)).sum::<f32>()))
            .fold((0, f32::INFINITY), |best, (w, d)| if d < best.1 { (w, d) } else { best })
            .0;
        for (o, (x, c)) in out[word * dim..(word + 1) * dim].iter_mut().zip(r.iter().zip(&words[word * dim..])) {
            *o += x - c;
        }
    }
    out.iter_mut().for_each(|x| *x = x.signum() * x.abs().sqrt());
    normalize_l2(&mut out);
    out
}

/// The `regionvlad` method.
pub struct RegionVlad {
    inner: Sequential,
    params: RegionVladParams,
    shape: FrameShape,
    seed: u64,
    /// V × 64 centroids, once fitted.
    words: Option<Vec<f32>>,
}

impl Method for RegionVlad {
    type Params = RegionVladParams;
    const NAME: &'static str = "regionvlad";
    const SUMMARY: &'static str =
        "RegionVLAD (Khaliq et al. 2019): CNN trained like netvlad, top-N feature-map regions, hard-assignment VLAD";

    /// netvlad's training and the region pooling (the example reports' training time per
    /// cell relative to `finetune`'s, medians over seeds: City 1.56, Campus 1.90).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::times(1.7)
    }
    fn build(params: RegionVladParams, ctx: &BuildCtx) -> Result<Self> {
        let inner = Sequential::build(Self::NAME, Scheme::NetVlad, params.net.clone(), Reg::None, ctx)?;
        Ok(RegionVlad { inner, params, shape: ctx.shape, seed: ctx.seed, words: None })
    }
}

impl RegionVlad {
    fn channels(&self) -> usize {
        self.inner.net().config.channels[2]
    }

    /// Regional descriptors of frames with the current CNN.
    fn regional(&self, frames: &[&[f32]]) -> Vec<Vec<Vec<f32>>> {
        let [c, h, w] = self.inner.net().code_shape();
        let codes = self.inner.net().codes(frames);
        codes.par_chunks((c * h * w).max(1)).map(|z| regional_descriptors(z, c, h, w, self.params.regions)).collect()
    }

    /// Refits the vocabulary on a segment's regional descriptors.
    fn fit_words(&mut self, segment: &Segment) {
        let frames: Vec<&[f32]> = segment.frames.iter().map(|f| f.data.as_slice()).collect();
        let points: Vec<f32> = self.regional(&frames).into_iter().flatten().flatten().collect();
        let c = self.channels();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x5256_4c41_4400 ^ segment.index as u64);
        let km = kmeans(&points, c, self.params.words, 30, &mut rng);
        self.words = Some(km.centroids_padded_to(self.params.words));
    }
}

const MAGIC: &[u8; 8] = b"RVLAD01\n";

impl Learner for RegionVlad {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.params.words * self.channels()
    }

    fn begin_domain(&mut self, domain: &DomainInfo) -> Result<()> {
        self.inner.begin_domain(domain);
        Ok(())
    }

    fn train_epoch(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
        let stats = self.inner.train_epoch(segment, ctx)?;
        if self.words.is_none() && !segment.frames.is_empty() {
            ctx.time("consolidation", |_| self.fit_words(segment));
        }
        Ok(stats)
    }

    fn end_segment(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<()> {
        self.inner.end_segment(segment, ctx)?;
        if !segment.frames.is_empty() {
            ctx.time("consolidation", |_| self.fit_words(segment));
        }
        Ok(())
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        super::check_shapes(Self::NAME, "describe", self.shape, frames)?;
        let dim = self.descriptor_dim();
        let Some(words) = &self.words else {
            let mut d = Descriptors::zeros(frames.len(), dim);
            d.normalize_rows();
            return Ok(d);
        };
        let refs: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
        let c = self.channels();
        let rows: Vec<f32> = self.regional(&refs).par_iter().flat_map_iter(|r| vlad(r, words, c)).collect();
        Descriptors::from_vec(frames.len(), dim, rows)
    }

    fn parameter_count(&self) -> usize {
        self.inner.net().store.numel()
    }

    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let Some(inner) = self.inner.save_state()? else { return Ok(None) };
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&(inner.len() as u64).to_le_bytes());
        out.extend_from_slice(&inner);
        let words = self.words.as_deref().unwrap_or(&[]);
        out.extend_from_slice(&(words.len() as u64).to_le_bytes());
        words.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
        Ok(Some(out))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let err = |m: &str| Error::learner(Self::NAME, "load_state", m.to_string());
        let rest = bytes.strip_prefix(MAGIC.as_slice()).ok_or_else(|| err("not a regionvlad checkpoint"))?;
        let take_len = |b: &[u8]| -> Option<(usize, usize)> {
            let n = u64::from_le_bytes(b.get(..8)?.try_into().ok()?) as usize;
            Some((n, 8))
        };
        let (n, o) = take_len(rest).ok_or_else(|| err("truncated"))?;
        let inner = rest.get(o..o + n).ok_or_else(|| err("truncated network state"))?;
        self.inner.load_state(inner)?;
        let rest = &rest[o + n..];
        let (m, o) = take_len(rest).ok_or_else(|| err("truncated"))?;
        let data = rest.get(o..o + 4 * m).ok_or_else(|| err("truncated vocabulary"))?;
        if rest.len() != o + 4 * m || (m != 0 && m != self.descriptor_dim()) {
            return Err(err("vocabulary of the wrong size"));
        }
        self.words = (m > 0).then(|| data.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_match_components_counted_by_hand() {
        // Channel 0 (4 × 5):      Channel 1:
        //   1 1 0 0 2               0 0 0 0 0
        //   0 1 0 0 0               0 3 3 0 0
        //   0 0 0 4 0               0 0 0 0 0
        //   5 0 0 0 4               0 0 0 0 1
        // Channel 0: {(0,0),(0,1),(1,1)} mean 1; {(0,4)} mean 2; {(2,3),(3,4)} diagonal → one
        // component, mean 4; {(3,0)} mean 5. Channel 1: {(1,1),(1,2)} mean 3; {(3,4)} mean 1.
        #[rustfmt::skip]
        let map = [
            1.0, 1.0, 0.0, 0.0, 2.0,  0.0, 1.0, 0.0, 0.0, 0.0,  0.0, 0.0, 0.0, 4.0, 0.0,  5.0, 0.0, 0.0, 0.0, 4.0,
            0.0, 0.0, 0.0, 0.0, 0.0,  0.0, 3.0, 3.0, 0.0, 0.0,  0.0, 0.0, 0.0, 0.0, 0.0,  0.0, 0.0, 0.0, 0.0, 1.0,
        ];
        let r = regions_of(&map, 2, 4, 5);
        let summary: Vec<(usize, f32, Vec<usize>)> =
            r.iter().map(|x| (x.channel, x.energy, x.pixels.clone())).collect();
        assert_eq!(
            summary,
            vec![
                (0, 1.0, vec![0, 1, 6]),
                (0, 2.0, vec![4]),
                (0, 4.0, vec![13, 19]),
                (0, 5.0, vec![15]),
                (1, 3.0, vec![6, 7]),
                (1, 1.0, vec![19]),
            ]
        );
        // The top 2: channel 0's {15} (5) then its {13, 19} (4); pooled over both channels.
        let d = regional_descriptors(&map, 2, 4, 5, 2);
        assert_eq!(d.len(), 2);
        assert_eq!(d[0], vec![1.0, 0.0]); // pixel 15: (5, 0) normalized
                                          // Pixels 13, 19: channel 0 mean 4, channel 1 mean 0.5 → (4, 0.5)/‖·‖.
        let n = (16.0f32 + 0.25).sqrt();
        assert!((d[1][0] - 4.0 / n).abs() < 1e-6 && (d[1][1] - 0.5 / n).abs() < 1e-6);
    }

    #[test]
    fn vlad_by_hand_is_signed_sqrt_then_l2() {
        // Words (0,0) and (10,10); regions (1,−4) → word 0, residual (1,−4); (9,10) → word 1,
        // residual (−1, 0). Signed sqrt: (1, −2, −1, 0); L2: /√6.
        let v = vlad(&[vec![1.0, -4.0], vec![9.0, 10.0]], &[0.0, 0.0, 10.0, 10.0], 2);
        let s = 6.0f32.sqrt();
        let want = [1.0 / s, -2.0 / s, -1.0 / s, 0.0];
        assert!(v.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6), "{v:?}");
        let empty = vlad(&[], &[0.0, 0.0, 10.0, 10.0], 2);
        assert!((empty.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-6);
    }
}
