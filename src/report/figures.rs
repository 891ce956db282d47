//! The report's figures: WR and recall curves per domain, ablation, memory activity,
//! similarity matrices, PCA, confidence, run time.
use super::chart;
use super::chart::{BarSeries, Chart, Dash, Look, Panel, PanelKind, Series, OKABE_ITO};
use super::data::{
    concurrency, final_wr, look_of, read_matrix, series_stats, timed_seeds, view_stages, RunData, Samples,
};
use super::tables::Table;
use crate::metrics::mean_std;
use crate::protocol::variant_key as key_of;
use plotters::style::RGBColor;
use std::collections::{BTreeMap, BTreeSet};

/// Epochs after which the training domain changes (last epoch of every domain but the
/// last), from train.csv (one row per epoch) or else the curves.
pub(super) fn domain_switches(data: &RunData) -> Vec<(f64, String)> {
    let src = data.table("train.csv").or(data.table("curves.csv"));
    let Some(t) = src else { return Vec::new() };
    let (Some(e), Some(d)) = (t.col("epoch"), t.col("train_domain")) else { return Vec::new() };
    let mut by_epoch: BTreeMap<u64, String> = BTreeMap::new();
    for r in &t.rows {
        if let Ok(ep) = r[e].parse::<u64>() {
            if r[d] != "none" && !r[d].is_empty() {
                by_epoch.entry(ep).or_insert_with(|| r[d].clone());
            }
        }
    }
    let v: Vec<(u64, String)> = by_epoch.into_iter().collect();
    v.windows(2).filter(|w| w[0].1 != w[1].1).map(|w| (w[0].0 as f64, w[1].1.clone())).collect()
}

/// Samples per method key and evaluation domain from `table` (rows of `split`), x and y
/// read from the named columns.
pub(super) fn by_key_domain(
    data: &RunData,
    table: &str,
    split: &str,
    x: &str,
    y: &str,
) -> Option<BTreeMap<String, BTreeMap<String, Samples>>> {
    let t = data.table(table)?;
    let (cx, cd, cs, cy) = (t.col(x)?, t.col("eval_domain")?, t.col("split")?, t.col(y)?);
    let mut per: BTreeMap<String, BTreeMap<String, Samples>> = BTreeMap::new();
    for r in t.rows.iter().filter(|r| r[cs] == split) {
        let (Ok(xv), Ok(yv)) = (r[cx].parse::<f64>(), r[cy].parse::<f64>()) else { continue };
        per.entry(key_of(&r[0], &r[1])).or_default().entry(r[cd].clone()).or_default().push((r[2].clone(), xv, yv));
    }
    (!per.is_empty()).then_some(per)
}

/// At most this many lines in one panel: more are split into facets (rows of panels).
pub(super) const MAX_LINES_PER_PANEL: usize = 8;

/// Kinds of the training-free and place-recognition baselines (the first facet of a
/// figure with more lines than a panel holds).
pub(super) const TRAINING_FREE: &[&str] = &["raw", "row-fft", "sh-spectrum", "bow", "cohog", "scan-context"];

/// The facets of `keys` (protocol order): one when they fit a panel; else the
/// training-free and place-recognition baselines, then the learned and continual
/// methods, each cut into the fewest pieces of at most [`MAX_LINES_PER_PANEL`], of sizes
/// as even as they go (9 learned methods are 5 and 4, not 8 and one alone).
fn facets(data: &RunData, keys: &[String]) -> Vec<(String, Vec<String>)> {
    if keys.len() <= MAX_LINES_PER_PANEL {
        return vec![(String::new(), keys.to_vec())];
    }
    let (free, learned): (Vec<String>, Vec<String>) =
        keys.iter().cloned().partition(|k| TRAINING_FREE.contains(&data.kind_of(k).as_str()));
    let mut out = Vec::new();
    for (name, group) in [("baselines", free), ("learned", learned)] {
        let pieces = even_pieces(group.len(), MAX_LINES_PER_PANEL);
        for (i, r) in pieces.iter().enumerate() {
            let label = if pieces.len() > 1 { format!("{name} {}", i + 1) } else { name.to_string() };
            out.push((label, group[r.clone()].to_vec()));
        }
    }
    out
}

/// `n` items cut into the fewest consecutive pieces of at most `max`, their sizes as even
/// as they go (the first ones one larger where they cannot all be equal).
fn even_pieces(n: usize, max: usize) -> Vec<std::ops::Range<usize>> {
    let pieces = n.div_ceil(max.max(1));
    let mut start = 0;
    (0..pieces)
        .map(|i| {
            let len = n / pieces + usize::from(i < n % pieces);
            start += len;
            start - len..start
        })
        .collect()
}

/// Which panels a [`domain_chart`] draws.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum DomainPanels {
    /// One per domain and the mean over domains.
    All,
    /// One per domain (e.g. precision–recall: a mean of precision curves is no curve of
    /// any threshold).
    Domains,
    /// The mean over domains alone (the hero figure).
    Mean,
}

/// One panel per domain and/or the mean over domains (per seed and x, over the domains
/// that all have the point), as `which` says, one line per method key; a row of such
/// panels per facet when the keys are more than a panel holds.
#[allow(clippy::too_many_arguments)]
pub(super) fn domain_chart(
    data: &RunData,
    per: &BTreeMap<String, BTreeMap<String, Samples>>,
    keys: &[String],
    axes: (&str, &str),
    x_range: (f64, f64),
    vlines: &[(f64, String)],
    title: String,
    which: DomainPanels,
) -> Chart {
    let mut panels = Vec::new();
    let mut titles: Vec<String> = data.domains.clone();
    titles.push("mean over domains".into());
    let facets = facets(data, keys);
    let drawn = |i: usize| match which {
        DomainPanels::All => true,
        DomainPanels::Domains => i < data.domains.len(),
        DomainPanels::Mean => i == data.domains.len(),
    };
    for (facet, fkeys) in &facets {
        for (i, t) in titles.iter().enumerate().filter(|(i, _)| drawn(*i)) {
            let mut series = Vec::new();
            for k in fkeys {
                let samples: Samples = if i < data.domains.len() {
                    per[k].get(t).cloned().unwrap_or_default()
                } else {
                    let mut acc: BTreeMap<(String, i64), (f64, usize)> = BTreeMap::new();
                    for d in &data.domains {
                        for (s, x, v) in per[k].get(d).into_iter().flatten() {
                            let a = acc.entry((s.clone(), (x * 1e6).round() as i64)).or_insert((0.0, 0));
                            a.0 += v;
                            a.1 += 1;
                        }
                    }
                    acc.into_iter()
                        .filter(|(_, (_, n))| *n == data.domains.len())
                        .map(|((s, x), (sum, n))| (s, x as f64 / 1e6, sum / n as f64))
                        .collect()
                };
                if samples.is_empty() {
                    continue;
                }
                let (points, band) = series_stats(&samples);
                series.push(Series { label: k.clone(), look: look_of(k), points, band });
            }
            let base = if i < data.domains.len() { format!("eval domain: {t}") } else { t.clone() };
            panels.push(Panel {
                title: if facet.is_empty() { base } else { format!("{base} · {facet}") },
                x_label: axes.0.into(),
                y_label: axes.1.into(),
                kind: PanelKind::Lines { series, vlines: vlines.to_vec(), x_range, y_range: (0.0, 1.0) },
            });
        }
    }
    // Faceted: one row of panels per facet; else the panels in two columns.
    let faceted = facets.len() > 1;
    let per_row = (0..titles.len()).filter(|i| drawn(*i)).count();
    Chart {
        title,
        columns: if faceted { per_row } else { 2 },
        panel_size: if faceted { (470, 330) } else { (560, 360) },
        legend: keys.iter().map(|k| (k.clone(), look_of(k))).collect(),
        panels,
    }
}

