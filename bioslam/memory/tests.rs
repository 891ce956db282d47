//! Unit tests of the static and dynamic memories.
use super::*;
use rand::SeedableRng;

fn trace(id: u64, z: Vec<f32>, p: [f64; 3], reward: f32) -> Trace {
    Trace { id, z, p, reward, replays: 0, domain: "d".into(), trajectory: "t".into() }
}

fn cfg() -> MemoryConfig {
    MemoryConfig {
        clusters: 4,
        per_cluster: 3,
        max_clusters: 6,
        dynamic: 5,
        gamma: 0.5,
        decay_count: DecayCount::Revisit,
        lambda: 0.1,
        no_cluster: false,
    }
}

fn random_traces(n: usize, rng: &mut ChaCha8Rng) -> Vec<Trace> {
    (0..n as u64)
        .map(|i| {
            let z = (0..8).map(|_| rng.random_range(0.0f32..1.0)).collect();
            trace(i, z, [rng.random_range(0.0..100.0), 0.0, 0.0], rng.random_range(0.0..1.0))
        })
        .collect()
}

#[test]
fn consolidation_bounds_clusters_and_traces_per_cluster() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut m = StaticMemory::default();
    for round in 0..5 {
        let ts = random_traces(40, &mut rng);
        m.consolidate(ts, &cfg(), &mut rng);
        assert!(m.clusters() <= 6, "round {round}: {} clusters", m.clusters());
        assert!(m.to_clusters().iter().all(|c| !c.traces.is_empty() && c.traces.len() <= 3));
    }
    // `no-cluster` keeps every trace.
    let mut all = StaticMemory::default();
    let ts = random_traces(40, &mut rng);
    all.consolidate(ts, &MemoryConfig { no_cluster: true, ..cfg() }, &mut rng);
    assert_eq!(all.traces(), 40);
}

#[test]
fn forgetting_removes_a_member_of_the_closest_pair() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..20 {
        let clusters: Vec<Cluster> = (0..8)
            .map(|i| Cluster {
                centroid: (0..3).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
                traces: vec![trace(i, vec![0.0], [0.0; 3], rng.random_range(0.0..1.0))],
            })
            .collect();
        // Brute force: every pair's distance, the minimum pair.
        let mut best = (f32::INFINITY, 0, 0);
        for i in 0..8 {
            for j in 0..8 {
                if i != j {
                    let d: f32 =
                        clusters[i].centroid.iter().zip(&clusters[j].centroid).map(|(a, b)| (a - b).powi(2)).sum();
                    if d < best.0 {
                        best = (d, i.min(j), i.max(j));
                    }
                }
            }
        }
        let mut m = StaticMemory::from_clusters(clusters.clone());
        assert_eq!(m.forget(7), 1);
        let kept = m.to_clusters();
        let gone: Vec<usize> = (0..8).filter(|&i| !kept.contains(&clusters[i])).collect();
        assert_eq!(gone.len(), 1);
        assert!(gone[0] == best.1 || gone[0] == best.2, "removed {} not in closest pair {:?}", gone[0], best);
        // The lower mean reward of the pair is the one removed.
        let (ri, rj) = (clusters[best.1].mean_reward(), clusters[best.2].mean_reward());
        assert_eq!(gone[0], if ri <= rj { best.1 } else { best.2 });
    }
}

#[test]
fn forgetting_many_equals_removing_the_closest_pair_round_by_round() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for _ in 0..10 {
        // 20 traces a cluster: 600 codes, over several buffers of CHUNK, compacted
        // across their boundaries.
        let clusters: Vec<Cluster> = (0..30)
            .map(|i| Cluster {
                centroid: (0..5).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
                traces: (0..20)
                    .map(|k| trace(i * 20 + k, vec![(i * 20 + k) as f32, 1.0], [0.0; 3], rng.random_range(0.0..1.0)))
                    .collect(),
            })
            .collect();
        // Reference: Algorithm 2 literally, recomputing the closest pair every round.
        let mut reference = clusters.clone();
        while reference.len() > 9 {
            let (i, j) = closest_pair(&reference).unwrap();
            let drop = if reference[i].mean_reward() <= reference[j].mean_reward() { i } else { j };
            reference.remove(drop);
        }
        let mut m = StaticMemory::from_clusters(clusters);
        assert_eq!(m.forget(9), 21);
        assert_eq!(m.to_clusters(), reference);
        let (_, cents) = m.stored_centroids();
        let back = StaticMemory::from_parts(m.parts(), m.codes().concat(), 2, cents.to_vec(), 0.1).unwrap();
        assert_eq!(back.to_clusters(), reference, "a checkpoint's codes cut into buffers");
    }
}

