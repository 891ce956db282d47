//! `bench results <run-dir>... --out docs/results.md`: the results summary, assembled from
//! the tables `bench report` wrote into each run directory (`tables/final_wr.md`,
//! `tables/claims.md`, `tables/controls.md` when the run has one) and the run's `run.toml` (protocol, seeds, the builds that computed
//! the cells), never retyped. `tests/integration/docs.rs` regenerates `docs/results.md` from the
//! committed example reports and fails when the file differs, so the summary cannot drift
//! from the reports it quotes.
use crate::error::{Error, Result};
use crate::rundir::{short_revision, RunRecord};
use std::path::{Component, Path, PathBuf};

/// What the summary says about one run directory (from its `run.toml`).
struct RunInfo {
    protocol: String,
    description: String,
    dataset: String,
    seeds: Vec<i64>,
    epochs: i64,
    revisions: Vec<String>,
    synthetic: bool,
}

fn read_info(dir: &Path) -> Result<RunInfo> {
    let rec = RunRecord::load(dir)?;
    let s = |k: &str| rec.protocol.get(k).and_then(|x| x.as_str()).unwrap_or("").to_string();
    let seeds = rec
        .protocol
        .get("seeds")
        .and_then(|x| x.as_array())
        .map(|a| a.iter().filter_map(|x| x.as_integer()).collect())
        .unwrap_or_default();
    let kind = rec.dataset.get("kind").and_then(|v| v.as_str()).unwrap_or("");
    let miniature = rec.dataset.get("miniature").and_then(|v| v.as_bool()).unwrap_or(false);
    Ok(RunInfo {
        protocol: s("name"),
        description: s("description"),
        synthetic: super::synthetic_dataset(&s("dataset"), kind, miniature),
        dataset: s("dataset"),
        seeds,
        epochs: rec.protocol.get("epochs_per_segment").and_then(|x| x.as_integer()).unwrap_or(0),
        revisions: rec.revisions.iter().map(|r| short_revision(r)).collect(),
    })
}

/// `path` relative to `base` (both relative to the same directory, no `..` in either).
fn relative_to(path: &Path, base: &Path) -> String {
    let parts = |p: &Path| -> Vec<String> {
        p.components()
            .filter_map(|c| match c {
                Component::Normal(s) => Some(s.to_string_lossy().into_owned()),
                _ => None,
            })
            .collect()
    };
    let (p, b) = (parts(path), parts(base));
    let common = p.iter().zip(&b).take_while(|(a, b)| a == b).count();
    let mut out: Vec<String> = std::iter::repeat_n("..".to_string(), b.len() - common).collect();
    out.extend(p[common..].iter().cloned());
    out.join("/")
}

fn read_table(dir: &Path, name: &str) -> Result<String> {
    let path = dir.join("tables").join(name);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::Invalid(format!("{}: {e} (run `bench report {}` first)", path.display(), dir.display())))?;
    Ok(text.trim_end().to_string())
}

/// One claim row of a run's `tables/claims.md`: the claim (its "(best other: X)" cut off into
/// `other`), the mean difference, its interval and the verdict.
struct ClaimRow {
    claim: String,
    other: Option<String>,
    mean: String,
    interval: String,
    verdict: String,
}

fn claim_rows(dir: &Path) -> Result<Vec<ClaimRow>> {
    let text = read_table(dir, "claims.md")?;
    let path = dir.join("tables/claims.md");
    let cells = |line: &str| -> Vec<String> {
        line.trim().trim_start_matches('|').trim_end_matches('|').split('|').map(|c| c.trim().to_string()).collect()
    };
    let mut lines = text.lines().filter(|l| l.trim_start().starts_with('|'));
    let header = cells(lines.next().unwrap_or(""));
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h.starts_with(name))
            .ok_or_else(|| Error::Invalid(format!("{}: no column `{name}` in the table's header", path.display())))
    };
    let (c_claim, c_mean, c_int, c_verdict) = (col("claim")?, col("mean")?, col("95 %")?, col("verdict")?);
    let mut rows = Vec::new();
    for line in lines.skip(1) {
        let c = cells(line);
        let get = |i: usize| c.get(i).cloned().unwrap_or_default();
        let full = get(c_claim);
        let (claim, other) = match full.split_once(" (best other: ") {
            Some((a, b)) => (a.to_string(), Some(b.trim_end_matches(')').to_string())),
            None => (full, None),
        };
        rows.push(ClaimRow { claim, other, mean: get(c_mean), interval: get(c_int), verdict: get(c_verdict) });
    }
    Ok(rows)
}

