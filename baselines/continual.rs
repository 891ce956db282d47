//! The regularization baselines on the GPL network: `si` (Synaptic Intelligence, Zenke,
//! Poole & Ganguli 2017) and `ewc` (Elastic Weight Consolidation, Kirkpatrick et al. 2017,
//! online variant of Schwarz et al. 2018). Both train like `finetune` (L_loc on the current
//! segment, nothing kept) plus a quadratic penalty s · Σ_i Ω_i (θ_i − θ̃_i)² that holds
//! important parameters near their values at the end of the previous domains. The domains
//! of the stream are the tasks: importances are consolidated when a new domain begins.
//!
//! - **SI**: per parameter the path integral ω_i += −g_i · Δθ_i after every Adam step
//!   (g: gradient of the task loss L_loc alone, Δθ: the step taken); when a domain ends,
//!   Ω_i += max(0, ω_i / ((θ_i − θ̃_i)² + ξ)), θ̃ ← θ, ω ← 0. Strength s = c. The clamp at 0 is
//!   ours (a negative ω, a parameter that went uphill on the task loss, would otherwise
//!   reward moving it).
//! - **EWC (online)**: the diagonal Fisher F_i is estimated at the end of every segment as the
//!   mean squared gradient of L_loc over the segment's mini-batches (empirical Fisher on
//!   batches: the loss is defined on tuples, not on single samples), averaged over the
//!   domain's segments; when a domain ends, Ω ← γ_ewc · Ω + F_domain and θ̃ ← θ. Strength
//!   s = λ/2 (the penalty is λ/2 · Σ F (θ − θ̃)²).
//!
//! Defaults, chosen by the tuning procedure (docs/tuning.md: development protocol, 3 seeds,
//! `seen` split; the configurations tried and their numbers in docs/experiments/tuning.md):
//! SI lr 3 × 10⁻⁴ and c = 1 (of c ∈ {0.01, 0.1, 1, 10}, all tied on the `seen` ACC; c = 1
//! forgot least; Zenke et al. use c ∈ [0.1, 1]), ξ = 0.1 (not tuned); EWC lr 1 × 10⁻³ and
//! λ = 5000 (of λ ∈ {50, 500, 5000, 50000}: 5000 tied with 500 and forgot less; 50000 fell
//! behind), γ_ewc = 1 (plain accumulation, not tuned). The untuned starting points were
//! c = 0.1 and λ = 500 (the penalty of a typical drift of 0.01 per parameter at a
//! mean-squared gradient of 1e-4 over 58 k parameters of the order of L_loc).
use crate::gpl::train::{make_batch, plan_epoch, positive_lists, TrainConfig};
use crate::gpl::Gpl;
use crate::nn::graph::Grads;
use crate::nn::params::{ParamId, ParamStore};
use crate::nn::{Graph, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::Segment;
use crate::gpl::GplParams;
use crate::method::{nonnegative, MethodParams};
use crate::TUNED_LR_3E4;
use lifelong_core::gpl_docs;

/// Parameters of `si`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SiParams {
    #[serde(flatten)]
    pub net: GplParams,
    pub c: f32,
    pub xi: f32,
}

impl Default for SiParams {
    fn default() -> Self {
        SiParams { net: GplParams { lr: TUNED_LR_3E4, ..GplParams::default() }, c: 1.0, xi: 0.1 }
    }
}

impl MethodParams for SiParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!(
        ("c", "strength c of the surrogate loss c · Σ Ω (θ − θ̃)²"),
        ("xi", "damping ξ of Ω += ω / ((Δθ)² + ξ)"),
    );

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()?;
        nonnegative(&[("c", self.c), ("xi", self.xi)])
    }
}

/// Parameters of `ewc`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EwcParams {
    #[serde(flatten)]
    pub net: GplParams,
    pub lambda: f32,
    pub decay: f32,
}

impl Default for EwcParams {
    fn default() -> Self {
        EwcParams { net: GplParams::default(), lambda: 5000.0, decay: 1.0 }
    }
}

impl MethodParams for EwcParams {
    const DOCS: &'static [(&'static str, &'static str)] = gpl_docs!(
        ("lambda", "strength λ of the penalty λ/2 · Σ F (θ − θ̃)²"),
        ("decay", "online EWC: F ← decay · F + F_domain at each domain end (1 = sum over domains)"),
    );

    fn check(&self) -> std::result::Result<(), String> {
        self.net.check()?;
        nonnegative(&[("lambda", self.lambda), ("decay", self.decay)])
    }
}

/// Per-parameter values, one vector per tensor of a [`ParamStore`].
pub type PerParam = Vec<Vec<f32>>;

