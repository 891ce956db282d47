//! The naive learned baselines on the GPL network (`crates/core/src/gpl`): `netvlad` (E, widened by
//! [`VLAD_CONTEXT_CONVS`] convolutions, + NetVLAD),
//! `finetune` (the full GPL network) — both fine-tuned sequentially with L_loc, nothing
//! kept — and `joint`, the same network trained on everything seen so far.
//!
//! Shared behaviour:
//! - NetVLAD centroids are initialized by k-means on the local features of the first
//!   segment the method trains on (first epoch), then learned.
//! - An epoch is ⌈frames of the current segment / batch⌉ Adam steps on L_loc (see
//!   [`crate::gpl::train`] for batching and mining).
//! - `joint` keeps every segment it was given (the declared exception to the lifelong
//!   rule: `keeps_raw_frames`, its memory reported). With `schedule = "cumulative"` (the
//!   default: the upper bound) each epoch is a pass over the union of the kept segments:
//!   one epoch plan per segment, exactly as `finetune` plans the current one, the steps of
//!   all plans shuffled together; steps grow with the data (after t segments of equal
//!   size, t times finetune's, so a stream of T segments costs ≈ (T + 1) / 2 times
//!   finetune's training). With `schedule = "shared-steps"` it makes finetune's number of
//!   steps (equal compute) and draws each step's batch from one kept segment chosen with
//!   probability proportional to its size, so each domain gets a shrinking fraction of the
//!   training: measured to fall below finetune on the current domain (it is then no upper
//!   bound). Tuples are mined within one segment, as positions of different trajectories
//!   or areas are not comparable in general.
//! - State (weights, Adam moments, and for `joint` the kept frames) is checkpointed as
//!   safetensors bytes.
use super::continual::{Continual, Ewc, EwcParams, Si, SiParams};
use super::er::{self, ErParams, ReplayConfig};
use crate::data::{DomainInfo, Frame, FrameShape, Segment};
use crate::error::{Error, Result};
use crate::gpl::train::{
    loc_loss, make_batch, nonfinite_loss, plan_epoch, positive_lists, triplet_step, Batch, SegmentState, TermMeans,
    TrainConfig,
};
use crate::gpl::{Gpl, GplParams};
use crate::learner::{Descriptors, EpochStats, Learner, MemoryActivity, TrainCtx};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::nn::checkpoint;
use crate::nn::graph::Tuple;
use crate::nn::optim::{Adam, AdamConfig};
use crate::nn::Graph;
use crate::TUNED_LR_3E4;
use lifelong_core::gpl_docs;
use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Parameters of `finetune`: the network's, with the tuned [`TUNED_LR_3E4`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FinetuneParams {
    #[serde(flatten)]
    pub net: GplParams,
}

impl Default for FinetuneParams {
    fn default() -> Self {
        FinetuneParams { net: GplParams { lr: TUNED_LR_3E4, ..GplParams::default() } }
    }
}

impl MethodParams for FinetuneParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!();

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()
    }
}

impl SequentialParams for FinetuneParams {
    fn split(self) -> (GplParams, Reg) {
        (self.net, Reg::None)
    }
}

/// How `joint` schedules its steps over the kept segments (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JointSchedule {
    /// Each epoch passes over every kept segment (the upper bound).
    Cumulative,
    /// finetune's number of steps, batches drawn from the kept segments by size.
    SharedSteps,
}

/// Parameters of `joint`: the network's and its schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct JointParams {
    #[serde(flatten)]
    pub net: GplParams,
    pub schedule: JointSchedule,
}

impl Default for JointParams {
    fn default() -> Self {
        JointParams { net: GplParams::default(), schedule: JointSchedule::Cumulative }
    }
}

impl MethodParams for JointParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!((
        "schedule",
        "`cumulative` (each epoch passes over every segment seen so far: the upper bound) or `shared-steps` (finetune's steps, batches drawn from the kept segments by size)"
    ));

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()
    }
}

/// Receptive-field widening of `netvlad` and `regionvlad` by default: E's local features
/// see 9 × 9 pixels of a 64 × 64 frame, too little for NetVLAD to pool places from (it
/// fell below the untrained `raw` on every Campus domain of the development protocol);
/// three more 3 × 3 convolutions give 33 × 33, as the NetVLAD paper pools VGG-16's conv5
/// features, whose receptive field spans most of its input. The GPL methods keep the
/// paper's E: their spherical convolution mixes the whole map.
pub const VLAD_CONTEXT_CONVS: usize = 3;

/// Parameters of `netvlad`: the network's, with [`VLAD_CONTEXT_CONVS`] and the tuned
/// [`TUNED_LR_3E4`] by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NetVladParams {
    #[serde(flatten)]
    pub net: GplParams,
}

