//! `bench aggregate`: merges run directories (seeds, shards, machines) into one.
//!
//! What may differ between the merged runs: the seeds, the shard, the set of methods (a
//! method variant present in several runs must have the same kind and parameters), the
//! paths that depend on the machine (`datasets_file`, `output_dir`, the dataset's
//! `cache_dir`). Everything else of the resolved protocol, the dataset entry and the
//! dataset's manifest hash must be equal; otherwise the runs are refused with the list of
//! differences. A cell (method, variant, seed) may come from one run only.
//!
//! The output directory holds the merged per-seed CSVs (rows in the protocol's cell
//! order, so the n shards of a run merge into exactly the files of the unsharded run),
//! a `run.toml` with the merged protocol and the sources, and per CSV a
//! `summary/<name>` with `mean`, `std` (sample standard deviation over seeds, empty
//! below two) and `n` per cell of the table (rows of one seed with the same key, such as
//! the phases of timings.csv, are summed first).
//!
//! Runs computed by different builds may be merged (a protocol's cells finished over
//! several sessions or machines): each source in `run.toml` keeps its `git_revision` (an
//! aggregate merged again, its sources' `git_revisions`), `bench aggregate` prints a note
//! when they differ, and the report says so in bold.
use crate::error::{Error, Result};
use crate::metrics::mean_std;
use crate::output::{fmt_f64, write_atomic, CsvTable};
use crate::rundir::{push_new, read_csv, stored, RunRecord, RUN_CSVS};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Folder of per-cell files (named after their cell) merged by copying.
const CELL_FILES: &str = "similarity";

const MACHINE_KEYS: &[&str] = &["datasets_file", "output_dir", "cache_dir", "root", "path"];

fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, String)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                if MACHINE_KEYS.contains(&k.as_str()) {
                    continue;
                }
                flatten(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, v, out);
            }
        }
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

/// The differences between two runs that forbid merging them (empty: they may be merged).
pub fn differences(a: &RunRecord, b: &RunRecord) -> Vec<String> {
    let mut diffs = Vec::new();
    let strip = |p: &toml::Table| {
        let mut p = p.clone();
        p.remove("seeds");
        p.remove("methods");
        toml::Value::Table(p)
    };
    let mut compare = |what: &str, x: &toml::Value, y: &toml::Value| {
        let (mut fx, mut fy) = (Vec::new(), Vec::new());
        flatten("", x, &mut fx);
        flatten("", y, &mut fy);
        let mx: HashMap<_, _> = fx.iter().cloned().collect();
        let my: HashMap<_, _> = fy.iter().cloned().collect();
        let mut keys: Vec<&String> = mx.keys().chain(my.keys()).collect();
        keys.sort();
        keys.dedup();
        for k in keys {
            let (vx, vy) = (mx.get(k), my.get(k));
            if vx != vy {
                let show = |v: Option<&String>| v.cloned().unwrap_or_else(|| "(absent)".into());
                diffs.push(format!("{what}{k}: {} vs {}", show(vx), show(vy)));
            }
        }
    };
    compare("protocol.", &strip(&a.protocol), &strip(&b.protocol));
    compare("dataset.", &toml::Value::Table(a.dataset.clone()), &toml::Value::Table(b.dataset.clone()));
    for key in ["dataset_manifest_hash", "frame_shape"] {
        if a.str(key) != b.str(key) {
            diffs.push(format!("run.{key}: {} vs {}", a.str(key), b.str(key)));
        }
    }
    let bm: HashMap<_, _> = b.methods().into_iter().collect();
    for (id, body) in a.methods() {
        if let Some(other) = bm.get(&id) {
            if other != &body {
                let (mut fx, mut fy) = (Vec::new(), Vec::new());
                flatten("", &body, &mut fx);
                flatten("", other, &mut fy);
                let my: HashMap<_, _> = fy.into_iter().collect();
                let changed: Vec<String> = fx
                    .iter()
                    .filter(|(k, v)| my.get(k) != Some(v))
                    .map(|(k, v)| format!("{k} = {v} vs {}", my.get(k).cloned().unwrap_or_else(|| "(absent)".into())))
                    .collect();
                diffs.push(format!("method {}/{}: {}", id.0, id.1, changed.join(", ")));
            }
        }
    }
    diffs
}

