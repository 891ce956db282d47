//! The parameters every method on the GPL network shares ([`GplParams`], flattened into
//! each method's own struct) and their documentation ([`gpl_docs!`]): the baselines
//! `finetune`, `joint`, `netvlad`, `regionvlad`, `si`, `ewc`, `gr` and BioSLAM all train
//! this network with these settings.
use super::train::{Augment, Mining, TrainConfig};
use super::{GplConfig, HeightPad};
use crate::method::MethodParams;
use serde::{Deserialize, Serialize};

/// Parameters of the learned baselines (`netvlad`, `finetune`, `joint`), shared (flattened)
/// by every method on the GPL network. Unknown keys are refused by the registry against
/// [`gpl_docs!`]'s names (serde's `deny_unknown_fields` cannot be combined with `flatten`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GplParams {
    pub channels: [usize; 3],
    pub clusters: usize,
    pub alpha: f32,
    pub height_pad: HeightPad,
    pub batch: usize,
    pub margin: f32,
    pub squared_distances: bool,
    pub mining: Mining,
    pub lr: f32,
    pub kmeans_features: usize,
    pub augment_yaw: bool,
    pub jitter_rows: usize,
    pub noise: f32,
    pub context_convs: usize,
    pub output_relu: bool,
    pub recluster: bool,
}

impl Default for GplParams {
    fn default() -> Self {
        let (n, t) = (GplConfig::default(), TrainConfig::default());
        GplParams {
            channels: n.channels,
            clusters: n.clusters,
            alpha: n.alpha,
            height_pad: n.height_pad,
            batch: t.batch,
            margin: t.margin,
            squared_distances: t.squared,
            mining: t.mining,
            lr: t.lr,
            kmeans_features: t.kmeans_features,
            augment_yaw: t.augment.yaw,
            jitter_rows: t.augment.jitter_rows,
            noise: t.augment.noise,
            context_convs: n.context_convs,
            output_relu: n.output_relu,
            recluster: false,
        }
    }
}

impl GplParams {
    /// The network and training configurations these parameters describe.
    pub fn configs(&self, spherical: bool) -> (GplConfig, TrainConfig) {
        let net = GplConfig {
            channels: self.channels,
            spherical,
            clusters: self.clusters,
            alpha: self.alpha,
            height_pad: self.height_pad,
            generative: false,
            context_convs: self.context_convs,
            output_relu: self.output_relu,
            ..GplConfig::default()
        };
        let train = TrainConfig {
            batch: self.batch,
            margin: self.margin,
            squared: self.squared_distances,
            mining: self.mining,
            lr: self.lr,
            kmeans_features: self.kmeans_features,
            augment: Augment { yaw: self.augment_yaw, jitter_rows: self.jitter_rows, noise: self.noise },
        };
        (net, train)
    }
}

/// The documentation of `decoder_output`, the decoder's last layer, of the methods that
/// build G (`bioslam`, `gr`).
pub const DECODER_OUTPUT_DOC: (&str, &str) = (
    "decoder_output",
    "G's last layer: `sigmoid` (images in (0, 1); its gradient vanishes where a pixel saturates), `linear` (no squashing, unbounded) or `clip` (clipped to [0, 1], straight-through gradient)",
);

/// The documentation of [`GplParams`]' fields, followed by those of a method's own
/// (`gpl_docs!(("gamma", "..."), ...)`): the `DOCS` of every method on the GPL network.
#[macro_export]
macro_rules! gpl_docs {
    ($($extra:expr),* $(,)?) => {
        &[
        ("channels", "channels of the three 3×3 encoder convolutions (strides 1, 2, 2)"),
        ("clusters", "NetVLAD clusters K (descriptor length K × channels[2])"),
        ("alpha", "NetVLAD assignment sharpness at initialization from the k-means centroids"),
        ("height_pad", "padding along the height: `zero` or `replicate` (the width is always circular)"),
        ("batch", "frames per Adam step: batch/2 anchors, each with one positive"),
        ("margin", "margin α of the triplet loss L_loc"),
        ("mining", "negatives of L_loc: `all` (hinge averaged over every negative) or `hardest` (the paper's hardest pair; collapses here, see gpl::train)"),
        ("squared_distances", "L_loc on squared L2 distances (the paper's equation) instead of L2 distances"),
        ("lr", "Adam learning rate"),
        ("kmeans_features", "local features sampled for the k-means initialization of the centroids"),
        ("augment_yaw", "A(q): random circular column shift (yaw) of each training positive"),
        ("jitter_rows", "A(q): vertical jitter of up to this many rows"),
        ("noise", "A(q): standard deviation of additive Gaussian noise"),
        ("context_convs", "extra 3×3 stride-1 convolutions at the end of E (each widens a local feature's receptive field by 8 px; 0 = the paper's E)"),
        ("recluster", "at each new domain's first segment, re-initialize the NetVLAD centroids (and assignment) by k-means on its features (false: once, on the first segment)"),
        ("output_relu", "ReLU after E's last convolution (false: NetVLAD pools the signed pre-ReLU features, as NetVLAD crops VGG before conv5's ReLU)"),
            $($extra),*
        ]
    };
}
pub use crate::gpl_docs;

impl MethodParams for GplParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!();

    fn check(&self) -> std::result::Result<(), String> {
        let (n, t) = self.configs(true);
        n.check()?;
        t.check()
    }
}
