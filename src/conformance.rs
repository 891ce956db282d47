//! The conformance suite every `Learner` must pass (as ripgrep's shared `Matcher` tests).
//!
//! [`check_method`] runs a method through a tiny two-domain protocol on a toy world built
//! in code and reports every broken rule of the contract:
//! - descriptors: one row per frame, the declared dimension, finite, L2-normalized rows
//!   for inner-product methods, finite pair scores for pairwise methods;
//! - determinism: two learners built with the same seed give bit-identical descriptors;
//! - `describe` is pure: describing twice gives the same rows, and a learner that was
//!   asked to describe after every epoch ends in the same state as one that was not;
//! - `save_state`/`load_state` round-trip (when the method supports checkpoints);
//! - a method that declares itself seed-independent describes alike for another seed;
//! - memory reports pass [`MemoryActivity::check`](crate::learner::MemoryActivity::check).
use crate::data::{Dataset, DomainInfo, Frame, Segment, Split};
use crate::datasets::toy::{ToyConfig, ToyDataset};
use crate::error::Result;
use crate::evaluation::check_descriptors;
use crate::learner::{Descriptors, Learner, Similarity, TrainCtx};
use crate::method::BuildCtx;
use crate::registry::MethodSpec;

/// The tiny dataset the suite runs on: 2 domains, 1 train and 1 test trajectory each,
/// 3×32×32 frames (square, as the spherical grid of the learned methods needs, and large
/// enough for the default parameters of every method).
pub fn tiny_dataset() -> ToyDataset {
    let config = ToyConfig {
        seed: 11,
        domains: vec!["a".into(), "b".into()],
        styles: vec!["dense".into(), "grid".into()],
        train_trajectories: 1,
        test_trajectories: 1,
        frames_per_visit: 6,
        query_visits: 1,
        height: 32,
        width: 32,
        ..ToyConfig::default()
    };
    ToyDataset::new("conformance-toy", config).expect("the built-in conformance dataset is valid")
}

struct Probe {
    eval_frames: Vec<Frame>,
    segments: Vec<Segment>,
}

impl Probe {
    fn new(dataset: &ToyDataset) -> Result<Self> {
        let mut segments = Vec::new();
        let mut eval_ids = Vec::new();
        for t in dataset.trajectories() {
            match t.split {
                Split::Train => {
                    let frames = dataset.load_frames(&t.all_frames())?;
                    segments.push(Segment {
                        index: segments.len(),
                        index_in_trajectory: 0,
                        domain: t.domain.clone(),
                        trajectory: t.name.clone(),
                        frames,
                        positive_radius_m: 3.0,
                        negative_radius_m: 10.0,
                    });
                }
                Split::Test => eval_ids.extend(t.all_frames()),
            }
        }
        Ok(Probe { eval_frames: dataset.load_frames(&eval_ids)?, segments })
    }

    /// Trains through every segment; calls `between` after every epoch and segment.
    fn train(
        &self,
        learner: &mut dyn Learner,
        seed: u64,
        between: &mut dyn FnMut(&dyn Learner) -> Result<()>,
    ) -> Result<()> {
        let mut epoch = 0;
        for (i, seg) in self.segments.iter().enumerate() {
            if i == 0 || self.segments[i - 1].domain != seg.domain {
                learner.begin_domain(&DomainInfo {
                    name: seg.domain.clone(),
                    modality: "lidar".into(),
                    stream_index: i,
                })?;
            }
            for e in 1..=2 {
                epoch += 1;
                let mut ctx = TrainCtx::new(seed, i, epoch, e, 3.0, 10.0);
                learner.train_epoch(seg, &mut ctx)?;
                between(learner)?;
            }
            let mut ctx = TrainCtx::new(seed, i, epoch, 0, 3.0, 10.0);
            learner.end_segment(seg, &mut ctx)?;
            between(learner)?;
        }
        Ok(())
    }
}

