//! The paper's claims judged from a run's CSVs (`tables/claims.md|tex`).
//!
//! Each claim compares the reference method (the `bioslam` label's default variant) with
//! another cell, seed by seed: the per-seed difference d_s, oriented so that d > 0 is
//! what the claim says, is computed over the seeds both cells share (paired by seed), and
//! its mean gets a 95 % Student t interval, mean ± t₀.₉₇₅(n − 1) · s / √n (s the sample
//! standard deviation of the differences). The verdict:
//! - **holds**: the interval lies above 0;
//! - **does not hold**: the interval lies below 0;
//! - **inconclusive**: the interval contains 0, or fewer than 3 shared seeds.
//!
//! The claims (paper §VII): BioSLAM forgets less than `finetune`, `si` and `gr` (test
//! forgetting); it reaches the best final WR (test ACC against the best other method by
//! mean ACC, the controls `joint` and `er` left out: they keep real frames, and the paper
//! has no such method); each
//! ablation (`no-*` variants of the reference) lowers the final WR (test ACC); the replay
//! lowers forgetting (test forgetting of `no-replay`, the memory without its replay,
//! against the reference's); and the
//! dynamic memory's shares follow the reward ratios (per seed, the Pearson correlation
//! over trajectories between M_D's share and the normalized reward ratio after the last
//! consolidation; the claim holds when the correlations' interval lies above 0). A
//! correlation's interval is a Fisher-z interval: the t interval of the mean of
//! z_s = atanh(r_s), mapped back through tanh, so it stays within [−1, 1].
//!
//! **Seeds to settle** ([`seeds_to_settle`]): the smallest number of seeds n at which an
//! interval of the observed mean difference m with the observed spread s would exclude 0,
//! i.e. t₀.₉₇₅(n − 1) · s / √n < |m| (on the z scale for a correlation): how many seeds
//! the claim needs if the seeds seen so far are typical. "—" when |m| is below 0.001
//! (no difference to settle) and "> 10 000" past that.
use crate::metrics::mean_std;
use crate::rundir::Csv;
use std::collections::BTreeMap;

/// A claim's verdict (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Holds,
    DoesNotHold,
    Inconclusive,
}

impl Verdict {
    pub fn as_str(&self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::DoesNotHold => "does not hold",
            Verdict::Inconclusive => "inconclusive",
        }
    }
}

/// Mean of per-seed values with its 95 % t interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
}

/// Two-sided 95 % quantile t₀.₉₇₅ of Student's t with `df` degrees of freedom (table to 30,
/// then the Cornish–Fisher expansion z + (z³ + z) / (4 df) + (5z⁵ + 16z³ + 3z) / (96 df²),
/// within 0.001 beyond 30).
pub fn t_975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => T[df - 1],
        _ => {
            let z = 1.959_964f64;
            let d = df as f64;
            z + (z.powi(3) + z) / (4.0 * d) + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * d * d)
        }
    }
}

/// The 95 % t interval of the mean of `v` (None when empty; a single value has an
/// unbounded interval).
pub fn t_interval(v: &[f64]) -> Option<Interval> {
    if v.is_empty() {
        return None;
    }
    let (mean, sd) = mean_std(v);
    let half = match sd {
        Some(s) => t_975(v.len() - 1) * s / (v.len() as f64).sqrt(),
        None => f64::INFINITY,
    };
    Some(Interval { mean, lo: mean - half, hi: mean + half, n: v.len() })
}

/// Seeds beyond which no claim's settling is reported ([`seeds_to_settle`]).
pub const SETTLE_CAP: usize = 10_000;

