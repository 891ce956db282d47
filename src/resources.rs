//! Resource measurements of the running process, and per cell.
//!
//! A cell's **process peak RSS** (`resources.csv`) is the `VmHWM` of `/proc/self/status`
//! read at each of the cell's checkpoints and when it finishes, the largest over the
//! processes that ran its segments (a resumed cell keeps the peak of the process that was
//! stopped). When the process runs cells one at a time the high-water mark is reset to the
//! current RSS at each cell's start (Linux `/proc/self/clear_refs`, value 5), so the figure
//! is the cell's peak on top of what the process still held: the allocator keeps freed
//! pages, so a cell after a larger one also shows the larger one's resident pages. When
//! cells run together (`--jobs` > 1) they share it.
//!
//! (A count of allocated bytes per cell was tried instead and dropped: faer's GEMM
//! reserves a thread-local buffer of ≈ 1 GiB per thread, mostly never touched, which such
//! a count reports as used.)

/// Peak resident set size of this process in bytes (Linux `VmHWM`), if known.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Resets the process's RSS high-water mark to its current RSS (Linux ≥ 4.0; elsewhere,
/// or where /proc is read-only, the mark stays and a cell's figure is the process's).
pub fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Raises `rss` to this process's peak RSS (it may hold the peak of an earlier process of
/// a resumed cell).
pub fn update_peak(rss: &mut Option<u64>) {
    if let Some(now) = peak_rss_bytes() {
        *rss = Some(rss.map_or(now, |r| r.max(now)));
    }
}
