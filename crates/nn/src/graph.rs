//! Reverse-mode automatic differentiation on a tape.
//!
//! A [`Graph`] records every operation of one forward pass as a node (its value and how it
//! was made); [`Graph::backward`] walks the tape backwards and returns the gradient of a
//! scalar with respect to every parameter that took part. Ops are coarse (a whole
//! convolution, a whole NetVLAD layer, a whole triplet loss) with hand-derived backward
//! passes (in the `backprop` module), each checked against finite differences in the tests. A graph
//! built with `train = false` keeps no backward caches (inference).
use crate::kernels::{self, ConvGeom};
use crate::params::{ParamId, ParamStore};
use crate::tensor::Tensor;
use rayon::prelude::*;
use std::sync::Arc;

mod backprop;

/// Added under the square root of L2 distances (finite gradient at zero distance).
const TRIPLET_EPS: f32 = 1e-12;

/// A node of the graph (cheap handle).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Var(usize);

/// Padding of the width (azimuth) and of the height of NCHW maps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PadMode {
    /// Values outside are zero.
    Zero,
    /// Outside values repeat the nearest edge value.
    Replicate,
    /// The axis wraps around (azimuth of a panorama).
    Circular,
}

/// Padding of an NCHW map: rows above/below, columns left/right and their modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pad {
    pub top: usize,
    pub bottom: usize,
    pub left: usize,
    pub right: usize,
    pub height: PadMode,
    pub width: PadMode,
}

impl Pad {
    /// Same padding `p` on every side: circular along the width, `height` along the height.
    pub fn panorama(p: usize, height: PadMode) -> Self {
        Pad { top: p, bottom: p, left: p, right: p, height, width: PadMode::Circular }
    }
}

/// A triplet tuple over the rows of a descriptor matrix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tuple {
    pub anchor: usize,
    pub positives: Vec<usize>,
    pub negatives: Vec<usize>,
}

enum Op {
    Leaf,
    Param(ParamId),
    Conv { x: Var, w: Var, b: Var, geom: ConvGeom, n: usize, relu: bool },
    Pad { x: Var, map: Vec<Option<usize>>, in_plane: usize },
    Relu(Var),
    LeakyRelu(Var, f32),
    Sigmoid(Var),
    Upsample2(Var),
    MatmulFixed { x: Var, m: Arc<Tensor> },
    ShMix { x: Var, w: Var, degrees: usize },
    ChannelBias { x: Var, b: Var },
    Transpose12(Var),
    L2Norm { x: Var, group: usize, norms: Vec<f32> },
    NetVlad { x: Var, w: Var, b: Var, c: Var, assign: Vec<f32> },
    Reshape(Var),
    Linear { x: Var, w: Var, b: Var },
    MeanSpatial(Var),
    Add(Var, Var),
    Sub(Var, Var),
    Scale(Var, f32),
    Sum(Var),
    Mean(Var),
    Triplet { x: Var, chosen: Vec<Option<(usize, usize, usize)>>, squared: bool },
    L1(Var, Var),
    Mse(Var, Var),
    Bce { x: Var, target: f32 },
    Gather { x: Var, idx: Vec<usize> },
    Concat(Vec<Var>),
}

struct Node {
    value: Tensor,
    op: Op,
    grad: bool,
}

/// The tape of one forward pass.
pub struct Graph {
    nodes: Vec<Node>,
    params: Vec<(ParamId, Var)>,
    train: bool,
}

/// Gradients of the parameters of a store, by [`ParamId`] (None: did not take part).
pub type Grads = Vec<Option<Tensor>>;

impl Graph {
    /// An empty tape; `train = false` records no backward information (inference).
    pub fn new(train: bool) -> Self {
        Graph { nodes: Vec::new(), params: Vec::new(), train }
    }

    /// Whether this graph records gradients.
    pub fn is_train(&self) -> bool {
        self.train
    }

