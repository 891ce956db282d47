//! The GPL network's generative pair (G, D) and its losses, the learned methods' error
//! paths, and checkpoint round-trips through the `Learner` trait.
use lifelong_bench::data::{DomainInfo, Frame, FrameId, FrameMeta, FrameShape, Segment};
use lifelong_bench::gpl::{DecoderOutput, Gpl, GplConfig};
use lifelong_bench::learner::TrainCtx;
use lifelong_bench::method::BuildCtx;
use lifelong_bench::nn::optim::{Adam, AdamConfig};
use lifelong_bench::nn::{gradcheck, Graph, ParamStore, Tensor};
use lifelong_bench::registry::Registry;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SHAPE: FrameShape = FrameShape { channels: 3, height: 16, width: 16 };

fn frames(n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            // Smooth images: a few column stripes whose phase depends on the frame.
            (0..SHAPE.len())
                .map(|k| {
                    let x = (k % 16) as f32;
                    let y = ((k / 16) % 16) as f32;
                    (0.5 + 0.4 * ((x + i as f32) * 0.7).sin() * (y * 0.3).cos() + 0.05 * rng.random::<f32>())
                        .clamp(0.0, 1.0)
                })
                .collect()
        })
        .collect()
}

fn generative() -> Gpl {
    Gpl::new(&GplConfig { generative: true, clusters: 4, ..GplConfig::default() }, SHAPE, 3).unwrap()
}

#[test]
fn decoder_and_discriminator_shapes_and_ranges() {
    let net = generative();
    let data = frames(2, 1);
    let refs: Vec<&[f32]> = data.iter().map(|v| v.as_slice()).collect();
    let mut g = Graph::new(false);
    let x = net.input(&mut g, &refs);
    let z = net.encode(&mut g, x);
    assert_eq!(g.value(z).shape, vec![2, 64, 4, 4]);
    let q = net.decode(&mut g, z).unwrap();
    assert_eq!(g.value(q).shape, vec![2, 3, 16, 16]);
    assert!(g.value(q).data.iter().all(|v| (0.0..=1.0).contains(v)), "G ends in a sigmoid");
    let d = net.discriminate(&mut g, q).unwrap();
    assert_eq!(g.value(d).shape, vec![2, 1]);
    // A network built without the pair says so instead of panicking.
    let plain = Gpl::new(&GplConfig::default(), SHAPE, 3).unwrap();
    let mut g = Graph::new(false);
    let x = plain.input(&mut g, &refs);
    let z = plain.encode(&mut g, x);
    assert!(plain.decode(&mut g, z).is_err());
}

/// `decoder_output = linear` drops only the squashing, `clip` clips to [0, 1]: for the same
/// weights the sigmoid decoder's images are the sigmoid of the linear decoder's, the
/// clipped decoder's its clip. Where the sigmoid saturates (the last bias at 30, every
/// image ≈ 1), the L1 reconstruction's gradient on that bias vanishes through the sigmoid
/// (σ'(30) ≈ 1e-13) and stays whole without it and through the clip (straight-through):
/// every value lies above its frame (these frames are ≤ 0.95), so ∂ mean|q − x| / ∂b_c =
/// (values of channel c) / (all values) = 1/3 for each of the 3 channels.
#[test]
fn linear_decoder_keeps_the_gradient_where_the_sigmoid_saturates() {
    let build = |out: DecoderOutput| {
        let cfg = GplConfig { generative: true, clusters: 4, decoder_output: out, ..GplConfig::default() };
        Gpl::new(&cfg, SHAPE, 3).unwrap()
    };
    let (sig, lin, clip) = (build(DecoderOutput::Sigmoid), build(DecoderOutput::Linear), build(DecoderOutput::Clip));
    let data = frames(2, 5);
    let refs: Vec<&[f32]> = data.iter().map(|v| v.as_slice()).collect();
    let decode = |net: &Gpl| {
        let mut g = Graph::new(false);
        let x = net.input(&mut g, &refs);
        let z = net.encode(&mut g, x);
        let q = net.decode(&mut g, z).unwrap();
        g.value(q).data.clone()
    };
    let (qs, ql, qc) = (decode(&sig), decode(&lin), decode(&clip));
    assert!(ql.iter().any(|v| *v < 0.0), "a linear output is not squashed");
    for ((a, b), c) in qs.iter().zip(&ql).zip(&qc) {
        assert!((a - 1.0 / (1.0 + (-b).exp())).abs() < 1e-6, "sigmoid {a} vs σ(linear) of {b}");
        // b + (clip(b) − b) in f32: exact inside [0, 1] and below, within an ulp above.
        assert!((c - b.clamp(0.0, 1.0)).abs() <= 1e-6, "clip {c} vs the linear {b} clipped");
    }
    let bias_grad = |mut net: Gpl| {
        let last = net.decoder.as_ref().unwrap().convs[2].b;
        net.store.value_mut(last).data.fill(30.0);
        let mut g = Graph::new(true);
        let x = net.input(&mut g, &refs);
        let l = net.reconstruction_loss(&mut g, x).unwrap();
        let grads = g.backward(l, net.store.len());
        grads[last.0].clone().expect("the last bias gets a gradient").data
    };
    for v in bias_grad(sig) {
        assert!(v.abs() < 1e-10, "through a saturated sigmoid: {v}");
    }
    for net in [lin, clip] {
        let out = net.config.decoder_output;
        for v in bias_grad(net) {
            assert!((v - 1.0 / 3.0).abs() < 1e-5, "{out:?} output: {v}");
        }
    }
}

