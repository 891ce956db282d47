//! `gr`: deep generative replay (Shin, Lee, Kim & Kim 2017) on the GPL network — the same
//! network, decoder G and discriminator D as `bioslam`, with none of BioSLAM's memory: no
//! traces, no rewards, no consolidation. It isolates what BioSLAM's rewards and memory add.
//!
//! - **Generator with a noise prior**: ε ~ N(0, I) of `noise_dim` values → linear layer →
//!   ReLU → a code-shaped map [64, H/16, W/16] → two ×2 upsamplings → G (the decoder) →
//!   image. It is trained as a GAN (non-saturating loss against D) on the current frames and,
//!   from the second domain on, on the previous generator's replays (so that it keeps
//!   generating the old domains), plus the L1 reconstruction ‖G(E(q)) − q‖₁ of the real rows
//!   that teaches G to decode the encoder's code space (as in `bioslam`) and so to draw
//!   frames. By default that term trains G only, E(q) detached (`image_to_encoder = false`,
//!   as `bioslam`'s default): the solver (E, spherical convolution, NetVLAD) is then trained
//!   by the solver loss alone, as Shin et al.'s solver is a network of its own beside the
//!   generator. `image_to_encoder = true` lets the reconstruction train E too (this
//!   implementation's behaviour until 2026-12-21; docs/experiments/controls.md measures
//!   both).
//! - **G's last layer clips to [0, 1] with a straight-through gradient**
//!   (`decoder_output = "clip"`, the default since 2026-12-22). The sigmoid `bioslam` keeps
//!   saturates on Campus within the first segment (every image of G one saturated image,
//!   its gradient gone), so `gr`'s replay was one image; by the tuning rule
//!   (docs/tuning.md) on the development protocol the clipped output ties the sigmoid and
//!   the linear output in `seen` ACC and forgets least (docs/experiments/controls.md).
//! - **The scholar of the previous domain**: a frozen copy of every parameter, taken when a
//!   new domain begins. From domain t = 2 on, each step draws `replay_batch` samples
//!   x̂ = G_prev(ε) uniformly from its prior (no rewards, no memory zones).
//! - **Solver loss**: r · L_loc(real batch) + (1 − r) · (`w_pseudo` · L_loc(replay
//!   pseudo-tuples) + `w_distill` · ‖F(x̂) − F_prev(x̂)‖² (feature distillation, mean
//!   squared)), mixing ratio r = 1/t for domain t (Shin et al.'s importance of the new task;
//!   `new_share` fixes r instead, 1 taking the replay out of the solver). Pseudo-tuples: each replayed x̂
//!   with its augmented copy A(x̂) as positive and the other replays as negatives (their
//!   places are unknown).
//! - D is trained in the same step on the real rows and the replays (as "real") against
//!   G(ε) (as "fake"), detached; each loss's gradient only reaches its own side.
use crate::data::{DomainInfo, Frame, FrameShape, Segment};
use crate::error::{Error, Result};
use crate::gpl::train::{
    disc_mask, discriminator_grads, gaussian, keep_grads, make_batch, nonfinite_loss, pixel_spread, plan_epoch,
    saturated, share, Batch, SegmentState, TermMeans, TrainConfig,
};
use crate::gpl::Gpl;
use crate::gpl::{DecoderOutput, GplParams};
use crate::learner::{Descriptors, EpochStats, Learner, MemoryActivity, TrainCtx};
use crate::method::{BuildCtx, Method, MethodParams};
use crate::nn::checkpoint;
use crate::nn::graph::Tuple;
use crate::nn::layers::Linear;
use crate::nn::optim::{add_grads, Adam, AdamConfig};
use crate::nn::{Graph, Tensor, Var};
use crate::TUNED_LR_3E4;
use lifelong_core::gpl_docs;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// `gr`'s distillation weight chosen by the tuning procedure with the clipped decoder
/// (0.3 / 1 / 3 / 9 / 27 on the development protocol, 3 seeds): 9 ties with the best on
/// the `seen` ACC and forgets least of those that tie (docs/experiments/tuning.md; it was
/// 3, chosen likewise with the sigmoid decoder, until 2026-12-22).
pub const GR_W_DISTILL: f32 = 9.0;

