//! Per-cell peak RSS (`resources.csv`) end to end. Alone in its test binary: the RSS
//! high-water mark is process-wide, so tests running beside it would move it.
#[path = "integration/common.rs"]
mod common;

use common::{write_protocol, NoParams};
use lifelong_bench::prelude::*;
use lifelong_bench::runner::{self, RunOptions, RunStop};
use std::path::Path;

const HOG_BYTES: usize = 32 << 20;

/// A learner that holds a 32 MiB buffer, written so it is resident, from its first epoch
/// on.
struct Hog {
    buf: Vec<u8>,
}

impl Method for Hog {
    type Params = NoParams;
    const NAME: &'static str = "hog";
    const SUMMARY: &'static str = "test learner holding 32 MiB";
    fn build(_p: NoParams, _ctx: &BuildCtx) -> Result<Self> {
        Ok(Hog { buf: Vec::new() })
    }
}

impl Learner for Hog {
    fn name(&self) -> &str {
        Self::NAME
    }
    fn descriptor_dim(&self) -> usize {
        4
    }
    fn train_epoch(&mut self, s: &Segment, _ctx: &mut TrainCtx) -> Result<EpochStats> {
        if self.buf.is_empty() {
            self.buf = vec![1u8; HOG_BYTES];
        }
        Ok(EpochStats { samples: s.frames.len(), ..Default::default() })
    }
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        let mut d = Descriptors::zeros(frames.len(), 4);
        for (i, f) in frames.iter().enumerate() {
            d.row_mut(i).copy_from_slice(&f.data[..4]);
        }
        d.normalize_rows();
        Ok(d)
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        Ok(Some(Vec::new()))
    }
    fn load_state(&mut self, _b: &[u8]) -> Result<()> {
        Ok(())
    }
}

/// A column of resources.csv for one cell.
fn column(run: &Path, name: &str, method: &str, seed: u64) -> String {
    let text = std::fs::read_to_string(run.join("resources.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == name).unwrap();
    let row: Vec<&str> =
        lines.map(|l| l.split(',').collect::<Vec<_>>()).find(|r| r[0] == method && r[2] == seed.to_string()).unwrap();
    row[col].to_string()
}

/// resources.csv's process peak RSS of one cell.
fn peak(run: &Path, method: &str, seed: u64) -> u64 {
    column(run, "process_peak_rss_bytes", method, seed).parse().unwrap()
}

#[test]
fn per_cell_peaks_start_at_each_cell_and_survive_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.raw]\n[methods.hog]\n");
    let go = |out: &Path, jobs: usize, resume: bool, halt: Option<usize>| {
        let opts = RunOptions {
            out_dir: Some(out.to_path_buf()),
            resume,
            quiet: true,
            halt_after_segments: halt,
            jobs: Some(jobs),
            ..Default::default()
        };
        runner::run(runner::prepare(&p, Registry::builtin().with::<Hog>(), opts).unwrap())
    };
    // One cell at a time (raw 3, raw 4, hog 3, hog 4), halted after a segment each.
    let solo = dir.path().join("solo");
    assert!(matches!(go(&solo, 1, false, Some(1)), Err(RunStop::Halted { .. })));
    // Say a process that ran hog seed 3 before had a larger peak than this one will: the
    // resumed cell keeps it.
    let state = solo.join(".cells/hog__default__seed3/state.json");
    let mut doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    let earlier = 1u64 << 50;
    doc["progress"]["results"]["peak_rss_bytes"] = serde_json::json!(earlier);
    std::fs::write(&state, serde_json::to_vec(&doc).unwrap()).unwrap();
    go(&solo, 1, true, None).unwrap();
    assert_eq!(peak(&solo, "hog", 3), earlier, "the earlier process's peak is kept");
    // raw's cells ran before any hog (in both processes: the resumed one reruns them from
    // their checkpoints first), hog 4 holds 32 MiB more than the process held at its start.
    let (raw3, raw4, hog4) = (peak(&solo, "raw", 3), peak(&solo, "raw", 4), peak(&solo, "hog", 4));
    assert!(raw3 > 0 && raw4 > 0);
    assert!(hog4 >= raw3.max(raw4) + (HOG_BYTES as u64) * 3 / 4, "raw {raw3}, {raw4}; hog {hog4}");
    assert!(hog4 < earlier);
    // Cells together share the process's peak: both lanes' cells, the last two to finish
    // (hog 3 and hog 4), see at least the one buffer; every cell has a figure.
    let shared = dir.path().join("shared");
    go(&shared, 2, false, None).unwrap();
    for (m, s) in [("raw", 3), ("raw", 4), ("hog", 3), ("hog", 4)] {
        assert!(peak(&shared, m, s) > 0, "{m} seed {s}");
    }
    assert!(peak(&shared, "hog", 4) >= HOG_BYTES as u64);
    // How many cells ran at once: one at a time in the solo run; in the shared run the two
    // lanes start together, so some cell saw two. raw's seed-4 cell is a copy (no figure).
    for (m, s) in [("raw", 3), ("hog", 3), ("hog", 4)] {
        assert_eq!(column(&solo, "concurrent_cells", m, s), "1", "{m} seed {s}");
    }
    assert_eq!(column(&solo, "concurrent_cells", "raw", 4), "");
    let counts: Vec<String> =
        [("raw", 3), ("hog", 3), ("hog", 4)].iter().map(|&(m, s)| column(&shared, "concurrent_cells", m, s)).collect();
    assert!(counts.iter().all(|c| c == "1" || c == "2") && counts.iter().any(|c| c == "2"), "{counts:?}");
}
