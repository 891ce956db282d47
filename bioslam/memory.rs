//! BioSLAM's bio-inspired lifelong memory (paper §V): memory traces m = (z, p, R, n), the
//! static memory M_S of clusters with consolidation (Algorithm 1) and forgetting
//! (Algorithm 2), and the dynamic memory M_D refreshed from it and replayed from by
//! importance sampling with weights w = γ^n · R (eq. 15, "Algorithm 3" in docs/methods.md).
//!
//! Choices the paper leaves open (documented defaults):
//! - downsampling inside a cluster (eq. 13) keeps N_max traces drawn uniformly without
//!   replacement (seeded): the cluster's spread is kept, and rewards act later, in sampling;
//! - forgetting removes, of the closest centroid pair, the cluster with the lower mean
//!   reward (docs/methods.md);
//! - refreshing draws M_d distinct traces (weighted sampling without replacement,
//!   Efraimidis–Spirakis keys u^{1/w}); replay draws with replacement;
//! - n(m_k), the paper's "replayed time (or revisited time)", counts **revisits** by
//!   default ([`DecayCount::Revisit`]): once per segment in which the trace was replayed
//!   at least once, counted when the segment ends, before the refresh, so that γ decays
//!   over segments and the weights stay fixed within one. (On the default schedules every
//!   trace of M_d is drawn within its segment, so "replayed in the segment" and "refreshed
//!   into M_d" name the same traces.) [`DecayCount::Draw`] counts every draw, the earlier
//!   reading of this implementation: a default City segment makes ≈ 47 draws per trace of
//!   M_d, so with γ = 0.9 every trace is retired (γ^47 ≈ 0.007) after one segment;
//! - the feature-spatial code is c = [z/‖z‖, λ·p]: λ (per metre) weighs metres against a
//!   unit-norm feature; a weight of 0 everywhere falls back to uniform sampling.
use lifelong_nn::kmeans::kmeans;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One memory trace m_k = (z_k, p_k, R_k) with its replay count n_k and provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Unique id within the learner (stable across consolidation and refresh).
    pub id: u64,
    /// Memory code z = E(q), flattened.
    pub z: Vec<f32>,
    /// Position p (metres).
    pub p: [f64; 3],
    /// Reward R = R_ex + R_in (or one of them under an ablation).
    pub reward: f32,
    /// n of the decay γ^n: revisits or draws, as [`DecayCount`] says.
    pub replays: u32,
    pub domain: String,
    pub trajectory: String,
}

impl Trace {
    /// The trace without its code (what a checkpoint's metadata holds).
    pub fn header(&self) -> Trace {
        Trace {
            id: self.id,
            z: Vec::new(),
            p: self.p,
            reward: self.reward,
            replays: self.replays,
            domain: self.domain.clone(),
            trajectory: self.trajectory.clone(),
        }
    }
}

/// A cluster of the static memory: its centroid in code space and its traces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cluster {
    pub centroid: Vec<f32>,
    pub traces: Vec<Trace>,
}

impl Cluster {
    /// Mean reward of the cluster's traces.
    pub fn mean_reward(&self) -> f32 {
        if self.traces.is_empty() {
            return 0.0;
        }
        self.traces.iter().map(|t| t.reward).sum::<f32>() / self.traces.len() as f32
    }
}

/// What n of the decay γ^n counts (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DecayCount {
    /// Once per segment in which the trace was replayed (the paper's "revisited time").
    Revisit,
    /// Once per replay draw.
    Draw,
}

/// Parameters of the memory operations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MemoryConfig {
    /// k-means clusters per consolidation, K.
    pub clusters: usize,
    /// Traces kept per cluster, N_max.
    pub per_cluster: usize,
    /// Clusters kept in static memory, K_max.
    pub max_clusters: usize,
    /// Traces in dynamic memory, M_d.
    pub dynamic: usize,
    /// Decay γ of the sampling weight per revisit or draw (1: no decay).
    pub gamma: f32,
    /// What n counts.
    pub decay_count: DecayCount,
    /// λ of the feature-spatial code (per metre).
    pub lambda: f32,
    /// Store every trace without clustering or downsampling (`no-cluster`).
    pub no_cluster: bool,
}

/// The feature-spatial code c = [z/‖z‖, λ·p] of a trace.
pub fn code(t: &Trace, lambda: f32) -> Vec<f32> {
    code_of(&t.z, &t.p, lambda)
}