/// Parameters of `gr`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GrParams {
    #[serde(flatten)]
    pub net: GplParams,
    pub noise_dim: usize,
    pub replay_batch: usize,
    pub w_distill: f32,
    pub w_image: f32,
    pub w_gan: f32,
    /// The L1 image reconstruction trains E too (false: G only, E(q) detached).
    pub image_to_encoder: bool,
    /// G's last layer.
    pub decoder_output: DecoderOutput,
    /// Weight of the replays' pseudo-tuple localization loss (0: distillation only).
    pub w_pseudo: f32,
    /// The current domain's share r of the solver loss from the second domain on
    /// (0: r = 1/t, Shin et al.'s importance of the new task; 1: the replay leaves the
    /// solver, the generator still learns).
    pub new_share: f32,
}

impl Default for GrParams {
    fn default() -> Self {
        GrParams {
            net: GplParams { lr: TUNED_LR_3E4, ..GplParams::default() },
            noise_dim: 32,
            replay_batch: 0,
            // Tuned (docs/experiments/tuning.md): of 0.3, 1, 3 and 9 at lr 3e-4.
            w_distill: GR_W_DISTILL,
            w_image: 1.0,
            w_gan: 1.0,
            image_to_encoder: false,
            // Chosen on the development protocol (docs/experiments/controls.md): of
            // sigmoid, linear and clip.
            decoder_output: DecoderOutput::Clip,
            w_pseudo: 1.0,
            new_share: 0.0,
        }
    }
}

impl MethodParams for GrParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!(
        ("noise_dim", "length of the generator's Gaussian noise ε"),
        (
            "replay_batch",
            "samples replayed per Adam step from the previous generator (0: batch / 2), each with an augmented copy"
        ),
        ("w_distill", "weight of the feature distillation ‖F(x̂) − F_prev(x̂)‖² on the replays"),
        ("w_image", "weight of the L1 image reconstruction ‖G(E(q)) − q‖₁ of the real rows"),
        ("w_gan", "weight of the GAN losses"),
        ("image_to_encoder", "the L1 image term trains E too (false: G only, E(q) detached)"),
        crate::gpl::params::DECODER_OUTPUT_DOC,
        ("w_pseudo", "weight of the replays' pseudo-tuple localization loss (0: distillation only)"),
        (
            "new_share",
            "the current domain's share r of the solver loss from the second domain on, in [0, 1] (0: r = 1/t; 1: no replay in the solver)"
        ),
    );

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()?;
        if self.noise_dim == 0 {
            return Err("noise_dim must be at least 1".into());
        }
        crate::method::unit_interval(&[("new_share", self.new_share)])?;
        crate::method::nonnegative(&[
            ("w_distill", self.w_distill),
            ("w_image", self.w_image),
            ("w_gan", self.w_gan),
            ("w_pseudo", self.w_pseudo),
        ])
    }
}

/// The current domain's share r of the solver loss in domain `t` (1-based): 1 without a
/// replay; `new_share`, or 1/t where it is 0.
fn mixing_ratio(new_share: f32, t: u32, replay: bool) -> f32 {
    match (replay, new_share) {
        (false, _) => 1.0,
        (true, s) if s > 0.0 => s,
        (true, _) => 1.0 / t.max(1) as f32,
    }
}

/// Names of the values of one step written to `losses.csv` (epoch means): the unweighted
/// terms of the loss (the localization loss of the real tuples and of the replays'
/// pseudo-tuples, the distillation ‖F(x̂) − F_prev(x̂)‖² per replay, the L1 image
/// reconstruction, the generator's and the discriminator's GAN losses), and two
/// diagnostics of what the generator draws: the pixel spread (mean over pixels of the
/// standard deviation across images, [`pixel_spread`]) of the replayed images and of the
/// real batch's (a collapsed previous generator replays images of spread near 0); and
/// three of the current generator's G(ε) of the step: their pixel spread, the share of the
/// prior head's units that are active (> 0 before its ReLU; 0 would mean every unit died
/// and G(ε) no longer depends on ε) and the share of their pixels that are saturated
/// (< 0.01 or > 0.99).
const TERMS: [&str; 11] = [
    "loc_real",
    "loc_replay",
    "distill",
    "image",
    "gan_generator",
    "discriminator",
    "replay_spread",
    "real_spread",
    "fake_spread",
    "prior_active",
    "fake_saturated",
];