#[test]
fn forgetting_with_remembered_distances_equals_forgetting_from_scratch() {
    // A memory consolidating segment after segment (its distance cache warm) ends equal
    // to one rebuilt from the same clusters before every consolidation (cache cold);
    // then a kept centroid is moved onto another one: the stale distance is not reused.
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut warm = StaticMemory::default();
    let mut id = 0;
    for seg in 0..6 {
        let traces: Vec<Trace> = (0..30)
            .map(|k| {
                id += 1;
                let z = (0..6).map(|_| rng.random_range(-1.0f32..1.0)).collect();
                trace(id, z, [seg as f64 * 3.0 + k as f64 * 0.1, 0.0, 0.0], rng.random_range(0.0..1.0))
            })
            .collect();
        let mut cold = StaticMemory::from_clusters(warm.to_clusters());
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(seg), ChaCha8Rng::seed_from_u64(seg));
        let f1 = warm.consolidate(traces.clone(), &cfg(), &mut r1);
        let f2 = cold.consolidate(traces, &cfg(), &mut r2);
        assert_eq!((f1, warm.to_clusters()), (f2, cold.to_clusters()), "segment {seg}");
    }
    assert_eq!(warm.clusters(), cfg().max_clusters);
    // Move cluster 4 onto cluster 1 and add one far cluster: the pair (1, 4) is now the
    // closest, although the cache (kept) remembers their old distance.
    let mut before = warm.to_clusters();
    before[4].centroid = before[1].centroid.clone();
    before.push(Cluster { centroid: vec![50.0; before[0].centroid.len()], traces: vec![] });
    let cache = std::mem::take(&mut warm.distances);
    let mut warm = StaticMemory { distances: cache, ..StaticMemory::from_clusters(before.clone()) };
    assert_eq!(closest_pair(&before), Some((1, 4)));
    assert_eq!(warm.forget(cfg().max_clusters), 1);
    let kept = warm.to_clusters();
    let gone: Vec<usize> = (0..before.len()).filter(|&i| !kept.contains(&before[i])).collect();
    assert!(gone == [1] || gone == [4], "removed {gone:?}, not a member of the closest pair (1, 4)");
}

#[test]
fn replay_frequencies_follow_the_weights() {
    // Chi-square goodness of fit, γ = 1 (no decay): rewards 1, 2, 3, 4.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut d = DynamicMemory {
        traces: (0..4).map(|i| trace(i, vec![0.0], [0.0; 3], (i + 1) as f32)).collect(),
        ..DynamicMemory::default()
    };
    let mut s = StaticMemory::default();
    let n = 20_000;
    let mut counts = [0usize; 4];
    for i in d.replay(n, &MemoryConfig { gamma: 1.0, decay_count: DecayCount::Draw, ..cfg() }, &mut s, &mut rng) {
        counts[i] += 1;
    }
    let chi2: f64 = (0..4)
        .map(|i| {
            let e = n as f64 * (i + 1) as f64 / 10.0;
            (counts[i] as f64 - e).powi(2) / e
        })
        .sum();
    // 3 degrees of freedom: P(χ² > 16.27) = 0.001.
    assert!(chi2 < 16.27, "χ² = {chi2}, counts {counts:?}");
    assert_eq!(d.replays, n as u64);
}

