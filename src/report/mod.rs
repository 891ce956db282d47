//! `bench report <run-dir>`: every table and figure of the paper's experiments, drawn from
//! a run directory's CSVs alone (a run of `bench run` or an aggregate of `bench
//! aggregate`; no rerun). Writes `<run>/figures/*.png|svg`, `<run>/tables/*.md|tex` and
//! `<run>/report.md`.
//!
//! Statistics over seeds are computed here from the per-seed rows: a line is the mean over
//! the seeds holding the point, the band mean ± sample std when there are two or more.
//! Looks (colour, stroke, marker) are fixed per method variant (the order of [`KNOWN`],
//! then a stable hash), so a method looks the same in every figure of every report.
pub mod chart;
pub mod claims;
pub mod results;

use crate::error::{Error, Result};
use crate::metrics::mean_std;
use crate::output::write_atomic;
use crate::rundir::{read_csv, Csv};
use chart::{BarSeries, Chart, Look, Panel, PanelKind, Series, OKABE_ITO, PALETTE};
use plotters::style::RGBColor;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Method variants in colour order: the palette's first colours go to these.
const KNOWN: &[&str] = &[
    "bioslam",
    "finetune",
    "joint",
    "si",
    "ewc",
    "gr",
    "netvlad",
    "regionvlad",
    "bow",
    "cohog",
    "scan-context",
    "raw",
    "row-fft",
    "sh-spectrum",
    "bioslam/no-rex",
    "bioslam/no-rin",
    "bioslam/no-cluster",
    "bioslam/no-decay",
];

/// Whether a run's numbers are synthetic: a built-in world (by the dataset entry's kind, or
/// its name when the kind is unknown) or a miniature copy of a real layout.
pub(crate) fn synthetic_dataset(name: &str, kind: &str, miniature: bool) -> bool {
    let k = if kind.is_empty() { name } else { kind };
    k.starts_with("synthetic") || k.starts_with("toy") || miniature
}

/// Look (colour, stroke, marker) of a method variant key (`label` or `label/variant`):
/// the position in [`KNOWN`], else a stable hash, picks one of [`Look::nth`]'s looks, so a
/// method looks the same in every figure and the known ones pairwise differ.
pub fn look_of(key: &str) -> Look {
    match KNOWN.iter().position(|k| *k == key) {
        Some(i) => Look::nth(i),
        None => {
            // FNV-1a: stable across runs and platforms.
            let h = key.bytes().fold(0xcbf29ce484222325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100000001b3));
            Look::nth(KNOWN.len() + (h % 24) as usize)
        }
    }
}

// A row's `label/variant` key: the one naming rule, `protocol::variant_key`.
use crate::protocol::variant_key as key_of;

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
    tables: BTreeMap<&'static str, Csv>,
}

const CSVS: &[&str] = &[
    "queries.csv",
    "pca.csv",
    "curves.csv",
    "recall_at_k.csv",
    "r_matrix.csv",
    "continual_metrics.csv",
    "train.csv",
    "memory.csv",
    "timings.csv",
    "resources.csv",
];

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
            tables,
        })
    }

    /// Whether the data comes from a built-in world (every result is then synthetic).
    pub fn synthetic(&self) -> bool {
        synthetic_dataset(&self.dataset, &self.dataset_kind, self.dataset_miniature)
    }

    fn table(&self, name: &str) -> Option<&Csv> {
        self.tables.get(name)
    }

    /// Method keys that have rows in `table`, in protocol order (then any others).
    fn keys_in(&self, table: &str) -> Vec<String> {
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

    fn kind_of(&self, key: &str) -> String {
        self.methods
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, kind)| kind.clone())
            .unwrap_or_else(|| key.split('/').next().unwrap_or(key).to_string())
    }
}

/// (seed, x, y) samples of one line.
type Samples = Vec<(String, f64, f64)>;
/// A line's points and its band (x, low, high).
type Stats = (Vec<(f64, f64)>, Vec<(f64, f64, f64)>);

/// Mean ± std over seeds per x from (seed, x, y) samples, x ascending.
fn series_stats(samples: &[(String, f64, f64)]) -> Stats {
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

fn fmt_stat(v: &[f64], digits: usize) -> String {
    if v.is_empty() {
        return "–".into();
    }
    match mean_std(v) {
        (m, Some(s)) => format!("{m:.digits$} ± {s:.digits$}"),
        (m, None) => format!("{m:.digits$}"),
    }
}

/// A Markdown and a LaTeX (booktabs) rendering of one table.
struct Table {
    caption: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn markdown(&self) -> String {
        let mut s = format!("| {} |\n|{}|\n", self.header.join(" | "), vec!["---"; self.header.len()].join("|"));
        for r in &self.rows {
            s.push_str(&format!("| {} |\n", r.join(" | ")));
        }
        s
    }

    fn latex(&self) -> String {
        let esc = |t: &str| {
            t.replace('\\', "\\textbackslash{}")
                .replace('_', "\\_")
                .replace('%', "\\%")
                .replace('&', "\\&")
                .replace('#', "\\#")
                .replace('±', "$\\pm$")
                .replace('→', "$\\rightarrow$")
                .replace('–', "--")
        };
        let mut s = format!(
            "% {}\n\\begin{{table}}[t]\n\\centering\n\\caption{{{}}}\n\\begin{{tabular}}{{l{}}}\n\\toprule\n",
            "generated by `bench report`; needs \\usepackage{booktabs}",
            esc(&self.caption),
            "r".repeat(self.header.len().saturating_sub(1))
        );
        s.push_str(&format!(
            "{} \\\\\n\\midrule\n",
            self.header.iter().map(|h| esc(h)).collect::<Vec<_>>().join(" & ")
        ));
        for r in &self.rows {
            s.push_str(&format!("{} \\\\\n", r.iter().map(|c| esc(c)).collect::<Vec<_>>().join(" & ")));
        }
        s.push_str("\\bottomrule\n\\end{tabular}\n\\end{table}\n");
        s
    }
}

/// What [`report`] wrote.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    pub report: PathBuf,
    pub files: Vec<PathBuf>,
    /// Figures that could not be drawn, with the reason.
    pub missing: Vec<String>,
}