/// Which lines a figure of curves holds: every method key, or (when the run holds variants,
/// e.g. BioSLAM's ablations) the default variants in one figure and each method's variants
/// next to its default in a second, so that neither figure carries every line of the run.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Lines {
    Defaults,
    Variants,
}

/// The keys of `lines` among `keys` (protocol order). `Defaults`: the keys without a
/// variant, and variants whose default is not in the run (nothing to sit next to);
/// `Variants`: each method that has variants and its default in the run, its default
/// first. Without variants, `Defaults` is every key and `Variants` is empty.
pub(super) fn keys_for(keys: &[String], lines: Lines) -> Vec<String> {
    let base = |k: &str| k.split('/').next().unwrap_or(k).to_string();
    let has_default = |k: &str| keys.iter().any(|d| *d == base(k));
    match lines {
        Lines::Defaults => keys.iter().filter(|k| !k.contains('/') || !has_default(k)).cloned().collect(),
        Lines::Variants => {
            let mut out = Vec::new();
            for d in keys.iter().filter(|k| !k.contains('/')) {
                let variants: Vec<String> =
                    keys.iter().filter(|k| k.contains('/') && base(k) == **d).cloned().collect();
                if !variants.is_empty() {
                    out.push(d.clone());
                    out.extend(variants);
                }
            }
            out
        }
    }
}

pub(super) fn lines_title(lines: Lines) -> &'static str {
    match lines {
        Lines::Defaults => "",
        Lines::Variants => ", variants",
    }
}

pub(super) fn wr_curves(data: &RunData, split: &str, lines: Lines, tag: &str) -> Option<Chart> {
    let per = by_key_domain(data, "curves.csv", split, "epoch", "wr")?;
    let all: Vec<String> = data.keys_in("curves.csv").into_iter().filter(|k| per.contains_key(k)).collect();
    let keys = keys_for(&all, lines);
    if keys.is_empty() {
        return None;
    }
    let max_epoch = per.values().flat_map(|d| d.values().flatten()).map(|s| s.1).fold(0.0, f64::max).max(1.0);
    let title = format!("{}: weighted recall vs epoch, {split} split{}{tag}", data.name, lines_title(lines));
    Some(domain_chart(
        data,
        &per,
        &keys,
        ("epoch", "weighted recall"),
        (0.0, max_epoch),
        &domain_switches(data),
        title,
        DomainPanels::All,
    ))
}

/// The largest k the recall@k figure draws (recall_at_k.csv keeps every k to the protocol's).
const RECALL_K_MAX: f64 = 10.0;

pub(super) fn recall_curves(data: &RunData, lines: Lines, tag: &str) -> Option<Chart> {
    let per = by_key_domain(data, "recall_at_k.csv", "test", "k", "recall")?;
    let all: Vec<String> = data.keys_in("recall_at_k.csv").into_iter().filter(|k| per.contains_key(k)).collect();
    let keys = keys_for(&all, lines);
    if keys.is_empty() {
        return None;
    }
    // k to 10: past it every curve saturates and the tail only compresses the differences.
    let kmax = per.values().flat_map(|d| d.values().flatten()).map(|s| s.1).fold(1.0, f64::max).min(RECALL_K_MAX);
    let per: BTreeMap<String, BTreeMap<String, Samples>> = per
        .into_iter()
        .map(|(k, d)| (k, d.into_iter().map(|(dn, s)| (dn, s.into_iter().filter(|p| p.1 <= kmax).collect())).collect()))
        .collect();
    let title =
        format!("{}: recall@k (k ≤ {kmax:.0}) after the last domain, test split{}{tag}", data.name, lines_title(lines));
    Some(domain_chart(
        data,
        &per,
        &keys,
        ("k (top-k candidates)", "recall@k"),
        (1.0, kmax),
        &[],
        title,
        DomainPanels::All,
    ))
}

pub(super) fn ablation(data: &RunData, tag: &str) -> Option<Chart> {
    let fin = final_wr(data);
    let keys: Vec<String> = data
        .keys_in("r_matrix.csv")
        .into_iter()
        .filter(|k| data.kind_of(k) == "bioslam" && fin.contains_key(k))
        .collect();
    if keys.len() < 2 {
        return None;
    }
    let mut groups = data.domains.clone();
    groups.push("mean".into());
    let mut bars = keys
        .iter()
        .map(|k| {
            let per = &fin[k];
            let mut values: Vec<Option<(f64, Option<f64>)>> =
                data.domains.iter().map(|d| per.get(d).filter(|v| !v.is_empty()).map(|v| mean_std(v))).collect();
            // Mean over domains per seed, then over seeds.
            let n = per.values().map(|v| v.len()).min().unwrap_or(0);
            let means: Vec<f64> = (0..n)
                .map(|s| {
                    data.domains.iter().filter_map(|d| per.get(d).map(|v| v[s])).sum::<f64>()
                        / data.domains.len() as f64
                })
                .collect();
            values.push(if means.is_empty() { None } else { Some(mean_std(&means)) });
            BarSeries { label: k.clone(), color: look_of(k).color, values }
        })
        .collect::<Vec<_>>();
    // Bars tell apart by colour alone: each variant's line colour, as in the curves, unless
    // two of them share one; then the figure's own sequence of distinct colours.
    let colours: std::collections::BTreeSet<_> = bars.iter().map(|b| (b.color.0, b.color.1, b.color.2)).collect();
    if colours.len() < bars.len() {
        for (j, b) in bars.iter_mut().enumerate() {
            b.color = OKABE_ITO[j % OKABE_ITO.len()];
        }
    }
    Some(Chart {
        title: format!("{}: BioSLAM ablations, final WR, test split{tag}", data.name),
        columns: 1,
        panel_size: (760, 380),
        legend: bars.iter().map(|b| (b.label.clone(), Look::plain(b.color))).collect(),
        panels: vec![Panel {
            title: "final weighted recall after the last domain".into(),
            x_label: "evaluation domain".into(),
            y_label: "weighted recall".into(),
            kind: PanelKind::Bars { groups, bars, y_range: (0.0, 1.0) },
        }],
    })
}