/// The smallest n ≥ 2 with t₀.₉₇₅(n − 1) · s / √n < |m| for the mean m and sample std s of
/// `v` (see the module documentation): `Some(n)`, `None` when |m| < 0.001 or there are
/// fewer than 2 values, `Some(SETTLE_CAP + 1)` when even [`SETTLE_CAP`] seeds would not.
pub fn seeds_to_settle(v: &[f64]) -> Option<usize> {
    if v.len() < 2 {
        return None;
    }
    let (m, sd) = mean_std(v);
    let s = sd.unwrap_or(0.0);
    if m.abs() < 1e-3 {
        return None;
    }
    if s == 0.0 {
        return Some(2);
    }
    // The half-width falls monotonically with n: bisect for the first n that settles.
    let settles = |n: usize| t_975(n - 1) * s / (n as f64).sqrt() < m.abs();
    if !settles(SETTLE_CAP) {
        return Some(SETTLE_CAP + 1);
    }
    let (mut lo, mut hi) = (2usize, SETTLE_CAP);
    while lo < hi {
        let mid = (lo + hi) / 2;
        if settles(mid) {
            hi = mid
        } else {
            lo = mid + 1
        }
    }
    Some(lo)
}

/// Fisher's z of a correlation, atanh(r), with r clamped to ±(1 − 1e-9) so that a perfect
/// correlation stays finite.
pub fn fisher_z(r: f64) -> f64 {
    r.clamp(-1.0 + 1e-9, 1.0 - 1e-9).atanh()
}

/// The verdict on per-seed correlations: the t interval of their Fisher z, mapped back
/// through tanh (the mean too), so the interval lies within [−1, 1].
pub fn correlation_verdict(r: &[f64]) -> (Option<Interval>, Verdict) {
    let z: Vec<f64> = r.iter().map(|&x| fisher_z(x)).collect();
    let (iv, v) = verdict(&z);
    (iv.map(|i| Interval { mean: i.mean.tanh(), lo: i.lo.tanh(), hi: i.hi.tanh(), n: i.n }), v)
}

/// The verdict on per-seed differences oriented so that > 0 is the claim.
pub fn verdict(diffs: &[f64]) -> (Option<Interval>, Verdict) {
    let iv = t_interval(diffs);
    let v = match iv {
        Some(i) if i.n >= 3 && i.lo > 0.0 => Verdict::Holds,
        Some(i) if i.n >= 3 && i.hi < 0.0 => Verdict::DoesNotHold,
        _ => Verdict::Inconclusive,
    };
    (iv, v)
}

/// One judged claim.
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    pub claim: String,
    /// What is compared and how the difference is oriented.
    pub quantity: String,
    pub seeds: Vec<i64>,
    /// Per-seed values of each side with the cell it belongs to: two named sides for a
    /// paired comparison (the table names them, since the quantity's orientation may put
    /// the second side first), one side with an empty name for a one-sided quantity.
    pub values: Vec<(String, Vec<f64>)>,
    pub diffs: Vec<f64>,
    pub interval: Option<Interval>,
    pub verdict: Verdict,
    /// [`seeds_to_settle`] of the differences (of their Fisher z for a correlation).
    pub settle: Option<usize>,
}

/// Per cell key (`label` or `label/variant`) and seed: metric → value, of one split.
pub type Metrics = BTreeMap<String, BTreeMap<i64, BTreeMap<String, f64>>>;

/// Reads `continual_metrics.csv` rows of `split` into [`Metrics`].
pub(crate) fn metrics_of(t: &Csv, split: &str, key_of: impl Fn(&str, &str) -> String) -> Metrics {
    let mut out = Metrics::new();
    let (Some(cs), Some(cm), Some(cv)) = (t.col("split"), t.col("metric"), t.col("value")) else { return out };
    for r in t.rows.iter().filter(|r| r[cs] == split) {
        if let (Ok(seed), Ok(v)) = (r[2].parse::<i64>(), r[cv].parse::<f64>()) {
            out.entry(key_of(&r[0], &r[1])).or_default().entry(seed).or_default().insert(r[cm].clone(), v);
        }
    }
    out
}

