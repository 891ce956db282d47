//! `bow`: a DBoW2-style bag of binary words (Gálvez-López & Tardós, "Bags of Binary Words
//! for Fast Place Recognition in Image Sequences", T-RO 2012).
//!
//! Steps:
//! 1. **Image**: grayscale (mean over channels, 8 bits), upsampled by `upsample`
//!    (bilinear) so that FAST's 3-px circle and BRIEF's 31-px patch see structures of a
//!    64 × 64 panorama, then padded by `PAD` px: *circularly* along the width (the azimuth
//!    wraps, so a structure cut by the seam is whole) and by edge replication along the
//!    height.
//! 2. **Keypoints** in the unpadded area: FAST-9 corners (imageproc) with threshold
//!    `fast_threshold`, the `max_keypoints` of highest score (ties: raster order); or, with
//!    `detector = "grid"`, a dense grid every `grid_step` px (range images are smooth and
//!    can have few corners).
//! 3. **BRIEF** (imageproc; 256 tests, 31 × 31 patch, box-smoothed test points): one fixed
//!    pattern of test pairs for every run, drawn from an isotropic Gaussian (σ = 6.6 px) by
//!    a generator of fixed seed, as DBoW2 is used with ORB's fixed pattern.
//! 4. **Vocabulary tree**, learned on the first training segment and then fixed (DBoW2 is
//!    used with a pre-trained vocabulary): hierarchical k-means with `branching` children
//!    per node and `depth` levels, k-means++ seeding, Hamming distance, centroids by
//!    bitwise majority (a bit is set when at least half the members have it, as DBoW2's
//!    `FORB::meanValue`); a node with no more descriptors than `branching` gets one child
//!    per descriptor, each its own word (DBoW2's trivial case of `HKmeansStep`). Words
//!    are the leaves.
//! 5. **Weights**: tf-idf, idf_i = ln(N / n_i) over the N training images (n_i: images
//!    containing word i); a descriptor's word is found by descending the tree to the
//!    nearest child (Hamming, ties: first child) at every level.
//! 6. **Vector**: tf-idf over the `branching^depth` word slots, L1-normalized. **Score**:
//!    Σ_i min(v_i, w_i), DBoW2's L1 score, which equals 1 − ½‖v − w‖₁ for L1-normalized
//!    non-negative vectors (and is 0 against an empty vector).
//!
//! Before the first segment there is no vocabulary: every frame has the empty vector and
//! every pair scores 0 (the untrained baseline of the R matrix).
//!
//! Parameters, theirs and ours: the DBoW2 paper's vocabulary has k = 10, L = 6 (10⁶
//! words, trained offline on ≈ 10 000 images), its demo k = 9, L = 3; ours k = 10, L = 3
//! (10³ word slots), as the vocabulary is learned on one segment of a few hundred
//! frames. Remaining differences, by reason: the vocabulary comes from the stream's first
//! segment (no external training set: the harness runs without a download); FAST and
//! BRIEF run on the 2× upsampled, circularly padded panorama (a 64 × 64 frame is smaller
//! than BRIEF's patch); the BRIEF test pattern is drawn by us (DBoW2 takes its
//! descriptor's); k-means stops after `kmeans_iterations` (theirs: at convergence); only
//! the L1 score ranks the references (DBoW2's loop detector adds the direct index,
//! temporal consistency and a geometric check, which are not part of the place score).
//! Checked against DBoW2's definitions: tf = occurrences / words of the image, idf =
//! ln(N / n_i), L1 normalization, the L1 score (`L1Scoring`: −½ Σ (|v − w| − |v| − |w|) =
//! Σ min(v, w)), descent to the first nearest child, the trivial case of `HKmeansStep`,
//! k-means++ seeding and the bitwise-majority mean of `FORB`.
use super::{channel_mean, check_shapes};
use crate::data::{Frame, FrameShape, Segment};
use crate::error::{Error, Result};
use crate::learner::{Descriptors, EpochStats, Learner, MemoryActivity, Similarity, TrainCtx};
use crate::method::{BuildCtx, Method, MethodParams};
use image::imageops::{resize, FilterType};
use image::GrayImage;
use imageproc::binary_descriptors::brief::{brief, TestPair};
use imageproc::corners::corners_fast9;
use imageproc::point::Point;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Padding around the upsampled image: BRIEF needs keypoints ≥ 17 px from the edges.
pub const PAD: u32 = 20;
/// Bits of a BRIEF descriptor.
pub const BITS: usize = 256;
const WORDS64: usize = BITS / 64;
/// A binary descriptor.
pub type Bits = [u64; WORDS64];

