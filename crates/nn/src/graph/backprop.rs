//! The backward rules of the tape: [`Graph::backward`] walks the nodes of one forward pass
//! in reverse and applies, per op, the hand-derived gradient of that op (each checked
//! against finite differences in the crate's `tests/gradcheck.rs`). The ops, their forward
//! passes and the tape itself are in the parent module; this module only reads them.
use super::{gather_cols, scatter_cols, sigmoid, transpose, Grads, Graph, Op, Var, TRIPLET_EPS};
use crate::kernels::{self, add_into, sum_partials, IMG_CHUNK};
use crate::tensor::Tensor;
use rayon::prelude::*;

impl Graph {
    /// Gradients of the scalar `loss` with respect to the parameters of a store of
    /// `n_params` parameters.
    pub fn backward(&self, loss: Var, n_params: usize) -> Grads {
        assert!(self.train, "backward on an inference graph");
        assert_eq!(self.value(loss).numel(), 1, "backward from a non-scalar");
        let mut grads: Vec<Option<Tensor>> = (0..=loss.0).map(|_| None).collect();
        grads[loss.0] = Some(Tensor::scalar(1.0));
        let mut out: Grads = vec![None; n_params];
        for i in (0..=loss.0).rev() {
            let Some(gy) = grads[i].take() else { continue };
            if !self.nodes[i].grad {
                continue;
            }
            self.backward_node(i, gy, &mut grads, &mut out);
        }
        out
    }