pub(super) fn memory_figure(data: &RunData, key: &str, tag: &str) -> Option<Chart> {
    let t = data.table("memory.csv")?;
    let (ce, cst, cq, cgk, cg, cv) =
        (t.col("epoch")?, t.col("stage")?, t.col("quantity")?, t.col("group_kind")?, t.col("group")?, t.col("value")?);
    // (quantity, group_kind) → group → samples
    let mut per: BTreeMap<(String, String), BTreeMap<String, Samples>> = BTreeMap::new();
    // After every epoch, and after each segment's consolidation half an epoch later (the
    // state the next segment starts from; the last one is drawn nowhere else).
    for r in t.rows.iter().filter(|r| key_of(&r[0], &r[1]) == key) {
        let (Ok(e), Ok(v)) = (r[ce].parse::<f64>(), r[cv].parse::<f64>()) else { continue };
        let e = match r[cst].as_str() {
            "epoch" => e,
            "consolidated" => e + 0.5,
            _ => continue,
        };
        let group = if r[cgk].is_empty() { r[cq].clone() } else { r[cg].clone() };
        per.entry((r[cq].clone(), r[cgk].clone())).or_default().entry(group).or_default().push((r[2].clone(), e, v));
    }
    let max_epoch = per.values().flat_map(|g| g.values().flatten()).map(|s| s.1).fold(1.0, f64::max);
    let vlines = domain_switches(data);
    let mut panels = Vec::new();
    let mut legend = Vec::new();
    // Groups in stream order (first epoch they appear); domains in protocol order.
    let ordered = |groups: &BTreeMap<String, Samples>| -> Vec<String> {
        let mut names: Vec<String> = groups.keys().cloned().collect();
        let first = |g: &String| groups[g].iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
        names.sort_by(|a, b| {
            let (pa, pb) = (data.domains.iter().position(|d| d == a), data.domains.iter().position(|d| d == b));
            pa.cmp(&pb).then(first(a).total_cmp(&first(b))).then(a.cmp(b))
        });
        names
    };
    // Per domain: lines, one look per domain (the legend's).
    for (q, title, y) in [
        ("share", "dynamic-memory share per domain", "share of traces"),
        ("draw_share", "share of the segment's replay draws per domain", "share of draws"),
        ("reward_ratio", "normalized reward ratio per domain", "reward ratio"),
    ] {
        let Some(groups) = per.get(&(q.to_string(), "domain".to_string())) else { continue };
        let names = ordered(groups);
        let series: Vec<Series> = names
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let (points, band) = series_stats(&groups[g]);
                Series { label: g.clone(), look: Look::nth(i), points, band }
            })
            .collect();
        if legend.is_empty() {
            legend.extend(names.iter().enumerate().map(|(i, g)| (format!("domain {g}"), Look::nth(i))));
        }
        panels.push(Panel {
            title: title.into(),
            x_label: "epoch".into(),
            y_label: y.into(),
            kind: PanelKind::Lines { series, vlines: vlines.clone(), x_range: (0.0, max_epoch), y_range: (0.0, 1.0) },
        });
    }
    // Per domain, a measured quantity of the replay (solid) beside its reference (dashed):
    // replay fidelity, the decodings' diversity, the two rewards.
    for (qa, qb, title, y) in [
        ("replay_wr", "real_wr", "replay fidelity: WR of decoded traces (solid), real queries (dashed)", "WR"),
        ("decoded_l2", "real_l2", "diversity: decoded (solid), real frames (dashed)", "mean pairwise L2"),
        ("r_ex_mean", "r_in_mean", "mean reward per domain: R_ex (solid), R_in (dashed)", "reward"),
    ] {
        let (Some(ga), gb) =
            (per.get(&(qa.to_string(), "domain".to_string())), per.get(&(qb.to_string(), "domain".to_string())))
        else {
            continue;
        };
        let mut names = ordered(ga);
        if let Some(gb) = gb {
            names.extend(ordered(gb).into_iter().filter(|n| !ga.contains_key(n)));
        }
        let mut series = Vec::new();
        for (i, g) in names.iter().enumerate() {
            for (groups, dash, label) in [(Some(ga), Dash::Solid, qa), (gb, Dash::Dashed, qb)] {
                let Some(samples) = groups.and_then(|m| m.get(g)) else { continue };
                let (points, band) = series_stats(samples);
                series.push(Series {
                    label: format!("{g} {label}"),
                    look: Look { dash, ..Look::nth(i) },
                    points,
                    band,
                });
            }
        }
        let ymax = series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(0.0, f64::max).max(1e-9) * 1.1;
        panels.push(Panel {
            title: title.into(),
            x_label: "epoch".into(),
            y_label: y.into(),
            kind: PanelKind::Lines { series, vlines: vlines.clone(), x_range: (0.0, max_epoch), y_range: (0.0, ymax) },
        });
    }
    // Per trajectory: a heat map, trajectories (stream order) × evaluation points, the
    // mean over seeds; white is 0.
    for (q, title) in
        [("share", "dynamic-memory share per trajectory"), ("reward_ratio", "reward ratio per trajectory")]
    {
        let Some(groups) = per.get(&(q.to_string(), "trajectory".to_string())) else { continue };
        let names = ordered(groups);
        let mut xs: Vec<f64> = groups.values().flatten().map(|s| s.1).collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        if names.is_empty() || xs.is_empty() {
            continue;
        }
        let mut values = vec![0.0; names.len() * xs.len()];
        for (r, g) in names.iter().enumerate() {
            let (points, _) = series_stats(&groups[g]);
            for (x, v) in points {
                if let Some(c) = xs.iter().position(|e| (e - x).abs() < 1e-9) {
                    values[r * xs.len() + c] = v;
                }
            }
        }
        // The darkest blue at the 95th percentile of the non-zero cells, not at the largest:
        // the first trajectory holds all of the memory at the start, which left every later
        // share near white.
        let max = values.iter().copied().fold(0.0, f64::max).max(1e-9);
        let mut nonzero: Vec<f64> = values.iter().copied().filter(|v| *v > 0.0).collect();
        nonzero.sort_by(f64::total_cmp);
        let hi = quantile(&nonzero, 0.95).unwrap_or(max).max(1e-9);
        let scale = if hi < max { format!("darkest ≥ {hi:.2}, max {max:.2}") } else { format!("max {max:.2}") };
        panels.push(Panel {
            title: format!("{title} ({scale})"),
            x_label: format!("evaluation ({} points over {max_epoch:.0} epochs)", xs.len()),
            y_label: "trajectory, stream order".into(),
            kind: PanelKind::Heatmap {
                rows: names.len(),
                cols: xs.len(),
                values,
                range: (0.0, hi),
                annotate: false,
                names: None,
            },
        });
    }
    // Sizes: clusters alone (they sit at K_max, where the dynamic memory's 64 traces would
    // hide under them), then the traces of both memories.
    let size = |qs: &[&str]| -> Vec<Series> {
        qs.iter()
            .filter_map(|q| {
                let g = per.get(&(q.to_string(), String::new()))?;
                let (points, band) = series_stats(g.get(*q)?);
                // Looks apart from the domains' (Look::nth(0..)) and from each other.
                let look = match *q {
                    "clusters" => Look::nth(6),
                    "static_traces" => Look::nth(13),
                    _ => Look::nth(15),
                };
                Some(Series { label: q.replace('_', " "), look, points, band })
            })
            .collect()
    };
    for (qs, title) in [
        (&["clusters"][..], "static memory: clusters"),
        (&["static_traces", "dynamic_traces"][..], "traces of the static and the dynamic memory"),
    ] {
        let series = size(qs);
        if series.is_empty() {
            continue;
        }
        let ymax = series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(1.0, f64::max) * 1.1;
        legend.extend(series.iter().map(|s| (s.label.clone(), s.look)));
        panels.push(Panel {
            title: title.into(),
            x_label: "epoch".into(),
            y_label: "count".into(),
            kind: PanelKind::Lines { series, vlines: vlines.clone(), x_range: (0.0, max_epoch), y_range: (0.0, ymax) },
        });
    }
    if panels.is_empty() {
        return None;
    }
    Some(Chart {
        title: format!("{}: memory activity of {key}{tag}", data.name),
        columns: 2,
        panel_size: (520, 320),
        legend,
        panels,
    })
}

