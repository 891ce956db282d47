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
//!      `discriminator` over the steps that had them; no GAN term at all with w_gan = 0).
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
//! R̄_i / Σ_j R̄_j of the paper's §VII-D, with R̄_i the mean reward of group i's traces in
//! M_S (rewards are computed once, when a segment ends: the paper does not say that they
//! are re-evaluated later).
//!
//! λ default: 0.01 per metre, i.e. 100 m of travel weigh as much as the largest distance
//! between two unit-norm codes / 2: on a 500 m segment the clusters are places of similar
//! appearance within ≈ 30–100 m.
use super::memory::{DecayCount, DynamicMemory, MemoryConfig, StaticMemory, Trace};
use super::rewards;
use crate::data::{Frame, FrameId, FrameMeta, FrameShape, Segment};
use crate::error::{Error, Result};
use crate::gpl::train::{
    batch_tuples, disc_mask, discriminator_grads, keep_grads, make_batch, mined, nonfinite_loss, plan_epoch, Batch,
    SegmentState, TrainConfig,
};
use crate::gpl::Gpl;
use crate::gpl::GplParams;
use crate::learner::{Descriptors, EpochStats, Learner, MemoryActivity, MemoryQuantity, MemoryShare, TrainCtx};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::nn::checkpoint;
use crate::nn::optim::{add_grads, Adam, AdamConfig};
use crate::nn::{Graph, Tensor, Tuple, Var};
use lifelong_core::gpl_docs;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Which rewards make up R.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rewards {
    /// R = R_ex + R_in (the paper).
    Both,
    /// R = R_ex (`no-rin`).
    External,
    /// R = R_in (`no-rex`).
    Internal,
}

/// Which generated images the GAN's discriminator judges (and the generator loss covers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GanFakes {
    /// The replayed images G(z') only (the paper's eq.; the generator loss never reaches E).
    Replay,
    /// Also the reconstructions G(E(q)) of the real rows (the generator loss reaches E).
    All,
    /// The reconstructions G(E(q)) of the real rows only, E(q) detached: D's fakes are of
    /// the current domain like its reals, so it judges realism, not the domain, and the
    /// replayed decodings of old domains are never pushed toward the current one (the
    /// generator loss trains G only).
    Reconstruction,
}

/// Which tuples L_loc is the mean of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LocTuples {
    /// The paper's two expectations: L_loc(real tuples) + w_replay · L_loc(replayed
    /// tuples), each mined within its own rows.
    Separate,
    /// One mean over tuples mined in the pool of real and replayed rows together (replayed
    /// rows are negatives of real anchors and the reverse): the earlier reading.
    Mixed,
}

/// Parameters of `bioslam`: the GPL network's and training's (shared with the learned
/// baselines) and the memory's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BioslamParams {
    #[serde(flatten)]
    pub net: GplParams,
    pub memory_clusters: usize,
    pub per_cluster: usize,
    pub max_clusters: usize,
    pub dynamic: usize,
    pub gamma: f32,
    pub decay_count: DecayCount,
    pub lambda: f32,
    pub balance_lambda: bool,
    pub rewards: Rewards,
    pub clustering: bool,
    pub replay_batch: usize,
    pub loc_tuples: LocTuples,
    pub w_replay: f32,
    pub w_image: f32,
    pub image_to_encoder: bool,
    pub w_latent: f32,
    pub w_gan: f32,
    pub gan_fakes: GanFakes,
    pub lr_generator: f32,
    pub lr_discriminator: f32,
}

impl Default for BioslamParams {
    fn default() -> Self {
        let net = GplParams::default();
        BioslamParams {
            replay_batch: 0,
            net,
            memory_clusters: 16,
            per_cluster: 8,
            max_clusters: 64,
            dynamic: 64,
            gamma: 0.9,
            decay_count: DecayCount::Revisit,
            lambda: 0.01,
            balance_lambda: false,
            rewards: Rewards::Both,
            clustering: true,
            loc_tuples: LocTuples::Separate,
            w_replay: 1.0,
            w_image: 1.0,
            image_to_encoder: false,
            w_latent: 1.0,
            w_gan: 1.0,
            gan_fakes: GanFakes::Replay,
            lr_generator: 0.0,
            lr_discriminator: 0.0,
        }
    }
}