    fn backward_node(&self, i: usize, gy: Tensor, grads: &mut [Option<Tensor>], out: &mut Grads) {
        let node = &self.nodes[i];
        let y = &node.value;
        let mut acc = |v: Var, g: Tensor| {
            if !self.nodes[v.0].grad {
                return;
            }
            match &mut grads[v.0] {
                Some(t) => t.add_assign(&g),
                slot => *slot = Some(g),
            }
        };
        let like = |v: Var, data: Vec<f32>| Tensor::new(&self.value(v).shape, data);
        match &node.op {
            Op::Leaf => {}
            Op::Param(id) => match &mut out[id.0] {
                Some(t) => t.add_assign(&gy),
                slot => *slot = Some(gy),
            },
            Op::Conv { x, w, b, geom, n, relu } => {
                let mut gy = gy;
                if *relu {
                    gy.data.par_chunks_mut(4096).zip(y.data.par_chunks(4096)).for_each(|(g, v)| {
                        g.iter_mut().zip(v).for_each(|(g, v)| {
                            if *v <= 0.0 {
                                *g = 0.0
                            }
                        })
                    });
                }
                let wv = &self.value(*w).data;
                let (dw, db, dx) = kernels::conv_backward(geom, *n, &gy.data, &self.value(*x).data, wv, self.g(*x));
                acc(*w, like(*w, dw));
                acc(*b, like(*b, db));
                if let Some(dx) = dx {
                    acc(*x, like(*x, dx));
                }
            }
            Op::Pad { x, map, in_plane } => {
                let plane_out = map.len();
                let mut dx = vec![0.0f32; self.value(*x).numel()];
                dx.par_chunks_mut(*in_plane).zip(gy.data.par_chunks(plane_out)).for_each(|(d, g)| {
                    for (gv, m) in g.iter().zip(map) {
                        if let Some(j) = m {
                            d[*j] += gv;
                        }
                    }
                });
                acc(*x, like(*x, dx));
            }
            Op::Relu(x) => {
                let d = gy.data.iter().zip(&y.data).map(|(g, v)| if *v > 0.0 { *g } else { 0.0 }).collect();
                acc(*x, like(*x, d));
            }
            Op::LeakyRelu(x, s) => {
                let xv = &self.value(*x).data;
                let d = gy.data.iter().zip(xv).map(|(g, v)| if *v > 0.0 { *g } else { s * g }).collect();
                acc(*x, like(*x, d));
            }
            Op::Sigmoid(x) => {
                let d = gy.data.iter().zip(&y.data).map(|(g, v)| g * v * (1.0 - v)).collect();
                acc(*x, like(*x, d));
            }
            Op::Upsample2(x) => {
                let s = &self.value(*x).shape;
                let (h, w) = (s[2], s[3]);
                let mut dx = vec![0.0f32; self.value(*x).numel()];
                dx.par_chunks_mut(h * w).zip(gy.data.par_chunks(4 * h * w)).for_each(|(d, g)| {
                    for yy in 0..2 * h {
                        for xx in 0..2 * w {
                            d[(yy / 2) * w + xx / 2] += g[yy * 2 * w + xx];
                        }
                    }
                });
                acc(*x, like(*x, dx));
            }
            Op::MatmulFixed { x, m } => {
                let (k, mm) = (m.shape[0], m.shape[1]);
                let mut dx = vec![0.0f32; self.value(*x).numel()];
                const CH: usize = 64;
                dx.par_chunks_mut(CH * k).zip(gy.data.par_chunks(CH * mm)).for_each(|(d, g)| {
                    let r = g.len() / mm;
                    kernels::gemm(d, r, k, mm, g, false, &m.data, true, false);
                });
                acc(*x, like(*x, dx));
            }
            Op::ShMix { x, w, degrees } => {
                let (xs, ws) = (&self.value(*x).shape, &self.value(*w).shape);
                let (c, nc, o, l_count) = (xs[1], xs[2], ws[1], *degrees);
                let (xv, wv) = (&self.value(*x).data, &self.value(*w).data);
                if self.g(*w) {
                    let parts: Vec<Vec<f32>> = gy
                        .data
                        .par_chunks(IMG_CHUNK * o * nc)
                        .zip(xv.par_chunks(IMG_CHUNK * c * nc))
                        .map(|(gc, xc)| {
                            let mut dw = vec![0.0f32; l_count * o * c];
                            let (mut gl, mut xl) = (Vec::new(), Vec::new());
                            for (g, xi) in gc.chunks(o * nc).zip(xc.chunks(c * nc)) {
                                for l in 0..l_count {
                                    let m = 2 * l + 1;
                                    gather_cols(g, o, nc, l * l, m, &mut gl);
                                    gather_cols(xi, c, nc, l * l, m, &mut xl);
                                    let dwl = &mut dw[l * o * c..(l + 1) * o * c];
                                    kernels::gemm(dwl, o, c, m, &gl, false, &xl, true, true);
                                }
                            }
                            dw
                        })
                        .collect();
                    let dw = sum_partials(parts, || vec![0.0f32; l_count * o * c], |a, b| add_into(a, b));
                    acc(*w, like(*w, dw));
                }
                if self.g(*x) {
                    let mut dx = vec![0.0f32; self.value(*x).numel()];
                    dx.par_chunks_mut(c * nc).zip(gy.data.par_chunks(o * nc)).for_each(|(d, g)| {
                        let (mut gl, mut dl) = (Vec::new(), Vec::new());
                        for l in 0..l_count {
                            let m = 2 * l + 1;
                            gather_cols(g, o, nc, l * l, m, &mut gl);
                            dl.resize(c * m, 0.0);
                            kernels::gemm(&mut dl, c, m, o, &wv[l * o * c..(l + 1) * o * c], true, &gl, false, false);
                            scatter_cols(&dl, c, nc, l * l, m, d);
                        }
                    });
                    acc(*x, like(*x, dx));
                }
            }
            Op::ChannelBias { x, b } => {
                let s = &self.value(*x).shape;
                let c = s[1];
                let inner: usize = s[2..].iter().product();
                let mut db = vec![0.0f32; c];
                for (i, ch) in gy.data.chunks(inner).enumerate() {
                    db[i % c] += ch.iter().sum::<f32>();
                }
                acc(*b, like(*b, db));
                acc(*x, gy.reshaped(&self.value(*x).shape));
            }
            Op::Transpose12(x) => {
                let s = &y.shape;
                let (n, b, a) = (s[0], s[1], s[2]);
                let mut dx = vec![0.0f32; n * a * b];
                dx.par_chunks_mut(a * b).zip(gy.data.par_chunks(a * b)).for_each(|(d, g)| transpose(g, b, a, d));
                acc(*x, like(*x, dx));
            }
            Op::L2Norm { x, group, norms } => {
                let mut dx = gy.data;
                for ((d, yv), n) in dx.chunks_mut(*group).zip(y.data.chunks(*group)).zip(norms) {
                    let dot: f32 = d.iter().zip(yv).map(|(a, b)| a * b).sum();
                    d.iter_mut().zip(yv).for_each(|(g, yy)| *g = (*g - yy * dot) / n);
                }
                acc(*x, like(*x, dx));
            }
            Op::NetVlad { x, w, b, c, assign } => {
                let xs = &self.value(*x).shape;
                let (p, d) = (xs[1], xs[2]);
                let k = self.value(*w).shape[0];
                let (xv, wv, cv) = (&self.value(*x).data, &self.value(*w).data, &self.value(*c).data);
                let mut dx = vec![0.0f32; xv.len()];
                let zero = || (vec![0.0f32; k * d], vec![0.0f32; k], vec![0.0f32; k * d]);
                let parts: Vec<_> = dx
                    .par_chunks_mut(IMG_CHUNK * p * d)
                    .zip(xv.par_chunks(IMG_CHUNK * p * d))
                    .zip(assign.par_chunks(IMG_CHUNK * p * k))
                    .zip(gy.data.par_chunks(IMG_CHUNK * k * d))
                    .map(|(((dxc, xc), ac), gc)| {
                        let (mut dw, mut db, mut dc) = zero();
                        let items =
                            dxc.chunks_mut(p * d).zip(xc.chunks(p * d)).zip(ac.chunks(p * k)).zip(gc.chunks(k * d));
                        for (((dxi, xi), a), g) in items {
                            // dc, and e_k = Σ_d g[k,d]·c[k,d]
                            let mut e = vec![0.0f32; k];
                            for kk in 0..k {
                                let ak: f32 = (0..p).map(|pp| a[pp * k + kk]).sum();
                                for dd in 0..d {
                                    dc[kk * d + dd] -= g[kk * d + dd] * ak;
                                    e[kk] += g[kk * d + dd] * cv[kk * d + dd];
                                }
                            }
                            // da = x·gᵀ − e ; dx = a·g
                            let mut da = vec![0.0f32; p * k];
                            kernels::gemm(&mut da, p, k, d, xi, false, g, true, false);
                            kernels::gemm(dxi, p, d, k, a, false, g, false, true);
                            // softmax backward → ds (in place of da)
                            for (dr, ar) in da.chunks_mut(k).zip(a.chunks(k)) {
                                dr.iter_mut().zip(&e).for_each(|(v, ee)| *v -= ee);
                                let s: f32 = dr.iter().zip(ar).map(|(u, v)| u * v).sum();
                                dr.iter_mut().zip(ar).for_each(|(u, v)| *u = v * (*u - s));
                            }
                            kernels::gemm(&mut dw, k, d, p, &da, true, xi, false, true);
                            for dr in da.chunks(k) {
                                add_into(&mut db, dr);
                            }
                            kernels::gemm(dxi, p, d, k, &da, false, wv, false, true);
                        }
                        (dw, db, dc)
                    })
                    .collect();
                let (dw, db, dc) = sum_partials(parts, zero, |a, b| {
                    add_into(&mut a.0, &b.0);
                    add_into(&mut a.1, &b.1);
                    add_into(&mut a.2, &b.2);
                });
                acc(*x, like(*x, dx));
                acc(*w, like(*w, dw));
                acc(*b, like(*b, db));
                acc(*c, like(*c, dc));
            }
            Op::Reshape(x) => acc(*x, gy.reshaped(&self.value(*x).shape)),
            Op::Linear { x, w, b } => {
                let (n, i) = (self.value(*x).shape[0], self.value(*x).shape[1]);
                let o = self.value(*w).shape[0];
                let mut dx = vec![0.0f32; n * i];
                kernels::gemm(&mut dx, n, i, o, &gy.data, false, &self.value(*w).data, false, false);
                let mut dw = vec![0.0f32; o * i];
                kernels::gemm(&mut dw, o, i, n, &gy.data, true, &self.value(*x).data, false, false);
                let mut db = vec![0.0f32; o];
                for r in gy.data.chunks(o) {
                    db.iter_mut().zip(r).for_each(|(a, b)| *a += b);
                }
                acc(*x, like(*x, dx));
                acc(*w, like(*w, dw));
                acc(*b, like(*b, db));
            }
            Op::MeanSpatial(x) => {
                let s = &self.value(*x).shape;
                let hw: usize = s[2..].iter().product();
                let mut dx = vec![0.0f32; self.value(*x).numel()];
                for (d, g) in dx.chunks_mut(hw).zip(&gy.data) {
                    d.fill(g / hw as f32);
                }
                acc(*x, like(*x, dx));
            }
            Op::Add(a, b) => {
                acc(*a, like(*a, gy.data.clone()));
                acc(*b, like(*b, gy.data));
            }
            Op::Sub(a, b) => {
                acc(*a, like(*a, gy.data.clone()));
                acc(*b, like(*b, gy.data.iter().map(|v| -v).collect()));
            }
            Op::Scale(x, s) => acc(*x, like(*x, gy.data.iter().map(|v| v * s).collect())),
            Op::Sum(x) => {
                let g = gy.item();
                acc(*x, like(*x, vec![g; self.value(*x).numel()]));
            }
            Op::Mean(x) => {
                let n = self.value(*x).numel().max(1);
                let g = gy.item() / n as f32;
                acc(*x, like(*x, vec![g; self.value(*x).numel()]));
            }
            Op::Triplet { x, chosen, squared } => {
                let t = self.value(*x);
                let d = t.shape[1];
                let row = |i: usize| &t.data[i * d..(i + 1) * d];
                // ∂d/∂x_a = 2(x_a − x_b) for squared distances, (x_a − x_b)/d for L2.
                let scale = |a: usize, b: usize| {
                    if *squared {
                        2.0
                    } else {
                        let s: f32 = row(a).iter().zip(row(b)).map(|(x, y)| (x - y) * (x - y)).sum();
                        1.0 / (s + TRIPLET_EPS).sqrt()
                    }
                };
                let mut dx = vec![0.0f32; t.numel()];
                for (g, ch) in gy.data.iter().zip(chosen) {
                    let Some((a, p, q)) = *ch else { continue };
                    let (sp, sq) = (g * scale(a, p), g * scale(a, q));
                    for j in 0..d {
                        let (xa, xp, xq) = (t.data[a * d + j], t.data[p * d + j], t.data[q * d + j]);
                        dx[a * d + j] += sp * (xa - xp) - sq * (xa - xq);
                        dx[p * d + j] -= sp * (xa - xp);
                        dx[q * d + j] += sq * (xa - xq);
                    }
                }
                acc(*x, like(*x, dx));
            }
            Op::L1(a, b) => {
                let (ta, tb) = (self.value(*a), self.value(*b));
                let s = gy.item() / ta.numel() as f32;
                let d: Vec<f32> = ta.data.iter().zip(&tb.data).map(|(x, y)| s * sign(x - y)).collect();
                acc(*b, like(*b, d.iter().map(|v| -v).collect()));
                acc(*a, like(*a, d));
            }
            Op::Mse(a, b) => {
                let (ta, tb) = (self.value(*a), self.value(*b));
                let s = 2.0 * gy.item() / ta.numel() as f32;
                let d: Vec<f32> = ta.data.iter().zip(&tb.data).map(|(x, y)| s * (x - y)).collect();
                acc(*b, like(*b, d.iter().map(|v| -v).collect()));
                acc(*a, like(*a, d));
            }
            Op::Bce { x, target } => {
                let t = self.value(*x);
                let s = gy.item() / t.numel() as f32;
                let d = t.data.iter().map(|&z| s * (sigmoid(z) - target)).collect();
                acc(*x, like(*x, d));
            }
            Op::Gather { x, idx } => {
                let t = self.value(*x);
                let inner = t.numel() / t.shape[0];
                let mut dx = vec![0.0f32; t.numel()];
                for (r, &i) in idx.iter().enumerate() {
                    dx[i * inner..(i + 1) * inner]
                        .iter_mut()
                        .zip(&gy.data[r * inner..(r + 1) * inner])
                        .for_each(|(a, b)| *a += b);
                }
                acc(*x, like(*x, dx));
            }
            Op::Concat(parts) => {
                let mut off = 0;
                for &p in parts {
                    let n = self.value(p).numel();
                    acc(p, like(p, gy.data[off..off + n].to_vec()));
                    off += n;
                }
            }
        }
    }
}

fn sign(v: f32) -> f32 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}