    fn push(&mut self, value: Tensor, op: Op, grad: bool) -> Var {
        self.nodes.push(Node { value, op, grad: grad && self.train });
        Var(self.nodes.len() - 1)
    }

    fn g(&self, v: Var) -> bool {
        self.nodes[v.0].grad
    }

    /// The value of a node.
    pub fn value(&self, v: Var) -> &Tensor {
        &self.nodes[v.0].value
    }

    /// A constant input (no gradient).
    pub fn input(&mut self, t: Tensor) -> Var {
        self.push(t, Op::Leaf, false)
    }

    /// A constant copy of `x`'s value: the same forward value, no gradient back to `x`.
    pub fn detach(&mut self, x: Var) -> Var {
        let t = self.value(x).clone();
        self.input(t)
    }

    /// Parameter `id` of `store` (one node per parameter and graph).
    pub fn param(&mut self, store: &ParamStore, id: ParamId) -> Var {
        if let Some(&(_, v)) = self.params.iter().find(|(p, _)| *p == id) {
            return v;
        }
        let v = self.push(store.value(id).clone(), Op::Param(id), true);
        self.params.push((id, v));
        v
    }

    /// Convolution (no padding) of x [N,C,H,W] with w [O,C,k,k] and bias b [O].
    pub fn conv2d(&mut self, x: Var, w: Var, b: Var, stride: usize) -> Var {
        self.conv2d_act(x, w, b, stride, false)
    }

    /// [`Graph::conv2d`] followed by a ReLU when `relu`, in one op (one pass less over
    /// the output, one tensor less on the tape).
    pub fn conv2d_act(&mut self, x: Var, w: Var, b: Var, stride: usize, relu: bool) -> Var {
        let (xs, ws) = (&self.value(x).shape, &self.value(w).shape);
        assert!(xs.len() == 4 && ws.len() == 4 && ws[1] == xs[1] && ws[2] == ws[3], "conv2d {xs:?} with {ws:?}");
        let geom = ConvGeom { c: xs[1], h: xs[2], w: xs[3], o: ws[0], k: ws[2], stride };
        let n = xs[0];
        let grad = self.g(x) || self.g(w) || self.g(b);
        let mut out = kernels::conv_forward(&geom, n, &self.value(x).data, &self.value(w).data, &self.value(b).data);
        if relu {
            out.par_chunks_mut(4096).for_each(|c| c.iter_mut().for_each(|v| *v = if *v < 0.0 { 0.0 } else { *v }));
        }
        let t = Tensor::new(&[n, geom.o, geom.ho(), geom.wo()], out);
        self.push(t, Op::Conv { x, w, b, geom, n, relu }, grad)
    }

    /// Padding of an NCHW map.
    pub fn pad(&mut self, x: Var, p: Pad) -> Var {
        let s = self.value(x).shape.clone();
        let (h, w) = (s[2], s[3]);
        let (ho, wo) = (h + p.top + p.bottom, w + p.left + p.right);
        let src = |i: isize, n: usize, mode: PadMode| -> Option<usize> {
            if (0..n as isize).contains(&i) {
                return Some(i as usize);
            }
            match mode {
                PadMode::Zero => None,
                PadMode::Replicate => Some(i.clamp(0, n as isize - 1) as usize),
                PadMode::Circular => Some(i.rem_euclid(n as isize) as usize),
            }
        };
        let mut map = Vec::with_capacity(ho * wo);
        for y in 0..ho {
            for xx in 0..wo {
                let sy = src(y as isize - p.top as isize, h, p.height);
                let sx = src(xx as isize - p.left as isize, w, p.width);
                map.push(sy.zip(sx).map(|(a, b)| a * w + b));
            }
        }
        let planes = s[0] * s[1];
        let xin = &self.value(x).data;
        let mut out = vec![0.0f32; planes * ho * wo];
        out.par_chunks_mut(ho * wo).zip(xin.par_chunks(h * w)).for_each(|(o, i)| {
            for (v, m) in o.iter_mut().zip(&map) {
                if let Some(j) = m {
                    *v = i[*j];
                }
            }
        });
        let grad = self.g(x);
        self.push(Tensor::new(&[s[0], s[1], ho, wo], out), Op::Pad { x, map, in_plane: h * w }, grad)
    }