fn same(a: &Descriptors, b: &Descriptors) -> bool {
    a.rows == b.rows && a.dim == b.dim && a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Runs the suite for one method with the given parameters; returns the violations found
/// (empty: the method conforms). An `Err` means the method failed outright.
pub fn check_method(spec: &MethodSpec, params: &toml::Table) -> Result<Vec<String>> {
    let dataset = tiny_dataset();
    let probe = Probe::new(&dataset)?;
    let ctx = BuildCtx { seed: 5, shape: dataset.frame_shape() };
    let mut violations = Vec::new();

    let check = |l: &dyn Learner, v: &mut Vec<String>| -> Result<Descriptors> {
        let d = l.describe(&probe.eval_frames)?;
        if let Err(e) = check_descriptors(l, &d, probe.eval_frames.len()) {
            v.push(e.to_string());
        }
        if l.similarity() != Similarity::InnerProduct && d.rows >= 2 {
            for i in 0..d.rows.min(4) {
                let own = l.score_pair(d.row(i), d.row(i));
                for j in 0..d.rows {
                    let s = l.score_pair(d.row(i), d.row(j));
                    if !s.is_finite() || !own.is_finite() {
                        v.push(format!("score_pair of rows {i} and {j} returned {s} (self: {own})"));
                    } else if s > own + 1e-4 {
                        v.push(format!("row {i} scores {s} against row {j} but only {own} against itself"));
                    }
                }
            }
        }
        if let Some(m) = l.memory() {
            if let Err(e) = m.check() {
                v.push(format!("inconsistent memory report: {e}"));
            }
        }
        Ok(d)
    };

    // A: described only at the end; B: same seed, described (twice) after every step.
    let mut a = spec.build(params, &ctx)?;
    probe.train(a.as_mut(), ctx.seed, &mut |_| Ok(()))?;
    let da = check(a.as_ref(), &mut violations)?;

    let mut b = spec.build(params, &ctx)?;
    let mut impure = Vec::new();
    let mut step_violations = Vec::new();
    probe.train(b.as_mut(), ctx.seed, &mut |l| {
        let before = l.save_state()?;
        let first = check(l, &mut step_violations)?;
        let second = l.describe(&probe.eval_frames)?;
        if !same(&first, &second) {
            impure.push("describing the same frames twice gave different descriptors".to_string());
        }
        if before.is_some() && l.save_state()? != before {
            impure.push("describe changed the learner's saved state".to_string());
        }
        Ok(())
    })?;
    violations.extend(step_violations);
    violations.extend(impure.into_iter().take(1));
    let db = b.describe(&probe.eval_frames)?;

    let mut c = spec.build(params, &ctx)?;
    probe.train(c.as_mut(), ctx.seed, &mut |_| Ok(()))?;
    let dc = c.describe(&probe.eval_frames)?;
    if !same(&da, &dc) {
        violations.push(
            "not deterministic: two learners built and trained with the same seed give different descriptors".into(),
        );
    } else if !same(&da, &db) {
        violations
            .push("describe changes the learner: describing during training changed the final descriptors".into());
    }

    if spec.seed_independent {
        // Another seed, for the build and the training context alike.
        let other = BuildCtx { seed: ctx.seed + 1, ..ctx };
        let mut e = spec.build(params, &other)?;
        probe.train(e.as_mut(), other.seed, &mut |_| Ok(()))?;
        if !same(&da, &e.describe(&probe.eval_frames)?) {
            violations.push(
                "declares itself seed-independent, but learners built and trained with other seeds describe differently"
                    .into(),
            );
        }
    }

    if let Some(state) = a.save_state()? {
        let mut d = spec.build(params, &ctx)?;
        d.load_state(&state)?;
        if !same(&da, &d.describe(&probe.eval_frames)?) {
            violations
                .push("save_state/load_state does not round-trip: the restored learner describes differently".into());
        }
    }
    violations.sort();
    violations.dedup();
    Ok(violations)
}
