//! The GPL network of the paper (§IV): encoder E, spherical convolution, NetVLAD V, the
//! descriptor F = V ∘ (f ⋆ E), and the generative pair G (decoder) and D (discriminator).
//! Shared by every learned method (`netvlad`, `finetune`, `joint`, BioSLAM, SI, GR, EWC).
//!
//! Choices the paper leaves open (docs/methods.md gives the rest):
//! - E: 3×3 convolutions 3→16 (stride 1) → 32 (stride 2) → 64 (stride 2), ReLU after
//!   each; circular padding along the width, zero padding along the height by default.
//! - Spherical convolution 64→64 channels on the 16×16 map (bandwidth 8), W_l initialized
//!   near the identity, ReLU after synthesis.
//! - NetVLAD on L2-normalized local features, K = 16 clusters, α = 10 for the
//!   assignment initialized from the centroids.
//! - G mirrors E with nearest upsampling ×2 + 3×3 convolution (no checkerboard artefacts of
//!   transposed convolutions): 64→32→16→C, ReLU, sigmoid output. D: three stride-2 3×3
//!   convolutions C→16→32→64 with LeakyReLU(0.2), global mean, linear → one logit.
pub mod params;
pub mod train;

pub use params::GplParams;

use crate::data::FrameShape;
use crate::error::{Error, Result};
use crate::nn::layers::{batch_tensor, Conv, Linear, NetVlad, SphericalConv};
use crate::nn::{Graph, PadMode, ParamStore, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How padding along the height is done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeightPad {
    Zero,
    Replicate,
}

impl From<HeightPad> for PadMode {
    fn from(h: HeightPad) -> Self {
        match h {
            HeightPad::Zero => PadMode::Zero,
            HeightPad::Replicate => PadMode::Replicate,
        }
    }
}

/// The last layer of the decoder G.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DecoderOutput {
    /// A sigmoid of the last convolution: images in (0, 1), whose gradient vanishes where
    /// a pixel saturates (on Campus, whose frames are 62 % saturated pixels, every
    /// decoding saturates within five epochs of the L1 reconstruction).
    Sigmoid,
    /// The last convolution itself (no squashing): the L1 reconstruction's gradient never
    /// vanishes, but nothing bounds the images (decodings of old codes leave [0, 1]).
    Linear,
    /// The last convolution clipped to [0, 1] in the forward pass, with the identity as
    /// its gradient (straight-through): images in [0, 1] like the sigmoid's, a gradient
    /// that does not vanish like the linear output's.
    Clip,
}

/// Architecture of the GPL network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GplConfig {
    /// Channels of the three encoder convolutions.
    pub channels: [usize; 3],
    /// Use the spherical convolution between E and NetVLAD (false: the `netvlad` baseline).
    pub spherical: bool,
    /// NetVLAD clusters K.
    pub clusters: usize,
    /// NetVLAD assignment sharpness α at initialization.
    pub alpha: f32,
    /// Padding along the height in E, G and D.
    pub height_pad: HeightPad,
    /// Build the decoder G and discriminator D (replay methods).
    pub generative: bool,
    /// Extra 3×3 stride-1 convolutions channels[2] → channels[2] (ReLU) appended to E:
    /// each widens the receptive field of a local feature by 8 pixels of the frame (E's
    /// own is 9 × 9). 0 = the paper's E.
    pub context_convs: usize,
    /// ReLU after E's last convolution (false: NetVLAD aggregates the signed, pre-ReLU
    /// features, as the NetVLAD paper crops VGG at conv5 before its ReLU).
    pub output_relu: bool,
    /// The decoder's last layer.
    pub decoder_output: DecoderOutput,
    /// Start G's output at the data (see [`Gpl::init_decoder_output`]), with the NetVLAD
    /// centroids on the first segment (false: the last bias starts at 0, a sigmoid's
    /// output at 0.5).
    pub decoder_mean_init: bool,
}

impl Default for GplConfig {
    fn default() -> Self {
        GplConfig {
            channels: [16, 32, 64],
            spherical: true,
            clusters: 16,
            alpha: 10.0,
            height_pad: HeightPad::Zero,
            generative: false,
            context_convs: 0,
            output_relu: true,
            decoder_output: DecoderOutput::Sigmoid,
            decoder_mean_init: false,
        }
    }
}