impl Default for NetVladParams {
    fn default() -> Self {
        NetVladParams { net: GplParams { context_convs: VLAD_CONTEXT_CONVS, lr: TUNED_LR_3E4, ..GplParams::default() } }
    }
}

impl MethodParams for NetVladParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!();

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()
    }
}

impl SequentialParams for NetVladParams {
    fn split(self) -> (GplParams, Reg) {
        (self.net, Reg::None)
    }
}

/// Which scheme a [`Sequential`] learner follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scheme {
    NetVlad,
    Finetune,
    Joint,
    /// `finetune` plus a regularizer (`si`, `ewc`).
    Regularized,
    /// `finetune` plus a bounded buffer of real frames replayed every step (`er`).
    Replay,
}

/// The regularizer (if any) a method's parameters ask for.
pub(crate) enum Reg {
    None,
    Si { c: f32, xi: f32 },
    Ewc { lambda: f32, decay: f32 },
}

/// Parameters of a [`Sequential`] method: the network's and the regularizer's.
pub(crate) trait SequentialParams: MethodParams {
    fn split(self) -> (GplParams, Reg);
    /// `joint`'s schedule (the others have none).
    fn schedule(&self) -> JointSchedule {
        JointSchedule::SharedSteps
    }
    /// `er`'s buffer and replay (the others have none).
    fn replay(&self, _shape: FrameShape) -> Option<ReplayConfig> {
        None
    }
}

impl SequentialParams for ErParams {
    fn split(self) -> (GplParams, Reg) {
        (self.net, Reg::None)
    }
    fn replay(&self, shape: FrameShape) -> Option<ReplayConfig> {
        Some(self.replay_config(shape))
    }
}

impl SequentialParams for JointParams {
    fn split(self) -> (GplParams, Reg) {
        (self.net, Reg::None)
    }
    fn schedule(&self) -> JointSchedule {
        self.schedule
    }
}

impl SequentialParams for GplParams {
    fn split(self) -> (GplParams, Reg) {
        (self, Reg::None)
    }
}

impl SequentialParams for SiParams {
    fn split(self) -> (GplParams, Reg) {
        (self.net, Reg::Si { c: self.c, xi: self.xi })
    }
}

impl SequentialParams for EwcParams {
    fn split(self) -> (GplParams, Reg) {
        (self.net, Reg::Ewc { lambda: self.lambda, decay: self.decay })
    }
}

/// Sequentially fine-tuned GPL network (optionally keeping every segment: `joint`).
pub struct Sequential {
    name: &'static str,
    scheme: Scheme,
    shape: FrameShape,
    train: TrainConfig,
    net: Gpl,
    adam: Adam,
    seed: u64,
    state: SegmentState,
    /// Segments kept by `joint`, with their positive lists.
    kept: Vec<(Segment, Vec<Vec<usize>>)>,
    /// `si`, `ewc`: the regularizer, and the last domain begun (its end is the next one's
    /// beginning).
    reg: Option<Continual>,
    last_domain: Option<String>,
    /// `joint`'s schedule.
    schedule: JointSchedule,
    /// Fit the NetVLAD centroids again at each new domain's first segment.
    recluster: bool,
    /// `er`: the buffer's capacity and the replay (its buffer is `kept`).
    replay: Option<ReplayConfig>,
}

impl Sequential {
    pub(crate) fn build(
        name: &'static str,
        scheme: Scheme,
        params: GplParams,
        reg: Reg,
        ctx: &BuildCtx,
    ) -> Result<Self> {
        let recluster = params.recluster;
        let (netcfg, train) = params.configs(scheme != Scheme::NetVlad);
        let net = Gpl::new(&netcfg, ctx.shape, ctx.seed)
            .map_err(|e| Error::Method { method: name.into(), message: e.to_string() })?;
        let adam = Adam::new(AdamConfig { lr: train.lr, ..AdamConfig::default() }, &net.store);
        let reg = match reg {
            Reg::None => None,
            Reg::Si { c, xi } => Some(Continual::Si { state: Si::new(&net.store, xi), c }),
            Reg::Ewc { lambda, decay } => Some(Continual::Ewc { state: Ewc::new(&net.store, decay), lambda }),
        };
        Ok(Sequential {
            name,
            scheme,
            shape: ctx.shape,
            train,
            net,
            adam,
            seed: ctx.seed,
            state: SegmentState::default(),
            kept: Vec::new(),
            reg,
            last_domain: None,
            schedule: JointSchedule::SharedSteps,
            recluster,
            replay: None,
        })
    }