/// What [`aggregate`] wrote.
#[derive(Debug, Clone)]
pub struct AggregateSummary {
    pub cells: usize,
    pub seeds: Vec<i64>,
    pub files: Vec<PathBuf>,
    /// Distinct git revisions of the merged runs' binaries (more than one: say so).
    pub revisions: Vec<String>,
}

/// Merges the runs in `dirs` into `out` (see the module documentation).
pub fn aggregate(dirs: &[PathBuf], out: &Path) -> Result<AggregateSummary> {
    if dirs.is_empty() {
        return Err(Error::Invalid("bench aggregate: name at least one run directory".into()));
    }
    let runs: Vec<RunRecord> = dirs.iter().map(|d| RunRecord::load(d)).collect::<Result<_>>()?;
    let canon: Vec<PathBuf> = dirs.iter().map(|d| std::fs::canonicalize(d).unwrap_or_else(|_| d.clone())).collect();
    for (i, c) in canon.iter().enumerate() {
        if canon[..i].contains(c) {
            return Err(Error::Run {
                path: dirs[i].clone(),
                message: "named twice: each run may be merged once".into(),
            });
        }
    }
    for r in &runs[1..] {
        let d = differences(&runs[0], r);
        if !d.is_empty() {
            return Err(Error::Run {
                path: r.dir.clone(),
                message: format!(
                    "cannot be merged with {}: the runs differ in more than seeds, shards and methods:\n  {}",
                    runs[0].dir.display(),
                    d.join("\n  ")
                ),
            });
        }
    }
    // Merged order: methods and seeds in order of first appearance.
    let mut methods: Vec<((String, String), toml::Value)> = Vec::new();
    let mut seeds: Vec<i64> = Vec::new();
    for r in &runs {
        for m in r.methods() {
            if !methods.iter().any(|(id, _)| id == &m.0) {
                methods.push(m);
            }
        }
        for s in r.seeds() {
            if !seeds.contains(&s) {
                seeds.push(s);
            }
        }
    }
    let method_pos: HashMap<(String, String), usize> =
        methods.iter().enumerate().map(|(i, (id, _))| (id.clone(), i)).collect();
    let seed_pos: HashMap<String, usize> = seeds.iter().enumerate().map(|(i, s)| (s.to_string(), i)).collect();
    let cell_key = |row: &[String]| -> (usize, usize) {
        (
            method_pos.get(&(row[0].clone(), row[1].clone())).copied().unwrap_or(usize::MAX),
            seed_pos.get(&row[2]).copied().unwrap_or(usize::MAX),
        )
    };

    // Which run holds which cell (from resources.csv, one row per cell; else curves.csv).
    let mut owner: HashMap<(String, String, String), PathBuf> = HashMap::new();
    // Everything is built in memory first: a refused merge writes nothing.
    let mut tables: Vec<(PathBuf, CsvTable)> = Vec::new();
    for &(name, values, dropped) in RUN_CSVS {
        let mut header: Option<(Vec<String>, PathBuf)> = None;
        let mut rows: Vec<Vec<String>> = Vec::new();
        for r in &runs {
            let path = r.dir.join(name);
            if stored(&path).is_none() {
                continue;
            }
            let csv = read_csv(&path)?;
            match &header {
                None => header = Some((csv.header.clone(), path.clone())),
                Some((h, first)) if h != &csv.header => {
                    return Err(Error::Run {
                        path: path.clone(),
                        message: format!("its columns differ from those of {}", first.display()),
                    })
                }
                _ => {}
            }
            if name == "resources.csv" || name == "curves.csv" {
                for row in &csv.rows {
                    let cell = (row[0].clone(), row[1].clone(), row[2].clone());
                    if let Some(prev) = owner.get(&cell) {
                        if prev != &r.dir {
                            return Err(Error::Run {
                                path: r.dir.clone(),
                                message: format!(
                                    "cell {}/{} seed {} is also in {}: each cell must come from one run",
                                    cell.0,
                                    cell.1,
                                    cell.2,
                                    prev.display()
                                ),
                            });
                        }
                    } else {
                        owner.insert(cell, r.dir.clone());
                    }
                }
            }
            rows.extend(csv.rows);
        }
        let Some((header, _)) = header else { continue };
        rows.sort_by_key(|row| cell_key(row));
        let mut t = CsvTable::new(header.clone());
        for row in &rows {
            t.push(row.clone());
        }
        tables.push((out.join(name), t));
        if !values.is_empty() {
            tables.push((out.join("summary").join(name), summarize(&header, &rows, values, dropped, name)));
        }
    }
    // Similarity matrices: one file per cell and view; a name in two runs is a cell in two.
    let mut copies: Vec<(PathBuf, PathBuf)> = Vec::new();
    for r in &runs {
        let Ok(entries) = std::fs::read_dir(r.dir.join(CELL_FILES)) else { continue };
        let mut names: Vec<PathBuf> = entries.flatten().map(|e| e.path()).filter(|p| p.is_file()).collect();
        names.sort();
        for src in names {
            let dst = out.join(CELL_FILES).join(src.file_name().unwrap_or_default());
            if let Some((other, _)) = copies.iter().find(|(_, d)| d == &dst) {
                return Err(Error::Run {
                    path: src.clone(),
                    message: format!("also in {}: each cell must come from one run", other.display()),
                });
            }
            copies.push((src, dst));
        }
    }
    let mut files = Vec::new();
    for (src, dst) in &copies {
        let bytes = std::fs::read(src).map_err(|e| Error::io(src, e))?;
        write_atomic(dst, &bytes)?;
        files.push(dst.clone());
    }
    for (path, t) in &tables {
        t.write(path)?;
        files.push(path.clone());
    }

    // run.toml: the first run's record with the merged methods and seeds, and the sources.
    let mut protocol = runs[0].protocol.clone();
    protocol.insert("seeds".into(), toml::Value::Array(seeds.iter().map(|&s| toml::Value::Integer(s)).collect()));
    protocol.insert(
        "methods".into(),
        toml::Value::Array(
            methods
                .iter()
                .map(|((label, variant), body)| {
                    let mut t = toml::Table::new();
                    t.insert("label".into(), toml::Value::String(label.clone()));
                    if let Some(b) = body.as_table() {
                        if let Some(k) = b.get("kind") {
                            t.insert("kind".into(), k.clone());
                        }
                    }
                    t.insert("variant".into(), toml::Value::String(variant.clone()));
                    if let Some(p) = body.get("params") {
                        t.insert("params".into(), p.clone());
                    }
                    toml::Value::Table(t)
                })
                .collect(),
        ),
    );
    let mut run = runs[0].run.clone();
    run.insert(
        "id".into(),
        toml::Value::String(out.file_name().map(|n| n.to_string_lossy().into()).unwrap_or_default()),
    );
    run.insert("status".into(), toml::Value::String("complete".into()));
    run.insert("kind".into(), toml::Value::String("aggregate".into()));
    run.insert("shard".into(), toml::Value::String("merged".into()));
    for k in ["command", "protocol_hash", "git_revision", "shard_cells"] {
        run.remove(k);
    }
    let mut sources = Vec::new();
    for r in &runs {
        let mut t = toml::Table::new();
        t.insert("dir".into(), toml::Value::String(r.dir.display().to_string()));
        for k in ["id", "shard", "shard_cells", "git_revision", "command", "protocol_hash", "seed_independent"] {
            if let Some(v) = r.run.get(k) {
                t.insert(k.into(), v.clone());
            }
        }
        if r.sources > 0 && !r.revisions.is_empty() {
            // An aggregate merged again: keep the revisions of its own sources.
            t.insert(
                "git_revisions".into(),
                toml::Value::Array(r.revisions.iter().map(|v| toml::Value::String(v.clone())).collect()),
            );
        }
        sources.push(toml::Value::Table(t));
    }
    let mut doc = toml::Table::new();
    doc.insert("run".into(), toml::Value::Table(run));
    doc.insert("sources".into(), toml::Value::Array(sources));
    doc.insert("protocol".into(), toml::Value::Table(protocol));
    if !runs[0].dataset.is_empty() {
        doc.insert("dataset".into(), toml::Value::Table(runs[0].dataset.clone()));
    }
    let text = format!(
        "# Aggregate of {} run(s) by `bench aggregate`: merged protocol, sources below.\n{}",
        runs.len(),
        toml::to_string(&doc).map_err(|e| Error::Invalid(format!("cannot encode run.toml: {e}")))?
    );
    write_atomic(&out.join("run.toml"), text.as_bytes())?;
    files.push(out.join("run.toml"));
    let mut revisions: Vec<String> = Vec::new();
    runs.iter().flat_map(|r| &r.revisions).for_each(|r| push_new(&mut revisions, r));
    Ok(AggregateSummary { cells: owner.len(), seeds, files, revisions })
}

