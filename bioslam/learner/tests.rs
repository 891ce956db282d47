//! Unit tests of the `bioslam` learner.
use super::*;
use lifelong_core::gpl::GplParams;

fn segment(n: usize) -> Segment {
    lifelong_core::data::test_segment(0, n, 9)
}

/// One step on the first 8 frames of `seg` with a replay drawn from M_D (which must
/// hold traces): its gradients and losses, the update applied when `apply`.
fn one_step(l: &mut Bioslam, seg: &Segment, apply: bool) -> (Option<lifelong_nn::Grads>, StepLosses) {
    let frames: Vec<&Frame> = seg.frames.iter().collect();
    let mut ctx = TrainCtx::new(3, 1, 2, 1, 3.0, 10.0);
    let rows: Vec<usize> = (0..8).collect();
    let b = make_batch(&frames, &rows, &l.train, 3.0, 10.0, &mut ctx.rng);
    let metas: Vec<&FrameMeta> = rows.iter().map(|&i| &frames[i].meta).collect();
    let replay = l.draw_replay(&mut ctx.rng);
    assert!(replay.is_some());
    if apply {
        (None, l.step(b, metas, replay, &mut ctx))
    } else {
        l.step_grads(b, metas, replay, &mut ctx)
    }
}

fn params_with(prefix: &str, l: &Bioslam) -> Vec<f32> {
    l.net.store.iter().filter(|(n, _)| n.starts_with(prefix)).flat_map(|(_, t)| t.data.clone()).collect()
}

fn small(w_gan: f32, gan_fakes: GanFakes) -> BioslamParams {
    BioslamParams {
        w_gan,
        gan_fakes,
        net: GplParams { clusters: 4, batch: 8, ..GplParams::default() },
        ..BioslamParams::default()
    }
}