/// Parameters of `bow`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BowParams {
    pub upsample: usize,
    pub detector: String,
    pub fast_threshold: u8,
    pub max_keypoints: usize,
    pub grid_step: usize,
    pub branching: usize,
    pub depth: usize,
    pub kmeans_iterations: usize,
}

impl Default for BowParams {
    fn default() -> Self {
        BowParams {
            upsample: 2,
            detector: "fast".into(),
            fast_threshold: 20,
            max_keypoints: 300,
            grid_step: 6,
            branching: 10,
            depth: 3,
            kmeans_iterations: 10,
        }
    }
}

impl MethodParams for BowParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("upsample", "integer upsampling of the grayscale image before detection (bilinear)"),
        ("detector", "`fast` (FAST-9 corners) or `grid` (dense keypoints every grid_step px)"),
        ("fast_threshold", "FAST intensity threshold on 0–255 (ORB's default 20)"),
        ("max_keypoints", "keypoints kept per image, by FAST score"),
        ("grid_step", "spacing of the dense grid, px of the upsampled image"),
        ("branching", "children per vocabulary node, k (DBoW2 paper: 10, its demo: 9)"),
        ("depth", "levels of the vocabulary tree, L (DBoW2 paper: 6, its demo: 3)"),
        ("kmeans_iterations", "maximum k-means iterations per node"),
    ];

    fn check(&self) -> std::result::Result<(), String> {
        if self.detector != "fast" && self.detector != "grid" {
            return Err(format!("detector = `{}`: expected `fast` or `grid`", self.detector));
        }
        if self.upsample == 0 || self.max_keypoints == 0 || self.grid_step == 0 || self.kmeans_iterations == 0 {
            return Err("upsample, max_keypoints, grid_step and kmeans_iterations must be ≥ 1".into());
        }
        if self.branching < 2 || self.depth == 0 || self.branching.pow(self.depth as u32) > 1 << 20 {
            return Err("branching ≥ 2, depth ≥ 1 and branching^depth ≤ 2^20 word slots".into());
        }
        Ok(())
    }
}

/// Hamming distance of two descriptors.
#[inline]
pub fn hamming(a: &Bits, b: &Bits) -> u32 {
    a.iter().zip(b).map(|(x, y)| (x ^ y).count_ones()).sum()
}

/// One node of the vocabulary tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Node {
    pub centroid: Bits,
    pub children: Vec<u32>,
    /// Word index for a leaf.
    pub word: Option<u32>,
}

/// The vocabulary: a tree (node 0 is the root, whose centroid is unused) and idf weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vocabulary {
    pub nodes: Vec<Node>,
    pub idf: Vec<f32>,
}

/// Bitwise majority of members: a bit is set when at least ⌈n/2⌉ members have it.
pub fn majority(members: &[&Bits]) -> Bits {
    let n = members.len();
    let need = n.div_ceil(2);
    let mut out = [0u64; WORDS64];
    for (w, o) in out.iter_mut().enumerate() {
        for bit in 0..64 {
            let count = members.iter().filter(|m| m[w] >> bit & 1 == 1).count();
            if n > 0 && count >= need {
                *o |= 1 << bit;
            }
        }
    }
    out
}