/// Appends the code of [`code`] to `out`.
fn push_code(out: &mut Vec<f32>, t: &Trace, lambda: f32) {
    push_code_of(out, &t.z, &t.p, lambda);
}

fn push_code_of(out: &mut Vec<f32>, z: &[f32], p: &[f64; 3], lambda: f32) {
    let n = z.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
    out.extend(z.iter().map(|v| v / n));
    out.extend(p.iter().map(|v| lambda * *v as f32));
}

/// The code c = [z/‖z‖, λ·p] of a code z at position p.
fn code_of(z: &[f32], p: &[f64; 3], lambda: f32) -> Vec<f32> {
    let mut c = Vec::with_capacity(z.len() + 3);
    push_code_of(&mut c, z, p, lambda);
    c
}

/// Spread (root mean squared distance to the mean) of each half of the feature-spatial
/// codes c = [z/‖z‖, λ·p] of `traces`: (feature half, position half); None when empty.
/// The squared spreads add up to the codes' total variance, which k-means partitions.
pub fn code_spreads<'a>(traces: impl IntoIterator<Item = (&'a [f32], [f64; 3])>, lambda: f32) -> Option<(f64, f64)> {
    let mut traces = traces.into_iter().peekable();
    let first = traces.peek()?;
    let mut mean_z = vec![0.0f64; first.0.len()];
    let mut mean_p = [0.0f64; 3];
    let mut sq_z = 0.0f64;
    let mut sq_p = 0.0f64;
    let mut count = 0usize;
    for (z, p) in traces {
        count += 1;
        let norm = z.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12) as f64;
        for (m, &v) in mean_z.iter_mut().zip(z) {
            *m += v as f64 / norm;
        }
        sq_z += z.iter().map(|&v| (v as f64 / norm).powi(2)).sum::<f64>();
        for (m, &p) in mean_p.iter_mut().zip(&p) {
            let v = lambda as f64 * p;
            *m += v;
            sq_p += v * v;
        }
    }
    let n = count as f64;
    // Σ‖x − x̄‖² / n = Σ‖x‖² / n − ‖x̄‖².
    let var_z = sq_z / n - mean_z.iter().map(|m| (m / n).powi(2)).sum::<f64>();
    let var_p = sq_p / n - mean_p.iter().map(|m| (m / n).powi(2)).sum::<f64>();
    Some((var_z.max(0.0).sqrt(), var_p.max(0.0).sqrt()))
}

/// Sampling weight w = γ^n · R (negative rewards count as 0).
pub fn weight(t: &Trace, gamma: f32) -> f64 {
    weight_of(t.reward, t.replays, gamma)
}

/// w = γ^n · R of a reward R and a count n.
fn weight_of(reward: f32, replays: u32, gamma: f32) -> f64 {
    (gamma as f64).powi(replays as i32) * (reward.max(0.0) as f64)
}

/// Index drawn with probability proportional to `w` (uniform when all weights are 0).
pub fn draw_weighted(w: &[f64], rng: &mut ChaCha8Rng) -> Option<usize> {
    if w.is_empty() {
        return None;
    }
    let total: f64 = w.iter().sum();
    if total <= 0.0 || !total.is_finite() {
        return Some(rng.random_range(0..w.len()));
    }
    let mut r = rng.random::<f64>() * total;
    for (i, &v) in w.iter().enumerate() {
        r -= v;
        if r < 0.0 {
            return Some(i);
        }
    }
    Some(w.len() - 1)
}

/// `m` distinct indices drawn with probabilities proportional to `w` (Efraimidis–Spirakis:
/// the m largest keys u^{1/w}); zero weights come last, in random order.
pub fn sample_without_replacement(w: &[f64], m: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut keys: Vec<(f64, f64, usize)> = w
        .iter()
        .enumerate()
        .map(|(i, &wi)| {
            let u: f64 = rng.random_range(f64::EPSILON..1.0);
            if wi > 0.0 {
                (1.0, u.ln() / wi, i)
            } else {
                (0.0, u, i)
            }
        })
        .collect();
    keys.sort_by(|a, b| b.0.total_cmp(&a.0).then(b.1.total_cmp(&a.1)).then(a.2.cmp(&b.2)));
    keys.into_iter().take(m).map(|k| k.2).collect()
}

/// A trace of the static memory as stored: everything but its code, names interned.
/// 48 bytes, against the code's 4 · |z| (64 KiB on the default protocols).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Head {
    id: u64,
    p: [f64; 3],
    reward: f32,
    replays: u32,
    domain: u32,
    trajectory: u32,
}

