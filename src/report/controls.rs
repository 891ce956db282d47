//! The controls of a comparison judged from a run's CSVs (`tables/controls.md|tex`): what
//! must hold before a ranking of lifelong methods means anything.
//!
//! - **The upper bound is one**: for every other cell k, the per-seed difference
//!   ACC(`joint`) − ACC(k) (test split, paired by seed) with its 95 % Student t interval
//!   ([`claims::verdict`]). The control is *met* when the interval lies above 0 ("above")
//!   or contains it ("within the interval": not shown to be below), *not met* when it lies
//!   below 0; with fewer than 3 shared seeds it is inconclusive.
//! - **Every learned cell learns what it is shown**: for each cell that reports a training
//!   loss (`train.csv`), each seed and each domain j, its test WR right after training on
//!   j, R[j][j], against the training-free `raw` cell's R[j][j] of the same seed. The control
//!   is met when every (seed, domain) pair is at or above raw, else it lists the pairs below.
//!   This is a count over pairs, not an interval: a learned method that falls below the
//!   untrained image on a domain it has just been trained on is a defect to explain.
//! - **The positive control retains** (when the run has an `er` cell): `er` (experience
//!   replay of real frames at BioSLAM's memory bytes) against `finetune` on test
//!   forgetting (finetune − er), on the seen split's trajectory-level forgetting (within a
//!   domain), and on test ACC (er − finetune), and against `joint` on test ACC
//!   (joint − er), each a paired 95 % t interval. Forgetting is *met* when the interval
//!   lies above 0 (er forgets less); *not met* when it contains or lies below 0: then the
//!   protocol has not shown that a bounded memory can retain, and the reason belongs in
//!   the docs. The ACC rows are reported as they are (above, within, below).
use super::claims::{self, Interval, Verdict};
use std::collections::BTreeMap;

/// Per cell key, seed and domain: test WR right after training on that domain, R[j][j].
pub type Diagonal = BTreeMap<String, BTreeMap<i64, BTreeMap<String, f64>>>;

/// One judged control.
#[derive(Debug, Clone, PartialEq)]
pub struct Control {
    pub control: String,
    pub cell: String,
    pub quantity: String,
    pub seeds: Vec<i64>,
    /// What the table shows per seed or per domain, already formatted.
    pub values: String,
    pub diffs: Vec<f64>,
    pub interval: Option<Interval>,
    pub met: Option<bool>,
    pub verdict: String,
}

/// The upper-bound control of `bound` (the `joint` cell) against every other cell of
/// `cells` (keys in protocol order) that has `acc` values; see the module documentation.
pub fn upper_bound(cells: &[String], acc: &BTreeMap<String, BTreeMap<i64, f64>>, bound: &str) -> Vec<Control> {
    let Some(b) = acc.get(bound) else { return Vec::new() };
    let verdicts =
        [("met: above", Some(true)), ("met: within the interval", Some(true)), ("not met: below", Some(false))];
    let control = format!("{bound} is an upper bound");
    cells
        .iter()
        .filter(|k| *k != bound)
        .filter_map(|k| paired(&control, k, format!("ACC (test), {bound} − {k}"), b, acc.get(k)?, verdicts))
        .collect()
}

/// A paired difference a − b over the seeds both have, as a [`Control`] with `verdicts`
/// (above 0, interval spanning 0, below 0) and `met` for each.
#[allow(clippy::too_many_arguments)]
fn paired(
    control: &str,
    cell: &str,
    quantity: String,
    a: &BTreeMap<i64, f64>,
    b: &BTreeMap<i64, f64>,
    verdicts: [(&str, Option<bool>); 3],
) -> Option<Control> {
    let pairs: Vec<(i64, f64, f64)> = a.iter().filter_map(|(s, &x)| Some((*s, x, *b.get(s)?))).collect();
    if pairs.is_empty() {
        return None;
    }
    let diffs: Vec<f64> = pairs.iter().map(|p| p.1 - p.2).collect();
    let (interval, v) = claims::verdict(&diffs);
    let n = pairs.len();
    let (verdict, met) = match v {
        _ if n < 3 => (format!("inconclusive ({n} seed{})", if n == 1 { "" } else { "s" }), None),
        Verdict::Holds => (verdicts[0].0.to_string(), verdicts[0].1),
        Verdict::Inconclusive => (verdicts[1].0.to_string(), verdicts[1].1),
        Verdict::DoesNotHold => (verdicts[2].0.to_string(), verdicts[2].1),
    };
    Some(Control {
        control: control.into(),
        cell: cell.into(),
        quantity,
        seeds: pairs.iter().map(|p| p.0).collect(),
        values: format!(
            "{} vs {}",
            claims::fmt_values(&pairs.iter().map(|p| p.1).collect::<Vec<_>>()),
            claims::fmt_values(&pairs.iter().map(|p| p.2).collect::<Vec<_>>())
        ),
        diffs,
        interval,
        met,
        verdict,
    })
}

