//! The files of a run directory: `run.toml` and the long-format CSVs.
use super::cell::{CellId, CellResults};
use super::RunCtx;
use crate::error::Result;
use crate::evaluation::EvalSplit;
use crate::metrics::{normalized_auc, RMatrix};
use crate::output::{fmt_f64, write_atomic, CsvTable};
use crate::rundir::similarity_file;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Crate version recorded in every run.
pub const CRATE_VERSION: &str = env!("CARGO_PKG_VERSION");
/// Git revision the binary was built from.
pub const GIT_REVISION: &str = env!("BENCH_GIT_REV");

/// Writes `run.toml`: the resolved protocol, dataset entry and hash, versions, status.
/// A sharded run also lists the cells its shard holds (`shard_cells`).
pub fn write_run_toml(ctx: &RunCtx, dir: &Path, cells: &[CellId], status: &str) -> Result<()> {
    let p = &ctx.protocol;
    let mut run = toml::Table::new();
    let s = |v: &str| toml::Value::String(v.to_string());
    run.insert("id".into(), s(&dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default()));
    run.insert("status".into(), s(status));
    run.insert("crate_version".into(), s(CRATE_VERSION));
    run.insert("git_revision".into(), s(GIT_REVISION));
    run.insert("command".into(), s(&ctx.options.command_line));
    run.insert("protocol_file".into(), s(&ctx.protocol_path.display().to_string()));
    run.insert("protocol_hash".into(), s(&p.hash()));
    run.insert("shard".into(), s(&ctx.options.shard.map(|s| s.to_string()).unwrap_or_else(|| "1/1".into())));
    if ctx.options.shard.is_some_and(|s| s.count > 1) {
        run.insert("shard_cells".into(), toml::Value::Array(cells.iter().map(|c| s(&c.name())).collect()));
    }
    run.insert("datasets_file".into(), s(&ctx.datasets_file.path().display().to_string()));
    run.insert("dataset".into(), s(&p.dataset));
    run.insert("dataset_manifest_hash".into(), s(&ctx.dataset.manifest_hash()));
    run.insert("frame_shape".into(), s(&ctx.dataset.frame_shape().to_string()));
    run.insert("segments".into(), toml::Value::Integer(ctx.stream.len() as i64));
    let independent = super::seed_independent_cells(ctx);
    if !independent.is_empty() {
        let first = p.seeds.first().copied().unwrap_or_default();
        run.insert("seed_independent".into(), toml::Value::Array(independent.iter().map(|k| s(k)).collect()));
        run.insert("seed_independent_source".into(), toml::Value::Integer(first as i64));
    }
    run.insert(
        "nondeterministic_files".into(),
        toml::Value::Array(vec![s("timings.csv"), s("resources.csv (process_peak_rss_bytes, concurrent_cells)")]),
    );
    let mut doc = toml::Table::new();
    doc.insert("run".into(), toml::Value::Table(run));
    let protocol: toml::Table = toml::Table::try_from(p).unwrap_or_default();
    doc.insert("protocol".into(), toml::Value::Table(protocol));
    if let Some(entry) = ctx.datasets_file.entry(&p.dataset) {
        doc.insert("dataset".into(), toml::Value::Table(entry.clone()));
    }
    let text = format!(
        "# Run record: the resolved protocol and everything needed to rerun it.\n{}",
        toml::to_string(&doc).unwrap_or_default()
    );
    write_atomic(&dir.join("run.toml"), text.as_bytes())
}

fn id_cols(id: &CellId) -> Vec<String> {
    vec![id.label.clone(), id.variant.clone(), id.seed.to_string()]
}

fn r_matrix(res: &CellResults, split: EvalSplit, t: usize) -> RMatrix {
    let mut m = RMatrix::new(t);
    for c in res.r_cells.iter().filter(|c| c.split == split) {
        m.set(c.after_domain, c.eval_domain, c.wr);
    }
    m
}

