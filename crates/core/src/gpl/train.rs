//! Training of the GPL network: augmentation A(q), tuple mining from a segment's metric
//! ground truth, the hardest-pair triplet loss L_loc (paper eq. 7) and Adam steps.
//!
//! A batch holds `batch / 2` anchors drawn without replacement from the segment, each with
//! one positive (a frame within the positive radius, from another visit when there is
//! one). Every row of the batch is then an anchor of a tuple whose positives are the rows
//! within the positive radius and whose negatives are the rows beyond the negative radius
//! (in-batch mining). An epoch is ⌈frames / batch⌉ steps.
//!
//! Mining ([`Mining`]): the paper's L_loc (eq. 7) takes, per query, the hardest pair (the
//! farthest positive and the nearest negative). Measured on synthetic-city (first area1
//! segment, batch 30, Adam 1e-3, `examples/train_probe.rs`), that objective collapses the
//! descriptor to a constant within a few epochs (loss → margin, spread of the descriptors
//! → 0), as batch-hard losses with two views per place are known to: for a barely trained
//! embedding the nearest of 28 negatives is closer than the farthest positive, and
//! shrinking every distance lowers the loss. The default is therefore `all`: the hinge of
//! the hardest positive against every negative, averaged (the NetVLAD/PointNetVLAD form
//! of the same triplet loss), which learns in the same setting. `hardest` keeps the
//! paper's form and the per-query L_loc is always available for rewards
//! ([`crate::nn::Graph::triplet`] on hardest tuples).
use super::Gpl;
use crate::data::{Frame, FrameMeta, FrameShape, Segment};
use crate::error::{Error, Result};
use crate::learner::TrainCtx;
use crate::nn::graph::{Grads, Tuple};
use crate::nn::optim::Adam;
use crate::nn::{Graph, Tensor, Var};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The augmentation A(q).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Augment {
    /// Random yaw: circular column shift by any number of columns.
    pub yaw: bool,
    /// Vertical translation jitter of up to this many rows (edge rows replicated).
    pub jitter_rows: usize,
    /// Standard deviation of additive Gaussian noise (values clamped to [0,1]).
    pub noise: f32,
}

impl Default for Augment {
    fn default() -> Self {
        Augment { yaw: true, jitter_rows: 1, noise: 0.02 }
    }
}

impl Augment {
    /// A(q) of one frame.
    pub fn apply(&self, data: &[f32], shape: FrameShape, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let (c, h, w) = (shape.channels, shape.height, shape.width);
        let shift = if self.yaw { rng.random_range(0..w) } else { 0 };
        let dy = if self.jitter_rows > 0 {
            rng.random_range(0..=2 * self.jitter_rows) as isize - self.jitter_rows as isize
        } else {
            0
        };
        let mut out = vec![0.0f32; data.len()];
        for ch in 0..c {
            for y in 0..h {
                let sy = (y as isize - dy).clamp(0, h as isize - 1) as usize;
                let src = &data[(ch * h + sy) * w..(ch * h + sy + 1) * w];
                let dst = &mut out[(ch * h + y) * w..(ch * h + y + 1) * w];
                for x in 0..w {
                    dst[(x + shift) % w] = src[x];
                }
            }
        }
        if self.noise > 0.0 {
            for v in out.iter_mut() {
                *v = (*v + self.noise * gaussian(rng)).clamp(0.0, 1.0);
            }
        }
        out
    }
}

/// A standard normal sample (Box–Muller).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Which negatives enter L_loc (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mining {
    /// The paper's eq. 7: the hardest positive and the hardest negative of each query.
    Hardest,
    /// The hardest positive against each negative, hinge averaged over all of them.
    All,
}

/// Training hyper-parameters shared by the learned methods.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Frames per step (anchors and their positives).
    pub batch: usize,
    /// Margin α of L_loc.
    pub margin: f32,
    /// Distances of L_loc: squared L2 (the paper's equation) or L2.
    pub squared: bool,
    /// Negatives of L_loc during training.
    pub mining: Mining,
    /// Adam learning rate.
    pub lr: f32,
    /// Local features sampled for the k-means initialization of the NetVLAD centroids.
    pub kmeans_features: usize,
    /// The augmentation A(q) (also applied to the positive of each training pair).
    pub augment: Augment,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            batch: 30,
            margin: 0.5,
            squared: false,
            mining: Mining::All,
            lr: 1e-3,
            kmeans_features: 20_000,
            augment: Augment::default(),
        }
    }
}