/// Index of the nearest centroid (first on ties).
fn nearest<'a>(d: &Bits, centroids: impl IntoIterator<Item = &'a Bits>) -> usize {
    let mut best = (u32::MAX, 0);
    for (i, c) in centroids.into_iter().enumerate() {
        let h = hamming(d, c);
        if h < best.0 {
            best = (h, i);
        }
    }
    best.1
}

/// k-means on binary descriptors (k-means++ seeding, majority centroids); returns the
/// centroids and the assignment of every descriptor.
pub fn kmeans_binary(descs: &[&Bits], k: usize, iterations: usize, rng: &mut ChaCha8Rng) -> (Vec<Bits>, Vec<usize>) {
    let mut centroids: Vec<Bits> = vec![*descs[rng.random_range(0..descs.len())]];
    let mut dist: Vec<f64> = descs.iter().map(|d| hamming(d, &centroids[0]) as f64).collect();
    while centroids.len() < k {
        let total: f64 = dist.iter().map(|d| d * d).sum();
        if total == 0.0 {
            break; // fewer distinct descriptors than k
        }
        let mut t = rng.random_range(0.0..total);
        let mut pick = descs.len() - 1;
        for (i, d) in dist.iter().enumerate() {
            t -= d * d;
            if t < 0.0 {
                pick = i;
                break;
            }
        }
        centroids.push(*descs[pick]);
        let c = centroids.last().unwrap();
        for (d, x) in dist.iter_mut().zip(descs) {
            *d = d.min(hamming(x, c) as f64);
        }
    }
    let mut assign: Vec<usize> = descs.par_iter().map(|d| nearest(d, &centroids)).collect();
    for _ in 0..iterations {
        let new: Vec<Bits> = (0..centroids.len())
            .map(|c| {
                let members: Vec<&Bits> = descs.iter().zip(&assign).filter(|(_, &a)| a == c).map(|(d, _)| *d).collect();
                if members.is_empty() {
                    centroids[c]
                } else {
                    majority(&members)
                }
            })
            .collect();
        centroids = new;
        let next: Vec<usize> = descs.par_iter().map(|d| nearest(d, &centroids)).collect();
        if next == assign {
            break;
        }
        assign = next;
    }
    (centroids, assign)
}

