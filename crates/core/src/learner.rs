//! The `Learner` trait: the one door through which every method enters the harness.
//!
//! A learner is trained segment by segment and describes frames; the harness does
//! retrieval and scoring. Inputs are plain data ([`Segment`], [`Frame`]), the trait is
//! object-safe, and state can be saved as bytes: a method can live behind a process
//! boundary and a run can be resumed.
//!
//! A complete new method in one file, registered next to the built-in ones, is the
//! example of the harness's `prelude` (`lifelong_bench::prelude`).
use crate::data::{DomainInfo, Frame, FrameShape, Segment};
use crate::error::{Error, Result};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The contract between the harness and a place-recognition method.
///
/// Call order, enforced by the runner: for each domain of the stream `begin_domain`; for
/// each of its segments `epochs_per_segment` × `train_epoch`, then `end_segment`;
/// `describe` at any time (it must not change the learner). A learner only ever receives
/// the current segment: whatever it keeps of earlier ones it keeps in its own memory,
/// reported by [`Learner::memory`].
pub trait Learner: Send + Sync {
    /// Name of the method (its registry name).
    fn name(&self) -> &str;

    /// Length of a descriptor row.
    fn descriptor_dim(&self) -> usize;

    /// How descriptors are compared at retrieval time.
    fn similarity(&self) -> Similarity {
        Similarity::InnerProduct
    }

    /// Score of a reference descriptor for a query descriptor (higher = more similar).
    /// Only called when [`Learner::similarity`] is [`Similarity::Pairwise`] or
    /// [`Similarity::Rerank`]. A frame must score at least as high against itself as
    /// against any other frame (checked by the conformance suite).
    fn score_pair(&self, query: &[f32], reference: &[f32]) -> f32 {
        query.iter().zip(reference).map(|(a, b)| a * b).sum()
    }

    /// A version of what [`Learner::describe`] returns: the harness re-evaluates a set only
    /// when it changed since the set's last evaluation. `None` (the default): unknown, every
    /// evaluation describes and ranks again. Training-free methods return `Some(0)`; a
    /// method whose output changes must return a different value after every change.
    fn revision(&self) -> Option<u64> {
        None
    }

    /// A new domain of the stream starts.
    fn begin_domain(&mut self, _domain: &DomainInfo) -> Result<()> {
        Ok(())
    }

    /// One epoch of training on the current segment.
    fn train_epoch(&mut self, _segment: &Segment, _ctx: &mut TrainCtx) -> Result<EpochStats> {
        Ok(EpochStats::default())
    }

    /// The segment's epochs are over: consolidate memory etc.
    fn end_segment(&mut self, _segment: &Segment, _ctx: &mut TrainCtx) -> Result<()> {
        Ok(())
    }

    /// Descriptors of `frames`, one row each. For [`Similarity::InnerProduct`] rows must be
    /// L2-normalized and finite.
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors>;

    /// What the learner keeps in memory, for the memory plots (None: keeps nothing).
    fn memory(&self) -> Option<MemoryActivity> {
        None
    }

    /// Number of learned parameters.
    fn parameter_count(&self) -> usize {
        0
    }

    /// True for the one declared exception to the lifelong rule: a method that keeps raw
    /// frames of earlier segments (the `joint` upper bound).
    fn keeps_raw_frames(&self) -> bool {
        false
    }

    /// The images a generative replay would train on now, each with the metadata of the
    /// memory trace it decodes (domain, trajectory, position; `id` and `visit` are not
    /// frames'): the harness measures at each segment end how well they localize against
    /// their trajectory's reference frames and how varied they are (replay fidelity,
    /// `memory.csv`). Empty (the default) for a method without a generative replay. Must
    /// not change the learner.
    fn replay_probe(&self) -> Result<Vec<Frame>> {
        Ok(Vec::new())
    }