/// Deep generative replay (see the module documentation).
pub struct GenerativeReplay {
    params: GrParams,
    shape: FrameShape,
    train: TrainConfig,
    net: Gpl,
    prior: Linear,
    adam: Adam,
    is_disc: Vec<bool>,
    seed: u64,
    state: SegmentState,
    /// The frozen scholar of the previous domain (parameters only).
    previous: Option<Gpl>,
    /// Domains begun so far (t), and the last one's name.
    domains: u32,
    last_domain: Option<String>,
}

impl Method for GenerativeReplay {
    type Params = GrParams;
    const NAME: &'static str = "gr";
    const SUMMARY: &'static str =
        "deep generative replay on the GPL network: GAN generator with a noise prior, uniform replay, distillation";

    /// the solver, a GAN and the replayed batches (the example reports' training time per cell
    /// relative to `finetune`'s, medians over seeds: City 2.7, Campus 7.0; the prior stays
    /// between them).
    fn cost_prior(_params: &Self::Params) -> crate::method::CostPrior {
        crate::method::CostPrior::times(3.5)
    }
    fn build(params: GrParams, ctx: &BuildCtx) -> Result<Self> {
        let err = |m: String| Error::Method { method: Self::NAME.into(), message: m };
        if !ctx.shape.height.is_multiple_of(16) {
            return Err(err(format!("gr needs frames whose side is a multiple of 16, got {}", ctx.shape)));
        }
        let (mut netcfg, train) = params.net.configs(true);
        netcfg.generative = true;
        netcfg.decoder_output = params.decoder_output;
        let mut net = Gpl::new(&netcfg, ctx.shape, ctx.seed).map_err(|e| err(e.to_string()))?;
        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed ^ 0x6772_5f70_7269_6f72);
        let side = ctx.shape.height / 16;
        let prior = Linear::new(&mut net.store, "prior", params.noise_dim, netcfg.channels[2] * side * side, &mut rng);
        let adam = Adam::new(AdamConfig { lr: train.lr, ..AdamConfig::default() }, &net.store);
        let is_disc = disc_mask(&net);
        Ok(GenerativeReplay {
            params,
            shape: ctx.shape,
            train,
            net,
            prior,
            adam,
            is_disc,
            seed: ctx.seed,
            state: SegmentState::default(),
            previous: None,
            domains: 0,
            last_domain: None,
        })
    }
}

impl GenerativeReplay {
    fn err(&self, call: &str, message: impl Into<String>) -> Error {
        Error::learner(Self::NAME, call, message.into())
    }

    fn replay_count(&self) -> usize {
        if self.params.replay_batch == 0 {
            (self.train.batch / 2).max(1)
        } else {
            self.params.replay_batch
        }
    }

    /// Images G(ε) of `net` (its prior head and decoder) for noise `eps` [n, noise_dim].
    fn generate(net: &Gpl, prior: &Linear, g: &mut Graph, eps: Var) -> Var {
        Self::generate_with_prior(net, prior, g, eps).1
    }

    /// The prior head's pre-activations and the images G(ε).
    fn generate_with_prior(net: &Gpl, prior: &Linear, g: &mut Graph, eps: Var) -> (Var, Var) {
        let n = g.value(eps).shape[0];
        let c = net.config.channels[2];
        let side = net.shape.height / 16;
        let pre = prior.forward(g, &net.store, eps);
        let h = g.relu(pre);
        let h = g.reshape(h, &[n, c, side, side]);
        let h = g.upsample2(h);
        let h = g.upsample2(h);
        (pre, net.decode(g, h).expect("gr builds G"))
    }