/// The continual-learning metrics of one cell and split (only those that are defined).
pub fn continual_metrics(res: &CellResults, split: EvalSplit, domains: &[String]) -> Vec<(&'static str, f64)> {
    let t = domains.len();
    let m = r_matrix(res, split, t);
    let mut out = Vec::new();
    let mut put = |name: &'static str, v: Option<f64>| {
        if let Some(v) = v {
            out.push((name, v));
        }
    };
    put("acc", m.acc());
    put("bwt", m.bwt());
    if split == EvalSplit::Test {
        let baseline: Option<Vec<f64>> = domains
            .iter()
            .map(|d| {
                res.curves.iter().find(|c| c.segment == -1 && c.split == split && &c.eval_domain == d).map(|c| c.wr)
            })
            .collect();
        put("fwt", baseline.and_then(|b| m.fwt(&b)));
    }
    put("forgetting", m.forgetting());
    put("learning_accuracy", m.learning_accuracy());
    // AUC of the domain-averaged WR curve, over the evaluations that cover every domain.
    let mut by_eval: BTreeMap<(u64, i64), Vec<f64>> = BTreeMap::new();
    for c in res.curves.iter().filter(|c| c.split == split) {
        by_eval.entry((c.epoch, c.segment)).or_default().push(c.wr);
    }
    let points: Vec<(f64, f64)> = by_eval
        .iter()
        .filter(|(_, v)| v.len() == t)
        .map(|((e, _), v)| (*e as f64, v.iter().sum::<f64>() / t as f64))
        .collect();
    // Several evaluations can share an epoch (after the last epoch and after consolidation):
    // keep the later one, which is the state the model stays in.
    let mut dedup: Vec<(f64, f64)> = Vec::new();
    for (x, y) in points {
        match dedup.last_mut() {
            Some(last) if last.0 == x => last.1 = y,
            _ => dedup.push((x, y)),
        }
    }
    let (xs, ys): (Vec<f64>, Vec<f64>) = dedup.into_iter().unzip();
    put("auc_wr", normalized_auc(&xs, &ys));
    // Within-domain retention: the trajectory-level R matrix (`seen` only).
    if split == EvalSplit::Seen {
        let cells: Vec<(i64, &str, &str, f64)> = res
            .trajectory_cells
            .iter()
            .map(|c| (c.after_segment as i64, c.after_trajectory.as_str(), c.trajectory.as_str(), c.wr))
            .collect();
        let (_, tm) = crate::metrics::trajectory_matrix(&cells);
        if tm.size() >= 2 {
            let values = [
                ("trajectory_acc", tm.acc()),
                ("trajectory_bwt", tm.bwt()),
                ("trajectory_forgetting", tm.forgetting()),
                ("trajectory_learning_accuracy", tm.learning_accuracy()),
            ];
            out.extend(values.into_iter().filter_map(|(name, v)| Some((name, v?))));
        }
    }
    out
}

