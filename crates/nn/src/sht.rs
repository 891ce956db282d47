//! Real spherical-harmonic transform on the Driscoll–Healy grid, as fixed matrices.
//!
//! Grid of bandwidth B: 2B rows β_j = π(2j+1)/(4B) (colatitude, row 0 at the top) and 2B
//! columns α_k = 2πk/(2B) (azimuth; a circular column shift is a rotation about the pole).
//! Real harmonics, coefficient index l² + l + m for l < B, −l ≤ m ≤ l:
//! Y_l0 = λ_l^0(cos β), Y_lm = √2 λ_l^m(cos β) cos(mα), Y_l,−m = √2 λ_l^m(cos β) sin(mα),
//! with λ_l^m the orthonormalized associated Legendre functions, computed by the stable
//! three-term recurrence in f64. Analysis with the Driscoll–Healy quadrature weights
//! w_j = (2/B)·sin(β_j)·Σ_{k<B} sin((2j+1)(2k+1)π/(4B))/(2k+1) (they sum to 2):
//! f_lm = (2π/2B) Σ_j w_j Σ_k f(β_j, α_k)·Y_lm(β_j, α_k). It is exact (orthonormal) for
//! every l < B; the matrices are stored in f32 and applied as one matmul each.
use crate::tensor::Tensor;
use std::f64::consts::PI;
use std::sync::Arc;

/// Analysis and synthesis matrices of bandwidth B.
#[derive(Debug, Clone)]
pub struct Sht {
    pub bandwidth: usize,
    /// [4B², B²]: grid values (row-major j·2B + k) → coefficients.
    pub analysis: Arc<Tensor>,
    /// [B², 4B²]: coefficients → grid values.
    pub synthesis: Arc<Tensor>,
}

/// Driscoll–Healy quadrature weights of bandwidth `b` (2b values).
pub fn dh_weights(b: usize) -> Vec<f64> {
    let bf = b as f64;
    (0..2 * b)
        .map(|j| {
            let jf = (2 * j + 1) as f64;
            let s: f64 = (0..b).map(|k| ((jf * (2 * k + 1) as f64) * PI / (4.0 * bf)).sin() / (2 * k + 1) as f64).sum();
            (2.0 / bf) * (PI * jf / (4.0 * bf)).sin() * s
        })
        .collect()
}

/// Orthonormalized associated Legendre functions λ_l^m(x) for all 0 ≤ m ≤ l < lmax,
/// indexed l·(l+1)/2 + m: ∫_{-1}^{1} λ_l^m(x)² dx = 1/(2π).
pub fn legendre(lmax: usize, x: f64) -> Vec<f64> {
    let idx = |l: usize, m: usize| l * (l + 1) / 2 + m;
    let mut p = vec![0.0f64; lmax * (lmax + 1) / 2];
    if lmax == 0 {
        return p;
    }
    let s = (1.0 - x * x).max(0.0).sqrt();
    let mut pmm = (1.0 / (4.0 * PI)).sqrt();
    for m in 0..lmax {
        if m > 0 {
            pmm *= -((2 * m + 1) as f64 / (2 * m) as f64).sqrt() * s;
        }
        p[idx(m, m)] = pmm;
        if m + 1 < lmax {
            p[idx(m + 1, m)] = x * ((2 * m + 3) as f64).sqrt() * pmm;
        }
        for l in m + 2..lmax {
            let (lf, mf) = (l as f64, m as f64);
            let a = ((4.0 * lf * lf - 1.0) / (lf * lf - mf * mf)).sqrt();
            let b = (((lf - 1.0).powi(2) - mf * mf) / (4.0 * (lf - 1.0).powi(2) - 1.0)).sqrt();
            p[idx(l, m)] = a * (x * p[idx(l - 1, m)] - b * p[idx(l - 2, m)]);
        }
    }
    p
}

