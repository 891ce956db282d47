//! The `bioslam` learner: the GPL network with generative memory replay from the BiLM dual
//! memory (paper §IV–V, Algorithms 1–3), named after the paper's steps.
//!
//! Per segment, for each of its epochs, each Adam step:
//! 1. **Replay** (eq. 18–19): `replay_batch` traces drawn from the dynamic memory M_D by
//!    importance sampling, w = γ^n · R, decoded q̂ = G(z'). n is the paper's "replayed
//!    (or revisited) time": with `decay_count = "revisit"` (default) +1 once per segment in
//!    which the trace was drawn, counted at the segment's end before the refresh, so the
//!    weights are fixed within a segment; `"draw"` adds one per draw (the earlier reading,
//!    which retires a trace within one segment on the default schedules).
//! 2. **Joint loss** (eq. 8–9, 12): L_joint = L_loc + L_rec + L_gan on the real batch and the
//!    replayed samples:
//!    - L_loc (`loc_tuples = "separate"`, default): the paper's two expectations, the mean
//!      over tuples of the real rows (anchors, augmented positives, negatives among the
//!      real rows) plus `w_replay` × the mean over tuples of the replayed rows (each q̂ with
//!      an augmented copy A(q̂) and replayed traces within the positive radius as
//!      positives, replayed traces beyond the negative radius as negatives), each mined
//!      within its own rows: no replayed row is in a real tuple, nor the reverse.
//!      `"mixed"` mines one tuple set over real and replayed rows together (the earlier
//!      reading of "given the combination of both new streaming data and retrieved
//!      synthetic samples {P_data, P_z}, we can obtain … tuple sets"). The replayed
//!      images enter L_loc detached from G: L_loc trains F; G is trained by the generative
//!      terms (a choice: otherwise G could learn to produce easy tuples).
//!    - generative terms: the L1 image reconstruction ‖G(E(q)) − q‖₁ of the real rows (what
//!      teaches G to decode memory codes at all; it trains G only, E(q) detached, by
//!      default: the paper's L_joint has no image term on E; `image_to_encoder = true` lets
//!      it train E too), the latent consistency L_rec = ‖E(G(z')) − z'‖² (mean squared) of
//!      the replayed codes, and the non-saturating GAN generator loss −log D(G(z')) of the
//!      generated images. Weights `w_image`, `w_latent`, `w_gan` (default 1: the paper's
//!      unweighted sum). Learning rates per network: `lr` (E, spherical convolution,
//!      NetVLAD), `lr_generator`, `lr_discriminator` (0: the same as `lr`).
//!    - The fakes of the GAN (`gan_fakes`): by default the replayed images q̂ = G(z') only,
//!      as in the paper's eq. (the expectation over z' ∼ P_z, the retrieved memory): the
//!      codes are constants, so the generator loss trains G and never reaches the encoder E
//!      that the place descriptor shares; while M_D is empty (the first segment) there is no
//!      GAN term. `gan_fakes = "all"` adds the reconstructions G(E(q)) of the real rows,
//!      whose generator gradient reaches E through E(q): the earlier default of this
//!      implementation, measured to cost most of BioSLAM's learning on Campus
//!      (docs/experiments). `"reconstruction"` judges only G(E(q)), E(q) detached.
//!    - D is trained in the same step on −log D(q) − log(1 − D(fake)) with the generated
//!      images detached; each loss's gradient reaches only its own side (the generator
//!      loss never updates D, the discriminator loss only updates D).
//!    - Each term's epoch mean is reported (`losses.csv`): `loc`, `image`, `latent`,
//!      `gan_generator`, `discriminator`, and L_loc's parts `loc_real`, `loc_replay` with
//!      their tuple counts `tuples_real`, `tuples_replay` (unweighted values; `latent`, `gan_generator` and
//!      `discriminator` over the steps that had them; no GAN term at all with w_gan = 0),
//!      and the pixel spreads `replay_spread` of the replayed decodings and `recon_spread`
//!      of the real rows' decodings (diagnostics of a collapsed G).
//! 3. One Adam step on all parameters.
//!
//! After the segment's epochs (`end_segment`, once):
//! 4. **Rewards** (eq. 10–11) per frame: R_ex = L_loc(q) (hardest pair within the segment),
//!    R_in = 1 − cos(E(q), E(A(q))); R = R_ex + R_in (`rewards = "internal"`: R = R_in, the
//!    `no-rex` ablation; `"external"`: R = R_ex, `no-rin`). Trace m = (z, p, R), n = 0.
//! 5. **Consolidation** (Algorithm 1) of the new traces into the static memory M_S:
//!    k-means (K = `memory_clusters`) of c = [z/‖z‖, λ·p], at most N_max = `per_cluster`
//!    traces per cluster (`clustering = false`: every trace kept, the `no-cluster`
//!    ablation).
//! 6. **Forgetting** (Algorithm 2) while more than K_max = `max_clusters` clusters are held.
//! 7. **Refresh** (Algorithm 3 / eq. 15): M_D ← M_d = `dynamic` traces importance-sampled
//!    from M_S. `gamma = 1` is the `no-decay` ablation.
//!
//! Memory traces hold (z, p, R, n) and their provenance, never raw frames. Reported every
//! epoch: static-memory clusters, traces and bytes; dynamic-memory traces; replays; per
//! trajectory and per domain the share of M_D's traces and the normalized reward ratio
//! R̄_i / Σ_j R̄_j of the paper's §VII-E, with R̄_i the mean reward of group i's traces in
//! M_S. With `reward_update = "segment-end"` (default) the stored traces' rewards are
//! evaluated again at every segment end, before the consolidation, through their
//! decodings (`rewards::of_traces`: the paper's memory-activity section describes rewards
//! that rise as a trajectory is forgotten, without a formula for a trace whose frame is
//! gone); `"once"` freezes them when the trace is made (the earlier behaviour). Also
//! reported: the mean R_ex and R_in per trajectory and domain at the last segment end and
//! the pixel spread of the stored traces' decodings per domain (`memory.csv`). With
//! `replay = false` (the `no-replay` control) the replay is drawn as usual (so the
//! memory's counts move as with it) but no replayed term enters the loss.
//!
//! λ default: 0.01 per metre, i.e. 100 m of travel weigh as much as the largest distance
//! between two unit-norm codes / 2: on a 500 m segment the clusters are places of similar
//! appearance within ≈ 30–100 m.
use super::memory::{DynamicMemory, MemoryConfig, StaticMemory, StaticParts, Trace};
pub use super::params::{BioslamParams, GanFakes, LocTuples, RewardUpdate, Rewards};
use super::rewards;
use lifelong_core::data::{Frame, FrameId, FrameMeta, FrameShape, Segment};
use lifelong_core::error::{Error, Result};
use lifelong_core::gpl::train::{
    batch_tuples, disc_mask, discriminator_grads, keep_grads, make_batch, mined, nonfinite_loss, pixel_spread,
    plan_epoch, Batch, SegmentState, TermMeans, TrainConfig,
};
use lifelong_core::gpl::Gpl;
use lifelong_core::learner::{Descriptors, EpochStats, Learner, MemoryActivity, MemoryQuantity, MemoryShare, TrainCtx};
use lifelong_core::method::{BuildCtx, Method};
use lifelong_nn::checkpoint;
use lifelong_nn::optim::{add_grads, Adam, AdamConfig};
use lifelong_nn::{Graph, Tensor, Tuple, Var};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// BioSLAM (see the module documentation).
pub struct Bioslam {
    params: BioslamParams,
    memcfg: MemoryConfig,
    shape: FrameShape,
    train: TrainConfig,
    net: Gpl,
    adam: Adam,
    /// Per parameter: true for the discriminator's.
    is_disc: Vec<bool>,
    seed: u64,
    state: SegmentState,
    statics: StaticMemory,
    dynamic: DynamicMemory,
    next_id: u64,
    /// With `balance_lambda`: λ was set (at the first consolidation).
    lambda_set: bool,
    /// The last segment end's rewards, for `memory.csv`: per (group kind, group), the mean
    /// R_ex and R_in of the static memory's traces (re-evaluated ones and the new
    /// segment's), and the pixel spread of the decodings and of the real frames per domain.
    reward_log: RewardLog,
}