impl TrainConfig {
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.batch < 4 {
            return Err("batch must be ≥ 4".into());
        }
        if !(self.margin > 0.0 && self.lr > 0.0 && self.lr.is_finite()) {
            return Err("margin and lr must be positive".into());
        }
        if !(0.0..=1.0).contains(&self.augment.noise) {
            return Err("augment.noise must be in [0,1]".into());
        }
        Ok(())
    }
}

/// Positives of every frame of a segment: frames within `radius`, those of other visits
/// first (they are what retrieval has to match).
pub fn positive_lists(metas: &[&FrameMeta], radius: f64) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..metas.len()).collect();
    order.sort_by(|&a, &b| metas[a].position[0].total_cmp(&metas[b].position[0]));
    let mut out = vec![Vec::new(); metas.len()];
    for (oi, &i) in order.iter().enumerate() {
        let mut cross = Vec::new();
        let mut same = Vec::new();
        let xi = metas[i].position[0];
        for &j in order[oi + 1..].iter().take_while(|&&j| metas[j].position[0] - xi <= radius) {
            if metas[i].distance(metas[j]) <= radius {
                if metas[i].visit != metas[j].visit {
                    cross.push(j)
                } else {
                    same.push(j)
                }
            }
        }
        for &j in order[..oi].iter().rev().take_while(|&&j| xi - metas[j].position[0] <= radius) {
            if metas[i].distance(metas[j]) <= radius {
                if metas[i].visit != metas[j].visit {
                    cross.push(j)
                } else {
                    same.push(j)
                }
            }
        }
        cross.sort_unstable();
        same.sort_unstable();
        out[i] = if cross.is_empty() { same } else { cross };
    }
    out
}

