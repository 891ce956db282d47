//! `er`: experience replay of real frames, the benchmark's **positive control** (not a
//! method of the BioSLAM paper).
//!
//! The question it answers for a reader: can a method with a *bounded* memory, on the same
//! network, loss and tuning budget as every learned method, retain what `finetune`
//! forgets on this protocol? If `er` does not forget less than `finetune`, the protocol
//! cannot show retention and no memory method can be expected to; if it does, the room
//! between `finetune` and `joint` is reachable.
//!
//! What it does:
//! - **The buffer**: real training frames with their poses (their full [`FrameMeta`]),
//!   at most `capacity` frames, **balanced over the segments seen** (in the built-in
//!   protocols a segment is one trajectory, so: balanced over the trajectories). At the
//!   end of each segment its frames join the buffer and every kept segment is cut back to
//!   an equal quota by water-filling ([`quotas`]): a segment smaller than its quota keeps
//!   all its frames and the rest is shared among the others. A segment cut back keeps a
//!   uniformly random subset of its frames ([`subsample`]), in stream order. Chosen over a
//!   reservoir over the whole stream because a reservoir's share of a domain shrinks as
//!   the stream grows (the first of City's 3 areas would hold a third of the buffer at
//!   the end whatever its size), and retention is measured per domain.
//! - **Its byte budget** (`budget`, a multiple of it) is BioSLAM's static memory at
//!   capacity: `K_max × N_max` = 64 × 8 traces (BioSLAM's defaults) of one memory code
//!   each, 4 · channels[2] · ⌈H/4⌉ · ⌈W/4⌉ bytes ([`bioslam_static_bytes`]); the buffer
//!   holds as many f32 frames as fit, 4 · C · H · W bytes each (poses and ids aside, as
//!   the traces' positions are). On the built-in worlds (frames of 3 × 64 × 64) a code is
//!   64 KiB and a frame 48 KiB: the budget (32 MiB) buys 682 frames ([`capacity_frames`]).
//! - **Every step** trains on the current segment's batch exactly as `finetune` does and
//!   adds `replay_batch` rows of replayed tuples: anchors and their positives drawn as an
//!   epoch plan draws them, from one kept segment chosen uniformly (tuples are mined
//!   within one segment, as `joint`'s are: positions of different trajectories are not
//!   comparable in general). The loss is the paper's two expectations, as BioSLAM's
//!   default: L_loc(real tuples) + `w_replay` · L_loc(replayed tuples), each mined within
//!   its own rows; the replayed rows go through A(q) like the real ones. Its strength for
//!   the tuning budget is `w_replay`.
//! - Like `joint` it keeps raw frames (`keeps_raw_frames`: the declared exception to the
//!   lifelong rule), reported as its memory (`store_bytes`, `static_traces` = frames
//!   kept, and each domain's and trajectory's share of the buffer).
use crate::data::{FrameMeta, FrameShape, Segment};
use crate::gpl::GplParams;
use crate::method::MethodParams;
use lifelong_core::gpl_docs;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// BioSLAM's default number of clusters at capacity (K_max).
pub const BIOSLAM_MAX_CLUSTERS: usize = 64;
/// BioSLAM's default traces per cluster (N_max).
pub const BIOSLAM_PER_CLUSTER: usize = 8;

/// Bytes of BioSLAM's static memory at capacity with its default sizes, for frames of
/// `shape` and a network whose E ends in `code_channels` channels: K_max × N_max codes of
/// 4 · code_channels · ⌈H/4⌉ · ⌈W/4⌉ bytes.
pub fn bioslam_static_bytes(shape: FrameShape, code_channels: usize) -> u64 {
    let code = 4 * code_channels * shape.height.div_ceil(4) * shape.width.div_ceil(4);
    (BIOSLAM_MAX_CLUSTERS * BIOSLAM_PER_CLUSTER * code) as u64
}

/// Frames of `shape` (f32) that `budget` × [`bioslam_static_bytes`] buys (at least 1).
pub fn capacity_frames(budget: f64, shape: FrameShape, code_channels: usize) -> usize {
    let bytes = budget * bioslam_static_bytes(shape, code_channels) as f64;
    ((bytes / (4 * shape.len().max(1)) as f64).floor() as usize).max(1)
}