    /// A new domain begins: the previous one ended (SI and EWC consolidate their importances;
    /// with `recluster` the centroids are fitted again on the new domain's first segment).
    pub(crate) fn begin_domain(&mut self, domain: &DomainInfo) {
        let switched = self.last_domain.as_ref().is_some_and(|d| *d != domain.name);
        if let Some(reg) = &mut self.reg {
            if switched {
                reg.consolidate(&self.net.store);
            }
        }
        if switched && self.recluster {
            self.state.initialized = false;
        }
        self.last_domain = Some(domain.name.clone());
    }

    pub(crate) fn end_segment(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<()> {
        self.check_frames(&segment.frames, "end_segment")?;
        if let Some(reg) = &mut self.reg {
            let (net, train) = (&self.net, &self.train);
            ctx.time("consolidation", |c| reg.end_segment(net, segment, train, &mut c.rng));
        }
        if let Some(cfg) = self.replay {
            ctx.time("memory", |c| self.keep_in_buffer(segment, cfg.capacity, &mut c.rng));
        }
        Ok(())
    }

    /// `er`: the segment joins the buffer and every kept segment is cut back to its
    /// water-filling quota (a random subset of its frames, in stream order).
    fn keep_in_buffer(&mut self, segment: &Segment, capacity: usize, rng: &mut rand_chacha::ChaCha8Rng) {
        if segment.frames.is_empty() || self.kept.iter().any(|(s, _)| s.index == segment.index) {
            return;
        }
        self.kept.push((segment.clone(), Vec::new()));
        let sizes: Vec<usize> = self.kept.iter().map(|(s, _)| s.frames.len()).collect();
        let quotas = er::quotas(&sizes, capacity);
        for ((s, lists), q) in self.kept.iter_mut().zip(quotas) {
            if s.frames.len() > q || lists.is_empty() {
                er::subsample(s, q, rng);
                let metas: Vec<_> = s.frames.iter().map(|f| &f.meta).collect();
                *lists = positive_lists(&metas, s.positive_radius_m);
            }
        }
        self.kept.retain(|(s, _)| !s.frames.is_empty());
    }

    /// `er`'s replayed rows of one step: an epoch plan's first batch of anchors and
    /// positives from one kept segment chosen uniformly (None while the buffer is empty
    /// or its segment has no anchor with a positive).
    fn draw_replay(&self, rows: usize, rng: &mut rand_chacha::ChaCha8Rng) -> Option<Batch> {
        if self.kept.is_empty() {
            return None;
        }
        let (seg, lists) = &self.kept[rng.random_range(0..self.kept.len())];
        let picked = plan_epoch(lists, rows, rng).into_iter().next()?;
        let frames: Vec<&Frame> = seg.frames.iter().collect();
        let b = make_batch(&frames, &picked, &self.train, seg.positive_radius_m, seg.negative_radius_m, rng);
        (!b.tuples.is_empty()).then_some(b)
    }

    /// `er`'s step: L_loc(real) + w · L_loc(replayed), one forward pass over both sets of
    /// rows, each mean over its own tuples; returns the total and the two terms.
    fn replay_step(&mut self, real: Batch, replay: Option<Batch>, w: f32) -> (f32, f32, Option<f32>) {
        let (margin, squared) = (self.train.margin, self.train.squared);
        let Some(replay) = replay else {
            let l = triplet_step(&mut self.net, &mut self.adam, &real, margin, squared);
            return (l, l, None);
        };
        let n_real = real.inputs.len();
        let mut inputs = real.inputs;
        inputs.extend(replay.inputs);
        let shifted: Vec<Tuple> = replay
            .tuples
            .into_iter()
            .map(|t| Tuple {
                anchor: t.anchor + n_real,
                positives: t.positives.iter().map(|p| p + n_real).collect(),
                negatives: t.negatives.iter().map(|n| n + n_real).collect(),
            })
            .collect();
        let mut g = Graph::new(true);
        let refs: Vec<&[f32]> = inputs.iter().map(|v| v.as_slice()).collect();
        let x = self.net.input(&mut g, &refs);
        let f = self.net.describe(&mut g, x);
        let lr = g.triplet(f, &real.tuples, margin, squared);
        let lr = g.mean(lr);
        let lp = g.triplet(f, &shifted, margin, squared);
        let lp = g.mean(lp);
        let (l_real, l_replay) = (g.value(lr).item(), g.value(lp).item());
        let wp = g.scale(lp, w);
        let total = if real.tuples.is_empty() { wp } else { g.add(lr, wp) };
        let loss = g.value(total).item();
        if loss.is_finite() {
            let grads = g.backward(total, self.net.store.len());
            self.adam.step(&mut self.net.store, &grads);
        }
        (loss, l_real, Some(l_replay))
    }

    /// One Adam step on L_loc plus the regularizer's penalty; returns the total loss.
    fn step(&mut self, b: &Batch) -> f32 {
        let (margin, squared) = (self.train.margin, self.train.squared);
        let Some(reg) = &mut self.reg else {
            return triplet_step(&mut self.net, &mut self.adam, b, margin, squared);
        };
        let mut g = Graph::new(true);
        let l = loc_loss(&self.net, &mut g, b, margin, squared);
        let loss = g.value(l).item();
        if !loss.is_finite() {
            return loss;
        }
        let mut grads = g.backward(l, self.net.store.len());
        // SI needs the task gradient alone and the parameters before the step; EWC neither,
        // so it adds its penalty in place.
        let si = reg.needs_before();
        let task = if si { grads.clone() } else { Vec::new() };
        let penalty = reg.penalize(&self.net.store, &mut grads);
        let before: Vec<Vec<f32>> =
            if si { self.net.store.iter().map(|(_, t)| t.data.clone()).collect() } else { Vec::new() };
        self.adam.step(&mut self.net.store, &grads);
        if si {
            reg.after_step(&task, &before, &self.net.store);
        }
        loss + penalty as f32
    }

    /// The network.
    pub(crate) fn net(&self) -> &Gpl {
        &self.net
    }

    fn check_frames(&self, frames: &[Frame], call: &str) -> Result<()> {
        super::check_shapes(self.name, call, self.shape, frames)
    }

    pub(crate) fn train_epoch(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
        self.check_frames(&segment.frames, "train_epoch")?;
        if segment.frames.is_empty() {
            return Ok(EpochStats::default());
        }
        if self.state.prepare(&mut self.net, &self.train, self.seed, segment, ctx)
            && self.scheme == Scheme::Joint
            && !self.kept.iter().any(|(s, _)| s.index == segment.index)
        {
            self.kept.push((segment.clone(), self.state.lists().to_vec()));
        }
        let (pos_r, neg_r) = (segment.positive_radius_m, segment.negative_radius_m);
        let batch = self.train.batch;
        let mut total = 0.0f64;
        let mut done = 0usize;
        // The epoch's steps: (kept segment or None for the current one, rows).
        let plan: Vec<(Option<usize>, Vec<usize>)> = match (self.scheme, self.schedule) {
            (Scheme::Joint, JointSchedule::Cumulative) => {
                // One plan per kept segment (the current one among them), steps shuffled.
                let mut all: Vec<(Option<usize>, Vec<usize>)> = Vec::new();
                for (k, (_, lists)) in self.kept.iter().enumerate() {
                    all.extend(plan_epoch(lists, batch, &mut ctx.rng).into_iter().map(|rows| (Some(k), rows)));
                }
                all.shuffle(&mut ctx.rng);
                all
            }
            // finetune's steps, each drawn in the loop (the draws interleave with the
            // batches' augmentation as they always did: the same numbers as before).
            (Scheme::Joint, JointSchedule::SharedSteps) => {
                (0..segment.frames.len().div_ceil(batch)).map(|_| (None, Vec::new())).collect()
            }
            // Sequential schemes: one plan per epoch over the current segment (anchors
            // drawn without replacement).
            _ => plan_epoch(self.state.lists(), batch, &mut ctx.rng).into_iter().map(|rows| (None, rows)).collect(),
        };
        let steps = plan.len();
        let mut terms = TermMeans::new(&["loc_real", "loc_replay"]);
        for (mut k, mut rows) in plan {
            if (self.scheme, self.schedule) == (Scheme::Joint, JointSchedule::SharedSteps) {
                // A kept segment, with probability proportional to its size.
                let sizes: usize = self.kept.iter().map(|(s, _)| s.frames.len()).sum();
                let mut r = ctx.rng.random_range(0..sizes);
                let at = self
                    .kept
                    .iter()
                    .position(|(s, _)| {
                        let hit = r < s.frames.len();
                        r = r.saturating_sub(s.frames.len());
                        hit
                    })
                    .expect("sizes sum to the range");
                rows = plan_epoch(&self.kept[at].1, batch, &mut ctx.rng).into_iter().next().unwrap_or_default();
                k = Some(at);
            }
            let frames: Vec<&Frame> = match k {
                Some(k) => self.kept[k].0.frames.iter().collect(),
                None => segment.frames.iter().collect(),
            };
            if rows.is_empty() {
                continue;
            }
            let b = make_batch(&frames, &rows, &self.train, pos_r, neg_r, &mut ctx.rng);
            let loss = if let Some(cfg) = self.replay {
                let replay = ctx.time("replay", |c| self.draw_replay(cfg.rows, &mut c.rng));
                done += replay.as_ref().map_or(0, |r| r.inputs.len());
                let (loss, real, replayed) = ctx.time("optimization", |_| self.replay_step(b, replay, cfg.weight));
                terms.add(&[Some(real), replayed]);
                loss
            } else {
                ctx.time("optimization", |_| self.step(&b))
            };
            if !loss.is_finite() {
                return Err(nonfinite_loss(self.name, loss, segment, ctx));
            }
            total += loss as f64;
            done += rows.len();
        }
        Ok(EpochStats {
            loss: Some(if steps > 0 { total / steps as f64 } else { 0.0 }),
            samples: done,
            terms: terms.means(),
        })
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        self.check_frames(frames, "describe")?;
        let refs: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
        let data = self.net.descriptors(&refs);
        Descriptors::from_vec(frames.len(), self.net.descriptor_dim(), data)
    }

    fn memory(&self) -> Option<MemoryActivity> {
        if let Some(reg) = &self.reg {
            // SI and EWC keep per-parameter vectors (anchor, importance, running sums).
            return Some(MemoryActivity {
                store_bytes: (4 * reg.tensors(&self.net.store).iter().map(|(_, t)| t.numel()).sum::<usize>()) as u64,
                ..MemoryActivity::default()
            });
        }
        matches!(self.scheme, Scheme::Joint | Scheme::Replay).then(|| {
            let frames: usize = self.kept.iter().map(|(s, _)| s.frames.len()).sum();
            MemoryActivity {
                store_bytes: (frames * self.shape.len() * 4) as u64,
                static_traces: frames,
                // `er` replays from its whole buffer: it is its dynamic memory too.
                dynamic_traces: if self.scheme == Scheme::Replay { frames } else { 0 },
                // `er`'s buffer per trajectory and domain (`joint` keeps everything).
                shares: if self.scheme == Scheme::Replay && frames > 0 {
                    er::shares(self.kept.iter().flat_map(|(s, _)| s.frames.iter().map(|f| &f.meta)))
                } else {
                    Vec::new()
                },
                ..MemoryActivity::default()
            }
        })
    }

    pub(crate) fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let mut out = Vec::new();
        self.write_state(&mut out)?;
        Ok(Some(out))
    }