/// A trace of the static memory, borrowed (its code is a slice of the memory's buffer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRef<'a> {
    pub id: u64,
    pub z: &'a [f32],
    pub p: [f64; 3],
    pub reward: f32,
    pub replays: u32,
    pub domain: &'a str,
    pub trajectory: &'a str,
}

impl TraceRef<'_> {
    /// The trace, owned (its code copied).
    pub fn to_trace(&self) -> Trace {
        Trace {
            id: self.id,
            z: self.z.to_vec(),
            p: self.p,
            reward: self.reward,
            replays: self.replays,
            domain: self.domain.to_string(),
            trajectory: self.trajectory.to_string(),
        }
    }
}

/// How the clusters' centroids are held.
#[derive(Debug, Clone, PartialEq)]
enum Centroids {
    /// One row of `dim` values per cluster.
    Stored { dim: usize, data: Vec<f32> },
    /// Every cluster holds one trace and its centroid is that trace's code c = [z/‖z‖, λ·p]
    /// with this λ (`no-cluster`): computed when asked for, never stored, which would
    /// double the memory.
    Implied { lambda: f32 },
}

/// Static memory M_S: its clusters' traces one after the other, cluster by cluster, their
/// codes z in buffers of [`CHUNK`] traces each, allocated once at their full size (no
/// allocation per trace, and none reallocated as the memory grows: a doubling buffer left
/// the old pages resident, see docs/performance.md), their headers in one buffer (48
/// bytes a trace), domain and trajectory names interned; the centroids in a third
/// buffer, or implied by the traces under `no-cluster` (see [`Centroids`]). Forgetting
/// compacts the buffers in place. The algorithms see the clusters in the order a
/// `Vec<Cluster>` would hold them, so results do not depend on this layout.
#[derive(Debug, Clone)]
pub struct StaticMemory {
    /// Length of every code z (0 while empty).
    zdim: usize,
    /// Trace i's code is `codes[i / CHUNK][(i % CHUNK) * zdim..]`; every buffer but the
    /// last is full.
    codes: Vec<Vec<f32>>,
    heads: Vec<Head>,
    names: Vec<String>,
    /// Traces per cluster, clusters in order.
    sizes: Vec<u32>,
    centroids: Centroids,
    /// Centroid distances of the clusters the last forgetting kept (a cache, not state).
    distances: DistanceCache,
}

/// Traces per code buffer of the static memory (16 MiB at the default code size).
pub const CHUNK: usize = 256;

impl Default for StaticMemory {
    fn default() -> Self {
        StaticMemory {
            zdim: 0,
            codes: Vec::new(),
            heads: Vec::new(),
            names: Vec::new(),
            sizes: Vec::new(),
            centroids: Centroids::Stored { dim: 0, data: Vec::new() },
            distances: DistanceCache::default(),
        }
    }
}

impl PartialEq for StaticMemory {
    /// Equal clusters, traces and centroids, however they are stored.
    fn eq(&self, other: &Self) -> bool {
        self.sizes == other.sizes
            && self.iter().eq(other.iter())
            && (0..self.sizes.len()).all(|c| self.centroid(c) == other.centroid(c))
    }
}

/// Squared centroid distances between clusters, addressed by a 64-bit hash of each
/// centroid's bits: a pair is reused only when both centroids are unchanged, whatever
/// happened to the clusters in between (equal centroids hash alike and have equal
/// distances, so duplicates are harmless). Between two segments the K_max clusters kept
/// are unchanged, so forgetting computes only the new clusters' K·(K_max + K) distances
/// instead of all (K_max + K)² / 2.
#[derive(Debug, Clone, Default)]
struct DistanceCache {
    keys: Vec<u64>,
    /// Upper triangle: `d[i][j - i - 1]` between `keys[i]` and `keys[j]`.
    d: Vec<Vec<f32>>,
}

impl DistanceCache {
    fn get(&self, at: &std::collections::HashMap<u64, usize>, a: u64, b: u64) -> Option<f32> {
        let (i, j) = (*at.get(&a)?, *at.get(&b)?);
        match i.cmp(&j) {
            std::cmp::Ordering::Less => Some(self.d[i][j - i - 1]),
            std::cmp::Ordering::Greater => Some(self.d[j][i - j - 1]),
            std::cmp::Ordering::Equal => None,
        }
    }
}

