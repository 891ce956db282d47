//! Property tests of the metrics and of exact retrieval.
use lifelong_bench::learner::Descriptors;
use lifelong_bench::metrics::{recall_at_k, weighted_recall};
use lifelong_bench::retrieval::{top_k_inner_product, top_k_pairwise};
use proptest::prelude::*;

/// Rankings of `nq` queries over `nr` references, and positives drawn from the references.
fn ranked_case() -> impl Strategy<Value = (Vec<Vec<u32>>, Vec<Vec<u32>>)> {
    (1usize..12, 1usize..30).prop_flat_map(|(nq, nr)| {
        let ranking = Just((0..nr as u32).collect::<Vec<u32>>()).prop_shuffle();
        let positives = proptest::collection::vec(0..nr as u32, 0..4);
        (proptest::collection::vec(ranking, nq), proptest::collection::vec(positives, nq))
    })
}

fn descriptors(rows: usize, dim: usize) -> impl Strategy<Value = Descriptors> {
    proptest::collection::vec(-1.0f32..1.0, rows * dim).prop_map(move |data| {
        let mut d = Descriptors::from_vec(rows, dim, data).unwrap();
        d.normalize_rows();
        d
    })
}

/// Brute-force reference: sort by (score desc, index asc).
fn brute_force(q: &Descriptors, r: &Descriptors, k: usize) -> Vec<Vec<u32>> {
    (0..q.rows)
        .map(|i| {
            let mut s: Vec<(f32, u32)> = (0..r.rows)
                .map(|j| (q.row(i).iter().zip(r.row(j)).map(|(a, b)| a * b).sum::<f32>(), j as u32))
                .collect();
            s.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            s.into_iter().take(k).map(|(_, j)| j).collect()
        })
        .collect()
}

proptest! {
    #[test]
    fn recall_is_monotone_in_k_and_wr_in_unit_interval((ranked, positives) in ranked_case()) {
        if let Some(r) = recall_at_k(&ranked, &positives, 8) {
            for w in r.windows(2) {
                prop_assert!(w[0] <= w[1], "recall@k must not decrease with k: {r:?}");
            }
            prop_assert!(r.iter().all(|v| (0.0..=1.0).contains(v)));
            let wr = weighted_recall(&r);
            prop_assert!((0.0..=1.0).contains(&wr), "WR {wr}");
        }
    }

    #[test]
    fn a_perfect_retriever_scores_one((ranked, positives) in ranked_case()) {
        // Put each query's positives first: recall@k = 1 for every k, WR = 1.
        let perfect: Vec<Vec<u32>> = ranked.iter().zip(&positives).map(|(r, p)| {
            let mut v: Vec<u32> = r.iter().copied().filter(|i| p.contains(i)).collect();
            v.extend(r.iter().copied().filter(|i| !p.contains(i)));
            v
        }).collect();
        if let Some(r) = recall_at_k(&perfect, &positives, 6) {
            prop_assert!(r.iter().all(|&v| v == 1.0), "{r:?}");
            prop_assert!((weighted_recall(&r) - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn permuting_the_references_does_not_change_recall(
        q in descriptors(7, 5),
        r in descriptors(23, 5),
        perm in Just((0..23u32).collect::<Vec<u32>>()).prop_shuffle(),
        radius in 0.1f32..0.9,
    ) {
        // Positives: references whose cosine with the query exceeds 1 − radius (or the best one).
        let positives: Vec<Vec<u32>> = (0..q.rows).map(|i| {
            let top = brute_force(&q, &r, 1)[i][0];
            (0..r.rows as u32).filter(|&j| {
                let s: f32 = q.row(i).iter().zip(r.row(j as usize)).map(|(a, b)| a * b).sum();
                s > 1.0 - radius || j == top
            }).collect()
        }).collect();
        let before = recall_at_k(&top_k_inner_product(&q, &r, 10).unwrap().rankings(q.rows), &positives, 10);
        // References in permuted order: new index n holds old reference perm[n].
        let permuted = r.select(&perm.iter().map(|&p| p as usize).collect::<Vec<_>>());
        let inverse: Vec<u32> = { let mut inv = vec![0u32; perm.len()]; for (n, &o) in perm.iter().enumerate() { inv[o as usize] = n as u32; } inv };
        let positives_p: Vec<Vec<u32>> = positives.iter().map(|p| p.iter().map(|&o| inverse[o as usize]).collect()).collect();
        let after = recall_at_k(&top_k_inner_product(&q, &permuted, 10).unwrap().rankings(q.rows), &positives_p, 10);
        prop_assert_eq!(before, after);
    }

    #[test]
    fn blocked_top_k_equals_brute_force(q in descriptors(3, 4), r in descriptors(40, 4), k in 1usize..50) {
        let t = top_k_inner_product(&q, &r, k).unwrap();
        prop_assert_eq!(t.rankings(q.rows), brute_force(&q, &r, k));
        let p = top_k_pairwise(&q, &r, k, &|a, b| a.iter().zip(b).map(|(x, y)| x * y).sum()).unwrap();
        prop_assert_eq!(p.rankings(q.rows), brute_force(&q, &r, k));
    }
}

#[test]
fn top_k_across_block_boundaries_with_ties() {
    // 600 queries (3 query blocks) × 9000 references (3 reference blocks), 2-D directions on
    // a coarse grid of angles, so many scores tie exactly: ties must go to the lower index.
    let dirs = |n: usize, step: usize| {
        let data: Vec<f32> = (0..n)
            .flat_map(|i| {
                let a = ((i * step) % 64) as f32 * std::f32::consts::TAU / 64.0;
                [a.cos(), a.sin()]
            })
            .collect();
        Descriptors::from_vec(n, 2, data).unwrap()
    };
    let q = dirs(600, 5);
    let r = dirs(9000, 7);
    let t = top_k_inner_product(&q, &r, 25).unwrap();
    assert_eq!(t.rankings(q.rows), brute_force(&q, &r, 25));
}