/// What the last segment end measured of the rewards (see [`Bioslam`]'s `reward_log`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
struct RewardLog {
    /// (group kind, group, mean R_ex, mean R_in).
    means: Vec<(String, String, f64, f64)>,
    /// (domain, pixel spread of the stored traces' decodings).
    decoded_spread: Vec<(String, f64)>,
    /// (domain, pixel spread of the segment's real frames).
    real_spread: Vec<(String, f64)>,
}

/// The metadata a memory trace stands for: its domain, trajectory and position (no frame
/// id, visit or time: a trace is not a frame).
pub(crate) fn trace_meta(domain: &str, trajectory: &str, position: [f64; 3]) -> FrameMeta {
    FrameMeta {
        id: FrameId(u32::MAX),
        domain: domain.to_string(),
        trajectory: trajectory.to_string(),
        visit: u32::MAX,
        index: 0,
        position,
        yaw: 0.0,
        timestamp: 0.0,
    }
}

/// Replayed samples of one step.
struct Replay {
    /// Codes z' [R, zdim], row-major.
    codes: Vec<f32>,
    /// Metadata of the traces (position, domain, trajectory).
    metas: Vec<FrameMeta>,
}

/// Losses of one step: the weighted total and each term's unweighted value (absent when
/// the step had no such term).
struct StepLosses {
    total: f32,
    terms: [Option<f32>; TERMS.len()],
}

/// Names of [`StepLosses::terms`], as written to `losses.csv`: the terms of L_joint
/// (unweighted), the two expectations of L_loc and the number of tuples of each (with
/// `loc_tuples = "mixed"`, `loc_real` and `tuples_real` are the one pool's and the replay
/// parts are absent); and two diagnostics of what G draws: the pixel spread (mean over
/// pixels of the standard deviation across images) of the replayed decodings G(z') and of
/// the decodings G(E(q)) of the real rows (a collapsed G draws one image: spread near 0).
const TERMS: [&str; 11] = [
    "loc",
    "image",
    "latent",
    "gan_generator",
    "discriminator",
    "loc_real",
    "loc_replay",
    "tuples_real",
    "tuples_replay",
    "replay_spread",
    "recon_spread",
];

impl Method for Bioslam {
    type Params = BioslamParams;
    const NAME: &'static str = "bioslam";
    const SUMMARY: &'static str =
        "BioSLAM: GPL network + generative replay from the BiLM dual memory (rewards, consolidation, forgetting)";