pub(super) fn stage_title(stage: &str) -> String {
    if stage == "none" {
        "untrained".into()
    } else {
        format!("after {stage}")
    }
}

/// The stages a qualitative view of `key` draws: untrained and after each domain, or, for
/// a training-free method (its descriptors do not change with the stream), the last one.
fn stages_of(data: &RunData, key: &str) -> Vec<String> {
    let all = view_stages(data);
    if TRAINING_FREE.contains(&data.kind_of(key).as_str()) {
        all.last().cloned().into_iter().collect()
    } else {
        all
    }
}

pub(super) fn similarity_figure(data: &RunData, key: &str, seed: i64, tag: &str) -> Option<Chart> {
    let (label, variant) = key.split_once('/').unwrap_or((key, crate::protocol::DEFAULT_VARIANT));
    let mut mats = Vec::new();
    for stage in stages_of(data, key) {
        for d in &data.domains {
            let name = crate::rundir::similarity_file(label, variant, seed as u64, &stage, d);
            mats.push((stage.clone(), d.clone(), read_matrix(&data.dir.join("similarity").join(name))));
        }
    }
    if mats.iter().all(|m| m.2.is_none()) {
        return None;
    }
    // Each panel on its own contrast (its own robust range, in its colour bar): an
    // untrained network's matrix is not one flat colour on the trained ones' scale.
    let panels = mats
        .into_iter()
        .map(|(stage, d, m)| {
            let (rows, cols, values) = m.unwrap_or((1, 1, vec![f64::NAN]));
            let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
            let (lo, hi) = if finite.is_empty() { (0.0, 1.0) } else { robust_range(finite) };
            let range = if hi > lo { (lo, hi) } else { (lo - 0.5, lo + 0.5) };
            Panel {
                title: format!("{}: {d}", stage_title(&stage)),
                x_label: "query frame (first query visit)".into(),
                y_label: "reference frame".into(),
                kind: PanelKind::Heatmap { rows, cols, values, range, annotate: false, names: None },
            }
        })
        .collect();
    Some(Chart {
        title: format!("{}: {key} similarity matrices{tag}, cosine; each panel's scale in its colour bar", data.name),
        columns: data.domains.len(),
        panel_size: (300, 300),
        legend: Vec::new(),
        panels,
    })
}

pub(super) fn pca_figure(data: &RunData, key: &str, seed: i64, tag: &str) -> Option<Chart> {
    let t = data.table("pca.csv")?;
    let (ca, cd, c1, c2) = (t.col("after_domain")?, t.col("eval_domain")?, t.col("pc1")?, t.col("pc2")?);
    let seed = seed.to_string();
    let mut panels = Vec::new();
    for stage in stages_of(data, key) {
        let clouds: Vec<chart::Cloud> = data
            .domains
            .iter()
            .enumerate()
            .map(|(j, d)| chart::Cloud {
                label: d.clone(),
                color: OKABE_ITO[j % OKABE_ITO.len()],
                points: t
                    .rows
                    .iter()
                    .filter(|r| key_of(&r[0], &r[1]) == key && r[2] == seed && r[ca] == stage && r[cd] == *d)
                    .filter_map(|r| Some((r[c1].parse().ok()?, r[c2].parse().ok()?)))
                    .collect(),
            })
            .collect();
        if clouds.iter().all(|c| c.points.is_empty()) {
            continue;
        }
        panels.push(Panel {
            title: stage_title(&stage),
            x_label: "PC 1".into(),
            y_label: "PC 2".into(),
            kind: PanelKind::Scatter { clouds },
        });
    }
    if panels.is_empty() {
        return None;
    }
    Some(Chart {
        title: format!("{}: {key} descriptors, 2-D PCA over all domains{tag}", data.name),
        columns: 2,
        panel_size: (420, 360),
        legend: data
            .domains
            .iter()
            .enumerate()
            .map(|(j, d)| (format!("domain {d}"), Look::plain(OKABE_ITO[j % OKABE_ITO.len()])))
            .collect(),
        panels,
    })
}

pub(super) fn confidence_figure(data: &RunData, key: &str, seed: i64, tag: &str) -> Option<Chart> {
    let t = data.table("queries.csv")?;
    let (ca, cd, cx, cy, cs, cc) = (
        t.col("after_domain")?,
        t.col("eval_domain")?,
        t.col("x")?,
        t.col("y")?,
        t.col("scored")?,
        t.col("confidence")?,
    );
    let seed = seed.to_string();
    let mut maps = Vec::new();
    for stage in stages_of(data, key) {
        for d in &data.domains {
            let points: Vec<(f64, f64, f64)> = t
                .rows
                .iter()
                .filter(|r| {
                    key_of(&r[0], &r[1]) == key && r[2] == seed && r[ca] == stage && r[cd] == *d && r[cs] == "1"
                })
                .filter_map(|r| Some((r[cx].parse().ok()?, r[cy].parse().ok()?, r[cc].parse().ok()?)))
                .collect();
            if !points.is_empty() {
                maps.push((format!("{}: {d}", stage_title(&stage)), points));
            }
        }
    }
    let values: Vec<f64> = maps.iter().flat_map(|m| m.1.iter().map(|p| p.2)).filter(|v| v.is_finite()).collect();
    if values.is_empty() {
        return None;
    }
    // Queries along one line (a railway's places, e.g. Nordland's): a top-down map is a
    // line of dots, so each panel plots the cosine against the position along the line,
    // every panel on one (padded) cosine scale, so that panels compare.
    let along = route_direction(maps.iter().flat_map(|m| m.1.iter().map(|p| (p.0, p.1))));
    let route_y = chart::bounds(values.iter().map(|&v| (v, v))).1;
    let (lo, hi) = robust_range(values);
    let panels = maps
        .into_iter()
        .map(|(title, points)| {
            let (x_label, y_label, points, y_range) = match along {
                Some((ux, uy)) => (
                    "position along the route (m)",
                    "cosine to the nearest reference",
                    points.iter().map(|&(x, y, v)| (x * ux + y * uy, v, v)).collect(),
                    Some(route_y),
                ),
                None => ("x (m)", "y (m)", points, None),
            };
            Panel {
                title,
                x_label: x_label.into(),
                y_label: y_label.into(),
                kind: PanelKind::ValueMap { points, value_range: (lo, hi), y_range },
            }
        })
        .collect();
    Some(Chart {
        title: format!("{}: {key} confidence maps of the test queries{tag}", data.name),
        columns: data.domains.len(),
        panel_size: if along.is_some() { (360, 240) } else { (320, 320) },
        legend: (0..=4)
            .map(|i| {
                let t = i as f64 / 4.0;
                let bound = match i {
                    0 => "≤ ",
                    4 => "≥ ",
                    _ => "",
                };
                (format!("cosine {bound}{:.3}", lo + t * (hi - lo)), Look::plain(chart::heat(t)))
            })
            .collect(),
        panels,
    })
}

