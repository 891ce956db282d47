//! The runner's memory check: before it starts cells side by side (`--jobs N`), the
//! expected peak of the N largest cells (each method's [`MemoryPrior`] at the end of the
//! stream) plus what the cells share is compared with the memory this run may use; the
//! run is refused, naming the cells and the figures, when it would not fit.
//!
//! The memory this run may use is `--memory-limit` when given, else the smaller of the
//! kernel's `MemAvailable` (`/proc/meminfo`) and what the process's cgroup (v2) has left
//! (`memory.max − memory.current`: a batch scheduler's job limit). Where neither is known
//! (not Linux) nothing is checked.
use crate::method::MemoryPrior;

/// A cell's expected peak.
#[derive(Debug, Clone, PartialEq)]
pub struct CellNeed {
    /// `method/variant seed s`.
    pub name: String,
    pub bytes: u64,
}

/// What the run's cells share, expected: the process and the frames being read (they are
/// read in blocks, never all at once): 128 MiB and 1 024 frames' values. Calibrated on a
/// training-free cell alone (`bench bench-memory --methods raw`: 0.20 GiB on Campus,
/// 0.14 GiB on City).
pub fn shared_bytes(frame_values: usize) -> u64 {
    (128 << 20) + 1024 * 4 * frame_values as u64
}

/// A cell's expected peak after `streamed` training frames.
pub fn need(name: String, prior: MemoryPrior, streamed: u64) -> CellNeed {
    CellNeed { name, bytes: prior.at(streamed) }
}

/// Memory this run may use, in bytes, and where the figure comes from.
pub fn available(limit: Option<u64>) -> Option<(u64, &'static str)> {
    if let Some(l) = limit {
        return Some((l, "--memory-limit"));
    }
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        let line = t.lines().find(|l| l.starts_with("MemAvailable:"))?.to_string();
        line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kb| kb * 1024)
    });
    let cgroup = cgroup_left();
    match (meminfo, cgroup) {
        (Some(m), Some(c)) if c < m => Some((c, "the cgroup's memory.max − memory.current")),
        (Some(m), _) => Some((m, "MemAvailable in /proc/meminfo")),
        (None, Some(c)) => Some((c, "the cgroup's memory.max − memory.current")),
        (None, None) => None,
    }
}

/// memory.max − memory.current of this process's cgroup (v2), when it has a limit.
fn cgroup_left() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let path = text.lines().find_map(|l| l.strip_prefix("0::"))?;
    let dir = std::path::Path::new("/sys/fs/cgroup").join(path.trim_start_matches('/'));
    let max: u64 = std::fs::read_to_string(dir.join("memory.max")).ok()?.trim().parse().ok()?;
    let current: u64 = std::fs::read_to_string(dir.join("memory.current")).ok()?.trim().parse().ok()?;
    Some(max.saturating_sub(current))
}

fn gib(b: u64) -> String {
    format!("{:.2} GiB", b as f64 / (1u64 << 30) as f64)
}

/// The expected peak of `jobs` cells side by side: the `jobs` largest needs and `shared`.
pub fn peak(needs: &[CellNeed], shared: u64, jobs: usize) -> u64 {
    let mut b: Vec<u64> = needs.iter().map(|n| n.bytes).collect();
    b.sort_unstable_by(|x, y| y.cmp(x));
    shared + b.iter().take(jobs.max(1)).sum::<u64>()
}

/// Ok when `jobs` cells side by side are expected to fit in `available` bytes (`source`
/// says where that figure comes from); else the message of the refusal.
pub fn check(needs: &[CellNeed], shared: u64, jobs: usize, available: u64, source: &str) -> Result<(), String> {
    let want = peak(needs, shared, jobs);
    if want <= available {
        return Ok(());
    }
    let mut largest: Vec<&CellNeed> = needs.iter().collect();
    largest.sort_by(|a, b| b.bytes.cmp(&a.bytes).then(a.name.cmp(&b.name)));
    let named: Vec<String> =
        largest.iter().take(jobs.max(1)).map(|n| format!("{} ≈ {}", n.name, gib(n.bytes))).collect();
    let fits = (1..jobs).rev().find(|&j| peak(needs, shared, j) <= available);
    let advice = match fits {
        Some(j) => format!("run with --jobs {j} (≈ {} expected)", gib(peak(needs, shared, j))),
        None => "even one cell alone is expected not to fit; free memory or run fewer methods (--methods)".into(),
    };
    Err(format!(
        "--jobs {jobs}: the cells expected to run side by side would need ≈ {} ({}, and ≈ {} they share), but {} are available ({source}); {advice}, or state the budget with --memory-limit <GiB> (the expectations are estimates: docs/performance.md)",
        gib(want),
        named.join(", "),
        gib(shared),
        gib(available),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: u64 = 1 << 30;

    fn needs() -> Vec<CellNeed> {
        [("a seed 0", 3 * G), ("b seed 0", G), ("c seed 0", 2 * G)]
            .into_iter()
            .map(|(n, b)| CellNeed { name: n.into(), bytes: b })
            .collect()
    }

    /// The N largest cells and the shared part, by hand: 3 + 2 + 1 GiB.
    #[test]
    fn the_peak_is_the_largest_cells_and_the_shared_part() {
        assert_eq!(peak(&needs(), G, 1), 4 * G);
        assert_eq!(peak(&needs(), G, 2), 6 * G);
        assert_eq!(peak(&needs(), G, 3), 7 * G);
        assert_eq!(peak(&needs(), G, 9), 7 * G);
    }

    #[test]
    fn a_run_that_does_not_fit_is_refused_with_the_cells_and_a_jobs_that_fits() {
        assert!(check(&needs(), G, 2, 6 * G, "test").is_ok());
        let m = check(&needs(), G, 3, 5 * G, "test").unwrap_err();
        assert!(m.contains("≈ 7.00 GiB") && m.contains("5.00 GiB are available (test)"), "{m}");
        assert!(m.contains("a seed 0 ≈ 3.00 GiB, c seed 0 ≈ 2.00 GiB, b seed 0 ≈ 1.00 GiB"), "{m}");
        assert!(m.contains("run with --jobs 1 (≈ 4.00 GiB expected)"), "{m}");
        let alone = check(&needs(), G, 1, 2 * G, "test").unwrap_err();
        assert!(alone.contains("even one cell alone"), "{alone}");
    }

    #[test]
    fn a_stated_limit_is_the_budget() {
        assert_eq!(available(Some(5 * G)), Some((5 * G, "--memory-limit")));
    }
}