    fn map_unary(&mut self, x: Var, f: impl Fn(f32) -> f32 + Sync, op: Op) -> Var {
        let t = self.value(x);
        let data: Vec<f32> = t.data.iter().map(|&v| f(v)).collect();
        let t = Tensor::new(&t.shape.clone(), data);
        let grad = self.g(x);
        self.push(t, op, grad)
    }

    /// max(x, 0); NaN stays NaN (`f32::max` would turn it into 0 and hide bad input).
    pub fn relu(&mut self, x: Var) -> Var {
        self.map_unary(x, |v| if v < 0.0 { 0.0 } else { v }, Op::Relu(x))
    }

    /// x for x > 0, slope·x otherwise.
    pub fn leaky_relu(&mut self, x: Var, slope: f32) -> Var {
        self.map_unary(x, move |v| if v > 0.0 { v } else { slope * v }, Op::LeakyRelu(x, slope))
    }

    /// 1 / (1 + e^−x), from e^−|x| by [`exp_nonpositive`] (libm's `expf` took ~12 % of a
    /// BioSLAM training step here, on G's output): 1 / (1 + e^−x) for x ≥ 0,
    /// e^x / (1 + e^x) otherwise; NaN stays NaN.
    pub fn sigmoid(&mut self, x: Var) -> Var {
        self.map_unary(x, sigmoid, Op::Sigmoid(x))
    }

    /// Nearest-neighbour upsampling ×2 of an NCHW map.
    pub fn upsample2(&mut self, x: Var) -> Var {
        let s = self.value(x).shape.clone();
        let (h, w) = (s[2], s[3]);
        let xin = &self.value(x).data;
        let mut out = vec![0.0f32; s[0] * s[1] * 4 * h * w];
        out.par_chunks_mut(4 * h * w).zip(xin.par_chunks(h * w)).for_each(|(o, i)| {
            for y in 0..2 * h {
                for xx in 0..2 * w {
                    o[y * 2 * w + xx] = i[(y / 2) * w + xx / 2];
                }
            }
        });
        let grad = self.g(x);
        self.push(Tensor::new(&[s[0], s[1], 2 * h, 2 * w], out), Op::Upsample2(x), grad)
    }

    /// x viewed as rows of its last dimension K, times a fixed K×M matrix.
    pub fn matmul_fixed(&mut self, x: Var, m: &Arc<Tensor>) -> Var {
        let xs = self.value(x).shape.clone();
        let (k, mm) = (m.shape[0], m.shape[1]);
        assert_eq!(*xs.last().unwrap(), k, "matmul_fixed {xs:?} × {:?}", m.shape);
        let rows = self.value(x).numel() / k;
        let mut out = vec![0.0f32; rows * mm];
        let xin = &self.value(x).data;
        const CH: usize = 64;
        out.par_chunks_mut(CH * mm).zip(xin.par_chunks(CH * k)).for_each(|(o, i)| {
            let r = i.len() / k;
            kernels::gemm(o, r, mm, k, i, false, &m.data, false, false);
        });
        let mut shape = xs;
        *shape.last_mut().unwrap() = mm;
        let grad = self.g(x);
        self.push(Tensor::new(&shape, out), Op::MatmulFixed { x, m: m.clone() }, grad)
    }

