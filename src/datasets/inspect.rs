//! `bench inspect <dataset>`: what a dataset entry holds and what is wrong with it —
//! counts per domain, trajectory and visit, positives per query, every bad file (real
//! datasets are scanned frame by frame, which also fills their frame cache), a contact
//! sheet and a top-down map of the trajectories.
use super::{DatasetsFile, REAL_KINDS};
use crate::data::{Dataset, Split, VisitRole, DEFAULT_POSITIVE_RADIUS_M};
use crate::error::Result;
use crate::synthetic::preview::{contact_sheet, save, trajectory_map};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The report's text and the images written.
pub struct Inspection {
    pub text: String,
    pub problems: Vec<String>,
    pub files: Vec<PathBuf>,
}

/// Counts, positives and problems of a dataset as Markdown.
pub fn describe(ds: &dyn Dataset, radius_m: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# dataset `{}`: {} frames of {}\n", ds.name(), ds.metas().len(), ds.frame_shape());
    let _ = writeln!(s, "| domain | split | trajectory | visits (frames: reference / query) | queries with a positive | mean positives |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for d in ds.domains() {
        for t in ds.trajectories().iter().filter(|t| t.domain == d.name) {
            let refs = t.frames_with_role(VisitRole::Reference);
            let qs = t.frames_with_role(VisitRole::Query);
            let pos = ds.positives(&qs, &refs, radius_m);
            let with = pos.iter().filter(|p| !p.is_empty()).count();
            let mean =
                if qs.is_empty() { 0.0 } else { pos.iter().map(|p| p.len()).sum::<usize>() as f64 / qs.len() as f64 };
            let visits: Vec<String> = t
                .visits
                .iter()
                .map(|v| {
                    format!("{}{}: {}", v.visit, if v.role == VisitRole::Reference { "r" } else { "q" }, v.frames.len())
                })
                .collect();
            let split = if t.split == Split::Train { "train" } else { "test" };
            let _ = writeln!(
                s,
                "| {} | {split} | {} | {} | {with} / {} | {mean:.2} |",
                d.name,
                t.name,
                visits.join(", "),
                qs.len()
            );
        }
    }
    s
}

/// Inspects entry `name` of `file`, writing the sheet and map to `out`.
pub fn inspect(file: &DatasetsFile, name: &str, out: &Path) -> Result<Inspection> {
    let kind = file.entry(name).and_then(|e| e.get("kind")).and_then(|k| k.as_str()).unwrap_or("").to_string();
    let mut problems = Vec::new();
    let ds: Box<dyn Dataset> = if REAL_KINDS.contains(&kind.as_str()) {
        let mut ds = file.open_real(name)?;
        problems.extend(ds.problems().iter().cloned());
        for e in ds.scan(false).into_iter().flatten() {
            problems.push(e.to_string());
        }
        Box::new(ds)
    } else {
        file.open(name)?
    };
    let mut text = describe(ds.as_ref(), DEFAULT_POSITIVE_RADIUS_M);
    let _ = writeln!(text, "\n## problems ({})\n", problems.len());
    for p in &problems {
        let _ = writeln!(text, "- {p}");
    }
    let mut files = Vec::new();
    std::fs::create_dir_all(out).map_err(|e| crate::error::Error::io(out, e))?;
    match contact_sheet(ds.as_ref()) {
        Ok(sheet) => {
            let p = out.join(format!("{name}-frames.png"));
            save(&sheet, &p)?;
            files.push(p);
        }
        Err(e) => {
            let _ = writeln!(text, "- contact sheet not drawn: {e}");
        }
    }
    let p = out.join(format!("{name}-map.png"));
    save(&trajectory_map(ds.as_ref()), &p)?;
    files.push(p);
    Ok(Inspection { text, problems, files })
}