/// Per seed, the Pearson correlation over trajectories between M_D's share and the
/// reward ratio in the last `consolidated` rows of `memory.csv` for cell `key`.
pub(crate) fn share_reward_correlations(
    t: &Csv,
    key: &str,
    key_of: impl Fn(&str, &str) -> String,
) -> BTreeMap<i64, f64> {
    let mut out = BTreeMap::new();
    let cols = (t.col("epoch"), t.col("stage"), t.col("quantity"), t.col("group_kind"), t.col("group"), t.col("value"));
    let (Some(ce), Some(cs), Some(cq), Some(ck), Some(cg), Some(cv)) = cols else { return out };
    // seed → epoch → group → (share, ratio)
    type Pairs = BTreeMap<String, (Option<f64>, Option<f64>)>;
    let mut per: BTreeMap<i64, BTreeMap<i64, Pairs>> = BTreeMap::new();
    for r in t.rows.iter().filter(|r| key_of(&r[0], &r[1]) == key && r[cs] == "consolidated" && r[ck] == "trajectory") {
        let (Ok(seed), Ok(epoch), Ok(v)) = (r[2].parse::<i64>(), r[ce].parse::<i64>(), r[cv].parse::<f64>()) else {
            continue;
        };
        let e = per.entry(seed).or_default().entry(epoch).or_default().entry(r[cg].clone()).or_default();
        match r[cq].as_str() {
            "share" => e.0 = Some(v),
            "reward_ratio" => e.1 = Some(v),
            _ => {}
        }
    }
    for (seed, epochs) in per {
        let Some((_, groups)) = epochs.into_iter().next_back() else { continue };
        let pairs: Vec<(f64, f64)> = groups.values().filter_map(|&(s, r)| Some((s?, r?))).collect();
        if let Some(c) = pearson(&pairs) {
            out.insert(seed, c);
        }
    }
    out
}