    /// the GPL network with G, D and the replayed expectations: 4.2 × `finetune`'s epoch,
    /// the median over its five variants of the example reports' training time per cell
    /// relative to `finetune`'s (medians over seeds; City 3.2–5.0, Campus 3.9–5.2,
    /// docs/performance.md).
    fn cost_prior(_params: &Self::Params) -> lifelong_core::method::CostPrior {
        lifelong_core::method::CostPrior::times(4.2)
    }
    /// 2.5 × the GPL network's (G, D, their optimizers, the rewards' batches, a full static
    /// memory: measured 0.54 GiB beyond the shared part on Campus, against 0.22 for
    /// finetune); without clustering, every trace is kept: its code (channels[2] ×
    /// ⌈H/4⌉ × ⌈W/4⌉ values) and header per streamed frame, × 1.5 (the resident set was
    /// measured to grow by 1.2–1.6 × the codes, docs/performance.md).
    fn memory_prior(params: &Self::Params, shape: FrameShape) -> lifelong_core::method::MemoryPrior {
        let mut m = lifelong_core::method::MemoryPrior::learned(shape);
        m.fixed = m.fixed * 5 / 2;
        if !params.clustering {
            let zdim = params.net.channels[2] * shape.height.div_ceil(4) * shape.width.div_ceil(4);
            m.per_streamed_frame = (4 * zdim as u64 + 48) * 3 / 2;
        }
        m
    }
    fn build(params: BioslamParams, ctx: &BuildCtx) -> Result<Self> {
        let (mut netcfg, train) = params.net.configs(true);
        netcfg.generative = true;
        netcfg.decoder_output = params.decoder_output;
        netcfg.decoder_mean_init = params.decoder_mean_init;
        let net = Gpl::new(&netcfg, ctx.shape, ctx.seed)
            .map_err(|e| Error::Method { method: Self::NAME.into(), message: e.to_string() })?;
        let rate = |r: f32| if r > 0.0 { r } else { train.lr };
        let (lr_g, lr_d) = (rate(params.lr_generator), rate(params.lr_discriminator));
        let adam = Adam::with_rates(AdamConfig { lr: train.lr, ..AdamConfig::default() }, &net.store, |name| {
            if name.starts_with("dec.") {
                lr_g
            } else if name.starts_with("disc.") {
                lr_d
            } else {
                train.lr
            }
        });
        let is_disc = disc_mask(&net);
        Ok(Bioslam {
            memcfg: params.memory(),
            params,
            shape: ctx.shape,
            train,
            net,
            adam,
            is_disc,
            seed: ctx.seed,
            state: SegmentState::default(),
            statics: StaticMemory::default(),
            dynamic: DynamicMemory::default(),
            next_id: 0,
            lambda_set: false,
            reward_log: RewardLog::default(),
        })
    }
}

impl Bioslam {
    fn err(&self, call: &str, message: impl Into<String>) -> Error {
        Error::learner(Self::NAME, call, message.into())
    }

    /// Shape of a memory code z: [channels[2], H/4, W/4].
    fn code_shape(&self) -> [usize; 3] {
        self.net.code_shape()
    }

    /// Step 1: importance-sampled replay from M_D (None while M_D is empty).
    fn draw_replay(&mut self, rng: &mut ChaCha8Rng) -> Option<Replay> {
        if self.dynamic.traces.is_empty() {
            return None;
        }
        let n = if self.params.replay_batch == 0 { (self.train.batch / 2).max(1) } else { self.params.replay_batch };
        let idx = self.dynamic.replay(n, &self.memcfg, &mut self.statics, rng);
        let mut codes = Vec::with_capacity(idx.len() * self.code_shape().iter().product::<usize>());
        let mut metas = Vec::with_capacity(idx.len());
        for &i in &idx {
            let t = &self.dynamic.traces[i];
            codes.extend_from_slice(&t.z);
            metas.push(trace_meta(&t.domain, &t.trajectory, t.p));
        }
        Some(Replay { codes, metas })
    }