    /// Streams the state to `w`: `joint`'s kept frames are written from where they live,
    /// frame by frame, never gathered into one buffer.
    pub(crate) fn write_state(&self, w: &mut dyn std::io::Write) -> Result<bool> {
        let mut meta = vec![("method", self.name.to_string()), ("initialized", self.state.initialized.to_string())];
        // Kept segments: metadata as JSON (frame data emptied), pixels as tensors.
        let headers: Vec<Segment> = self
            .kept
            .iter()
            .map(|(s, _)| Segment {
                // The frames' metadata only: cloning the segment would copy every pixel.
                frames: s
                    .frames
                    .iter()
                    .map(|f| Frame { meta: f.meta.clone(), shape: f.shape, data: Vec::new() })
                    .collect(),
                domain: s.domain.clone(),
                trajectory: s.trajectory.clone(),
                ..*s
            })
            .collect();
        let json =
            serde_json::to_string(&headers).map_err(|e| Error::learner(self.name, "save_state", e.to_string()))?;
        meta.push(("kept", json));
        // The kept frames are written frame by frame, not copied into one tensor.
        let mut extra: Vec<checkpoint::Extra> = self
            .kept
            .iter()
            .enumerate()
            .map(|(i, (s, _))| checkpoint::Extra {
                name: format!("kept{i}"),
                shape: vec![s.frames.len(), self.shape.len()],
                parts: s.frames.iter().map(|f| &f.data[..]).collect(),
            })
            .collect();
        let reg_tensors = self.reg.as_ref().map(|reg| reg.tensors(&self.net.store)).unwrap_or_default();
        extra.extend(reg_tensors.iter().map(|(n, t)| checkpoint::Extra::tensor(n.clone(), t)));
        if let Some(reg) = &self.reg {
            meta.push(("regularizer", reg.meta()));
        }
        if let Some(d) = &self.last_domain {
            meta.push(("last_domain", d.clone()));
        }
        checkpoint::save_to(w, &self.net.store, Some(&self.adam), &meta, &extra)?;
        Ok(true)
    }