struct Writer<'a> {
    data: &'a RunData,
    files: Vec<PathBuf>,
    md: String,
    missing: Vec<String>,
}

impl Writer<'_> {
    fn figure(&mut self, chart: &Chart, name: &str, sentence: &str) -> Result<()> {
        self.files.extend(chart::save(chart, &self.data.dir.join("figures"), name)?);
        self.md.push_str(&format!(
            "![{}](figures/{name}.png)\n\n{sentence} ([SVG](figures/{name}.svg))\n\n",
            chart.title.replace('[', "(").replace(']', ")")
        ));
        Ok(())
    }

    fn table(&mut self, t: &Table, name: &str, sentence: &str) -> Result<()> {
        let dir = self.data.dir.join("tables");
        let (md, tex) = (dir.join(format!("{name}.md")), dir.join(format!("{name}.tex")));
        write_atomic(&md, t.markdown().as_bytes())?;
        write_atomic(&tex, t.latex().as_bytes())?;
        self.files.push(md);
        self.files.push(tex);
        self.md.push_str(&format!(
            "{sentence} ([Markdown](tables/{name}.md), [LaTeX](tables/{name}.tex))\n\n{}\n",
            t.markdown()
        ));
        Ok(())
    }
}

/// Draws every figure and table of the run in `dir` (see the module documentation).
pub fn report(dir: &Path) -> Result<ReportSummary> {
    let data = RunData::load(dir)?;
    let mut w = Writer { data: &data, files: Vec::new(), md: String::new(), missing: Vec::new() };
    let label = if data.dataset_miniature {
        format!(
            "**Synthetic data**: dataset `{}` is a miniature in the `{}` layout written by `bench mini`; these numbers check the plumbing, nothing more.",
            data.dataset, data.dataset_kind
        )
    } else if data.synthetic() {
        format!(
            "**Synthetic data**: dataset `{}` is a built-in synthetic world; these numbers are not the paper's real-data results.",
            data.dataset
        )
    } else {
        format!("Dataset `{}`.", data.dataset)
    };
    let seeds = data.seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ");
    w.md.push_str(&format!(
        "# Report: `{}`\n\n{label}\n\nStream: {} ({} segments × {} epochs); seeds: {seeds}{}. Weighted recall (WR) is the \
         recall@k curve's weighted mean (docs/methods.md, Metrics); lines are means over seeds, bands ± one sample standard \
         deviation when the run holds two or more seeds. Drawn by `bench report` from the CSVs of this directory.\n\n",
        data.name,
        data.domains.join(" → "),
        data.segments,
        data.epochs_per_segment,
        if data.aggregate_of > 0 { format!(" (aggregate of {} runs)", data.aggregate_of) } else { String::new() },
    ));
    let short: Vec<String> = data.revisions.iter().map(|r| format!("`{}`", crate::rundir::short_revision(r))).collect();
    match short.len() {
        0 => {}
        1 => w.md.push_str(&format!("Computed by the build of git revision {}.\n\n", short[0])),
        n => w.md.push_str(&format!(
            "**Computed by {n} different builds** (git revisions {}; `run.toml` lists each source's): results \
             of different builds may differ if a method changed between them.\n\n",
            short.join(", ")
        )),
    }
    if let (keys, Some(seed)) = &data.seed_independent {
        if !keys.is_empty() && data.seeds.len() > 1 {
            let list = keys.iter().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", ");
            w.md.push_str(&format!(
                "Seed-independent methods ({list}) ran once, for seed {seed}: their rows for the other seeds are \
                 copies of that cell (where a run held it), so their ± is 0 by construction, n = 1 in effect, and \
                 their run times are that one cell's.\n\n"
            ));
        }
    }
    let tag = if data.synthetic() { " (synthetic)" } else { "" };

    w.md.push_str("## Weighted recall over training\n\n");
    for split in ["test", "seen"] {
        if let Some(c) = wr_curves(&data, split, Lines::Defaults, tag) {
            let what = if split == "test" { "held-out test trajectories" } else { "the trajectories streamed so far" };
            w.figure(
                &c,
                &format!("wr_{split}"),
                &format!(
                    "WR on {what} of every domain after each evaluation, and their mean; dashed lines mark the \
                     domain switches. A drop after a switch is forgetting.{}",
                    if keys_for(&data.keys_in("curves.csv"), Lines::Variants).is_empty() {
                        ""
                    } else {
                        " Default variants only; the variants follow in the next figure."
                    }
                ),
            )?;
        }
        if let Some(c) = wr_curves(&data, split, Lines::Variants, tag) {
            w.figure(
                &c,
                &format!("wr_{split}_variants"),
                "The same for the variants of the run's methods (dashed lines, e.g. BioSLAM's ablations), next to \
                 their default variant (solid).",
            )?;
        }
    }
    w.md.push_str("## Final results\n\n");
    if let Some(t) = final_table(&data, tag) {
        w.table(
            &t,
            "final_wr",
            "Final WR per domain on the test split after the last domain, with ACC (mean final WR), BWT \
             (backward transfer: negative is forgetting), FWT (forward transfer over the untrained model), \
             forgetting (mean drop from the best WR), LA (learning accuracy, WR on each domain right after it) \
             and AUC (area under the mean-WR curve).",
        )?;
    } else {
        w.missing.push("final WR table: no r_matrix.csv or continual_metrics.csv".into());
    }
    if let Some(t) = claims_table(&data, tag) {
        w.table(
            &t,
            "claims",
            "The paper's claims judged by this run: per claim, the per-seed values of the two cells compared,              their per-seed difference (positive: what the claim says), its mean and 95 % Student t interval              over the shared seeds (paired by seed); holds when the interval lies above 0, does not hold when              below, inconclusive when it contains 0 or fewer than 3 seeds are shared.",
        )?;
    }
    if let Some(c) = recall_curves(&data, Lines::Defaults, tag) {
        w.figure(
            &c,
            "recall_at_k",
            "Recall@k (k = 1…K) on the test split after the last domain, per domain and averaged.",
        )?;
    } else {
        w.missing.push("recall@k figure: no recall_at_k.csv".into());
    }
    if let Some(c) = recall_curves(&data, Lines::Variants, tag) {
        w.figure(&c, "recall_at_k_variants", "The same for the variants of the run's methods, next to their default.")?;
    }
    w.md.push_str("## Ablations\n\n");
    match ablation(&data, tag) {
        Some(c) => w.figure(
            &c,
            "ablation",
            "Final test WR of BioSLAM and its ablations (paper §VII-C): without external reward, without internal \
             reward, without clustering, without decay. A shorter bar than `bioslam` means the removed part helps.",
        )?,
        None => {
            w.md.push_str("No ablation figure: the run holds fewer than two variants of `bioslam`.\n\n");
            w.missing.push("ablation figure: fewer than two bioslam variants in the run".into());
        }
    }
    w.md.push_str("## Memory activity\n\n");
    let mem_keys: Vec<String> = data
        .keys_in("memory.csv")
        .into_iter()
        .filter(|k| {
            data.table("memory.csv")
                .is_some_and(|t| t.rows.iter().any(|r| key_of(&r[0], &r[1]) == *k && !r[7].is_empty()))
        })
        .collect();
    if mem_keys.is_empty() {
        w.md.push_str("No memory-activity figure: no method of the run reports dynamic-memory shares.\n\n");
        w.missing.push("memory-activity figure: no method reports shares in memory.csv".into());
    }
    for key in &mem_keys {
        if let Some(c) = memory_figure(&data, key, tag) {
            let name = format!("memory_{}", key.replace('/', "_"));
            w.figure(
                &c,
                &name,
                &format!(
                    "`{key}`: share of each trajectory and each domain among the dynamic memory's traces, and their \
                     normalized reward ratio R̄(i)/Σⱼ R̄(j) (paper §VII-E), after every epoch and, half an epoch after each \
                     segment's last epoch, after its consolidation; and the static memory's size. Shares that follow the \
                     reward ratios are what the paper reports."
                ),
            )?;
        }
    }
    w.md.push_str("## Resources\n\n");
    if let Some(t) = resources_table(&data) {
        w.table(
            &t,
            "memory",
            "Parameters, descriptor length, bytes held by each method's memory store at the end, and the peak \
             resident memory of the process that ran it: from the cell's start when the process ran one cell at \
             a time (on top of the pages it still held), shared by the cells it ran together, the largest of \
             its processes for a cell resumed from a checkpoint.",
        )?;
    }
    if let Some((c, t)) = runtime(&data, tag) {
        w.figure(
            &c,
            "runtime",
            "Wall time per training segment, split by phase (mean over seeds): the learner's optimization and \
             replay inside training, rewards and consolidation at the segment's end, and the harness's inference \
             and evaluation of every domain.",
        )?;
        w.table(&t, "runtime", "The same, in seconds per segment.")?;
    } else {
        w.missing.push("run-time figure: no timings.csv".into());
    }
    w.md.push_str("## Qualitative views\n\n");
    let view_keys = data.keys_in("pca.csv");
    if view_keys.is_empty() {
        w.md.push_str(
            "No qualitative views: this run directory has no pca.csv, queries.csv or similarity/ (runs before they existed).\n\n",
        );
        w.missing.push(
            "similarity matrices, PCA and confidence maps: no pca.csv / queries.csv / similarity/ in this run".into(),
        );
    }
    let first_seed = data.seeds.first().copied().unwrap_or(0);
    for key in &view_keys {
        w.md.push_str(&format!("### `{key}` (seed {first_seed})\n\n"));
        let file = key.replace('/', "_");
        if let Some(c) = similarity_figure(&data, key, first_seed, tag) {
            w.figure(
                &c,
                &format!("similarity_{file}"),
                "Cosine similarity between the descriptors of one test trajectory's reference visit (rows) and its \
                 first query visit (columns), untrained and after each domain: a sharp diagonal (or anti-diagonal for a \
                 reversed visit) is a place told apart from its neighbours.",
            )?;
        }
        if let Some(c) = pca_figure(&data, key, first_seed, tag) {
            w.figure(
                &c,
                &format!("pca_{file}"),
                "2-D PCA of the descriptors of every domain's test references (fitted on all domains together), \
                 untrained and after each domain: separated clouds are domains the descriptor keeps apart.",
            )?;
        }
        if let Some(c) = confidence_figure(&data, key, first_seed, tag) {
            w.figure(
                &c,
                &format!("confidence_{file}"),
                "Confidence map: every test query at its position (top-down, metres), coloured by the cosine between \
                 its descriptor and that of the reference frame nearest to it (red: the lowest of the figure, green: \
                 the highest; values in the legend), untrained and after each domain.",
            )?;
        }
    }
    if !w.missing.is_empty() {
        w.md.push_str("## Not drawn\n\n");
        for m in &w.missing {
            w.md.push_str(&format!("- {m}\n"));
        }
        w.md.push('\n');
    }
    let report = data.dir.join("report.md");
    write_atomic(&report, w.md.as_bytes())?;
    let mut files = w.files;
    files.push(report.clone());
    Ok(ReportSummary { report, files, missing: w.missing })
}