    fn noise(&self, n: usize, rng: &mut ChaCha8Rng) -> Tensor {
        Tensor::new(&[n, self.params.noise_dim], (0..n * self.params.noise_dim).map(|_| gaussian(rng)).collect())
    }

    /// Replays of the previous scholar: images and their augmented copies, interleaved, and
    /// the previous model's descriptors of the images (distillation targets).
    fn replays(&self, rng: &mut ChaCha8Rng) -> Option<(Vec<Vec<f32>>, Vec<f32>)> {
        let prev = self.previous.as_ref()?;
        let n = self.replay_count();
        let mut g = Graph::new(false);
        let eps = g.input(self.noise(n, rng));
        let x = Self::generate(prev, &self.prior, &mut g, eps);
        let targets = {
            let f = prev.describe(&mut g, x);
            g.value(f).data.clone()
        };
        let flen = self.shape.len();
        let values = g.value(x).data.clone();
        let mut rows = Vec::with_capacity(2 * n);
        for k in 0..n {
            let img = &values[k * flen..(k + 1) * flen];
            rows.push(img.to_vec());
            rows.push(self.train.augment.apply(img, self.shape, rng));
        }
        Some((rows, targets))
    }

    /// One Adam step; returns the total loss and the values of [`TERMS`].
    fn step(
        &mut self,
        real: Batch,
        replay: Option<(Vec<Vec<f32>>, Vec<f32>)>,
        rng: &mut ChaCha8Rng,
    ) -> (f32, [Option<f32>; TERMS.len()]) {
        let mut terms = [None; TERMS.len()];
        terms[7] = pixel_spread(&real.inputs.iter().map(|v| v.as_slice()).collect::<Vec<_>>());
        if let Some((rows, _)) = &replay {
            // The replayed images x̂ (even rows; odd rows are their augmented copies).
            terms[6] = pixel_spread(&rows.iter().step_by(2).map(|v| v.as_slice()).collect::<Vec<_>>());
        }
        let r = mixing_ratio(self.params.new_share, self.domains, replay.is_some());
        let (m, sq) = (self.train.margin, self.train.squared);
        let n_real = real.inputs.len();
        let mut inputs = real.inputs;
        let mut tuples = real.tuples;
        let n_rep = replay.as_ref().map_or(0, |(rows, _)| rows.len());
        // Pseudo-tuples of the replays: rows n_real + 2k (x̂) and + 2k + 1 (A(x̂)).
        let rep_tuples: Vec<Tuple> = (0..n_rep / 2)
            .map(|k| Tuple {
                anchor: n_real + 2 * k,
                positives: vec![n_real + 2 * k + 1],
                negatives: (0..n_rep).filter(|&j| j / 2 != k).map(|j| n_real + j).collect(),
            })
            .collect();
        let mut targets = None;
        if let Some((rows, tg)) = replay {
            inputs.extend(rows);
            targets = Some(tg);
        }
        let mut g = Graph::new(true);
        let refs: Vec<&[f32]> = inputs.iter().map(|v| v.as_slice()).collect();
        let x = self.net.input(&mut g, &refs);
        let z = self.net.encode(&mut g, x);
        let f = self.net.describe_code(&mut g, z);
        let per = g.triplet(f, &tuples, m, sq);
        let l_real = g.mean(per);
        terms[0] = Some(g.value(l_real).item());
        let mut total = g.scale(l_real, r);
        if let Some(tg) = targets {
            tuples = rep_tuples;
            let per = g.triplet(f, &tuples, m, sq);
            let l_rep = g.mean(per);
            let anchors: Vec<usize> = (0..n_rep / 2).map(|k| n_real + 2 * k).collect();
            let fa = g.gather(f, &anchors);
            let dim = self.net.descriptor_dim();
            let tgt = g.input(Tensor::new(&[anchors.len(), dim], tg));
            let l_dist = g.mse(fa, tgt);
            terms[1] = Some(g.value(l_rep).item());
            // Per replay (the mean over its descriptor's entries times their number).
            terms[2] = Some(g.value(l_dist).item() * dim as f32);
            let l_dist = g.scale(l_dist, self.params.w_distill * dim as f32);
            let l_rep = g.scale(l_rep, self.params.w_pseudo);
            let rep = g.add(l_rep, l_dist);
            let rep = g.scale(rep, 1.0 - r);
            total = g.add(total, rep);
        }
        // Generator: L1 reconstruction of the real rows and the GAN loss of G(ε).
        let real_rows: Vec<usize> = (0..n_real).collect();
        let (mut z_real, x_real) = (g.gather(z, &real_rows), g.gather(x, &real_rows));
        if !self.params.image_to_encoder {
            z_real = g.detach(z_real);
        }
        let q = self.net.decode(&mut g, z_real).expect("gr builds G");
        let l_img = g.l1(q, x_real);
        terms[3] = Some(g.value(l_img).item());
        let l_img = g.scale(l_img, self.params.w_image);
        total = g.add(total, l_img);
        let eps = g.input(self.noise(n_real / 2 + 1, rng));
        let (pre, fake) = Self::generate_with_prior(&self.net, &self.prior, &mut g, eps);
        {
            let (pre, fake) = (&g.value(pre).data, &g.value(fake).data);
            terms[8] = pixel_spread(&fake.chunks(self.shape.len()).collect::<Vec<_>>());
            terms[9] = Some(share(pre, |v| v > 0.0));
            terms[10] = Some(share(fake, saturated));
        }
        let df = self.net.discriminate(&mut g, fake).expect("gr builds D");
        let l_gen = g.bce_with_logits(df, 1.0);
        terms[4] = Some(g.value(l_gen).item());
        let l_gen = g.scale(l_gen, self.params.w_gan);
        total = g.add(total, l_gen);
        let loss = g.value(total).item();
        if !loss.is_finite() {
            return (loss, terms);
        }
        let mut grads = g.backward(total, self.net.store.len());
        keep_grads(&mut grads, &self.is_disc, false);
        // D: the current frames and the replays are "real", G(ε) is "fake".
        let (real_t, fake_t) = (g.value(x).clone(), g.value(fake).clone());
        drop(g);
        if let Some((dg, l_disc)) =
            discriminator_grads(&self.net, &self.is_disc, real_t, fake_t, self.params.w_gan).expect("gr builds D")
        {
            add_grads(&mut grads, &dg, 1.0);
            terms[5] = Some(l_disc);
        }
        self.adam.step(&mut self.net.store, &grads);
        (loss, terms)
    }
}

