//! Adam (Kingma & Ba 2015) over a [`ParamStore`], with its state exposed for checkpoints.
use crate::graph::Grads;
use crate::params::ParamStore;
use crate::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// Adam hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamConfig {
    /// lr 1e-3, β = (0.9, 0.999), ε = 1e-8 (docs/methods.md: lr 1e-3 for these small nets; the authors used 1e-4).
    fn default() -> Self {
        AdamConfig { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
}

/// Adam state: first and second moments per parameter and the step count.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub config: AdamConfig,
    pub step: u64,
    pub m: Vec<Tensor>,
    pub v: Vec<Tensor>,
    /// Learning rate per parameter (empty: `config.lr` for every one). Derived from a
    /// method's parameters, not state: checkpoints do not hold it.
    pub lrs: Vec<f32>,
}

impl Adam {
    /// Fresh state for the parameters of `store`.
    pub fn new(config: AdamConfig, store: &ParamStore) -> Self {
        let zeros = || store.iter().map(|(_, t)| Tensor::zeros(&t.shape)).collect();
        Adam { config, step: 0, m: zeros(), v: zeros(), lrs: Vec::new() }
    }

    /// Fresh state with a learning rate per parameter of `store` (`lr_of(name)`), for
    /// networks whose parts learn at different rates (encoder, generator, discriminator).
    pub fn with_rates(config: AdamConfig, store: &ParamStore, lr_of: impl Fn(&str) -> f32) -> Self {
        let mut a = Adam::new(config, store);
        a.lrs = store.iter().map(|(name, _)| lr_of(name)).collect();
        a
    }

    /// One update of every parameter that has a gradient.
    pub fn step(&mut self, store: &mut ParamStore, grads: &Grads) {
        self.step += 1;
        let c = self.config;
        let bc1 = 1.0 - c.beta1.powi(self.step.min(i32::MAX as u64) as i32);
        let bc2 = 1.0 - c.beta2.powi(self.step.min(i32::MAX as u64) as i32);
        for (i, g) in grads.iter().enumerate() {
            let Some(g) = g else { continue };
            let lr = self.lrs.get(i).copied().unwrap_or(c.lr);
            let p = store.value_mut(super::params::ParamId(i));
            let (m, v) = (&mut self.m[i].data, &mut self.v[i].data);
            for (((p, g), m), v) in p.data.iter_mut().zip(&g.data).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = c.beta1 * *m + (1.0 - c.beta1) * g;
                *v = c.beta2 * *v + (1.0 - c.beta2) * g * g;
                let mh = *m / bc1;
                let vh = *v / bc2;
                *p -= lr * mh / (vh.sqrt() + c.eps);
            }
        }
    }
}

/// Adds `scale · src` into `dst` (both gradient sets over the same store).
pub fn add_grads(dst: &mut Grads, src: &Grads, scale: f32) {
    for (d, s) in dst.iter_mut().zip(src) {
        let Some(s) = s else { continue };
        match d {
            Some(d) => d.data.iter_mut().zip(&s.data).for_each(|(a, b)| *a += scale * b),
            None => *d = Some(Tensor::new(&s.shape, s.data.iter().map(|v| v * scale).collect())),
        }
    }
}
