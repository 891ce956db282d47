//! A run directory read for the report: its CSVs, protocol facts and per-method looks, and
//! the statistics over seeds every figure and table uses.
use super::chart::{Dash, Look, Marker};
use crate::error::{Error, Result};
use crate::metrics::mean_std;
use crate::rundir::{read_csv, Csv};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
// A row's `label/variant` key: the one naming rule, `protocol::variant_key`.
use crate::protocol::variant_key as key_of;

const fn look(r: u8, g: u8, b: u8, dash: Dash, marker: Marker) -> Look {
    Look { color: plotters::style::RGBColor(r, g, b), dash, marker }
}

/// The look of every method the harness ships and of BioSLAM's ablations. Each method has
/// a colour of its own across every figure of a report (the eight Okabe–Ito colours for
/// the learned methods, a neutral grey for the positive control `er`, six further
/// colour-blind-distinguishable colours from Paul Tol's palettes for the training-free
/// baselines), and the stroke has one meaning each: solid a learned method, dashed a
/// training-free one, dotted a variant drawn next to its method (the ablations, in colours
/// other than BioSLAM's blue). Every look of the table is distinct.
pub(super) const KNOWN: &[(&str, Look)] = &[
    ("bioslam", look(0, 114, 178, Dash::Solid, Marker::Circle)),
    ("finetune", look(230, 159, 0, Dash::Solid, Marker::Square)),
    ("joint", look(0, 158, 115, Dash::Solid, Marker::Triangle)),
    ("si", look(213, 94, 0, Dash::Solid, Marker::Diamond)),
    ("ewc", look(86, 180, 233, Dash::Solid, Marker::Circle)),
    ("gr", look(204, 121, 167, Dash::Solid, Marker::Square)),
    ("netvlad", look(0, 0, 0, Dash::Solid, Marker::Triangle)),
    ("regionvlad", look(181, 160, 0, Dash::Solid, Marker::Diamond)),
    ("er", look(110, 110, 110, Dash::Solid, Marker::Cross)),
    ("bow", look(136, 34, 85, Dash::Dashed, Marker::Circle)),
    ("cohog", look(68, 170, 153, Dash::Dashed, Marker::Square)),
    ("scan-context", look(153, 153, 51, Dash::Dashed, Marker::Triangle)),
    ("raw", look(51, 34, 136, Dash::Dashed, Marker::Diamond)),
    ("row-fft", look(140, 86, 75, Dash::Dashed, Marker::Circle)),
    ("sh-spectrum", look(170, 68, 153, Dash::Dashed, Marker::Square)),
    ("bioslam/no-rex", look(230, 159, 0, Dash::Dotted, Marker::Square)),
    ("bioslam/no-rin", look(0, 158, 115, Dash::Dotted, Marker::Triangle)),
    ("bioslam/no-cluster", look(213, 94, 0, Dash::Dotted, Marker::Diamond)),
    ("bioslam/no-decay", look(204, 121, 167, Dash::Dotted, Marker::Cross)),
    ("bioslam/no-replay", look(0, 0, 0, Dash::Dotted, Marker::Circle)),
];

/// Looks from [`Look::nth`] past every index of [`KNOWN`]: where unknown keys' looks start.
const FIRST_FREE_LOOK: usize = 21;

/// Whether a run's numbers are synthetic: a built-in world (by the dataset entry's kind, or
/// its name when the kind is unknown) or a miniature copy of a real layout.
pub(crate) fn synthetic_dataset(name: &str, kind: &str, miniature: bool) -> bool {
    let k = if kind.is_empty() { name } else { kind };
    k.starts_with("synthetic") || k.starts_with("toy") || miniature
}

/// Look (colour, stroke, marker) of a method variant key (`label` or `label/variant`):
/// its entry in [`KNOWN`], else a stable hash, picks one of [`Look::nth`]'s looks, so a
/// method looks the same in every figure and the known ones pairwise differ.
pub fn look_of(key: &str) -> Look {
    match KNOWN.iter().find(|(k, _)| *k == key) {
        Some((_, l)) => *l,
        None => {
            // FNV-1a: stable across runs and platforms.
            let h = key.bytes().fold(0xcbf29ce484222325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100000001b3));
            Look::nth(FIRST_FREE_LOOK + (h % 24) as usize)
        }
    }
}