/// Epochs after which the training domain changes (last epoch of every domain but the
/// last), from train.csv (one row per epoch) or else the curves.
fn domain_switches(data: &RunData) -> Vec<(f64, String)> {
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
fn by_key_domain(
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
const MAX_LINES_PER_PANEL: usize = 8;

/// Kinds of the training-free and place-recognition baselines (the first facet of a
/// figure with more lines than a panel holds).
const TRAINING_FREE: &[&str] = &["raw", "row-fft", "sh-spectrum", "bow", "cohog", "scan-context"];

/// The facets of `keys` (protocol order): one when they fit a panel; else the
/// training-free and place-recognition baselines, then the learned and continual
/// methods, each cut into pieces of at most [`MAX_LINES_PER_PANEL`].
fn facets(data: &RunData, keys: &[String]) -> Vec<(String, Vec<String>)> {
    if keys.len() <= MAX_LINES_PER_PANEL {
        return vec![(String::new(), keys.to_vec())];
    }
    let (free, learned): (Vec<String>, Vec<String>) =
        keys.iter().cloned().partition(|k| TRAINING_FREE.contains(&data.kind_of(k).as_str()));
    let mut out = Vec::new();
    for (name, group) in [("baselines", free), ("learned", learned)] {
        let pieces = group.len().div_ceil(MAX_LINES_PER_PANEL);
        for (i, chunk) in group.chunks(MAX_LINES_PER_PANEL).enumerate() {
            let label = if pieces > 1 { format!("{name} {}", i + 1) } else { name.to_string() };
            out.push((label, chunk.to_vec()));
        }
    }
    out
}

/// One panel per domain plus the mean over domains (per seed and x, over the domains that
/// all have the point), one line per method key; a row of such panels per facet when the
/// keys are more than a panel holds.
fn domain_chart(
    data: &RunData,
    per: &BTreeMap<String, BTreeMap<String, Samples>>,
    keys: &[String],
    axes: (&str, &str),
    x_range: (f64, f64),
    vlines: &[(f64, String)],
    title: String,
) -> Chart {
    let mut panels = Vec::new();
    let mut titles: Vec<String> = data.domains.clone();
    titles.push("mean over domains".into());
    let facets = facets(data, keys);
    for (facet, fkeys) in &facets {
        for (i, t) in titles.iter().enumerate() {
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
    Chart {
        title,
        columns: if faceted { titles.len() } else { 2 },
        panel_size: if faceted { (470, 330) } else { (560, 360) },
        legend: keys.iter().map(|k| (k.clone(), look_of(k))).collect(),
        panels,
    }
}

/// Which lines a figure of curves holds: every method key, or (when the run holds variants,
/// e.g. BioSLAM's ablations) the default variants in one figure and each method's variants
/// next to its default in a second, so that neither figure carries every line of the run.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Lines {
    Defaults,
    Variants,
}

/// The keys of `lines` among `keys` (protocol order). `Defaults`: the keys without a
/// variant, and variants whose default is not in the run (nothing to sit next to);
/// `Variants`: each method that has variants and its default in the run, its default
/// first. Without variants, `Defaults` is every key and `Variants` is empty.
fn keys_for(keys: &[String], lines: Lines) -> Vec<String> {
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

fn lines_title(lines: Lines) -> &'static str {
    match lines {
        Lines::Defaults => "",
        Lines::Variants => ", variants",
    }
}

fn wr_curves(data: &RunData, split: &str, lines: Lines, tag: &str) -> Option<Chart> {
    let per = by_key_domain(data, "curves.csv", split, "epoch", "wr")?;
    let all: Vec<String> = data.keys_in("curves.csv").into_iter().filter(|k| per.contains_key(k)).collect();
    let keys = keys_for(&all, lines);
    if keys.is_empty() {
        return None;
    }
    let max_epoch = per.values().flat_map(|d| d.values().flatten()).map(|s| s.1).fold(0.0, f64::max).max(1.0);
    let title = format!("{}: weighted recall vs epoch, {split} split{}{tag}", data.name, lines_title(lines));
    Some(domain_chart(data, &per, &keys, ("epoch", "weighted recall"), (0.0, max_epoch), &domain_switches(data), title))
}

fn recall_curves(data: &RunData, lines: Lines, tag: &str) -> Option<Chart> {
    let per = by_key_domain(data, "recall_at_k.csv", "test", "k", "recall")?;
    let all: Vec<String> = data.keys_in("recall_at_k.csv").into_iter().filter(|k| per.contains_key(k)).collect();
    let keys = keys_for(&all, lines);
    if keys.is_empty() {
        return None;
    }
    let kmax = per.values().flat_map(|d| d.values().flatten()).map(|s| s.1).fold(1.0, f64::max);
    let title = format!("{}: recall@k after the last domain, test split{}{tag}", data.name, lines_title(lines));
    Some(domain_chart(data, &per, &keys, ("k (top-k candidates)", "recall@k"), (1.0, kmax), &[], title))
}

/// Final test WR per seed: key → domain → seed → wr (after the last domain).
fn final_wr(data: &RunData) -> BTreeMap<String, BTreeMap<String, Vec<f64>>> {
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

const METRICS: &[(&str, &str)] = &[
    ("acc", "ACC"),
    ("bwt", "BWT"),
    ("fwt", "FWT"),
    ("forgetting", "forgetting"),
    ("learning_accuracy", "LA"),
    ("auc_wr", "AUC"),
];

/// The claims table ([`claims`]) of the run's reference method (the `bioslam` method's
/// first label, default variant); None without one.
fn claims_table(data: &RunData, tag: &str) -> Option<Table> {
    let reference = data.methods.iter().find(|(k, kind)| kind == "bioslam" && !k.contains('/'))?.0.clone();
    let m = claims::metrics_of(data.table("continual_metrics.csv")?, "test", key_of);
    let corr =
        data.table("memory.csv").map(|t| claims::share_reward_correlations(t, &reference, key_of)).unwrap_or_default();
    let judged = claims::judge(&data.methods, &m, &reference, &corr);
    if judged.is_empty() {
        return None;
    }
    let (header, rows) = claims::table_rows(&judged);
    Some(Table { caption: format!("{}: the paper's claims, judged{tag}", data.name), header, rows })
}

fn final_table(data: &RunData, tag: &str) -> Option<Table> {
    let fin = final_wr(data);
    let t = data.table("continual_metrics.csv")?;
    let (cs, cm, cv) = (t.col("split")?, t.col("metric")?, t.col("value")?);
    let mut metrics: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for r in t.rows.iter().filter(|r| r[cs] == "test") {
        if let Ok(v) = r[cv].parse::<f64>() {
            metrics.entry((key_of(&r[0], &r[1]), r[cm].clone())).or_default().push(v);
        }
    }
    let mut header = vec!["method".to_string()];
    header.extend(data.domains.iter().cloned());
    header.extend(METRICS.iter().map(|(_, h)| h.to_string()));
    let mut rows = Vec::new();
    for k in data.keys_in("r_matrix.csv") {
        let mut row = vec![k.clone()];
        for d in &data.domains {
            row.push(fmt_stat(fin.get(&k).and_then(|m| m.get(d)).map(|v| v.as_slice()).unwrap_or(&[]), 3));
        }
        for (m, _) in METRICS {
            row.push(fmt_stat(metrics.get(&(k.clone(), m.to_string())).map(|v| v.as_slice()).unwrap_or(&[]), 3));
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return None;
    }
    Some(Table {
        caption: format!("{}: final weighted recall (test split) and continual-learning metrics{tag}", data.name),
        header,
        rows,
    })
}

fn ablation(data: &RunData, tag: &str) -> Option<Chart> {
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
    let bars = keys
        .iter()
        .enumerate()
        .map(|(j, k)| {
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
            // Bars tell apart by colour alone: the figure's own sequence of distinct colours.
            BarSeries { label: k.clone(), color: OKABE_ITO[j % OKABE_ITO.len()], values }
        })
        .collect::<Vec<_>>();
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

fn memory_figure(data: &RunData, key: &str, tag: &str) -> Option<Chart> {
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
    // Per trajectory: a heat map, trajectories (stream order) × evaluation points, the
    // mean over seeds; white is 0, the darkest blue the panel's largest value.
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
        let hi = values.iter().copied().fold(0.0, f64::max).max(1e-9);
        panels.push(Panel {
            title: format!("{title} (max {hi:.2})"),
            x_label: format!("evaluation ({} points over {max_epoch:.0} epochs)", xs.len()),
            y_label: "trajectory, stream order".into(),
            kind: PanelKind::Heatmap { rows: names.len(), cols: xs.len(), values, range: (0.0, hi) },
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

/// Domains after which views were recorded: `none` (untrained) and each domain.
fn view_stages(data: &RunData) -> Vec<String> {
    let mut v = vec!["none".to_string()];
    v.extend(data.domains.iter().cloned());
    v
}

fn stage_title(stage: &str) -> String {
    if stage == "none" {
        "untrained".into()
    } else {
        format!("after {stage}")
    }
}

/// A dense similarity matrix written by the runner (first column: reference frame ids).
fn read_matrix(path: &Path) -> Option<(usize, usize, Vec<f64>)> {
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

fn similarity_figure(data: &RunData, key: &str, seed: i64, tag: &str) -> Option<Chart> {
    let (label, variant) = key.split_once('/').unwrap_or((key, crate::protocol::DEFAULT_VARIANT));
    let mut mats = Vec::new();
    for stage in view_stages(data) {
        for d in &data.domains {
            let name = crate::rundir::similarity_file(label, variant, seed as u64, &stage, d);
            mats.push((stage.clone(), d.clone(), read_matrix(&data.dir.join("similarity").join(name))));
        }
    }
    let all: Vec<f64> =
        mats.iter().filter_map(|m| m.2.as_ref()).flat_map(|m| m.2.iter().copied()).filter(|v| v.is_finite()).collect();
    if all.is_empty() {
        return None;
    }
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let panels = mats
        .into_iter()
        .map(|(stage, d, m)| {
            let (rows, cols, values) = m.unwrap_or((1, 1, vec![lo]));
            Panel {
                title: format!("{}: {d}", stage_title(&stage)),
                x_label: "query frame (first query visit)".into(),
                y_label: "reference frame".into(),
                kind: PanelKind::Heatmap { rows, cols, values, range: (lo, hi) },
            }
        })
        .collect();
    Some(Chart {
        title: format!("{}: {key} similarity matrices{tag}, cosine {lo:.2} (white) to {hi:.2} (dark blue)", data.name),
        columns: data.domains.len(),
        panel_size: (300, 300),
        legend: Vec::new(),
        panels,
    })
}

fn pca_figure(data: &RunData, key: &str, seed: i64, tag: &str) -> Option<Chart> {
    let t = data.table("pca.csv")?;
    let (ca, cd, c1, c2) = (t.col("after_domain")?, t.col("eval_domain")?, t.col("pc1")?, t.col("pc2")?);
    let seed = seed.to_string();
    let mut panels = Vec::new();
    for stage in view_stages(data) {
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

fn confidence_figure(data: &RunData, key: &str, seed: i64, tag: &str) -> Option<Chart> {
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
    for stage in view_stages(data) {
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
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let panels = maps
        .into_iter()
        .map(|(title, points)| Panel {
            title,
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            kind: PanelKind::ValueMap { points, value_range: (lo, hi) },
        })
        .collect();
    Some(Chart {
        title: format!("{}: {key} confidence maps of the test queries{tag}", data.name),
        columns: data.domains.len(),
        panel_size: (320, 320),
        legend: (0..=4)
            .map(|i| {
                let t = i as f64 / 4.0;
                (format!("cosine {:.3}", lo + t * (hi - lo)), Look::plain(chart::heat(t)))
            })
            .collect(),
        panels,
    })
}

fn resources_table(data: &RunData) -> Option<Table> {
    let t = data.table("resources.csv")?;
    let cols: Vec<usize> = ["parameters", "descriptor_dim", "memory_store_bytes", "process_peak_rss_bytes"]
        .iter()
        .filter_map(|c| t.col(c))
        .collect();
    if cols.len() < 4 {
        return None;
    }
    let mut per: BTreeMap<String, Vec<Vec<f64>>> = BTreeMap::new();
    for r in &t.rows {
        let v: Vec<f64> = cols.iter().map(|&c| r[c].parse::<f64>().unwrap_or(f64::NAN)).collect();
        per.entry(key_of(&r[0], &r[1])).or_default().push(v);
    }
    let rows = data
        .keys_in("resources.csv")
        .into_iter()
        .map(|k| {
            let v = &per[&k];
            let col = |i: usize, scale: f64| -> Vec<f64> {
                v.iter().map(|r| r[i] / scale).filter(|x| x.is_finite()).collect()
            };
            vec![
                k.clone(),
                fmt_stat(&col(0, 1.0), 0),
                fmt_stat(&col(1, 1.0), 0),
                fmt_stat(&col(2, 1_048_576.0), 2),
                fmt_stat(&col(3, 1_048_576.0), 0),
            ]
        })
        .collect();
    Some(Table {
        caption: format!("{}: model size and memory", data.name),
        header: ["method", "parameters", "descriptor length", "memory store (MiB)", "process peak RSS (MiB)"]
            .map(String::from)
            .to_vec(),
        rows,
    })
}

/// Phases of the run-time breakdown: (name, how it is computed from timings.csv phases).
const PHASES: &[(&str, &[&str], &[&str])] = &[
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

/// Per (method key, seed): the most cells that ran at once in the cell's process
/// (`resources.csv`'s `concurrent_cells`; absent in runs recorded before it).
fn concurrency(data: &RunData) -> BTreeMap<(String, String), usize> {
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
fn timed_seeds<'a>(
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

fn runtime(data: &RunData, tag: &str) -> Option<(Chart, Table)> {
    let t = data.table("timings.csv")?;
    let (cp, cs) = (t.col("phase")?, t.col("seconds")?);
    // key → seed → phase → seconds
    let mut per: BTreeMap<String, BTreeMap<String, BTreeMap<String, f64>>> = BTreeMap::new();
    for r in &t.rows {
        if let Ok(v) = r[cs].parse::<f64>() {
            *per.entry(key_of(&r[0], &r[1]))
                .or_default()
                .entry(r[2].clone())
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
            PHASES
                .iter()
                .map(|(_, plus, minus)| {
                    let v: Vec<f64> = seeds
                        .iter()
                        .map(|s| {
                            let ph = &per[k][s];
                            let g = |n: &&str| ph.get(*n).copied().unwrap_or(0.0);
                            (plus.iter().map(g).sum::<f64>() - minus.iter().map(g).sum::<f64>()).max(0.0) / segs
                        })
                        .collect();
                    mean_std(&v).0
                })
                .collect()
        })
        .collect();
    let any_shared = timed.iter().any(|t| t.1);
    let label = |k: &String, shared: bool| if shared { format!("{k} *") } else { k.clone() };
    let rows_labels: Vec<String> = keys.iter().zip(&timed).map(|(k, t)| label(k, t.1)).collect();
    let colors = [0, 1, 2, 3, 4, 5, 9, 7, 8].map(|i| PALETTE[i]);
    let parts: Vec<(String, RGBColor, Vec<f64>)> = PHASES
        .iter()
        .enumerate()
        .map(|(i, (name, _, _))| (name.to_string(), colors[i], values.iter().map(|v| v[i]).collect()))
        .collect();
    let basis = if conc.is_empty() {
        "mean over seeds".to_string()
    } else if any_shared {
        "mean over the seeds that ran alone; * ran with other cells at once".to_string()
    } else {
        "mean over the seeds that ran alone".to_string()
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
        format!("{}: seconds per training segment by phase (mean over seeds; how many cells ran at once is not recorded in this run)", data.name)
    } else {
        format!(
            "{}: seconds per training segment by phase, mean over the seeds whose cell ran alone in its process; a method marked * has no such seed, and its times include the contention of the cells that ran with it",
            data.name
        )
    };
    Some((chart, Table { caption, header, rows }))
}

/// Per method key: per seed, the mean over domains of the final test WR and of recall@1.
type FinalMeans = BTreeMap<String, (Vec<f64>, Vec<f64>)>;

fn final_means(data: &RunData) -> FinalMeans {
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

/// What [`compare`] wrote.
#[derive(Debug, Clone)]
pub struct CompareSummary {
    pub files: Vec<PathBuf>,
    pub table: String,
}

/// The paper's results table across protocols: one row per method variant, one column
/// pair per run (protocol): the mean over domains of the final test WR and of recall@1
/// after the last domain, mean ± std over seeds. Writes `<out>/compare.md` and `.tex`.
pub fn compare(dirs: &[PathBuf], out: &Path) -> Result<CompareSummary> {
    if dirs.is_empty() {
        return Err(Error::Invalid("bench compare: name at least one run directory".into()));
    }
    let runs: Vec<RunData> = dirs.iter().map(|d| RunData::load(d)).collect::<Result<_>>()?;
    let means: Vec<FinalMeans> = runs.iter().map(final_means).collect();
    let mut keys: Vec<String> = Vec::new();
    for r in &runs {
        for k in r.keys_in("r_matrix.csv") {
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
    }
    let synthetic = runs.iter().any(|r| r.synthetic());
    let mut header = vec!["method".to_string()];
    for r in &runs {
        header.push(format!("{} mean WR", r.name));
        header.push(format!("{} mean R@1", r.name));
    }
    let rows = keys
        .iter()
        .map(|k| {
            let mut row = vec![k.clone()];
            for m in &means {
                let (wr, r1) = m.get(k).cloned().unwrap_or_default();
                row.push(fmt_stat(&wr, 3));
                row.push(fmt_stat(&r1, 3));
            }
            row
        })
        .collect();
    let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
    let table = Table {
        caption: format!(
            "Final results on the test split after the last domain ({}){}: mean over domains of WR and of recall@1",
            names.join(", "),
            if synthetic { ", synthetic data" } else { "" }
        ),
        header,
        rows,
    };
    let (md, tex) = (out.join("compare.md"), out.join("compare.tex"));
    let mut text = format!("{}\n\n", table.caption);
    text.push_str(&table.markdown());
    text.push_str("\nSources: ");
    text.push_str(&runs.iter().map(|r| format!("`{}`", r.dir.display())).collect::<Vec<_>>().join(", "));
    text.push('\n');
    write_atomic(&md, text.as_bytes())?;
    write_atomic(&tex, table.latex().as_bytes())?;
    Ok(CompareSummary { files: vec![md, tex], table: table.markdown() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_get_a_figure_of_their_own_next_to_their_default() {
        let k = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let keys = k(&["raw", "bioslam", "finetune", "bioslam/no-rex", "gr/x", "bioslam/no-rin"]);
        // gr/x has no default in the run: it stays with the defaults.
        assert_eq!(keys_for(&keys, Lines::Defaults), k(&["raw", "bioslam", "finetune", "gr/x"]));
        assert_eq!(keys_for(&keys, Lines::Variants), k(&["bioslam", "bioslam/no-rex", "bioslam/no-rin"]));
        let plain = k(&["raw", "finetune"]);
        assert_eq!(keys_for(&plain, Lines::Defaults), plain);
        assert!(keys_for(&plain, Lines::Variants).is_empty());
        let only_variants = k(&["bioslam/no-rex", "bioslam/no-rin"]);
        assert_eq!(keys_for(&only_variants, Lines::Defaults), only_variants);
        assert!(keys_for(&only_variants, Lines::Variants).is_empty());
    }

    fn run_with_memory(rows: &[&str]) -> RunData {
        let header = "method,variant,seed,epoch,segment,stage,quantity,group_kind,group,value";
        let csv = Csv {
            header: header.split(',').map(String::from).collect(),
            rows: rows.iter().map(|r| r.split(',').map(String::from).collect()).collect(),
        };
        RunData {
            dir: PathBuf::from("."),
            name: "t".into(),
            dataset: "d".into(),
            dataset_kind: "synthetic".into(),
            dataset_miniature: false,
            domains: vec!["a".into()],
            segments: 2,
            epochs_per_segment: 2,
            methods: vec![("bioslam".into(), "bioslam".into())],
            seeds: vec![0],
            revisions: Vec::new(),
            seed_independent: (Vec::new(), None),
            aggregate_of: 0,
            tables: BTreeMap::from([("memory.csv", csv)]),
        }
    }

    /// The state after a segment's consolidation is drawn half an epoch after its last
    /// epoch: the last trajectory, which enters the memory only at the last
    /// consolidation, has its row of the per-trajectory heat map (trajectories in stream
    /// order × evaluation points), with the values at the right columns.
    #[test]
    fn memory_figure_draws_the_state_after_each_consolidation() {
        let data = run_with_memory(&[
            "bioslam,default,0,1,0,epoch,share,trajectory,t1,0",
            "bioslam,default,0,2,0,epoch,share,trajectory,t1,0",
            "bioslam,default,0,2,0,consolidated,share,trajectory,t1,1",
            "bioslam,default,0,3,1,epoch,share,trajectory,t1,1",
            "bioslam,default,0,4,1,epoch,share,trajectory,t1,1",
            "bioslam,default,0,4,1,consolidated,share,trajectory,t1,0.25",
            "bioslam,default,0,4,1,consolidated,share,trajectory,t2,0.75",
        ]);
        let chart = memory_figure(&data, "bioslam", "").unwrap();
        let heat = chart.panels.iter().find(|p| p.title.starts_with("dynamic-memory share per trajectory")).unwrap();
        let PanelKind::Heatmap { rows, cols, values, range } = &heat.kind else { panic!("a heat map") };
        assert_eq!((*rows, *cols), (2, 6), "t1, t2 × epochs 1, 2, 2.5, 3, 4, 4.5");
        assert_eq!(&values[..6], &[0.0, 0.0, 1.0, 1.0, 1.0, 0.25]);
        assert_eq!(&values[6..], &[0.0, 0.0, 0.0, 0.0, 0.0, 0.75]);
        assert_eq!(*range, (0.0, 1.0));
        assert!(heat.x_label.contains("over 4 epochs") || heat.x_label.contains("over 5 epochs"), "{}", heat.x_label);
    }

    /// The draw shares of BioSLAM's diagnostics get their own panel, next to the shares of
    /// M_D's traces, with their own values.
    #[test]
    fn memory_figure_draws_the_replay_draw_shares_per_domain() {
        let data = run_with_memory(&[
            "bioslam,default,0,3,1,epoch,share,domain,lidar,1",
            "bioslam,default,0,3,1,epoch,draw_share,domain,lidar,1",
            "bioslam,default,0,4,1,epoch,share,domain,lidar,0.5",
            "bioslam,default,0,4,1,epoch,share,domain,day,0.5",
            "bioslam,default,0,4,1,epoch,draw_share,domain,lidar,0.8",
            "bioslam,default,0,4,1,epoch,draw_share,domain,day,0.2",
        ]);
        let chart = memory_figure(&data, "bioslam", "").unwrap();
        let titles: Vec<&str> = chart.panels.iter().map(|p| p.title.as_str()).collect();
        let at = titles.iter().position(|t| t.contains("replay draws")).expect("a draw-share panel");
        assert_eq!(titles[at - 1], "dynamic-memory share per domain");
        let PanelKind::Lines { series, .. } = &chart.panels[at].kind else { panic!("a line panel") };
        let day = series.iter().find(|s| s.label == "day").unwrap();
        assert_eq!(day.points, [(4.0, 0.2)]);
    }
}