impl Vocabulary {
    /// Builds the tree on the descriptors of `images` (one list per training image).
    pub fn build(images: &[Vec<Bits>], branching: usize, depth: usize, iterations: usize, seed: u64) -> Vocabulary {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xB0B0_0001);
        let all: Vec<&Bits> = images.iter().flatten().collect();
        let mut nodes = vec![Node { centroid: [0; WORDS64], children: Vec::new(), word: None }];
        let mut words = 0u32;
        // Depth-first, children in cluster order.
        let mut stack: Vec<(usize, Vec<&Bits>, usize)> = vec![(0, all, 0)];
        while let Some((node, descs, level)) = stack.pop() {
            if level == depth || descs.is_empty() {
                nodes[node].word = Some(words);
                words += 1;
                continue;
            }
            if descs.len() <= branching.max(1) {
                // DBoW2's trivial case (`HKmeansStep`): one child per descriptor, each its
                // own word (DBoW2 extends each by single-child nodes down to the last level,
                // which a descriptor descends deterministically: the same words).
                let mut children = Vec::new();
                for d in &descs {
                    children.push(nodes.len() as u32);
                    nodes.push(Node { centroid: **d, children: Vec::new(), word: Some(words) });
                    words += 1;
                }
                nodes[node].children = children;
                continue;
            }
            let (centroids, assign) = kmeans_binary(&descs, branching, iterations, &mut rng);
            let mut children = Vec::new();
            let mut pending = Vec::new();
            for (c, centroid) in centroids.iter().enumerate() {
                let members: Vec<&Bits> = descs.iter().zip(&assign).filter(|(_, &a)| a == c).map(|(d, _)| *d).collect();
                if members.is_empty() {
                    continue;
                }
                let id = nodes.len();
                nodes.push(Node { centroid: *centroid, children: Vec::new(), word: None });
                children.push(id as u32);
                pending.push((id, members, level + 1));
            }
            nodes[node].children = children;
            // Pushed in reverse so that the first child is expanded first.
            stack.extend(pending.into_iter().rev());
        }
        let mut vocab = Vocabulary { nodes, idf: vec![0.0; words as usize] };
        let n = images.len() as f64;
        let mut containing = vec![0usize; words as usize];
        for img in images {
            let mut seen: Vec<u32> = img.iter().map(|d| vocab.word(d)).collect();
            seen.sort_unstable();
            seen.dedup();
            seen.iter().for_each(|&w| containing[w as usize] += 1);
        }
        vocab.idf = containing.iter().map(|&c| if c == 0 { 0.0 } else { (n / c as f64).ln() as f32 }).collect();
        vocab
    }

    /// The word of a descriptor: the leaf reached by descending to the nearest child.
    pub fn word(&self, d: &Bits) -> u32 {
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if let Some(w) = n.word {
                return w;
            }
            let i = nearest(d, n.children.iter().map(|&c| &self.nodes[c as usize].centroid));
            node = n.children[i] as usize;
        }
    }

    /// Number of words (leaves).
    pub fn words(&self) -> usize {
        self.idf.len()
    }

    /// L1-normalized tf-idf vector of an image's descriptors over `slots` entries.
    pub fn transform(&self, descs: &[Bits], slots: usize) -> Vec<f32> {
        let mut v = vec![0.0f32; slots];
        if descs.is_empty() {
            return v;
        }
        let tf = 1.0 / descs.len() as f32;
        for d in descs {
            let w = self.word(d) as usize;
            v[w] += tf * self.idf[w];
        }
        let sum: f32 = v.iter().sum();
        if sum > 0.0 {
            v.iter_mut().for_each(|x| *x /= sum);
        }
        v
    }
}

/// DBoW2's L1 score Σ min(v_i, w_i) (= 1 − ½‖v − w‖₁ for L1-normalized vectors).
pub fn l1_score(v: &[f32], w: &[f32]) -> f32 {
    v.iter().zip(w).map(|(a, b)| a.min(*b)).sum()
}

/// The `bow` method.
pub struct Bow {
    params: BowParams,
    shape: FrameShape,
    seed: u64,
    pairs: Vec<TestPair>,
    vocabulary: Option<Vocabulary>,
}

/// The fixed BRIEF pattern: 256 pairs in the 31 × 31 patch, Gaussian around its centre.
fn test_pairs() -> Vec<TestPair> {
    let mut rng = ChaCha8Rng::seed_from_u64(0xB41E_F256);
    let mut gauss = || loop {
        // Box–Muller, σ = 6.6 px around the patch centre 16 (imageproc's convention).
        let (u1, u2): (f64, f64) = (rng.random_range(f64::EPSILON..1.0), rng.random_range(0.0..1.0));
        let v = 16.0 + 6.6 * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
        if (0.0..31.0).contains(&v) {
            return v as u32;
        }
    };
    (0..BITS).map(|_| TestPair { p0: Point::new(gauss(), gauss()), p1: Point::new(gauss(), gauss()) }).collect()
}

impl Method for Bow {
    type Params = BowParams;
    const NAME: &'static str = "bow";
    const SUMMARY: &'static str =
        "DBoW2-style bag of binary words: FAST + BRIEF, Hamming vocabulary tree from the first segment, tf-idf, L1 score";

    /// features and a vocabulary lookup per frame, the tree built once (its measured ratio to `finetune`'s cost, rounded).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::training_free(0.4)
    }
    fn build(params: BowParams, ctx: &BuildCtx) -> Result<Self> {
        Ok(Bow { params, shape: ctx.shape, seed: ctx.seed, pairs: test_pairs(), vocabulary: None })
    }
}