/// A run directory, read.
pub struct RunData {
    pub dir: PathBuf,
    pub name: String,
    pub dataset: String,
    pub dataset_kind: String,
    /// The dataset entry says `miniature = true` (written by `bench mini`: synthetic).
    pub dataset_miniature: bool,
    pub domains: Vec<String>,
    pub segments: usize,
    pub epochs_per_segment: u64,
    /// Method variant keys in protocol order, with their method kind.
    pub methods: Vec<(String, String)>,
    pub seeds: Vec<i64>,
    pub aggregate_of: usize,
    /// Git revisions of the binaries that computed the results (see `RunRecord::revisions`).
    pub revisions: Vec<String>,
    /// Seed-independent method variants whose rows for other seeds are copies of one
    /// cell's (`run.toml`'s `seed_independent`), with that cell's seed.
    pub seed_independent: (Vec<String>, Option<i64>),
    /// Methods the protocol leaves out, with the reason (`not_run`).
    pub not_run: Vec<(String, String)>,
    pub(super) tables: BTreeMap<&'static str, Csv>,
}

/// The run CSVs the report reads (of `rundir::RUN_CSVS`; not `losses.csv`).
pub(super) const CSVS: &[&str] = &[
    "queries.csv",
    "pca.csv",
    "curves.csv",
    "recall_at_k.csv",
    "r_matrix.csv",
    "trajectory_r.csv",
    "continual_metrics.csv",
    "train.csv",
    "memory.csv",
    "timings.csv",
    "resources.csv",
];

/// A run of two segments and seed 0 holding one CSV table (`header` and comma-separated
/// `rows`), for the report's unit tests: `domains`, `epochs_per_segment`, the (key, kind)
/// of its methods.
#[cfg(test)]
pub(super) fn test_run<S: AsRef<str>>(
    domains: &[&str],
    epochs_per_segment: u64,
    methods: &[(&str, &str)],
    table: &'static str,
    header: &str,
    rows: &[S],
) -> RunData {
    let csv = Csv {
        header: header.split(',').map(String::from).collect(),
        rows: rows.iter().map(|r| r.as_ref().split(',').map(String::from).collect()).collect(),
    };
    RunData {
        dir: PathBuf::from("."),
        name: "t".into(),
        dataset: "d".into(),
        dataset_kind: "synthetic".into(),
        dataset_miniature: false,
        domains: domains.iter().map(|d| d.to_string()).collect(),
        segments: 2,
        epochs_per_segment,
        methods: methods.iter().map(|(k, m)| (k.to_string(), m.to_string())).collect(),
        seeds: vec![0],
        revisions: Vec::new(),
        seed_independent: (Vec::new(), None),
        not_run: Vec::new(),
        aggregate_of: 0,
        tables: BTreeMap::from([(table, csv)]),
    }
}

impl RunData {
    pub fn load(dir: &Path) -> Result<RunData> {
        let rec = crate::rundir::RunRecord::load(dir)?;
        let p = &rec.protocol;
        let s = |t: &toml::Table, k: &str| t.get(k).and_then(|v| v.as_str()).unwrap_or("").to_string();
        let domains: Vec<String> = p
            .get("domains")
            .and_then(|v| v.as_array())
            .map(|a| a.iter().filter_map(|v| v.as_str().map(String::from)).collect())
            .unwrap_or_default();
        if domains.is_empty() {
            return Err(Error::Run { path: dir.join("run.toml"), message: "the protocol names no domains".into() });
        }
        let methods = rec
            .methods()
            .into_iter()
            .map(|((label, variant), body)| {
                (key_of(&label, &variant), body.get("kind").and_then(|v| v.as_str()).unwrap_or("").to_string())
            })
            .collect();
        let mut tables = BTreeMap::new();
        for &name in CSVS {
            let path = dir.join(name);
            if crate::rundir::stored(&path).is_some() {
                tables.insert(name, read_csv(&path)?);
            }
        }
        if !tables.contains_key("curves.csv") {
            return Err(Error::Run { path: dir.into(), message: "no curves.csv: nothing to report".into() });
        }
        Ok(RunData {
            dir: dir.to_path_buf(),
            name: s(p, "name"),
            dataset: s(p, "dataset"),
            dataset_kind: s(&rec.dataset, "kind"),
            dataset_miniature: rec.dataset.get("miniature").and_then(|v| v.as_bool()).unwrap_or(false),
            domains,
            segments: rec.run.get("segments").and_then(|v| v.as_integer()).unwrap_or(0).max(0) as usize,
            epochs_per_segment: p.get("epochs_per_segment").and_then(|v| v.as_integer()).unwrap_or(0).max(0) as u64,
            methods,
            seeds: rec.seeds(),
            aggregate_of: rec.sources,
            revisions: rec.revisions.clone(),
            seed_independent: (
                rec.run
                    .get("seed_independent")
                    .and_then(|v| v.as_array())
                    .map(|a| a.iter().filter_map(|v| v.as_str().map(String::from)).collect())
                    .unwrap_or_default(),
                rec.run.get("seed_independent_source").and_then(|v| v.as_integer()),
            ),
            not_run: p
                .get("not_run")
                .and_then(|v| v.as_table())
                .map(|t| t.iter().map(|(k, v)| (k.clone(), v.as_str().unwrap_or("").to_string())).collect())
                .unwrap_or_default(),
            tables,
        })
    }