/// Parameters of `er`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ErParams {
    #[serde(flatten)]
    pub net: GplParams,
    /// The buffer's bytes as a multiple of BioSLAM's static memory at capacity.
    pub budget: f64,
    /// Replayed rows per step (anchor–positive pairs, so rounded down to even); 0: half a
    /// batch, as many as BioSLAM replays.
    pub replay_batch: usize,
    /// Weight of the replayed tuples' L_loc.
    pub w_replay: f32,
}

impl Default for ErParams {
    fn default() -> Self {
        // lr 1e-3 (TrainConfig's default): the rate the tuning rules chose
        // (docs/experiments/tuning.md).
        ErParams { net: GplParams::default(), budget: 1.0, replay_batch: 0, w_replay: 1.0 }
    }
}

impl MethodParams for ErParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!(
        (
            "budget",
            "the buffer's bytes as a multiple of BioSLAM's static memory at capacity (K_max × N_max = 64 × 8 codes, 32 MiB on the built-in worlds): 1 buys 682 frames of 3 × 64 × 64"
        ),
        ("replay_batch", "replayed rows (anchor–positive pairs) per step; 0: half a batch, as many as BioSLAM replays"),
        ("w_replay", "weight of the replayed tuples' L_loc (the tuned strength)")
    );

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()?;
        if !(self.budget > 0.0 && self.budget.is_finite()) {
            return Err(format!("budget must be a positive number, not {}", self.budget));
        }
        crate::method::nonnegative(&[("w_replay", self.w_replay)])?;
        if self.replay_batch == 1 {
            return Err("replay_batch must be 0 (half a batch) or at least 2 (one anchor and its positive)".into());
        }
        Ok(())
    }
}

/// What the sequential trainer needs of `er`'s parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ReplayConfig {
    /// Frames the buffer holds at most.
    pub capacity: usize,
    /// Replayed rows per step (even).
    pub rows: usize,
    pub weight: f32,
}

impl ErParams {
    pub(crate) fn replay_config(&self, shape: FrameShape) -> ReplayConfig {
        let rows = if self.replay_batch == 0 { (self.net.batch / 2).max(2) } else { self.replay_batch };
        ReplayConfig {
            capacity: capacity_frames(self.budget, shape, self.net.channels[2]),
            rows: rows / 2 * 2,
            weight: self.w_replay,
        }
    }
}

/// Water-filling quotas: how many frames each of the kept segments (of `sizes` frames)
/// keeps under `capacity`. Every quota is at most its segment's size, the quotas sum to
/// min(capacity, Σ sizes), and no segment keeps fewer than another unless it has no more
/// frames (the buffer is as balanced as the sizes allow). Where the capacity does not
/// divide evenly, the earlier segments keep the extra frame.
pub fn quotas(sizes: &[usize], capacity: usize) -> Vec<usize> {
    let mut out = vec![0usize; sizes.len()];
    let mut left = capacity;
    // Segments in order of size: each takes its size or an equal part of what is left.
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| (sizes[i], i));
    let mut open = sizes.len();
    let mut k = 0;
    while k < order.len() {
        let i = order[k];
        let fair = left / open;
        if sizes[i] <= fair {
            out[i] = sizes[i];
            left -= sizes[i];
            open -= 1;
            k += 1;
            continue;
        }
        // Every remaining segment is larger than the fair share: equal parts, the
        // remainder to the earliest in stream order.
        let mut rest: Vec<usize> = order[k..].to_vec();
        rest.sort_unstable();
        let (each, extra) = (left / open, left % open);
        for (r, &i) in rest.iter().enumerate() {
            out[i] = each + usize::from(r < extra);
        }
        break;
    }
    out
}

/// A uniformly random subset of `n` of the segment's frames, kept in stream order.
pub fn subsample(segment: &mut Segment, n: usize, rng: &mut ChaCha8Rng) {
    if segment.frames.len() <= n {
        return;
    }
    let mut idx: Vec<usize> = (0..segment.frames.len()).collect();
    idx.shuffle(rng);
    idx.truncate(n);
    idx.sort_unstable();
    let mut keep = vec![false; segment.frames.len()];
    idx.iter().for_each(|&i| keep[i] = true);
    let mut k = 0;
    segment.frames.retain(|_| {
        k += 1;
        keep[k - 1]
    });
}

