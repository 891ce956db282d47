//! `bench bench-memory`: the peak resident memory (RSS) of every learned method variant
//! of a protocol, each cell alone in a child process (`bench run --methods <variant>
//! --seeds <first seed>`), for its first `segments` segments.
//!
//! The parent reads the child's high-water mark (`VmHWM` of `/proc/<pid>/status`) each
//! time the cell's checkpoint advances (so the value after segment k includes that
//! checkpoint's writing) and, when the child exits, its `ru_maxrss`. A method whose store
//! grows with the stream by its own account (its [`crate::method::MemoryPrior`] keeps
//! bytes per streamed frame: BioSLAM without clustering keeps every trace, `joint` every
//! frame) and whose mark still grows is extrapolated linearly to the protocol's last
//! segment, from the growth per segment over the second half of the measured ones: the
//! table says which figures are extrapolated. A bounded method's figure is its measured
//! peak (BioSLAM's static memory is full after K_max / K = 4 consolidations: measure at
//! least 5 segments). Linux only (`/proc`).
//!
//! With `epochs`, the cells run a copy of the protocol with that many epochs per segment
//! (and an evaluation after each segment): what a cell holds depends on the segments it
//! has seen, not on how many passes it made over them (the network, its optimizer, the
//! batch and the memories are the same after one epoch or twenty), so the peaks are those
//! of the protocol at a fraction of its time. The table says so.
use crate::error::{Error, Result};
use crate::registry::Registry;
use crate::runner::status::{status, CellState};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// One method variant's measurement.
#[derive(Debug, Clone)]
pub struct MemoryRow {
    /// `label/variant`.
    pub key: String,
    /// Segments run, and the protocol's segments per cell.
    pub segments_run: usize,
    pub segments_total: usize,
    /// The high-water mark after each finished segment (bytes), in order; None where the
    /// segment finished between two readings (short segments of a toy protocol).
    pub after_segment: Vec<Option<u64>>,
    /// The child's peak RSS over its whole life (bytes).
    pub peak: u64,
    /// Growth per segment over the second half of the measured segments (bytes), when the
    /// method's store grows with the stream and its mark by more than 1 % of the peak per
    /// segment.
    pub growth_per_segment: Option<f64>,
    /// The peak extrapolated to the protocol's last segment (bytes), when it grows.
    pub extrapolated: Option<u64>,
}

/// The growth per segment of `after` (high-water marks after each segment) over its
/// second half, when larger than 1 % of the last value; and the value extrapolated to
/// `total` segments.
pub fn extrapolate(after: &[Option<u64>], total: usize) -> (Option<f64>, Option<u64>) {
    let n = after.len();
    if n < 2 || total <= n {
        return (None, None);
    }
    let (Some(last), Some(first)) =
        (after.last().copied().flatten(), after.get((n / 2).saturating_sub(1)).copied().flatten())
    else {
        return (None, None);
    };
    let from = (n / 2).saturating_sub(1);
    let g = (last as f64 - first as f64) / (n - 1 - from) as f64;
    if g <= 0.01 * last as f64 {
        return (None, None);
    }
    (Some(g), Some((last as f64 + g * (total - n) as f64) as u64))
}

fn vm_hwm(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Waits for `pid` and returns (whether it exited with 0 or 3, `bench run`'s code for a run
/// halted by `--halt-after-segments`; its ru_maxrss in bytes).
fn wait_rusage(pid: u32) -> (bool, u64) {
    let mut st: libc::c_int = 0;
    // SAFETY: a zeroed rusage is a valid out-parameter; wait4 on our own child.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid as libc::pid_t, &mut st, 0, &mut ru) };
    let ok = r == pid as libc::pid_t && libc::WIFEXITED(st) && matches!(libc::WEXITSTATUS(st), 0 | 3);
    (ok, ru.ru_maxrss.max(0) as u64 * 1024)
}

/// How far each cell runs.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Segments per cell.
    pub segments: usize,
    /// Epochs per segment instead of the protocol's (see the module documentation).
    pub epochs: Option<u32>,
}

/// The protocol at `path` with `epochs` epochs per segment and an evaluation after each
/// segment, written to `dir` (its dataset file is passed to the child with `--datasets`).
fn with_epochs(path: &Path, epochs: u32, dir: &Path) -> Result<std::path::PathBuf> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut t: toml::Table =
        text.parse().map_err(|e: toml::de::Error| Error::Invalid(format!("{}: {}", path.display(), e.message())))?;
    t.insert("epochs_per_segment".into(), toml::Value::Integer(epochs as i64));
    t.insert("eval_every".into(), toml::Value::Integer(epochs as i64));
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "protocol.toml".into());
    let out = dir.join(format!("epochs{epochs}-{name}"));
    crate::output::write_atomic(&out, toml::to_string(&t).map_err(|e| Error::Invalid(e.to_string()))?.as_bytes())?;
    Ok(out)
}

