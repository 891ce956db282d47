//! A Rust researcher's own method, run through the library next to the built-in ones.
//!
//! Defines `column-mean` (the mean of each image column, L2-normalized: training-free),
//! registers it beside the built-ins, writes a protocol that runs it with `raw` on the
//! built-in toy world, and runs it with the harness's runner, which writes a normal run
//! directory (run.toml, the CSVs, the report):
//!
//! ```text
//! cargo run --release --example own_method -- /tmp/own-method
//! ```
//!
//! A learning method implements `train_epoch` and `end_segment` as well (see
//! `lifelong_bench::learner::Learner`); everything else is the same.
use lifelong_bench::prelude::*;
use lifelong_bench::runner::{self, RunOptions, RunStop};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Mean of each image column over rows and channels, L2-normalized.
pub struct ColumnMean {
    width: usize,
    center: bool,
}

/// Parameters of `column-mean`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ColumnMeanParams {
    /// Subtract the descriptor's mean before normalizing.
    pub center: bool,
}

impl MethodParams for ColumnMeanParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[("center", "subtract the mean before normalizing")];
}

impl Method for ColumnMean {
    type Params = ColumnMeanParams;
    const NAME: &'static str = "column-mean";
    const SUMMARY: &'static str = "mean of each image column, L2-normalized (an example method)";
    fn build(p: ColumnMeanParams, ctx: &BuildCtx) -> Result<Self> {
        Ok(ColumnMean { width: ctx.shape.width, center: p.center })
    }
}

impl Learner for ColumnMean {
    fn name(&self) -> &str {
        Self::NAME
    }
    fn descriptor_dim(&self) -> usize {
        self.width
    }
    fn revision(&self) -> Option<u64> {
        Some(0) // its descriptors never change: the harness evaluates each set once
    }
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        let mut d = Descriptors::zeros(frames.len(), self.width);
        for (row, f) in frames.iter().enumerate() {
            let s = f.shape;
            for c in 0..s.channels {
                for y in 0..s.height {
                    for x in 0..s.width {
                        d.row_mut(row)[x] += f.at(c, y, x);
                    }
                }
            }
            if self.center {
                let m = d.row(row).iter().sum::<f32>() / self.width as f32;
                d.row_mut(row).iter_mut().for_each(|v| *v -= m);
            }
        }
        d.normalize_rows();
        Ok(d)
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        Ok(Some(Vec::new()))
    }
    fn load_state(&mut self, _bytes: &[u8]) -> Result<()> {
        Ok(())
    }
}

fn main() -> std::result::Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "reports/own-method".into()));
    // The registry: every built-in method plus ours.
    let registry = Registry::builtin().with::<ColumnMean>();
    // A protocol naming it, on the built-in toy world of the repository's datasets.toml.
    let datasets = std::fs::canonicalize(concat!(env!("CARGO_MANIFEST_DIR"), "/datasets.toml"))?;
    std::fs::create_dir_all(&out)?;
    let protocol = out.join("own-method.toml");
    std::fs::write(
        &protocol,
        format!(
            "name = \"own-method\"\n\
             description = \"an own method beside raw on the toy world (not a benchmark)\"\n\
             dataset = \"toy-city-small\"\n\
             datasets_file = {datasets:?}\n\
             domains = [\"area1\", \"area2\", \"area3\"]\n\
             segment_length = 6\n\
             epochs_per_segment = 1\n\
             eval_every = 1\n\
             recall_k = 10\n\
             seeds = [0]\n\n\
             [methods.raw]\n\n\
             [methods.column-mean]\n\n\
             [methods.column-mean.variants.centered]\n\
             center = true\n"
        ),
    )?;
    let options = RunOptions { out_dir: Some(out.join("run")), quiet: true, ..Default::default() };
    let ctx = runner::prepare(&protocol, registry, options)?;
    match runner::run(ctx) {
        Ok(summary) => {
            println!("run complete: {} cells → {}", summary.cells, summary.dir.display());
            let report = lifelong_bench::report::report(&summary.dir)?;
            println!("report: {} files", report.files.len());
            Ok(())
        }
        Err(RunStop::Halted { dir, .. }) => Err(format!("halted: {}", dir.display()).into()),
        Err(RunStop::Failed(e)) => Err(e.into()),
    }
}