/// L1 reconstruction ‖G(E(q)) − q‖₁ + latent consistency ‖E(G(z)) − z‖ (as MSE) + the
/// non-saturating GAN losses: the gradient of their sum matches finite differences.
#[test]
fn generative_losses_have_correct_gradients() {
    let net = generative();
    let data = frames(2, 2);
    let x_t = Tensor::new(&[2, 3, 16, 16], data.concat());
    let mut store: ParamStore = net.store.clone();
    let err = gradcheck(
        &mut store,
        &|g, s| {
            let mut n = net.clone();
            n.store = s.clone();
            let x = g.input(x_t.clone());
            let rec = n.reconstruction_loss(g, x).unwrap();
            let z = n.encode(g, x);
            let lat = n.latent_loss(g, z).unwrap();
            let q = n.decode(g, z).unwrap();
            let (gen, disc) = n.gan_losses(g, x, q).unwrap();
            let a = g.add(rec, lat);
            let b = g.add(gen, disc);
            g.add(a, b)
        },
        2e-3,
        6,
        5e-2,
    );
    assert!(err < 5e-2, "relative error {err}");
}

#[test]
fn gan_losses_by_hand() {
    // With D's head zeroed, every logit is 0: D = 1/2, so −log D = log 2 for the generator
    // and 2·log 2 for the discriminator.
    let mut net = generative();
    let head = net.discriminator.as_ref().unwrap().head.clone();
    net.store.value_mut(head.w).data.fill(0.0);
    net.store.value_mut(head.b).data.fill(0.0);
    let data = frames(2, 9);
    let refs: Vec<&[f32]> = data.iter().map(|v| v.as_slice()).collect();
    let mut g = Graph::new(false);
    let x = net.input(&mut g, &refs);
    let z = net.encode(&mut g, x);
    let q = net.decode(&mut g, z).unwrap();
    let (gen, disc) = net.gan_losses(&mut g, x, q).unwrap();
    let ln2 = std::f32::consts::LN_2;
    assert!((g.value(gen).item() - ln2).abs() < 1e-6);
    assert!((g.value(disc).item() - 2.0 * ln2).abs() < 1e-6);
}

#[test]
fn autoencoder_reconstruction_improves_with_adam() {
    let mut net = generative();
    let data = frames(8, 4);
    let refs: Vec<&[f32]> = data.iter().map(|v| v.as_slice()).collect();
    let mut adam = Adam::new(AdamConfig::default(), &net.store);
    let loss = |net: &Gpl, g: &mut Graph| {
        let x = net.input(g, &refs);
        net.reconstruction_loss(g, x).unwrap()
    };
    let first = {
        let mut g = Graph::new(false);
        let l = loss(&net, &mut g);
        g.value(l).item()
    };
    for _ in 0..60 {
        let mut g = Graph::new(true);
        let l = loss(&net, &mut g);
        let grads = g.backward(l, net.store.len());
        adam.step(&mut net.store, &grads);
    }
    let mut g = Graph::new(false);
    let l = loss(&net, &mut g);
    let last = g.value(l).item();
    assert!(last < 0.7 * first, "L1 reconstruction {first} → {last}");
}