/// The paper's claims at a glance: one row per claim, one column per run directory (its
/// protocol, whether synthetic, the builds that computed it), each cell the verdict with the mean difference and its 95 % interval, read
/// from the runs' `tables/claims.md`. The README quotes this table as it stands
/// (`tests/integration/docs.rs` checks it).
pub fn claims_glance(runs: &[PathBuf]) -> Result<String> {
    let read: Vec<(RunInfo, Vec<ClaimRow>)> =
        runs.iter().map(|r| Ok((read_info(r)?, claim_rows(r)?))).collect::<Result<_>>()?;
    Ok(glance_table(&read))
}

/// [`claims_glance`] of runs already read.
fn glance_table(runs: &[(RunInfo, Vec<ClaimRow>)]) -> String {
    let mut columns = Vec::new();
    let mut order: Vec<String> = Vec::new();
    for (info, rows) in runs {
        for r in rows {
            if !order.contains(&r.claim) {
                order.push(r.claim.clone());
            }
        }
        let synthetic = if info.synthetic { "synthetic, " } else { "real, " };
        let builds = info.revisions.iter().map(|r| format!("`{r}`")).collect::<Vec<_>>().join(", ");
        let builds = if builds.is_empty() { "build unknown".to_string() } else { format!("build {builds}") };
        columns.push((format!("`{}` ({synthetic}{builds})", info.protocol), rows));
    }
    let mut md = format!(
        "| claim | {} |\n|---|{}\n",
        columns.iter().map(|c| c.0.as_str()).collect::<Vec<_>>().join(" | "),
        "---|".repeat(columns.len())
    );
    for claim in &order {
        let cells: Vec<String> = columns
            .iter()
            .map(|(_, rows)| match rows.iter().find(|r| &r.claim == claim) {
                Some(r) => {
                    let vs = r.other.as_ref().map(|o| format!(", vs {o}")).unwrap_or_default();
                    format!("{}: {} {}{vs}", r.verdict, r.mean, r.interval)
                }
                None => "–".into(),
            })
            .collect();
        md.push_str(&format!("| {claim} | {} |\n", cells.join(" | ")));
    }
    md.trim_end().to_string()
}

