//! The hand-written backward passes of the deep-learning stack against central finite
//! differences, and the spherical-harmonic transform against its mathematical identities.
use lifelong_nn::graph::Tuple;
use lifelong_nn::layers::{Conv, NetVlad, SphericalConv};
use lifelong_nn::sht::{degree_power, real_harmonics, Sht};
use lifelong_nn::{gradcheck, Graph, Pad, PadMode, ParamStore, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rand_tensor(shape: &[usize], rng: &mut ChaCha8Rng) -> Tensor {
    let n = shape.iter().product();
    Tensor::new(shape, (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect())
}

/// Values in ±[0.1, 1]: away from the kink of ReLU-like functions, so that finite
/// differences with a step of 1e-2 never straddle it.
fn rand_away_from_zero(shape: &[usize], rng: &mut ChaCha8Rng) -> Tensor {
    let n = shape.iter().product();
    let v = (0..n).map(|_| rng.random_range(0.1f32..1.0) * if rng.random::<bool>() { 1.0 } else { -1.0 }).collect();
    Tensor::new(shape, v)
}

/// A fixed random projection to a scalar, so every output value matters to the loss.
fn project(g: &mut Graph, y: lifelong_nn::Var, seed: u64) -> lifelong_nn::Var {
    let t = g.value(y).clone();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let r = g.input(rand_tensor(&t.shape, &mut rng));
    // Σ r·y as (‖y + r‖² − ‖y − r‖²)/4 with mse: differentiable, uses only graph ops.
    let a = g.add(y, r);
    let b = g.sub(y, r);
    let z = g.input(Tensor::zeros(&t.shape));
    let ma = g.mse(a, z);
    let mb = g.mse(b, z);
    let d = g.sub(ma, mb);
    g.scale(d, t.numel() as f32 / 4.0)
}

const TOL: f32 = 2e-2;

#[test]
fn conv_with_circular_padding_and_stride() {
    for stride in [1, 2] {
        let mut rng = ChaCha8Rng::seed_from_u64(stride as u64);
        let mut store = ParamStore::new();
        let conv = Conv::new(&mut store, "c", 3, 4, 3, stride, PadMode::Zero, &mut rng);
        let x0 = store.add("x", rand_tensor(&[2, 3, 6, 8], &mut rng));
        let err = gradcheck(
            &mut store,
            &|g, s| {
                let x = g.param(s, x0);
                let y = conv.forward(g, s, x);
                project(g, y, 9)
            },
            1e-2,
            40,
            1e-2,
        );
        assert!(err < TOL, "stride {stride}: relative error {err}");
    }
}

#[test]
fn fused_conv_relu_equals_conv_then_relu() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut store = ParamStore::new();
    let conv = Conv::new(&mut store, "c", 3, 4, 3, 2, PadMode::Replicate, &mut rng);
    let x = rand_tensor(&[2, 3, 8, 8], &mut rng);
    let run = |fused: bool| {
        let mut g = Graph::new(true);
        let xi = g.input(x.clone());
        let y = if fused {
            conv.forward_act(&mut g, &store, xi, true)
        } else {
            let y = conv.forward(&mut g, &store, xi);
            g.relu(y)
        };
        let value = g.value(y).clone();
        let l = project(&mut g, y, 5);
        (value, g.backward(l, store.len()))
    };
    let (yf, gf) = run(true);
    let (yc, gc) = run(false);
    assert_eq!(yf, yc);
    assert!(yf.data.contains(&0.0) && yf.data.iter().any(|v| *v > 0.0), "both sides of the kink");
    for (a, b) in gf.iter().zip(&gc) {
        assert_eq!(a, b);
    }
}

#[test]
fn padding_modes_relu_upsample_pool_linear() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut store = ParamStore::new();
    let x0 = store.add("x", rand_away_from_zero(&[2, 3, 4, 5], &mut rng));
    let w = store.add("w", rand_tensor(&[2, 3], &mut rng));
    let b = store.add("b", rand_tensor(&[2], &mut rng));
    let err = gradcheck(
        &mut store,
        &|g, s| {
            let x = g.param(s, x0);
            let p = g.pad(
                x,
                Pad { top: 1, bottom: 2, left: 2, right: 1, height: PadMode::Replicate, width: PadMode::Circular },
            );
            let p = g.pad(p, Pad { top: 1, bottom: 0, left: 0, right: 1, height: PadMode::Zero, width: PadMode::Zero });
            let u = g.upsample2(p);
            let r = g.leaky_relu(u, 0.2);
            let sg = g.sigmoid(r);
            let m = g.mean_spatial(sg);
            let (wv, bv) = (g.param(s, w), g.param(s, b));
            let y = g.linear(m, wv, bv);
            let rl = g.relu(x);
            let t = project(g, rl, 2);
            let yy = project(g, y, 1);
            g.add(t, yy)
        },
        1e-2,
        60,
        1e-2,
    );
    assert!(err < TOL, "relative error {err}");
}

