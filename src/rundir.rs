//! A run directory as the commands that read it see it (`bench aggregate`, `bench status`,
//! `bench report`, `bench results`): its `run.toml` ([`RunRecord`]), its per-seed CSVs
//! read whole ([`read_csv`], plain or gzip-compressed as committed example reports store
//! them) and the names of its per-cell files. The runner writes what this module reads;
//! readers need nothing of the runner.
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The per-seed CSVs a run writes (the runner's `outputs`), with the columns that are
/// values (summarized by `bench aggregate`) rather than keys. Columns listed in the third field are neither (dropped from the summary).
pub const RUN_CSVS: &[(&str, &[&str], &[&str])] = &[
    ("curves.csv", &["wr"], &["queries"]),
    ("recall_at_k.csv", &["recall"], &["queries"]),
    ("r_matrix.csv", &["wr"], &[]),
    ("trajectory_r.csv", &["wr"], &["queries"]),
    ("continual_metrics.csv", &["value"], &[]),
    ("train.csv", &["loss", "samples"], &[]),
    ("losses.csv", &["value"], &[]),
    ("memory.csv", &["value"], &[]),
    ("timings.csv", &["seconds"], &[]),
    ("resources.csv", &["parameters", "memory_store_bytes", "process_peak_rss_bytes"], &[]),
    // Per-query and per-frame views: merged, not summarized.
    ("queries.csv", &[], &[]),
    ("pca.csv", &[], &[]),
];

/// One run directory, read.
#[derive(Debug, Clone)]
pub struct RunRecord {
    pub dir: PathBuf,
    pub run: toml::Table,
    pub protocol: toml::Table,
    pub dataset: toml::Table,
    /// How many runs a `bench aggregate` directory merged (its `[[sources]]`; 0 for a run).
    pub sources: usize,
    /// Distinct git revisions of the binaries that computed the results, in order of first
    /// appearance: the run's own, or those of an aggregate's sources (empty when unknown).
    pub revisions: Vec<String>,
}

impl RunRecord {
    /// Reads `dir/run.toml`; the run must be complete.
    pub fn load(dir: &Path) -> Result<RunRecord> {
        let rec = RunRecord::read(dir)?;
        let status = rec.str("status");
        if status != "complete" {
            return Err(Error::Run {
                path: dir.join("run.toml"),
                message: format!(
                    "the run is not complete (status `{status}`); finish it with `bench run … --resume` first"
                ),
            });
        }
        Ok(rec)
    }

    /// Reads `dir/run.toml` of a run in any state (running, interrupted, complete).
    pub fn read(dir: &Path) -> Result<RunRecord> {
        let path = dir.join("run.toml");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::Run {
            path: dir.to_path_buf(),
            message: format!("not a run directory: cannot read run.toml ({e})"),
        })?;
        let doc: toml::Table = text
            .parse()
            .map_err(|e| Error::Run { path: path.clone(), message: format!("run.toml does not parse: {e}") })?;
        let table = |k: &str| doc.get(k).and_then(|v| v.as_table()).cloned();
        let run = table("run").ok_or_else(|| Error::Run { path: path.clone(), message: "no [run] table".into() })?;
        let protocol = table("protocol")
            .ok_or_else(|| Error::Run { path: path.clone(), message: "no [protocol] table".into() })?;
        let source_tables = doc.get("sources").and_then(|s| s.as_array()).cloned().unwrap_or_default();
        let mut revisions: Vec<String> = Vec::new();
        let mut add = |v: Option<&toml::Value>| match v {
            Some(toml::Value::String(r)) => push_new(&mut revisions, r),
            Some(toml::Value::Array(a)) => {
                a.iter().filter_map(|r| r.as_str()).for_each(|r| push_new(&mut revisions, r))
            }
            _ => {}
        };
        add(run.get("git_revision"));
        for src in &source_tables {
            add(src.get("git_revision"));
            add(src.get("git_revisions"));
        }
        Ok(RunRecord {
            dir: dir.to_path_buf(),
            run,
            protocol,
            dataset: table("dataset").unwrap_or_default(),
            sources: source_tables.len(),
            revisions,
        })
    }

    /// A string of the `[run]` table ("" when absent).
    pub fn str(&self, key: &str) -> &str {
        self.run.get(key).and_then(|v| v.as_str()).unwrap_or("")
    }

    /// (label, variant) → (kind, params) of the protocol's methods, in order.
    pub fn methods(&self) -> Vec<((String, String), toml::Value)> {
        let mut out = Vec::new();
        if let Some(arr) = self.protocol.get("methods").and_then(|v| v.as_array()) {
            for m in arr {
                let get = |k: &str| m.get(k).and_then(|v| v.as_str()).unwrap_or("").to_string();
                let mut body = m.as_table().cloned().unwrap_or_default();
                body.remove("label");
                body.remove("variant");
                out.push(((get("label"), get("variant")), toml::Value::Table(body)));
            }
        }
        out
    }

    /// The protocol's seeds.
    pub fn seeds(&self) -> Vec<i64> {
        self.protocol
            .get("seeds")
            .and_then(|v| v.as_array())
            .map(|a| a.iter().filter_map(|v| v.as_integer()).collect())
            .unwrap_or_default()
    }
}