/// Per channel, G's last bias starts at the value whose output is the channel's mean pixel
/// (clamped to [0.01, 0.99]): the logit for the sigmoid, the mean itself for `clip`.
#[test]
fn decoder_output_starts_at_the_mean_pixel() {
    let plane = SHAPE.height * SHAPE.width;
    // Channel 0: 0.1 and 0.3 (mean 0.2); channel 1: 0.5; channel 2: black (0 → 0.01).
    let frame = |a: f32| -> Vec<f32> { [vec![a; plane], vec![0.5; plane], vec![0.0; plane]].concat() };
    let data = [frame(0.1), frame(0.3)];
    let refs: Vec<&[f32]> = data.iter().map(|v| v.as_slice()).collect();
    let logit = |m: f64| (m / (1.0 - m)).ln() as f32;
    for (out, want) in
        [(DecoderOutput::Sigmoid, [logit(0.2), 0.0, logit(0.01)]), (DecoderOutput::Clip, [0.2, 0.5, 0.01])]
    {
        let cfg = GplConfig { generative: true, clusters: 4, decoder_output: out, ..GplConfig::default() };
        let mut net = Gpl::new(&cfg, SHAPE, 3).unwrap();
        net.init_decoder_output(&refs);
        let b = net.store.value(net.decoder.as_ref().unwrap().convs[2].b);
        for (got, want) in b.data.iter().zip(want) {
            assert!((got - want).abs() < 1e-5, "{out:?}: bias {:?}, want {want:?}", b.data);
        }
    }
    // Without a decoder nothing happens (and nothing panics).
    let mut plain = Gpl::new(&GplConfig::default(), SHAPE, 3).unwrap();
    plain.init_decoder_output(&refs);
    // The first segment's preparation applies it with `decoder_mean_init`, and only then.
    for on in [true, false] {
        let cfg = GplConfig { generative: true, clusters: 4, decoder_mean_init: on, ..GplConfig::default() };
        let mut net = Gpl::new(&cfg, SHAPE, 3).unwrap();
        let id = net.decoder.as_ref().unwrap().convs[2].b;
        let before = net.store.value(id).data.clone();
        let mut state = lifelong_bench::gpl::train::SegmentState::default();
        let seg = segment(data.to_vec());
        let train = lifelong_bench::gpl::train::TrainConfig::default();
        state.prepare(&mut net, &train, 3, &seg, &mut TrainCtx::new(0, 3, 1, 1, 3.0, 10.0));
        let after = &net.store.value(id).data;
        if on {
            assert!((after[0] - logit(0.2)).abs() < 1e-5 && (after[2] - logit(0.01)).abs() < 1e-5, "{after:?}");
        } else {
            assert_eq!(after, &before);
        }
    }
}

fn segment(data: Vec<Vec<f32>>) -> Segment {
    segment_at(data, 3, "a", "t", 0.0)
}

/// Frames of two visits along a line starting at `x0`, 4 m apart.
fn segment_at(data: Vec<Vec<f32>>, index: usize, domain: &str, trajectory: &str, x0: f64) -> Segment {
    let frames = data
        .into_iter()
        .enumerate()
        .map(|(i, d)| Frame {
            meta: FrameMeta {
                id: FrameId(i as u32),
                domain: domain.into(),
                trajectory: trajectory.into(),
                visit: (i % 2) as u32,
                index: (i / 2) as u32,
                position: [x0 + (i / 2) as f64 * 4.0, 0.0, 0.0],
                yaw: 0.0,
                timestamp: 0.0,
            },
            shape: SHAPE,
            data: d,
        })
        .collect();
    Segment {
        index,
        index_in_trajectory: 0,
        domain: domain.into(),
        trajectory: trajectory.into(),
        frames,
        positive_radius_m: 3.0,
        negative_radius_m: 10.0,
    }
}