    /// Steps 2–3: the joint loss on the real batch and the replay, one Adam step.
    /// Steps 2–3 without the update: the gradients of one step (None when the loss is
    /// not finite) and its losses.
    fn step_grads(
        &mut self,
        real: Batch,
        real_metas: Vec<&FrameMeta>,
        replay: Option<Replay>,
        ctx: &mut TrainCtx,
    ) -> (Option<lifelong_nn::Grads>, StepLosses) {
        let (pos_r, neg_r) = (ctx.positive_radius_m, ctx.negative_radius_m);
        let (w_image, w_latent, w_gan) = (self.params.w_image, self.params.w_latent, self.params.w_gan);
        let n_real = real.inputs.len();
        let mut g = Graph::new(true);
        // Generated images: q̂ = G(z') first, so that their values can enter L_loc detached.
        let mut metas: Vec<FrameMeta> = real_metas.into_iter().cloned().collect();
        let mut inputs = real.inputs;
        let mut l_lat = None;
        let mut q_rep = None;
        let mut replay_spread = None;
        if let Some(r) = replay {
            let [c, h, w] = self.code_shape();
            let zc = g.input(Tensor::new(&[r.metas.len(), c, h, w], r.codes));
            let q = self.net.decode(&mut g, zc).expect("bioslam builds G");
            let z2 = self.net.encode(&mut g, q);
            l_lat = Some(g.mse(z2, zc));
            let flen = self.shape.len();
            let values = g.value(q).data.clone();
            replay_spread = pixel_spread(&values.chunks(flen).collect::<Vec<_>>());
            for (k, m) in r.metas.into_iter().enumerate() {
                let img = &values[k * flen..(k + 1) * flen];
                inputs.push(img.to_vec());
                inputs.push(self.train.augment.apply(img, self.shape, &mut ctx.rng));
                metas.push(m.clone());
                metas.push(m);
            }
            q_rep = Some(q);
        }
        let (real_tuples, replay_tuples) = self.loc_tuples(real.tuples, &metas, n_real, pos_r, neg_r);
        let refs: Vec<&[f32]> = inputs.iter().map(|v| v.as_slice()).collect();
        let x = self.net.input(&mut g, &refs);
        let z = self.net.encode(&mut g, x);
        let f = self.net.describe_code(&mut g, z);
        let (margin, squared) = (self.train.margin, self.train.squared);
        let (l_loc, l_real, l_replay) =
            loc_two_expectations(&mut g, f, &real_tuples, &replay_tuples, self.params.w_replay, margin, squared);
        // Generative terms.
        let real_rows: Vec<usize> = (0..n_real).collect();
        let z_real = g.gather(z, &real_rows);
        let x_real = g.gather(x, &real_rows);
        // The L1 image term trains G; it reaches E only with `image_to_encoder`.
        let z_img = if self.params.image_to_encoder { z_real } else { g.detach(z_real) };
        let q_real = self.net.decode(&mut g, z_img).expect("bioslam builds G");
        let l_img = g.l1(q_real, x_real);
        // `all`: decodings of E(q) itself, whose generator gradient reaches E (q_real's
        // code is detached unless `image_to_encoder`).
        let q_attached = |g: &mut Graph| {
            if self.params.image_to_encoder {
                q_real
            } else {
                self.net.decode(g, z_real).expect("bioslam builds G")
            }
        };
        let fake = match (self.params.gan_fakes, q_rep) {
            (GanFakes::All, Some(q)) => {
                let qa = q_attached(&mut g);
                Some(g.concat(&[qa, q]))
            }
            (GanFakes::All, None) => Some(q_attached(&mut g)),
            (GanFakes::Replay, q) => q,
            // G's decodings of the real rows' codes, E(q) detached: D compares each real
            // frame with its own decoding, of the same domain.
            (GanFakes::Reconstruction, _) if !self.params.image_to_encoder => Some(q_real),
            (GanFakes::Reconstruction, _) => {
                let zd = g.detach(z_real);
                Some(self.net.decode(&mut g, zd).expect("bioslam builds G"))
            }
        };
        // No GAN at all when w_gan = 0 (D would neither train nor matter).
        let fake = fake.filter(|_| w_gan > 0.0);
        let l_gen = fake.map(|f| {
            let d_fake = self.net.discriminate(&mut g, f).expect("bioslam builds D");
            g.bce_with_logits(d_fake, 1.0)
        });
        let mut total = l_loc;
        for (term, w) in [(Some(l_img), w_image), (l_lat, w_latent), (l_gen, w_gan)] {
            if let (Some(t), true) = (term, w > 0.0) {
                let s = g.scale(t, w);
                total = g.add(total, s);
            }
        }
        let loss = g.value(total).item();
        let value = |g: &Graph, v: Option<Var>| v.map(|v| g.value(v).item());
        let mut terms = [
            Some(g.value(l_loc).item()),
            Some(g.value(l_img).item()),
            value(&g, l_lat),
            value(&g, l_gen),
            None,
            Some(g.value(l_real).item()),
            value(&g, l_replay),
            Some(real_tuples.len() as f32),
            (self.params.loc_tuples == LocTuples::Separate).then_some(replay_tuples.len() as f32),
            replay_spread,
            pixel_spread(&g.value(q_real).data.chunks(self.shape.len()).collect::<Vec<_>>()),
        ];
        if !loss.is_finite() {
            return (None, StepLosses { total: loss, terms });
        }
        let mut grads = g.backward(total, self.net.store.len());
        keep_grads(&mut grads, &self.is_disc, false);
        // The discriminator's step, on detached real and generated images.
        let detached = fake.map(|f| (g.value(x_real).clone(), g.value(f).clone()));
        drop(g);
        if let Some((real_t, fake_t)) = detached {
            if let Some((dg, l_disc)) =
                discriminator_grads(&self.net, &self.is_disc, real_t, fake_t, w_gan).expect("bioslam builds D")
            {
                add_grads(&mut grads, &dg, 1.0);
                terms[4] = Some(l_disc);
            }
        }
        (Some(grads), StepLosses { total: loss, terms })
    }

    /// Steps 2–3: the joint loss on the real batch and the replay, one Adam step.
    fn step(
        &mut self,
        real: Batch,
        real_metas: Vec<&FrameMeta>,
        replay: Option<Replay>,
        ctx: &mut TrainCtx,
    ) -> StepLosses {
        let (grads, losses) = self.step_grads(real, real_metas, replay, ctx);
        if let Some(grads) = grads {
            self.adam.step(&mut self.net.store, &grads);
        }
        losses
    }

    /// Tuples of L_loc over the step's rows (`n_real` real rows, then the replayed ones):
    /// with `separate`, the real batch's own tuples and tuples mined among the replayed
    /// rows only (positives: replayed rows of the same domain within the positive radius,
    /// the augmented copy A(q̂) among them; negatives: replayed rows beyond the negative
    /// radius), indices shifted past the real rows; with `mixed`, one set mined over all
    /// rows and nothing in the second.
    fn loc_tuples(
        &self,
        real: Vec<Tuple>,
        metas: &[FrameMeta],
        n_real: usize,
        pos_r: f64,
        neg_r: f64,
    ) -> (Vec<Tuple>, Vec<Tuple>) {
        match self.params.loc_tuples {
            LocTuples::Mixed => {
                let all: Vec<&FrameMeta> = metas.iter().collect();
                (mined(batch_tuples(&all, pos_r, neg_r), self.train.mining), Vec::new())
            }
            LocTuples::Separate => {
                let rep: Vec<&FrameMeta> = metas[n_real..].iter().collect();
                let shift = |i: usize| i + n_real;
                let replay = mined(batch_tuples(&rep, pos_r, neg_r), self.train.mining)
                    .into_iter()
                    .map(|t| Tuple {
                        anchor: shift(t.anchor),
                        positives: t.positives.into_iter().map(shift).collect(),
                        negatives: t.negatives.into_iter().map(shift).collect(),
                    })
                    .collect();
                (real, replay)
            }
        }
    }

