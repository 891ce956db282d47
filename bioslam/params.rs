//! The parameters of the `bioslam` learner (`bench methods` lists them with their docs and
//! defaults): the shared GPL network's, the memory sizes (K, N_max, K_max, M_d), γ and λ,
//! the rewards, the loss weights and learning rates, and the readings of the paper's
//! steps it leaves open (see the learner's documentation).
use super::memory::{DecayCount, MemoryConfig};
use lifelong_core::gpl::{DecoderOutput, GplParams};
use lifelong_core::gpl_docs;
use lifelong_core::method::MethodParams;
use serde::{Deserialize, Serialize};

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

/// When the rewards of the traces in the static memory are evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardUpdate {
    /// At every segment end, every stored trace's R_ex and R_in are evaluated again with
    /// the current networks, through its decoding (see `rewards::of_traces`): a trajectory
    /// the network forgets gets a higher reward and more of the dynamic memory.
    SegmentEnd,
    /// Once, when the trace is made (the earlier behaviour: rewards frozen).
    Once,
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
    pub reward_update: RewardUpdate,
    pub clustering: bool,
    pub replay: bool,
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
    pub decoder_output: DecoderOutput,
    pub decoder_mean_init: bool,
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
            dynamic: 128,
            gamma: 0.9,
            decay_count: DecayCount::Revisit,
            lambda: 0.01,
            balance_lambda: false,
            rewards: Rewards::Both,
            reward_update: RewardUpdate::SegmentEnd,
            clustering: true,
            replay: true,
            loc_tuples: LocTuples::Separate,
            w_replay: 1.0,
            w_image: 1.0,
            image_to_encoder: false,
            w_latent: 1.0,
            w_gan: 1.0,
            gan_fakes: GanFakes::Replay,
            lr_generator: 0.0,
            lr_discriminator: 0.0,
            decoder_output: DecoderOutput::Sigmoid,
            decoder_mean_init: false,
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
        ("reward_update", "when stored traces' rewards are evaluated: `segment-end` (every trace of the static memory again at every segment end, through its decoding with the current networks) or `once` (when the trace is made: frozen)"),
        ("replay", "train on the replayed traces (false: the memory is built, rewarded, drawn from and consolidated as usual, but no replayed term enters the loss: the `no-replay` control)"),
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
        lifelong_core::gpl::params::DECODER_OUTPUT_DOC,
        ("decoder_mean_init", "start G's output at the first segment's mean pixel per channel (its last bias set to the logit of that mean, with the NetVLAD centroids); false: the bias starts at 0 (the sigmoid at 0.5), from which G's output saturates at 0 on frames that are mostly dark, every decoding one black image (docs/experiments/bioslam-deviations.md)"),
    );

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()?;
        if self.memory_clusters == 0 || self.per_cluster == 0 || self.max_clusters == 0 {
            return Err("memory_clusters, per_cluster and max_clusters must be at least 1".into());
        }
        lifelong_core::method::unit_interval(&[("gamma", self.gamma)])?;
        lifelong_core::method::nonnegative(&[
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