    /// Per-degree channel mix of spherical-harmonic coefficients: x [N,C,L²] (coefficient
    /// index l² + l + m), w [L,O,C] → y[n,o,lm] = Σ_c w[l,o,c]·x[n,c,lm].
    pub fn sh_mix(&mut self, x: Var, w: Var) -> Var {
        let (xs, ws) = (self.value(x).shape.clone(), self.value(w).shape.clone());
        let (n, c, nc) = (xs[0], xs[1], xs[2]);
        let (l_count, o) = (ws[0], ws[1]);
        assert!(ws[2] == c && nc == l_count * l_count, "sh_mix {xs:?} with {ws:?}");
        let (xv, wv) = (&self.value(x).data, &self.value(w).data);
        let mut out = vec![0.0f32; n * o * nc];
        out.par_chunks_mut(o * nc).zip(xv.par_chunks(c * nc)).for_each(|(yo, xi)| {
            let (mut xl, mut yl) = (Vec::new(), Vec::new());
            for l in 0..l_count {
                let m = 2 * l + 1;
                gather_cols(xi, c, nc, l * l, m, &mut xl);
                yl.resize(o * m, 0.0);
                kernels::gemm(&mut yl, o, m, c, &wv[l * o * c..(l + 1) * o * c], false, &xl, false, false);
                scatter_cols(&yl, o, nc, l * l, m, yo);
            }
        });
        let grad = self.g(x) || self.g(w);
        self.push(Tensor::new(&[n, o, nc], out), Op::ShMix { x, w, degrees: l_count }, grad)
    }

    /// Adds b[c] to every value of channel c of x [N,C,...].
    pub fn channel_bias(&mut self, x: Var, b: Var) -> Var {
        let s = self.value(x).shape.clone();
        let c = s[1];
        let inner: usize = s[2..].iter().product();
        let bv = self.value(b).data.clone();
        let mut t = self.value(x).clone();
        t.data.chunks_mut(inner).enumerate().for_each(|(i, ch)| ch.iter_mut().for_each(|v| *v += bv[i % c]));
        let grad = self.g(x) || self.g(b);
        self.push(t, Op::ChannelBias { x, b }, grad)
    }

    /// [N,A,B] → [N,B,A] (a 4-D [N,A,H,W] is read as [N,A,H·W]).
    pub fn transpose12(&mut self, x: Var) -> Var {
        let s = self.value(x).shape.clone();
        let (n, a) = (s[0], s[1]);
        let b: usize = s[2..].iter().product();
        let xin = &self.value(x).data;
        let mut out = vec![0.0f32; n * a * b];
        out.par_chunks_mut(a * b).zip(xin.par_chunks(a * b)).for_each(|(o, i)| transpose(i, a, b, o));
        let grad = self.g(x);
        self.push(Tensor::new(&[n, b, a], out), Op::Transpose12(x), grad)
    }

    /// L2-normalizes every contiguous group of `group` values (x / sqrt(Σx² + 1e-12)).
    pub fn l2_normalize(&mut self, x: Var, group: usize) -> Var {
        let mut t = self.value(x).clone();
        assert_eq!(t.numel() % group, 0, "l2_normalize groups of {group} in {:?}", t.shape);
        let norms: Vec<f32> = t
            .data
            .chunks_mut(group)
            .map(|g| {
                let n = (g.iter().map(|v| v * v).sum::<f32>() + 1e-12).sqrt();
                g.iter_mut().for_each(|v| *v /= n);
                n
            })
            .collect();
        let grad = self.g(x);
        self.push(t, Op::L2Norm { x, group, norms }, grad)
    }