#[test]
fn decay_divides_the_weight_by_gamma_per_replay() {
    let mut t = trace(0, vec![0.0], [0.0; 3], 2.0);
    t.replays = 3;
    assert!((weight(&t, 0.5) - 2.0 * 0.125).abs() < 1e-12);
    // no-decay: γ = 1.
    assert_eq!(weight(&t, 1.0), 2.0);
    // Two equal traces, one replayed twice with γ = 0.5: drawn 4× less often.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut a = trace(0, vec![0.0], [0.0; 3], 1.0);
    a.replays = 2;
    let b = trace(1, vec![0.0], [0.0; 3], 1.0);
    let w = [weight(&a, 0.5), weight(&b, 0.5)];
    let mut ca = 0;
    for _ in 0..50_000 {
        if draw_weighted(&w, &mut rng) == Some(0) {
            ca += 1;
        }
    }
    let ratio = ca as f64 / 50_000.0;
    assert!((ratio - 0.2).abs() < 0.01, "share of the replayed trace {ratio}, expected 0.2");
}

#[test]
fn refresh_draws_distinct_traces_preferring_high_weights() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut m = StaticMemory::default();
    m.consolidate(random_traces(60, &mut rng), &MemoryConfig { no_cluster: true, ..cfg() }, &mut rng);
    let d = m.refresh(&cfg(), &mut rng);
    assert_eq!(d.len(), 5);
    let mut ids: Vec<u64> = d.iter().map(|t| t.id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 5, "refresh draws without replacement");
    // A trace with weight 0 is never drawn while others remain.
    let mut only = StaticMemory::default();
    let ts = vec![trace(0, vec![1.0], [0.0; 3], 0.0), trace(1, vec![1.0], [0.0; 3], 1.0)];
    only.consolidate(ts, &MemoryConfig { no_cluster: true, ..cfg() }, &mut rng);
    let d = only.refresh(&MemoryConfig { dynamic: 1, ..cfg() }, &mut rng);
    assert_eq!(d[0].id, 1);
}

/// Revisit counting: after a refresh and a segment of draws, a trace drawn once and a
/// trace drawn many times both have n + 1, a trace never drawn keeps its n, in M_S and
/// in M_D alike; within the segment the weights do not change. Per-draw counting adds
/// one per draw.
#[test]
fn revisits_count_once_per_segment_and_draws_once_per_draw() {
    let c = MemoryConfig { dynamic: 3, gamma: 0.5, ..cfg() };
    let mut m = StaticMemory::default();
    // Rewards 1, 1, 0: trace 2 is never drawn while the others have weight.
    let ts = vec![
        trace(0, vec![1.0], [0.0; 3], 1.0),
        trace(1, vec![1.0], [50.0, 0.0, 0.0], 1.0),
        trace(2, vec![1.0], [99.0, 0.0, 0.0], 0.0),
    ];
    m.consolidate(ts, &MemoryConfig { no_cluster: true, ..c }, &mut ChaCha8Rng::seed_from_u64(1));
    let n_of = |m: &StaticMemory, id: u64| m.iter().find(|t| t.id == id).unwrap().replays;
    m.heads.iter_mut().for_each(|h| h.replays = 2);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut d = DynamicMemory { traces: m.refresh(&c, &mut rng), ..DynamicMemory::default() };
    let w0: Vec<f64> = d.traces.iter().map(|t| weight(t, c.gamma)).collect();
    let idx = d.replay(200, &c, &mut m, &mut rng);
    assert_eq!(idx.len(), 200);
    let w1: Vec<f64> = d.traces.iter().map(|t| weight(t, c.gamma)).collect();
    assert_eq!(w0, w1, "weights are fixed within a segment");
    assert_eq!(d.drawn.get(&2), None, "weight 0 is never drawn");
    let (n0, n1) = (d.drawn[&0], d.drawn[&1]);
    assert!(n0 > 1 && n1 > 1 && n0 + n1 == 200, "{n0} {n1}");
    // One more segment draws trace 0 exactly once (weights of 1 set to 0 for that).
    d.end_segment(&c, &mut m);
    assert!(d.drawn.is_empty());
    assert_eq!([n_of(&m, 0), n_of(&m, 1), n_of(&m, 2)], [3, 3, 2]);
    for t in &mut d.traces {
        assert_eq!(t.replays, if t.id == 2 { 2 } else { 3 }, "M_D follows M_S");
        if t.id == 1 {
            t.reward = 0.0;
        }
    }
    d.replay(1, &c, &mut m, &mut rng);
    assert_eq!(d.drawn.keys().copied().collect::<Vec<_>>(), [0]);
    d.end_segment(&c, &mut m);
    assert_eq!([n_of(&m, 0), n_of(&m, 1), n_of(&m, 2)], [4, 3, 2], "drawn once or 100 times: +1");
    // Per draw: n grows by the number of draws.
    let dc = MemoryConfig { decay_count: DecayCount::Draw, ..c };
    let before = n_of(&m, 0);
    d.replay(5, &dc, &mut m, &mut rng);
    assert_eq!(n_of(&m, 0), before + 5);
    d.end_segment(&dc, &mut m);
    assert_eq!(n_of(&m, 0), before + 5, "no revisit count on top of the draws");
}