    /// Per group (trajectory or domain): share of M_D's traces and normalized reward ratio
    /// over M_S (see the module documentation).
    fn shares(&self) -> Vec<MemoryShare> {
        let mut out = Vec::new();
        for kind in ["trajectory", "domain"] {
            let key =
                |domain: &str, trajectory: &str| if kind == "trajectory" { trajectory } else { domain }.to_string();
            let mut groups: BTreeMap<String, (usize, f64, usize)> = BTreeMap::new();
            for t in self.statics.iter() {
                let e = groups.entry(key(t.domain, t.trajectory)).or_default();
                e.1 += t.reward.max(0.0) as f64;
                e.2 += 1;
            }
            for t in &self.dynamic.traces {
                groups.entry(key(&t.domain, &t.trajectory)).or_default().0 += 1;
            }
            let n_dyn = self.dynamic.traces.len();
            let mean = |e: &(usize, f64, usize)| if e.2 > 0 { e.1 / e.2 as f64 } else { 0.0 };
            let total_mean: f64 = groups.values().map(mean).sum();
            for (group, e) in &groups {
                out.push(MemoryShare {
                    kind: kind.into(),
                    group: group.clone(),
                    share: if n_dyn > 0 { e.0 as f64 / n_dyn as f64 } else { 0.0 },
                    reward_ratio: (total_mean > 0.0).then(|| (mean(e) / total_mean).clamp(0.0, 1.0)),
                });
            }
        }
        out
    }

    /// The memory's diagnostics (`memory.csv`): per trajectory and per domain the share of
    /// the current segment's replay draws (`draw_share`, next to `share`, M_D's traces);
    /// the mean and max n of the decay over each zone's traces (`n_mean`, `n_max`, group
    /// `static` / `dynamic`); the effective sample size (Σw)²/Σw² of M_D's weights
    /// (`ess`); the share of M_D's traces its last refresh replaced (`turnover`); and the spread (root mean squared distance to the mean) of the two halves
    /// of the feature-spatial code c = [z/‖z‖, λ·p] over M_S (`code_spread`, group
    /// `feature` / `position`), which says whether λ lets one half dominate k-means.
    fn diagnostics(&self) -> Vec<MemoryQuantity> {
        let q = |quantity: &str, kind: &str, group: &str, value: f64| MemoryQuantity {
            quantity: quantity.into(),
            group_kind: kind.into(),
            group: group.into(),
            value,
        };
        let mut out = Vec::new();
        let drawn: u64 = self.dynamic.drawn.values().map(|&n| n as u64).sum();
        if drawn > 0 {
            let by_id: BTreeMap<u64, &Trace> = self.dynamic.traces.iter().map(|t| (t.id, t)).collect();
            for kind in ["trajectory", "domain"] {
                let mut groups: BTreeMap<&str, u64> = BTreeMap::new();
                for t in &self.dynamic.traces {
                    groups.entry(if kind == "trajectory" { &t.trajectory } else { &t.domain }).or_default();
                }
                for (id, &n) in &self.dynamic.drawn {
                    if let Some(t) = by_id.get(id) {
                        *groups.entry(if kind == "trajectory" { &t.trajectory } else { &t.domain }).or_default() +=
                            n as u64;
                    }
                }
                for (g, n) in groups {
                    out.push(q("draw_share", kind, g, n as f64 / drawn as f64));
                }
            }
        }
        let statics: Vec<f64> = self.statics.iter().map(|t| t.replays as f64).collect();
        let dynamic: Vec<f64> = self.dynamic.traces.iter().map(|t| t.replays as f64).collect();
        for (zone, n) in [("static", &statics), ("dynamic", &dynamic)] {
            if n.is_empty() {
                continue;
            }
            out.push(q("n_mean", "zone", zone, n.iter().sum::<f64>() / n.len() as f64));
            out.push(q("n_max", "zone", zone, n.iter().copied().fold(0.0, f64::max)));
        }
        if !dynamic.is_empty() {
            out.push(q("ess", "", "", self.dynamic.effective_sample_size(self.memcfg.gamma)));
        }
        for (kind, g, e, i) in &self.reward_log.means {
            out.push(q("r_ex_mean", kind, g, *e));
            out.push(q("r_in_mean", kind, g, *i));
        }
        for (d, v) in &self.reward_log.decoded_spread {
            out.push(q("decoded_spread", "domain", d, *v));
        }
        for (d, v) in &self.reward_log.real_spread {
            out.push(q("real_spread", "domain", d, *v));
        }
        if let Some(t) = self.dynamic.turnover {
            out.push(q("turnover", "", "", t));
        }
        if let Some((feature, position)) =
            super::memory::code_spreads(self.statics.iter().map(|t| (t.z, t.p)), self.memcfg.lambda)
        {
            out.push(q("code_spread", "half", "feature", feature));
            out.push(q("code_spread", "half", "position", position));
        }
        // The static memory's bytes per trace, all of it and its codes alone (the overhead
        // of headers, cluster sizes, centroids and names is their ratio minus one).
        let n = self.statics.traces();
        if n > 0 {
            out.push(q("bytes_per_trace", "zone", "static", self.statics.bytes() as f64 / n as f64));
            out.push(q("code_bytes_per_trace", "zone", "static", self.statics.code_bytes() as f64 / n as f64));
        }
        out
    }

    /// The traces' headers (everything but the codes) and their codes, borrowed: what a
    /// checkpoint writes without copying the memory.
    fn pack(traces: &[Trace]) -> (Vec<Trace>, Vec<&[f32]>) {
        let headers = traces.iter().map(Trace::header).collect();
        (headers, traces.iter().map(|t| &t.z[..]).collect())
    }