    /// NetVLAD aggregation of local features x [N,P,D] with assignment weights w [K,D],
    /// b [K] and centroids c [K,D]: V[n,k,:] = Σ_p a_k(x_p)·(x_p − c_k), a = softmax over k
    /// of w_k·x_p + b_k. Output [N,K,D], not normalized.
    pub fn netvlad(&mut self, x: Var, w: Var, b: Var, c: Var) -> Var {
        let xs = self.value(x).shape.clone();
        let (n, p, d) = (xs[0], xs[1], xs[2]);
        let k = self.value(w).shape[0];
        assert!(self.value(w).shape == [k, d] && self.value(c).shape == [k, d], "netvlad shapes");
        let (xv, wv, bv, cv) = (&self.value(x).data, &self.value(w).data, &self.value(b).data, &self.value(c).data);
        let mut out = vec![0.0f32; n * k * d];
        let mut assign = vec![0.0f32; n * p * k];
        out.par_chunks_mut(k * d).zip(assign.par_chunks_mut(p * k)).zip(xv.par_chunks(p * d)).for_each(
            |((vo, a), xi)| {
                kernels::gemm(a, p, k, d, xi, false, wv, true, false);
                for row in a.chunks_mut(k) {
                    let mut mx = f32::NEG_INFINITY;
                    for (v, bb) in row.iter_mut().zip(bv) {
                        *v += bb;
                        mx = mx.max(*v);
                    }
                    let mut s = 0.0;
                    for v in row.iter_mut() {
                        *v = exp_nonpositive(*v - mx);
                        s += *v;
                    }
                    row.iter_mut().for_each(|v| *v /= s);
                }
                kernels::gemm(vo, k, d, p, a, true, xi, false, false);
                for kk in 0..k {
                    let ak: f32 = (0..p).map(|pp| a[pp * k + kk]).sum();
                    for dd in 0..d {
                        vo[kk * d + dd] -= ak * cv[kk * d + dd];
                    }
                }
            },
        );
        let grad = [x, w, b, c].iter().any(|&v| self.g(v));
        if !(grad && self.train) {
            assign = Vec::new();
        }
        self.push(Tensor::new(&[n, k, d], out), Op::NetVlad { x, w, b, c, assign }, grad)
    }

    /// The same values under another shape.
    pub fn reshape(&mut self, x: Var, shape: &[usize]) -> Var {
        let t = self.value(x).clone().reshaped(shape);
        let grad = self.g(x);
        self.push(t, Op::Reshape(x), grad)
    }

    /// x [N,I] · wᵀ + b with w [O,I], b [O].
    pub fn linear(&mut self, x: Var, w: Var, b: Var) -> Var {
        let (n, i) = (self.value(x).shape[0], self.value(x).shape[1]);
        let o = self.value(w).shape[0];
        let mut out = vec![0.0f32; n * o];
        for r in out.chunks_mut(o) {
            r.copy_from_slice(&self.value(b).data);
        }
        kernels::gemm(&mut out, n, o, i, &self.value(x).data, false, &self.value(w).data, true, true);
        let grad = self.g(x) || self.g(w) || self.g(b);
        self.push(Tensor::new(&[n, o], out), Op::Linear { x, w, b }, grad)
    }

    /// Mean over the spatial positions: [N,C,H,W] → [N,C].
    pub fn mean_spatial(&mut self, x: Var) -> Var {
        let s = self.value(x).shape.clone();
        let hw: usize = s[2..].iter().product();
        let data: Vec<f32> = self.value(x).data.chunks(hw).map(|c| c.iter().sum::<f32>() / hw as f32).collect();
        let grad = self.g(x);
        self.push(Tensor::new(&[s[0], s[1]], data), Op::MeanSpatial(x), grad)
    }

    fn zip_same(&mut self, a: Var, b: Var, f: impl Fn(f32, f32) -> f32, op: Op) -> Var {
        let (ta, tb) = (self.value(a), self.value(b));
        assert_eq!(ta.numel(), tb.numel(), "element-wise op on {:?} and {:?}", ta.shape, tb.shape);
        let data = ta.data.iter().zip(&tb.data).map(|(x, y)| f(*x, *y)).collect();
        let t = Tensor::new(&ta.shape.clone(), data);
        let grad = self.g(a) || self.g(b);
        self.push(t, op, grad)
    }

    /// a + b (same shape).
    pub fn add(&mut self, a: Var, b: Var) -> Var {
        self.zip_same(a, b, |x, y| x + y, Op::Add(a, b))
    }

    /// a − b (same shape).
    pub fn sub(&mut self, a: Var, b: Var) -> Var {
        self.zip_same(a, b, |x, y| x - y, Op::Sub(a, b))
    }