/// Shares of the buffer per `trajectory` and per `domain` (fractions of the kept frames).
pub fn shares<'a>(metas: impl Iterator<Item = &'a FrameMeta>) -> Vec<crate::learner::MemoryShare> {
    use std::collections::BTreeMap;
    let (mut traj, mut dom) = (BTreeMap::<&str, usize>::new(), BTreeMap::<&str, usize>::new());
    let mut n = 0usize;
    for m in metas {
        *traj.entry(m.trajectory.as_str()).or_default() += 1;
        *dom.entry(m.domain.as_str()).or_default() += 1;
        n += 1;
    }
    let mut out = Vec::new();
    for (kind, map) in [("trajectory", traj), ("domain", dom)] {
        for (g, c) in map {
            out.push(crate::learner::MemoryShare {
                kind: kind.into(),
                group: g.into(),
                share: c as f64 / n as f64,
                reward_ratio: None,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;

    #[test]
    fn quotas_by_hand() {
        // 2 048 over three segments of 533: 683, 683, 682 (the earliest keeps the extra).
        assert_eq!(quotas(&[533, 533, 533], 2048), vec![533, 533, 533]);
        assert_eq!(quotas(&[1000, 1000, 1000], 2048), vec![683, 683, 682]);
        // A small segment keeps all; the others share what is left: (10 - 2) / 2 = 4.
        assert_eq!(quotas(&[6, 2, 9], 10), vec![4, 2, 4]);
        assert_eq!(quotas(&[], 10), Vec::<usize>::new());
        assert_eq!(quotas(&[5, 5], 0), vec![0, 0]);
    }

    /// On the built-in worlds (64 × 64 × 1, E ending in 64 channels), BioSLAM's static
    /// memory at capacity is 512 codes of 64 KiB: 32 MiB, 2 048 frames of 16 KiB.
    #[test]
    fn the_budget_by_hand() {
        let shape = FrameShape { channels: 1, height: 64, width: 64 };
        assert_eq!(bioslam_static_bytes(shape, 64), 512 * 65_536);
        assert_eq!(capacity_frames(1.0, shape, 64), 2048);
        assert_eq!(capacity_frames(0.25, shape, 64), 512);
        assert_eq!(capacity_frames(4.0, shape, 64), 8192);
        let rgb = FrameShape { channels: 3, height: 64, width: 64 };
        assert_eq!(capacity_frames(1.0, rgb, 64), 682);
    }

    #[test]
    fn subsample_keeps_a_subset_in_order() {
        let mut s = crate::data::test_segment(0, 20, 3);
        let ids: Vec<u32> = s.frames.iter().map(|f| f.meta.id.0).collect();
        subsample(&mut s, 7, &mut ChaCha8Rng::seed_from_u64(1));
        let kept: Vec<u32> = s.frames.iter().map(|f| f.meta.id.0).collect();
        assert_eq!(kept.len(), 7);
        assert!(kept.windows(2).all(|w| ids.iter().position(|&i| i == w[0]) < ids.iter().position(|&i| i == w[1])));
        assert!(kept.iter().all(|k| ids.contains(k)));
    }

    proptest! {
        /// Quotas never exceed a segment's size, sum to min(capacity, Σ sizes), and are
        /// balanced: a segment below another's quota has no frames left to give.
        #[test]
        fn quotas_fill_and_balance(sizes in proptest::collection::vec(0usize..300, 0..8), cap in 0usize..1500) {
            let q = quotas(&sizes, cap);
            let total: usize = sizes.iter().sum();
            prop_assert_eq!(q.iter().sum::<usize>(), cap.min(total));
            for i in 0..sizes.len() {
                prop_assert!(q[i] <= sizes[i]);
                for j in 0..sizes.len() {
                    if q[i] + 1 < q[j] {
                        prop_assert_eq!(q[i], sizes[i], "segment {} could keep more", i);
                    }
                }
            }
        }
    }
}