/// The unit direction of the line the points lie on, when they do: the principal axis of
/// their scatter, if the spread across it is at most 1 % (in standard deviation) of the
/// spread along it; its sign makes its larger component positive (a route along x keeps x
/// as its position). None for a 2-D layout, or fewer than two distinct points.
pub(super) fn route_direction(points: impl Iterator<Item = (f64, f64)>) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> = points.filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
    let n = pts.len() as f64;
    let (mx, my) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for &(x, y) in &pts {
        let (dx, dy) = (x - mx, y - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // Eigenvalues of [[sxx, sxy], [sxy, syy]].
    let (half_trace, det) = ((sxx + syy) / 2.0, sxx * syy - sxy * sxy);
    let root = (half_trace * half_trace - det).max(0.0).sqrt();
    let (major, minor) = (half_trace + root, (half_trace - root).max(0.0));
    if pts.len() < 2 || major <= 0.0 || minor > 1e-4 * major {
        return None;
    }
    // The major axis's eigenvector: (sxy, major − sxx), or (major − syy, sxy).
    let (a, b) = if (major - sxx).abs() + sxy.abs() > (major - syy).abs() + sxy.abs() {
        (sxy, major - sxx)
    } else {
        (major - syy, sxy)
    };
    let norm = (a * a + b * b).sqrt();
    let (ux, uy) = (a / norm, b / norm);
    Some(if ux.abs() >= uy.abs() { (ux.signum() * ux, ux.signum() * uy) } else { (uy.signum() * ux, uy.signum() * uy) })
}

/// The q-quantile of `sorted` (ascending) by the nearest rank round((n − 1)·q); none when empty.
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    sorted.get(((sorted.len().max(1) - 1) as f64 * q).round() as usize).copied()
}

/// The colour range of a value map: from the 2nd to the 98th percentile of the values (the
/// values beyond take the end colours), so that a few outliers (a query matched at a low
/// cosine) do not crowd every other value into one colour; the whole range when those
/// percentiles coincide.
pub(super) fn robust_range(mut values: Vec<f64>) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let at = |q: f64| quantile(&values, q).unwrap_or(0.0);
    let (lo, hi) = (at(0.02), at(0.98));
    if hi - lo > 1e-9 {
        (lo, hi)
    } else {
        (values[0], values[values.len() - 1])
    }
}

/// Phases of the run-time breakdown: (name, how it is computed from timings.csv phases).
pub(super) const PHASES: &[(&str, &[&str], &[&str])] = &[
    ("optimization", &["optimization"], &[]),
    ("replay", &["replay"], &[]),
    ("other training", &["training"], &["optimization", "replay"]),
    ("rewards", &["rewards"], &[]),
    ("consolidation", &["consolidation"], &[]),
    ("other end of segment", &["end_segment"], &["rewards", "consolidation"]),
    ("inference (evaluation sets)", &["inference"], &[]),
    ("ranking and metrics", &["evaluation"], &[]),
    ("loading", &["loading", "init"], &[]),
];

/// One cell's timings: segment → phase → seconds.
pub(super) type SegmentPhases = BTreeMap<String, BTreeMap<String, f64>>;

/// A phase's seconds over the whole stream for one method: per segment, the median over
/// `seeds` of the segment's seconds (`plus` phases minus `minus` phases, at least 0), summed
/// over the segments. Every seed runs the same schedule, so a segment's times differ
/// between seeds by noise, or by another process that slowed one seed's cell for a while
/// (a build beside a long run): the median leaves such a seed's slow segments out where
/// the other seeds have theirs, and equals the mean for one or two seeds.
pub(super) fn robust_phase_seconds(
    per_seed: &BTreeMap<String, SegmentPhases>,
    seeds: &[String],
    plus: &[&str],
    minus: &[&str],
) -> f64 {
    let segments: BTreeSet<&String> = seeds.iter().filter_map(|s| per_seed.get(s)).flat_map(|m| m.keys()).collect();
    segments
        .into_iter()
        .map(|g| {
            let mut v: Vec<f64> = seeds
                .iter()
                .map(|s| {
                    let ph = per_seed.get(s).and_then(|m| m.get(g));
                    let at = |n: &&str| ph.and_then(|p| p.get(*n)).copied().unwrap_or(0.0);
                    (plus.iter().map(at).sum::<f64>() - minus.iter().map(at).sum::<f64>()).max(0.0)
                })
                .collect();
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n == 0 {
                0.0
            } else if n % 2 == 1 {
                v[n / 2]
            } else {
                (v[n / 2 - 1] + v[n / 2]) / 2.0
            }
        })
        .sum()
}

pub(super) fn runtime(data: &RunData, tag: &str) -> Option<(Chart, Table)> {
    let t = data.table("timings.csv")?;
    let (cp, cs, cg) = (t.col("phase")?, t.col("seconds")?, t.col("segment")?);
    // key → seed → segment → phase → seconds
    let mut per: BTreeMap<String, BTreeMap<String, SegmentPhases>> = BTreeMap::new();
    for r in &t.rows {
        if let Ok(v) = r[cs].parse::<f64>() {
            *per.entry(key_of(&r[0], &r[1]))
                .or_default()
                .entry(r[2].clone())
                .or_default()
                .entry(r[cg].clone())
                .or_default()
                .entry(r[cp].clone())
                .or_default() += v;
        }
    }
    let keys = data.keys_in("timings.csv");
    let conc = concurrency(data);
    let timed: Vec<(Vec<String>, bool)> = keys.iter().map(|k| timed_seeds(k, per[k].keys(), &conc)).collect();
    let segs = data.segments.max(1) as f64;
    let values: Vec<Vec<f64>> = keys
        .iter()
        .zip(&timed)
        .map(|(k, (seeds, _))| {
            PHASES.iter().map(|(_, plus, minus)| robust_phase_seconds(&per[k], seeds, plus, minus) / segs).collect()
        })
        .collect();
    let any_shared = timed.iter().any(|t| t.1);
    let label = |k: &String, shared: bool| if shared { format!("{k} *") } else { k.clone() };
    let rows_labels: Vec<String> = keys.iter().zip(&timed).map(|(k, t)| label(k, t.1)).collect();
    // Nine phases: the colour-blind-safe Okabe–Ito colours (the light sky blue for the
    // large inference part, black for the thin consolidation one), then grey.
    let colors: Vec<RGBColor> =
        [0, 1, 2, 3, 6, 5, 4, 7].iter().map(|&i| OKABE_ITO[i]).chain([RGBColor(150, 150, 150)]).collect();
    let parts: Vec<(String, RGBColor, Vec<f64>)> = PHASES
        .iter()
        .enumerate()
        .map(|(i, (name, _, _))| (name.to_string(), colors[i], values.iter().map(|v| v[i]).collect()))
        .collect();
    let basis = if conc.is_empty() {
        "per segment the median over seeds".to_string()
    } else if any_shared {
        "per segment the median over the seeds that ran alone; * ran with other cells at once".to_string()
    } else {
        "per segment the median over the seeds that ran alone".to_string()
    };
    let chart = Chart {
        title: format!("{}: wall time per training segment by phase{tag}", data.name),
        columns: 1,
        panel_size: (820, (80 + 34 * keys.len()) as u32),
        legend: parts.iter().map(|(n, c, _)| (n.clone(), Look::plain(*c))).collect(),
        panels: vec![Panel {
            title: format!("{basis}, {} segments", data.segments),
            x_label: "seconds per segment".into(),
            y_label: String::new(),
            kind: PanelKind::StackedRows { rows: rows_labels.clone(), parts },
        }],
    };
    let mut header = vec!["method".to_string()];
    header.extend(PHASES.iter().map(|(n, _, _)| n.to_string()));
    header.push("total".into());
    header.push("seeds timed".into());
    let rows = rows_labels
        .iter()
        .zip(&values)
        .zip(keys.iter().zip(&timed))
        .map(|((l, v), (k, (seeds, shared)))| {
            let mut r = vec![l.clone()];
            r.extend(v.iter().map(|x| format!("{x:.2}")));
            r.push(format!("{:.2}", v.iter().sum::<f64>()));
            let left_out = per[k].len() - seeds.len();
            r.push(match (conc.is_empty(), shared, left_out) {
                (true, _, _) => format!("{}", seeds.len()),
                (false, true, _) => format!("{} (with other cells)", seeds.len()),
                (false, false, 0) => format!("{} alone", seeds.len()),
                (false, false, n) => format!("{} alone ({n} with other cells left out)", seeds.len()),
            });
            r
        })
        .collect();
    let caption = if conc.is_empty() {
        format!("{}: seconds per training segment by phase (per segment the median over seeds, summed over segments; how many cells ran at once is not recorded in this run)", data.name)
    } else {
        format!(
            "{}: seconds per training segment by phase: per segment the median over the seeds whose cell ran alone in its process, summed over segments (robust to one seed slowed by another process on the machine); a method marked * has no such seed, and its times include the contention of the cells that ran with it",
            data.name
        )
    };
    Some((chart, Table { caption, header, rows }))
}