impl Learner for GenerativeReplay {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn descriptor_dim(&self) -> usize {
        self.net.descriptor_dim()
    }

    fn begin_domain(&mut self, domain: &DomainInfo) -> Result<()> {
        if self.last_domain.as_deref() != Some(domain.name.as_str()) {
            if self.last_domain.is_some() {
                self.previous = Some(self.net.clone());
            }
            self.domains += 1;
            self.last_domain = Some(domain.name.clone());
        }
        Ok(())
    }

    fn train_epoch(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
        super::check_shapes(Self::NAME, "train_epoch", self.shape, &segment.frames)?;
        if segment.frames.is_empty() {
            return Ok(EpochStats::default());
        }
        self.state.prepare(&mut self.net, &self.train, self.seed, segment, ctx);
        let frames: Vec<&Frame> = segment.frames.iter().collect();
        let plan = plan_epoch(self.state.lists(), self.train.batch, &mut ctx.rng);
        let (steps, mut total, mut done) = (plan.len(), 0.0f64, 0usize);
        let mut terms = TermMeans::new(&TERMS);
        for rows in plan {
            let b = make_batch(&frames, &rows, &self.train, ctx.positive_radius_m, ctx.negative_radius_m, &mut ctx.rng);
            let replay = ctx.time("replay", |c| self.replays(&mut c.rng));
            done += rows.len() + replay.as_ref().map_or(0, |r| r.0.len());
            let (loss, step_terms) = ctx.time("optimization", |c| self.step(b, replay, &mut c.rng));
            if !loss.is_finite() {
                return Err(nonfinite_loss(Self::NAME, loss, segment, ctx));
            }
            total += loss as f64;
            terms.add(&step_terms);
        }
        Ok(EpochStats {
            loss: Some(if steps > 0 { total / steps as f64 } else { 0.0 }),
            samples: done,
            terms: terms.means(),
        })
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        super::check_shapes(Self::NAME, "describe", self.shape, frames)?;
        let refs: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
        Descriptors::from_vec(frames.len(), self.net.descriptor_dim(), self.net.descriptors(&refs))
    }