#[test]
fn spherical_conv_layer() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut store = ParamStore::new();
    let sph = SphericalConv::new(&mut store, "s", 4, 3, 2, &mut rng);
    let x0 = store.add("x", rand_tensor(&[2, 3, 8, 8], &mut rng));
    let err = gradcheck(
        &mut store,
        &|g, s| {
            let x = g.param(s, x0);
            // Without the final ReLU (its kink is checked in the padding test).
            let y = sph.forward_linear(g, s, x);
            project(g, y, 3)
        },
        1e-2,
        40,
        1e-2,
    );
    assert!(err < TOL, "relative error {err}");
}

#[test]
fn netvlad_layer() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut store = ParamStore::new();
    let vlad = NetVlad::new(&mut store, "v", 3, 4, 2.0, &mut rng);
    let x0 = store.add("x", rand_tensor(&[2, 4, 3, 3], &mut rng));
    let err = gradcheck(
        &mut store,
        &|g, s| {
            let x = g.param(s, x0);
            let y = vlad.forward(g, s, x);
            project(g, y, 4)
        },
        5e-3,
        40,
        1e-2,
    );
    assert!(err < TOL, "relative error {err}");
}

#[test]
fn losses_triplet_l1_bce_gather_concat() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut store = ParamStore::new();
    let x0 = store.add("x", rand_tensor(&[6, 5], &mut rng));
    let y0 = store.add("y", rand_tensor(&[6, 5], &mut rng));
    let tuples = vec![
        Tuple { anchor: 0, positives: vec![1, 2], negatives: vec![3, 4, 5] },
        Tuple { anchor: 3, positives: vec![4], negatives: vec![0, 1] },
        Tuple { anchor: 5, positives: vec![], negatives: vec![0] },
    ];
    let err = gradcheck(
        &mut store,
        &|g, s| {
            let (x, y) = (g.param(s, x0), g.param(s, y0));
            let c = g.concat(&[x, y]);
            let sel = g.gather(c, &[0, 1, 2, 3, 4, 5, 7]);
            let sel = g.gather(sel, &[0, 1, 2, 3, 4, 5]);
            let t = g.triplet(sel, &tuples, 3.0, true);
            let lt = g.mean(t);
            let t2 = g.triplet(sel, &tuples, 1.5, false);
            let lt2 = g.mean(t2);
            let lt = g.add(lt, lt2);
            let l1 = g.l1(x, y);
            let bce = g.bce_with_logits(y, 0.3);
            let s1 = g.add(lt, l1);
            let s2 = g.add(s1, bce);
            let tot = g.sum(s2);
            g.scale(tot, 0.5)
        },
        1e-3,
        30,
        1e-2,
    );
    assert!(err < TOL, "relative error {err}");
}

#[test]
fn triplet_loss_values_by_hand() {
    // Rows: a = (0,0), p1 = (1,0), p2 = (0,2), n1 = (3,0), n2 = (0,1.5).
    let mut g = Graph::new(false);
    let x = g.input(Tensor::new(&[5, 2], vec![0., 0., 1., 0., 0., 2., 3., 0., 0., 1.5]));
    let tu = vec![Tuple { anchor: 0, positives: vec![1, 2], negatives: vec![3, 4] }];
    // Hardest positive: p2 (d² = 4); hardest negative: n2 (d² = 2.25); margin 0.5:
    // 4 + 0.5 − 2.25 = 2.25.
    let l = g.triplet(x, &tu, 0.5, true);
    assert!((g.value(l).item() - 2.25).abs() < 1e-6);
    // L2 distances: 2 + 0.5 − 1.5 = 1.
    let l = g.triplet(x, &tu, 0.5, false);
    assert!((g.value(l).item() - 1.0).abs() < 1e-6);
    // Far enough negatives give zero.
    let tu = vec![Tuple { anchor: 0, positives: vec![1], negatives: vec![3] }];
    let l = g.triplet(x, &tu, 0.5, true);
    assert_eq!(g.value(l).item(), 0.0);
}

#[test]
fn sht_is_orthonormal_for_every_degree_below_b() {
    for b in [4usize, 8, 16] {
        let sht = Sht::new(b);
        let nc = b * b;
        let mut worst = 0.0f32;
        for c in 0..nc {
            let mut e = vec![0.0f32; nc];
            e[c] = 1.0;
            let back = sht.analyze(&sht.synthesize(&e));
            for (i, v) in back.iter().enumerate() {
                worst = worst.max((v - if i == c { 1.0 } else { 0.0 }).abs());
            }
        }
        // f32 sums over 4B² grid points: ~1e-6 up to B = 8, a few 1e-6 at B = 16.
        let tol = if b <= 8 { 2e-6 } else { 1e-5 };
        assert!(worst < tol, "b={b}: max deviation {worst}");
    }
}