/// Pearson correlation of the pairs (None with fewer than 3 pairs or a constant side).
pub fn pearson(pairs: &[(f64, f64)]) -> Option<f64> {
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let (mx, my) = (pairs.iter().map(|p| p.0).sum::<f64>() / n, pairs.iter().map(|p| p.1).sum::<f64>() / n);
    let sxy: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pairs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = pairs.iter().map(|p| (p.1 - my).powi(2)).sum();
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// A paired comparison of `metric` between cells `a` and `b`; `lower_is_better` orients the
/// difference (b − a for forgetting, a − b for ACC). None when a cell is missing.
fn paired(m: &Metrics, claim: String, metric: &str, a: &str, b: &str, lower_is_better: bool) -> Option<Claim> {
    let (ma, mb) = (m.get(a)?, m.get(b)?);
    let seeds: Vec<i64> = ma.keys().filter(|s| mb.contains_key(s)).copied().collect();
    let val = |c: &BTreeMap<i64, BTreeMap<String, f64>>, s: i64| c[&s].get(metric).copied();
    let pairs: Vec<(i64, f64, f64)> = seeds.iter().filter_map(|&s| Some((s, val(ma, s)?, val(mb, s)?))).collect();
    if pairs.is_empty() {
        return None;
    }
    let diffs: Vec<f64> = pairs.iter().map(|&(_, x, y)| if lower_is_better { y - x } else { x - y }).collect();
    let (interval, verdict) = verdict(&diffs);
    let settle = seeds_to_settle(&diffs);
    let sign = if lower_is_better { format!("{b} − {a}") } else { format!("{a} − {b}") };
    Some(Claim {
        claim,
        quantity: format!("{metric} (test), {sign}"),
        seeds: pairs.iter().map(|p| p.0).collect(),
        values: vec![
            (a.to_string(), pairs.iter().map(|p| p.1).collect()),
            (b.to_string(), pairs.iter().map(|p| p.2).collect()),
        ],
        diffs,
        interval,
        verdict,
        settle,
    })
}

/// The controls that keep real frames (`joint` all of them, `er` a bounded buffer): not
/// methods of the paper, so never its "best other method".
const REAL_FRAME_CONTROLS: &[&str] = &["joint", "er"];

/// The cells of a run as (key, kind) in protocol order: what [`judge`] picks cells from.
pub type Cells<'a> = &'a [(String, String)];

/// Judges the paper's claims for the reference key `reference` (see the module
/// documentation). `correlations`: per seed, the share–reward correlation of the
/// reference. Claims whose cells the run lacks are left out.
pub fn judge(cells: Cells, m: &Metrics, reference: &str, correlations: &BTreeMap<i64, f64>) -> Vec<Claim> {
    let mut out = Vec::new();
    let defaults: Vec<&(String, String)> = cells.iter().filter(|(k, _)| !k.contains('/') && k != reference).collect();
    for kind in ["finetune", "si", "gr"] {
        for (k, _) in defaults.iter().filter(|(_, kd)| kd == kind) {
            let claim = format!("{reference} forgets less than {k}");
            out.extend(paired(m, claim, "forgetting", reference, k, true));
        }
    }
    let mean_acc = |k: &str| -> Option<f64> {
        let v: Vec<f64> = m.get(k)?.values().filter_map(|x| x.get("acc").copied()).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let best = defaults
        .iter()
        .filter(|(_, kind)| !REAL_FRAME_CONTROLS.contains(&kind.as_str()))
        .filter_map(|(k, _)| Some((k, mean_acc(k)?)))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((k, _)) = best {
        let claim = format!("{reference} reaches the best final WR (best other: {k})");
        out.extend(paired(m, claim, "acc", reference, k, false));
    }
    let no_replay = format!("{reference}/no-replay");
    if cells.iter().any(|(k, _)| *k == no_replay) {
        out.extend(paired(m, "the replay lowers forgetting".into(), "forgetting", reference, &no_replay, true));
    }
    let prefix = format!("{reference}/no-");
    for (k, _) in cells.iter().filter(|(k, _)| k.starts_with(&prefix)) {
        let claim = format!("the ablation {k} lowers the final WR");
        out.extend(paired(m, claim, "acc", reference, k, false));
    }
    if !correlations.is_empty() {
        let diffs: Vec<f64> = correlations.values().copied().collect();
        let (interval, verdict) = correlation_verdict(&diffs);
        let z: Vec<f64> = diffs.iter().map(|&r| fisher_z(r)).collect();
        out.push(Claim {
            claim: format!("{reference}'s dynamic-memory shares follow the reward ratios"),
            quantity:
                "Pearson r over trajectories, share vs reward ratio, after the last consolidation (Fisher-z interval)"
                    .into(),
            seeds: correlations.keys().copied().collect(),
            values: vec![(String::new(), diffs.clone())],
            diffs,
            interval,
            verdict,
            settle: seeds_to_settle(&z),
        });
    }
    out
}

/// Per-seed values as the claims and controls tables print them: `0.123, 0.456`.
pub(crate) fn fmt_values(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", ")
}

/// A [`seeds_to_settle`] value as the tables print it.
pub(crate) fn fmt_settle(n: Option<usize>) -> String {
    match n {
        None => "—".into(),
        Some(n) if n > SETTLE_CAP => format!("> {SETTLE_CAP}"),
        Some(n) => n.to_string(),
    }
}

/// Rows of the claims table: claim, quantity, seeds, per-seed values, per-seed difference,
/// mean difference, 95 % t interval, verdict, seeds to settle.
pub fn table_rows(claims: &[Claim]) -> (Vec<String>, Vec<Vec<String>>) {
    let header = [
        "claim",
        "quantity",
        "seeds",
        "per-seed values",
        "per-seed difference",
        "mean",
        "95 % t interval",
        "verdict",
        "seeds to settle",
    ];
    let rows = claims
        .iter()
        .map(|c| {
            let values = c
                .values
                .iter()
                .map(|(cell, v)| if cell.is_empty() { fmt_values(v) } else { format!("{cell} {}", fmt_values(v)) })
                .collect::<Vec<_>>()
                .join(" vs ");
            let (mean, iv) = match c.interval {
                Some(i) if i.lo.is_finite() => (format!("{:.3}", i.mean), format!("[{:.3}, {:.3}]", i.lo, i.hi)),
                Some(i) => (format!("{:.3}", i.mean), "– (one seed)".into()),
                None => ("–".into(), "–".into()),
            };
            let verdict = match (c.verdict, c.seeds.len()) {
                (Verdict::Inconclusive, n) if n < 3 => {
                    format!("inconclusive ({n} seed{})", if n == 1 { "" } else { "s" })
                }
                (v, _) => v.as_str().to_string(),
            };
            vec![
                c.claim.clone(),
                c.quantity.clone(),
                c.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", "),
                values,
                fmt_values(&c.diffs),
                mean,
                iv,
                verdict,
                fmt_settle(c.settle),
            ]
        })
        .collect();
    (header.iter().map(|s| s.to_string()).collect(), rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(keys: &[(&str, &str)]) -> Vec<(String, String)> {
        keys.iter().map(|(k, kind)| (k.to_string(), kind.to_string())).collect()
    }

    fn with(m: &mut Metrics, key: &str, metric: &str, per_seed: &[f64]) {
        for (s, &v) in per_seed.iter().enumerate() {
            m.entry(key.into()).or_default().entry(s as i64).or_default().insert(metric.into(), v);
        }
    }

    /// t quantiles against the table's values and the normal limit.
    #[test]
    fn t_quantiles() {
        assert_eq!(t_975(2), 4.303);
        assert!((t_975(1000) - 1.962).abs() < 0.001);
        assert!((t_975(31) - 2.0395).abs() < 0.001);
    }

    /// Intervals by hand: differences 0.1, 0.2, 0.3 have mean 0.2, s = 0.1, half-width
    /// 4.303 · 0.1 / √3 = 0.2484: [−0.048, 0.448], spanning zero.
    #[test]
    fn interval_of_three_differences_by_hand() {
        let i = t_interval(&[0.1, 0.2, 0.3]).unwrap();
        assert!((i.mean - 0.2).abs() < 1e-12);
        assert!((i.hi - i.mean - 0.24844).abs() < 1e-4, "{i:?}");
        assert_eq!(verdict(&[0.1, 0.2, 0.3]).1, Verdict::Inconclusive);
    }

    #[test]
    fn verdicts_on_clear_spanning_and_short_evidence() {
        assert_eq!(verdict(&[0.30, 0.31, 0.29]).1, Verdict::Holds);
        assert_eq!(verdict(&[-0.30, -0.31, -0.29]).1, Verdict::DoesNotHold);
        assert_eq!(verdict(&[0.3, -0.3, 0.1]).1, Verdict::Inconclusive);
        // One or two seeds: inconclusive however large the difference.
        assert_eq!(verdict(&[0.9]).1, Verdict::Inconclusive);
        assert_eq!(verdict(&[0.9, 0.91]).1, Verdict::Inconclusive);
        // Equal differences (s = 0): a point interval.
        assert_eq!(verdict(&[0.1, 0.1, 0.1]).1, Verdict::Holds);
    }

    /// A hand-built run: bioslam forgets 0.1 where finetune forgets 0.4 (holds), SI is
    /// tied within noise (inconclusive), GR forgets less (does not hold); best other by
    /// mean ACC is ewc (joint and er left out although higher); one ablation below, one
    /// above.
    #[test]
    fn judge_builds_each_claim_from_hand_built_metrics() {
        let c = cells(&[
            ("bioslam", "bioslam"),
            ("finetune", "finetune"),
            ("si", "si"),
            ("gr", "gr"),
            ("ewc", "ewc"),
            ("joint", "joint"),
            ("er", "er"),
            ("bioslam/no-rex", "bioslam"),
            ("bioslam/no-rin", "bioslam"),
            ("bioslam/no-replay", "bioslam"),
            ("bioslam/other", "bioslam"),
        ]);
        let mut m = Metrics::new();
        with(&mut m, "bioslam", "forgetting", &[0.10, 0.12, 0.11]);
        with(&mut m, "finetune", "forgetting", &[0.40, 0.41, 0.42]);
        with(&mut m, "si", "forgetting", &[0.05, 0.20, 0.10]);
        with(&mut m, "gr", "forgetting", &[0.01, 0.02, 0.03]);
        with(&mut m, "bioslam", "acc", &[0.60, 0.62, 0.61]);
        with(&mut m, "finetune", "acc", &[0.50, 0.50, 0.50]);
        with(&mut m, "ewc", "acc", &[0.55, 0.56, 0.57]);
        with(&mut m, "joint", "acc", &[0.90, 0.90, 0.90]);
        with(&mut m, "er", "acc", &[0.80, 0.80, 0.80]);
        with(&mut m, "bioslam/no-rex", "acc", &[0.50, 0.51, 0.52]);
        with(&mut m, "bioslam/no-rin", "acc", &[0.70, 0.71, 0.72]);
        with(&mut m, "bioslam/other", "acc", &[0.0, 0.0, 0.0]);
        with(&mut m, "bioslam/no-replay", "forgetting", &[0.20, 0.25, 0.22]);
        let corr = BTreeMap::from([(0, 0.9), (1, 0.8)]);
        let claims = judge(&c, &m, "bioslam", &corr);
        let v = |prefix: &str| claims.iter().find(|c| c.claim.starts_with(prefix)).map(|c| c.verdict);
        assert_eq!(v("bioslam forgets less than finetune"), Some(Verdict::Holds));
        assert_eq!(v("bioslam forgets less than si"), Some(Verdict::Inconclusive));
        assert_eq!(v("bioslam forgets less than gr"), Some(Verdict::DoesNotHold));
        let best = claims.iter().find(|c| c.claim.contains("best final WR")).unwrap();
        assert!(best.claim.contains("best other: ewc"), "{}", best.claim);
        assert_eq!(best.verdict, Verdict::Holds);
        assert!((best.diffs[0] - 0.05).abs() < 1e-12);
        assert_eq!(v("the ablation bioslam/no-rex"), Some(Verdict::Holds));
        assert_eq!(v("the ablation bioslam/no-rin"), Some(Verdict::DoesNotHold));
        assert_eq!(v("the ablation bioslam/other"), None, "only no-* variants are ablations");
        // no-replay forgets 0.20–0.25 where bioslam forgets 0.10–0.12: the replay helps.
        let r = claims.iter().find(|c| c.claim == "the replay lowers forgetting").unwrap();
        assert_eq!(r.verdict, Verdict::Holds);
        assert!((r.diffs[0] - 0.10).abs() < 1e-12, "{:?}", r.diffs);
        // Two seeds of correlation: inconclusive, and the table says why.
        assert_eq!(v("bioslam's dynamic-memory"), Some(Verdict::Inconclusive));
        let (_, rows) = table_rows(&claims);
        assert_eq!(rows.last().unwrap()[7], "inconclusive (2 seeds)");
        assert_eq!(rows[0][4], "0.300, 0.290, 0.310");
        // The quantity reads finetune − bioslam; the values name their cells.
        assert_eq!(rows[0][1], "forgetting (test), finetune − bioslam");
        assert_eq!(rows[0][3], "bioslam 0.100, 0.120, 0.110 vs finetune 0.400, 0.410, 0.420");
        let corr_row = rows.last().unwrap();
        assert_eq!(corr_row[3], "0.900, 0.800", "a one-sided quantity names no cell");
    }

    /// Seeds pair up: a cell missing a seed compares on the shared ones only.
    #[test]
    fn only_shared_seeds_are_paired() {
        let c = cells(&[("bioslam", "bioslam"), ("finetune", "finetune")]);
        let mut m = Metrics::new();
        with(&mut m, "bioslam", "forgetting", &[0.1, 0.1, 0.1]);
        with(&mut m, "finetune", "forgetting", &[0.3, 0.3]);
        let claims = judge(&c, &m, "bioslam", &BTreeMap::new());
        assert_eq!(claims[0].seeds, [0, 1]);
        assert_eq!(claims[0].verdict, Verdict::Inconclusive);
    }

    /// Seeds to settle by hand: differences 0.1, 0.2, 0.3 (m = 0.2, s = 0.1) settle where
    /// t(n − 1) · 0.1 / √n < 0.2: n = 4 gives 3.182 · 0.05 = 0.159 (settles), n = 3 gives
    /// 4.303 · 0.0577 = 0.248 (does not). m = 0.01, s = 0.1 needs t · 0.1 / √n < 0.01:
    /// √n > 10 t, n ≈ 385 (t(384) = 1.966: 19.66² = 386.5, so 387). A zero mean settles
    /// nothing.
    #[test]
    fn seeds_to_settle_by_hand() {
        assert_eq!(seeds_to_settle(&[0.1, 0.2, 0.3]), Some(4));
        assert_eq!(seeds_to_settle(&[-0.1, -0.2, -0.3]), Some(4));
        let n = seeds_to_settle(&[-0.09, 0.01, 0.11]).unwrap();
        assert!((386..=388).contains(&n), "{n}");
        assert_eq!(seeds_to_settle(&[0.1, -0.1, 0.0]), None);
        assert_eq!(seeds_to_settle(&[0.2]), None);
        assert_eq!(seeds_to_settle(&[0.1, 0.1, 0.1]), Some(2));
        assert_eq!(seeds_to_settle(&[0.002, -0.5, 0.504]), Some(SETTLE_CAP + 1));
        assert_eq!(fmt_settle(Some(SETTLE_CAP + 1)), "> 10000");
        assert_eq!(fmt_settle(None), "—");
    }

    /// Fisher-z interval by hand: r = 0.9, 0.8, 0.95 have z = 1.4722, 1.0986, 1.8318, mean
    /// 1.4675, s = 0.3666, half-width 4.303 · 0.3666 / √3 = 0.9109: z in [0.5567, 2.3785],
    /// r in [0.5055, 0.9830], mean tanh(1.4675) = 0.8991: within [−1, 1], unlike the t
    /// interval of the r themselves (0.883 ± 0.190: up to 1.07).
    #[test]
    fn correlation_interval_is_fisher_z() {
        let (iv, v) = correlation_verdict(&[0.9, 0.8, 0.95]);
        let iv = iv.unwrap();
        assert!((iv.mean - 0.8991).abs() < 5e-4, "{iv:?}");
        assert!((iv.lo - 0.5055).abs() < 5e-4, "{iv:?}");
        assert!((iv.hi - 0.9830).abs() < 5e-4, "{iv:?}");
        assert_eq!(v, Verdict::Holds);
        let raw = t_interval(&[0.9, 0.8, 0.95]).unwrap();
        assert!(raw.hi > 1.0, "the plain t interval leaves [−1, 1]: {raw:?}");
        // A perfect correlation stays finite.
        assert!(correlation_verdict(&[1.0, 1.0, 0.9]).0.unwrap().hi <= 1.0);
    }

    #[test]
    fn pearson_by_hand() {
        assert!((pearson(&[(0.0, 0.0), (1.0, 2.0), (2.0, 4.0)]).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&[(0.0, 1.0), (1.0, 0.0), (2.0, 1.0)]).unwrap()).abs() < 1e-12);
        assert!(pearson(&[(0.0, 1.0), (1.0, 1.0), (2.0, 1.0)]).is_none());
        assert!(pearson(&[(0.0, 1.0), (1.0, 2.0)]).is_none());
    }
}
