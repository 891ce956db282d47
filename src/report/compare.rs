//! `bench compare`: the paper's results table across protocols (a City and a Campus run).
use super::data::{final_means, fmt_stat, FinalMeans, RunData};
use super::tables::Table;
use crate::error::{Error, Result};
use crate::output::write_atomic;
use std::path::{Path, PathBuf};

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
