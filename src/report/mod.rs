//! `bench report <run-dir>`: every table and figure of the paper's experiments, drawn from
//! a run directory's CSVs alone (a run of `bench run` or an aggregate of `bench
//! aggregate`; no rerun). Writes `<run>/figures/*.png|svg`, `<run>/tables/*.md|tex` and
//! `<run>/report.md`.
//!
//! Statistics over seeds are computed here from the per-seed rows: a line is the mean over
//! the seeds holding the point, the band mean ± sample std when there are two or more.
//! Looks (colour, stroke, marker) are fixed per method variant (the table [`KNOWN`], then
//! a stable hash), so a method looks the same in every figure of every report.
pub mod chart;
pub mod claims;
mod compare;
mod controls;
mod data;
mod figures;
pub mod results;
mod tables;

use crate::error::Result;
use crate::output::write_atomic;
use crate::protocol::variant_key as key_of;
use chart::Chart;
pub use compare::{compare, CompareSummary};
pub(crate) use data::synthetic_dataset;
pub use data::{look_of, RunData};
use figures::{
    ablation, acc_forgetting_figure, confidence_figure, hero_figure, keys_for, memory_figure, pca_figure, pr_figure,
    r_matrix_figure, recall_curves, runtime, similarity_figure, trajectory_r_figure, wr_curves, Lines,
};
use std::path::{Path, PathBuf};
use tables::{claims_table, controls_table, final_table, resources_table, trajectory_table, Table};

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
        format!(
            "**Real data**: dataset `{}`, read from disk in the `{}` layout (`run.toml` records its root and the \
             hash of its manifest).",
            data.dataset, data.dataset_kind
        )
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
    if !data.not_run.is_empty() {
        let list: Vec<String> = data.not_run.iter().map(|(m, why)| format!("`{m}` ({why})")).collect();
        w.md.push_str(&format!("Not run on this protocol: {}.\n\n", list.join("; ")));
    }
    let tag = if data.synthetic() { " (synthetic)" } else { " (real)" };

    if let Some(c) = hero_figure(&data, tag) {
        w.figure(
            &c,
            "hero",
            "At a glance: the mean test WR over the domains against the epoch for the training-free floor (`raw`), \
             naive fine-tuning, a continual baseline (`si`), the positive control (`er`), BioSLAM and the upper \
             bound (`joint`), those of them the run holds; mean over seeds, band ± one std.",
        )?;
    }
    w.md.push_str("## Weighted recall over training\n\n");
    for split in ["test", "seen"] {
        if let Some(c) = wr_curves(&data, split, Lines::Defaults, tag) {
            let what = if split == "test" { "held-out test trajectories" } else { "the trajectories streamed so far" };
            w.figure(
                &c,
                &format!("wr_{split}"),
                &format!(
                    "WR on {what} of every domain after each evaluation, and their mean; grey rules mark the \
                     domain switches; solid lines are learned methods, dashed ones training-free. {}{}",
                    if split == "test" {
                        "A drop after a switch is forgetting."
                    } else {
                        "The query and reference sets grow as trajectories are streamed, so a change here mixes \
                         forgetting with the new trajectories' visits; the trajectory-level R matrix (`trajectory_r.csv`) keeps \
                         each trajectory's sets fixed."
                    },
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
                "The same for the variants of the run's methods (dotted lines, e.g. BioSLAM's ablations), next to \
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
    if let Some(c) = r_matrix_figure(&data, tag) {
        w.figure(
            &c,
            "r_matrix",
            "The R matrix of each method variant on the test split (mean over seeds): row i after training through \
             the i-th domain, column j the WR on domain j; the diagonal is learning, a column that pales below it \
             is forgetting, the cells above it are forward transfer.",
        )?;
    }
    if let Some(c) = acc_forgetting_figure(&data, tag) {
        w.figure(
            &c,
            "acc_forgetting",
            "ACC against forgetting per method (mean ± std over seeds, error bars both ways), test and seen splits: \
             up is more recognized at the end, left is less lost on the way.",
        )?;
    }
    if let Some(t) = trajectory_table(&data, tag) {
        w.table(
            &t,
            "trajectory",
            "Retention within a domain: the trajectory-level R matrix of the seen split, whose cell (i, j) is the WR \
             of trajectory j's query visits against trajectory j's own reference visits after the last segment of \
             the i-th streamed trajectory (its query and reference sets never change, so a fall is the model's), \
             and its ACC, forgetting, BWT and LA (the definitions of the domain-level ones, over trajectories).",
        )?;
    }
    if let Some(c) = trajectory_r_figure(&data, tag) {
        w.figure(
            &c,
            "trajectory_r",
            "The trajectory-level R matrix of each cell (mean over seeds): a row is the state after a trajectory \
             was streamed, a column one trajectory's WR; a column that pales down the rows is a trajectory forgotten.",
        )?;
    }
    if let Some(t) = claims_table(&data, tag) {
        w.table(
            &t,
            "claims",
            "The paper's claims judged by this run: per claim, the per-seed values of the two cells compared, \
             their per-seed difference (positive: what the claim says), its mean and 95 % Student t interval \
             over the shared seeds (paired by seed); holds when the interval lies above 0, does not hold when \
             below, inconclusive when it contains 0 or fewer than 3 seeds are shared. The best final WR is \
             judged against the best other method by mean ACC, the controls `joint` and `er` (they keep real \
             frames) left out.",
        )?;
    }
    if let Some(t) = controls_table(&data, tag) {
        w.table(
            &t,
            "controls",
            "The controls of the comparison. `joint` is an upper bound: its ACC minus each other cell's, per \
             seed, with the mean and 95 % Student t interval (paired by seed); met when the interval lies above 0 \
             or contains it, not met when below, inconclusive with fewer than 3 seeds. Each cell that trains \
             learns what it is shown: its test WR right after training on each domain against `raw`'s, per \
             (seed, domain) pair (values: per domain the mean over seeds); met when no pair is below `raw`.",
        )?;
    }
    if let Some(c) = recall_curves(&data, Lines::Defaults, tag) {
        w.figure(
            &c,
            "recall_at_k",
            "Recall@k (k = 1…10; recall_at_k.csv holds every k of the protocol) on the test split after the last domain, per domain and averaged.",
        )?;
    } else {
        w.missing.push("recall@k figure: no recall_at_k.csv".into());
    }
    if let Some(c) = recall_curves(&data, Lines::Variants, tag) {
        w.figure(&c, "recall_at_k_variants", "The same for the variants of the run's methods, next to their default.")?;
    }
    if let Some((c, t)) = pr_figure(&data, tag) {
        w.figure(
            &c,
            "precision_recall",
            "Precision against recall on the test split after the last domain, per domain: a query is accepted when \
             its top-1 similarity reaches the threshold, and counts as correct when that match is a positive; \
             precision interpolated (the best at that recall or more), mean over the seeds whose per-query rows the \
             run holds.",
        )?;
        w.table(&t, "auc_pr", "The area under each curve (average precision):")?;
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
                 its descriptor and that of the reference frame nearest to it (vermillion: the lowest of the figure, \
                 blue: the highest; values in the legend), untrained and after each domain. Queries along one line (a \
                 route such as Nordland's railway) are drawn at their position along it, the cosine as height.",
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

#[cfg(test)]
mod tests {
    use super::chart::PanelKind;
    use super::data::RunData;
    use super::figures::*;
    use std::collections::BTreeMap;

    #[test]
    fn a_value_map_colours_from_the_2nd_to_the_98th_percentile() {
        // One outlier far below 99 values from 0.900 to 0.998.
        let mut v: Vec<f64> = (0..99).map(|i| 0.9 + 0.001 * i as f64).collect();
        v.push(-1.0);
        let (lo, hi) = robust_range(v);
        // Sorted: -1.0, 0.900, 0.901, ...; indices round(99 · 0.02) = 2 and round(99 · 0.98) = 97.
        assert!((lo - 0.901).abs() < 1e-12 && (hi - 0.996).abs() < 1e-12, "{lo} {hi}");
        // Equal percentiles: the whole range.
        let mut flat = vec![1.0; 50];
        flat.push(0.5);
        assert_eq!(robust_range(flat), (0.5, 1.0));
    }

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

    /// The run-time breakdown takes, per segment, the median over seeds: one seed slowed in
    /// one segment (another process on the machine) does not move it; with two seeds it is
    /// their mean; derived phases are computed per segment before the median.
    #[test]
    fn run_time_takes_the_median_over_seeds_per_segment() {
        let mut per: BTreeMap<String, SegmentPhases> = BTreeMap::new();
        // seed → (segment 0 optimization, training), (segment 1 optimization, training)
        for (seed, a, b) in
            [("0", (10.0, 12.0), (10.0, 11.0)), ("1", (11.0, 13.0), (40.0, 45.0)), ("2", (12.0, 15.0), (9.0, 10.0))]
        {
            let e = per.entry(seed.to_string()).or_default();
            e.insert("0".into(), BTreeMap::from([("optimization".to_string(), a.0), ("training".to_string(), a.1)]));
            e.insert("1".into(), BTreeMap::from([("optimization".to_string(), b.0), ("training".to_string(), b.1)]));
        }
        let seeds: Vec<String> = ["0", "1", "2"].iter().map(|s| s.to_string()).collect();
        // Optimization: median(10, 11, 12) + median(10, 40, 9) = 11 + 10.
        assert!((robust_phase_seconds(&per, &seeds, &["optimization"], &[]) - 21.0).abs() < 1e-12);
        // Other training (training − optimization): median(2, 2, 3) + median(1, 5, 1) = 2 + 1.
        assert!((robust_phase_seconds(&per, &seeds, &["training"], &["optimization"]) - 3.0).abs() < 1e-12);
        // Two seeds: the mean per segment, (10 + 11)/2 + (10 + 40)/2.
        assert!((robust_phase_seconds(&per, &seeds[..2], &["optimization"], &[]) - 35.5).abs() < 1e-12);
        // A phase no seed has: nothing.
        assert_eq!(robust_phase_seconds(&per, &seeds, &["replay"], &[]), 0.0);
    }

    fn run_with_memory(rows: &[&str]) -> RunData {
        let header = "method,variant,seed,epoch,segment,stage,quantity,group_kind,group,value";
        super::data::test_run(&["a"], 2, &[("bioslam", "bioslam")], "memory.csv", header, rows)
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
        let PanelKind::Heatmap { rows, cols, values, range, .. } = &heat.kind else { panic!("a heat map") };
        assert_eq!((*rows, *cols), (2, 6), "t1, t2 × epochs 1, 2, 2.5, 3, 4, 4.5");
        assert_eq!(&values[..6], &[0.0, 0.0, 1.0, 1.0, 1.0, 0.25]);
        assert_eq!(&values[6..], &[0.0, 0.0, 0.0, 0.0, 0.0, 0.75]);
        assert_eq!(*range, (0.0, 1.0));
        assert!(heat.x_label.contains("over 4 epochs") || heat.x_label.contains("over 5 epochs"), "{}", heat.x_label);
    }

    /// The heat map's darkest blue sits at the 95th percentile of its non-zero cells, not at
    /// one early cell where a single trajectory holds the whole memory; the title says both.
    #[test]
    fn memory_heat_map_saturates_at_the_95th_percentile_of_its_cells() {
        let rows: Vec<String> = (1..=21)
            .map(|e| format!("bioslam,default,0,{e},0,epoch,share,trajectory,t1,{}", if e == 1 { 1.0 } else { 0.1 }))
            .collect();
        let data = run_with_memory(&rows.iter().map(String::as_str).collect::<Vec<_>>());
        let chart = memory_figure(&data, "bioslam", "").unwrap();
        let heat = chart.panels.iter().find(|p| p.title.starts_with("dynamic-memory share per trajectory")).unwrap();
        let PanelKind::Heatmap { range, .. } = &heat.kind else { panic!("a heat map") };
        // 21 cells: twenty at 0.1 and one at 1; index round(20 · 0.95) = 19 of the sorted cells.
        assert!((range.1 - 0.1).abs() < 1e-12, "{range:?}");
        assert!(heat.title.contains("darkest ≥ 0.10, max 1.00"), "{}", heat.title);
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