    /// s · x.
    pub fn scale(&mut self, x: Var, s: f32) -> Var {
        self.map_unary(x, move |v| s * v, Op::Scale(x, s))
    }

    /// Sum of all values → [1].
    pub fn sum(&mut self, x: Var) -> Var {
        let v = self.value(x).data.iter().map(|&v| v as f64).sum::<f64>() as f32;
        let grad = self.g(x);
        self.push(Tensor::scalar(v), Op::Sum(x), grad)
    }

    /// Mean of all values → [1].
    pub fn mean(&mut self, x: Var) -> Var {
        let t = self.value(x);
        let v = (t.data.iter().map(|&v| v as f64).sum::<f64>() / t.numel().max(1) as f64) as f32;
        let grad = self.g(x);
        self.push(Tensor::scalar(v), Op::Mean(x), grad)
    }

    /// Hardest-pair triplet loss per tuple over the rows of x [N,D] (paper eq. L_loc):
    /// max(d(x_a, x_p) + margin − d(x_a, x_n), 0) with the farthest positive and the
    /// nearest negative, d the squared L2 distance (`squared`, as the paper's equation) or
    /// the L2 distance. A tuple without positive or negative scores 0. Output [T].
    pub fn triplet(&mut self, x: Var, tuples: &[Tuple], margin: f32, squared: bool) -> Var {
        let t = self.value(x);
        let d = t.shape[1];
        let row = |i: usize| &t.data[i * d..(i + 1) * d];
        let dist = |a: usize, b: usize| {
            let s = row(a).iter().zip(row(b)).map(|(x, y)| (x - y) * (x - y)).sum::<f32>();
            if squared {
                s
            } else {
                (s + TRIPLET_EPS).sqrt()
            }
        };
        let mut losses = Vec::with_capacity(tuples.len());
        let mut chosen = Vec::with_capacity(tuples.len());
        for tu in tuples {
            let pos = tu.positives.iter().map(|&p| (dist(tu.anchor, p), p)).max_by(|a, b| a.0.total_cmp(&b.0));
            let neg = tu.negatives.iter().map(|&q| (dist(tu.anchor, q), q)).min_by(|a, b| a.0.total_cmp(&b.0));
            match (pos, neg) {
                // NaN propagates (the caller stops on a non-finite loss).
                (Some((dp, _)), Some((dn, _))) if (dp + margin - dn).is_nan() => {
                    losses.push(f32::NAN);
                    chosen.push(None);
                }
                (Some((dp, p)), Some((dn, q))) if dp + margin - dn > 0.0 => {
                    losses.push(dp + margin - dn);
                    chosen.push(Some((tu.anchor, p, q)));
                }
                _ => {
                    losses.push(0.0);
                    chosen.push(None);
                }
            }
        }
        let grad = self.g(x);
        self.push(Tensor::new(&[tuples.len()], losses), Op::Triplet { x, chosen, squared }, grad)
    }

    /// Mean absolute difference → [1].
    pub fn l1(&mut self, a: Var, b: Var) -> Var {
        let (ta, tb) = (self.value(a), self.value(b));
        assert_eq!(ta.numel(), tb.numel(), "l1 of {:?} and {:?}", ta.shape, tb.shape);
        let v = ta.data.iter().zip(&tb.data).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / ta.numel() as f64;
        let grad = self.g(a) || self.g(b);
        self.push(Tensor::scalar(v as f32), Op::L1(a, b), grad)
    }

    /// Mean squared difference → [1].
    pub fn mse(&mut self, a: Var, b: Var) -> Var {
        let (ta, tb) = (self.value(a), self.value(b));
        assert_eq!(ta.numel(), tb.numel(), "mse of {:?} and {:?}", ta.shape, tb.shape);
        let v = ta.data.iter().zip(&tb.data).map(|(x, y)| ((x - y) * (x - y)) as f64).sum::<f64>() / ta.numel() as f64;
        let grad = self.g(a) || self.g(b);
        self.push(Tensor::scalar(v as f32), Op::Mse(a, b), grad)
    }