    fn memory(&self) -> Option<MemoryActivity> {
        // What GR keeps of the past: the frozen previous scholar (generator included).
        let bytes = self.previous.as_ref().map_or(0, |p| 4 * p.store.numel());
        Some(MemoryActivity { store_bytes: bytes as u64, ..MemoryActivity::default() })
    }

    fn parameter_count(&self) -> usize {
        // The frozen previous scholar is a second copy of the same parameters.
        self.net.store.numel() * if self.previous.is_some() { 2 } else { 1 }
    }

    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let mut meta = vec![
            ("method", Self::NAME.to_string()),
            ("initialized", self.state.initialized.to_string()),
            ("domains", self.domains.to_string()),
        ];
        if let Some(d) = &self.last_domain {
            meta.push(("last_domain", d.clone()));
        }
        let extra: Vec<checkpoint::Extra> = self
            .previous
            .iter()
            .flat_map(|p| p.store.iter().map(|(name, t)| checkpoint::Extra::tensor(format!("previous.{name}"), t)))
            .collect();
        Ok(Some(checkpoint::save(&self.net.store, Some(&self.adam), &meta, &extra)?))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let loaded = checkpoint::load(bytes, &mut self.net.store, Some(&mut self.adam))
            .map_err(|e| self.err("load_state", e.to_string()))?;
        if loaded.meta.get("method").map(String::as_str) != Some(Self::NAME) {
            return Err(self.err("load_state", format!("checkpoint is of method {:?}", loaded.meta.get("method"))));
        }
        let domains = loaded.meta.get("domains").and_then(|d| d.parse().ok());
        let domains = domains.ok_or_else(|| self.err("load_state", "no domain count"))?;
        let previous = if loaded.extra.keys().any(|k| k.starts_with("previous.")) {
            let mut p = self.net.clone();
            for id in p.store.ids().collect::<Vec<_>>() {
                let name = format!("previous.{}", p.store.name(id));
                let t = loaded.extra.get(&name).ok_or_else(|| self.err("load_state", format!("no `{name}`")))?;
                if t.shape != p.store.value(id).shape {
                    return Err(self.err("load_state", format!("`{name}` has shape {:?}", t.shape)));
                }
                *p.store.value_mut(id) = t.clone();
            }
            Some(p)
        } else {
            None
        };
        self.previous = previous;
        self.domains = domains;
        self.state = SegmentState {
            initialized: loaded.meta.get("initialized").map(String::as_str) == Some("true"),
            current: None,
        };
        self.last_domain = loaded.meta.get("last_domain").cloned();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixing_ratio_is_one_over_t_unless_set() {
        assert_eq!(mixing_ratio(0.0, 1, false), 1.0);
        assert_eq!(mixing_ratio(0.0, 2, true), 0.5);
        assert!((mixing_ratio(0.0, 3, true) - 1.0 / 3.0).abs() < 1e-7);
        assert_eq!(mixing_ratio(0.8, 3, true), 0.8);
        assert_eq!(mixing_ratio(1.0, 2, true), 1.0);
        // Without a replay the current domain is the whole loss, whatever new_share says.
        assert_eq!(mixing_ratio(0.3, 2, false), 1.0);
    }

    #[test]
    fn check_rejects_a_share_outside_the_unit_interval_and_negative_weights() {
        let ok = GrParams::default();
        assert!(ok.check().is_ok());
        for bad in [-0.1, 1.5, f32::NAN] {
            let e = GrParams { new_share: bad, ..ok.clone() }.check().unwrap_err();
            assert!(e.contains("new_share"), "{e}");
        }
        let e = GrParams { w_pseudo: -1.0, ..ok.clone() }.check().unwrap_err();
        assert!(e.contains("w_pseudo"), "{e}");
    }
}