    pub(crate) fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        self.read_state(&mut &bytes[..])
    }

    /// Reads a state from `r`; each kept segment's pixels are moved into its frames and
    /// their tensor dropped before the next (one copy of a segment at most in flight).
    pub(crate) fn read_state(&mut self, r: &mut dyn std::io::Read) -> Result<()> {
        let err = |m: String| Error::learner(self.name, "load_state", m);
        let mut loaded =
            checkpoint::load_from(r, &mut self.net.store, Some(&mut self.adam)).map_err(|e| err(e.to_string()))?;
        if loaded.meta.get("method").map(String::as_str) != Some(self.name) {
            return Err(err(format!("checkpoint is of method {:?}", loaded.meta.get("method"))));
        }
        let initialized = loaded.meta.get("initialized").map(String::as_str) == Some("true");
        let headers: Vec<Segment> = serde_json::from_str(loaded.meta.get("kept").map(String::as_str).unwrap_or("[]"))
            .map_err(|e| err(format!("kept segments: {e}")))?;
        self.kept.clear();
        for (i, mut seg) in headers.into_iter().enumerate() {
            let t = loaded
                .extra
                .remove(&format!("kept{i}"))
                .ok_or_else(|| err(format!("kept segment {i} has no pixels")))?;
            if t.shape != [seg.frames.len(), self.shape.len()] {
                return Err(err(format!("kept segment {i} has pixels of shape {:?}", t.shape)));
            }
            for (f, px) in seg.frames.iter_mut().zip(t.data.chunks(self.shape.len())) {
                f.data = px.to_vec();
            }
            let metas: Vec<_> = seg.frames.iter().map(|f| &f.meta).collect();
            let lists = positive_lists(&metas, seg.positive_radius_m);
            self.kept.push((seg, lists));
        }
        if let Some(reg) = &mut self.reg {
            let m = loaded.meta.get("regularizer").map(String::as_str).unwrap_or_default();
            reg.restore(&self.net.store, &loaded.extra, m).map_err(err)?;
        }
        self.last_domain = loaded.meta.get("last_domain").cloned();
        self.state = SegmentState { initialized, current: None };
        Ok(())
    }
}