fn zeros_like(store: &ParamStore) -> PerParam {
    store.iter().map(|(_, t)| vec![0.0; t.numel()]).collect()
}

fn values(store: &ParamStore) -> PerParam {
    store.iter().map(|(_, t)| t.data.clone()).collect()
}

/// The quadratic penalty s · Σ Ω (θ − θ̃)² shared by SI and EWC.
#[derive(Debug, Clone, PartialEq)]
pub struct Anchor {
    /// θ̃: the parameters at the end of the last domain (at build time before that).
    pub theta: PerParam,
    /// Ω: the importances.
    pub omega: PerParam,
}

impl Anchor {
    fn new(store: &ParamStore) -> Self {
        Anchor { theta: values(store), omega: zeros_like(store) }
    }

    /// Penalty value and its gradient 2 s Ω (θ − θ̃) added into `grads`.
    pub fn penalize(&self, store: &ParamStore, strength: f32, grads: &mut Grads) -> f64 {
        let mut value = 0.0f64;
        for (i, (_, t)) in store.iter().enumerate() {
            let (th, om) = (&self.theta[i], &self.omega[i]);
            if om.iter().all(|&o| o == 0.0) {
                continue;
            }
            let g = grads[i].get_or_insert_with(|| Tensor::zeros(&t.shape));
            for k in 0..t.data.len() {
                let d = t.data[k] - th[k];
                value += (strength * om[k] * d * d) as f64;
                g.data[k] += 2.0 * strength * om[k] * d;
            }
        }
        value
    }
}

/// Synaptic Intelligence's running state.
#[derive(Debug, Clone, PartialEq)]
pub struct Si {
    pub anchor: Anchor,
    /// ω: the path integral of −g · dθ since the last domain end.
    pub path: PerParam,
    pub xi: f32,
}

impl Si {
    pub fn new(store: &ParamStore, xi: f32) -> Self {
        Si { anchor: Anchor::new(store), path: zeros_like(store), xi }
    }

    /// ω += −g · Δθ for one optimizer step (`task`: gradient of the task loss, `before`:
    /// the parameters before the step, `store`: after).
    pub fn accumulate(&mut self, task: &Grads, before: &PerParam, store: &ParamStore) {
        for (i, (_, t)) in store.iter().enumerate() {
            let Some(g) = &task[i] else { continue };
            for (((w, g), now), was) in self.path[i].iter_mut().zip(&g.data).zip(&t.data).zip(&before[i]) {
                *w -= g * (now - was);
            }
        }
    }

    /// End of a domain: Ω += max(0, ω / ((θ − θ̃)² + ξ)), θ̃ ← θ, ω ← 0.
    pub fn consolidate(&mut self, store: &ParamStore) {
        for (i, (_, t)) in store.iter().enumerate() {
            for k in 0..t.data.len() {
                let d = t.data[k] - self.anchor.theta[i][k];
                self.anchor.omega[i][k] += (self.path[i][k] / (d * d + self.xi)).max(0.0);
                self.path[i][k] = 0.0;
            }
        }
        self.anchor.theta = values(store);
    }
}

/// Online EWC's running state.
#[derive(Debug, Clone, PartialEq)]
pub struct Ewc {
    pub anchor: Anchor,
    /// Σ of the segments' Fisher estimates in the current domain, and their count.
    pub domain_fisher: PerParam,
    pub segments: u32,
    pub decay: f32,
}

/// The diagonal empirical Fisher: mean over `grads` of the squared gradients.
pub fn fisher_diagonal(grads: &[Grads], store: &ParamStore) -> PerParam {
    let mut f = zeros_like(store);
    for g in grads {
        for (i, gi) in g.iter().enumerate() {
            let Some(gi) = gi else { continue };
            f[i].iter_mut().zip(&gi.data).for_each(|(a, b)| *a += b * b);
        }
    }
    let n = grads.len().max(1) as f32;
    f.iter_mut().flatten().for_each(|v| *v /= n);
    f
}

impl Ewc {
    pub fn new(store: &ParamStore, decay: f32) -> Self {
        Ewc { anchor: Anchor::new(store), domain_fisher: zeros_like(store), segments: 0, decay }
    }

    /// Adds one segment's Fisher estimate to the current domain's.
    pub fn add_segment(&mut self, fisher: &PerParam) {
        for (a, b) in self.domain_fisher.iter_mut().flatten().zip(fisher.iter().flatten()) {
            *a += b;
        }
        self.segments += 1;
    }

