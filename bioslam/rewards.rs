//! BioSLAM's behaviour configurator (paper §V-A): per-frame rewards after a segment.
//!
//! - External reward R_ex(q) = L_loc(q) (eq. 10): the paper's hardest-pair triplet loss of
//!   q against the segment's frames (positives within the positive radius, negatives
//!   beyond the negative radius), on the current descriptors F.
//! - Internal reward R_in(q) = 1 − cos(E(q), E(A(q))) (eq. 11) on the flattened memory codes.
//! - Stored traces' rewards evaluated again ([`of_traces`], with `reward_update =
//!   "segment-end"`): the paper describes rewards that follow what the network forgets
//!   (§VII, memory activity: a trajectory being forgotten gets a higher reward ratio and
//!   more replay) but gives no formula for a trace whose frame is gone. Our reading: the
//!   trace's frame is its decoding q̂ = G(z), so R_in = 1 − cos(E(q̂), E(A(q̂))) and R_ex is
//!   the hardest-pair L_loc of q̂ in its replay tuple (positive A(q̂) and the stored traces
//!   of its domain within the positive radius, negatives the stored traces beyond the
//!   negative radius), all with the current E and G. A new trace's rewards stay those of
//!   its real frame (eq. 10–11), so the two differ in scale by how well G decodes; the
//!   learner logs both rewards' means per trajectory (`memory.csv`) to show it.
use lifelong_core::data::{Frame, FrameMeta};
use lifelong_core::gpl::train::{batch_tuples, Augment};
use lifelong_core::gpl::Gpl;
use lifelong_nn::Graph;
use rand_chacha::ChaCha8Rng;

/// R_ex of every frame: its hardest-pair L_loc over the other frames of `frames`, on the
/// descriptors of their memory codes `codes` (E(q) of each frame, as [`internal`] returns
/// them: the encoder is not run twice).
pub fn external(
    net: &Gpl,
    frames: &[&Frame],
    codes: &[Vec<f32>],
    pos_r: f64,
    neg_r: f64,
    margin: f32,
    squared: bool,
) -> Vec<f32> {
    let flat: Vec<f32> = codes.iter().flatten().copied().collect();
    let desc = net.descriptors_of_codes(&flat);
    let metas: Vec<&FrameMeta> = frames.iter().map(|f| &f.meta).collect();
    let tuples = batch_tuples(&metas, pos_r, neg_r);
    let mut g = Graph::new(false);
    let x = g.input(lifelong_nn::Tensor::new(&[frames.len(), net.descriptor_dim()], desc));
    let l = g.triplet(x, &tuples, margin, squared);
    g.value(l).data.clone()
}

pub use lifelong_core::learner::cosine;

/// Traces decoded per graph in [`of_traces`] (bounds its memory).
const DECODE_CHUNK: usize = 64;

/// What [`of_traces`] measured: per trace R_ex and R_in, and the decoded images' pixel
/// spread per domain (a collapsed decoder's is ≈ 0).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TraceRewards {
    pub r_ex: Vec<f32>,
    pub r_in: Vec<f32>,
    /// (domain, pixel spread of the domain's decodings), domains in first-seen order.
    pub decoded_spread: Vec<(String, f32)>,
}

/// R_ex and R_in of stored traces (codes `codes`, one row per trace of `metas`), evaluated
/// again with the current networks through their decodings (see the module
/// documentation). `net` must have a decoder.
#[allow(clippy::too_many_arguments)]
pub fn of_traces(
    net: &Gpl,
    codes: &[f32],
    metas: &[FrameMeta],
    aug: &Augment,
    pos_r: f64,
    neg_r: f64,
    margin: f32,
    squared: bool,
    rng: &mut ChaCha8Rng,
) -> lifelong_core::error::Result<TraceRewards> {
    let n = metas.len();
    if n == 0 {
        return Ok(TraceRewards::default());
    }
    let [c, h, w] = net.code_shape();
    let zdim = c * h * w;
    let shape = net.shape;
    let flen = shape.len();
    let mut decoded: Vec<f32> = Vec::with_capacity(n * flen);
    for chunk in codes.chunks(DECODE_CHUNK * zdim) {
        let mut g = Graph::new(false);
        let z = g.input(lifelong_nn::Tensor::new(&[chunk.len() / zdim, c, h, w], chunk.to_vec()));
        let q = net.decode(&mut g, z)?;
        decoded.extend_from_slice(&g.value(q).data);
    }
    let images: Vec<&[f32]> = decoded.chunks(flen).collect();
    let augmented: Vec<Vec<f32>> = images.iter().map(|q| aug.apply(q, shape, rng)).collect();
    let arefs: Vec<&[f32]> = augmented.iter().map(|v| v.as_slice()).collect();
    let (zq, za) = (net.codes(&images), net.codes(&arefs));
    let r_in: Vec<f32> = zq.chunks(zdim).zip(za.chunks(zdim)).map(|(a, b)| 1.0 - cosine(a, b)).collect();
    // Replay tuples: rows 0..n the decodings, n..2n their augmented copies.
    let mut desc = net.descriptors_of_codes(&zq);
    desc.extend(net.descriptors_of_codes(&za));
    let tuples: Vec<lifelong_nn::Tuple> = (0..n)
        .map(|i| {
            let mut positives = vec![n + i];
            let mut negatives = Vec::new();
            for j in (0..n).filter(|&j| j != i) {
                let d = metas[i].distance(&metas[j]);
                if d <= pos_r && metas[i].domain == metas[j].domain {
                    positives.push(j);
                } else if d > neg_r {
                    negatives.push(j);
                }
            }
            lifelong_nn::Tuple { anchor: i, positives, negatives }
        })
        .collect();
    let mut g = Graph::new(false);
    let x = g.input(lifelong_nn::Tensor::new(&[2 * n, net.descriptor_dim()], desc));
    let l = g.triplet(x, &tuples, margin, squared);
    let r_ex = g.value(l).data.clone();
    let mut decoded_spread: Vec<(String, f32)> = Vec::new();
    for m in metas {
        if decoded_spread.iter().any(|(d, _)| *d == m.domain) {
            continue;
        }
        let rows: Vec<&[f32]> =
            images.iter().zip(metas).filter(|(_, k)| k.domain == m.domain).map(|(q, _)| *q).collect();
        if let Some(s) = lifelong_core::gpl::train::pixel_spread(&rows) {
            decoded_spread.push((m.domain.clone(), s));
        }
    }
    Ok(TraceRewards { r_ex, r_in, decoded_spread })
}

