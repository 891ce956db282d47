//! Layers built from graph ops: padded convolution, spherical convolution, NetVLAD.
//! Each layer owns [`ParamId`]s into a shared [`ParamStore`] and builds its part of a
//! [`Graph`] in `forward`.
use crate::graph::{Graph, Pad, PadMode, Var};
use crate::params::{ParamId, ParamStore};
use crate::sht::Sht;
use crate::tensor::Tensor;
use rand_chacha::ChaCha8Rng;

/// 2-D convolution k×k with "same"-style padding (circular along the width) and a stride.
#[derive(Debug, Clone)]
pub struct Conv {
    pub w: ParamId,
    pub b: ParamId,
    pub stride: usize,
    pub pad: Pad,
}

impl Conv {
    /// A new k×k convolution `cin → cout`, Kaiming-uniform weights, zero bias.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        height: PadMode,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let w = store.add_uniform(&format!("{name}.weight"), &[cout, cin, k, k], cin * k * k, rng);
        let b = store.add_zeros(&format!("{name}.bias"), &[cout]);
        Conv { w, b, stride, pad: Pad::panorama(k / 2, height) }
    }

    pub fn forward(&self, g: &mut Graph, store: &ParamStore, x: Var) -> Var {
        self.forward_act(g, store, x, false)
    }

    /// The convolution followed by a ReLU when `relu` (fused).
    pub fn forward_act(&self, g: &mut Graph, store: &ParamStore, x: Var, relu: bool) -> Var {
        let (w, b) = (g.param(store, self.w), g.param(store, self.b));
        let xp = g.pad(x, self.pad);
        g.conv2d_act(xp, w, b, self.stride, relu)
    }
}

/// Spherical convolution with a zonal (per-degree) filter on a 2B×2B Driscoll–Healy grid:
/// analysis → y_lm = W_l·x_lm (+ bias on the l = 0 term, as a per-channel constant) →
/// synthesis → ReLU. Equivariant to rotations about the pole, i.e. to circular column
/// shifts of the map.
#[derive(Debug, Clone)]
pub struct SphericalConv {
    pub sht: Sht,
    pub w: ParamId,
    pub b: ParamId,
    pub cout: usize,
}

impl SphericalConv {
    /// `cin → cout` channels on a 2b×2b grid. W_l is initialized as the scaled identity
    /// plus Kaiming-uniform noise, so the untrained layer passes its input through.
    pub fn new(store: &mut ParamStore, name: &str, b: usize, cin: usize, cout: usize, rng: &mut ChaCha8Rng) -> Self {
        let w = store.add_uniform(&format!("{name}.weight"), &[b, cout, cin], cin, rng);
        {
            let t = store.value_mut(w);
            for v in t.data.iter_mut() {
                *v *= 0.1;
            }
            for l in 0..b {
                for i in 0..cin.min(cout) {
                    t.data[(l * cout + i) * cin + i] += 1.0;
                }
            }
        }
        let bias = store.add_zeros(&format!("{name}.bias"), &[cout]);
        SphericalConv { sht: Sht::new(b), w, b: bias, cout }
    }

    /// The layer followed by its ReLU.
    pub fn forward(&self, g: &mut Graph, store: &ParamStore, x: Var) -> Var {
        let y = self.forward_linear(g, store, x);
        g.relu(y)
    }

    /// The layer before its nonlinearity.
    pub fn forward_linear(&self, g: &mut Graph, store: &ParamStore, x: Var) -> Var {
        let s = g.value(x).shape.clone();
        let n2 = 2 * self.sht.bandwidth;
        assert!(s[2] == n2 && s[3] == n2, "spherical conv of bandwidth {} on a {}×{} map", n2 / 2, s[2], s[3]);
        let flat = g.reshape(x, &[s[0], s[1], n2 * n2]);
        let coeffs = g.matmul_fixed(flat, &self.sht.analysis);
        let w = g.param(store, self.w);
        let mixed = g.sh_mix(coeffs, w);
        let grid = g.matmul_fixed(mixed, &self.sht.synthesis);
        let grid = g.reshape(grid, &[s[0], self.cout, n2, n2]);
        let b = g.param(store, self.b);
        g.channel_bias(grid, b)
    }
}