impl Bow {
    /// The padded, upsampled 8-bit image of a grayscale plane in [0, 1].
    pub fn prepare(&self, plane: &[f32], height: usize, width: usize) -> GrayImage {
        let u = self.params.upsample as u32;
        let bytes: Vec<u8> = plane.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        let small = GrayImage::from_raw(width as u32, height as u32, bytes).expect("h × w buffer");
        let big =
            if u == 1 { small } else { resize(&small, width as u32 * u, height as u32 * u, FilterType::Triangle) };
        let (w, h) = big.dimensions();
        GrayImage::from_fn(w + 2 * PAD, h + 2 * PAD, |x, y| {
            let sx = (x + w - PAD % w) % w; // circular along the width
            let sy = y.saturating_sub(PAD).min(h - 1); // replicated along the height
            *big.get_pixel(sx, sy)
        })
    }

    /// Keypoints of a prepared image, inside the unpadded area.
    pub fn keypoints(&self, img: &GrayImage) -> Vec<Point<u32>> {
        let (w, h) = (img.width() - 2 * PAD, img.height() - 2 * PAD);
        let inside = |x: u32, y: u32| x >= PAD && x < PAD + w && y >= PAD && y < PAD + h;
        if self.params.detector == "grid" {
            let s = self.params.grid_step as u32;
            let mut pts = Vec::new();
            for y in (PAD + s / 2..PAD + h).step_by(s as usize) {
                for x in (PAD + s / 2..PAD + w).step_by(s as usize) {
                    pts.push(Point::new(x, y));
                }
            }
            return pts;
        }
        let mut corners: Vec<_> =
            corners_fast9(img, self.params.fast_threshold).into_iter().filter(|c| inside(c.x, c.y)).collect();
        corners.sort_by(|a, b| b.score.total_cmp(&a.score).then((a.y, a.x).cmp(&(b.y, b.x))));
        corners.truncate(self.params.max_keypoints);
        corners.into_iter().map(|c| Point::new(c.x, c.y)).collect()
    }

    /// BRIEF descriptors of a frame's keypoints.
    pub fn features(&self, f: &Frame) -> Result<Vec<Bits>> {
        let img = self.prepare(&channel_mean(f), f.shape.height, f.shape.width);
        let kps = self.keypoints(&img);
        if kps.is_empty() {
            return Ok(Vec::new());
        }
        let (descs, _) =
            brief(&img, &kps, BITS, Some(&self.pairs)).map_err(|e| Error::learner(Self::NAME, "describe", e))?;
        Ok(descs
            .iter()
            .map(|d| {
                let mut b = [0u64; WORDS64];
                for (i, chunk) in d.bits.iter().enumerate() {
                    b[2 * i] = *chunk as u64;
                    b[2 * i + 1] = (*chunk >> 64) as u64;
                }
                b
            })
            .collect())
    }

    fn slots(&self) -> usize {
        self.params.branching.pow(self.params.depth as u32)
    }

    /// The vocabulary, once learned.
    pub fn vocabulary(&self) -> Option<&Vocabulary> {
        self.vocabulary.as_ref()
    }
}