#[test]
fn sht_reconstructs_band_limited_signal_and_matches_harmonics() {
    let b = 8;
    let sht = Sht::new(b);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let coeffs: Vec<f32> = (0..b * b).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    // Grid values computed independently from the harmonics in f64.
    let n = 2 * b;
    let mut grid = vec![0.0f32; n * n];
    for j in 0..n {
        let beta = std::f64::consts::PI * (2 * j + 1) as f64 / (4 * b) as f64;
        for k in 0..n {
            let alpha = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            let y = real_harmonics(b, beta, alpha);
            grid[j * n + k] = y.iter().zip(&coeffs).map(|(a, c)| a * *c as f64).sum::<f64>() as f32;
        }
    }
    let synth = sht.synthesize(&coeffs);
    for (a, b) in synth.iter().zip(&grid) {
        assert!((a - b).abs() < 1e-4, "synthesis {a} vs {b}");
    }
    let back = sht.analyze(&grid);
    for (a, b) in back.iter().zip(&coeffs) {
        assert!((a - b).abs() < 1e-4, "analysis {a} vs {b}");
    }
}

#[test]
fn degree_power_is_invariant_to_column_shifts() {
    let b = 8;
    let n = 2 * b;
    let sht = Sht::new(b);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let grid: Vec<f32> = (0..n * n).map(|_| rng.random_range(0.0f32..1.0)).collect();
    let p0 = degree_power(&sht.analyze(&grid), b);
    for shift in [1, 3, 8] {
        let shifted: Vec<f32> = (0..n * n).map(|i| grid[(i / n) * n + (i % n + n - shift) % n]).collect();
        let p1 = degree_power(&sht.analyze(&shifted), b);
        for (a, c) in p0.iter().zip(&p1) {
            assert!((a - c).abs() < 1e-4 * a.max(1.0), "shift {shift}: {a} vs {c}");
        }
        // |f_l0| (the zonal coefficient) is unchanged on its own.
        let (c0, c1) = (sht.analyze(&grid), sht.analyze(&shifted));
        for l in 0..b {
            assert!((c0[l * l + l].abs() - c1[l * l + l].abs()).abs() < 1e-4);
        }
    }
}

#[test]
fn spherical_conv_output_shifts_with_its_input() {
    let b = 8;
    let n = 2 * b;
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut store = ParamStore::new();
    let sph = SphericalConv::new(&mut store, "s", b, 3, 4, &mut rng);
    let x = rand_tensor(&[1, 3, n, n], &mut rng);
    let shift = 5;
    let mut xs = x.clone();
    for (i, v) in xs.data.iter_mut().enumerate() {
        let (plane, r, c) = (i / (n * n), (i / n) % n, i % n);
        *v = x.data[plane * n * n + r * n + (c + n - shift) % n];
    }
    let run = |t: &Tensor| {
        let mut g = Graph::new(false);
        let v = g.input(t.clone());
        let y = sph.forward(&mut g, &store, v);
        g.value(y).clone()
    };
    let (y, ys) = (run(&x), run(&xs));
    for (i, v) in ys.data.iter().enumerate() {
        let (plane, r, c) = (i / (n * n), (i / n) % n, i % n);
        let expect = y.data[plane * n * n + r * n + (c + n - shift) % n];
        assert!((v - expect).abs() < 1e-4, "at {i}: {v} vs {expect}");
    }
}

#[test]
fn checkpoint_round_trip_with_adam_state() {
    use lifelong_nn::checkpoint;
    use lifelong_nn::optim::{Adam, AdamConfig};
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut store = ParamStore::new();
    let conv = Conv::new(&mut store, "c", 3, 4, 3, 1, PadMode::Zero, &mut rng);
    let mut adam = Adam::new(AdamConfig::default(), &store);
    let x = rand_tensor(&[2, 3, 5, 5], &mut rng);
    for _ in 0..3 {
        let mut g = Graph::new(true);
        let xi = g.input(x.clone());
        let y = conv.forward(&mut g, &store, xi);
        let l = g.mean(y);
        let grads = g.backward(l, store.len());
        adam.step(&mut store, &grads);
    }
    let kept = rand_tensor(&[2, 3], &mut rng);
    let bytes = checkpoint::save(
        &store,
        Some(&adam),
        &[("method", "test".into())],
        &[checkpoint::Extra::tensor("kept", &kept)],
    )
    .unwrap();
    let mut store2 = ParamStore::new();
    let _ = Conv::new(&mut store2, "c", 3, 4, 3, 1, PadMode::Zero, &mut ChaCha8Rng::seed_from_u64(99));
    let mut adam2 = Adam::new(AdamConfig::default(), &store2);
    let loaded = checkpoint::load(&bytes, &mut store2, Some(&mut adam2)).unwrap();
    assert_eq!(loaded.meta.get("method").map(String::as_str), Some("test"));
    assert_eq!(loaded.extra.get("kept"), Some(&kept));
    assert_eq!(store2, store);
    assert_eq!(adam2, adam);
    // A corrupt or mismatched checkpoint is an error, not a panic.
    assert!(checkpoint::load(&bytes[..bytes.len() / 2], &mut store2, None).is_err());
    let mut other = ParamStore::new();
    let _ = Conv::new(&mut other, "c", 3, 5, 3, 1, PadMode::Zero, &mut rng);
    assert!(checkpoint::load(&bytes, &mut other, None).is_err());
}