/// Per cell key and seed, one metric's value (of one split).
pub type PerSeed = BTreeMap<String, BTreeMap<i64, f64>>;

/// The positive control (see the module documentation): `er` against `finetune` and
/// `joint`. `test` holds test-split metrics by name, `seen` seen-split ones.
pub fn positive(
    er: &str,
    finetune: Option<&str>,
    joint: Option<&str>,
    test: &BTreeMap<&str, PerSeed>,
    seen: &BTreeMap<&str, PerSeed>,
) -> Vec<Control> {
    let get = |m: &BTreeMap<&str, PerSeed>, metric: &str, k: &str| m.get(metric).and_then(|c| c.get(k)).cloned();
    let mut out = Vec::new();
    let retains = [
        ("met: forgets less", Some(true)),
        ("not met: within the interval", Some(false)),
        ("not met: forgets more", Some(false)),
    ];
    let level = [("above", None), ("within the interval", None), ("below", None)];
    if let Some(f) = finetune {
        let control = format!("{er} retains (positive control)");
        for (map, metric, split) in [(test, "forgetting", "test"), (seen, "trajectory_forgetting", "seen")] {
            if let (Some(a), Some(b)) = (get(map, metric, f), get(map, metric, er)) {
                out.extend(paired(&control, er, format!("{metric} ({split}), {f} − {er}"), &a, &b, retains));
            }
        }
        if let (Some(a), Some(b)) = (get(test, "acc", er), get(test, "acc", f)) {
            out.extend(paired(&control, er, format!("ACC (test), {er} − {f}"), &a, &b, level));
        }
    }
    if let Some(j) = joint {
        if let (Some(a), Some(b)) = (get(test, "acc", j), get(test, "acc", er)) {
            let control = format!("{er} against the upper bound");
            out.extend(paired(&control, er, format!("ACC (test), {j} − {er}"), &a, &b, level));
        }
    }
    out
}

/// The learning control of every cell of `learned` against `floor` (the `raw` cell), over
/// `domains` in streaming order; see the module documentation.
pub fn learns(learned: &[String], diag: &Diagonal, floor: &str, domains: &[String]) -> Vec<Control> {
    let Some(f) = diag.get(floor) else { return Vec::new() };
    let mut out = Vec::new();
    for k in learned.iter().filter(|k| *k != floor) {
        let Some(c) = diag.get(k) else { continue };
        // (seed, domain, cell's WR, floor's WR) for every pair both cells have.
        let mut pairs: Vec<(i64, &str, f64, f64)> = Vec::new();
        for (s, per) in c {
            for d in domains {
                if let (Some(&x), Some(&y)) = (per.get(d), f.get(s).and_then(|p| p.get(d))) {
                    pairs.push((*s, d, x, y));
                }
            }
        }
        if pairs.is_empty() {
            continue;
        }
        let mean = |d: &str, pick: fn(&(i64, &str, f64, f64)) -> f64| {
            let v: Vec<f64> = pairs.iter().filter(|p| p.1 == d).map(pick).collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64
        };
        let values = domains
            .iter()
            .filter(|d| pairs.iter().any(|p| p.1 == d.as_str()))
            .map(|d| format!("{d} {:.3} vs {:.3}", mean(d, |p| p.2), mean(d, |p| p.3)))
            .collect::<Vec<_>>()
            .join("; ");
        let below: Vec<&(i64, &str, f64, f64)> = pairs.iter().filter(|p| p.2 < p.3).collect();
        let n = pairs.len();
        let verdict = if below.is_empty() {
            format!("met: {n} of {n} pairs at or above {floor}")
        } else {
            let list = below
                .iter()
                .map(|p| {
                    let (x, y) = apart(p.2, p.3);
                    format!("{}, seed {}: {x} vs {y}", p.1, p.0)
                })
                .collect::<Vec<_>>()
                .join("; ");
            format!("not met: {} of {n} pairs at or above {floor} (below: {list})", n - below.len())
        };
        let mut seeds: Vec<i64> = pairs.iter().map(|p| p.0).collect();
        seeds.dedup();
        out.push(Control {
            control: "learns what it is shown".into(),
            cell: k.clone(),
            quantity: format!("WR right after each domain (test), {k} vs {floor}"),
            seeds,
            values,
            diffs: pairs.iter().map(|p| p.2 - p.3).collect(),
            interval: None,
            met: Some(below.is_empty()),
            verdict,
        });
    }
    out
}