/// Batches of one epoch over a segment: each is a list of (anchor, positive) frame indices.
pub fn plan_epoch(positives: &[Vec<usize>], batch: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<usize>> {
    let n = positives.len();
    let mut anchors: Vec<usize> = (0..n).filter(|&i| !positives[i].is_empty()).collect();
    anchors.shuffle(rng);
    let steps = n.div_ceil(batch);
    let per = (batch / 2).max(1);
    let mut out = Vec::with_capacity(steps);
    let mut it = anchors.iter().cycle();
    if anchors.is_empty() {
        return out;
    }
    for _ in 0..steps {
        let mut rows = Vec::with_capacity(2 * per);
        for _ in 0..per {
            let &a = it.next().expect("cycle of a non-empty list");
            let p = positives[a][rng.random_range(0..positives[a].len())];
            rows.push(a);
            rows.push(p);
        }
        out.push(rows);
    }
    out
}

/// The tuples L_loc is computed on for `mining`: the query tuples themselves (`hardest`)
/// or one tuple per (query, negative) (`all`, whose mean is the averaged hinge).
pub fn mined(tuples: Vec<Tuple>, mining: Mining) -> Vec<Tuple> {
    match mining {
        Mining::Hardest => tuples,
        Mining::All => tuples
            .into_iter()
            .filter(|t| !t.positives.is_empty())
            .flat_map(|t| {
                t.negatives
                    .iter()
                    .map(|&n| Tuple { anchor: t.anchor, positives: t.positives.clone(), negatives: vec![n] })
                    .collect::<Vec<_>>()
            })
            .collect(),
    }
}

/// In-batch tuples: every row is an anchor; positives are rows of the same domain within
/// `pos_r`, negatives rows (of any domain) beyond `neg_r`. (Rows of one segment share a
/// domain; replay batches mix domains, whose frames at one place are not positives: a
/// LiDAR scan and a night image of it are different sensing domains.)
pub fn batch_tuples(metas: &[&FrameMeta], pos_r: f64, neg_r: f64) -> Vec<Tuple> {
    (0..metas.len())
        .map(|i| {
            let mut positives = Vec::new();
            let mut negatives = Vec::new();
            for j in 0..metas.len() {
                if j == i {
                    continue;
                }
                let d = metas[i].distance(metas[j]);
                if d <= pos_r {
                    if metas[i].domain == metas[j].domain {
                        positives.push(j);
                    }
                } else if d > neg_r {
                    negatives.push(j);
                }
            }
            Tuple { anchor: i, positives, negatives }
        })
        .collect()
}

/// Inputs of one training batch: rows of `frames` (anchors as they are, positives through
/// A(q) when augmentation is on) and their tuples.
pub struct Batch {
    pub inputs: Vec<Vec<f32>>,
    pub tuples: Vec<Tuple>,
}

/// Builds the batch of `rows` (pairs anchor, positive) of `frames`.
pub fn make_batch(
    frames: &[&Frame],
    rows: &[usize],
    cfg: &TrainConfig,
    pos_r: f64,
    neg_r: f64,
    rng: &mut ChaCha8Rng,
) -> Batch {
    let inputs = rows
        .iter()
        .enumerate()
        .map(|(k, &i)| {
            let f = frames[i];
            if k % 2 == 1 {
                cfg.augment.apply(&f.data, f.shape, rng)
            } else {
                f.data.clone()
            }
        })
        .collect();
    let metas: Vec<&FrameMeta> = rows.iter().map(|&i| &frames[i].meta).collect();
    Batch { inputs, tuples: mined(batch_tuples(&metas, pos_r, neg_r), cfg.mining) }
}

/// The localization loss of a batch on a training graph: mean over tuples of L_loc.
pub fn loc_loss(net: &Gpl, g: &mut Graph, batch: &Batch, margin: f32, squared: bool) -> Var {
    let refs: Vec<&[f32]> = batch.inputs.iter().map(|v| v.as_slice()).collect();
    let x = net.input(g, &refs);
    let f = net.describe(g, x);
    let per = g.triplet(f, &batch.tuples, margin, squared);
    g.mean(per)
}

/// One Adam step on L_loc; returns the loss before the step.
pub fn triplet_step(net: &mut Gpl, adam: &mut Adam, batch: &Batch, margin: f32, squared: bool) -> f32 {
    let mut g = Graph::new(true);
    let l = loc_loss(net, &mut g, batch, margin, squared);
    let loss = g.value(l).item();
    if loss.is_finite() {
        let grads = g.backward(l, net.store.len());
        adam.step(&mut net.store, &grads);
    }
    loss
}

/// What every learner on the GPL network tracks between epochs: whether the NetVLAD
/// centroids were initialized, and the positive lists of the current segment.
#[derive(Debug, Clone, Default)]
pub struct SegmentState {
    pub initialized: bool,
    pub current: Option<(usize, Vec<Vec<usize>>)>,
}

impl SegmentState {
    /// Start of an epoch: k-means initialization of the centroids on the first segment
    /// (once, timed as `init`; with `decoder_mean_init`, G's output bias too), positive
    /// lists when the segment changed. Returns true for a segment not seen before.
    pub fn prepare(
        &mut self,
        net: &mut Gpl,
        train: &TrainConfig,
        seed: u64,
        segment: &Segment,
        ctx: &mut TrainCtx,
    ) -> bool {
        if !self.initialized {
            let refs: Vec<&[f32]> = segment.frames.iter().map(|f| f.data.as_slice()).collect();
            ctx.time("init", |_| {
                net.init_centroids(&refs, train.kmeans_features, seed);
                if net.config.decoder_mean_init {
                    net.init_decoder_output(&refs);
                }
            });
            self.initialized = true;
        }
        if self.current.as_ref().map(|c| c.0) == Some(segment.index) {
            return false;
        }
        let metas: Vec<_> = segment.frames.iter().map(|f| &f.meta).collect();
        self.current = Some((segment.index, positive_lists(&metas, segment.positive_radius_m)));
        true
    }

    /// Positive lists of the current segment (empty before [`SegmentState::prepare`]).
    pub fn lists(&self) -> &[Vec<usize>] {
        self.current.as_ref().map_or(&[], |c| c.1.as_slice())
    }
}

/// The error of a non-finite training loss, naming method, segment and epoch.
pub fn nonfinite_loss(method: &str, loss: f32, segment: &Segment, ctx: &TrainCtx) -> Error {
    Error::learner(
        method,
        "train_epoch",
        format!("loss is {loss} in segment {} (epoch {} of the segment)", segment.index, ctx.epoch_in_segment),
    )
}

/// Per parameter of `net`: true for the discriminator's (`disc.*`).
pub fn disc_mask(net: &Gpl) -> Vec<bool> {
    net.store.ids().map(|id| net.store.name(id).starts_with("disc.")).collect()
}

/// Drops the gradients of the parameters whose mask entry is not `keep`.
pub fn keep_grads(grads: &mut Grads, mask: &[bool], keep: bool) {
    for (g, &m) in grads.iter_mut().zip(mask) {
        if m != keep {
            *g = None;
        }
    }
}

/// Gradient of the discriminator loss w · (−log D(real) − log(1 − D(fake))) on detached
/// images, restricted to D's parameters, with the unweighted loss (None when w = 0 or the
/// loss is not finite).
pub fn discriminator_grads(
    net: &Gpl,
    mask: &[bool],
    real: Tensor,
    fake: Tensor,
    w: f32,
) -> Result<Option<(Grads, f32)>> {
    if w <= 0.0 {
        return Ok(None);
    }
    let mut g = Graph::new(true);
    let (xr, xf) = (g.input(real), g.input(fake));
    let dr = net.discriminate(&mut g, xr)?;
    let df = net.discriminate(&mut g, xf)?;
    let (a, b) = (g.bce_with_logits(dr, 1.0), g.bce_with_logits(df, 0.0));
    let l = g.add(a, b);
    let unweighted = g.value(l).item();
    let l = g.scale(l, w);
    if !g.value(l).item().is_finite() {
        return Ok(None);
    }
    let mut grads = g.backward(l, net.store.len());
    keep_grads(&mut grads, mask, true);
    Ok(Some((grads, unweighted)))
}

/// Epoch means of a method's loss terms (for `EpochStats::terms`, written to `losses.csv`):
/// each step adds the values it has (`None`: the step had no such term), and a term no
/// step had is left out.
#[derive(Debug, Clone)]
pub struct TermMeans {
    names: &'static [&'static str],
    sums: Vec<(f64, usize)>,
}