impl Learner for Bow {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.slots()
    }

    fn similarity(&self) -> Similarity {
        Similarity::Pairwise
    }

    fn score_pair(&self, query: &[f32], reference: &[f32]) -> f32 {
        l1_score(query, reference)
    }

    /// Two versions: before and after the vocabulary (fixed once learned).
    fn revision(&self) -> Option<u64> {
        Some(u64::from(self.vocabulary.is_some()))
    }

    fn train_epoch(&mut self, segment: &Segment, _ctx: &mut TrainCtx) -> Result<EpochStats> {
        if self.vocabulary.is_some() {
            return Ok(EpochStats::default());
        }
        check_shapes(Self::NAME, "train_epoch", self.shape, &segment.frames)?;
        let images: Vec<Vec<Bits>> = segment.frames.par_iter().map(|f| self.features(f)).collect::<Result<_>>()?;
        let p = &self.params;
        self.vocabulary = Some(Vocabulary::build(&images, p.branching, p.depth, p.kmeans_iterations, self.seed));
        Ok(EpochStats::default())
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        check_shapes(Self::NAME, "describe", self.shape, frames)?;
        let slots = self.slots();
        let rows: Vec<Vec<f32>> = frames
            .par_iter()
            .map(|f| match &self.vocabulary {
                None => Ok(vec![0.0; slots]),
                Some(v) => Ok(v.transform(&self.features(f)?, slots)),
            })
            .collect::<Result<_>>()?;
        Descriptors::from_vec(frames.len(), slots, rows.concat())
    }

    fn memory(&self) -> Option<MemoryActivity> {
        None
    }

    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        serde_json::to_vec(&self.vocabulary)
            .map(Some)
            .map_err(|e| Error::learner(Self::NAME, "save_state", e.to_string()))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let v: Option<Vocabulary> =
            serde_json::from_slice(bytes).map_err(|e| Error::learner(Self::NAME, "load_state", e.to_string()))?;
        if let Some(voc) = &v {
            let leaves = voc.nodes.iter().filter(|n| n.word.is_some()).count();
            if leaves != voc.idf.len() || voc.idf.len() > self.slots() {
                return Err(Error::learner(Self::NAME, "load_state", "vocabulary does not match the parameters"));
            }
        }
        self.vocabulary = v;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::{prop, prop_assert, proptest};
    use rand::Rng;

    fn random_bits(rng: &mut ChaCha8Rng) -> Bits {
        [rng.random(), rng.random(), rng.random(), rng.random()]
    }

    #[test]
    fn majority_by_hand_and_hamming_to_itself() {
        let a = [0b1100u64, 0, 0, 0];
        let b = [0b1010u64, 0, 0, 0];
        let c = [0b0110u64, 0, 0, u64::MAX];
        // Bit 1: 2 of 3, bit 2: 2 of 3, bit 3: 2 of 3 → 0b1110; the last word: 1 of 3 → 0.
        assert_eq!(majority(&[&a, &b, &c]), [0b1110, 0, 0, 0]);
        // Even counts: half is enough (DBoW2's ⌈n/2⌉).
        assert_eq!(majority(&[&a, &b]), [0b1110, 0, 0, 0]);
        assert_eq!(hamming(&c, &c), 0);
        assert_eq!(hamming(&a, &b), 2);
        assert_eq!(hamming(&[0; 4], &[u64::MAX; 4]), 256);
    }

    #[test]
    fn every_descriptor_descends_to_the_nearest_child_at_every_level() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let images: Vec<Vec<Bits>> = (0..20).map(|_| (0..40).map(|_| random_bits(&mut rng)).collect()).collect();
        let voc = Vocabulary::build(&images, 4, 3, 10, 1);
        assert!(voc.words() > 16 && voc.words() <= 64, "{}", voc.words());
        for d in images.iter().flatten().take(200) {
            let mut node = 0usize;
            while voc.nodes[node].word.is_none() {
                let ch = &voc.nodes[node].children;
                let dists: Vec<u32> = ch.iter().map(|&c| hamming(d, &voc.nodes[c as usize].centroid)).collect();
                let min = *dists.iter().min().unwrap();
                let first = dists.iter().position(|&x| x == min).unwrap();
                node = ch[first] as usize;
            }
            assert_eq!(voc.nodes[node].word, Some(voc.word(d)));
        }
    }

    #[test]
    fn a_word_in_every_image_has_zero_idf() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let common = random_bits(&mut rng);
        let rare = random_bits(&mut rng);
        let mut images: Vec<Vec<Bits>> = (0..6).map(|_| vec![common]).collect();
        images[0].push(rare);
        let voc = Vocabulary::build(&images, 2, 1, 5, 0);
        assert_eq!(voc.words(), 2);
        let wc = voc.word(&common) as usize;
        let wr = voc.word(&rare) as usize;
        assert_ne!(wc, wr);
        assert_eq!(voc.idf[wc], 0.0);
        assert!((voc.idf[wr] - (6.0f32).ln()).abs() < 1e-6);
        // An image of only the common word has the empty vector.
        assert_eq!(voc.transform(&[common], 2), vec![0.0, 0.0]);
        assert_eq!(voc.transform(&[common, rare], 2)[wr], 1.0);
    }

    #[test]
    fn the_l1_score_by_hand_as_dbow2_defines_it() {
        // v = (½, ½, 0), w = (¼, ¼, ½): Σ min = ½; DBoW2's −½ Σ (|v − w| − |v| − |w|) =
        // −½ ((¼ − ½ − ¼) + (¼ − ½ − ¼) + (½ − 0 − ½)) = ½; 1 − ½ ‖v − w‖₁ = 1 − ½ · 1 = ½.
        assert_eq!(l1_score(&[0.5, 0.5, 0.0], &[0.25, 0.25, 0.5]), 0.5);
        assert_eq!(l1_score(&[0.5, 0.5, 0.0], &[0.5, 0.5, 0.0]), 1.0);
        assert_eq!(l1_score(&[1.0, 0.0], &[0.0, 1.0]), 0.0);
        assert_eq!(l1_score(&[0.0, 0.0], &[0.3, 0.7]), 0.0, "an empty vector scores 0");
    }

    #[test]
    fn a_node_with_at_most_k_descriptors_gives_each_its_own_word() {
        // DBoW2's trivial case: 3 descriptors under k = 10 are 3 words (not one), at the
        // root as below it, each descriptor descending to its own.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let d: Vec<Bits> = (0..3).map(|_| random_bits(&mut rng)).collect();
        let voc = Vocabulary::build(std::slice::from_ref(&d), 10, 3, 5, 0);
        assert_eq!(voc.words(), 3);
        let w: Vec<u32> = d.iter().map(|x| voc.word(x)).collect();
        assert_eq!(w, vec![0, 1, 2]);
        // 12 descriptors, k = 10: the root splits by k-means; every child holding at most 10
        // gives one word per descriptor, so 12 distinct descriptors make 12 words.
        let many: Vec<Bits> = (0..12).map(|_| random_bits(&mut rng)).collect();
        let voc = Vocabulary::build(std::slice::from_ref(&many), 10, 3, 5, 0);
        assert_eq!(voc.words(), 12);
        let mut seen: Vec<u32> = many.iter().map(|x| voc.word(x)).collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 12);
    }

    fn frame(seed: u32) -> Frame {
        let meta = crate::data::FrameMeta {
            id: crate::data::FrameId(seed),
            domain: "a".into(),
            trajectory: "t".into(),
            visit: 0,
            index: seed,
            position: [seed as f64, 0.0, 0.0],
            yaw: 0.0,
            timestamp: 0.0,
        };
        // Blocks of random brightness, 4 to 16 px: plenty of FAST corners, of varied kinds.
        let mut rng = ChaCha8Rng::seed_from_u64(seed as u64);
        let side = 4 + 4 * (seed as usize % 4);
        let per_row = 64usize.div_ceil(side);
        let blocks: Vec<f32> = (0..per_row * per_row).map(|_| rng.random_range(0.0..1.0)).collect();
        let data = (0..64 * 64).map(|i| blocks[(i / 64 / side) * per_row + (i % 64) / side]).collect();
        Frame { meta, shape: FrameShape { channels: 1, height: 64, width: 64 }, data }
    }

    fn bow(detector: &str) -> Bow {
        let params =
            BowParams { detector: detector.into(), branching: 4, depth: 3, max_keypoints: 40, ..Default::default() };
        Bow::build(params, &BuildCtx { seed: 0, shape: FrameShape { channels: 1, height: 64, width: 64 } }).unwrap()
    }

    #[test]
    fn padding_is_circular_along_the_width_and_replicated_along_the_height() {
        let b = Bow { params: BowParams { upsample: 1, ..Default::default() }, ..bow("fast") };
        let f = frame(1);
        let img = b.prepare(&f.data, 64, 64);
        assert_eq!(img.dimensions(), (64 + 2 * PAD, 64 + 2 * PAD));
        for (x, y) in [(0u32, 0u32), (5, 30), (PAD, PAD), (PAD + 63, PAD + 10), (PAD + 64, 50), (103, 103)] {
            let sx = (x as i64 - PAD as i64).rem_euclid(64) as usize;
            let sy = (y as i64 - PAD as i64).clamp(0, 63) as usize;
            assert_eq!(img.get_pixel(x, y)[0], (f.data[sy * 64 + sx] * 255.0).round() as u8, "({x}, {y})");
        }
    }

    #[test]
    fn brief_features_are_deterministic_and_identical_images_score_one() {
        for detector in ["fast", "grid"] {
            let mut b = bow(detector);
            let f = frame(2);
            let a = b.features(&f).unwrap();
            assert!(a.len() >= 20, "{detector}: {} keypoints", a.len());
            assert!(a.iter().zip(&b.features(&f).unwrap()).all(|(x, y)| hamming(x, y) == 0));
            let segment = Segment {
                index: 0,
                index_in_trajectory: 0,
                domain: "a".into(),
                trajectory: "t".into(),
                frames: (0..24).map(frame).collect(),
                positive_radius_m: 3.0,
                negative_radius_m: 10.0,
            };
            let before = b.describe(&segment.frames[..2]).unwrap();
            assert!(before.data.iter().all(|&v| v == 0.0), "no vocabulary yet: empty vectors");
            b.train_epoch(&segment, &mut TrainCtx::new(0, 0, 1, 1, 3.0, 10.0)).unwrap();
            let words = b.vocabulary().unwrap().words();
            assert!(words > 16 && words <= 64, "{words}");
            let d = b.describe(&[f.clone(), f, frame(30)]).unwrap();
            assert!((l1_score(d.row(0), d.row(1)) - 1.0).abs() < 1e-5);
            assert!((d.row(0).iter().sum::<f32>() - 1.0).abs() < 1e-5, "L1-normalized");
            assert!(l1_score(d.row(0), d.row(2)) < 0.99);
            // The vocabulary is fixed after the first segment.
            let voc = b.vocabulary().unwrap().clone();
            let mut later = segment.clone();
            later.frames = (40..48).map(frame).collect();
            b.train_epoch(&later, &mut TrainCtx::new(0, 1, 2, 1, 3.0, 10.0)).unwrap();
            assert_eq!(b.vocabulary(), Some(&voc));
        }
    }

    proptest! {
        #[test]
        fn l1_score_is_one_minus_half_the_l1_distance(v in prop::collection::vec(0.0f32..1.0, 1..40), seed in 0u64..100) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let w: Vec<f32> = v.iter().map(|_| rng.random_range(0.0f32..1.0)).collect();
            let norm = |x: &[f32]| { let s: f32 = x.iter().sum(); x.iter().map(|a| a / s.max(1e-12)).collect::<Vec<_>>() };
            let (v, w) = (norm(&v), norm(&w));
            let dist: f32 = v.iter().zip(&w).map(|(a, b)| (a - b).abs()).sum();
            prop_assert!((l1_score(&v, &w) - (1.0 - 0.5 * dist)).abs() < 1e-5);
            if v.iter().sum::<f32>() > 0.5 {
                prop_assert!((l1_score(&v, &v) - 1.0).abs() < 1e-5);
            }
        }
    }
}