#[test]
fn effective_sample_size_of_equal_and_of_one_dominant_weight() {
    let mut d = DynamicMemory::default();
    assert_eq!(d.effective_sample_size(0.9), 0.0);
    d.traces = (0..4).map(|i| trace(i, vec![0.0], [0.0; 3], 2.0)).collect();
    assert!((d.effective_sample_size(0.9) - 4.0).abs() < 1e-12);
    // Weights 1, 0, 0, 0 (rewards 0 count as weight 0): one effective sample.
    for t in &mut d.traces[1..] {
        t.reward = 0.0;
    }
    assert!((d.effective_sample_size(0.9) - 1.0).abs() < 1e-12);
    // Weights 3, 1: (4)² / 10 = 1.6.
    d.traces = vec![trace(0, vec![0.0], [0.0; 3], 3.0), trace(1, vec![0.0], [0.0; 3], 1.0)];
    assert!((d.effective_sample_size(1.0) - 1.6).abs() < 1e-12);
}

fn traces_of_dim(ids: std::ops::Range<u64>, zdim: usize, rng: &mut ChaCha8Rng) -> Vec<Trace> {
    ids.map(|i| {
        let z = (0..zdim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let mut t = trace(i, z, [i as f64, 2.0, 0.0], rng.random_range(0.0..1.0));
        t.domain = format!("d{}", i % 3);
        t
    })
    .collect()
}

/// `no-cluster` stores its codes and a fixed header per trace, nothing else: its bytes
/// grow by the same amount for every 50 traces, and exceed the codes' 4 · |z| by less
/// than 10 % at |z| = 1 024 (the default protocols' codes are 16 × longer); no centroid
/// is stored, and each cluster's centroid is its trace's code.
#[test]
fn no_cluster_memory_is_its_codes_and_a_fixed_header_per_trace() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let c = MemoryConfig { no_cluster: true, ..cfg() };
    let mut m = StaticMemory::default();
    let mut bytes = vec![m.bytes()];
    for k in 0..3u64 {
        m.consolidate(traces_of_dim(k * 50..(k + 1) * 50, 1024, &mut rng), &c, &mut rng);
        bytes.push(m.bytes());
    }
    assert_eq!(m.traces(), 150);
    assert_eq!(m.code_bytes(), 150 * 1024 * 4);
    assert_eq!(bytes[2] - bytes[1], bytes[3] - bytes[2], "linear in traces: {bytes:?}");
    let overhead = (m.bytes() - m.code_bytes()) as f64 / m.code_bytes() as f64;
    assert!(overhead < 0.10, "overhead {overhead}");
    assert!(m.stored_centroids().1.is_empty());
    for (cl, t) in m.to_clusters().iter().zip(m.iter()) {
        assert_eq!(cl.centroid, code(&t.to_trace(), c.lambda));
    }
}