    /// Complete state as bytes, for `--resume` (None: cannot checkpoint; a resumed run
    /// then retrains this method from the start, which gives the same results). A learner
    /// with a large state overrides [`Learner::write_state`] instead, and this one as
    /// [`state_bytes`] of it.
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        Ok(None)
    }

    /// Restores a state written by [`Learner::save_state`].
    fn load_state(&mut self, _bytes: &[u8]) -> Result<()> {
        Err(Error::learner(self.name(), "load_state", "this method cannot restore a checkpoint"))
    }

    /// Writes the complete state to `w` (what the runner calls, into a temporary file
    /// renamed when complete); `false`: cannot checkpoint. By default the bytes of
    /// [`Learner::save_state`]; a learner whose state is large writes it piece by piece, so
    /// that a checkpoint never holds a second copy of it in memory.
    fn write_state(&self, w: &mut dyn std::io::Write) -> Result<bool> {
        match self.save_state()? {
            Some(bytes) => {
                w.write_all(&bytes).map_err(|e| Error::learner(self.name(), "write_state", e.to_string()))?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Restores a state written by [`Learner::write_state`] from `r`. By default the whole
    /// stream, given to [`Learner::load_state`].
    fn read_state(&mut self, r: &mut dyn std::io::Read) -> Result<()> {
        let mut bytes = Vec::new();
        r.read_to_end(&mut bytes).map_err(|e| Error::learner(self.name(), "read_state", e.to_string()))?;
        self.load_state(&bytes)
    }
}

/// How the harness compares descriptors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Similarity {
    /// Cosine similarity of L2-normalized rows: exact top-k by matrix product.
    InnerProduct,
    /// The learner's own [`Learner::score_pair`] over every (query, reference) pair (BoW,
    /// CoHOG): exact, parallel over queries, O(queries × references) score calls.
    Pairwise,
    /// A prefilter then a re-ranking (Scan Context): the first `key_dim` values of each row
    /// are a key; the `candidates` references with the nearest keys (Euclidean) are
    /// re-scored by [`Learner::score_pair`] and ranked first, the rest follow in key order
    /// (the harness's `retrieval::top_k_rerank`). `candidates = 0`: re-score everything.
    Rerank { key_dim: usize, candidates: usize },
}

/// A dense row-major matrix of descriptors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Descriptors {
    pub rows: usize,
    pub dim: usize,
    pub data: Vec<f32>,
}

impl Descriptors {
    /// A `rows` × `dim` matrix of zeros.
    pub fn zeros(rows: usize, dim: usize) -> Self {
        Descriptors { rows, dim, data: vec![0.0; rows * dim] }
    }

    /// Wraps row-major data, checking its length.
    pub fn from_vec(rows: usize, dim: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != rows * dim {
            return Err(Error::Invalid(format!("descriptor data has {} values, expected {rows}×{dim}", data.len())));
        }
        Ok(Descriptors { rows, dim, data })
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// Row `i`, mutable.
    pub fn row_mut(&mut self, i: usize) -> &mut [f32] {
        &mut self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// L2-normalizes every row; an all-zero row becomes the constant unit vector, so that
    /// every row is a valid unit descriptor (an empty frame then matches other empty frames).
    pub fn normalize_rows(&mut self) {
        let dim = self.dim;
        if dim == 0 {
            return;
        }
        for row in self.data.chunks_mut(dim) {
            normalize_l2(row);
        }
    }

    /// Appends the rows of `other` (same dimension).
    pub fn append(&mut self, other: &Descriptors) -> Result<()> {
        if other.dim != self.dim && other.rows > 0 {
            return Err(Error::Invalid(format!(
                "cannot append {}-dim rows to {}-dim descriptors",
                other.dim, self.dim
            )));
        }
        self.data.extend_from_slice(&other.data);
        self.rows += other.rows;
        Ok(())
    }

    /// A copy of the given rows, in the order given.
    pub fn select(&self, rows: &[usize]) -> Descriptors {
        let mut data = Vec::with_capacity(rows.len() * self.dim);
        for &r in rows {
            data.extend_from_slice(self.row(r));
        }
        Descriptors { rows: rows.len(), dim: self.dim, data }
    }
}

/// L2-normalizes a vector in place (accumulating in f64); a zero vector becomes constant.
pub fn normalize_l2(v: &mut [f32]) {
    let n: f64 = v.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>().sqrt();
    if n > 1e-12 && n.is_finite() {
        for x in v.iter_mut() {
            *x = (*x as f64 / n) as f32;
        }
    } else {
        let c = 1.0 / (v.len() as f32).sqrt();
        v.iter_mut().for_each(|x| *x = c);
    }
}

/// Cosine similarity of two vectors, accumulated in f64 (0 when either is zero).
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        ab += (*x as f64) * (*y as f64);
        aa += (*x as f64) * (*x as f64);
        bb += (*y as f64) * (*y as f64);
    }
    if aa == 0.0 || bb == 0.0 {
        return 0.0;
    }
    (ab / (aa.sqrt() * bb.sqrt())) as f32
}