/// The trajectory-level R matrix of every cell that has one (`trajectory_r.csv`, the
/// `seen` split), mean over seeds: row i after the last segment of the i-th streamed
/// trajectory, column j the WR of trajectory j's queries against its own references.
/// Cells not yet streamed (j > i) are left white.
pub(super) fn trajectory_r_figure(data: &RunData, tag: &str) -> Option<Chart> {
    let t = data.table("trajectory_r.csv")?;
    let cols = (t.col("after_segment")?, t.col("after_trajectory")?, t.col("trajectory")?, t.col("wr")?);
    let (cseg, cafter, ctraj, cwr) = cols;
    let mut panels = Vec::new();
    for key in data.keys_in("trajectory_r.csv") {
        // Per seed, the cell's matrix; the panel is their mean.
        let mut per_seed: BTreeMap<&str, Vec<(i64, &str, &str, f64)>> = BTreeMap::new();
        for r in t.rows.iter().filter(|r| key_of(&r[0], &r[1]) == key) {
            if let (Ok(seg), Ok(v)) = (r[cseg].parse::<i64>(), r[cwr].parse::<f64>()) {
                per_seed.entry(r[2].as_str()).or_default().push((seg, &r[cafter], &r[ctraj], v));
            }
        }
        let matrices: Vec<_> = per_seed.values().map(|c| crate::metrics::trajectory_matrix(c)).collect();
        let Some((order, _)) = matrices.first() else { continue };
        let n = order.len();
        if n < 2 {
            continue;
        }
        let mut values = vec![f64::NAN; n * n];
        for (i, j) in (0..n).flat_map(|i| (0..=i).map(move |j| (i, j))) {
            let v: Vec<f64> =
                matrices.iter().filter_map(|(_, m)| (m.size() == n).then(|| m.get(i, j)).flatten()).collect();
            if !v.is_empty() {
                values[i * n + j] = v.iter().sum::<f64>() / v.len() as f64;
            }
        }
        panels.push(Panel {
            title: key.clone(),
            x_label: "trajectory (stream order)".into(),
            y_label: "after trajectory".into(),
            kind: PanelKind::Heatmap { rows: n, cols: n, values, range: (0.0, 1.0), annotate: n <= 8, names: None },
        });
    }
    if panels.is_empty() {
        return None;
    }
    Some(Chart {
        title: format!(
            "{}: trajectory-level R matrix (seen split, mean over seeds){tag}: WR, rows after each trajectory",
            data.name
        ),
        columns: panels.len().min(4),
        panel_size: (320, 320),
        legend: Vec::new(),
        panels,
    })
}

/// The domain-level R matrix of every method variant (`r_matrix.csv`, test split), mean
/// over seeds, one annotated panel each: row i after training through the i-th domain,
/// column j the WR on domain j.
pub(super) fn r_matrix_figure(data: &RunData, tag: &str) -> Option<Chart> {
    let t = data.table("r_matrix.csv")?;
    let (cs, ca, ce, cw) = (t.col("split")?, t.col("after_domain")?, t.col("eval_domain")?, t.col("wr")?);
    let n = data.domains.len();
    let at = |d: &str| data.domains.iter().position(|x| x == d);
    let mut panels = Vec::new();
    for key in data.keys_in("r_matrix.csv") {
        let mut cells: BTreeMap<(usize, usize), Vec<f64>> = BTreeMap::new();
        for r in t.rows.iter().filter(|r| r[cs] == "test" && key_of(&r[0], &r[1]) == key) {
            if let (Some(i), Some(j), Ok(v)) = (at(&r[ca]), at(&r[ce]), r[cw].parse::<f64>()) {
                cells.entry((i, j)).or_default().push(v);
            }
        }
        if cells.is_empty() {
            continue;
        }
        let mut values = vec![f64::NAN; n * n];
        for ((i, j), v) in &cells {
            values[i * n + j] = mean_std(v).0;
        }
        panels.push(Panel {
            title: key.clone(),
            x_label: "eval domain".into(),
            y_label: "after domain".into(),
            kind: PanelKind::Heatmap {
                rows: n,
                cols: n,
                values,
                range: (0.0, 1.0),
                annotate: n <= 8,
                names: Some((data.domains.clone(), data.domains.clone())),
            },
        });
    }
    if panels.is_empty() {
        return None;
    }
    Some(Chart {
        title: format!("{}: R matrix per method (test split, mean over seeds){tag}", data.name),
        columns: panels.len().min(5),
        panel_size: (300, 300),
        legend: Vec::new(),
        panels,
    })
}

/// Per method variant (the default lines of the run), mean ± std over seeds of two of
/// `continual_metrics.csv`'s metrics on `split`.
fn metric_marks(data: &RunData, split: &str, x: &str, y: &str) -> Vec<chart::Mark> {
    let Some(t) = data.table("continual_metrics.csv") else { return Vec::new() };
    let (Some(cs), Some(cm), Some(cv)) = (t.col("split"), t.col("metric"), t.col("value")) else { return Vec::new() };
    let mut per: BTreeMap<String, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for r in t.rows.iter().filter(|r| r[cs] == split) {
        let Ok(v) = r[cv].parse::<f64>() else { continue };
        let e = per.entry(key_of(&r[0], &r[1])).or_default();
        if r[cm] == x {
            e.0.push(v);
        } else if r[cm] == y {
            e.1.push(v);
        }
    }
    let keys = keys_for(&data.keys_in("continual_metrics.csv"), Lines::Defaults);
    keys.iter()
        .filter_map(|k| {
            let (xs, ys) = per.get(k)?;
            if xs.is_empty() || ys.is_empty() {
                return None;
            }
            let ((mx, sx), (my, sy)) = (mean_std(xs), mean_std(ys));
            Some(chart::Mark {
                label: k.clone(),
                look: look_of(k),
                x: mx,
                x_err: sx.unwrap_or(0.0),
                y: my,
                y_err: sy.unwrap_or(0.0),
            })
        })
        .collect()
}

/// A range around `v` (with their error bars), padded by a tenth and at least `min_span`.
fn padded(v: impl Iterator<Item = (f64, f64)>, min_span: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (m, e) in v {
        lo = lo.min(m - e);
        hi = hi.max(m + e);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.1).max((min_span - (hi - lo)).max(0.0) / 2.0).max(0.01);
    (lo - pad, hi + pad)
}