impl TermMeans {
    pub fn new(names: &'static [&'static str]) -> Self {
        TermMeans { names, sums: vec![(0.0, 0); names.len()] }
    }

    /// Adds one step's terms, in the order of the names.
    pub fn add(&mut self, terms: &[Option<f32>]) {
        for (s, t) in self.sums.iter_mut().zip(terms) {
            if let Some(t) = t {
                *s = (s.0 + *t as f64, s.1 + 1);
            }
        }
    }

    pub fn means(&self) -> std::collections::BTreeMap<String, f64> {
        self.names
            .iter()
            .zip(&self.sums)
            .filter(|(_, (_, n))| *n > 0)
            .map(|(name, (sum, n))| (name.to_string(), sum / *n as f64))
            .collect()
    }
}

/// Mean over the pixels of the standard deviation across `rows` (images of one length): how
/// much a batch of images differs from image to image (0 for identical images, e.g. a
/// collapsed generator's). `None` for fewer than two rows.
pub fn pixel_spread(rows: &[&[f32]]) -> Option<f32> {
    let n = rows.len();
    if n < 2 {
        return None;
    }
    let len = rows[0].len();
    if len == 0 || rows.iter().any(|r| r.len() != len) {
        return None;
    }
    // Row by row (contiguous reads), each pixel's sums in the rows' order.
    let mut mean = vec![0.0f64; len];
    for r in rows {
        mean.iter_mut().zip(r.iter()).for_each(|(m, &v)| *m += v as f64);
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut var = vec![0.0f64; len];
    for r in rows {
        var.iter_mut().zip(r.iter()).zip(&mean).for_each(|((s, &v), m)| *s += (v as f64 - m).powi(2));
    }
    let total: f64 = var.iter().map(|s| (s / n as f64).sqrt()).sum();
    Some((total / len as f64) as f32)
}

/// The share of `values` for which `test` holds (0 for none).
pub fn share(values: &[f32], test: impl Fn(f32) -> bool) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().filter(|&&v| test(v)).count() as f32 / values.len() as f32
}