/// 64-bit hash of a centroid's bits (four interleaved multiply–xor lanes, then mixed).
fn centroid_key(c: &[f32]) -> u64 {
    const M: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut h = [0x243F_6A88_85A3_08D3u64, 0x1319_8A2E_0370_7344, 0xA409_3822_299F_31D0, 0x082E_FA98_EC4E_6C89];
    let chunks = c.chunks_exact(4);
    let rest = chunks.remainder();
    for x in chunks {
        for l in 0..4 {
            h[l] = (h[l] ^ x[l].to_bits() as u64).wrapping_mul(M).rotate_left(29);
        }
    }
    for (l, x) in rest.iter().enumerate() {
        h[l] = (h[l] ^ x.to_bits() as u64).wrapping_mul(M).rotate_left(29);
    }
    let mut out = (c.len() as u64).wrapping_mul(M);
    for v in h {
        out = (out ^ v).wrapping_mul(M).rotate_left(31);
    }
    out ^ (out >> 33)
}

/// What a checkpoint holds of a static memory besides the codes: the traces' headers
/// (owned traces with empty codes), the cluster sizes, and the stored centroids
/// (`dim` 0 and no data when they are implied).
#[derive(Debug, Clone, PartialEq)]
pub struct StaticParts {
    pub headers: Vec<Trace>,
    pub sizes: Vec<usize>,
    pub centroid_dim: usize,
}

impl StaticMemory {
    /// Number of traces.
    pub fn traces(&self) -> usize {
        self.heads.len()
    }

    /// Sets every trace's reward R, in the order of [`StaticMemory::iter`] (`rewards`
    /// holds one per trace; extra values are ignored, missing ones leave a trace's).
    pub fn set_rewards(&mut self, rewards: &[f32]) {
        for (h, &r) in self.heads.iter_mut().zip(rewards) {
            h.reward = r;
        }
    }

    /// Number of clusters.
    pub fn clusters(&self) -> usize {
        self.sizes.len()
    }

    /// The traces, cluster by cluster.
    pub fn iter(&self) -> impl Iterator<Item = TraceRef<'_>> + '_ {
        (0..self.heads.len()).map(|i| self.at(i))
    }

    fn code_at(&self, i: usize) -> &[f32] {
        let at = (i % CHUNK) * self.zdim;
        &self.codes[i / CHUNK][at..at + self.zdim]
    }