/// Writes every CSV of the run; returns their paths.
pub fn write_csvs(ctx: &RunCtx, dir: &Path, cells: &[(CellId, CellResults)]) -> Result<Vec<PathBuf>> {
    let p = &ctx.protocol;
    let k = p.recall_k;
    let mut files = Vec::new();
    let mut write = |name: &str, t: &CsvTable| -> Result<()> {
        let path = dir.join(name);
        t.write(&path)?;
        files.push(path);
        Ok(())
    };

    let mut header: Vec<String> =
        ["method", "variant", "seed", "epoch", "segment", "train_domain", "eval_domain", "split", "queries"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    header.extend((1..=k).map(|i| format!("r@{i}")));
    header.push("wr".into());
    let mut curves = CsvTable::new(header);
    let mut recall = CsvTable::new(["method", "variant", "seed", "eval_domain", "split", "queries", "k", "recall"]);
    let mut rmat = CsvTable::new(["method", "variant", "seed", "split", "after_domain", "eval_domain", "wr"]);
    let mut metrics = CsvTable::new(["method", "variant", "seed", "split", "metric", "value"]);
    let mut train = CsvTable::new(["method", "variant", "seed", "epoch", "segment", "train_domain", "loss", "samples"]);
    let mut losses = CsvTable::new(["method", "variant", "seed", "epoch", "segment", "train_domain", "term", "value"]);
    let mut memory = CsvTable::new([
        "method",
        "variant",
        "seed",
        "epoch",
        "segment",
        "stage",
        "quantity",
        "group_kind",
        "group",
        "value",
    ]);
    let mut timings = CsvTable::new(["method", "variant", "seed", "segment", "phase", "seconds"]);
    let mut resources = CsvTable::new([
        "method",
        "variant",
        "seed",
        "parameters",
        "descriptor_dim",
        "memory_store_bytes",
        "keeps_raw_frames",
        "process_peak_rss_bytes",
        "concurrent_cells",
    ]);
    // Cells of checkpoints written before the per-cell peaks: this process's.
    let peak = crate::resources::peak_rss_bytes();
    let mut queries = CsvTable::new([
        "method",
        "variant",
        "seed",
        "epoch",
        "after_domain",
        "eval_domain",
        "trajectory",
        "frame",
        "x",
        "y",
        "scored",
        "correct",
        "top1_score",
        "confidence",
    ]);
    let mut pca = CsvTable::new([
        "method",
        "variant",
        "seed",
        "epoch",
        "after_domain",
        "eval_domain",
        "trajectory",
        "frame",
        "pc1",
        "pc2",
    ]);
    let mut matrices: Vec<(String, CsvTable)> = Vec::new();
    let mut traj = CsvTable::new([
        "method",
        "variant",
        "seed",
        "after_segment",
        "after_trajectory",
        "domain",
        "trajectory",
        "queries",
        "wr",
    ]);

    for (id, res) in cells {
        for c in &res.curves {
            let mut row = id_cols(id);
            row.extend([
                c.epoch.to_string(),
                c.segment.to_string(),
                c.train_domain.clone(),
                c.eval_domain.clone(),
                c.split.as_str().into(),
                c.queries.to_string(),
            ]);
            row.extend((0..k).map(|i| c.recall.get(i).map(|&v| fmt_f64(v)).unwrap_or_default()));
            row.push(fmt_f64(c.wr));
            curves.push(row);
        }
        // Final recall@k: the last evaluation (after the last domain's consolidation).
        if let Some(last) = res.curves.last() {
            for c in res.curves.iter().filter(|c| c.epoch == last.epoch && c.segment == last.segment) {
                for (i, &v) in c.recall.iter().enumerate() {
                    let mut row = id_cols(id);
                    row.extend([
                        c.eval_domain.clone(),
                        c.split.as_str().into(),
                        c.queries.to_string(),
                        (i + 1).to_string(),
                        fmt_f64(v),
                    ]);
                    recall.push(row);
                }
            }
        }
        for c in &res.r_cells {
            let mut row = id_cols(id);
            row.extend([
                c.split.as_str().into(),
                p.domains[c.after_domain].clone(),
                p.domains[c.eval_domain].clone(),
                fmt_f64(c.wr),
            ]);
            rmat.push(row);
        }
        for c in &res.trajectory_cells {
            let mut row = id_cols(id);
            row.extend([
                c.after_segment.to_string(),
                c.after_trajectory.clone(),
                c.domain.clone(),
                c.trajectory.clone(),
                c.queries.to_string(),
                fmt_f64(c.wr),
            ]);
            traj.push(row);
        }
        for split in [EvalSplit::Seen, EvalSplit::Test] {
            for (name, v) in continual_metrics(res, split, &p.domains) {
                let mut row = id_cols(id);
                row.extend([split.as_str().into(), name.into(), fmt_f64(v)]);
                metrics.push(row);
            }
        }
        for t in &res.train {
            // The key of a train row (cell and epoch), shared by train.csv and losses.csv.
            let mut key = id_cols(id);
            key.extend([t.epoch.to_string(), t.segment.to_string(), t.train_domain.clone()]);
            let mut row = key.clone();
            row.extend([t.loss.map(fmt_f64).unwrap_or_default(), t.samples.to_string()]);
            train.push(row);
            for (term, v) in &t.terms {
                let mut row = key.clone();
                row.extend([term.clone(), fmt_f64(*v)]);
                losses.push(row);
            }
        }
        for m in &res.memory {
            let mut row = id_cols(id);
            row.extend([
                m.epoch.to_string(),
                m.segment.to_string(),
                m.stage.clone(),
                m.quantity.clone(),
                m.group_kind.clone(),
                m.group.clone(),
                fmt_f64(m.value),
            ]);
            memory.push(row);
        }
        for t in &res.timings {
            let mut row = id_cols(id);
            row.extend([t.segment.to_string(), t.phase.clone(), format!("{:.6}", t.seconds)]);
            timings.push(row);
        }
        for q in &res.queries {
            let mut row = id_cols(id);
            let f = |v: f32| if v.is_finite() { v.to_string() } else { String::new() };
            row.extend([
                q.epoch.to_string(),
                q.after_domain.clone(),
                q.eval_domain.clone(),
                q.trajectory.clone(),
                q.frame.to_string(),
                fmt_f64(q.x),
                fmt_f64(q.y),
                u8::from(q.outcome.scored).to_string(),
                u8::from(q.outcome.correct).to_string(),
                f(q.outcome.top1_score),
                f(q.outcome.confidence),
            ]);
            queries.push(row);
        }
        for v in &res.pca {
            let mut row = id_cols(id);
            row.extend([
                v.epoch.to_string(),
                v.after_domain.clone(),
                v.eval_domain.clone(),
                v.trajectory.clone(),
                v.frame.to_string(),
                fmt_f64(v.pc1),
                fmt_f64(v.pc2),
            ]);
            pca.push(row);
        }
        for v in &res.similarity {
            // One dense matrix per file: rows are reference frames, columns query frames.
            let mut header = vec!["ref_frame".to_string()];
            header.extend(v.queries.iter().map(|q| q.to_string()));
            let mut t = CsvTable::new(header);
            for (r, rf) in v.references.iter().enumerate() {
                let mut row = vec![rf.to_string()];
                row.extend(v.values[r * v.queries.len()..(r + 1) * v.queries.len()].iter().map(|x| format!("{x:.4}")));
                t.push(row);
            }
            matrices.push((similarity_file(&id.label, &id.variant, id.seed, &v.after_domain, &v.eval_domain), t));
        }
        let mut row = id_cols(id);
        row.extend([
            res.parameters.to_string(),
            res.descriptor_dim.to_string(),
            res.memory_store_bytes.to_string(),
            res.keeps_raw_frames.to_string(),
            res.peak_rss_bytes.or(peak).map(|b| b.to_string()).unwrap_or_default(),
            res.concurrent_cells.map(|n| n.to_string()).unwrap_or_default(),
        ]);
        resources.push(row);
    }
    write("curves.csv", &curves)?;
    write("recall_at_k.csv", &recall)?;
    write("r_matrix.csv", &rmat)?;
    write("trajectory_r.csv", &traj)?;
    write("continual_metrics.csv", &metrics)?;
    write("train.csv", &train)?;
    write("losses.csv", &losses)?;
    write("memory.csv", &memory)?;
    write("timings.csv", &timings)?;
    write("resources.csv", &resources)?;
    write("queries.csv", &queries)?;
    write("pca.csv", &pca)?;
    for (name, t) in &matrices {
        write(&format!("similarity/{name}"), t)?;
    }
    Ok(files)
}