/// What a checkpoint holds (parts, codes, stored centroids) rebuilds an equal memory,
/// clustered or not; earlier builds' stored singleton centroids can be dropped.
#[test]
fn a_memory_round_trips_through_its_parts() {
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    for no_cluster in [false, true] {
        let c = MemoryConfig { no_cluster, ..cfg() };
        let mut m = StaticMemory::default();
        for k in 0..4u64 {
            m.consolidate(traces_of_dim(k * 20..(k + 1) * 20, 6, &mut rng), &c, &mut rng);
        }
        m.mark_replayed(3);
        let (_, cents) = m.stored_centroids();
        let back = StaticMemory::from_parts(m.parts(), m.codes().concat(), 6, cents.to_vec(), c.lambda).unwrap();
        assert_eq!(back, m, "no_cluster = {no_cluster}");
        assert_eq!(back.to_clusters(), m.to_clusters());
        // Stored singleton centroids (an earlier no-cluster checkpoint) load and can be
        // implied again; the memory is the same.
        let stored = StaticMemory::from_clusters(m.to_clusters());
        let mut implied = stored.clone();
        implied.imply_centroids(c.lambda);
        assert_eq!(implied, stored);
        assert_eq!(implied.stored_centroids().1.is_empty(), no_cluster, "only singletons are implied");
    }
    let mut m = StaticMemory::default();
    m.consolidate(traces_of_dim(0..4, 6, &mut rng), &cfg(), &mut rng);
    let short = StaticMemory::from_parts(m.parts(), vec![0.0; 5], 6, m.stored_centroids().1.to_vec(), 0.1);
    assert!(short.unwrap_err().contains("code values"));
}

/// A later consolidation at another λ, or with clustering, keeps the earlier traces'
/// centroids as they were (implied ones become stored).
#[test]
fn implied_centroids_are_kept_when_the_memory_changes_mode() {
    let mut rng = ChaCha8Rng::seed_from_u64(33);
    let mut m = StaticMemory::default();
    let first = traces_of_dim(0..5, 4, &mut rng);
    m.consolidate(first.clone(), &MemoryConfig { no_cluster: true, lambda: 0.1, ..cfg() }, &mut rng);
    m.consolidate(traces_of_dim(5..8, 4, &mut rng), &MemoryConfig { no_cluster: true, lambda: 0.5, ..cfg() }, &mut rng);
    let cl = m.to_clusters();
    assert_eq!(cl.len(), 8);
    for (k, t) in first.iter().enumerate() {
        assert_eq!(cl[k].centroid, code(t, 0.1));
    }
    assert_eq!(cl[6].centroid, code(&cl[6].traces[0], 0.5));
    m.consolidate(traces_of_dim(8..30, 4, &mut rng), &cfg(), &mut rng);
    assert!(m.clusters() <= cfg().max_clusters);
}

/// Spreads by hand: codes (1,0) and (0,1) (unit norm already) at x = 0 and 10 m with
/// λ = 0.1: the feature half's mean is (½,½), each code is √½ from it; the position
/// half is 0 and 1, each ½ from the mean.
#[test]
fn code_spreads_of_two_traces() {
    let a = trace(0, vec![2.0, 0.0], [0.0; 3], 1.0);
    let b = trace(1, vec![0.0, 3.0], [10.0, 0.0, 0.0], 1.0);
    let (f, p) = code_spreads([(&a.z[..], a.p), (&b.z[..], b.p)], 0.1).unwrap();
    assert!((f - 0.5f64.sqrt()).abs() < 1e-6, "{f}");
    assert!((p - 0.5).abs() < 1e-6, "{p}");
    assert!(code_spreads(std::iter::empty(), 0.1).is_none());
}

#[test]
fn turnover_counts_the_refreshed_traces_that_are_new() {
    let t = |ids: &[u64]| ids.iter().map(|&i| trace(i, vec![0.0], [0.0; 3], 1.0)).collect::<Vec<_>>();
    // Two of four new.
    assert_eq!(turnover(&t(&[1, 2, 3, 4]), &t(&[3, 4, 5, 6])), Some(0.5));
    // The first refresh: all new; the same traces again: none.
    assert_eq!(turnover(&[], &t(&[1, 2])), Some(1.0));
    assert_eq!(turnover(&t(&[1, 2]), &t(&[2, 1])), Some(0.0));
    // A smaller M_D than before: one of three new.
    assert_eq!(turnover(&t(&[1, 2, 3, 4, 5]), &t(&[5, 6, 1])), Some(1.0 / 3.0));
    assert_eq!(turnover(&t(&[1]), &[]), None);
}