/// Appends `r` to `list` unless it is empty or already there (first appearance order).
pub(crate) fn push_new(list: &mut Vec<String>, r: &str) {
    if !r.is_empty() && !list.iter().any(|x| x == r) {
        list.push(r.to_string());
    }
}

/// The first 7 characters of a git revision, as `git log --oneline` shows it, keeping the
/// `-dirty` mark of a build from a modified tree.
pub fn short_revision(r: &str) -> String {
    let (rev, dirty) = r.strip_suffix("-dirty").map_or((r, ""), |h| (h, "-dirty"));
    format!("{}{dirty}", rev.get(..7).unwrap_or(rev))
}

/// Keys of the protocol and dataset entry that depend on the machine, not the experiment.
/// A CSV read whole: header and rows.
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    /// Index of column `name`.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }
}

/// `path` itself when it exists, else its gzip-compressed copy `<path>.gz` when that exists
/// (committed example reports compress their large CSVs; `scripts/example-report.sh`).
pub fn stored(path: &Path) -> Option<PathBuf> {
    if path.exists() {
        return Some(path.to_path_buf());
    }
    let mut gz = path.as_os_str().to_owned();
    gz.push(".gz");
    let gz = PathBuf::from(gz);
    gz.exists().then_some(gz)
}

/// A reader of a run file as [`stored`] finds it, decompressed when it is `.gz`.
pub fn open_stored(path: &Path) -> Result<Box<dyn std::io::Read>> {
    let found =
        stored(path).ok_or_else(|| Error::Run { path: path.into(), message: "not found (nor a .gz copy)".into() })?;
    let file = std::fs::File::open(&found).map_err(|e| Error::io(&found, e))?;
    Ok(if found.extension().is_some_and(|x| x == "gz") {
        Box::new(flate2::read::GzDecoder::new(std::io::BufReader::new(file)))
    } else {
        Box::new(std::io::BufReader::new(file))
    })
}

/// Reads a run CSV (columns must start with method,variant,seed; every row complete), or
/// its `.gz` copy.
pub fn read_csv(path: &Path) -> Result<Csv> {
    let mut r = csv::Reader::from_reader(open_stored(path)?);
    let header: Vec<String> = r
        .headers()
        .map_err(|e| Error::Run { path: path.into(), message: format!("unreadable header: {e}") })?
        .iter()
        .map(String::from)
        .collect();
    if header.len() < 3 || header[..3] != ["method", "variant", "seed"] {
        return Err(Error::Run {
            path: path.into(),
            message: "expected the columns to start with method,variant,seed".into(),
        });
    }
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let rec = rec.map_err(|e| Error::Run { path: path.into(), message: format!("row {}: {e}", i + 2) })?;
        if rec.len() != header.len() {
            return Err(Error::Run {
                path: path.into(),
                message: format!("row {}: {} fields, the header has {}", i + 2, rec.len(), header.len()),
            });
        }
        rows.push(rec.iter().map(String::from).collect());
    }
    Ok(Csv { header, rows })
}

/// File name of a similarity matrix in `similarity/`: method, variant, seed, the domain
/// trained last (`none`: untrained) and the evaluated domain, separated by `__`.
pub fn similarity_file(label: &str, variant: &str, seed: u64, after: &str, eval: &str) -> String {
    format!("{label}__{variant}__seed{seed}__after-{after}__{eval}.csv")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_revisions_keep_the_dirty_mark() {
        assert_eq!(short_revision("3b02ee7f87b0712e32e9c877c5f100bc42b0ebbe"), "3b02ee7");
        assert_eq!(short_revision("3b02ee7f87b0712e32e9c877c5f100bc42b0ebbe-dirty"), "3b02ee7-dirty");
        assert_eq!(short_revision("fixture"), "fixture");
        assert_eq!(short_revision("abc-dirty"), "abc-dirty");
    }
}