/// The real harmonic values Y_lm(β, α) for l < b, index l² + l + m.
pub fn real_harmonics(b: usize, beta: f64, alpha: f64) -> Vec<f64> {
    let lam = legendre(b, beta.cos());
    let mut y = vec![0.0f64; b * b];
    for l in 0..b {
        for m in 0..=l {
            let v = lam[l * (l + 1) / 2 + m];
            if m == 0 {
                y[l * l + l] = v;
            } else {
                let r = std::f64::consts::SQRT_2 * v;
                y[l * l + l + m] = r * (m as f64 * alpha).cos();
                y[l * l + l - m] = r * (m as f64 * alpha).sin();
            }
        }
    }
    y
}

impl Sht {
    /// The transform of bandwidth `b` (grid 2b × 2b).
    pub fn new(b: usize) -> Self {
        assert!(b >= 1, "bandwidth must be ≥ 1");
        let n = 2 * b;
        let nc = b * b;
        let w = dh_weights(b);
        let mut analysis = vec![0.0f32; n * n * nc];
        let mut synthesis = vec![0.0f32; nc * n * n];
        for (j, wj) in w.iter().enumerate() {
            let beta = PI * (2 * j + 1) as f64 / (4 * b) as f64;
            for k in 0..n {
                let alpha = 2.0 * PI * k as f64 / n as f64;
                let y = real_harmonics(b, beta, alpha);
                let g = j * n + k;
                let q = (2.0 * PI / n as f64) * wj;
                for (c, v) in y.iter().enumerate() {
                    analysis[g * nc + c] = (q * v) as f32;
                    synthesis[c * n * n + g] = *v as f32;
                }
            }
        }
        Sht {
            bandwidth: b,
            analysis: Arc::new(Tensor::new(&[n * n, nc], analysis)),
            synthesis: Arc::new(Tensor::new(&[nc, n * n], synthesis)),
        }
    }

    /// Coefficients of one grid (2B·2B values, row-major).
    pub fn analyze(&self, grid: &[f32]) -> Vec<f32> {
        let nc = self.bandwidth * self.bandwidth;
        let mut out = vec![0.0f32; nc];
        super::kernels::gemm(&mut out, 1, nc, grid.len(), grid, false, &self.analysis.data, false, false);
        out
    }

    /// Grid values of coefficients.
    pub fn synthesize(&self, coeffs: &[f32]) -> Vec<f32> {
        let g = 4 * self.bandwidth * self.bandwidth;
        let mut out = vec![0.0f32; g];
        super::kernels::gemm(&mut out, 1, g, coeffs.len(), coeffs, false, &self.synthesis.data, false, false);
        out
    }
}

/// Power per degree, Σ_m f_lm², of coefficients with index l² + l + m.
pub fn degree_power(coeffs: &[f32], b: usize) -> Vec<f32> {
    (0..b).map(|l| coeffs[l * l..(l + 1) * (l + 1)].iter().map(|v| v * v).sum()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_two() {
        for b in [2, 4, 8, 16] {
            let s: f64 = dh_weights(b).iter().sum();
            assert!((s - 2.0).abs() < 1e-12, "b={b}: {s}");
        }
    }

    #[test]
    fn legendre_matches_closed_forms() {
        // λ_1^0 = sqrt(3/4π)·x, λ_2^0 = sqrt(5/4π)·(3x²−1)/2, |λ_1^1| = sqrt(3/8π)·sqrt(1−x²).
        let x = 0.3f64;
        let p = legendre(3, x);
        assert!((p[1] - (3.0 / (4.0 * PI)).sqrt() * x).abs() < 1e-14);
        assert!((p[3] - (5.0 / (4.0 * PI)).sqrt() * (3.0 * x * x - 1.0) / 2.0).abs() < 1e-14);
        assert!((p[2].abs() - (3.0 / (8.0 * PI)).sqrt() * (1.0 - x * x).sqrt()).abs() < 1e-14);
    }
}