/// NetVLAD pooling (Arandjelović et al. 2016): local features L2-normalized, soft
/// assignment to K clusters, residuals summed, intra-normalized, then L2-normalized.
#[derive(Debug, Clone)]
pub struct NetVlad {
    pub w: ParamId,
    pub b: ParamId,
    pub c: ParamId,
    pub clusters: usize,
    pub dim: usize,
    /// Sharpness α of the assignment at initialization (w_k = 2α·c_k, b_k = −α‖c_k‖²).
    pub alpha: f32,
}

impl NetVlad {
    /// K clusters over `dim`-dimensional features; centroids start random until
    /// [`NetVlad::init_centroids`].
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        clusters: usize,
        dim: usize,
        alpha: f32,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let c = store.add_uniform(&format!("{name}.centroids"), &[clusters, dim], dim * 3, rng);
        let w = store.add_zeros(&format!("{name}.assign.weight"), &[clusters, dim]);
        let b = store.add_zeros(&format!("{name}.assign.bias"), &[clusters]);
        let layer = NetVlad { w, b, c, clusters, dim, alpha };
        let cents = store.value(c).data.clone();
        layer.set_centroids(store, &cents);
        layer
    }

    /// Sets centroids (K×D, row-major; e.g. k-means of local features) and the matching
    /// assignment weights.
    pub fn set_centroids(&self, store: &mut ParamStore, centroids: &[f32]) {
        let (k, d) = (self.clusters, self.dim);
        assert_eq!(centroids.len(), k * d);
        store.value_mut(self.c).data.copy_from_slice(centroids);
        let w = &mut store.value_mut(self.w).data;
        for (wi, ci) in w.iter_mut().zip(centroids) {
            *wi = 2.0 * self.alpha * ci;
        }
        let b = &mut store.value_mut(self.b).data;
        for (kk, bk) in b.iter_mut().enumerate() {
            *bk = -self.alpha * centroids[kk * d..(kk + 1) * d].iter().map(|v| v * v).sum::<f32>();
        }
    }

    /// The normalized local features [N, P, D] that NetVLAD aggregates, from a [N,D,H,W] map.
    pub fn local_features(&self, g: &mut Graph, x: Var) -> Var {
        let t = g.transpose12(x);
        g.l2_normalize(t, self.dim)
    }

    /// The descriptor [N, K·D] of a [N,D,H,W] map.
    pub fn forward(&self, g: &mut Graph, store: &ParamStore, x: Var) -> Var {
        let n = g.value(x).shape[0];
        let local = self.local_features(g, x);
        let (w, b, c) = (g.param(store, self.w), g.param(store, self.b), g.param(store, self.c));
        let v = g.netvlad(local, w, b, c);
        let v = g.l2_normalize(v, self.dim);
        let v = g.reshape(v, &[n, self.clusters * self.dim]);
        g.l2_normalize(v, self.clusters * self.dim)
    }
}

/// A fully connected layer.
#[derive(Debug, Clone)]
pub struct Linear {
    pub w: ParamId,
    pub b: ParamId,
}

impl Linear {
    pub fn new(store: &mut ParamStore, name: &str, cin: usize, cout: usize, rng: &mut ChaCha8Rng) -> Self {
        let w = store.add_uniform(&format!("{name}.weight"), &[cout, cin], cin * 2, rng);
        let b = store.add_zeros(&format!("{name}.bias"), &[cout]);
        Linear { w, b }
    }

    pub fn forward(&self, g: &mut Graph, store: &ParamStore, x: Var) -> Var {
        let (w, b) = (g.param(store, self.w), g.param(store, self.b));
        g.linear(x, w, b)
    }
}

/// A batch of frames as an NCHW tensor.
pub fn batch_tensor(frames: &[&[f32]], c: usize, h: usize, w: usize) -> Tensor {
    let mut data = Vec::with_capacity(frames.len() * c * h * w);
    for f in frames {
        assert_eq!(f.len(), c * h * w);
        data.extend_from_slice(f);
    }
    Tensor::new(&[frames.len(), c, h, w], data)
}