/// `a` and `b` with 3 decimals, or with as many more (up to 6) as it takes to show that they
/// differ: a pair below the floor never reads "0.141 vs 0.141".
fn apart(a: f64, b: f64) -> (String, String) {
    let mut d = 3;
    while d < 6 && a != b && format!("{a:.d$}") == format!("{b:.d$}") {
        d += 1;
    }
    (format!("{a:.d$}"), format!("{b:.d$}"))
}

/// `x` with 3 decimals, or with as many more (up to 6) as it takes not to read 0 (nor
/// "-0.000") when it is not.
fn nonzero(x: f64) -> String {
    let mut d = 3;
    while d < 6 && x != 0.0 && format!("{:.d$}", x.abs()).trim_start_matches(['0', '.']).is_empty() {
        d += 1;
    }
    format!("{x:.d$}")
}

/// Rows of the controls table: control, cell, quantity, seeds, values, mean difference,
/// 95 % t interval (upper bound) or the smallest difference (learning), verdict.
pub fn table_rows(controls: &[Control]) -> (Vec<String>, Vec<Vec<String>>) {
    let header =
        ["control", "cell", "quantity", "seeds", "values", "mean difference", "interval or minimum", "verdict"];
    let rows = controls
        .iter()
        .map(|c| {
            let mean = c.diffs.iter().sum::<f64>() / c.diffs.len().max(1) as f64;
            let spread = match c.interval {
                Some(i) if i.lo.is_finite() => format!("95 % t [{:.3}, {:.3}]", i.lo, i.hi),
                Some(_) => "– (one seed)".into(),
                None => format!("min {}", nonzero(c.diffs.iter().copied().fold(f64::INFINITY, f64::min))),
            };
            vec![
                c.control.clone(),
                c.cell.clone(),
                c.quantity.clone(),
                c.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", "),
                c.values.clone(),
                format!("{mean:.3}"),
                spread,
                c.verdict.clone(),
            ]
        })
        .collect();
    (header.iter().map(|s| s.to_string()).collect(), rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acc(cells: &[(&str, &[f64])]) -> BTreeMap<String, BTreeMap<i64, f64>> {
        cells
            .iter()
            .map(|(k, v)| (k.to_string(), v.iter().enumerate().map(|(s, &x)| (s as i64, x)).collect()))
            .collect()
    }

    fn keys(k: &[&str]) -> Vec<String> {
        k.iter().map(|s| s.to_string()).collect()
    }

    /// The positive control on hand-built metrics: er forgets 0.10 where finetune forgets
    /// 0.30 on test (met), ties it within the noise inside a domain (not met: within),
    /// gains 0.05 ACC (above), and stays below joint.
    #[test]
    fn positive_control_by_hand() {
        let mut test: BTreeMap<&str, PerSeed> = BTreeMap::new();
        test.insert("forgetting", acc(&[("finetune", &[0.30, 0.31, 0.29]), ("er", &[0.10, 0.12, 0.11])]));
        test.insert(
            "acc",
            acc(&[("finetune", &[0.50, 0.52, 0.51]), ("er", &[0.55, 0.57, 0.56]), ("joint", &[0.9; 3])]),
        );
        let mut seen: BTreeMap<&str, PerSeed> = BTreeMap::new();
        seen.insert("trajectory_forgetting", acc(&[("finetune", &[0.1, 0.2, 0.0]), ("er", &[0.1, 0.0, 0.15])]));
        let c = positive("er", Some("finetune"), Some("joint"), &test, &seen);
        assert_eq!(c.len(), 4);
        assert_eq!(c[0].quantity, "forgetting (test), finetune − er");
        assert_eq!((c[0].met, c[0].verdict.as_str()), (Some(true), "met: forgets less"));
        assert!((c[0].diffs[0] - 0.20).abs() < 1e-12);
        assert_eq!((c[1].met, c[1].verdict.as_str()), (Some(false), "not met: within the interval"));
        assert_eq!(c[2].verdict, "above");
        assert_eq!(c[3].quantity, "ACC (test), joint − er");
        assert_eq!(c[3].verdict, "above");
        // Without finetune, only the upper-bound row.
        assert_eq!(positive("er", None, Some("joint"), &test, &seen).len(), 1);
    }

    /// joint 0.9 / 0.8 / 0.85 against a cell clearly below (met: above), one that ties
    /// within noise (differences 0.1, −0.1, 0: met, within), one clearly above (not met),
    /// and one with two seeds (inconclusive).
    #[test]
    fn upper_bound_on_hand_built_acc() {
        let a = acc(&[
            ("joint", &[0.90, 0.80, 0.85]),
            ("finetune", &[0.60, 0.50, 0.55]),
            ("ewc", &[0.80, 0.90, 0.85]),
            ("netvlad", &[0.95, 0.86, 0.92]),
            ("gr", &[0.1, 0.1]),
        ]);
        let c = upper_bound(&keys(&["finetune", "joint", "ewc", "netvlad", "gr", "absent"]), &a, "joint");
        let v: Vec<(&str, &str, Option<bool>)> =
            c.iter().map(|c| (c.cell.as_str(), c.verdict.as_str(), c.met)).collect();
        assert_eq!(
            v,
            [
                ("finetune", "met: above", Some(true)),
                ("ewc", "met: within the interval", Some(true)),
                ("netvlad", "not met: below", Some(false)),
                ("gr", "inconclusive (2 seeds)", None),
            ]
        );
        // Differences 0.3 each: mean 0.3, a point interval.
        assert!(c[0].diffs.iter().all(|d| (d - 0.3).abs() < 1e-12), "{:?}", c[0].diffs);
        // netvlad: −0.05, −0.06, −0.07: mean −0.06, s = 0.01, half 4.303 · 0.01 / √3 = 0.02484.
        let i = c[2].interval.unwrap();
        assert!((i.mean + 0.06).abs() < 1e-12 && (i.hi - i.mean - 0.024844).abs() < 1e-5, "{i:?}");
        let (_, rows) = table_rows(&c);
        assert_eq!(rows[0][4], "0.900, 0.800, 0.850 vs 0.600, 0.500, 0.550");
        assert_eq!(rows[2][5], "-0.060");
        assert_eq!(rows[2][6], format!("95 % t [{:.3}, {:.3}]", i.lo, i.hi));
    }

    fn diag(cells: &[(&str, &[[f64; 2]])]) -> Diagonal {
        cells
            .iter()
            .map(|(k, seeds)| {
                let per = seeds
                    .iter()
                    .enumerate()
                    .map(|(s, v)| (s as i64, BTreeMap::from([("a".to_string(), v[0]), ("b".to_string(), v[1])])))
                    .collect();
                (k.to_string(), per)
            })
            .collect()
    }

    /// raw 0.5 / 0.4 on domains a / b for both seeds; one cell above on all 4 pairs, one
    /// below on b of seed 1 only, an equal cell (at raw counts as met), and a training-free
    /// cell not in the learned list (left out).
    #[test]
    fn learning_control_counts_pairs_against_raw() {
        let d = diag(&[
            ("raw", &[[0.5, 0.4], [0.5, 0.4]]),
            ("finetune", &[[0.9, 0.7], [0.8, 0.6]]),
            ("gr", &[[0.9, 0.7], [0.8, 0.3]]),
            ("si", &[[0.5, 0.4], [0.5, 0.4]]),
            ("row-fft", &[[0.1, 0.1], [0.1, 0.1]]),
        ]);
        let domains = keys(&["a", "b"]);
        let c = learns(&keys(&["finetune", "gr", "si"]), &d, "raw", &domains);
        assert_eq!(c.len(), 3);
        assert_eq!(c[0].verdict, "met: 4 of 4 pairs at or above raw");
        assert_eq!(c[0].values, "a 0.850 vs 0.500; b 0.650 vs 0.400");
        assert_eq!(c[1].met, Some(false));
        assert_eq!(c[1].verdict, "not met: 3 of 4 pairs at or above raw (below: b, seed 1: 0.300 vs 0.400)");
        assert_eq!(c[2].met, Some(true));
        assert_eq!(c[0].seeds, [0, 1]);
        let (_, rows) = table_rows(&c);
        // finetune's differences 0.4, 0.3, 0.3, 0.2: mean 0.3, minimum 0.2.
        assert_eq!(rows[0][5], "0.300");
        assert_eq!(rows[0][6], "min 0.200");
        // A pair below the floor by less than the third decimal shows the digits that
        // tell them apart; so does a minimum that rounds to zero.
        let close = diag(&[("raw", &[[0.14102, 0.4]]), ("er", &[[0.14098, 0.5]])]);
        let c = learns(&keys(&["er"]), &close, "raw", &domains);
        assert_eq!(c[0].verdict, "not met: 1 of 2 pairs at or above raw (below: a, seed 0: 0.14098 vs 0.14102)");
        assert_eq!(table_rows(&c).1[0][6], "min -0.00004");
        assert_eq!(apart(0.25, 0.25), ("0.250".to_string(), "0.250".to_string()));
        assert_eq!(nonzero(0.0), "0.000");
        assert_eq!(nonzero(-0.2), "-0.200");
        // No floor cell in the run: no learning control.
        assert!(learns(&keys(&["finetune"]), &d, "absent", &domains).is_empty());
    }
}