/// `$cost`: the method's epoch cost relative to `finetune`'s, the progress display's prior
/// (the example reports' training time per cell relative to `finetune`'s, medians over
/// seeds: netvlad City 1.72, Campus 1.91; si 0.94, 1.02; ewc 0.78, 1.00; `joint`'s
/// cumulative schedule is priced by the segments it passes over, not by this factor).
macro_rules! sequential_method {
    ($ty:ident, $name:literal, $scheme:expr, $params:ty, $cost:literal, $summary:literal) => {
        #[doc = $summary]
        pub struct $ty(Sequential);

        impl Method for $ty {
            type Params = $params;
            const NAME: &'static str = $name;
            const SUMMARY: &'static str = $summary;
            fn build(params: $params, ctx: &BuildCtx) -> Result<Self> {
                let schedule = params.schedule();
                let replay = params.replay(ctx.shape);
                let (net, reg) = params.split();
                let mut s = Sequential::build($name, $scheme, net, reg, ctx)?;
                s.schedule = schedule;
                s.replay = replay;
                Ok($ty(s))
            }
            fn cost_prior(params: &$params) -> crate::method::CostPrior {
                crate::method::CostPrior {
                    per_epoch: $cost,
                    per_frame_described: 1.0,
                    cumulative: $scheme == Scheme::Joint && params.schedule() == JointSchedule::Cumulative,
                }
            }
            /// The GPL network's; `joint` keeps every streamed frame.
            fn memory_prior(params: &$params, shape: FrameShape) -> crate::method::MemoryPrior {
                let mut m = crate::method::MemoryPrior::learned(shape);
                if $scheme == Scheme::Joint {
                    m.per_streamed_frame = 4 * shape.len() as u64;
                }
                if let Some(r) = params.replay(shape) {
                    m.fixed += (4 * r.capacity * shape.len()) as u64;
                }
                m
            }
        }

        impl Learner for $ty {
            fn name(&self) -> &str {
                $name
            }
            fn descriptor_dim(&self) -> usize {
                self.0.net.descriptor_dim()
            }
            fn begin_domain(&mut self, domain: &DomainInfo) -> Result<()> {
                self.0.begin_domain(domain);
                Ok(())
            }
            fn train_epoch(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
                self.0.train_epoch(segment, ctx)
            }
            fn end_segment(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<()> {
                self.0.end_segment(segment, ctx)
            }
            fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
                self.0.describe(frames)
            }
            fn memory(&self) -> Option<MemoryActivity> {
                self.0.memory()
            }
            fn parameter_count(&self) -> usize {
                self.0.net.store.numel()
            }
            fn keeps_raw_frames(&self) -> bool {
                matches!(self.0.scheme, Scheme::Joint | Scheme::Replay)
            }
            fn save_state(&self) -> Result<Option<Vec<u8>>> {
                self.0.save_state()
            }
            fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
                self.0.load_state(bytes)
            }
            fn write_state(&self, w: &mut dyn std::io::Write) -> Result<bool> {
                self.0.write_state(w)
            }
            fn read_state(&mut self, r: &mut dyn std::io::Read) -> Result<()> {
                self.0.read_state(r)
            }
        }
    };
}