    /// Whether the data comes from a built-in world (every result is then synthetic).
    pub fn synthetic(&self) -> bool {
        synthetic_dataset(&self.dataset, &self.dataset_kind, self.dataset_miniature)
    }

    pub(super) fn table(&self, name: &str) -> Option<&Csv> {
        self.tables.get(name)
    }

    /// Method keys that have rows in `table`, in protocol order (then any others).
    pub(super) fn keys_in(&self, table: &str) -> Vec<String> {
        let Some(t) = self.table(table) else { return Vec::new() };
        let mut present: Vec<String> = Vec::new();
        for r in &t.rows {
            let k = key_of(&r[0], &r[1]);
            if !present.contains(&k) {
                present.push(k);
            }
        }
        let mut out: Vec<String> =
            self.methods.iter().map(|(k, _)| k.clone()).filter(|k| present.contains(k)).collect();
        let rest: Vec<String> = present.into_iter().filter(|k| !out.contains(k)).collect();
        out.extend(rest);
        out
    }

    pub(super) fn kind_of(&self, key: &str) -> String {
        self.methods
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, kind)| kind.clone())
            .unwrap_or_else(|| key.split('/').next().unwrap_or(key).to_string())
    }
}

/// (seed, x, y) samples of one line.
pub(super) type Samples = Vec<(String, f64, f64)>;

/// A line's points and its band (x, low, high).
pub(super) type Stats = (Vec<(f64, f64)>, Vec<(f64, f64, f64)>);

/// Mean ± std over seeds per x from (seed, x, y) samples, x ascending.
pub(super) fn series_stats(samples: &[(String, f64, f64)]) -> Stats {
    let mut by_x: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
    for (_, x, y) in samples {
        by_x.entry((x * 1e6).round() as i64).or_default().push(*y);
    }
    let mut points = Vec::new();
    let mut band = Vec::new();
    let mut all_have_std = true;
    for (x, ys) in &by_x {
        let x = *x as f64 / 1e6;
        let (m, s) = mean_std(ys);
        points.push((x, m));
        match s {
            Some(s) => band.push((x, m - s, m + s)),
            None => all_have_std = false,
        }
    }
    if !all_have_std {
        band.clear();
    }
    (points, band)
}

pub(super) fn fmt_stat(v: &[f64], digits: usize) -> String {
    if v.is_empty() {
        return "–".into();
    }
    match mean_std(v) {
        (m, Some(s)) => format!("{m:.digits$} ± {s:.digits$}"),
        (m, None) => format!("{m:.digits$}"),
    }
}

/// Final test WR per seed: key → domain → seed → wr (after the last domain).
pub(super) fn final_wr(data: &RunData) -> BTreeMap<String, BTreeMap<String, Vec<f64>>> {
    let mut out: BTreeMap<String, BTreeMap<String, Vec<f64>>> = BTreeMap::new();
    let Some(t) = data.table("r_matrix.csv") else { return out };
    let (Some(cs), Some(ca), Some(ce), Some(cw)) =
        (t.col("split"), t.col("after_domain"), t.col("eval_domain"), t.col("wr"))
    else {
        return out;
    };
    let last = data.domains.last().cloned().unwrap_or_default();
    for r in t.rows.iter().filter(|r| r[cs] == "test" && r[ca] == last) {
        if let Ok(v) = r[cw].parse::<f64>() {
            out.entry(key_of(&r[0], &r[1])).or_default().entry(r[ce].clone()).or_default().push(v);
        }
    }
    out
}

/// Domains after which views were recorded: `none` (untrained) and each domain.
pub(super) fn view_stages(data: &RunData) -> Vec<String> {
    let mut v = vec!["none".to_string()];
    v.extend(data.domains.iter().cloned());
    v
}

/// A dense similarity matrix written by the runner (first column: reference frame ids).
pub(super) fn read_matrix(path: &Path) -> Option<(usize, usize, Vec<f64>)> {
    let mut r = csv::Reader::from_reader(crate::rundir::open_stored(path).ok()?);
    let cols = r.headers().ok()?.len().checked_sub(1)?;
    let mut values = Vec::new();
    let mut rows = 0;
    for rec in r.records() {
        let rec = rec.ok()?;
        if rec.len() != cols + 1 {
            return None;
        }
        values.extend(rec.iter().skip(1).map(|v| v.parse::<f64>().unwrap_or(f64::NAN)));
        rows += 1;
    }
    (rows > 0 && cols > 0).then_some((rows, cols, values))
}