#[test]
fn nan_input_stops_a_learned_method_with_a_clear_error() {
    let reg = Registry::builtin();
    for name in ["finetune", "netvlad", "joint", "bioslam", "si", "ewc", "gr"] {
        let mut l = reg.get(name).unwrap().build(&toml::Table::new(), &BuildCtx { seed: 0, shape: SHAPE }).unwrap();
        let mut data = frames(16, 5);
        data[3][7] = f32::NAN;
        let seg = segment(data);
        let mut ctx = TrainCtx::new(0, 3, 1, 1, 3.0, 10.0);
        let err = l.train_epoch(&seg, &mut ctx).expect_err("NaN pixels must stop training").to_string();
        assert!(err.contains(name) && err.contains("segment 3") && err.contains("epoch 1"), "{name}: {err}");
    }
}

#[test]
fn learned_methods_train_checkpoint_and_resume_identically() {
    let reg = Registry::builtin();
    let seg = segment(frames(16, 6));
    let probe: Vec<Frame> = seg.frames.clone();
    let domain = |name: &str| DomainInfo { name: name.into(), modality: "lidar".into(), stream_index: 0 };
    for name in ["finetune", "joint", "si", "ewc", "gr"] {
        let spec = reg.get(name).unwrap();
        let build = || spec.build(&toml::Table::new(), &BuildCtx { seed: 1, shape: SHAPE }).unwrap();
        let mut a = build();
        a.begin_domain(&domain("a")).unwrap();
        a.train_epoch(&seg, &mut TrainCtx::new(1, 3, 1, 1, 3.0, 10.0)).unwrap();
        a.end_segment(&seg, &mut TrainCtx::new(1, 3, 1, 0, 3.0, 10.0)).unwrap();
        // A new domain: SI and EWC consolidate, so the next epoch carries their penalty.
        a.begin_domain(&domain("b")).unwrap();
        // What each keeps of the past: SI and EWC three per-parameter vectors, GR the
        // frozen previous model (its parameter count includes that copy).
        let kept = a.memory().map(|m| m.store_bytes as usize);
        match name {
            "si" | "ewc" => assert_eq!(kept, Some(3 * 4 * a.parameter_count()), "{name}"),
            "gr" => assert_eq!(kept, Some(4 * a.parameter_count() / 2), "{name}"),
            _ => {}
        }
        let state = a.save_state().unwrap().expect("learned methods checkpoint");
        let mut b = build();
        b.load_state(&state).unwrap();
        a.train_epoch(&seg, &mut TrainCtx::new(1, 3, 2, 2, 3.0, 10.0)).unwrap();
        b.train_epoch(&seg, &mut TrainCtx::new(1, 3, 2, 2, 3.0, 10.0)).unwrap();
        assert_eq!(a.describe(&probe).unwrap(), b.describe(&probe).unwrap(), "{name}: resumed training differs");
        // A checkpoint of another method is refused with a message.
        let other = reg.get(if name == "finetune" { "joint" } else { "finetune" }).unwrap();
        let mut c = other.build(&toml::Table::new(), &BuildCtx { seed: 1, shape: SHAPE }).unwrap();
        assert!(c.load_state(&state).is_err());
        assert!(c.load_state(b"not a checkpoint").is_err());
    }
    // joint reports the frames it keeps.
    let mut j = reg.get("joint").unwrap().build(&toml::Table::new(), &BuildCtx { seed: 1, shape: SHAPE }).unwrap();
    j.train_epoch(&seg, &mut TrainCtx::new(1, 3, 1, 1, 3.0, 10.0)).unwrap();
    assert!(j.keeps_raw_frames());
    let m = j.memory().unwrap();
    assert_eq!(m.static_traces, 16);
    assert_eq!(m.store_bytes, (16 * SHAPE.len() * 4) as u64);
}