    /// Mean binary cross-entropy of logits x against a constant target in [0,1] → [1].
    pub fn bce_with_logits(&mut self, x: Var, target: f32) -> Var {
        let t = self.value(x);
        let v = t.data.iter().map(|&z| (z.max(0.0) - z * target + (1.0 + (-z.abs()).exp()).ln()) as f64).sum::<f64>()
            / t.numel() as f64;
        let grad = self.g(x);
        self.push(Tensor::scalar(v as f32), Op::Bce { x, target }, grad)
    }

    /// Rows `idx` of x along its first dimension.
    pub fn gather(&mut self, x: Var, idx: &[usize]) -> Var {
        let t = self.value(x);
        let inner = t.numel() / t.shape[0];
        let mut data = Vec::with_capacity(idx.len() * inner);
        for &i in idx {
            data.extend_from_slice(&t.data[i * inner..(i + 1) * inner]);
        }
        let mut shape = t.shape.clone();
        shape[0] = idx.len();
        let grad = self.g(x);
        self.push(Tensor::new(&shape, data), Op::Gather { x, idx: idx.to_vec() }, grad)
    }

    /// Concatenation along the first dimension.
    pub fn concat(&mut self, parts: &[Var]) -> Var {
        let mut shape = self.value(parts[0]).shape.clone();
        shape[0] = parts.iter().map(|&p| self.value(p).shape[0]).sum();
        let mut data = Vec::with_capacity(shape.iter().product());
        for &p in parts {
            assert_eq!(self.value(p).shape[1..], shape[1..], "concat of mismatched shapes");
            data.extend_from_slice(&self.value(p).data);
        }
        let grad = parts.iter().any(|&p| self.g(p));
        self.push(Tensor::new(&shape, data), Op::Concat(parts.to_vec()), grad)
    }
}

/// e^x for x ≤ 0 (softmax after subtracting the maximum): range reduction x = n·ln2 + r,
/// |r| ≤ ln2/2 (Cody–Waite), a degree-6 Taylor polynomial of e^r and 2^n from the exponent bits.
/// Relative error below 3e−7 (tested against `f32::exp`); 0 below −87 (f32 underflow).
/// Measured: libm's `expf` took ~10 % of a training step in NetVLAD's soft assignment.
#[inline]
pub fn exp_nonpositive(x: f32) -> f32 {
    if x < -87.0 {
        return 0.0;
    }
    // Cody–Waite split of ln 2: n·LN2_HI is exact in f32 for |n| ≤ 128.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let n = (x * std::f32::consts::LOG2_E).round();
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let bits = ((n as i32 + 127) as u32) << 23;
    p * f32::from_bits(bits)
}

/// The logistic function 1 / (1 + e^−x) through [`exp_nonpositive`] (see [`Graph::sigmoid`]).
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    if x.is_nan() {
        return x;
    }
    let e = exp_nonpositive(-x.abs());
    if x >= 0.0 {
        1.0 / (1.0 + e)
    } else {
        e / (1.0 + e)
    }
}

/// Columns `start..start+m` of a rows×stride row-major matrix, as a contiguous rows×m one.
fn gather_cols(src: &[f32], rows: usize, stride: usize, start: usize, m: usize, out: &mut Vec<f32>) {
    out.clear();
    for r in 0..rows {
        out.extend_from_slice(&src[r * stride + start..r * stride + start + m]);
    }
}

/// Writes a contiguous rows×m matrix into columns `start..start+m` of a rows×stride one.
fn scatter_cols(src: &[f32], rows: usize, stride: usize, start: usize, m: usize, dst: &mut [f32]) {
    for r in 0..rows {
        dst[r * stride + start..r * stride + start + m].copy_from_slice(&src[r * m..(r + 1) * m]);
    }
}