/// A learner after one epoch and the end of one segment: its dynamic memory holds
/// traces, so the next epoch replays.
fn primed(p: BioslamParams, seg: &Segment) -> Bioslam {
    let mut l = Bioslam::build(p, &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
    l.train_epoch(seg, &mut TrainCtx::new(3, 0, 1, 1, 3.0, 10.0)).unwrap();
    l.end_segment(seg, &mut TrainCtx::new(3, 0, 1, 0, 3.0, 10.0)).unwrap();
    assert!(!l.dynamic.traces.is_empty());
    l
}

/// D only moves through its own loss: with w_gan = 0 it stays put while E, G learn;
/// with w_gan > 0 it moves, once there are fakes (replay; or any real batch with
/// `gan_fakes = all`).
#[test]
fn the_discriminator_learns_only_from_its_own_loss() {
    let seg = segment(16);
    for (w_gan, fakes) in [
        (0.0, GanFakes::Replay),
        (1.0, GanFakes::Replay),
        (0.0, GanFakes::All),
        (1.0, GanFakes::All),
        (1.0, GanFakes::Reconstruction),
    ] {
        let mut l = Bioslam::build(small(w_gan, fakes), &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
        let d0 = params_with("disc.", &l);
        l.train_epoch(&seg, &mut TrainCtx::new(3, 0, 1, 1, 3.0, 10.0)).unwrap();
        let moved = params_with("disc.", &l) != d0;
        assert_eq!(moved, w_gan > 0.0 && fakes != GanFakes::Replay, "no replay yet: w_gan {w_gan}, {fakes:?}");
        l.end_segment(&seg, &mut TrainCtx::new(3, 0, 1, 0, 3.0, 10.0)).unwrap();
        let (d0, e0, g0) = (params_with("disc.", &l), params_with("enc.", &l), params_with("dec.", &l));
        l.train_epoch(&seg, &mut TrainCtx::new(3, 1, 2, 1, 3.0, 10.0)).unwrap();
        assert_ne!(params_with("enc.", &l), e0, "E learns");
        assert_ne!(params_with("dec.", &l), g0, "G learns");
        assert_eq!(params_with("disc.", &l) == d0, w_gan == 0.0, "D moves only through the GAN loss (w_gan {w_gan})");
    }
}

/// With `gan_fakes = replay` the generator loss trains G and not E: one step with
/// w_gan = 1 leaves E exactly where the same step with w_gan = 0 puts it (and moves G
/// elsewhere); with `all` it reaches E through G(E(q)).
#[test]
fn the_generator_loss_reaches_the_encoder_only_with_all_fakes() {
    let seg = segment(16);
    for fakes in [GanFakes::Replay, GanFakes::All, GanFakes::Reconstruction] {
        let after_one_step = |w_gan: f32| {
            // Primed identically (w_gan does not matter before replay with `replay`
            // fakes; with `all` both are primed at w_gan = 0), then one step.
            let mut l = primed(small(0.0, fakes), &seg);
            l.params.w_gan = w_gan;
            let losses = one_step(&mut l, &seg, true).1;
            assert!(losses.total.is_finite());
            (params_with("enc.", &l), params_with("dec.", &l), losses)
        };
        let (e0, g0, l0) = after_one_step(0.0);
        let (e1, g1, l1) = after_one_step(1.0);
        assert_eq!(e0 == e1, fakes != GanFakes::All, "{fakes:?}: E's step depends on w_gan");
        assert_ne!(g0, g1, "{fakes:?}: G's step depends on w_gan");
        // Same forward pass: the same terms, the total differs by the generator loss.
        assert_eq!(l0.terms[..3], l1.terms[..3]);
        assert!(l0.terms[3].is_none(), "no generator loss with w_gan = 0");
        let gen = l1.terms[3].expect("a generator loss with replay");
        assert!((l1.total - l0.total - gen).abs() < 1e-4 * l1.total.abs().max(1.0), "{} {} {gen}", l1.total, l0.total);
        assert!(l0.terms[4].is_none() && l1.terms[4].is_some(), "D's loss only when it trains");
    }
}

/// The epoch's loss is the weighted sum of its terms' epoch means when every step has
/// every term (the mean is linear), and the terms are named as in `losses.csv`.
#[test]
fn epoch_terms_add_up_to_the_weighted_loss() {
    let seg = segment(16);
    let mut p = small(0.7, GanFakes::Replay);
    p.w_image = 0.5;
    p.w_latent = 2.0;
    let mut l = primed(p, &seg);
    let s = l.train_epoch(&seg, &mut TrainCtx::new(3, 1, 2, 1, 3.0, 10.0)).unwrap();
    let names: Vec<&str> = s.terms.keys().map(|k| k.as_str()).collect();
    assert_eq!(
        names,
        [
            "discriminator",
            "gan_generator",
            "image",
            "latent",
            "loc",
            "loc_real",
            "loc_replay",
            "recon_spread",
            "replay_spread",
            "tuples_real",
            "tuples_replay"
        ]
    );
    let t = |k: &str| s.terms[k];
    let sum = t("loc") + 0.5 * t("image") + 2.0 * t("latent") + 0.7 * t("gan_generator");
    let loss = s.loss.unwrap();
    assert!((loss - sum).abs() < 1e-5 * loss.abs().max(1.0), "loss {loss} vs terms {sum}");
    assert!(t("discriminator") > 0.0 && t("image") > 0.0);
    // L_loc is its two expectations (w_replay = 1), each step having both.
    assert!((t("loc") - t("loc_real") - t("loc_replay")).abs() < 1e-5, "{:?}", s.terms);
    assert!(t("tuples_real") > 0.0 && t("tuples_replay") > 0.0);
    // A young G's decodings differ from image to image.
    assert!(t("recon_spread") > 0.0 && t("replay_spread") > 0.0, "{:?}", s.terms);
}

/// The paper's two expectations on hand-built 1-D descriptors (L2 distances, margin
/// 0.5): real tuples (0 | +1 −2) → max(0.1 + 0.5 − 1.0, 0) = 0 and (2 | +3 −1) →
/// 2.0 + 0.5 − 0.9 = 1.6, mean 0.8; replayed (4 | +5 −6) → 0 and (6 | +4 −5) →
/// 2.0 + 0.5 − 1.8 = 0.7, mean 0.35; with w_replay = 2, L_loc = 0.8 + 0.7 = 1.5.
#[test]
fn two_expectations_are_the_sum_of_two_hand_computed_means() {
    let mut g = Graph::new(true);
    let f = g.input(Tensor::new(&[7, 1], vec![0.0, 0.1, 1.0, 3.0, 0.0, 0.2, 2.0]));
    let t = |a: usize, p: usize, n: usize| Tuple { anchor: a, positives: vec![p], negatives: vec![n] };
    let (real, replay) = ([t(0, 1, 2), t(2, 3, 1)], [t(4, 5, 6), t(6, 4, 5)]);
    let (loc, lr, lp) = loc_two_expectations(&mut g, f, &real, &replay, 2.0, 0.5, false);
    let close =
        |g: &Graph, v: Var, e: f32| assert!((g.value(v).item() - e).abs() < 1e-3, "{} vs {e}", g.value(v).item());
    close(&g, lr, 0.8);
    close(&g, lp.unwrap(), 0.35);
    close(&g, loc, 1.5);
    // No replayed tuples: L_loc is the real mean alone.
    let (loc, _, lp) = loc_two_expectations(&mut g, f, &real, &[], 2.0, 0.5, false);
    assert!(lp.is_none());
    close(&g, loc, 0.8);
}

/// With `separate`, no replayed row enters a real tuple nor the reverse, and each
/// replayed anchor has its augmented copy as a positive; `mixed` pairs real anchors
/// with replayed negatives.
#[test]
fn separate_tuples_never_mix_real_and_replayed_rows() {
    let seg = segment(16);
    let l = Bioslam::build(small(1.0, GanFakes::Replay), &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
    let meta = |x: f64, domain: &str| FrameMeta {
        position: [x, 0.0, 0.0],
        domain: domain.into(),
        ..seg.frames[0].meta.clone()
    };
    // Real rows 0–3 (pairs at 0 m and 20 m), replayed rows 4–7 (pairs at 0 m, 40 m; another domain).
    let metas = vec![
        meta(0.0, "a"),
        meta(1.0, "a"),
        meta(20.0, "a"),
        meta(21.0, "a"),
        meta(0.0, "b"),
        meta(0.0, "b"),
        meta(40.0, "a"),
        meta(40.0, "a"),
    ];
    let real_refs: Vec<&FrameMeta> = metas[..4].iter().collect();
    let real = mined(batch_tuples(&real_refs, 3.0, 10.0), l.train.mining);
    let (rt, pt) = l.loc_tuples(real, &metas, 4, 3.0, 10.0);
    let rows =
        |t: &Tuple| std::iter::once(t.anchor).chain(t.positives.clone()).chain(t.negatives.clone()).collect::<Vec<_>>();
    assert!(!rt.is_empty() && !pt.is_empty());
    assert!(rt.iter().all(|t| rows(t).iter().all(|&i| i < 4)), "a real tuple holds a replayed row");
    assert!(pt.iter().all(|t| rows(t).iter().all(|&i| i >= 4)), "a replayed tuple holds a real row");
    let of4: Vec<&Tuple> = pt.iter().filter(|t| t.anchor == 4).collect();
    assert!(of4.iter().all(|t| t.positives == [5]) && of4.iter().map(|t| t.negatives[0]).collect::<Vec<_>>() == [6, 7]);
    let mut mixed = l;
    mixed.params.loc_tuples = LocTuples::Mixed;
    let real = mined(batch_tuples(&real_refs, 3.0, 10.0), mixed.train.mining);
    let (mt, none) = mixed.loc_tuples(real, &metas, 4, 3.0, 10.0);
    assert!(none.is_empty());
    assert!(mt.iter().any(|t| t.anchor < 4 && t.negatives.iter().any(|&n| n >= 4)));
}

/// On the tape: with w_gan = w_image = w_latent = 0 neither G nor D receives any
/// gradient (replay on); each generative weight alone gives G one; D only with w_gan.
#[test]
fn generative_weights_zero_leave_g_and_d_without_gradient() {
    let seg = segment(16);
    let grads_with = |w_image: f32, w_latent: f32, w_gan: f32| {
        let mut p = small(w_gan, GanFakes::Replay);
        (p.w_image, p.w_latent) = (w_image, w_latent);
        let mut l = primed(p, &seg);
        let grads = one_step(&mut l, &seg, false).0.unwrap();
        let moved = |prefix: &str| {
            l.net.store.iter().zip(&grads).any(|((n, _), g)| {
                n.starts_with(prefix) && g.as_ref().is_some_and(|g| g.data.iter().any(|&v| v != 0.0))
            })
        };
        (moved("enc."), moved("dec."), moved("disc."))
    };
    assert_eq!(grads_with(0.0, 0.0, 0.0), (true, false, false));
    assert_eq!(grads_with(1.0, 0.0, 0.0), (true, true, false));
    assert_eq!(grads_with(0.0, 1.0, 0.0), (true, true, false));
    assert_eq!(grads_with(0.0, 0.0, 1.0), (true, true, true));
}

/// `balance_lambda`: after the first consolidation (every trace kept, `clustering =
/// false`) the two halves of the code have equal spreads over M_S; λ stays at that
/// value through the next segment and a checkpoint round-trip.
#[test]
fn balanced_lambda_equalizes_the_spreads_of_the_first_segment() {
    let seg = segment(16);
    let mut p = small(0.0, GanFakes::Replay);
    (p.balance_lambda, p.clustering) = (true, false);
    let l = primed(p.clone(), &seg);
    let spread = |l: &Bioslam, half: &str| {
        l.diagnostics().into_iter().find(|q| q.quantity == "code_spread" && q.group == half).unwrap().value
    };
    let (f, pos) = (spread(&l, "feature"), spread(&l, "position"));
    assert!((f - pos).abs() < 1e-4 * f, "feature {f} vs position {pos}");
    assert_ne!(l.memcfg.lambda, 0.01, "λ was set");
    let lambda = l.memcfg.lambda;
    let mut l = l;
    l.train_epoch(&seg, &mut TrainCtx::new(3, 1, 2, 1, 3.0, 10.0)).unwrap();
    l.end_segment(&seg, &mut TrainCtx::new(3, 1, 2, 0, 3.0, 10.0)).unwrap();
    assert_eq!(l.memcfg.lambda, lambda, "set once");
    let mut back = Bioslam::build(p, &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
    back.load_state(&l.save_state().unwrap().unwrap()).unwrap();
    assert_eq!((back.memcfg.lambda, back.lambda_set), (lambda, true));
}

/// M_D's turnover (`memory.csv`): 1 at the first refresh (M_D was empty), then the share
/// of the refreshed traces whose ids were not in M_D before, counted here from the ids;
/// kept through a checkpoint round-trip.
#[test]
fn turnover_is_the_share_of_new_traces_at_each_refresh() {
    let seg = segment(16);
    let p = small(0.0, GanFakes::Replay);
    let mut l = primed(p.clone(), &seg);
    let turnover = |l: &Bioslam| l.diagnostics().into_iter().find(|q| q.quantity == "turnover").map(|q| q.value);
    assert_eq!(turnover(&l), Some(1.0));
    let before: std::collections::BTreeSet<u64> = l.dynamic.traces.iter().map(|t| t.id).collect();
    l.train_epoch(&seg, &mut TrainCtx::new(3, 1, 2, 1, 3.0, 10.0)).unwrap();
    l.end_segment(&seg, &mut TrainCtx::new(3, 1, 2, 0, 3.0, 10.0)).unwrap();
    let after = &l.dynamic.traces;
    let new = after.iter().filter(|t| !before.contains(&t.id)).count();
    let t = turnover(&l).unwrap();
    assert_eq!(t, new as f64 / after.len() as f64);
    assert!(t > 0.0 && t < 1.0, "a second segment keeps some traces and adds some: {t}");
    let mut back = Bioslam::build(p, &BuildCtx { seed: 3, shape: seg.frames[0].shape }).unwrap();
    back.load_state(&l.save_state().unwrap().unwrap()).unwrap();
    assert_eq!(back.dynamic.turnover, Some(t));
}

/// A trajectory of `places` places 40 m apart (any two are negatives), two visits each: a
/// smooth pattern per place (a decoder can learn it), the second visit with a little
/// noise. Trajectory `t{index}`, at y = 100 · index.
fn place_segment(index: usize, places: usize, seed: u64) -> Segment {
    use rand::{Rng, SeedableRng};
    let mut s = lifelong_core::data::test_segment(index, 2 * places, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let shape = s.frames[0].shape;
    for k in 0..places {
        let (fx, fy, phase): (f32, f32, f32) =
            (rng.random_range(0.5..3.0), rng.random_range(0.5..3.0), rng.random_range(0.0..std::f32::consts::TAU));
        for v in 0..2 {
            let f = &mut s.frames[2 * k + v];
            f.meta.position = [40.0 * k as f64, 100.0 * index as f64, 0.0];
            f.meta.visit = v as u32;
            for c in 0..shape.channels {
                for y in 0..shape.height {
                    for x in 0..shape.width {
                        let t = std::f32::consts::TAU
                            * (fx * x as f32 / shape.width as f32 + fy * y as f32 / shape.height as f32)
                            + phase
                            + c as f32;
                        let noise = if v == 1 { rng.random_range(-0.02..0.02) } else { 0.0 };
                        f.data[(c * shape.height + y) * shape.width + x] =
                            (0.5 + 0.4 * t.sin() + noise).clamp(0.0, 1.0);
                    }
                }
            }
        }
    }
    s
}

/// t0's share among t0's and t1's traces of the dynamic memory, averaged over 200
/// refreshes (the expectation of what a refresh draws).
fn expected_share(l: &Bioslam, a: &str, b: &str) -> f64 {
    use rand::SeedableRng;
    let mut sum = 0.0;
    for k in 0..200u64 {
        let drawn = l.statics.refresh(&l.memcfg, &mut ChaCha8Rng::seed_from_u64(k));
        let (na, nb) = (
            drawn.iter().filter(|t| t.trajectory == a).count() as f64,
            drawn.iter().filter(|t| t.trajectory == b).count() as f64,
        );
        sum += na / (na + nb).max(1.0);
    }
    sum / 200.0
}

/// The reward tests' learner: a small network, R = R_ex, no decay, M_D of 24 traces.
fn reward_params(update: RewardUpdate) -> BioslamParams {
    BioslamParams {
        net: GplParams { clusters: 4, batch: 8, lr: 3e-3, ..GplParams::default() },
        gamma: 1.0,
        dynamic: 24,
        reward_update: update,
        rewards: Rewards::External,
        ..BioslamParams::default()
    }
}

/// `epochs` training epochs of `l` on `seg`, the `index`th segment of the stream.
fn train_on(l: &mut Bioslam, seg: &Segment, index: usize, epochs: u32) {
    for e in 1..=epochs {
        l.train_epoch(seg, &mut TrainCtx::new(3, index, (index * 100) as u64 + e as u64, e, 3.0, 10.0)).unwrap();
    }
}

/// The end of segment `index` (`seg`) for `l`.
fn end_of(l: &mut Bioslam, seg: &Segment, index: usize) {
    l.end_segment(seg, &mut TrainCtx::new(3, index, (index * 100 + 99) as u64, 0, 3.0, 10.0)).unwrap();
}

/// Rewards that follow what the network forgets (`reward_update = "segment-end"`), tested
/// as a coupling: at a segment end every stored trace's reward becomes its replay tuple's
/// loss R_ex with the network as it is then (computed here independently, with the same
/// generator: equal to f32 rounding), so a trajectory whose replay tuples' loss rose gets
/// the higher reward; and a trajectory whose stored rewards are higher gets a larger
/// expected share of the refreshed dynamic memory. With `once` the rewards stay what they
/// were when the traces were made. R = R_ex (`rewards = "external"`): the reward is the
/// loss. The end-to-end case (a trajectory the training forgets) is the next test.
#[test]
fn stored_rewards_follow_the_current_loss_and_steer_the_dynamic_memory() {
    use rand::SeedableRng;
    let (s0, s1, fresh) = (place_segment(0, 12, 9), place_segment(1, 12, 10), place_segment(2, 12, 12));
    let shape = s0.frames[0].shape;
    for update in [RewardUpdate::SegmentEnd, RewardUpdate::Once] {
        let mut l = Bioslam::build(reward_params(update), &BuildCtx { seed: 3, shape }).unwrap();
        for (i, seg) in [&s0, &s1].into_iter().enumerate() {
            train_on(&mut l, seg, i, 6);
            end_of(&mut l, seg, i);
        }
        train_on(&mut l, &fresh, 2, 6);
        // What the segment end will find: each stored trace's replay-tuple loss now, with
        // the generator the learner seeds for segment 2.
        let before: Vec<(u64, f32)> = l.statics.iter().map(|t| (t.id, t.reward)).collect();
        let metas: Vec<FrameMeta> = l.statics.iter().map(|t| trace_meta(t.domain, t.trajectory, t.p)).collect();
        let flat: Vec<f32> = l.statics.codes().concat();
        let mut own = ChaCha8Rng::seed_from_u64(3 ^ 3u64.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let (aug, m) = (l.train.augment.clone(), l.train.margin);
        let expected = rewards::of_traces(&l.net, &flat, &metas, &aug, 3.0, 10.0, m, false, &mut own).unwrap();
        end_of(&mut l, &fresh, 2);
        let after: BTreeMap<u64, f32> = l.statics.iter().map(|t| (t.id, t.reward)).collect();
        for ((id, old), new_loss) in before.iter().zip(&expected.r_ex) {
            // Traces the consolidation forgot are gone; the others carry the loss.
            let Some(&now) = after.get(id) else { continue };
            match update {
                RewardUpdate::SegmentEnd => assert!((now - new_loss).abs() < 1e-5, "trace {id}: {now} vs {new_loss}"),
                RewardUpdate::Once => assert_eq!(now, *old, "trace {id}: frozen"),
            }
        }
        if update == RewardUpdate::SegmentEnd {
            assert!(before.iter().zip(&expected.r_ex).any(|((_, o), n)| (o - n).abs() > 1e-4), "the rewards moved");
        }
        // Steering: t0's traces given twice their rewards draw a larger expected share.
        let share = expected_share(&l, "t0", "t1");
        let doubled: Vec<f32> =
            l.statics.iter().map(|t| if t.trajectory == "t0" { 2.0 } else { 1.0 } * t.reward).collect();
        l.statics.set_rewards(&doubled);
        let raised = expected_share(&l, "t0", "t1");
        assert!(raised > share + 0.02, "t0's expected share of M_D: {share} → {raised}");
        // The log holds both rewards' means per trajectory.
        let q = l.diagnostics();
        for name in ["r_ex_mean", "r_in_mean"] {
            assert!(q.iter().any(|x| x.quantity == name && x.group_kind == "trajectory" && x.group == "t0"), "{name}");
        }
        assert!(q.iter().any(|x| x.quantity == "decoded_spread" && x.group == "a"));
    }
}

/// The paper's feedback end to end: a trajectory the network forgets gets a higher reward
/// and a larger share of the dynamic memory at the next segment end. Trained on t0, then
/// on t1 (another trajectory of other places): t0 is forgotten, which is measured
/// independently on its real frames (their mean R_ex, the hardest-pair L_loc over t0's own
/// frames, rises; so does the replay-tuple loss of t0's stored traces, decoded by G). At
/// t1's segment end, with `reward_update = "segment-end"`, t0's stored
/// traces are rewarded again with the network as it is then: their mean reward rises above
/// what it was when they were made, and t0's expected share of M_D is larger than in the
/// same learner with `once` (identical until that segment end: the rewards only steer
/// what is drawn after it), where t0's rewards stay frozen.
#[test]
fn a_forgotten_trajectory_gets_a_higher_reward_and_share_at_the_next_segment_end() {
    let (s0, s1) = (place_segment(0, 12, 9), place_segment(1, 12, 10));
    let shape = s0.frames[0].shape;
    let mean_reward = |l: &Bioslam, t: &str| {
        let v: Vec<f32> = l.statics.iter().filter(|x| x.trajectory == t).map(|x| x.reward).collect();
        assert!(!v.is_empty(), "{t} has traces");
        v.iter().sum::<f32>() / v.len() as f32
    };
    // t0's loss on its real frames with the network as it is.
    let real_loss = |l: &Bioslam| {
        use rand::SeedableRng;
        let frames: Vec<&Frame> = s0.frames.iter().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (_, codes) = rewards::internal(&l.net, &frames, &l.train.augment, &mut rng);
        let r = rewards::external(&l.net, &frames, &codes, 3.0, 10.0, l.train.margin, false);
        r.iter().sum::<f32>() / r.len() as f32
    };
    // The mean replay-tuple loss of t0's stored traces alone (decoded by G, described by E).
    let decoded_loss = |l: &Bioslam| {
        use rand::SeedableRng;
        let t0: Vec<_> = l.statics.iter().filter(|t| t.trajectory == "t0").collect();
        let metas: Vec<FrameMeta> = t0.iter().map(|t| trace_meta(t.domain, t.trajectory, t.p)).collect();
        let flat: Vec<f32> = t0.iter().flat_map(|t| t.z.iter().copied()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let r = rewards::of_traces(&l.net, &flat, &metas, &l.train.augment, 3.0, 10.0, l.train.margin, false, &mut rng)
            .unwrap();
        r.r_ex.iter().sum::<f32>() / r.r_ex.len() as f32
    };
    let mut at_end = Vec::new();
    for update in [RewardUpdate::SegmentEnd, RewardUpdate::Once] {
        let mut l = Bioslam::build(reward_params(update), &BuildCtx { seed: 3, shape }).unwrap();
        let (mut learned, mut made, mut decoded0) = (0.0, 0.0, 0.0);
        for (i, seg) in [&s0, &s1].into_iter().enumerate() {
            train_on(&mut l, seg, i, 8);
            if i == 1 {
                // Forgotten: t0's real loss rose while the network learned t1.
                let (real, decoded) = (real_loss(&l), decoded_loss(&l));
                assert!(real > 1.2 * learned, "t0's real loss {learned} → {real}");
                assert!(decoded > 1.15 * decoded0, "t0's decoded loss {decoded0} → {decoded}");
            }
            end_of(&mut l, seg, i);
            if i == 0 {
                learned = real_loss(&l);
                made = mean_reward(&l, "t0");
                decoded0 = decoded_loss(&l);
            }
        }
        let now = mean_reward(&l, "t0");
        match update {
            RewardUpdate::SegmentEnd => assert!(
                now > 1.5 * made && now > 1.15 * decoded0,
                "t0's mean reward {made} (decoded {decoded0}) → {now}"
            ),
            RewardUpdate::Once => assert_eq!(now, made, "frozen"),
        }
        at_end.push((now, mean_reward(&l, "t1"), expected_share(&l, "t0", "t1")));
    }
    let [(_, t1_updated, share_updated), (_, t1_once, share_once)] = at_end[..] else { unreachable!() };
    // t1's traces were rewarded when they were made, at that same segment end, in both.
    assert!((t1_updated - t1_once).abs() < 1e-6, "{t1_updated} vs {t1_once}");
    assert!(
        share_updated > share_once + 0.1,
        "t0's expected share of M_D: frozen {share_once}, updated {share_updated}"
    );
}