/// What one training epoch reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// Mean training loss, if the method has one (NaN here aborts the run with an error).
    pub loss: Option<f64>,
    /// Number of training samples (tuples, frames) used.
    pub samples: usize,
    /// Mean of each term of the loss over the epoch's steps, by name (written to
    /// `losses.csv`; empty when the method does not break its loss down).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub terms: BTreeMap<String, f64>,
}

/// Per-call context of training: seeds, epoch counters, radii, a phase timer.
pub struct TrainCtx {
    /// Seed of the run cell (method × variant × seed).
    pub seed: u64,
    /// Epoch counter over the whole stream (1-based, after this epoch).
    pub global_epoch: u64,
    /// Epoch within the current segment (1-based; 0 in `end_segment`).
    pub epoch_in_segment: u32,
    /// Deterministic generator for this call, derived from (seed, segment, epoch): the
    /// same call always sees the same random stream, also after `--resume`.
    pub rng: ChaCha8Rng,
    /// Metres within which two frames show the same place.
    pub positive_radius_m: f64,
    /// Metres beyond which two frames are negatives.
    pub negative_radius_m: f64,
    phases: Vec<(String, Duration)>,
}

impl TrainCtx {
    /// A context for one call.
    pub fn new(
        seed: u64,
        segment: usize,
        global_epoch: u64,
        epoch_in_segment: u32,
        positive_radius_m: f64,
        negative_radius_m: f64,
    ) -> Self {
        use rand::SeedableRng;
        let stream = seed
            ^ (segment as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (global_epoch.wrapping_add(1)).wrapping_mul(0xD1B5_4A32_D192_ED03)
            ^ (epoch_in_segment as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7);
        TrainCtx {
            seed,
            global_epoch,
            epoch_in_segment,
            rng: ChaCha8Rng::seed_from_u64(stream),
            positive_radius_m,
            negative_radius_m,
            phases: Vec::new(),
        }
    }

    /// Runs `f` and adds its wall time to the named phase (`replay`, `optimization`, ...).
    pub fn time<T>(&mut self, phase: &str, f: impl FnOnce(&mut Self) -> T) -> T {
        let t = Instant::now();
        let out = f(self);
        self.add_time(phase, t.elapsed());
        out
    }

    /// Adds a measured duration to the named phase.
    pub fn add_time(&mut self, phase: &str, d: Duration) {
        match self.phases.iter_mut().find(|(p, _)| p == phase) {
            Some((_, t)) => *t += d,
            None => self.phases.push((phase.to_string(), d)),
        }
    }

    /// The sub-phase timings the learner recorded.
    pub fn phases(&self) -> &[(String, Duration)] {
        &self.phases
    }
}

/// One group's (trajectory's or domain's) part in a learner's dynamic memory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemoryShare {
    /// `trajectory` or `domain`.
    pub kind: String,
    /// Name of the trajectory or domain.
    pub group: String,
    /// Fraction of the dynamic memory's traces from this group, in [0,1].
    pub share: f64,
    /// This group's share of the total reward (normalized reward ratio), in [0,1].
    pub reward_ratio: Option<f64>,
}