sequential_method!(
    NetVladMethod,
    "netvlad",
    Scheme::NetVlad,
    NetVladParams,
    1.8,
    "E (with three context convolutions) + NetVLAD, triplet loss, naive sequential fine-tuning"
);
sequential_method!(
    Finetune,
    "finetune",
    Scheme::Finetune,
    FinetuneParams,
    1.0,
    "GPL network (E + spherical conv + NetVLAD) fine-tuned naively: the lower bound"
);
sequential_method!(
    Joint,
    "joint",
    Scheme::Joint,
    JointParams,
    1.0,
    "GPL network trained on all segments seen so far: the upper bound (keeps raw frames)"
);
sequential_method!(
    SiMethod,
    "si",
    Scheme::Regularized,
    SiParams,
    1.0,
    "GPL network fine-tuned with Synaptic Intelligence (path-integral importances, quadratic penalty)"
);
sequential_method!(
    EwcMethod,
    "ewc",
    Scheme::Regularized,
    EwcParams,
    1.0,
    "GPL network fine-tuned with online Elastic Weight Consolidation (diagonal Fisher penalty)"
);
sequential_method!(
    ExperienceReplay,
    "er",
    Scheme::Replay,
    ErParams,
    1.5,
    "positive control (not of the paper): finetune plus a bounded buffer of real frames, BioSLAM's static-memory bytes, replayed every step (keeps raw frames)"
);

#[cfg(test)]
mod tests {
    use super::*;

    fn segment(index: usize, n: usize) -> Segment {
        crate::data::test_segment(index, n, index as u64)
    }

    /// Rows trained per epoch on the second of two segments (16 and 24 frames, batch 8):
    /// `cumulative` passes over both (2 + 3 steps of 8 rows), `shared-steps` makes
    /// finetune's 3 steps; on the first segment both make finetune's 2.
    #[test]
    fn cumulative_joint_passes_over_every_kept_segment() {
        let (s1, s2) = (segment(0, 16), segment(1, 24));
        for (schedule, second) in [(JointSchedule::Cumulative, 40), (JointSchedule::SharedSteps, 24)] {
            let p = JointParams { net: GplParams { clusters: 4, batch: 8, ..GplParams::default() }, schedule };
            let mut l = Joint::build(p, &BuildCtx { seed: 1, shape: s1.frames[0].shape }).unwrap();
            let a = l.train_epoch(&s1, &mut TrainCtx::new(1, 0, 1, 1, 3.0, 10.0)).unwrap();
            assert_eq!(a.samples, 16, "{schedule:?}");
            let b = l.train_epoch(&s2, &mut TrainCtx::new(1, 1, 2, 1, 3.0, 10.0)).unwrap();
            assert_eq!(b.samples, second, "{schedule:?}");
        }
        let mut f = Finetune::build(
            FinetuneParams { net: GplParams { clusters: 4, batch: 8, ..FinetuneParams::default().net } },
            &BuildCtx { seed: 1, shape: s1.frames[0].shape },
        )
        .unwrap();
        f.train_epoch(&s1, &mut TrainCtx::new(1, 0, 1, 1, 3.0, 10.0)).unwrap();
        assert_eq!(f.train_epoch(&s2, &mut TrainCtx::new(1, 1, 2, 1, 3.0, 10.0)).unwrap().samples, 24);
    }