    /// End of a domain: Ω ← decay · Ω + mean Fisher of the domain's segments, θ̃ ← θ.
    pub fn consolidate(&mut self, store: &ParamStore) {
        let n = self.segments.max(1) as f32;
        for (o, f) in self.anchor.omega.iter_mut().flatten().zip(self.domain_fisher.iter_mut().flatten()) {
            *o = self.decay * *o + *f / n;
            *f = 0.0;
        }
        self.segments = 0;
        self.anchor.theta = values(store);
    }
}

/// The regularizer a sequential learner carries.
#[derive(Debug, Clone, PartialEq)]
pub enum Continual {
    Si { state: Si, c: f32 },
    Ewc { state: Ewc, lambda: f32 },
}

impl Continual {
    /// Penalty strength s and anchor.
    fn anchor(&self) -> (&Anchor, f32) {
        match self {
            Continual::Si { state, c } => (&state.anchor, *c),
            Continual::Ewc { state, lambda } => (&state.anchor, lambda / 2.0),
        }
    }

    /// Adds the penalty's gradient; returns its value.
    pub fn penalize(&self, store: &ParamStore, grads: &mut Grads) -> f64 {
        let (a, s) = self.anchor();
        a.penalize(store, s, grads)
    }

    /// After an optimizer step (SI's path integral).
    pub fn after_step(&mut self, task: &Grads, before: &PerParam, store: &ParamStore) {
        if let Continual::Si { state, .. } = self {
            state.accumulate(task, before, store);
        }
    }

    /// Whether [`Continual::after_step`] needs the parameters before the step.
    pub fn needs_before(&self) -> bool {
        matches!(self, Continual::Si { .. })
    }

    /// End of a segment (EWC's Fisher estimate over the segment's mini-batches).
    pub fn end_segment(&mut self, net: &Gpl, segment: &Segment, train: &TrainConfig, rng: &mut ChaCha8Rng) {
        let Continual::Ewc { state, .. } = self else { return };
        let frames: Vec<_> = segment.frames.iter().collect();
        let metas: Vec<_> = frames.iter().map(|f| &f.meta).collect();
        let lists = positive_lists(&metas, segment.positive_radius_m);
        let mut grads = Vec::new();
        for rows in plan_epoch(&lists, train.batch, rng) {
            let b = make_batch(&frames, &rows, train, segment.positive_radius_m, segment.negative_radius_m, rng);
            let mut g = Graph::new(true);
            let l = crate::gpl::train::loc_loss(net, &mut g, &b, train.margin, train.squared);
            if g.value(l).item().is_finite() {
                grads.push(g.backward(l, net.store.len()));
            }
        }
        if !grads.is_empty() {
            state.add_segment(&fisher_diagonal(&grads, &net.store));
        }
    }

    /// End of a domain.
    pub fn consolidate(&mut self, store: &ParamStore) {
        match self {
            Continual::Si { state, .. } => state.consolidate(store),
            Continual::Ewc { state, .. } => state.consolidate(store),
        }
    }