/// A saturated pixel value (below 0.01 or above 0.99): where the decoder's sigmoid has
/// no gradient left.
pub fn saturated(v: f32) -> bool {
    !(0.01..=0.99).contains(&v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn term_means_average_only_the_steps_that_had_a_term() {
        let mut t = TermMeans::new(&["a", "b", "c"]);
        t.add(&[Some(1.0), None, None]);
        t.add(&[Some(3.0), Some(5.0), None]);
        let m = t.means();
        assert_eq!(m.len(), 2, "a term no step had is left out: {m:?}");
        assert_eq!(m["a"], 2.0);
        assert_eq!(m["b"], 5.0);
    }

    #[test]
    fn share_counts_by_hand() {
        assert_eq!(share(&[0.0, 0.5, 1.0, 0.995], saturated), 0.75);
        assert_eq!(share(&[1.0, -1.0], |v| v > 0.0), 0.5);
        assert_eq!(share(&[], |_| true), 0.0);
    }

    #[test]
    fn pixel_spread_by_hand() {
        // Pixel 0: values 0 and 2 (std 1); pixel 1: 0 and 4 (std 2); mean 1.5.
        let (a, b) = ([0.0f32, 0.0], [2.0f32, 4.0]);
        assert!((pixel_spread(&[&a, &b]).unwrap() - 1.5).abs() < 1e-6);
        // Identical images (a collapsed generator) have no spread; one image has none defined.
        assert_eq!(pixel_spread(&[&b, &b, &b]), Some(0.0));
        assert_eq!(pixel_spread(&[&a]), None);
        assert_eq!(pixel_spread(&[&a, &[1.0f32][..]]), None);
    }

    fn meta(x: f64, visit: u32) -> FrameMeta {
        FrameMeta {
            id: crate::data::FrameId(0),
            domain: "d".into(),
            trajectory: "t".into(),
            visit,
            index: 0,
            position: [x, 0.0, 0.0],
            yaw: 0.0,
            timestamp: 0.0,
        }
    }

    #[test]
    fn positives_prefer_other_visits_and_respect_radius() {
        let m = [meta(0.0, 0), meta(1.0, 0), meta(2.0, 1), meta(10.0, 1), meta(3.5, 1)];
        let r: Vec<&FrameMeta> = m.iter().collect();
        let p = positive_lists(&r, 3.0);
        assert_eq!(p[0], vec![2]); // frame 1 is within 3 m but of the same visit
        assert_eq!(p[1], vec![2, 4]);
        assert_eq!(p[2], vec![0, 1]);
        assert!(p[3].is_empty());
    }

    #[test]
    fn all_mining_averages_the_hinge_over_negatives() {
        use crate::nn::{Graph, Tensor};
        // a = 0, p = 1 (d = 1), negatives at 1.2 and 3 (L2, margin 0.5): hinges 0.3 and 0.
        let mut g = Graph::new(false);
        let x = g.input(Tensor::new(&[4, 1], vec![0.0, 1.0, 1.2, 3.0]));
        let t = vec![Tuple { anchor: 0, positives: vec![1], negatives: vec![2, 3] }];
        let all = mined(t.clone(), Mining::All);
        assert_eq!(all.len(), 2);
        let l = g.triplet(x, &all, 0.5, false);
        let m = g.mean(l);
        assert!((g.value(m).item() - 0.15).abs() < 1e-6);
        let h = g.triplet(x, &mined(t, Mining::Hardest), 0.5, false);
        assert!((g.value(h).item() - 0.3).abs() < 1e-6);
    }

    #[test]
    fn augmentation_without_noise_is_a_column_shift() {
        let shape = FrameShape { channels: 1, height: 2, width: 4 };
        let data = vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
        let a = Augment { yaw: true, jitter_rows: 0, noise: 0.0 };
        let out = a.apply(&data, shape, &mut ChaCha8Rng::seed_from_u64(4));
        let mut sorted_rows: Vec<Vec<f32>> = out.chunks(4).map(|r| r.to_vec()).collect();
        // Each row is a rotation of the original row.
        for (row, orig) in sorted_rows.iter_mut().zip(data.chunks(4)) {
            let s = (0..4).find(|&s| (0..4).all(|x| row[(x + s) % 4] == orig[x]));
            assert!(s.is_some(), "{row:?} is not a rotation of {orig:?}");
        }
    }

    #[test]
    fn epoch_plan_pairs_anchors_with_their_positives() {
        let positives = vec![vec![1], vec![0], vec![], vec![4], vec![3]];
        let plan = plan_epoch(&positives, 4, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(plan.len(), 2);
        for rows in &plan {
            for pair in rows.chunks(2) {
                assert!(positives[pair[0]].contains(&pair[1]));
                assert_ne!(pair[0], 2);
            }
        }
    }
}