/// Measures every learned method variant of the protocol at `protocol_path` (or those of
/// `only`), as far as `budget` says, running `exe` (the `bench` binary) in `work`.
pub fn run(
    exe: &Path,
    protocol_path: &Path,
    datasets: &Path,
    only: Option<&[String]>,
    budget: Budget,
    work: &Path,
    mut on_row: impl FnMut(&MemoryRow),
) -> Result<Vec<MemoryRow>> {
    let segments = budget.segments;
    let registry = Registry::builtin();
    let protocol = crate::protocol::Protocol::load(protocol_path, &registry)?;
    let child_protocol = match budget.epochs {
        Some(e) => with_epochs(protocol_path, e, work)?,
        None => protocol_path.to_path_buf(),
    };
    let seed = *protocol.seeds.first().ok_or_else(|| Error::Invalid("the protocol has no seed".into()))?;
    let mut rows = Vec::new();
    for m in &protocol.methods {
        let key = format!("{}/{}", m.label, m.variant);
        if let Some(only) = only {
            if !only.iter().any(|o| *o == key || *o == m.label) {
                continue;
            }
        } else {
            let spec = registry.require(&m.kind)?;
            if spec.cost_prior(&m.params).per_epoch == 0.0 {
                continue; // training-free: nothing grows with the stream
            }
        }
        let out = work.join(key.replace('/', "__"));
        let log = work.join(format!("{}.log", key.replace('/', "__")));
        let _ = std::fs::remove_dir_all(&out);
        let child = Command::new(exe)
            .arg("run")
            .arg(&child_protocol)
            .args(["--methods", &key, "--seeds", &seed.to_string(), "--jobs", "1", "--quiet"])
            .arg("--datasets")
            .arg(datasets)
            .arg("--out")
            .arg(&out)
            .args(["--halt-after-segments", &segments.to_string()])
            .stdout(Stdio::null())
            .stderr(log_file(&log)?)
            .spawn()
            .map_err(|e| Error::io(exe, e))?;
        let pid = child.id();
        let mut after = Vec::new();
        let mut total = 0;
        let mut exited = false;
        while !exited {
            std::thread::sleep(Duration::from_millis(200));
            let hwm = vm_hwm(pid);
            if let Ok(st) = status(&out) {
                total = st.segments;
                let done = st.cells.first().map_or(0, |c| match c.state {
                    CellState::InProgress { segments_done } => segments_done,
                    CellState::Done => st.segments,
                    CellState::NotStarted | CellState::CopyOf { .. } => 0,
                });
                while after.len() < done.min(segments) {
                    after.push(hwm);
                }
            }
            // A zombie (exited, not reaped) has no VmHWM line any more.
            exited = hwm.is_none();
        }
        let (ok, peak) = wait_rusage(pid);
        if !ok {
            let said = std::fs::read_to_string(&log).unwrap_or_default();
            return Err(Error::Invalid(format!("bench-memory: the cell {key} failed: {}", said.trim())));
        }
        // The last segment ends the child: its mark is the child's peak.
        if let Some(last) = after.last_mut() {
            last.get_or_insert(peak);
        }
        let grows = registry
            .get(&m.kind)
            .and_then(|spec| spec.memory_prior(&m.params, crate::data::FrameShape::default()))
            .is_some_and(|p| p.per_streamed_frame > 0);
        let (growth, extrapolated) = if grows { extrapolate(&after, total) } else { (None, None) };
        let row = MemoryRow {
            key,
            segments_run: after.len(),
            segments_total: total,
            after_segment: after,
            peak,
            growth_per_segment: growth,
            extrapolated,
        };
        on_row(&row);
        rows.push(row);
        let _ = std::fs::remove_dir_all(&out);
    }
    Ok(rows)
}

fn log_file(path: &Path) -> Result<Stdio> {
    Ok(std::fs::File::create(path).map_err(|e| Error::io(path, e))?.into())
}

/// Bytes as GiB with two decimals.
pub fn gib(b: f64) -> String {
    format!("{:.2}", b / (1u64 << 30) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growth_is_taken_over_the_second_half_and_extrapolated_linearly() {
        // 1, 2, 3, 4 GB after four of ten segments: 1 GB per segment → 4 + 6 = 10 GB.
        let g = 1u64 << 30;
        let s = |v: &[u64]| v.iter().map(|&x| Some(x)).collect::<Vec<_>>();
        let (growth, at_end) = extrapolate(&s(&[g, 2 * g, 3 * g, 4 * g]), 10);
        assert_eq!(growth, Some(g as f64));
        assert_eq!(at_end, Some(10 * g));
        // Flat after a first-segment jump: no growth, nothing extrapolated.
        assert_eq!(extrapolate(&s(&[g, 2 * g, 2 * g, 2 * g]), 10), (None, None));
        // Every segment measured, or a single one: nothing to extrapolate.
        assert_eq!(extrapolate(&s(&[g, 2 * g]), 2), (None, None));
        assert_eq!(extrapolate(&s(&[g]), 10), (None, None));
        // An unread mark where the growth is taken: nothing extrapolated.
        assert_eq!(extrapolate(&[Some(g), None, Some(3 * g), Some(4 * g)], 10), (None, None));
    }
}