    fn unpack(&self, mut headers: Vec<Trace>, t: Option<Tensor>, what: &str) -> Result<Vec<Trace>> {
        let zdim: usize = self.code_shape().iter().product();
        let t = match t {
            Some(t) => t,
            None if headers.is_empty() => return Ok(headers),
            None => return Err(self.err("load_state", format!("{what} has traces but no codes"))),
        };
        if t.shape != [headers.len(), zdim] {
            return Err(self.err("load_state", format!("{what} codes have shape {:?}", t.shape)));
        }
        for (h, z) in headers.iter_mut().zip(t.data.chunks(zdim)) {
            h.z = z.to_vec();
        }
        Ok(headers)
    }
}

/// L_loc = mean over `real` tuples + w_replay · mean over `replay` tuples of the triplet
/// loss on the descriptors `f` (the paper's two expectations; an empty replay set adds
/// nothing). Returns (L_loc, real part, replay part if any).
fn loc_two_expectations(
    g: &mut Graph,
    f: Var,
    real: &[Tuple],
    replay: &[Tuple],
    w_replay: f32,
    margin: f32,
    squared: bool,
) -> (Var, Var, Option<Var>) {
    let per_real = g.triplet(f, real, margin, squared);
    let l_real = g.mean(per_real);
    let l_replay = (!replay.is_empty()).then(|| {
        let per = g.triplet(f, replay, margin, squared);
        g.mean(per)
    });
    let l_loc = match l_replay {
        Some(l) if w_replay > 0.0 => {
            let s = g.scale(l, w_replay);
            g.add(l_real, s)
        }
        _ => l_real,
    };
    (l_loc, l_real, l_replay)
}

