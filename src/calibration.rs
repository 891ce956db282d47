//! Training-free calibration of a dataset (docs/synthetic.md): is the task neither trivial nor
//! impossible? Weighted recall of `raw` and `row-fft` (default parameters) on the test
//! split of every domain, with the fraction of queries that have a positive.
use crate::data::{Dataset, DEFAULT_POSITIVE_RADIUS_M};
use crate::error::Result;
use crate::evaluation::{evaluate, EvalSet};
use crate::method::BuildCtx;
use crate::registry::Registry;

/// Methods calibrated by default.
pub const CALIBRATION_METHODS: [&str; 2] = ["raw", "row-fft"];

/// The band weighted recall should fall in for a discriminative world.
pub const TARGET_BAND: (f64, f64) = (0.25, 0.75);

/// One domain's calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationRow {
    pub domain: String,
    pub queries: usize,
    /// Fraction of queries with at least one positive.
    pub with_positive: f64,
    /// (method, WR) for each calibrated method.
    pub wr: Vec<(String, f64)>,
}

/// Calibrates every domain of `dataset` on its test split.
pub fn calibrate(dataset: &dyn Dataset, registry: &Registry) -> Result<Vec<CalibrationRow>> {
    let ctx = BuildCtx { seed: 0, shape: dataset.frame_shape() };
    let learners = CALIBRATION_METHODS
        .iter()
        .map(|m| registry.require(m)?.build(&toml::Table::new(), &ctx))
        .collect::<Result<Vec<_>>>()?;
    let mut rows = Vec::new();
    for d in dataset.domains() {
        let set = EvalSet::test(dataset, &d.name, DEFAULT_POSITIVE_RADIUS_M);
        let mut wr = Vec::new();
        for l in &learners {
            let out = evaluate(l.as_ref(), dataset, &set, 25)?;
            wr.push((l.name().to_string(), out.wr.unwrap_or(f64::NAN)));
        }
        let n = set.queries.len();
        rows.push(CalibrationRow {
            domain: d.name.clone(),
            queries: n,
            with_positive: set.scored_queries() as f64 / n.max(1) as f64,
            wr,
        });
    }
    Ok(rows)
}

/// The calibration as a Markdown table, with a verdict per domain.
pub fn to_markdown(dataset: &str, rows: &[CalibrationRow]) -> String {
    let mut s = format!("| {dataset} (synthetic) | queries | with a positive |");
    for m in CALIBRATION_METHODS {
        s.push_str(&format!(" WR {m} |"));
    }
    s.push_str(" in band |\n|---|---|---|");
    for _ in CALIBRATION_METHODS {
        s.push_str("---|");
    }
    s.push_str("---|\n");
    for r in rows {
        let inside = r.wr.iter().all(|(_, w)| (TARGET_BAND.0..=TARGET_BAND.1).contains(w));
        s.push_str(&format!("| {} | {} | {:.0} % |", r.domain, r.queries, 100.0 * r.with_positive));
        for (_, w) in &r.wr {
            s.push_str(&format!(" {w:.3} |"));
        }
        s.push_str(if inside { " yes |\n" } else { " **no** |\n" });
    }
    s
}
