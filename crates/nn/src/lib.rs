//! The project's own small deep-learning stack: tensors, a reverse-mode autodiff tape with
//! coarse hand-differentiated ops, layers, Adam and safetensors checkpoints.
//!
//! # Why our own, and not burn or candle
//! The issue measured, on this machine kind (2 threads, encoder + NetVLAD + triplet loss,
//! batch 30 of 3×64×64, Adam): PyTorch CPU ≈ 59 ms per step, burn 0.22 + flex ≈ 165–193 ms,
//! candle 0.11 ≈ 500 ms, burn-ndarray ≈ 3 s. The GPL network needs only a dozen coarse
//! ops (padded convolution, spherical-harmonic transform as fixed matmuls, per-degree
//! channel mix, NetVLAD, normalizations, losses). Written as whole-layer kernels over faer
//! matrix products (im2col lowering, one sequential product per image, images in parallel
//! with rayon) they are faster than a general framework's small-op graph, build in seconds
//! from crates.io, and their backward passes are checked against finite differences
//! (`tests/gradcheck.rs` of this crate). The measured figures against PyTorch are in the
//! harness's docs/performance.md (`benches/reference/`, `bench bench-train`).
//!
//! The methods never touch the tape directly beyond building forward passes from layers;
//! checkpointing and optimization go through [`checkpoint`] and [`optim`].
pub mod checkpoint;
pub mod error;
pub mod graph;
pub mod kernels;
pub mod kmeans;
pub mod layers;
pub mod optim;
pub mod params;
pub mod sht;
pub mod tensor;

pub use error::{Error, Result};
pub use graph::{Grads, Graph, Pad, PadMode, Tuple, Var};
pub use params::{ParamId, ParamStore};
pub use tensor::Tensor;

/// Central finite-difference check of the gradient of a scalar function of the parameters:
/// returns the largest relative error max|g − ĝ| / max(|g|, |ĝ|, floor) over up to
/// `samples` coordinates of each parameter (f64 accumulation of the two evaluations).
pub fn gradcheck(
    store: &mut ParamStore,
    loss: &dyn Fn(&mut Graph, &ParamStore) -> Var,
    eps: f32,
    samples: usize,
    floor: f32,
) -> f32 {
    let mut g = Graph::new(true);
    let l = loss(&mut g, store);
    let grads = g.backward(l, store.len());
    let eval = |s: &ParamStore| {
        let mut g = Graph::new(false);
        let l = loss(&mut g, s);
        g.value(l).item() as f64
    };
    let mut worst = 0.0f32;
    let ids: Vec<_> = store.ids().collect();
    for id in ids {
        let n = store.value(id).numel();
        let step = (n / samples.max(1)).max(1);
        for j in (0..n).step_by(step).take(samples) {
            let orig = store.value(id).data[j];
            store.value_mut(id).data[j] = orig + eps;
            let up = eval(store);
            store.value_mut(id).data[j] = orig - eps;
            let down = eval(store);
            store.value_mut(id).data[j] = orig;
            let num = ((up - down) / (2.0 * eps as f64)) as f32;
            let ana = grads[id.0].as_ref().map(|t| t.data[j]).unwrap_or(0.0);
            let err = (num - ana).abs() / num.abs().max(ana.abs()).max(floor);
            worst = worst.max(err);
        }
    }
    worst
}