/// Mean, sample std and n over seeds of each value column per key (see module doc).
fn summarize(header: &[String], rows: &[Vec<String>], values: &[&str], dropped: &[&str], name: &str) -> CsvTable {
    let is_value = |h: &str| values.contains(&h) || (name == "curves.csv" && h.starts_with("r@"));
    let key_cols: Vec<usize> = (0..header.len())
        .filter(|&i| i != 2 && !is_value(&header[i]) && !dropped.contains(&header[i].as_str()))
        .collect();
    let value_cols: Vec<usize> = (0..header.len()).filter(|&i| is_value(&header[i])).collect();
    // key → quantity → seed → sum, in order of first appearance.
    let mut order: Vec<Vec<String>> = Vec::new();
    let mut groups: HashMap<Vec<String>, Vec<Vec<(String, f64)>>> = HashMap::new();
    for row in rows {
        let key: Vec<String> = key_cols.iter().map(|&i| row[i].clone()).collect();
        let entry = groups.entry(key.clone()).or_insert_with(|| {
            order.push(key);
            vec![Vec::new(); value_cols.len()]
        });
        for (q, &c) in value_cols.iter().enumerate() {
            let Ok(v) = row[c].parse::<f64>() else { continue };
            let seed = &row[2];
            match entry[q].iter_mut().find(|(s, _)| s == seed) {
                Some((_, acc)) => *acc += v,
                None => entry[q].push((seed.clone(), v)),
            }
        }
    }
    let mut out_header: Vec<String> = key_cols.iter().map(|&i| header[i].clone()).collect();
    out_header.extend(["quantity", "mean", "std", "n"].map(String::from));
    let mut t = CsvTable::new(out_header);
    for key in &order {
        for (q, &c) in value_cols.iter().enumerate() {
            let vals: Vec<f64> = groups[key][q].iter().map(|(_, v)| *v).collect();
            if vals.is_empty() {
                continue;
            }
            let (mean, std) = mean_std(&vals);
            let mut row = key.clone();
            row.push(header[c].clone());
            row.push(fmt_f64(mean));
            row.push(std.map(fmt_f64).unwrap_or_default());
            row.push(vals.len().to_string());
            t.push(row);
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_std_by_hand() {
        // 1, 2, 4: mean 7/3, deviations −4/3, −1/3, 5/3 → squares 16/9 + 1/9 + 25/9 = 42/9,
        // over n − 1 = 2 → 7/3.
        let (m, s) = mean_std(&[1.0, 2.0, 4.0]);
        assert!((m - 7.0 / 3.0).abs() < 1e-12);
        assert!((s.unwrap() - (7.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_std(&[5.0]), (5.0, None));
    }
}