/// Per (method key, seed): the most cells that ran at once in the cell's process
/// (`resources.csv`'s `concurrent_cells`; absent in runs recorded before it).
pub(super) fn concurrency(data: &RunData) -> BTreeMap<(String, String), usize> {
    let mut out = BTreeMap::new();
    if let Some(t) = data.table("resources.csv") {
        if let Some(c) = t.col("concurrent_cells") {
            for r in &t.rows {
                if let Ok(n) = r[c].parse::<usize>() {
                    out.insert((key_of(&r[0], &r[1]), r[2].clone()), n);
                }
            }
        }
    }
    out
}

/// Which seeds of a method the run-time breakdown averages: those whose cell ran alone in
/// its process when there is one, else all of them; `true` when the ones used include a
/// cell that ran with others (their times hold the other cells' contention).
pub(super) fn timed_seeds<'a>(
    key: &str,
    seeds: impl Iterator<Item = &'a String>,
    conc: &BTreeMap<(String, String), usize>,
) -> (Vec<String>, bool) {
    let all: Vec<String> = seeds.cloned().collect();
    let of = |s: &String| conc.get(&(key.to_string(), s.clone())).copied();
    let alone: Vec<String> = all.iter().filter(|s| of(s) == Some(1)).cloned().collect();
    if alone.is_empty() {
        let shared = all.iter().any(|s| of(s).is_some_and(|n| n > 1));
        (all, shared)
    } else {
        (alone, false)
    }
}

/// Per method key: per seed, the mean over domains of the final test WR and of recall@1.
pub(super) type FinalMeans = BTreeMap<String, (Vec<f64>, Vec<f64>)>;

pub(super) fn final_means(data: &RunData) -> FinalMeans {
    let mut out: BTreeMap<String, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for (k, per) in final_wr(data) {
        let n = per.values().map(|v| v.len()).min().unwrap_or(0);
        if per.len() == data.domains.len() {
            out.entry(k).or_default().0 =
                (0..n).map(|s| per.values().map(|v| v[s]).sum::<f64>() / per.len() as f64).collect();
        }
    }
    if let Some(t) = data.table("recall_at_k.csv") {
        if let (Some(cd), Some(cs), Some(ck), Some(cr)) =
            (t.col("eval_domain"), t.col("split"), t.col("k"), t.col("recall"))
        {
            // key → seed → (sum, domains)
            let mut acc: BTreeMap<String, BTreeMap<String, (f64, usize)>> = BTreeMap::new();
            for r in t.rows.iter().filter(|r| r[cs] == "test" && r[ck] == "1" && data.domains.contains(&r[cd])) {
                if let Ok(v) = r[cr].parse::<f64>() {
                    let e = acc.entry(key_of(&r[0], &r[1])).or_default().entry(r[2].clone()).or_insert((0.0, 0));
                    e.0 += v;
                    e.1 += 1;
                }
            }
            for (k, seeds) in acc {
                out.entry(k).or_default().1 =
                    seeds.values().filter(|(_, n)| *n == data.domains.len()).map(|(s, n)| s / *n as f64).collect();
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    fn rgb(k: &str) -> (u8, u8, u8) {
        let c = look_of(k).color;
        (c.0, c.1, c.2)
    }

    #[test]
    fn methods_that_share_a_panel_differ_in_colour_and_every_known_look_is_its_own() {
        // The panels of the report's curves: learned methods, training-free baselines, and
        // the BioSLAM variants next to the full method.
        let learned = ["bioslam", "finetune", "joint", "si", "ewc", "gr", "netvlad", "regionvlad", "er"];
        let free = ["bow", "cohog", "scan-context", "raw", "row-fft", "sh-spectrum"];
        let variants = [
            "bioslam",
            "bioslam/no-rex",
            "bioslam/no-rin",
            "bioslam/no-cluster",
            "bioslam/no-decay",
            "bioslam/no-replay",
        ];
        // Every method its own colour, across the learned and training-free panels alike.
        let all: Vec<&str> = learned.iter().chain(&free).copied().collect();
        for group in [&all[..], &variants[..]] {
            let colours: BTreeSet<_> = group.iter().map(|k| rgb(k)).collect();
            assert_eq!(colours.len(), group.len(), "{group:?} share a colour");
        }
        let looks: BTreeSet<_> = KNOWN.iter().map(|(k, _)| format!("{:?}", look_of(k))).collect();
        assert_eq!(looks.len(), KNOWN.len());
        // One meaning per stroke: solid learned, dashed training-free, dotted a variant.
        assert!(learned.iter().all(|k| look_of(k).dash == Dash::Solid));
        assert!(free.iter().all(|k| look_of(k).dash == Dash::Dashed));
        assert!(variants[1..].iter().all(|k| look_of(k).dash == Dash::Dotted));
        // An unknown key's look is stable and none of the known ones.
        assert_eq!(look_of("my-method/v2"), look_of("my-method/v2"));
        assert!(!looks.contains(&format!("{:?}", look_of("my-method/v2"))));
    }
}