/// Any other quantity of a learner's memory, written to `memory.csv` as it is (a row with
/// `quantity`, `group_kind`, `group`, `value`), e.g. BioSLAM's share of replay draws per
/// domain or the effective sample size of its dynamic memory's weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemoryQuantity {
    pub quantity: String,
    /// Kind of group (`domain`, `trajectory`, `zone`, ...), empty for a whole-memory value.
    pub group_kind: String,
    pub group: String,
    pub value: f64,
}

/// What a learner keeps, reported after every epoch.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryActivity {
    /// Bytes of the memory store (traces, centroids, kept frames).
    pub store_bytes: u64,
    /// Number of traces in static (long-term) memory.
    pub static_traces: usize,
    /// Number of clusters in static memory.
    pub clusters: usize,
    /// Number of traces in dynamic (replay) memory.
    pub dynamic_traces: usize,
    /// Total number of replayed samples so far.
    pub replays: u64,
    /// Shares of the dynamic memory per trajectory and per domain.
    pub shares: Vec<MemoryShare>,
    /// Further quantities (diagnostics), each finite.
    #[serde(default)]
    pub quantities: Vec<MemoryQuantity>,
}

impl MemoryActivity {
    /// Checks the report's internal consistency: shares and reward ratios in [0,1] and,
    /// per kind, summing to 1 when the dynamic memory is not empty.
    pub fn check(&self) -> std::result::Result<(), String> {
        let mut kinds: Vec<&str> = self.shares.iter().map(|s| s.kind.as_str()).collect();
        kinds.sort_unstable();
        kinds.dedup();
        for s in &self.shares {
            if !(0.0..=1.0).contains(&s.share) {
                return Err(format!("share of {} `{}` is {}, outside [0,1]", s.kind, s.group, s.share));
            }
            if let Some(r) = s.reward_ratio {
                if !(0.0..=1.0).contains(&r) {
                    return Err(format!("reward ratio of {} `{}` is {r}, outside [0,1]", s.kind, s.group));
                }
            }
        }
        for kind in kinds {
            let total: f64 = self.shares.iter().filter(|s| s.kind == kind).map(|s| s.share).sum();
            if self.dynamic_traces > 0 && (total - 1.0).abs() > 1e-6 {
                return Err(format!("shares of kind `{kind}` sum to {total}, not 1"));
            }
            let ratios: Vec<f64> =
                self.shares.iter().filter(|s| s.kind == kind).filter_map(|s| s.reward_ratio).collect();
            if !ratios.is_empty() && (ratios.iter().sum::<f64>() - 1.0).abs() > 1e-6 {
                return Err(format!("reward ratios of kind `{kind}` do not sum to 1"));
            }
        }
        if let Some(q) = self.quantities.iter().find(|q| !q.value.is_finite() || q.quantity.is_empty()) {
            return Err(format!("memory quantity `{}` ({} `{}`) is {}", q.quantity, q.group_kind, q.group, q.value));
        }
        if self.dynamic_traces == 0 && self.shares.iter().any(|s| s.share > 0.0) {
            return Err("non-zero shares reported for an empty dynamic memory".into());
        }
        Ok(())
    }
}

/// [`Learner::write_state`] into a byte vector (None: cannot checkpoint): the
/// `save_state` of a learner that streams its state.
pub fn state_bytes(l: &dyn Learner) -> Result<Option<Vec<u8>>> {
    let mut out = Vec::new();
    Ok(l.write_state(&mut out)?.then_some(out))
}

/// An error naming the method and call when a frame does not have the learner's shape.
pub fn check_shapes(method: &str, call: &str, shape: FrameShape, frames: &[Frame]) -> Result<()> {
    match frames.iter().find(|f| f.shape != shape) {
        Some(f) => Err(Error::learner(
            method,
            call,
            format!("frame of shape {} given to a learner built for {shape}", f.shape),
        )),
        None => Ok(()),
    }
}