    fn at(&self, i: usize) -> TraceRef<'_> {
        let h = &self.heads[i];
        TraceRef {
            id: h.id,
            z: self.code_at(i),
            p: h.p,
            reward: h.reward,
            replays: h.replays,
            domain: &self.names[h.domain as usize],
            trajectory: &self.names[h.trajectory as usize],
        }
    }

    /// The codes of every trace, one after the other (`traces() × |z|`), in pieces.
    pub fn codes(&self) -> Vec<&[f32]> {
        self.codes.iter().map(|c| &c[..]).collect()
    }

    /// The stored centroids, one row per cluster: (dim, rows); (0, empty) when implied.
    pub fn stored_centroids(&self) -> (usize, &[f32]) {
        match &self.centroids {
            Centroids::Stored { dim, data } => (*dim, data),
            Centroids::Implied { .. } => (0, &[]),
        }
    }

    /// Centroid of cluster `c`.
    pub fn centroid(&self, c: usize) -> std::borrow::Cow<'_, [f32]> {
        match &self.centroids {
            Centroids::Stored { dim, data } => std::borrow::Cow::Borrowed(&data[c * dim..(c + 1) * dim]),
            // Implied: every cluster is one trace, so cluster c is trace c.
            Centroids::Implied { lambda } => std::borrow::Cow::Owned(code_of(self.at(c).z, &self.heads[c].p, *lambda)),
        }
    }

    /// Bytes held: the codes, the headers, the cluster sizes, the stored centroids and the
    /// names (what the buffers hold, not their spare capacity).
    pub fn bytes(&self) -> u64 {
        let (_, cents) = self.stored_centroids();
        (4 * self.heads.len() * self.zdim
            + std::mem::size_of::<Head>() * self.heads.len()
            + 4 * self.sizes.len()
            + 4 * cents.len()
            + self.names.iter().map(|n| n.len() + std::mem::size_of::<String>()).sum::<usize>()) as u64
    }

    /// Bytes of the codes alone (4 · |z| per trace).
    pub fn code_bytes(&self) -> u64 {
        4 * (self.heads.len() * self.zdim) as u64
    }

    fn intern(&mut self, name: &str) -> u32 {
        match self.names.iter().position(|n| n == name) {
            Some(i) => i as u32,
            None => {
                self.names.push(name.to_string());
                (self.names.len() - 1) as u32
            }
        }
    }

    /// Appends a trace (not yet in any cluster's size).
    fn push_trace(&mut self, t: &Trace) {
        if self.heads.is_empty() {
            self.zdim = t.z.len();
        }
        assert_eq!(t.z.len(), self.zdim, "memory codes of different lengths ({} and {})", t.z.len(), self.zdim);
        if self.heads.len().is_multiple_of(CHUNK) {
            self.codes.push(Vec::with_capacity(CHUNK * self.zdim));
        }
        self.codes.last_mut().expect("a buffer with room").extend_from_slice(&t.z);
        let (domain, trajectory) = (self.intern(&t.domain), self.intern(&t.trajectory));
        self.heads.push(Head { id: t.id, p: t.p, reward: t.reward, replays: t.replays, domain, trajectory });
    }

    /// Appends a cluster of `traces` with `centroid`.
    fn push_cluster(&mut self, centroid: &[f32], traces: &[Trace]) {
        self.store_centroids();
        if let Centroids::Stored { dim, data } = &mut self.centroids {
            if self.sizes.is_empty() {
                *dim = centroid.len();
                data.clear();
            }
            assert_eq!(centroid.len(), *dim, "centroids of different lengths");
            data.extend_from_slice(centroid);
        }
        traces.iter().for_each(|t| self.push_trace(t));
        self.sizes.push(traces.len() as u32);
    }

    /// Turns implied centroids into stored ones (before clusters of several traces join).
    fn store_centroids(&mut self) {
        if let Centroids::Implied { .. } = self.centroids {
            let data: Vec<f32> = (0..self.sizes.len()).flat_map(|c| self.centroid(c).into_owned()).collect();
            let dim = if self.sizes.is_empty() { 0 } else { data.len() / self.sizes.len() };
            self.centroids = Centroids::Stored { dim, data };
        }
    }

    /// A memory of these clusters (centroids stored).
    pub fn from_clusters(clusters: Vec<Cluster>) -> Self {
        let mut m = StaticMemory::default();
        for c in clusters {
            m.push_cluster(&c.centroid, &c.traces);
        }
        m
    }

    /// The clusters, owned (codes and centroids copied).
    pub fn to_clusters(&self) -> Vec<Cluster> {
        let mut at = 0;
        self.sizes
            .iter()
            .enumerate()
            .map(|(c, &n)| {
                let traces = (at..at + n as usize).map(|i| self.at(i).to_trace()).collect();
                at += n as usize;
                Cluster { centroid: self.centroid(c).into_owned(), traces }
            })
            .collect()
    }

    /// What a checkpoint writes besides [`StaticMemory::codes`] and
    /// [`StaticMemory::stored_centroids`].
    pub fn parts(&self) -> StaticParts {
        StaticParts {
            headers: self.iter().map(|t| TraceRef { z: &[], ..t }.to_trace()).collect(),
            sizes: self.sizes.iter().map(|&n| n as usize).collect(),
            centroid_dim: self.stored_centroids().0,
        }
    }

    /// The memory a checkpoint describes: `parts`, the codes (`traces × zdim`, cut into
    /// buffers from its end, so that at most one buffer more is held), and the centroids (`clusters × parts.centroid_dim`; none with
    /// dim 0, which means implied by singleton clusters with `lambda`).
    pub fn from_parts(
        parts: StaticParts,
        codes: Vec<f32>,
        zdim: usize,
        centroids: Vec<f32>,
        lambda: f32,
    ) -> std::result::Result<Self, String> {
        let n = parts.headers.len();
        if codes.len() != n * zdim {
            return Err(format!("{} code values for {n} traces of {zdim}", codes.len()));
        }
        if parts.sizes.iter().sum::<usize>() != n {
            return Err("cluster sizes do not add up to the static traces".into());
        }
        let centroids = if parts.centroid_dim == 0 && !parts.sizes.is_empty() {
            if parts.sizes.iter().any(|&s| s != 1) || !centroids.is_empty() {
                return Err("centroids implied, but clusters are not single traces".into());
            }
            Centroids::Implied { lambda }
        } else {
            if centroids.len() != parts.sizes.len() * parts.centroid_dim {
                return Err(format!("{} centroid values for {} clusters", centroids.len(), parts.sizes.len()));
            }
            Centroids::Stored { dim: parts.centroid_dim, data: centroids }
        };
        let mut codes = codes;
        let mut chunks = Vec::with_capacity(n.div_ceil(CHUNK));
        for k in (0..n.div_ceil(CHUNK)).rev() {
            chunks.push(codes.split_off(k * CHUNK * zdim));
            codes.shrink_to_fit();
        }
        chunks.reverse();
        // The last buffer gets its full capacity, as `push_trace` allocates them.
        if let Some(last) = chunks.last_mut() {
            last.reserve_exact(CHUNK * zdim - last.len());
        }
        let mut m = StaticMemory { zdim, codes: chunks, centroids, ..Default::default() };
        m.sizes = parts.sizes.iter().map(|&s| s as u32).collect();
        for t in &parts.headers {
            let (domain, trajectory) = (m.intern(&t.domain), m.intern(&t.trajectory));
            m.heads.push(Head { id: t.id, p: t.p, reward: t.reward, replays: t.replays, domain, trajectory });
        }
        Ok(m)
    }

    /// Drops stored centroids of singleton clusters, which `no-cluster` never reads (its
    /// memory does not forget): what a checkpoint of an earlier build held.
    pub fn imply_centroids(&mut self, lambda: f32) {
        if self.sizes.iter().all(|&s| s == 1) {
            self.centroids = Centroids::Implied { lambda };
        }
    }

    /// Algorithm 1 (memory consolidation): k-means of the new traces' feature-spatial codes
    /// into K clusters, downsampling of each to at most N_max traces, append, then
    /// Algorithm 2 when more than K_max clusters are held. Returns the number of clusters
    /// forgotten. With `no_cluster`, every trace becomes its own cluster (and forgetting
    /// is off: the memory grows without bound, as the ablation intends); its centroid is
    /// implied by the trace, not stored.
    pub fn consolidate(&mut self, traces: Vec<Trace>, cfg: &MemoryConfig, rng: &mut ChaCha8Rng) -> usize {
        if traces.is_empty() {
            return 0;
        }
        if cfg.no_cluster {
            let implied = match self.centroids {
                Centroids::Implied { lambda } => lambda == cfg.lambda,
                Centroids::Stored { .. } => self.sizes.is_empty(),
            };
            if implied {
                self.centroids = Centroids::Implied { lambda: cfg.lambda };
                for t in &traces {
                    self.push_trace(t);
                    self.sizes.push(1);
                }
            } else {
                for t in traces {
                    self.push_cluster(&code(&t, cfg.lambda), std::slice::from_ref(&t));
                }
            }
            return 0;
        }
        let dim = traces[0].z.len() + 3;
        let mut flat: Vec<f32> = Vec::with_capacity(traces.len() * dim);
        traces.iter().for_each(|t| push_code(&mut flat, t, cfg.lambda));
        let km = kmeans(&flat, dim, cfg.clusters, 25, rng);
        let mut groups: Vec<Vec<Trace>> = vec![Vec::new(); km.k];
        for (t, &l) in traces.into_iter().zip(&km.labels) {
            groups[l].push(t);
        }
        for (i, mut g) in groups.into_iter().enumerate() {
            if g.is_empty() {
                continue;
            }
            // Downsampling (eq. 13): N_max traces uniformly without replacement.
            while g.len() > cfg.per_cluster.max(1) {
                let j = rng.random_range(0..g.len());
                g.swap_remove(j);
            }
            self.push_cluster(&km.centroids[i * dim..(i + 1) * dim], &g);
        }
        self.forget(cfg.max_clusters)
    }

    /// Mean reward of each cluster's traces (0 for an empty cluster), as
    /// [`Cluster::mean_reward`] computes it.
    fn mean_rewards(&self) -> Vec<f32> {
        let mut at = 0;
        self.sizes
            .iter()
            .map(|&n| {
                let rs = &self.heads[at..at + n as usize];
                at += n as usize;
                if rs.is_empty() {
                    0.0
                } else {
                    rs.iter().map(|h| h.reward).sum::<f32>() / rs.len() as f32
                }
            })
            .collect()
    }

    /// Algorithm 2 (memory forgetting): while more than `max_clusters` clusters are held,
    /// find the closest pair of centroids (eq. 16–17) and remove the one with the lower
    /// mean reward. Returns the number of clusters removed.
    ///
    /// As the algorithm says, the distance matrix is computed once (rows in parallel) and
    /// removed clusters are struck from it; the pair found each round is the one
    /// [`closest_pair`] would find on the remaining clusters (same order, same ties).
    pub fn forget(&mut self, max_clusters: usize) -> usize {
        use rayon::prelude::*;
        let n = self.sizes.len();
        let keep = max_clusters.max(1);
        if n <= keep {
            return 0;
        }
        self.store_centroids();
        let cache = std::mem::take(&mut self.distances);
        let (cdim, cents) = self.stored_centroids();
        let cent = |i: usize| &cents[i * cdim..(i + 1) * cdim];
        let keys: Vec<u64> = (0..n).into_par_iter().map(|i| centroid_key(cent(i))).collect();
        let at: std::collections::HashMap<u64, usize> = cache.keys.iter().enumerate().map(|(i, &k)| (k, i)).collect();
        let d: Vec<Vec<f32>> = (0..n)
            .into_par_iter()
            .map(|i| {
                (i + 1..n)
                    .map(|j| cache.get(&at, keys[i], keys[j]).unwrap_or_else(|| sq_dist(cent(i), cent(j))))
                    .collect()
            })
            .collect();
        let means = self.mean_rewards();
        let mut alive = vec![true; n];
        for _ in 0..n - keep {
            let mut best: Option<(f32, usize, usize)> = None;
            for i in (0..n).filter(|&i| alive[i]) {
                for j in (i + 1..n).filter(|&j| alive[j]) {
                    let dij = d[i][j - i - 1];
                    if best.is_none_or(|(bd, _, _)| dij < bd) {
                        best = Some((dij, i, j));
                    }
                }
            }
            let Some((_, i, j)) = best else { break };
            alive[if means[i] <= means[j] { i } else { j }] = false;
        }
        self.retain_clusters(&alive);
        let kept: Vec<usize> = (0..n).filter(|&i| alive[i]).collect();
        self.distances = DistanceCache {
            keys: kept.iter().map(|&i| keys[i]).collect(),
            d: kept
                .iter()
                .enumerate()
                .map(|(a, &i)| kept[a + 1..].iter().map(|&j| d[i][j - i - 1]).collect())
                .collect(),
        };
        n - self.sizes.len()
    }

    /// Keeps the clusters whose `alive` flag is set, in order, compacting every buffer in
    /// place (no second copy of the codes).
    fn retain_clusters(&mut self, alive: &[bool]) {
        let zd = self.zdim;
        let (mut read, mut write, mut kept) = (0usize, 0usize, 0usize);
        for (c, &keep) in alive.iter().enumerate().take(self.sizes.len()) {
            let len = self.sizes[c] as usize;
            if keep {
                if read != write {
                    for k in 0..len {
                        self.move_code(read + k, write + k);
                    }
                    self.heads.copy_within(read..read + len, write);
                }
                if let Centroids::Stored { dim, data } = &mut self.centroids {
                    data.copy_within(c * *dim..(c + 1) * *dim, kept * *dim);
                }
                self.sizes[kept] = len as u32;
                write += len;
                kept += 1;
            }
            read += len;
        }
        let chunks = write.div_ceil(CHUNK);
        self.codes.truncate(chunks);
        if let Some(last) = self.codes.last_mut() {
            last.truncate((write - (chunks - 1) * CHUNK) * zd);
        }
        self.heads.truncate(write);
        self.sizes.truncate(kept);
        if let Centroids::Stored { dim, data } = &mut self.centroids {
            data.truncate(kept * *dim);
        }
    }

    /// Copies trace `from`'s code over trace `to`'s (`to < from`).
    fn move_code(&mut self, from: usize, to: usize) {
        let zd = self.zdim;
        let (cf, of) = (from / CHUNK, (from % CHUNK) * zd);
        let (ct, ot) = (to / CHUNK, (to % CHUNK) * zd);
        if cf == ct {
            self.codes[cf].copy_within(of..of + zd, ot);
        } else {
            let (head, tail) = self.codes.split_at_mut(cf);
            head[ct][ot..ot + zd].copy_from_slice(&tail[0][of..of + zd]);
        }
    }

    /// Increments n of trace `id` (per draw: no set built on this hot path).
    pub fn mark_replayed(&mut self, id: u64) {
        for h in self.heads.iter_mut().filter(|h| h.id == id) {
            h.replays += 1;
        }
    }

    /// Increments n, once, of every trace whose id is in `ids` (one pass over the memory).
    pub fn mark_revisited(&mut self, ids: &std::collections::BTreeSet<u64>) {
        if ids.is_empty() {
            return;
        }
        for h in self.heads.iter_mut() {
            if ids.contains(&h.id) {
                h.replays += 1;
            }
        }
    }

    /// Dynamic memory refresh: M_d traces importance-sampled from the static memory with
    /// w = γ^n · R (without replacement).
    pub fn refresh(&self, cfg: &MemoryConfig, rng: &mut ChaCha8Rng) -> Vec<Trace> {
        let w: Vec<f64> = self.heads.iter().map(|h| weight_of(h.reward, h.replays, cfg.gamma)).collect();
        sample_without_replacement(&w, cfg.dynamic, rng).into_iter().map(|i| self.at(i).to_trace()).collect()
    }
}