/// `gr` writes its loss terms to `losses.csv`: unweighted, so that the epoch's loss is
/// their weighted sum (every step has every term; the mean is linear), with the mixing
/// ratio r = 1/t of domain t, and the replays' terms from the second domain on.
#[test]
fn gr_epoch_terms_add_up_to_the_weighted_loss() {
    let reg = Registry::builtin();
    let params: toml::Table = "w_distill = 2.0\nw_image = 0.5\nw_gan = 0.7".parse().unwrap();
    let mut l = reg.get("gr").unwrap().build(&params, &BuildCtx { seed: 2, shape: SHAPE }).unwrap();
    let domain = |name: &str| DomainInfo { name: name.into(), modality: "lidar".into(), stream_index: 0 };
    let (a, b) = (segment(frames(16, 8)), segment_at(frames(16, 9), 4, "b", "u", 100.0));
    l.begin_domain(&domain("a")).unwrap();
    let s = l.train_epoch(&a, &mut TrainCtx::new(2, 3, 1, 1, 3.0, 10.0)).unwrap();
    let names: Vec<&str> = s.terms.keys().map(|k| k.as_str()).collect();
    let expected = [
        "discriminator",
        "fake_saturated",
        "fake_spread",
        "gan_generator",
        "image",
        "loc_real",
        "prior_active",
        "real_spread",
    ];
    assert_eq!(names, expected, "no replay in domain 1");
    let t = |k: &str| s.terms[k];
    let sum = t("loc_real") + 0.5 * t("image") + 0.7 * t("gan_generator");
    let loss = s.loss.unwrap();
    assert!((loss - sum).abs() < 1e-5 * loss.abs().max(1.0), "domain 1: loss {loss} vs terms {sum}");
    assert!(t("real_spread") > 0.0 && t("discriminator") > 0.0 && t("fake_spread") > 0.0);
    assert!((0.0..=1.0).contains(&t("fake_saturated")));
    l.end_segment(&a, &mut TrainCtx::new(2, 3, 1, 0, 3.0, 10.0)).unwrap();
    l.begin_domain(&domain("b")).unwrap();
    let s = l.train_epoch(&b, &mut TrainCtx::new(2, 4, 2, 1, 3.0, 10.0)).unwrap();
    assert_eq!(s.terms.len(), expected.len() + 3, "{:?}", s.terms);
    let t = |k: &str| s.terms[k];
    // Domain 2: r = 1/2 on the real tuples, 1 − r on the replays' loss and distillation
    let sum = 0.5 * t("loc_real")
        + 0.5 * (t("loc_replay") + 2.0 * t("distill"))
        + 0.5 * t("image")
        + 0.7 * t("gan_generator");
    let loss = s.loss.unwrap();
    assert!((loss - sum).abs() < 1e-5 * loss.abs().max(1.0), "domain 2: loss {loss} vs terms {sum}");
    // The student starts as a copy of the scholar: on this one-step epoch (16 frames, a
    // batch of 30) the distillation is 0; after the step the two differ.
    assert_eq!(t("distill"), 0.0, "{:?}", s.terms);
    assert!(t("replay_spread") > 0.0, "the young generator's replays are not all alike: {:?}", s.terms);
    // A checkpoint taken in domain 2 (the frozen scholar in it) resumes to the same training.
    let state = l.save_state().unwrap().unwrap();
    let mut resumed = reg.get("gr").unwrap().build(&params, &BuildCtx { seed: 2, shape: SHAPE }).unwrap();
    resumed.load_state(&state).unwrap();
    let s = l.train_epoch(&b, &mut TrainCtx::new(2, 4, 3, 2, 3.0, 10.0)).unwrap();
    assert!(s.terms["distill"] > 0.0, "{:?}", s.terms);
    resumed.train_epoch(&b, &mut TrainCtx::new(2, 4, 3, 2, 3.0, 10.0)).unwrap();
    assert_eq!(l.describe(&b.frames).unwrap(), resumed.describe(&b.frames).unwrap(), "resumed training differs");
}