impl GplConfig {
    /// A message for an invalid architecture.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.channels.contains(&0) || self.clusters == 0 {
            return Err("channels and clusters must be ≥ 1".into());
        }
        if !(self.alpha > 0.0 && self.alpha.is_finite()) {
            return Err("alpha must be positive".into());
        }
        Ok(())
    }
}

/// Decoder G: memory code z → frame.
#[derive(Debug, Clone)]
pub struct Decoder {
    pub convs: [Conv; 3],
}

/// Discriminator D: frame → logit (real vs generated).
#[derive(Debug, Clone)]
pub struct Discriminator {
    pub convs: [Conv; 3],
    pub head: Linear,
}

/// The GPL network and its parameters.
#[derive(Debug, Clone)]
pub struct Gpl {
    pub config: GplConfig,
    pub shape: FrameShape,
    pub store: ParamStore,
    /// E's convolutions: the three of the paper, then `context_convs` more.
    pub encoder: Vec<Conv>,
    pub spherical: Option<SphericalConv>,
    pub vlad: NetVlad,
    pub decoder: Option<Decoder>,
    pub discriminator: Option<Discriminator>,
}

/// Frames described per inference batch.
pub const DESCRIBE_BATCH: usize = 64;

impl Gpl {
    /// A freshly initialized network for frames of `shape` (square, side divisible by 4).
    pub fn new(config: &GplConfig, shape: FrameShape, seed: u64) -> Result<Self> {
        config.check().map_err(Error::Invalid)?;
        if shape.height != shape.width || !shape.width.is_multiple_of(4) || shape.width < 8 {
            return Err(Error::Invalid(format!(
                "the GPL network needs square frames with a side divisible by 4 (spherical grid), got {shape}"
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0067_706c_5f6e_6574);
        let mut store = ParamStore::new();
        let hp: PadMode = config.height_pad.into();
        let [c1, c2, c3] = config.channels;
        let mut encoder = vec![
            Conv::new(&mut store, "enc.conv1", shape.channels, c1, 3, 1, hp, &mut rng),
            Conv::new(&mut store, "enc.conv2", c1, c2, 3, 2, hp, &mut rng),
            Conv::new(&mut store, "enc.conv3", c2, c3, 3, 2, hp, &mut rng),
        ];
        for i in 0..config.context_convs {
            encoder.push(Conv::new(&mut store, &format!("enc.context{}", i + 1), c3, c3, 3, 1, hp, &mut rng));
        }
        let spherical =
            config.spherical.then(|| SphericalConv::new(&mut store, "sph", shape.width / 8, c3, c3, &mut rng));
        let vlad = NetVlad::new(&mut store, "vlad", config.clusters, c3, config.alpha, &mut rng);
        let (decoder, discriminator) = if config.generative {
            let dec = Decoder {
                convs: [
                    Conv::new(&mut store, "dec.conv1", c3, c2, 3, 1, hp, &mut rng),
                    Conv::new(&mut store, "dec.conv2", c2, c1, 3, 1, hp, &mut rng),
                    Conv::new(&mut store, "dec.conv3", c1, shape.channels, 3, 1, hp, &mut rng),
                ],
            };
            let disc = Discriminator {
                convs: [
                    Conv::new(&mut store, "disc.conv1", shape.channels, 16, 3, 2, hp, &mut rng),
                    Conv::new(&mut store, "disc.conv2", 16, 32, 3, 2, hp, &mut rng),
                    Conv::new(&mut store, "disc.conv3", 32, 64, 3, 2, hp, &mut rng),
                ],
                head: Linear::new(&mut store, "disc.head", 64, 1, &mut rng),
            };
            (Some(dec), Some(disc))
        } else {
            (None, None)
        };
        Ok(Gpl { config: config.clone(), shape, store, encoder, spherical, vlad, decoder, discriminator })
    }

    /// Length of the descriptor F.
    pub fn descriptor_dim(&self) -> usize {
        self.config.clusters * self.config.channels[2]
    }

    /// Memory code z = E(x): [N, 64, H/4, W/4].
    pub fn encode(&self, g: &mut Graph, x: Var) -> Var {
        let mut h = x;
        let last = self.encoder.len() - 1;
        for (i, c) in self.encoder.iter().enumerate() {
            h = c.forward_act(g, &self.store, h, i < last || self.config.output_relu);
        }
        h
    }

    /// The map NetVLAD aggregates: the spherical convolution of z (or z itself).
    pub fn features(&self, g: &mut Graph, z: Var) -> Var {
        match &self.spherical {
            Some(s) => s.forward(g, &self.store, z),
            None => z,
        }
    }

    /// Descriptor F of a memory code: [N, K·64], L2-normalized rows.
    pub fn describe_code(&self, g: &mut Graph, z: Var) -> Var {
        let f = self.features(g, z);
        self.vlad.forward(g, &self.store, f)
    }

    /// Descriptor F of frames x [N,C,H,W].
    pub fn describe(&self, g: &mut Graph, x: Var) -> Var {
        let z = self.encode(g, x);
        self.describe_code(g, z)
    }

    /// Decoded frames G(z) ∈ [0,1]: [N, C, H, W] (`linear`: unbounded).
    pub fn decode(&self, g: &mut Graph, z: Var) -> Result<Var> {
        let [_, _, h] = self.decoder_layers(g, z)?;
        Ok(match self.config.decoder_output {
            DecoderOutput::Sigmoid => g.sigmoid(h),
            DecoderOutput::Linear => h,
            DecoderOutput::Clip => {
                // h + (clip(h) − h) with the difference a constant of the graph: the value
                // is clip(h), the gradient reaches h unchanged.
                let t = g.value(h);
                let delta = Tensor::new(&t.shape, t.data.iter().map(|v| v.clamp(0.0, 1.0) - v).collect());
                let d = g.input(delta);
                g.add(h, d)
            }
        })
    }

    /// G's layers before its output: the two hidden ReLU maps (before their upsampling)
    /// and the last convolution's values, [N, C, H, W], which the output layer squashes.
    pub fn decoder_layers(&self, g: &mut Graph, z: Var) -> Result<[Var; 3]> {
        let dec = self.decoder.as_ref().ok_or_else(|| Error::Invalid("network built without decoder".into()))?;
        // The mirror of E: each convolution at the resolution of the encoder's matching
        // one, then ×2 upsampling (convolving after upsampling would cost 3.6× more).
        let mut layers = [z; 3];
        let mut h = z;
        for (i, c) in dec.convs.iter().enumerate() {
            h = c.forward_act(g, &self.store, h, i < 2);
            layers[i] = h;
            if i < 2 {
                h = g.upsample2(h);
            }
        }
        Ok(layers)
    }

    /// Discriminator logits D(x): [N, 1].
    pub fn discriminate(&self, g: &mut Graph, x: Var) -> Result<Var> {
        let d =
            self.discriminator.as_ref().ok_or_else(|| Error::Invalid("network built without discriminator".into()))?;
        let mut h = x;
        for c in &d.convs {
            h = c.forward(g, &self.store, h);
            h = g.leaky_relu(h, 0.2);
        }
        let m = g.mean_spatial(h);
        Ok(d.head.forward(g, &self.store, m))
    }

    /// L1 image reconstruction ‖G(E(q)) − q‖₁ (mean over values) of frames x.
    pub fn reconstruction_loss(&self, g: &mut Graph, x: Var) -> Result<Var> {
        let z = self.encode(g, x);
        let q = self.decode(g, z)?;
        Ok(g.l1(q, x))
    }

    /// Latent consistency L_rec = ‖E(G(z')) − z'‖ (mean squared) of memory codes z'.
    pub fn latent_loss(&self, g: &mut Graph, z: Var) -> Result<Var> {
        let q = self.decode(g, z)?;
        let z2 = self.encode(g, q);
        Ok(g.mse(z2, z))
    }

    /// Non-saturating GAN losses (Goodfellow et al. 2014) of real frames and generated
    /// ones: (generator loss −log D(G(z)), discriminator loss −log D(q) − log(1 − D(G(z)))).
    /// The discriminator loss must only update D: pass generated frames built on a graph
    /// where they are inputs (detached), or apply its gradient to D's parameters only.
    pub fn gan_losses(&self, g: &mut Graph, real: Var, fake: Var) -> Result<(Var, Var)> {
        let df = self.discriminate(g, fake)?;
        let gen = g.bce_with_logits(df, 1.0);
        let dr = self.discriminate(g, real)?;
        let d_real = g.bce_with_logits(dr, 1.0);
        let d_fake = g.bce_with_logits(df, 0.0);
        let disc = g.add(d_real, d_fake);
        Ok((gen, disc))
    }

    /// A batch of frames as an input node.
    pub fn input(&self, g: &mut Graph, frames: &[&[f32]]) -> Var {
        let s = self.shape;
        g.input(batch_tensor(frames, s.channels, s.height, s.width))
    }

    /// `f` of frames on inference graphs, batches of [`DESCRIBE_BATCH`], concatenated.
    fn infer(&self, frames: &[&[f32]], f: impl Fn(&Self, &mut Graph, Var) -> Var) -> Vec<f32> {
        let mut out = Vec::new();
        for chunk in frames.chunks(DESCRIBE_BATCH) {
            let mut g = Graph::new(false);
            let x = self.input(&mut g, chunk);
            let y = f(self, &mut g, x);
            out.extend_from_slice(&g.value(y).data);
        }
        out
    }

    /// Descriptors of frames (inference), row-major.
    pub fn descriptors(&self, frames: &[&[f32]]) -> Vec<f32> {
        self.infer(frames, |n, g, x| n.describe(g, x))
    }

    /// Shape [C, h, w] of one memory code z = E(x).
    pub fn code_shape(&self) -> [usize; 3] {
        [self.config.channels[2], self.shape.height.div_ceil(4), self.shape.width.div_ceil(4)]
    }

    /// Descriptors F of memory codes (inference; `codes` row-major, one code per row): what
    /// [`Gpl::descriptors`] gives for the frames the codes were encoded from.
    pub fn descriptors_of_codes(&self, codes: &[f32]) -> Vec<f32> {
        let [c, h, w] = self.code_shape();
        let per = c * h * w;
        let mut out = Vec::with_capacity(codes.len() / per.max(1) * self.descriptor_dim());
        for chunk in codes.chunks(DESCRIBE_BATCH * per) {
            let mut g = Graph::new(false);
            let z = g.input(crate::nn::Tensor::new(&[chunk.len() / per, c, h, w], chunk.to_vec()));
            let y = self.describe_code(&mut g, z);
            out.extend_from_slice(&g.value(y).data);
        }
        out
    }

    /// Memory codes z of frames (inference), row-major [N, 64·H/4·W/4].
    pub fn codes(&self, frames: &[&[f32]]) -> Vec<f32> {
        self.infer(frames, |n, g, x| n.encode(g, x))
    }

    /// Initializes the NetVLAD centroids by k-means on the normalized local features of
    /// `frames` (at most `max_features` of them, sampled evenly).
    pub fn init_centroids(&mut self, frames: &[&[f32]], max_features: usize, seed: u64) {
        let d = self.config.channels[2];
        let feats = self.infer(frames, |n, g, x| {
            let z = n.encode(g, x);
            let f = n.features(g, z);
            n.vlad.local_features(g, f)
        });
        let n = feats.len() / d;
        let step = n.div_ceil(max_features.max(1)).max(1);
        let sample: Vec<f32> = feats.chunks(d).step_by(step).flatten().copied().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6b6d_6561_6e73);
        let km = crate::nn::kmeans::kmeans(&sample, d, self.config.clusters, 30, &mut rng);
        let cents = km.centroids_padded_to(self.config.clusters);
        self.vlad.set_centroids(&mut self.store, &cents);
    }

    /// Sets the bias of G's last convolution so that, per channel, its output starts at
    /// the channel's mean pixel m over `frames` (clamped to [0.01, 0.99]): logit(m) for
    /// the sigmoid, m for the other last layers. A sigmoid started at 0.5 on frames whose
    /// pixels are mostly near 0 (a range image's sky, a night panorama) is pushed down by
    /// every pixel at once; Adam's steps, the same size however small the gradient, carry
    /// it into saturation, where the L1 gradient vanishes and G outputs one black image
    /// for good. No-op without a decoder or frames.
    pub fn init_decoder_output(&mut self, frames: &[&[f32]]) {
        let Some(dec) = self.decoder.as_ref() else { return };
        let (c, plane) = (self.shape.channels, self.shape.height * self.shape.width);
        if frames.is_empty() || plane == 0 {
            return;
        }
        let id = dec.convs[2].b;
        let output = self.config.decoder_output;
        let bias = self.store.value_mut(id);
        for (ch, b) in bias.data.iter_mut().enumerate().take(c) {
            let sum: f64 = frames.iter().flat_map(|f| &f[ch * plane..(ch + 1) * plane]).map(|&v| v as f64).sum();
            let m = (sum / (frames.len() * plane) as f64).clamp(0.01, 0.99);
            *b = match output {
                DecoderOutput::Sigmoid => (m / (1.0 - m)).ln() as f32,
                DecoderOutput::Linear | DecoderOutput::Clip => m as f32,
            };
        }
    }
}