use lifelong_nn::kernels::sq_dist;

/// The closest pair (i < j) of centroids by Euclidean distance, ties to the lowest indices.
pub fn closest_pair(clusters: &[Cluster]) -> Option<(usize, usize)> {
    let mut best: Option<(f32, usize, usize)> = None;
    for i in 0..clusters.len() {
        for j in i + 1..clusters.len() {
            let d = sq_dist(&clusters[i].centroid, &clusters[j].centroid);
            if best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, i, j));
            }
        }
    }
    best.map(|(_, i, j)| (i, j))
}

/// Dynamic memory M_D and replay from it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DynamicMemory {
    pub traces: Vec<Trace>,
    /// Replayed samples drawn so far.
    pub replays: u64,
    /// Draws per trace id in the current segment (cleared by [`DynamicMemory::end_segment`]).
    #[serde(default)]
    pub drawn: std::collections::BTreeMap<u64, u32>,
    /// M_D's turnover at its last refresh ([`turnover`]); none before the first.
    #[serde(default)]
    pub turnover: Option<f64>,
}

/// The share of `new`'s traces whose ids are not among `old`'s: how much of M_D a refresh
/// replaced (1 at the first refresh, 0 when it drew the same traces again); none when
/// `new` is empty.
pub fn turnover(old: &[Trace], new: &[Trace]) -> Option<f64> {
    if new.is_empty() {
        return None;
    }
    let before: std::collections::BTreeSet<u64> = old.iter().map(|t| t.id).collect();
    Some(new.iter().filter(|t| !before.contains(&t.id)).count() as f64 / new.len() as f64)
}