    /// `er`: each segment joins the buffer at its end, the buffer stays within its
    /// capacity and balanced over the segments (water-filling), each step adds the replayed
    /// rows (none before the first segment ends), and a checkpoint carries the buffer.
    #[test]
    fn er_keeps_a_balanced_bounded_buffer_and_replays_it() {
        let shape = segment(0, 4).frames[0].shape;
        // A budget that buys 30 frames of this shape.
        let budget = 30.0 / er::capacity_frames(1.0, shape, GplParams::default().channels[2]) as f64;
        let p = ErParams {
            net: GplParams { clusters: 4, batch: 8, ..ErParams::default().net },
            budget,
            replay_batch: 4,
            w_replay: 1.0,
        };
        assert_eq!(p.replay_config(shape).capacity, 30);
        let ctx = BuildCtx { seed: 2, shape };
        let mut l = ExperienceReplay::build(p.clone(), &ctx).unwrap();
        assert!(l.keeps_raw_frames());
        // Places 40 m apart (two visits each): any two places of a batch are negatives.
        let spread = |mut s: Segment| {
            s.frames.iter_mut().for_each(|f| f.meta.position[0] *= 10.0);
            s
        };
        let segs = [spread(segment(0, 24)), spread(segment(1, 16)), spread(segment(2, 8))];
        let mut sizes = Vec::new();
        for (i, s) in segs.iter().enumerate() {
            let e = l.train_epoch(s, &mut TrainCtx::new(2, i, i as u64 + 1, 1, 3.0, 10.0)).unwrap();
            // Finetune's rows (3, 2, 1 steps of 8) plus 4 replayed rows a step once a
            // segment is kept.
            let steps = s.frames.len().div_ceil(8);
            assert_eq!(e.samples, steps * 8 + if i == 0 { 0 } else { steps * 4 }, "segment {i}");
            assert_eq!(e.terms.contains_key("loc_replay"), i > 0, "segment {i}: {:?}", e.terms);
            l.end_segment(s, &mut TrainCtx::new(2, i, i as u64 + 1, 0, 3.0, 10.0)).unwrap();
            sizes.push(l.0.kept.iter().map(|(s, _)| s.frames.len()).collect::<Vec<_>>());
        }
        // 24 → [24]; 24 + 16 over 30 → [15, 15]; then 8 keeps all, the others 11 each.
        assert_eq!(sizes, vec![vec![24], vec![15, 15], vec![11, 11, 8]]);
        let m = l.memory().unwrap();
        assert_eq!(m.static_traces, 30);
        let share: f64 = m.shares.iter().filter(|s| s.kind == "trajectory" && s.group == "t2").map(|s| s.share).sum();
        assert!((share - 8.0 / 30.0).abs() < 1e-12, "{:?}", m.shares);
        // Every kept frame is one of its segment's, with its pixels.
        for (k, _) in &l.0.kept {
            let orig = &segs[k.index];
            for f in &k.frames {
                assert!(orig.frames.iter().any(|o| o.meta.id == f.meta.id && o.data == f.data));
            }
        }
        let bytes = l.save_state().unwrap().unwrap();
        let mut back = ExperienceReplay::build(p, &ctx).unwrap();
        back.load_state(&bytes).unwrap();
        assert_eq!(back.0.kept.len(), 3);
        for ((a, la), (b, lb)) in l.0.kept.iter().zip(&back.0.kept) {
            assert_eq!(
                a.frames.iter().map(|f| f.meta.id).collect::<Vec<_>>(),
                b.frames.iter().map(|f| f.meta.id).collect::<Vec<_>>()
            );
            assert_eq!(la, lb);
        }
    }

    /// With `recluster`, the first epoch of a new domain fits the NetVLAD centroids again
    /// on that domain's segment (the values a fresh k-means of the network's features
    /// gives, moved only by the epoch's tiny-lr steps); a segment of the same domain, or
    /// `recluster = false`, keeps them.
    #[test]
    fn recluster_fits_the_centroids_again_at_a_new_domain_only() {
        let (s1, s2) = (segment(0, 16), segment(1, 16));
        let domain = |name: &str, i: usize| DomainInfo { name: name.into(), modality: "lidar".into(), stream_index: i };
        let ctx = BuildCtx { seed: 1, shape: s1.frames[0].shape };
        for recluster in [true, false] {
            let p = NetVladParams {
                net: GplParams { clusters: 4, batch: 8, lr: 1e-7, recluster, ..NetVladParams::default().net },
            };
            let mut l = NetVladMethod::build(p, &ctx).unwrap();
            l.begin_domain(&domain("a", 0)).unwrap();
            l.train_epoch(&s1, &mut TrainCtx::new(1, 0, 1, 1, 3.0, 10.0)).unwrap();
            l.begin_domain(&domain("a", 0)).unwrap();
            assert!(l.0.state.initialized, "same domain: no new k-means");
            l.begin_domain(&domain("b", 1)).unwrap();
            assert_eq!(l.0.state.initialized, !recluster);
            let before = l.0.net.store.value(l.0.net.vlad.c).data.clone();
            let mut fresh = l.0.net.clone();
            let refs: Vec<&[f32]> = s2.frames.iter().map(|f| f.data.as_slice()).collect();
            fresh.init_centroids(&refs, l.0.train.kmeans_features, l.0.seed);
            let refit = fresh.store.value(fresh.vlad.c).data.clone();
            l.train_epoch(&s2, &mut TrainCtx::new(1, 1, 2, 1, 3.0, 10.0)).unwrap();
            let after = l.0.net.store.value(l.0.net.vlad.c).data.clone();
            let dist = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            let expected = if recluster { &refit } else { &before };
            assert!(dist(&after, expected) < 1e-4, "recluster {recluster}: {}", dist(&after, expected));
            assert!(dist(&refit, &before) > 1e-3, "the test needs centroids that differ");
        }
    }
}
