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

/// The calibration as a Markdown table, with a verdict per domain; the header labels the
/// dataset synthetic or real.
pub fn to_markdown(dataset: &str, synthetic: bool, rows: &[CalibrationRow]) -> String {
    let label = if synthetic { "synthetic" } else { "real" };
    let mut s = format!("| {dataset} ({label}) | queries | with a positive |");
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

#[cfg(test)]
mod tests {
    use super::*;

    fn row(domain: &str, wr: [f64; 2]) -> CalibrationRow {
        CalibrationRow {
            domain: domain.into(),
            queries: 8,
            with_positive: 0.75,
            wr: CALIBRATION_METHODS.iter().zip(wr).map(|(m, w)| (m.to_string(), w)).collect(),
        }
    }

    #[test]
    fn the_table_labels_the_data_and_judges_the_band() {
        let rows = [row("a", [0.25, 0.75]), row("b", [0.1, 0.5])];
        let real = to_markdown("nordland", false, &rows);
        let lines: Vec<&str> = real.lines().collect();
        assert_eq!(lines[0], "| nordland (real) | queries | with a positive | WR raw | WR row-fft | in band |");
        assert_eq!(lines[2], "| a | 8 | 75 % | 0.250 | 0.750 | yes |");
        assert_eq!(lines[3], "| b | 8 | 75 % | 0.100 | 0.500 | **no** |");
        assert!(to_markdown("synthetic-city", true, &rows).starts_with("| synthetic-city (synthetic) |"));
    }
}
