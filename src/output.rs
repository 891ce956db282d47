//! Writing run outputs atomically: every file goes to a temporary sibling first and is
//! renamed into place, so a reader (or an interrupted run) never sees half a file; and
//! the lock processes take turns with when they fill one cache directory; and the content
//! hash the caches and the resume check name files and protocols by.
use crate::error::{Error, Result};
use sha2::{Digest, Sha256};
use std::fs::File;
use std::io::Write;
use std::path::Path;

/// The SHA-256 of `bytes` as 64 lowercase hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The exclusive lock of directory `dir` (the operating system's lock on `dir/.lock`),
/// held until the returned file is dropped, and released when its holder exits however
/// it exits. Waits for another holder (saying so on stderr unless `quiet`, as `what:
/// waiting ...`); `None` when the file system cannot lock: the caller goes on without it.
pub fn lock_dir(dir: &Path, what: &str, quiet: bool) -> Option<File> {
    let file = lock_file(dir, true)?;
    match file.try_lock() {
        Ok(()) => Some(file),
        Err(std::fs::TryLockError::WouldBlock) => {
            if !quiet {
                eprintln!("{what}: waiting for another process preparing {}", dir.display());
            }
            file.lock().ok().map(|()| file)
        }
        Err(std::fs::TryLockError::Error(_)) => None,
    }
}

/// Whether a process holds `dir`'s lock ([`lock_dir`], [`try_lock_dir`]) now: `Some(true)`
/// held, `Some(false)` free (its last holder exited, however it exited), `None` when it
/// cannot be told (no lock file yet, or a file system that cannot lock). Never waits.
pub fn dir_locked(dir: &Path) -> Option<bool> {
    let file = lock_file(dir, false)?;
    match file.try_lock() {
        Ok(()) => Some(false),
        Err(std::fs::TryLockError::WouldBlock) => Some(true),
        Err(std::fs::TryLockError::Error(_)) => None,
    }
}

/// The exclusive lock of `dir` ([`lock_dir`]) without waiting for another holder beyond a
/// moment (a reader testing it with [`dir_locked`] holds it for microseconds): `Ok(Some)`
/// taken, `Ok(None)` when the file system cannot lock (go on without it), `Err(())` when
/// another process holds it.
#[allow(clippy::result_unit_err)]
pub fn try_lock_dir(dir: &Path) -> std::result::Result<Option<File>, ()> {
    let Some(file) = lock_file(dir, true) else {
        return Ok(None);
    };
    for _ in 0..20 {
        match file.try_lock() {
            Ok(()) => return Ok(Some(file)),
            Err(std::fs::TryLockError::WouldBlock) => std::thread::sleep(std::time::Duration::from_millis(50)),
            Err(std::fs::TryLockError::Error(_)) => return Ok(None),
        }
    }
    Err(())
}

/// `dir/.lock`, the file every lock of `dir` is taken on, opened for locking (created when
/// `create`; never truncated); `None` when it cannot be opened (or is absent).
fn lock_file(dir: &Path, create: bool) -> Option<File> {
    std::fs::OpenOptions::new().create(create).truncate(false).write(true).open(dir.join(".lock")).ok()
}

/// Writes `bytes` to `path` atomically (temp file in the same directory, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes).map_err(|e| Error::io(path, e)))
}

/// Writes to a temporary sibling of `path` through `write` (buffered), syncs it and
/// renames it over `path`: a reader never sees a half-written file, and what is written
/// is never held whole in memory. Returns `write`'s value; on any error (`write`'s own,
/// kept as it is, or the file's) the temporary file is removed.
pub fn write_atomic_with<T>(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<T>) -> Result<T> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "out".into());
    // Unique per process and per call: two threads writing one path never share it.
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.{}.{n}.tmp", std::process::id()));
    let result = (|| {
        let file = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let mut f = std::io::BufWriter::with_capacity(1 << 20, file);
        let value = write(&mut f)?;
        let f = f.into_inner().map_err(|e| Error::io(path, e.into_error()))?;
        f.sync_all().map_err(|e| Error::io(path, e))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
        Ok(value)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A long-format CSV table built in memory, then written atomically.
pub struct CsvTable {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl CsvTable {
    /// An empty table with the given columns.
    pub fn new<S: Into<String>>(header: impl IntoIterator<Item = S>) -> Self {
        CsvTable { header: header.into_iter().map(Into::into).collect(), rows: Vec::new() }
    }

    /// Appends a row (must have one value per column).
    pub fn push(&mut self, row: Vec<String>) {
        debug_assert_eq!(row.len(), self.header.len(), "row length must match the header");
        self.rows.push(row);
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// True when the table has no rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// CSV bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let to_err = |e: csv::Error| Error::Invalid(format!("CSV encoding failed: {e}"));
        w.write_record(&self.header).map_err(to_err)?;
        for r in &self.rows {
            w.write_record(r).map_err(to_err)?;
        }
        w.into_inner().map_err(|e| Error::Invalid(format!("CSV encoding failed: {e}")))
    }

    /// Writes the table to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_bytes()?)
    }
}

/// Formats a float for CSV: shortest representation that round-trips (deterministic).
pub fn fmt_f64(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn sha256_hex_gives_the_standard_digests() {
        // FIPS 180-2, appendix B.1, and the digest of no input.
        assert_eq!(super::sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!(super::sha256_hex(b""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    }

    use super::*;

    #[test]
    fn threads_writing_one_path_at_once_leave_one_whole_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame.f32");
        // Eight writers of 64 KiB each, every one with its own byte: the file ends as one of
        // them whole (a shared temporary file would interleave them, or lose a rename).
        std::thread::scope(|s| {
            for t in 0..8u8 {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..20 {
                        write_atomic(path, &vec![t; 1 << 16]).unwrap();
                    }
                });
            }
        });
        let b = std::fs::read(&path).unwrap();
        assert_eq!(b.len(), 1 << 16);
        assert!(b.iter().all(|&v| v == b[0]), "bytes of two writers in one file");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left.len(), 1, "temporary files left: {left:?}");
    }
}