/// R_in of every frame and its memory code z = E(q) (kept for the trace).
pub fn internal(net: &Gpl, frames: &[&Frame], aug: &Augment, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<Vec<f32>>) {
    let refs: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
    let augmented: Vec<Vec<f32>> = frames.iter().map(|f| aug.apply(&f.data, f.shape, rng)).collect();
    let arefs: Vec<&[f32]> = augmented.iter().map(|v| v.as_slice()).collect();
    let (z, za) = (net.codes(&refs), net.codes(&arefs));
    let dim = z.len() / frames.len().max(1);
    let codes: Vec<Vec<f32>> = z.chunks(dim).map(|c| c.to_vec()).collect();
    let r = codes.iter().zip(za.chunks(dim)).map(|(a, b)| 1.0 - cosine(a, b)).collect();
    (r, codes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lifelong_core::data::{FrameId, FrameShape};
    use lifelong_core::gpl::GplConfig;
    use rand::{Rng, SeedableRng};

    fn frame(i: usize, x: f64, rng: &mut ChaCha8Rng) -> Frame {
        let shape = FrameShape { channels: 3, height: 16, width: 16 };
        Frame {
            meta: FrameMeta {
                id: FrameId(i as u32),
                domain: "d".into(),
                trajectory: "t".into(),
                visit: 0,
                index: i as u32,
                position: [x, 0.0, 0.0],
                yaw: 0.0,
                timestamp: 0.0,
            },
            shape,
            data: (0..shape.len()).map(|_| rng.random::<f32>()).collect(),
        }
    }

    #[test]
    fn internal_reward_is_zero_when_augmentation_changes_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = Gpl::new(&GplConfig::default(), FrameShape { channels: 3, height: 16, width: 16 }, 0).unwrap();
        let frames: Vec<Frame> = (0..3).map(|i| frame(i, i as f64 * 20.0, &mut rng)).collect();
        let refs: Vec<&Frame> = frames.iter().collect();
        let identity = Augment { yaw: false, jitter_rows: 0, noise: 0.0 };
        let (r, codes) = internal(&net, &refs, &identity, &mut rng);
        assert_eq!(codes.len(), 3);
        assert!(r.iter().all(|v| v.abs() < 1e-6), "{r:?}");
        // A real augmentation changes the code of random frames.
        let (r, _) = internal(&net, &refs, &Augment::default(), &mut rng);
        assert!(r.iter().all(|v| *v > 1e-4), "{r:?}");
    }

    #[test]
    fn external_reward_is_the_hardest_pair_loss() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let net = Gpl::new(&GplConfig::default(), FrameShape { channels: 3, height: 16, width: 16 }, 0).unwrap();
        // Frames 0 and 1 at the same place, 2 and 3 far away.
        let frames: Vec<Frame> =
            [0.0, 1.0, 50.0, 80.0].iter().enumerate().map(|(i, &x)| frame(i, x, &mut rng)).collect();
        let refs: Vec<&Frame> = frames.iter().collect();
        let raw: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
        let z = net.codes(&raw);
        let codes: Vec<Vec<f32>> = z.chunks(z.len() / 4).map(|c| c.to_vec()).collect();
        let r = external(&net, &refs, &codes, 3.0, 10.0, 0.5, false);
        // By hand from the descriptors of the frames: frame 0's loss =
        // max(d(0,1) + 0.5 − min(d(0,2), d(0,3)), 0).
        let d = net.descriptors(&raw);
        let from_codes = net.descriptors_of_codes(&z);
        assert!(d.iter().zip(&from_codes).all(|(a, b)| (a - b).abs() < 1e-6), "F(z) differs from F(q)");
        let dim = net.descriptor_dim();
        let dist = |a: usize, b: usize| {
            d[a * dim..(a + 1) * dim]
                .iter()
                .zip(&d[b * dim..(b + 1) * dim])
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f32>()
                .sqrt()
        };
        let expect = (dist(0, 1) + 0.5 - dist(0, 2).min(dist(0, 3))).max(0.0);
        assert!((r[0] - expect).abs() < 1e-5, "{} vs {expect}", r[0]);
        // Frames without positives score 0.
        assert_eq!(r[2], 0.0);
        assert_eq!(r[3], 0.0);
    }
}
