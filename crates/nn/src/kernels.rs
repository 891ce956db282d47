//! Compute kernels: matrix products (faer) and the im2col lowering of 2-D convolution,
//! parallel over the images of a batch (rayon), one sequential matrix product per image.
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// `dst (m×n) = [dst +] op(a) · op(b)`, all row-major; `op` transposes when asked.
/// `a` is stored m×k (or k×m when `ta`), `b` k×n (or n×k when `tb`).
#[allow(clippy::too_many_arguments)]
pub fn gemm(dst: &mut [f32], m: usize, n: usize, k: usize, a: &[f32], ta: bool, b: &[f32], tb: bool, acc: bool) {
    debug_assert_eq!(dst.len(), m * n);
    debug_assert_eq!(a.len(), m * k);
    debug_assert_eq!(b.len(), k * n);
    let a = if ta { MatRef::from_row_major_slice(a, k, m).transpose() } else { MatRef::from_row_major_slice(a, m, k) };
    let b = if tb { MatRef::from_row_major_slice(b, n, k).transpose() } else { MatRef::from_row_major_slice(b, k, n) };
    let d = MatMut::from_row_major_slice_mut(dst, m, n);
    matmul(d, if acc { Accum::Add } else { Accum::Replace }, a, b, 1.0f32, Par::Seq);
}

/// Images per partial sum of a parallel reduction over a batch (fixed: deterministic sums).
pub const IMG_CHUNK: usize = 4;

/// Squared Euclidean distance, summed in 16 interleaved lanes (vectorized; the order is
/// fixed, so the result is the same on every machine and thread count).
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 16;
    let mut acc = [0.0f32; L];
    let (ca, cb) = (a.chunks_exact(L), b.chunks_exact(L));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..L {
            let d = x[l] - y[l];
            acc[l] += d * d;
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(x, y)| (x - y) * (x - y)).sum();
    acc.iter().sum::<f32>() + tail
}

/// `a += b` element-wise.
pub fn add_into(a: &mut [f32], b: &[f32]) {
    a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
}

/// Adds ordered partial results in order (deterministic reduction).
pub fn sum_partials<T>(parts: Vec<T>, zero: impl Fn() -> T, add: impl Fn(&mut T, &T)) -> T {
    let mut it = parts.into_iter();
    let Some(mut acc) = it.next() else { return zero() };
    for p in it {
        add(&mut acc, &p);
    }
    acc
}

/// Geometry of a convolution without padding (padding is its own op).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub k: usize,
    pub stride: usize,
}

impl ConvGeom {
    pub fn ho(&self) -> usize {
        (self.h - self.k) / self.stride + 1
    }
    pub fn wo(&self) -> usize {
        (self.w - self.k) / self.stride + 1
    }
    /// Rows of the lowered matrix: C·k·k.
    pub fn ckk(&self) -> usize {
        self.c * self.k * self.k
    }
    /// Output positions per image.
    pub fn howo(&self) -> usize {
        self.ho() * self.wo()
    }
}

fn im2col(g: &ConvGeom, x: &[f32], cols: &mut [f32]) {
    let (ho, wo, k, s) = (g.ho(), g.wo(), g.k, g.stride);
    let mut row = 0;
    for c in 0..g.c {
        let plane = &x[c * g.h * g.w..(c + 1) * g.h * g.w];
        for ky in 0..k {
            for kx in 0..k {
                let dst = &mut cols[row * ho * wo..(row + 1) * ho * wo];
                for oy in 0..ho {
                    let src = &plane[(oy * s + ky) * g.w + kx..];
                    let d = &mut dst[oy * wo..(oy + 1) * wo];
                    if s == 1 {
                        d.copy_from_slice(&src[..wo]);
                    } else {
                        for (ox, v) in d.iter_mut().enumerate() {
                            *v = src[ox * s];
                        }
                    }
                }
                row += 1;
            }
        }
    }
}

fn col2im_add(g: &ConvGeom, cols: &[f32], dx: &mut [f32]) {
    let (ho, wo, k, s) = (g.ho(), g.wo(), g.k, g.stride);
    let mut row = 0;
    for c in 0..g.c {
        let plane = &mut dx[c * g.h * g.w..(c + 1) * g.h * g.w];
        for ky in 0..k {
            for kx in 0..k {
                let src = &cols[row * ho * wo..(row + 1) * ho * wo];
                for oy in 0..ho {
                    let base = (oy * s + ky) * g.w + kx;
                    let sr = &src[oy * wo..(oy + 1) * wo];
                    if s == 1 {
                        plane[base..base + wo].iter_mut().zip(sr).for_each(|(a, b)| *a += b);
                    } else {
                        for (ox, v) in sr.iter().enumerate() {
                            plane[base + ox * s] += v;
                        }
                    }
                }
                row += 1;
            }
        }
    }
}

/// Forward convolution of `n` images: `out[n, o, :]` = W · im2col(x[n]) + b. The lowered
/// inputs live in one buffer per thread, reused image after image: the backward pass
/// lowers `x` again ([`conv_backward`]) instead of keeping C·k² floats per output
/// position of every image on the tape (≈ 300 MB per BioSLAM step, whose allocation,
/// page faults and memory traffic cost more than lowering twice).
pub fn conv_forward(g: &ConvGeom, n: usize, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    let (ckk, howo) = (g.ckk(), g.howo());
    let mut out = vec![0.0f32; n * g.o * howo];
    let in_len = g.c * g.h * g.w;
    out.par_chunks_mut(g.o * howo).zip(x.par_chunks(in_len)).for_each_init(
        || vec![0.0f32; ckk * howo],
        |cols, (oi, xi)| {
            im2col(g, xi, cols);
            for (o, row) in oi.chunks_mut(howo).enumerate() {
                row.fill(b[o]);
            }
            gemm(oi, g.o, howo, ckk, w, false, cols, false, true);
        },
    );
    out
}