/// `out (b×a) = inᵀ` for `inp` a×b row-major.
fn transpose(inp: &[f32], a: usize, b: usize, out: &mut [f32]) {
    const T: usize = 16;
    for i0 in (0..a).step_by(T) {
        for j0 in (0..b).step_by(T) {
            for i in i0..(i0 + T).min(a) {
                for j in j0..(j0 + T).min(b) {
                    out[j * a + i] = inp[i * b + j];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Graph, Pad, PadMode, Tensor};

    /// Every padding mode, every side, against the definition: out[y, x] = in[src(y), src(x)],
    /// with zero, clamped or wrapped indices.
    #[test]
    fn pad_matches_its_definition() {
        let (n, c, h, w) = (2usize, 3usize, 4usize, 5usize);
        let data: Vec<f32> = (0..n * c * h * w).map(|i| (i as f32 * 0.37).sin()).collect();
        let modes = [PadMode::Zero, PadMode::Replicate, PadMode::Circular];
        let src = |i: isize, len: usize, mode: PadMode| -> Option<usize> {
            match mode {
                _ if (0..len as isize).contains(&i) => Some(i as usize),
                PadMode::Zero => None,
                PadMode::Replicate => Some(i.clamp(0, len as isize - 1) as usize),
                PadMode::Circular => Some(i.rem_euclid(len as isize) as usize),
            }
        };
        for height in modes {
            for width in modes {
                for (top, bottom, left, right) in [(1, 1, 1, 1), (2, 0, 0, 3), (0, 0, 0, 0), (0, 3, 2, 1)] {
                    let p = Pad { top, bottom, left, right, height, width };
                    let mut g = Graph::new(false);
                    let x = g.input(Tensor::new(&[n, c, h, w], data.clone()));
                    let out = g.pad(x, p);
                    let (ho, wo) = (h + top + bottom, w + left + right);
                    let got = &g.value(out).data;
                    assert_eq!(g.value(out).shape, vec![n, c, ho, wo]);
                    for plane in 0..n * c {
                        for y in 0..ho {
                            for xx in 0..wo {
                                let sy = src(y as isize - top as isize, h, height);
                                let sx = src(xx as isize - left as isize, w, width);
                                let want = sy.zip(sx).map_or(0.0, |(a, b)| data[plane * h * w + a * w + b]);
                                assert_eq!(got[(plane * ho + y) * wo + xx], want, "{p:?} plane {plane} ({y}, {xx})");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn fast_exp_matches_libm() {
        let mut worst = 0.0f32;
        let mut x = 0.0f32;
        while x > -87.0 {
            let (a, b) = (super::exp_nonpositive(x), x.exp());
            worst = worst.max((a - b).abs() / b);
            x -= 0.0137;
        }
        assert!(worst < 3e-7, "relative error {worst}");
        assert_eq!(super::exp_nonpositive(0.0), 1.0);
        assert_eq!(super::exp_nonpositive(-100.0), 0.0);
    }

    #[test]
    fn fast_sigmoid_matches_the_logistic_function() {
        let mut x = -120.0f32;
        while x < 120.0 {
            let exact = 1.0 / (1.0 + (-(x as f64)).exp());
            let got = super::sigmoid(x) as f64;
            assert!((got - exact).abs() <= 1e-6 * exact.max(1e-30) + 1e-38, "σ({x}) = {got}, exact {exact}");
            // σ(−x) = 1 − σ(x), to f32 rounding.
            assert!((super::sigmoid(-x) as f64 - (1.0 - exact)).abs() < 1e-7, "symmetry at {x}");
            x += 0.0173;
        }
        assert_eq!(super::sigmoid(0.0), 0.5);
        assert_eq!(super::sigmoid(f32::INFINITY), 1.0);
        assert_eq!(super::sigmoid(f32::NEG_INFINITY), 0.0);
        assert!(super::sigmoid(f32::NAN).is_nan());
    }
}