impl BioslamParams {
    /// The memory operations' configuration.
    pub fn memory(&self) -> MemoryConfig {
        MemoryConfig {
            clusters: self.memory_clusters,
            per_cluster: self.per_cluster,
            max_clusters: self.max_clusters,
            dynamic: self.dynamic,
            gamma: self.gamma,
            decay_count: self.decay_count,
            lambda: self.lambda,
            no_cluster: !self.clustering,
        }
    }
}

impl MethodParams for BioslamParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!(
        ("memory_clusters", "K: k-means clusters of each consolidation (Algorithm 1)"),
        ("per_cluster", "N_max: traces kept per cluster after downsampling (eq. 13)"),
        ("max_clusters", "K_max: clusters kept in static memory (Algorithm 2 forgets beyond)"),
        ("dynamic", "M_d: traces of the dynamic memory, refreshed from the static one after each segment"),
        ("gamma", "γ: sampling weight decay, w = γ^n · R (1 = the `no-decay` ablation)"),
        ("decay_count", "what n counts: `revisit` (once per segment in which the trace was replayed, the paper's \"revisited time\") or `draw` (every replay draw)"),
        ("lambda", "λ (per metre) of the feature-spatial code c = [z/‖z‖, λ·p]"),
        ("balance_lambda", "set λ at the first consolidation so that both halves of c have the same spread over its traces, then keep it (`lambda` is then unused)"),
        ("rewards", "R = `both` (R_ex + R_in), `external` (the `no-rin` ablation) or `internal` (`no-rex`)"),
        ("clustering", "consolidate by k-means and downsampling (false: keep every trace, the `no-cluster` ablation)"),
        ("replay_batch", "traces replayed per Adam step, each with an augmented copy as positive (0: batch / 2, as many rows as the real batch)"),
        ("loc_tuples", "L_loc over `separate` real and replayed tuples (the paper's two expectations) or one `mixed` pool"),
        ("w_replay", "weight of the replayed expectation of L_loc (with `loc_tuples = separate`)"),
        ("w_image", "weight of the L1 image reconstruction ‖G(E(q)) − q‖₁ of the real rows"),
        ("image_to_encoder", "the L1 image term trains E too (false: G only, E(q) detached)"),
        ("w_latent", "weight of the latent consistency L_rec = ‖E(G(z')) − z'‖² of the replayed codes"),
        ("w_gan", "weight of the GAN generator loss (and of the discriminator's)"),
        ("gan_fakes", "what D judges as fake: `replay` (the replayed G(z') only, the paper's eq.; the generator loss never reaches E), `all` (also the reconstructions G(E(q)) of the real rows, reaching E) or `reconstruction` (the real rows' decodings G(E(q)) only, E(q) detached: fakes of the current domain like the reals)"),
        ("lr_generator", "Adam learning rate of G (0: `lr`)"),
        ("lr_discriminator", "Adam learning rate of D (0: `lr`)"),
    );

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()?;
        if self.memory_clusters == 0 || self.per_cluster == 0 || self.max_clusters == 0 {
            return Err("memory_clusters, per_cluster and max_clusters must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(format!("gamma must be in [0, 1], got {}", self.gamma));
        }
        crate::method::nonnegative(&[
            ("lambda", self.lambda),
            ("w_replay", self.w_replay),
            ("lr_generator", self.lr_generator),
            ("lr_discriminator", self.lr_discriminator),
            ("w_image", self.w_image),
            ("w_latent", self.w_latent),
            ("w_gan", self.w_gan),
        ])
    }
}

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
    terms: [Option<f32>; 9],
}

/// Names of [`StepLosses::terms`], as written to `losses.csv`: the terms of L_joint
/// (unweighted), the two expectations of L_loc and the number of tuples of each (with
/// `loc_tuples = "mixed"`, `loc_real` and `tuples_real` are the one pool's and the replay
/// parts are absent).
const TERMS: [&str; 9] = [
    "loc",
    "image",
    "latent",
    "gan_generator",
    "discriminator",
    "loc_real",
    "loc_replay",
    "tuples_real",
    "tuples_replay",
];

impl Method for Bioslam {
    type Params = BioslamParams;
    const NAME: &'static str = "bioslam";
    const SUMMARY: &'static str =
        "BioSLAM: GPL network + generative replay from the BiLM dual memory (rewards, consolidation, forgetting)";