/// The results summary of the run directories `runs`, for a document to be written at
/// `doc` (its links are relative to the document's folder, which must exist).
pub fn results_doc(runs: &[PathBuf], doc: &Path) -> Result<String> {
    let folder = match doc.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let doc_dir = std::fs::canonicalize(folder).map_err(|e| Error::io(folder, e))?;
    let mut md = String::from(
        "# Results\n\n\
         Generated by `bench results` from the committed example reports' tables (do not edit by\n\
         hand: `tests/integration/docs.rs` fails when this file differs from what the reports give). Each\n\
         section names the protocol, the seeds and the builds that computed its cells. How\n\
         the claims are judged: per-seed differences oriented so that > 0 is the claim, a 95 %\n\
         Student t interval over the seeds (paired by seed), verdict *holds* when the interval\n\
         is above 0, *does not hold* when below, *inconclusive* when it spans 0 or there are\n\
         fewer than 3 seeds.\n",
    );
    let glance_at = md.len();
    let mut read = Vec::new();
    for run in runs {
        let dir = std::fs::canonicalize(run).map_err(|e| Error::io(run, e))?;
        let info = read_info(&dir)?;
        let seeds: Vec<String> = info.seeds.iter().map(|s| s.to_string()).collect();
        let label = if info.synthetic { " (synthetic)" } else { " (real)" };
        md.push_str(&format!("\n## Protocol `{}`{label}\n\n", info.protocol));
        md.push_str(&format!(
            "{}. Dataset `{}`, {} epochs per segment, seeds {}; cells computed by the build{} {}.\n",
            info.description.trim_end_matches('.'),
            info.dataset,
            info.epochs,
            seeds.join(", "),
            if info.revisions.len() == 1 { "" } else { "s" },
            info.revisions.iter().map(|r| format!("`{r}`")).collect::<Vec<_>>().join(", "),
        ));
        if info.synthetic {
            md.push_str("**All numbers of this section are synthetic**, not the paper's real-data results.\n");
        } else {
            md.push_str("**All numbers of this section are measured on real data** (the dataset named above, read from disk).\n");
        }
        let rel = relative_to(&dir, &doc_dir);
        md.push_str(&format!("The whole report: [{rel}/report.md]({rel}/report.md).\n"));
        if dir.join("figures/wr_test.png").is_file() {
            md.push_str(&format!(
                "\n![{}: test WR per domain and averaged vs epoch, mean ± std over seeds{label}]({rel}/figures/wr_test.png)\n",
                info.protocol
            ));
        }
        md.push_str(&format!(
            "\n### Final test WR and continual-learning metrics (`tables/final_wr.md`, mean ± std over seeds)\n\n{}\n",
            read_table(&dir, "final_wr.md")?
        ));
        md.push_str(&format!("\n### The paper's claims (`tables/claims.md`)\n\n{}\n", read_table(&dir, "claims.md")?));
        if dir.join("tables/controls.md").is_file() {
            md.push_str(&format!(
                "\n### The controls (`tables/controls.md`): `joint` an upper bound, each training cell at least `raw`\n\n{}\n",
                read_table(&dir, "controls.md")?
            ));
        }
        read.push((info, claim_rows(&dir)?));
    }
    // The glance table goes first, once every run's tables have been read.
    md.insert_str(
        glance_at,
        &format!(
            "\n## The claims at a glance\n\n\
             Each cell: the verdict, the mean difference over seeds (> 0 is the claim) and its 95 %\n\
             interval; the sections below give the per-seed values.\n\n{}\n",
            glance_table(&read)
        ),
    );
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_climb_out_of_the_document_folder() {
        assert_eq!(relative_to(Path::new("reports/examples/city"), Path::new("docs")), "../reports/examples/city");
        assert_eq!(relative_to(Path::new("docs/x"), Path::new("docs")), "x");
        assert_eq!(relative_to(Path::new("a/b"), Path::new("")), "a/b");
    }

    fn run_with_claims(root: &Path, name: &str, claims: &str) -> PathBuf {
        let run = root.join(name);
        std::fs::create_dir_all(run.join("tables")).unwrap();
        std::fs::write(
            run.join("run.toml"),
            format!("[run]\nstatus = \"complete\"\ngit_revision = \"0123456789\"\n[protocol]\nname = \"{name}\"\ndataset = \"synthetic-x\"\nseeds = [0, 1, 2]\n"),
        )
        .unwrap();
        std::fs::write(run.join("tables/claims.md"), claims).unwrap();
        run
    }

    #[test]
    fn the_glance_table_puts_each_claim_on_one_row_across_protocols() {
        let tmp = tempfile::tempdir().unwrap();
        let head = "| claim | quantity | seeds | per-seed values | per-seed difference | mean | 95 % t interval | verdict |\n|---|---|---|---|---|---|---|---|\n";
        let a = run_with_claims(
            tmp.path(),
            "city",
            &format!(
                "{head}| A forgets less than B | f | 0, 1, 2 | x | d | 0.020 | [0.010, 0.030] | holds |\n\
                 | A reaches the best final WR (best other: ewc) | acc | 0, 1, 2 | x | d | -0.200 | [-0.300, -0.100] | does not hold |\n"
            ),
        );
        let b = run_with_claims(
            tmp.path(),
            "campus",
            &format!(
                "{head}| A reaches the best final WR (best other: joint) | acc | 0, 1, 2 | x | d | -0.050 | [-0.200, 0.100] | inconclusive |\n\
                 | C holds only here | q | 0, 1, 2 | x | d | 0.500 | [0.400, 0.600] | holds |\n"
            ),
        );
        let md = claims_glance(&[a, b]).unwrap();
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "| claim | `city` (synthetic, build `0123456`) | `campus` (synthetic, build `0123456`) |");
        assert_eq!(lines[1], "|---|---|---|");
        assert_eq!(lines[2], "| A forgets less than B | holds: 0.020 [0.010, 0.030] | – |");
        assert_eq!(
            lines[3],
            "| A reaches the best final WR | does not hold: -0.200 [-0.300, -0.100], vs ewc | inconclusive: -0.050 [-0.200, 0.100], vs joint |"
        );
        assert_eq!(lines[4], "| C holds only here | – | holds: 0.500 [0.400, 0.600] |");
        assert_eq!(lines.len(), 5);
        // A table without a verdict column is an error naming the file.
        let bad = run_with_claims(tmp.path(), "bad", "| claim | mean |\n|---|---|\n| x | 1 |\n");
        let e = claims_glance(&[bad]).unwrap_err().to_string();
        assert!(e.contains("claims.md") && e.contains("95 %"), "{e}");
    }

    #[test]
    fn a_missing_table_names_the_file_and_the_fix() {
        let tmp = tempfile::tempdir().unwrap();
        let run = tmp.path().join("r");
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(
            run.join("run.toml"),
            "[run]\nstatus = \"complete\"\ngit_revision = \"abcdef0123\"\n[protocol]\nname = \"p\"\ndataset = \"synthetic-x\"\nseeds = [0]\n",
        )
        .unwrap();
        std::fs::create_dir_all(tmp.path().join("docs")).unwrap();
        let doc = tmp.path().join("docs/results.md");
        let e = results_doc(std::slice::from_ref(&run), &doc).unwrap_err().to_string();
        assert!(e.contains("final_wr.md") && e.contains("bench report"), "{e}");
        std::fs::create_dir_all(run.join("tables")).unwrap();
        std::fs::write(run.join("tables/final_wr.md"), "| a |\n|---|\n| 1 |\n").unwrap();
        std::fs::write(
            run.join("tables/claims.md"),
            "| claim | mean | 95 % t interval | verdict |\n|---|---|---|---|\n| x | 0.1 | [0.0, 0.2] | holds |\n",
        )
        .unwrap();
        let md = results_doc(std::slice::from_ref(&run), &doc).unwrap();
        assert!(md.contains("build `abcdef0`"), "{md}");
        assert!(md.contains("seeds 0;"), "{md}");
        assert!(md.contains("| 1 |") && md.contains("| holds |"));
        assert!(md.contains("**All numbers of this section are synthetic**"));
        assert!(md.contains("](../r/report.md)"), "{md}");
        assert!(md.contains("## The claims at a glance") && md.contains("| x | holds: 0.1 [0.0, 0.2] |"), "{md}");
        // A run on a real dataset is labelled real, in the glance table and its section.
        let toml = std::fs::read_to_string(run.join("run.toml")).unwrap();
        std::fs::write(run.join("run.toml"), format!("{toml}[dataset]\nkind = \"nordland\"\n")).unwrap();
        let real = results_doc(std::slice::from_ref(&run), &doc).unwrap();
        assert!(real.contains("`p` (real, build `abcdef0`)") && real.contains("## Protocol `p` (real)"), "{real}");
        assert!(real.contains("measured on real data") && !real.contains("are synthetic"), "{real}");
        std::fs::write(run.join("run.toml"), toml).unwrap();
        assert!(!md.contains("### The controls"), "no controls table, no controls section");
        std::fs::write(run.join("tables/controls.md"), "| control | verdict |\n|---|---|\n| c | met: above |\n")
            .unwrap();
        let md = results_doc(&[run], &doc).unwrap();
        assert!(md.contains("### The controls (`tables/controls.md`)") && md.contains("| c | met: above |"), "{md}");
    }
}