/// `gr`'s image reconstruction trains the generator only by default: the descriptors after
/// an epoch do not depend on its weight, and do with `image_to_encoder = true`.
#[test]
fn gr_image_term_reaches_the_encoder_only_when_asked() {
    let reg = Registry::builtin();
    let seg = segment(frames(16, 10));
    let after_epoch = |extra: &str| {
        let params: toml::Table = extra.parse().unwrap();
        let mut l = reg.get("gr").unwrap().build(&params, &BuildCtx { seed: 4, shape: SHAPE }).unwrap();
        l.begin_domain(&DomainInfo { name: "a".into(), modality: "lidar".into(), stream_index: 0 }).unwrap();
        l.train_epoch(&seg, &mut TrainCtx::new(4, 3, 1, 1, 3.0, 10.0)).unwrap();
        l.describe(&seg.frames).unwrap()
    };
    assert_eq!(after_epoch("w_image = 0.0"), after_epoch("w_image = 5.0"), "E(q) is detached by default");
    assert_ne!(
        after_epoch("w_image = 0.0\nimage_to_encoder = true"),
        after_epoch("w_image = 5.0\nimage_to_encoder = true"),
        "with image_to_encoder the L1 term trains E"
    );
}

fn small(extra: &str) -> toml::Table {
    format!("clusters = 4\nbatch = 8\nmemory_clusters = 3\nper_cluster = 2\nmax_clusters = 4\ndynamic = 5\n{extra}")
        .parse()
        .unwrap()
}

#[test]
fn bioslam_consolidates_replays_and_resumes_identically() {
    let reg = Registry::builtin();
    let spec = reg.get("bioslam").unwrap();
    let build = |p: &toml::Table| spec.build(p, &BuildCtx { seed: 2, shape: SHAPE }).unwrap();
    let s1 = segment_at(frames(16, 7), 0, "a", "t1", 0.0);
    let s2 = segment_at(frames(16, 8), 1, "b", "t2", 1000.0);
    let probe: Vec<Frame> = s1.frames.iter().chain(&s2.frames).cloned().collect();
    let mut a = build(&small(""));
    a.train_epoch(&s1, &mut TrainCtx::new(2, 0, 1, 1, 3.0, 10.0)).unwrap();
    let m = a.memory().unwrap();
    assert_eq!((m.static_traces, m.dynamic_traces, m.replays), (0, 0, 0), "nothing is stored before a segment ends");
    a.end_segment(&s1, &mut TrainCtx::new(2, 0, 1, 0, 3.0, 10.0)).unwrap();
    let m = a.memory().unwrap();
    // Algorithm 1: 3 clusters of at most 2 traces (16 frames); Algorithm 3: M_d ≤ traces.
    assert!(m.clusters <= 3 && m.static_traces <= 6 && m.static_traces >= 3, "{m:?}");
    assert_eq!(m.dynamic_traces, m.static_traces.min(5));
    let zdim = 64 * (SHAPE.height / 4) * (SHAPE.width / 4);
    // Static: codes, 48-byte headers, a u32 size and a centroid per cluster, the names
    // "a" and "t1" (24-byte String each); dynamic: codes and 32 bytes a trace.
    let centroid_bytes = m.clusters * (4 * (zdim + 3) + 4);
    let names = (1 + 24) + (2 + 24);
    let statics = m.static_traces * (4 * zdim + 48) + centroid_bytes + names;
    assert_eq!(m.store_bytes as usize, statics + m.dynamic_traces * (4 * zdim + 32));
    let q = |name: &str| m.quantities.iter().find(|q| q.quantity == name).map(|q| q.value);
    assert_eq!(q("bytes_per_trace"), Some(statics as f64 / m.static_traces as f64));
    assert_eq!(q("code_bytes_per_trace"), Some(4.0 * zdim as f64));
    // The second segment replays (one replay batch = batch / 2 = 4 traces per step).
    a.train_epoch(&s2, &mut TrainCtx::new(2, 1, 2, 1, 3.0, 10.0)).unwrap();
    let replays = a.memory().unwrap().replays;
    assert_eq!(replays, 4 * 2, "two steps of 4 replayed traces");
    let state = a.save_state().unwrap().expect("bioslam checkpoints");
    let mut b = build(&small(""));
    b.load_state(&state).unwrap();
    assert_eq!(a.memory(), b.memory());
    for l in [&mut a, &mut b] {
        l.train_epoch(&s2, &mut TrainCtx::new(2, 1, 3, 2, 3.0, 10.0)).unwrap();
        l.end_segment(&s2, &mut TrainCtx::new(2, 1, 3, 0, 3.0, 10.0)).unwrap();
    }
    assert_eq!(a.describe(&probe).unwrap(), b.describe(&probe).unwrap(), "resumed training differs");
    let m = a.memory().unwrap();
    assert_eq!(m, b.memory().unwrap());
    // Algorithm 2: two consolidations of 3 clusters, K_max = 4.
    assert!(m.clusters <= 4, "{m:?}");
    m.check().unwrap();
    for kind in ["trajectory", "domain"] {
        let groups: Vec<_> = m.shares.iter().filter(|s| s.kind == kind).collect();
        assert_eq!(groups.len(), 2, "{kind}: {groups:?}");
        assert!(groups.iter().all(|s| s.reward_ratio.is_some()));
    }
    assert!(c_refuses(&state));
}