    /// the GPL network with G, D and the replayed expectations (its measured ratio to `finetune`'s cost, rounded).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::times(3.5)
    }
    fn build(params: BioslamParams, ctx: &BuildCtx) -> Result<Self> {
        let (mut netcfg, train) = params.net.configs(true);
        netcfg.generative = true;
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
            metas.push(FrameMeta {
                id: FrameId(u32::MAX),
                domain: t.domain.clone(),
                trajectory: t.trajectory.clone(),
                visit: u32::MAX,
                index: 0,
                position: t.p,
                yaw: 0.0,
                timestamp: 0.0,
            });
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
    ) -> (Option<crate::nn::Grads>, StepLosses) {
        let (pos_r, neg_r) = (ctx.positive_radius_m, ctx.negative_radius_m);
        let (w_image, w_latent, w_gan) = (self.params.w_image, self.params.w_latent, self.params.w_gan);
        let n_real = real.inputs.len();
        let mut g = Graph::new(true);
        // Generated images: q̂ = G(z') first, so that their values can enter L_loc detached.
        let mut metas: Vec<FrameMeta> = real_metas.into_iter().cloned().collect();
        let mut inputs = real.inputs;
        let mut l_lat = None;
        let mut q_rep = None;
        if let Some(r) = replay {
            let [c, h, w] = self.code_shape();
            let zc = g.input(Tensor::new(&[r.metas.len(), c, h, w], r.codes));
            let q = self.net.decode(&mut g, zc).expect("bioslam builds G");
            let z2 = self.net.encode(&mut g, q);
            l_lat = Some(g.mse(z2, zc));
            let flen = self.shape.len();
            let values = g.value(q).data.clone();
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
        let z_img = if self.params.image_to_encoder {
            z_real
        } else {
            let detached = g.value(z_real).clone();
            g.input(detached)
        };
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
                let detached = g.value(z_real).clone();
                let zd = g.input(detached);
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
            let key = |t: &Trace| if kind == "trajectory" { t.trajectory.clone() } else { t.domain.clone() };
            let mut groups: BTreeMap<String, (usize, f64, usize)> = BTreeMap::new();
            for t in self.statics.clusters.iter().flat_map(|c| &c.traces) {
                let e = groups.entry(key(t)).or_default();
                e.1 += t.reward.max(0.0) as f64;
                e.2 += 1;
            }
            for t in &self.dynamic.traces {
                groups.entry(key(t)).or_default().0 += 1;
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
    /// (`ess`); and the spread (root mean squared distance to the mean) of the two halves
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
        let statics: Vec<&Trace> = self.statics.clusters.iter().flat_map(|c| &c.traces).collect();
        let dynamic: Vec<&Trace> = self.dynamic.traces.iter().collect();
        for (zone, ts) in [("static", &statics), ("dynamic", &dynamic)] {
            if ts.is_empty() {
                continue;
            }
            let n: Vec<f64> = ts.iter().map(|t| t.replays as f64).collect();
            out.push(q("n_mean", "zone", zone, n.iter().sum::<f64>() / n.len() as f64));
            out.push(q("n_max", "zone", zone, n.iter().copied().fold(0.0, f64::max)));
        }
        if !dynamic.is_empty() {
            out.push(q("ess", "", "", self.dynamic.effective_sample_size(self.memcfg.gamma)));
        }
        if let Some((feature, position)) = super::memory::code_spreads(&statics, self.memcfg.lambda) {
            out.push(q("code_spread", "half", "feature", feature));
            out.push(q("code_spread", "half", "position", position));
        }
        out
    }

    /// Metadata and codes of a set of traces, for checkpoints.
    fn pack(traces: &[&Trace], zdim: usize) -> (Vec<Trace>, Tensor) {
        let headers = traces.iter().map(|t| Trace { z: Vec::new(), ..(*t).clone() }).collect();
        let data: Vec<f32> = traces.iter().flat_map(|t| t.z.iter().copied()).collect();
        (headers, Tensor::new(&[traces.len(), zdim], data))
    }

    fn unpack(&self, mut headers: Vec<Trace>, t: Option<&Tensor>, what: &str) -> Result<Vec<Trace>> {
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
        crate::learner::check_shapes(Self::NAME, "train_epoch", self.shape, &segment.frames)?;
        if segment.frames.is_empty() {
            return Ok(EpochStats::default());
        }
        self.state.prepare(&mut self.net, &self.train, self.seed, segment, ctx);
        let frames: Vec<&Frame> = segment.frames.iter().collect();
        let plan = plan_epoch(self.state.lists(), self.train.batch, &mut ctx.rng);
        let (mut total, mut done) = (0.0f64, 0usize);
        let mut sums = [(0.0f64, 0usize); TERMS.len()];
        let steps = plan.len();
        for rows in plan {
            let b = make_batch(&frames, &rows, &self.train, ctx.positive_radius_m, ctx.negative_radius_m, &mut ctx.rng);
            let metas: Vec<&FrameMeta> = rows.iter().map(|&i| &frames[i].meta).collect();
            let replay = ctx.time("replay", |c| self.draw_replay(&mut c.rng));
            let replayed = replay.as_ref().map_or(0, |r| r.metas.len());
            let losses = ctx.time("optimization", |c| self.step(b, metas, replay, c));
            if !losses.total.is_finite() {
                return Err(nonfinite_loss(Self::NAME, losses.total, segment, ctx));
            }
            total += losses.total as f64;
            for (s, t) in sums.iter_mut().zip(losses.terms) {
                if let Some(t) = t {
                    *s = (s.0 + t as f64, s.1 + 1);
                }
            }
            done += rows.len() + replayed;
        }
        let terms = TERMS
            .iter()
            .zip(sums)
            .filter(|(_, (_, n))| *n > 0)
            .map(|(name, (sum, n))| (name.to_string(), sum / n as f64))
            .collect();
        Ok(EpochStats { loss: Some(if steps > 0 { total / steps as f64 } else { 0.0 }), samples: done, terms })
    }

    fn end_segment(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<()> {
        crate::learner::check_shapes(Self::NAME, "end_segment", self.shape, &segment.frames)?;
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
        let mut traces = Vec::with_capacity(frames.len());
        for (k, (f, z)) in frames.iter().zip(codes).enumerate() {
            let reward = match self.params.rewards {
                Rewards::Both => r_ex[k] + r_in[k],
                Rewards::External => r_ex[k],
                Rewards::Internal => r_in[k],
            };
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
            let refs: Vec<&Trace> = traces.iter().collect();
            if let Some((feature, position)) = super::memory::code_spreads(&refs, 1.0) {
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
        self.dynamic.traces = ctx.time("consolidation", |c| self.statics.refresh(&cfg, &mut c.rng));
        Ok(())
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        crate::learner::check_shapes(Self::NAME, "describe", self.shape, frames)?;
        let refs: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
        Descriptors::from_vec(frames.len(), self.net.descriptor_dim(), self.net.descriptors(&refs))
    }

    fn memory(&self) -> Option<MemoryActivity> {
        let dyn_bytes: usize = self.dynamic.traces.iter().map(|t| 4 * t.z.len() + 32).sum();
        Some(MemoryActivity {
            store_bytes: self.statics.bytes() + dyn_bytes as u64,
            static_traces: self.statics.traces(),
            clusters: self.statics.clusters.len(),
            dynamic_traces: self.dynamic.traces.len(),
            replays: self.dynamic.replays,
            shares: self.shares(),
            quantities: self.diagnostics(),
        })
    }

    fn parameter_count(&self) -> usize {
        self.net.store.numel()
    }

    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let zdim: usize = self.code_shape().iter().product();
        let all: Vec<&Trace> = self.statics.clusters.iter().flat_map(|c| &c.traces).collect();
        let (static_headers, static_z) = Self::pack(&all, zdim);
        let dynamic: Vec<&Trace> = self.dynamic.traces.iter().collect();
        let (dyn_headers, dyn_z) = Self::pack(&dynamic, zdim);
        let sizes: Vec<usize> = self.statics.clusters.iter().map(|c| c.traces.len()).collect();
        let cdim = self.statics.clusters.first().map_or(0, |c| c.centroid.len());
        let cents: Vec<f32> = self.statics.clusters.iter().flat_map(|c| c.centroid.iter().copied()).collect();
        let centroids = Tensor::new(&[sizes.len(), cdim], cents);
        let json = |v: serde_json::Result<String>| v.map_err(|e| self.err("save_state", e.to_string()));
        let meta = vec![
            ("method", Self::NAME.to_string()),
            ("initialized", self.state.initialized.to_string()),
            ("next_id", self.next_id.to_string()),
            ("replays", self.dynamic.replays.to_string()),
            ("drawn", json(serde_json::to_string(&self.dynamic.drawn))?),
            ("lambda", self.memcfg.lambda.to_string()),
            ("lambda_set", self.lambda_set.to_string()),
            ("static_traces", json(serde_json::to_string(&static_headers))?),
            ("cluster_sizes", json(serde_json::to_string(&sizes))?),
            ("dynamic_traces", json(serde_json::to_string(&dyn_headers))?),
        ];
        let extra = vec![
            ("static_z".to_string(), &static_z),
            ("dynamic_z".to_string(), &dyn_z),
            ("centroids".into(), &centroids),
        ];
        Ok(Some(checkpoint::save(&self.net.store, Some(&self.adam), &meta, &extra)?))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let loaded = checkpoint::load(bytes, &mut self.net.store, Some(&mut self.adam))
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
        let static_traces = self.unpack(traces("static_traces")?, loaded.extra.get("static_z"), "static memory")?;
        let dynamic_traces = self.unpack(traces("dynamic_traces")?, loaded.extra.get("dynamic_z"), "dynamic memory")?;
        if sizes.iter().sum::<usize>() != static_traces.len() {
            return Err(self.err("load_state", "cluster sizes do not add up to the static traces"));
        }
        let cents = loaded.extra.get("centroids").ok_or_else(|| self.err("load_state", "no centroids"))?;
        if cents.shape.first() != Some(&sizes.len()) {
            return Err(self.err("load_state", format!("centroids of shape {:?}", cents.shape)));
        }
        let cdim = cents.shape.get(1).copied().unwrap_or(0);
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
        let mut it = static_traces.into_iter();
        self.statics.clusters = sizes
            .iter()
            .enumerate()
            .map(|(i, &n)| super::memory::Cluster {
                centroid: cents.data[i * cdim..(i + 1) * cdim].to_vec(),
                traces: it.by_ref().take(n).collect(),
            })
            .collect();
        self.dynamic = DynamicMemory { traces: dynamic_traces, replays, drawn };
        self.next_id = next_id;
        self.state = SegmentState { initialized, current: None };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segment(n: usize) -> Segment {
        crate::data::test_segment(0, n, 9)
    }

    /// One step on the first 8 frames of `seg` with a replay drawn from M_D (which must
    /// hold traces): its gradients and losses, the update applied when `apply`.
    fn one_step(l: &mut Bioslam, seg: &Segment, apply: bool) -> (Option<crate::nn::Grads>, StepLosses) {
        let frames: Vec<&Frame> = seg.frames.iter().collect();
        let mut ctx = TrainCtx::new(3, 1, 2, 1, 3.0, 10.0);
        let rows: Vec<usize> = (0..8).collect();
        let b = make_batch(&frames, &rows, &l.train, 3.0, 10.0, &mut ctx.rng);
        let metas: Vec<&FrameMeta> = rows.iter().map(|&i| &frames[i].meta).collect();
        let replay = l.draw_replay(&mut ctx.rng);
        assert!(replay.is_some());
        if apply {
            (None, l.step(b, metas, replay, &mut ctx))
        } else {
            l.step_grads(b, metas, replay, &mut ctx)
        }
    }

    fn params_with(prefix: &str, l: &Bioslam) -> Vec<f32> {
        l.net.store.iter().filter(|(n, _)| n.starts_with(prefix)).flat_map(|(_, t)| t.data.clone()).collect()
    }

    fn small(w_gan: f32, gan_fakes: GanFakes) -> BioslamParams {
        BioslamParams {
            w_gan,
            gan_fakes,
            net: GplParams { clusters: 4, batch: 8, ..GplParams::default() },
            ..BioslamParams::default()
        }
    }

    /// A learner after one epoch and the end of one segment: its dynamic memory holds
    /// traces, so the next epoch replays.
    fn primed(p: BioslamParams, seg: &Segment) -> Bioslam {
        let mut l = Bioslam::build(p, &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
        l.train_epoch(seg, &mut TrainCtx::new(3, 0, 1, 1, 3.0, 10.0)).unwrap();
        l.end_segment(seg, &mut TrainCtx::new(3, 0, 1, 0, 3.0, 10.0)).unwrap();
        assert!(!l.dynamic.traces.is_empty());
        l
    }

    /// D only moves through its own loss: with w_gan = 0 it stays put while E, G learn;
    /// with w_gan > 0 it moves, once there are fakes (replay; or any real batch with
    /// `gan_fakes = all`).
    #[test]
    fn the_discriminator_learns_only_from_its_own_loss() {
        let seg = segment(16);
        for (w_gan, fakes) in [
            (0.0, GanFakes::Replay),
            (1.0, GanFakes::Replay),
            (0.0, GanFakes::All),
            (1.0, GanFakes::All),
            (1.0, GanFakes::Reconstruction),
        ] {
            let mut l = Bioslam::build(small(w_gan, fakes), &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
            let d0 = params_with("disc.", &l);
            l.train_epoch(&seg, &mut TrainCtx::new(3, 0, 1, 1, 3.0, 10.0)).unwrap();
            let moved = params_with("disc.", &l) != d0;
            assert_eq!(moved, w_gan > 0.0 && fakes != GanFakes::Replay, "no replay yet: w_gan {w_gan}, {fakes:?}");
            l.end_segment(&seg, &mut TrainCtx::new(3, 0, 1, 0, 3.0, 10.0)).unwrap();
            let (d0, e0, g0) = (params_with("disc.", &l), params_with("enc.", &l), params_with("dec.", &l));
            l.train_epoch(&seg, &mut TrainCtx::new(3, 1, 2, 1, 3.0, 10.0)).unwrap();
            assert_ne!(params_with("enc.", &l), e0, "E learns");
            assert_ne!(params_with("dec.", &l), g0, "G learns");
            assert_eq!(
                params_with("disc.", &l) == d0,
                w_gan == 0.0,
                "D moves only through the GAN loss (w_gan {w_gan})"
            );
        }
    }

    /// With `gan_fakes = replay` the generator loss trains G and not E: one step with
    /// w_gan = 1 leaves E exactly where the same step with w_gan = 0 puts it (and moves G
    /// elsewhere); with `all` it reaches E through G(E(q)).
    #[test]
    fn the_generator_loss_reaches_the_encoder_only_with_all_fakes() {
        let seg = segment(16);
        for fakes in [GanFakes::Replay, GanFakes::All, GanFakes::Reconstruction] {
            let after_one_step = |w_gan: f32| {
                // Primed identically (w_gan does not matter before replay with `replay`
                // fakes; with `all` both are primed at w_gan = 0), then one step.
                let mut l = primed(small(0.0, fakes), &seg);
                l.params.w_gan = w_gan;
                let losses = one_step(&mut l, &seg, true).1;
                assert!(losses.total.is_finite());
                (params_with("enc.", &l), params_with("dec.", &l), losses)
            };
            let (e0, g0, l0) = after_one_step(0.0);
            let (e1, g1, l1) = after_one_step(1.0);
            assert_eq!(e0 == e1, fakes != GanFakes::All, "{fakes:?}: E's step depends on w_gan");
            assert_ne!(g0, g1, "{fakes:?}: G's step depends on w_gan");
            // Same forward pass: the same terms, the total differs by the generator loss.
            assert_eq!(l0.terms[..3], l1.terms[..3]);
            assert!(l0.terms[3].is_none(), "no generator loss with w_gan = 0");
            let gen = l1.terms[3].expect("a generator loss with replay");
            assert!(
                (l1.total - l0.total - gen).abs() < 1e-4 * l1.total.abs().max(1.0),
                "{} {} {gen}",
                l1.total,
                l0.total
            );
            assert!(l0.terms[4].is_none() && l1.terms[4].is_some(), "D's loss only when it trains");
        }
    }

    /// The epoch's loss is the weighted sum of its terms' epoch means when every step has
    /// every term (the mean is linear), and the terms are named as in `losses.csv`.
    #[test]
    fn epoch_terms_add_up_to_the_weighted_loss() {
        let seg = segment(16);
        let mut p = small(0.7, GanFakes::Replay);
        p.w_image = 0.5;
        p.w_latent = 2.0;
        let mut l = primed(p, &seg);
        let s = l.train_epoch(&seg, &mut TrainCtx::new(3, 1, 2, 1, 3.0, 10.0)).unwrap();
        let names: Vec<&str> = s.terms.keys().map(|k| k.as_str()).collect();
        assert_eq!(
            names,
            [
                "discriminator",
                "gan_generator",
                "image",
                "latent",
                "loc",
                "loc_real",
                "loc_replay",
                "tuples_real",
                "tuples_replay"
            ]
        );
        let t = |k: &str| s.terms[k];
        let sum = t("loc") + 0.5 * t("image") + 2.0 * t("latent") + 0.7 * t("gan_generator");
        let loss = s.loss.unwrap();
        assert!((loss - sum).abs() < 1e-5 * loss.abs().max(1.0), "loss {loss} vs terms {sum}");
        assert!(t("discriminator") > 0.0 && t("image") > 0.0);
        // L_loc is its two expectations (w_replay = 1), each step having both.
        assert!((t("loc") - t("loc_real") - t("loc_replay")).abs() < 1e-5, "{:?}", s.terms);
        assert!(t("tuples_real") > 0.0 && t("tuples_replay") > 0.0);
    }

    /// The paper's two expectations on hand-built 1-D descriptors (L2 distances, margin
    /// 0.5): real tuples (0 | +1 −2) → max(0.1 + 0.5 − 1.0, 0) = 0 and (2 | +3 −1) →
    /// 2.0 + 0.5 − 0.9 = 1.6, mean 0.8; replayed (4 | +5 −6) → 0 and (6 | +4 −5) →
    /// 2.0 + 0.5 − 1.8 = 0.7, mean 0.35; with w_replay = 2, L_loc = 0.8 + 0.7 = 1.5.
    #[test]
    fn two_expectations_are_the_sum_of_two_hand_computed_means() {
        let mut g = Graph::new(true);
        let f = g.input(Tensor::new(&[7, 1], vec![0.0, 0.1, 1.0, 3.0, 0.0, 0.2, 2.0]));
        let t = |a: usize, p: usize, n: usize| Tuple { anchor: a, positives: vec![p], negatives: vec![n] };
        let (real, replay) = ([t(0, 1, 2), t(2, 3, 1)], [t(4, 5, 6), t(6, 4, 5)]);
        let (loc, lr, lp) = loc_two_expectations(&mut g, f, &real, &replay, 2.0, 0.5, false);
        let close =
            |g: &Graph, v: Var, e: f32| assert!((g.value(v).item() - e).abs() < 1e-3, "{} vs {e}", g.value(v).item());
        close(&g, lr, 0.8);
        close(&g, lp.unwrap(), 0.35);
        close(&g, loc, 1.5);
        // No replayed tuples: L_loc is the real mean alone.
        let (loc, _, lp) = loc_two_expectations(&mut g, f, &real, &[], 2.0, 0.5, false);
        assert!(lp.is_none());
        close(&g, loc, 0.8);
    }

    /// With `separate`, no replayed row enters a real tuple nor the reverse, and each
    /// replayed anchor has its augmented copy as a positive; `mixed` pairs real anchors
    /// with replayed negatives.
    #[test]
    fn separate_tuples_never_mix_real_and_replayed_rows() {
        let seg = segment(16);
        let l =
            Bioslam::build(small(1.0, GanFakes::Replay), &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
        let meta = |x: f64, domain: &str| FrameMeta {
            position: [x, 0.0, 0.0],
            domain: domain.into(),
            ..seg.frames[0].meta.clone()
        };
        // Real rows 0–3 (pairs at 0 m and 20 m), replayed rows 4–7 (pairs at 0 m, 40 m; another domain).
        let metas = vec![
            meta(0.0, "a"),
            meta(1.0, "a"),
            meta(20.0, "a"),
            meta(21.0, "a"),
            meta(0.0, "b"),
            meta(0.0, "b"),
            meta(40.0, "a"),
            meta(40.0, "a"),
        ];
        let real_refs: Vec<&FrameMeta> = metas[..4].iter().collect();
        let real = mined(batch_tuples(&real_refs, 3.0, 10.0), l.train.mining);
        let (rt, pt) = l.loc_tuples(real, &metas, 4, 3.0, 10.0);
        let rows = |t: &Tuple| {
            std::iter::once(t.anchor).chain(t.positives.clone()).chain(t.negatives.clone()).collect::<Vec<_>>()
        };
        assert!(!rt.is_empty() && !pt.is_empty());
        assert!(rt.iter().all(|t| rows(t).iter().all(|&i| i < 4)), "a real tuple holds a replayed row");
        assert!(pt.iter().all(|t| rows(t).iter().all(|&i| i >= 4)), "a replayed tuple holds a real row");
        let of4: Vec<&Tuple> = pt.iter().filter(|t| t.anchor == 4).collect();
        assert!(
            of4.iter().all(|t| t.positives == [5]) && of4.iter().map(|t| t.negatives[0]).collect::<Vec<_>>() == [6, 7]
        );
        let mut mixed = l;
        mixed.params.loc_tuples = LocTuples::Mixed;
        let real = mined(batch_tuples(&real_refs, 3.0, 10.0), mixed.train.mining);
        let (mt, none) = mixed.loc_tuples(real, &metas, 4, 3.0, 10.0);
        assert!(none.is_empty());
        assert!(mt.iter().any(|t| t.anchor < 4 && t.negatives.iter().any(|&n| n >= 4)));
    }

    /// On the tape: with w_gan = w_image = w_latent = 0 neither G nor D receives any
    /// gradient (replay on); each generative weight alone gives G one; D only with w_gan.
    #[test]
    fn generative_weights_zero_leave_g_and_d_without_gradient() {
        let seg = segment(16);
        let grads_with = |w_image: f32, w_latent: f32, w_gan: f32| {
            let mut p = small(w_gan, GanFakes::Replay);
            (p.w_image, p.w_latent) = (w_image, w_latent);
            let mut l = primed(p, &seg);
            let grads = one_step(&mut l, &seg, false).0.unwrap();
            let moved = |prefix: &str| {
                l.net.store.iter().zip(&grads).any(|((n, _), g)| {
                    n.starts_with(prefix) && g.as_ref().is_some_and(|g| g.data.iter().any(|&v| v != 0.0))
                })
            };
            (moved("enc."), moved("dec."), moved("disc."))
        };
        assert_eq!(grads_with(0.0, 0.0, 0.0), (true, false, false));
        assert_eq!(grads_with(1.0, 0.0, 0.0), (true, true, false));
        assert_eq!(grads_with(0.0, 1.0, 0.0), (true, true, false));
        assert_eq!(grads_with(0.0, 0.0, 1.0), (true, true, true));
    }

    /// `balance_lambda`: after the first consolidation (every trace kept, `clustering =
    /// false`) the two halves of the code have equal spreads over M_S; λ stays at that
    /// value through the next segment and a checkpoint round-trip.
    #[test]
    fn balanced_lambda_equalizes_the_spreads_of_the_first_segment() {
        let seg = segment(16);
        let mut p = small(0.0, GanFakes::Replay);
        (p.balance_lambda, p.clustering) = (true, false);
        let l = primed(p.clone(), &seg);
        let spread = |l: &Bioslam, half: &str| {
            l.diagnostics().into_iter().find(|q| q.quantity == "code_spread" && q.group == half).unwrap().value
        };
        let (f, pos) = (spread(&l, "feature"), spread(&l, "position"));
        assert!((f - pos).abs() < 1e-4 * f, "feature {f} vs position {pos}");
        assert_ne!(l.memcfg.lambda, 0.01, "λ was set");
        let lambda = l.memcfg.lambda;
        let mut l = l;
        l.train_epoch(&seg, &mut TrainCtx::new(3, 1, 2, 1, 3.0, 10.0)).unwrap();
        l.end_segment(&seg, &mut TrainCtx::new(3, 1, 2, 0, 3.0, 10.0)).unwrap();
        assert_eq!(l.memcfg.lambda, lambda, "set once");
        let mut back = Bioslam::build(p, &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
        back.load_state(&l.save_state().unwrap().unwrap()).unwrap();
        assert_eq!((back.memcfg.lambda, back.lambda_set), (lambda, true));
    }
}