/// Backward convolution: gradients of weights and bias (always) and of the input (when
/// `want_dx`), from the output gradient `dy` and the forward pass's input `x` (lowered
/// again here, image by image).
pub fn conv_backward(
    g: &ConvGeom,
    n: usize,
    dy: &[f32],
    x: &[f32],
    w: &[f32],
    want_dx: bool,
) -> (Vec<f32>, Vec<f32>, Option<Vec<f32>>) {
    let (ckk, howo) = (g.ckk(), g.howo());
    let in_len = g.c * g.h * g.w;
    debug_assert_eq!(x.len(), n * in_len);
    // Weight and bias gradients: partial sums over fixed chunks of images, added in chunk
    // order, so the result does not depend on the thread count or on work stealing (the
    // lowering buffer is reused across the chunks a thread takes; it is overwritten).
    let partials: Vec<(Vec<f32>, Vec<f32>)> = dy
        .par_chunks(IMG_CHUNK * g.o * howo)
        .zip(x.par_chunks(IMG_CHUNK * in_len))
        .map_init(
            || vec![0.0f32; ckk * howo],
            |cols, (dyc, xc)| {
                let (mut dw, mut db) = (vec![0.0f32; g.o * ckk], vec![0.0f32; g.o]);
                for (dyi, xi) in dyc.chunks(g.o * howo).zip(xc.chunks(in_len)) {
                    im2col(g, xi, cols);
                    gemm(&mut dw, g.o, ckk, howo, dyi, false, cols, true, true);
                    for (o, row) in dyi.chunks(howo).enumerate() {
                        db[o] += row.iter().sum::<f32>();
                    }
                }
                (dw, db)
            },
        )
        .collect();
    let (dw, db) = sum_partials(
        partials,
        || (vec![0.0f32; g.o * ckk], vec![0.0f32; g.o]),
        |a, b| {
            add_into(&mut a.0, &b.0);
            add_into(&mut a.1, &b.1);
        },
    );
    let dx = want_dx.then(|| {
        let mut dx = vec![0.0f32; n * in_len];
        dx.par_chunks_mut(in_len).zip(dy.par_chunks(g.o * howo)).for_each_init(
            || vec![0.0f32; ckk * howo],
            |dcols, (dxi, dyi)| {
                gemm(dcols, ckk, howo, g.o, w, true, dyi, false, false);
                col2im_add(g, dcols, dxi);
            },
        );
        dx
    });
    (dw, db, dx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The lowering by its definition: row (c, ky, kx), column (oy, ox) holds
    /// x[c, oy·s + ky, ox·s + kx].
    fn im2col_naive(g: &ConvGeom, x: &[f32]) -> Vec<f32> {
        let (ho, wo) = (g.ho(), g.wo());
        let mut out = Vec::with_capacity(g.ckk() * ho * wo);
        for c in 0..g.c {
            for ky in 0..g.k {
                for kx in 0..g.k {
                    for oy in 0..ho {
                        for ox in 0..wo {
                            out.push(x[(c * g.h + oy * g.stride + ky) * g.w + ox * g.stride + kx]);
                        }
                    }
                }
            }
        }
        out
    }

    /// The adjoint by its definition, scattered element by element in row order.
    fn col2im_naive(g: &ConvGeom, cols: &[f32]) -> Vec<f32> {
        let (ho, wo) = (g.ho(), g.wo());
        let mut dx = vec![0.0f32; g.c * g.h * g.w];
        let mut i = 0;
        for c in 0..g.c {
            for ky in 0..g.k {
                for kx in 0..g.k {
                    for oy in 0..ho {
                        for ox in 0..wo {
                            dx[(c * g.h + oy * g.stride + ky) * g.w + ox * g.stride + kx] += cols[i];
                            i += 1;
                        }
                    }
                }
            }
        }
        dx
    }

    proptest! {
        /// im2col and col2im_add equal their definitions bit for bit, for strides 1–3, odd
        /// and even sizes and kernels of 1–4.
        #[test]
        fn lowering_and_its_adjoint_match_their_definitions(
            c in 1usize..4, h in 4usize..12, w in 4usize..12, k in 1usize..5, stride in 1usize..4, seed in 0u64..1000,
        ) {
            prop_assume!(k <= h && k <= w);
            let g = ConvGeom { c, h, w, o: 1, k, stride };
            let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
            let mut next = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
            };
            let x: Vec<f32> = (0..c * h * w).map(|_| next()).collect();
            let mut cols = vec![f32::NAN; g.ckk() * g.howo()];
            im2col(&g, &x, &mut cols);
            prop_assert_eq!(&cols, &im2col_naive(&g, &x));
            let dy: Vec<f32> = (0..cols.len()).map(|_| next()).collect();
            let mut dx = vec![0.0f32; x.len()];
            col2im_add(&g, &dy, &mut dx);
            let want = col2im_naive(&g, &dy);
            prop_assert!(dx.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "{:?} vs {:?}", dx, want);
        }
    }

    proptest! {
        /// The laned sum equals the plain sum in f64 up to rounding, for every length
        /// (chunks and remainder).
        #[test]
        fn sq_dist_is_the_squared_distance(v in proptest::collection::vec((-10.0f32..10.0, -10.0f32..10.0), 0..100)) {
            let (a, b): (Vec<f32>, Vec<f32>) = v.into_iter().unzip();
            let exact: f64 = a.iter().zip(&b).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum();
            let got = sq_dist(&a, &b) as f64;
            prop_assert!((got - exact).abs() <= 1e-5 * exact.max(1.0), "{got} vs {exact}");
        }
    }
}