impl DynamicMemory {
    /// Draws `batch` traces with replacement by importance sampling (w = γ^n · R) and
    /// records the draws; with [`DecayCount::Draw`], increments n of every drawn trace here
    /// and in `statics` at once. Returns their indices.
    pub fn replay(
        &mut self,
        batch: usize,
        cfg: &MemoryConfig,
        statics: &mut StaticMemory,
        rng: &mut ChaCha8Rng,
    ) -> Vec<usize> {
        let mut out = Vec::with_capacity(batch);
        let mut w: Vec<f64> = self.traces.iter().map(|t| weight(t, cfg.gamma)).collect();
        for _ in 0..batch {
            let Some(i) = draw_weighted(&w, rng) else { break };
            let id = self.traces[i].id;
            *self.drawn.entry(id).or_default() += 1;
            if cfg.decay_count == DecayCount::Draw {
                self.traces[i].replays += 1;
                statics.mark_replayed(id);
                w[i] = weight(&self.traces[i], cfg.gamma);
            }
            self.replays += 1;
            out.push(i);
        }
        out
    }

    /// End of a segment: with [`DecayCount::Revisit`], n += 1 for every trace drawn at
    /// least once in the segment (here and in `statics`); the segment's draws are cleared.
    pub fn end_segment(&mut self, cfg: &MemoryConfig, statics: &mut StaticMemory) {
        let drawn = std::mem::take(&mut self.drawn);
        if cfg.decay_count == DecayCount::Revisit {
            let ids: std::collections::BTreeSet<u64> = drawn.keys().copied().collect();
            statics.mark_revisited(&ids);
            for t in self.traces.iter_mut().filter(|t| ids.contains(&t.id)) {
                t.replays += 1;
            }
        }
    }

    /// Effective sample size (Σw)² / Σw² of the replay weights over M_D (0 when empty or
    /// all weights are 0).
    pub fn effective_sample_size(&self, gamma: f32) -> f64 {
        let w: Vec<f64> = self.traces.iter().map(|t| weight(t, gamma)).collect();
        let (s, s2) = (w.iter().sum::<f64>(), w.iter().map(|v| v * v).sum::<f64>());
        if s2 > 0.0 {
            s * s / s2
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests;