/// no-cluster's memory (codes in one buffer, centroids implied) survives a checkpoint:
/// the resumed learner consolidates, replays and describes as the uninterrupted one.
#[test]
fn bioslam_no_cluster_resumes_identically() {
    let reg = Registry::builtin();
    let spec = reg.get("bioslam").unwrap();
    let build = || spec.build(&small("clustering = false"), &BuildCtx { seed: 5, shape: SHAPE }).unwrap();
    let s1 = segment_at(frames(12, 10), 0, "a", "t1", 0.0);
    let s2 = segment_at(frames(12, 11), 1, "b", "t2", 1000.0);
    let mut a = build();
    a.train_epoch(&s1, &mut TrainCtx::new(5, 0, 1, 1, 3.0, 10.0)).unwrap();
    a.end_segment(&s1, &mut TrainCtx::new(5, 0, 1, 0, 3.0, 10.0)).unwrap();
    a.train_epoch(&s2, &mut TrainCtx::new(5, 1, 2, 1, 3.0, 10.0)).unwrap();
    let mut b = build();
    b.load_state(&a.save_state().unwrap().unwrap()).unwrap();
    assert_eq!(a.memory(), b.memory());
    for l in [&mut a, &mut b] {
        l.end_segment(&s2, &mut TrainCtx::new(5, 1, 2, 0, 3.0, 10.0)).unwrap();
        l.train_epoch(&s2, &mut TrainCtx::new(5, 1, 3, 2, 3.0, 10.0)).unwrap();
    }
    let m = a.memory().unwrap();
    assert_eq!((m.static_traces, m.clusters), (24, 24));
    assert_eq!(Some(m), b.memory());
    let probe: Vec<Frame> = s1.frames.iter().chain(&s2.frames).cloned().collect();
    assert_eq!(a.describe(&probe).unwrap(), b.describe(&probe).unwrap());
}

fn c_refuses(state: &[u8]) -> bool {
    let reg = Registry::builtin();
    let mut c = reg.get("finetune").unwrap().build(&toml::Table::new(), &BuildCtx { seed: 2, shape: SHAPE }).unwrap();
    c.load_state(state).is_err()
}

#[test]
fn bioslam_ablations_change_what_is_stored() {
    let reg = Registry::builtin();
    let spec = reg.get("bioslam").unwrap();
    let s1 = segment_at(frames(16, 9), 0, "a", "t1", 0.0);
    let run = |extra: &str| {
        let mut l = spec.build(&small(extra), &BuildCtx { seed: 4, shape: SHAPE }).unwrap();
        l.train_epoch(&s1, &mut TrainCtx::new(4, 0, 1, 1, 3.0, 10.0)).unwrap();
        l.end_segment(&s1, &mut TrainCtx::new(4, 0, 1, 0, 3.0, 10.0)).unwrap();
        l.memory().unwrap()
    };
    // no-cluster keeps every trace (and, as the ablation intends, forgets nothing).
    let m = run("clustering = false");
    assert_eq!((m.static_traces, m.clusters), (16, 16));
    // Unknown parameters and bad values are refused with the parameter's name.
    let bad = |t: &str| {
        spec.build(&t.parse::<toml::Table>().unwrap(), &BuildCtx { seed: 4, shape: SHAPE }).err().unwrap().to_string()
    };
    assert!(bad("gama = 0.5").contains("unknown field `gama`"));
    assert!(bad("gamma = 1.5").contains("gamma"));
    assert!(bad("rewards = \"neither\"").contains("rewards") || bad("rewards = \"neither\"").contains("neither"));
}