impl Learner for Bioslam {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.net.descriptor_dim()
    }

    fn train_epoch(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
        lifelong_core::learner::check_shapes(Self::NAME, "train_epoch", self.shape, &segment.frames)?;
        if segment.frames.is_empty() {
            return Ok(EpochStats::default());
        }
        self.state.prepare(&mut self.net, &self.train, self.seed, segment, ctx);
        let frames: Vec<&Frame> = segment.frames.iter().collect();
        let plan = plan_epoch(self.state.lists(), self.train.batch, &mut ctx.rng);
        let (mut total, mut done) = (0.0f64, 0usize);
        let mut terms = TermMeans::new(&TERMS);
        let steps = plan.len();
        for rows in plan {
            let b = make_batch(&frames, &rows, &self.train, ctx.positive_radius_m, ctx.negative_radius_m, &mut ctx.rng);
            let metas: Vec<&FrameMeta> = rows.iter().map(|&i| &frames[i].meta).collect();
            let mut replay = ctx.time("replay", |c| self.draw_replay(&mut c.rng));
            if !self.params.replay {
                // `no-replay`: drawn (the memory's counts move as usual), never trained on.
                replay = None;
            }
            let replayed = replay.as_ref().map_or(0, |r| r.metas.len());
            let losses = ctx.time("optimization", |c| self.step(b, metas, replay, c));
            if !losses.total.is_finite() {
                return Err(nonfinite_loss(Self::NAME, losses.total, segment, ctx));
            }
            total += losses.total as f64;
            terms.add(&losses.terms);
            done += rows.len() + replayed;
        }
        let loss = Some(if steps > 0 { total / steps as f64 } else { 0.0 });
        Ok(EpochStats { loss, samples: done, terms: terms.means() })
    }

    fn end_segment(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<()> {
        lifelong_core::learner::check_shapes(Self::NAME, "end_segment", self.shape, &segment.frames)?;
        if segment.frames.is_empty() {
            return Ok(());
        }
        let frames: Vec<&Frame> = segment.frames.iter().collect();
        // Step 4: rewards.
        let (r_in, codes) =
            ctx.time("rewards", |c| rewards::internal(&self.net, &frames, &self.train.augment, &mut c.rng));
        let r_ex = ctx.time("rewards", |c| {
            rewards::external(
                &self.net,
                &frames,
                &codes,
                c.positive_radius_m,
                c.negative_radius_m,
                self.train.margin,
                self.train.squared,
            )
        });
        // Step 4 again for the stored traces: their rewards with the current networks,
        // through their decodings (always measured and logged; applied with
        // `reward_update = "segment-end"`).
        let stored: Vec<FrameMeta> = self.statics.iter().map(|t| trace_meta(t.domain, t.trajectory, t.p)).collect();
        // Its augmentations draw from a generator of their own (seeded by the cell's seed and
        // the segment), so the segment end's other draws (k-means, refresh) are those of
        // `reward_update = "once"`, which then reproduces the frozen rewards' runs exactly.
        let mut own = {
            use rand::SeedableRng;
            ChaCha8Rng::seed_from_u64(self.seed ^ (segment.index as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
        };
        let again = ctx.time("rewards", |c| {
            let flat: Vec<f32> = self.statics.codes().concat();
            rewards::of_traces(
                &self.net,
                &flat,
                &stored,
                &self.train.augment,
                c.positive_radius_m,
                c.negative_radius_m,
                self.train.margin,
                self.train.squared,
                &mut own,
            )
        })?;
        let combine = |ex: f32, inr: f32| match self.params.rewards {
            Rewards::Both => ex + inr,
            Rewards::External => ex,
            Rewards::Internal => inr,
        };
        if self.params.reward_update == RewardUpdate::SegmentEnd && !stored.is_empty() {
            let updated: Vec<f32> = again.r_ex.iter().zip(&again.r_in).map(|(&e, &i)| combine(e, i)).collect();
            if let Some(k) = updated.iter().position(|r| !r.is_finite()) {
                return Err(
                    self.err("end_segment", format!("re-evaluated reward of stored trace {k} is {}", updated[k]))
                );
            }
            self.statics.set_rewards(&updated);
        }
        {
            // Per trajectory and domain: mean R_ex and R_in of the stored traces and the
            // new segment's frames.
            let mut groups: BTreeMap<(&str, String), (f64, f64, usize)> = BTreeMap::new();
            let rows = stored
                .iter()
                .zip(again.r_ex.iter().zip(&again.r_in))
                .chain(frames.iter().map(|f| &f.meta).zip(r_ex.iter().zip(&r_in)));
            for (m, (&e, &i)) in rows {
                for (kind, g) in [("trajectory", &m.trajectory), ("domain", &m.domain)] {
                    let s = groups.entry((kind, g.clone())).or_default();
                    *s = (s.0 + e as f64, s.1 + i as f64, s.2 + 1);
                }
            }
            let real: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
            self.reward_log = RewardLog {
                means: groups
                    .into_iter()
                    .map(|((kind, g), (e, i, n))| (kind.to_string(), g, e / n as f64, i / n as f64))
                    .collect(),
                decoded_spread: again.decoded_spread.iter().map(|(d, v)| (d.clone(), *v as f64)).collect(),
                real_spread: lifelong_core::gpl::train::pixel_spread(&real)
                    .map(|v| vec![(segment.domain.clone(), v as f64)])
                    .unwrap_or_default(),
            };
        }
        let mut traces = Vec::with_capacity(frames.len());
        for (k, (f, z)) in frames.iter().zip(codes).enumerate() {
            let reward = combine(r_ex[k], r_in[k]);
            if !reward.is_finite() {
                return Err(self.err("end_segment", format!("reward of frame {} is {reward}", f.meta.id.0)));
            }
            traces.push(Trace {
                id: self.next_id,
                z,
                p: f.meta.position,
                reward,
                replays: 0,
                domain: f.meta.domain.clone(),
                trajectory: f.meta.trajectory.clone(),
            });
            self.next_id += 1;
        }
        // λ balanced on the first consolidation's traces: spread of λ·p equal to that of
        // z/‖z‖ (the spreads at λ = 1 give the ratio), kept for every later one.
        if self.params.balance_lambda && !self.lambda_set {
            if let Some((feature, position)) = super::memory::code_spreads(traces.iter().map(|t| (&t.z[..], t.p)), 1.0)
            {
                if position > 0.0 && feature > 0.0 {
                    self.memcfg.lambda = (feature / position) as f32;
                }
            }
            self.lambda_set = true;
        }
        // n of the traces replayed in this segment (revisit counting), before the refresh.
        let cfg = self.memcfg;
        self.dynamic.end_segment(&cfg, &mut self.statics);
        // Steps 5–7: consolidation (with forgetting), refresh.
        ctx.time("consolidation", |c| self.statics.consolidate(traces, &cfg, &mut c.rng));
        let refreshed = ctx.time("consolidation", |c| self.statics.refresh(&cfg, &mut c.rng));
        self.dynamic.turnover = super::memory::turnover(&self.dynamic.traces, &refreshed);
        self.dynamic.traces = refreshed;
        Ok(())
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        lifelong_core::learner::check_shapes(Self::NAME, "describe", self.shape, frames)?;
        let refs: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
        Descriptors::from_vec(frames.len(), self.net.descriptor_dim(), self.net.descriptors(&refs))
    }

    fn memory(&self) -> Option<MemoryActivity> {
        let dyn_bytes: usize = self.dynamic.traces.iter().map(|t| 4 * t.z.len() + 32).sum();
        Some(MemoryActivity {
            store_bytes: self.statics.bytes() + dyn_bytes as u64,
            static_traces: self.statics.traces(),
            clusters: self.statics.clusters(),
            dynamic_traces: self.dynamic.traces.len(),
            replays: self.dynamic.replays,
            shares: self.shares(),
            quantities: self.diagnostics(),
        })
    }

    fn parameter_count(&self) -> usize {
        self.net.store.numel()
    }

    /// The dynamic memory's traces decoded, q̂ = G(z), with their traces' metadata.
    fn replay_probe(&self) -> Result<Vec<Frame>> {
        let traces = &self.dynamic.traces;
        if traces.is_empty() {
            return Ok(Vec::new());
        }
        let [c, h, w] = self.code_shape();
        let flen = self.shape.len();
        let mut out = Vec::with_capacity(traces.len());
        for chunk in traces.chunks(64) {
            let codes: Vec<f32> = chunk.iter().flat_map(|t| t.z.iter().copied()).collect();
            let mut g = Graph::new(false);
            let z = g.input(Tensor::new(&[chunk.len(), c, h, w], codes));
            let q = self.net.decode(&mut g, z)?;
            for (t, img) in chunk.iter().zip(g.value(q).data.chunks(flen)) {
                out.push(Frame {
                    meta: trace_meta(&t.domain, &t.trajectory, t.p),
                    shape: self.shape,
                    data: img.to_vec(),
                });
            }
        }
        Ok(out)
    }

    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        lifelong_core::learner::state_bytes(self)
    }

    /// Streams the network, Adam, both memories' traces (headers as JSON metadata, codes
    /// as tensors written trace by trace) and the centroids: no copy of the memory.
    fn write_state(&self, w: &mut dyn std::io::Write) -> Result<bool> {
        let zdim: usize = self.code_shape().iter().product();
        let parts = self.statics.parts();
        let (dyn_headers, dyn_z) = Self::pack(&self.dynamic.traces);
        let (cdim, cents) = self.statics.stored_centroids();
        let json = |v: serde_json::Result<String>| v.map_err(|e| self.err("save_state", e.to_string()));
        let meta = vec![
            ("method", Self::NAME.to_string()),
            ("initialized", self.state.initialized.to_string()),
            ("next_id", self.next_id.to_string()),
            ("replays", self.dynamic.replays.to_string()),
            ("drawn", json(serde_json::to_string(&self.dynamic.drawn))?),
            ("turnover", self.dynamic.turnover.map(|t| t.to_string()).unwrap_or_default()),
            ("lambda", self.memcfg.lambda.to_string()),
            ("lambda_set", self.lambda_set.to_string()),
            ("reward_log", json(serde_json::to_string(&self.reward_log))?),
            ("static_traces", json(serde_json::to_string(&parts.headers))?),
            ("cluster_sizes", json(serde_json::to_string(&parts.sizes))?),
            ("dynamic_traces", json(serde_json::to_string(&dyn_headers))?),
        ];
        let extra = [
            checkpoint::Extra {
                name: "static_z".into(),
                shape: vec![parts.headers.len(), zdim],
                parts: self.statics.codes(),
            },
            checkpoint::Extra { name: "dynamic_z".into(), shape: vec![dyn_headers.len(), zdim], parts: dyn_z },
            // Implied centroids (no-cluster) are written as none: shape [0, 0].
            checkpoint::Extra {
                name: "centroids".into(),
                shape: vec![if cdim == 0 { 0 } else { parts.sizes.len() }, cdim],
                parts: vec![cents],
            },
        ];
        checkpoint::save_to(w, &self.net.store, Some(&self.adam), &meta, &extra)?;
        Ok(true)
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        self.read_state(&mut &bytes[..])
    }

    fn read_state(&mut self, r: &mut dyn std::io::Read) -> Result<()> {
        let mut loaded = checkpoint::load_from(r, &mut self.net.store, Some(&mut self.adam))
            .map_err(|e| self.err("load_state", e.to_string()))?;
        let lerr = |m: String| Error::learner(Self::NAME, "load_state", m);
        let get = |k: &str| loaded.meta.get(k).cloned().ok_or_else(|| lerr(format!("no `{k}`")));
        if get("method")? != Self::NAME {
            return Err(self.err("load_state", format!("checkpoint is of method {:?}", loaded.meta.get("method"))));
        }
        let parse =
            |k: &str| -> Result<u64> { get(k)?.parse().map_err(|e| self.err("load_state", format!("`{k}`: {e}"))) };
        let from_json = |k: &str| -> Result<serde_json::Value> {
            serde_json::from_str(&get(k)?).map_err(|e| self.err("load_state", format!("`{k}`: {e}")))
        };
        let traces = |k: &str| -> Result<Vec<Trace>> {
            serde_json::from_value(from_json(k)?).map_err(|e| self.err("load_state", format!("`{k}`: {e}")))
        };
        let sizes: Vec<usize> = serde_json::from_value(from_json("cluster_sizes")?)
            .map_err(|e| self.err("load_state", format!("`cluster_sizes`: {e}")))?;
        let static_headers = traces("static_traces")?;
        let dyn_headers = traces("dynamic_traces")?;
        let (replays, next_id, initialized) = (parse("replays")?, parse("next_id")?, get("initialized")? == "true");
        // Draws of the current segment (absent from checkpoints written before revisit
        // counting, which were all taken between segments: none).
        let drawn = match loaded.meta.get("drawn") {
            Some(_) => serde_json::from_value(from_json("drawn")?)
                .map_err(|e| self.err("load_state", format!("`drawn`: {e}")))?,
            None => Default::default(),
        };
        // λ as the memory used it (checkpoints before `balance_lambda` hold none: the
        // parameter's).
        if let Some(l) = loaded.meta.get("lambda") {
            self.memcfg.lambda = l.parse().map_err(|e| self.err("load_state", format!("`lambda`: {e}")))?;
        }
        self.lambda_set = loaded.meta.get("lambda_set").is_some_and(|v| v == "true");
        // The last segment end's reward log (absent from checkpoints written before it).
        self.reward_log = match loaded.meta.get("reward_log") {
            Some(v) => serde_json::from_str(v).map_err(|e| self.err("load_state", format!("`reward_log`: {e}")))?,
            None => RewardLog::default(),
        };
        let dynamic_traces = self.unpack(dyn_headers, loaded.extra.remove("dynamic_z"), "dynamic memory")?;
        // The static codes and centroids move into the memory without a copy.
        let zdim: usize = self.code_shape().iter().product();
        let codes = match loaded.extra.remove("static_z") {
            Some(t) if t.shape == [static_headers.len(), zdim] => t.data,
            Some(t) => return Err(self.err("load_state", format!("static memory codes have shape {:?}", t.shape))),
            None if static_headers.is_empty() => Vec::new(),
            None => return Err(self.err("load_state", "static memory has traces but no codes")),
        };
        let cents = loaded.extra.remove("centroids").ok_or_else(|| self.err("load_state", "no centroids"))?;
        let cdim = match cents.shape[..] {
            [0, _] if !sizes.is_empty() => 0,
            [n, d] if n == sizes.len() => d,
            _ => return Err(self.err("load_state", format!("centroids of shape {:?}", cents.shape))),
        };
        let parts = StaticParts { headers: static_headers, sizes, centroid_dim: cdim };
        self.statics = StaticMemory::from_parts(parts, codes, zdim, cents.data, self.memcfg.lambda)
            .map_err(|e| self.err("load_state", e))?;
        // Earlier builds stored no-cluster's singleton centroids, which it never reads.
        if self.memcfg.no_cluster {
            self.statics.imply_centroids(self.memcfg.lambda);
        }
        // M_D's last turnover (absent from checkpoints before it was logged, empty before the
        // first refresh: none).
        let turnover = match loaded.meta.get("turnover").filter(|v| !v.is_empty()) {
            Some(v) => Some(v.parse().map_err(|e| self.err("load_state", format!("`turnover`: {e}")))?),
            None => None,
        };
        self.dynamic = DynamicMemory { traces: dynamic_traces, replays, drawn, turnover };
        self.next_id = next_id;
        self.state = SegmentState { initialized, current: None };
        Ok(())
    }
}

#[cfg(test)]
mod tests;