/// The summary scatter: ACC against forgetting per method (mean ± std over seeds), on the
/// test and the seen split; a method up and to the left keeps what it learned.
pub(super) fn acc_forgetting_figure(data: &RunData, tag: &str) -> Option<Chart> {
    let mut panels = Vec::new();
    for split in ["test", "seen"] {
        let marks = metric_marks(data, split, "forgetting", "acc");
        if marks.len() < 2 {
            continue;
        }
        let x_range = padded(marks.iter().map(|m| (m.x, m.x_err)), 0.2);
        let y_range = padded(marks.iter().map(|m| (m.y, m.y_err)), 0.2);
        panels.push(Panel {
            title: format!("{split} split"),
            x_label: "forgetting (mean drop from the best WR)".into(),
            y_label: "ACC (mean final WR)".into(),
            kind: PanelKind::Points { marks, x_range, y_range },
        });
    }
    if panels.is_empty() {
        return None;
    }
    Some(Chart {
        title: format!("{}: ACC against forgetting, mean ± std over seeds{tag}", data.name),
        columns: 2,
        panel_size: (620, 460),
        legend: Vec::new(),
        panels,
    })
}

/// Recall levels of the precision–recall curves.
const PR_GRID: usize = 50;

/// One evaluation's precision–recall curve from its queries' top-1 score and correctness
/// (queries with a positive only; a query is accepted when its top-1 score is at least the
/// threshold): the interpolated precision at recall r/PR_GRID (the best precision at that
/// recall or more; none past the highest recall reached, where the curve ends) and the
/// average precision, Σ over the correct accepted queries of the precision at their rank /
/// the number of queries.
pub(super) fn precision_recall(mut queries: Vec<(f64, bool)>) -> Option<(Vec<Option<f64>>, f64)> {
    let n = queries.len();
    if n == 0 {
        return None;
    }
    queries.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut ap) = (0usize, 0.0);
    let mut pts = Vec::with_capacity(n);
    for (k, (_, ok)) in queries.iter().enumerate() {
        if *ok {
            tp += 1;
            ap += tp as f64 / (k + 1) as f64;
        }
        pts.push((tp as f64 / n as f64, tp as f64 / (k + 1) as f64));
    }
    let grid = (0..=PR_GRID)
        .map(|g| {
            let r = g as f64 / PR_GRID as f64;
            pts.iter().filter(|p| p.0 >= r - 1e-12).map(|p| p.1).reduce(f64::max)
        })
        .collect();
    Some((grid, ap / n as f64))
}

/// The last evaluation of every (method key, seed) in `queries.csv`, per domain: its
/// queries with a positive, as (top-1 score, correct).
type FinalQueries = BTreeMap<String, BTreeMap<String, BTreeMap<String, Vec<(f64, bool)>>>>;

fn final_queries(data: &RunData) -> Option<FinalQueries> {
    let t = data.table("queries.csv")?;
    let (ce, cd, csc, cc, cs) =
        (t.col("epoch")?, t.col("eval_domain")?, t.col("scored")?, t.col("correct")?, t.col("top1_score")?);
    let mut last: BTreeMap<(String, String), i64> = BTreeMap::new();
    for r in &t.rows {
        if let Ok(e) = r[ce].parse::<i64>() {
            let l = last.entry((key_of(&r[0], &r[1]), r[2].clone())).or_insert(e);
            *l = (*l).max(e);
        }
    }
    let mut out: FinalQueries = BTreeMap::new();
    for r in &t.rows {
        let key = key_of(&r[0], &r[1]);
        let (Ok(e), Ok(score)) = (r[ce].parse::<i64>(), r[cs].parse::<f64>()) else { continue };
        if r[csc] != "1" || last.get(&(key.clone(), r[2].clone())) != Some(&e) || !score.is_finite() {
            continue;
        }
        out.entry(key)
            .or_default()
            .entry(r[2].clone())
            .or_default()
            .entry(r[cd].clone())
            .or_default()
            .push((score, r[cc] == "1"));
    }
    (!out.is_empty()).then_some(out)
}

/// Precision–recall curves per domain after the last domain (test split, mean over the
/// seeds whose queries the run holds), and the table of AUC-PR (average precision), mean
/// ± std over those seeds.
pub(super) fn pr_figure(data: &RunData, tag: &str) -> Option<(Chart, Table)> {
    let q = final_queries(data)?;
    let keys: Vec<String> =
        keys_for(&data.keys_in("queries.csv"), Lines::Defaults).into_iter().filter(|k| q.contains_key(k)).collect();
    let mut per: BTreeMap<String, BTreeMap<String, Samples>> = BTreeMap::new();
    let mut ap: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    let mut seeds_of: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for k in &keys {
        for (seed, domains) in &q[k] {
            for (d, qs) in domains {
                let Some((grid, a)) = precision_recall(qs.clone()) else { continue };
                ap.entry((k.clone(), d.clone())).or_default().push(a);
                seeds_of.entry(k.clone()).or_default().insert(seed.clone());
                let s = per.entry(k.clone()).or_default().entry(d.clone()).or_default();
                s.extend(
                    grid.iter().enumerate().filter_map(|(g, p)| Some((seed.clone(), g as f64 / PR_GRID as f64, (*p)?))),
                );
            }
        }
    }
    if per.is_empty() {
        return None;
    }
    let title =
        format!("{}: precision–recall after the last domain, test split (top-1 score thresholds){tag}", data.name);
    let mut chart =
        domain_chart(data, &per, &keys, ("recall", "precision"), (0.0, 1.0), &[], title, DomainPanels::Domains);
    chart.columns = data.domains.len().min(4);
    let mut header = vec!["method".to_string(), "seeds".to_string()];
    header.extend(data.domains.iter().map(|d| format!("AUC-PR {d}")));
    let rows = keys
        .iter()
        .map(|k| {
            let mut row = vec![k.clone(), seeds_of.get(k).map_or(0, |s| s.len()).to_string()];
            for d in &data.domains {
                row.push(match ap.get(&(k.clone(), d.clone())).map(|v| mean_std(v)) {
                    Some((m, Some(s))) => format!("{m:.3} ± {s:.3}"),
                    Some((m, None)) => format!("{m:.3}"),
                    None => "—".into(),
                });
            }
            row
        })
        .collect();
    let caption = format!(
        "{}: area under the precision–recall curve (average precision over the queries with a positive, accepted by their top-1 score) after the last domain, test split{tag}; mean ± std over the seeds whose per-query rows the run holds",
        data.name
    );
    Some((chart, Table { caption, header, rows }))
}

/// Methods of the hero figure, in drawing order: the training-free floor, naive
/// fine-tuning, a continual baseline, the positive control, BioSLAM and the upper bound.
const HERO: &[&str] = &["raw", "finetune", "si", "er", "bioslam", "joint"];