    /// State as named tensors, for checkpoints.
    pub fn tensors(&self, store: &ParamStore) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        let mut put = |name: &str, v: &PerParam| {
            for (i, (_, t)) in store.iter().enumerate() {
                out.push((format!("{name}.{i}"), Tensor::new(&t.shape, v[i].clone())));
            }
        };
        match self {
            Continual::Si { state, .. } => {
                put("theta", &state.anchor.theta);
                put("omega", &state.anchor.omega);
                put("path", &state.path);
            }
            Continual::Ewc { state, .. } => {
                put("theta", &state.anchor.theta);
                put("omega", &state.anchor.omega);
                put("fisher", &state.domain_fisher);
            }
        }
        out
    }

    /// Extra metadata (EWC's segment count).
    pub fn meta(&self) -> String {
        match self {
            Continual::Si { .. } => String::new(),
            Continual::Ewc { state, .. } => state.segments.to_string(),
        }
    }

    /// Restores [`Continual::tensors`] and [`Continual::meta`].
    pub fn restore(
        &mut self,
        store: &ParamStore,
        extra: &std::collections::HashMap<String, Tensor>,
        meta: &str,
    ) -> std::result::Result<(), String> {
        let get = |name: &str| -> std::result::Result<PerParam, String> {
            store
                .ids()
                .map(|ParamId(i)| {
                    let t = extra.get(&format!("{name}.{i}")).ok_or(format!("no `{name}.{i}`"))?;
                    if t.shape != store.value(ParamId(i)).shape {
                        return Err(format!("`{name}.{i}` has shape {:?}", t.shape));
                    }
                    Ok(t.data.clone())
                })
                .collect()
        };
        match self {
            Continual::Si { state, .. } => {
                state.anchor.theta = get("theta")?;
                state.anchor.omega = get("omega")?;
                state.path = get("path")?;
            }
            Continual::Ewc { state, .. } => {
                state.anchor.theta = get("theta")?;
                state.anchor.omega = get("omega")?;
                state.domain_fisher = get("fisher")?;
                state.segments = meta.parse().map_err(|e| format!("EWC segment count: {e}"))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A store with two scalar parameters.
    fn two(a: f32, b: f32) -> ParamStore {
        let mut s = ParamStore::new();
        s.add("a", Tensor::new(&[1], vec![a]));
        s.add("b", Tensor::new(&[1], vec![b]));
        s
    }

    fn set(s: &mut ParamStore, a: f32, b: f32) {
        s.value_mut(ParamId(0)).data[0] = a;
        s.value_mut(ParamId(1)).data[0] = b;
    }

    fn grads(ga: f32, gb: f32) -> Grads {
        vec![Some(Tensor::new(&[1], vec![ga])), Some(Tensor::new(&[1], vec![gb]))]
    }

    #[test]
    fn si_path_integral_matches_the_analytic_one_on_a_quadratic() {
        // L = ½(3 θ₁² + 0.5 θ₂²), gradient descent with a small step from (1, −2): the path
        // integral of −g · dθ per parameter tends to ½ k (θ₀² − θ_T²).
        let (k1, k2) = (3.0f32, 0.5f32);
        let mut store = two(1.0, -2.0);
        let mut si = Si::new(&store, 0.1);
        let (mut a, mut b) = (1.0f32, -2.0f32);
        let lr = 1e-3;
        for _ in 0..2000 {
            let before = values(&store);
            let g = grads(k1 * a, k2 * b);
            a -= lr * k1 * a;
            b -= lr * k2 * b;
            set(&mut store, a, b);
            si.accumulate(&g, &before, &store);
        }
        let w1 = 0.5 * k1 * (1.0 - a * a);
        let w2 = 0.5 * k2 * (4.0 - b * b);
        assert!((si.path[0][0] - w1).abs() < 2e-3 * w1, "ω₁ {} vs {w1}", si.path[0][0]);
        assert!((si.path[1][0] - w2).abs() < 2e-3 * w2, "ω₂ {} vs {w2}", si.path[1][0]);
        // Consolidation: Ω = ω / (Δθ² + ξ), anchor moves, ω resets.
        let path1 = si.path[0][0];
        si.consolidate(&store);
        let d1 = a - 1.0;
        assert!((si.anchor.omega[0][0] - path1 / (d1 * d1 + 0.1)).abs() < 1e-5);
        assert_eq!(si.anchor.theta, vec![vec![a], vec![b]]);
        assert_eq!(si.path, vec![vec![0.0], vec![0.0]]);
        // The penalty's gradient is 2 c Ω (θ − θ̃) and its value c Ω (θ − θ̃)².
        set(&mut store, a + 0.5, b);
        let mut g: Grads = vec![None, None];
        let v = Anchor::penalize(&si.anchor, &store, 0.1, &mut g);
        let o = si.anchor.omega[0][0];
        assert!((g[0].as_ref().unwrap().data[0] - 2.0 * 0.1 * o * 0.5).abs() < 1e-6);
        assert!((v - (0.1 * o * 0.25) as f64 - (0.1 * si.anchor.omega[1][0] * 0.0) as f64).abs() < 1e-6);
    }

    #[test]
    fn fisher_is_the_mean_squared_gradient() {
        let store = two(0.0, 0.0);
        // By hand: gradients (1, −2), (3, 0), (−1, 4) → means of squares (11/3, 20/3).
        let f = fisher_diagonal(&[grads(1.0, -2.0), grads(3.0, 0.0), grads(-1.0, 4.0)], &store);
        assert!((f[0][0] - 11.0 / 3.0).abs() < 1e-6 && (f[1][0] - 20.0 / 3.0).abs() < 1e-6, "{f:?}");
        // Online accumulation: the domain's mean over segments, then Ω ← γ Ω + F.
        let mut e = Ewc::new(&store, 0.5);
        e.add_segment(&vec![vec![2.0], vec![4.0]]);
        e.add_segment(&vec![vec![4.0], vec![0.0]]);
        e.consolidate(&store);
        assert_eq!(e.anchor.omega, vec![vec![3.0], vec![2.0]]);
        e.add_segment(&vec![vec![1.0], vec![1.0]]);
        e.consolidate(&store);
        assert_eq!(e.anchor.omega, vec![vec![2.5], vec![2.0]]);
    }
}