/// The figure for a first look: mean test WR over domains against the epoch for at most
/// six methods that tell the story ([`HERO`]), readable at about 900 pixels wide.
pub(super) fn hero_figure(data: &RunData, tag: &str) -> Option<Chart> {
    let per = by_key_domain(data, "curves.csv", "test", "epoch", "wr")?;
    let keys: Vec<String> = HERO.iter().map(|k| k.to_string()).filter(|k| per.contains_key(k)).collect();
    if keys.len() < 2 {
        return None;
    }
    let max_epoch = per.values().flat_map(|d| d.values().flatten()).map(|s| s.1).fold(0.0, f64::max).max(1.0);
    let title = format!("{}: mean test WR over the domains{tag}", data.name);
    let mut chart = domain_chart(
        data,
        &per,
        &keys,
        ("epoch", "mean weighted recall"),
        (0.0, max_epoch),
        &domain_switches(data),
        title,
        DomainPanels::Mean,
    );
    chart.panels[0].title = "mean over domains; grey rules: domain switches".into();
    chart.columns = 1;
    chart.panel_size = (640, 420);
    Some(chart)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a line give its direction (larger component positive), from any angle
    /// and offset; a scatter wider than 1 % across, a single place or nothing give none.
    #[test]
    fn a_route_along_one_line_has_a_direction() {
        let on_x: Vec<(f64, f64)> = (0..50).map(|i| (600.0 + 3.0 * i as f64, 0.0)).collect();
        assert_eq!(route_direction(on_x.iter().copied()), Some((1.0, 0.0)));
        let on_y: Vec<(f64, f64)> = (0..50).map(|i| (-4.0, 100.0 - 2.0 * i as f64)).collect();
        assert_eq!(route_direction(on_y.iter().copied()), Some((0.0, 1.0)));
        for deg in [10.0f64, 45.0, 100.0, 200.0, 300.0] {
            let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
            let line: Vec<(f64, f64)> = (0..30).map(|i| (5.0 + c * i as f64, -7.0 + s * i as f64)).collect();
            let (ux, uy) = route_direction(line.into_iter()).unwrap();
            assert!((ux * ux + uy * uy - 1.0).abs() < 1e-9 && (ux * s - uy * c).abs() < 1e-9, "{deg}°: ({ux}, {uy})");
            assert!(ux.abs().max(uy.abs()) == ux.max(uy), "{deg}°: larger component positive");
        }
        // 2 % across (standard deviations): a map, not a route.
        let wide: Vec<(f64, f64)> = (0..100).map(|i| (i as f64, if i % 2 == 0 { 0.58 } else { -0.58 })).collect();
        assert_eq!(route_direction(wide.into_iter()), None);
        assert_eq!(route_direction([(1.0, 2.0), (1.0, 2.0)].into_iter()), None);
        assert_eq!(route_direction(std::iter::empty()), None);
    }

    /// One method's queries over two domains: a route along x (y = 0) or a 2-D layout.
    fn queries_run(y_of: impl Fn(f64) -> f64) -> RunData {
        let header = "method,variant,seed,after_domain,eval_domain,x,y,scored,confidence";
        let mut rows = Vec::new();
        for (k, stage) in ["none", "a", "b"].iter().enumerate() {
            for d in ["a", "b"] {
                for i in 0..5 {
                    let x = if d == "a" { 100.0 } else { 200.0 } + 10.0 * i as f64;
                    let v = 0.9 - 0.1 * k as f64 - 0.01 * i as f64;
                    rows.push(format!("finetune,default,0,{stage},{d},{x},{},1,{v}", y_of(x)));
                }
            }
        }
        // An unscored query is not drawn.
        rows.push("finetune,default,0,a,a,500,0,0,0.1".into());
        super::super::data::test_run(&["a", "b"], 1, &[("finetune", "finetune")], "queries.csv", header, &rows)
    }

    /// Queries along one line are drawn as cosine against position, every panel on the
    /// figure's cosine range (0.66–0.90, padded by 5 % of 0.24); a 2-D layout stays a top-down map.
    #[test]
    fn confidence_of_a_route_is_drawn_against_its_position() {
        let chart = confidence_figure(&queries_run(|_| 0.0), "finetune", 0, "").unwrap();
        assert_eq!(chart.panels.len(), 6, "untrained, after a, after b × a, b");
        let p = &chart.panels[2];
        assert_eq!((p.title.as_str(), p.x_label.as_str()), ("after a: a", "position along the route (m)"));
        let PanelKind::ValueMap { points, y_range: Some((y0, y1)), .. } = &p.kind else { panic!("a route panel") };
        assert_eq!(points.len(), 5, "the unscored query is left out");
        assert_eq!(points[1], (110.0, 0.79, 0.79));
        assert!((y0 - (0.66 - 0.012)).abs() < 1e-9 && (y1 - (0.9 + 0.012)).abs() < 1e-9, "{y0} {y1}");

        let chart = confidence_figure(&queries_run(|x| (x * 0.37).sin() * 40.0), "finetune", 0, "").unwrap();
        let p = &chart.panels[2];
        assert_eq!((p.x_label.as_str(), p.y_label.as_str()), ("x (m)", "y (m)"));
        let PanelKind::ValueMap { points, y_range: None, .. } = &p.kind else { panic!("a map panel") };
        assert_eq!(points[0], (100.0, (100.0f64 * 0.37).sin() * 40.0, 0.8));
    }

    /// Facets: the fewest pieces of at most 8 lines, as even as they go.
    #[test]
    fn facets_are_cut_into_even_pieces() {
        let sizes = |n| even_pieces(n, 8).iter().map(|r| r.len()).collect::<Vec<_>>();
        assert_eq!(sizes(9), [5, 4]);
        assert_eq!(sizes(8), [8]);
        assert_eq!(sizes(16), [8, 8]);
        assert_eq!(sizes(17), [6, 6, 5]);
        assert!(sizes(0).is_empty());
        assert_eq!(even_pieces(9, 8), [0..5, 5..9]);
    }

    /// Four queries by falling top-1 score: right, wrong, right, wrong. Average precision
    /// (1/1 + 2/3) / 4; the interpolated precision is 1 up to recall 1/4, 2/3 up to 1/2, and
    /// the curve ends there (half the queries are never right).
    #[test]
    fn precision_recall_by_hand() {
        let q = vec![(0.6, false), (0.9, true), (0.7, true), (0.8, false)];
        let (grid, ap) = precision_recall(q).unwrap();
        assert!((ap - (1.0 + 2.0 / 3.0) / 4.0).abs() < 1e-12, "{ap}");
        assert_eq!(grid.len(), PR_GRID + 1);
        let at = |r: f64| grid[(r * PR_GRID as f64).round() as usize];
        assert_eq!(at(0.0), Some(1.0));
        assert_eq!(at(0.24), Some(1.0));
        assert!((at(0.26).unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert!((at(0.5).unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(at(0.52), None);
        assert!(grid.windows(2).all(|w| w[1].is_none() || w[0] >= w[1]), "non-increasing: {grid:?}");
        // Every query right: precision 1 at every recall, AP 1; none: AP 0, no curve.
        let (g, ap) = precision_recall(vec![(0.3, true), (0.1, true)]).unwrap();
        assert_eq!((ap, g.iter().all(|p| *p == Some(1.0))), (1.0, true));
        let (g, ap) = precision_recall(vec![(0.3, false)]).unwrap();
        assert_eq!(ap, 0.0);
        assert_eq!(g[0], Some(0.0));
        assert!(g[1..].iter().all(Option::is_none));
        assert!(precision_recall(Vec::new()).is_none());
    }

    #[test]
    fn padded_ranges_hold_the_error_bars() {
        let (lo, hi) = padded([(0.5, 0.1), (0.8, 0.0)].into_iter(), 0.2);
        assert!(lo < 0.4 && hi > 0.8 && hi - lo >= 0.2, "{lo} {hi}");
        assert_eq!(padded(std::iter::empty(), 0.2), (0.0, 1.0));
    }
}
