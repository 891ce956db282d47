//! `bench status`: how far a run directory has got (running, interrupted or complete), cell
//! by cell, from its `run.toml`, the checkpoints in `.cells/` and whether a process holds
//! the directory's lock (`.lock`, taken by the runner); it never opens the dataset or
//! starts anything. For the shards of a cluster run, one line per shard's cell.
use super::cell::CellId;
use super::{cells_of, recorded_cells, utc_civil, Shard};
use crate::error::{Error, Result};
use crate::rundir::RunRecord;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// Where one cell is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CellState {
    /// Its results are written (`done.json`).
    Done,
    /// Checkpointed after `segments_done` segments (`state.json`).
    InProgress { segments_done: usize },
    /// No checkpoint yet.
    NotStarted,
    /// A seed-independent method's cell for another seed than the protocol's first: it
    /// never runs; the run writes it as a copy of that seed's cell when it ends.
    CopyOf { seed: u64 },
}

/// One cell's state and when its checkpoint was last written.
#[derive(Debug, Clone)]
pub struct CellStatus {
    pub id: CellId,
    pub state: CellState,
    pub updated: Option<SystemTime>,
}

/// A run directory's progress.
#[derive(Debug, Clone)]
pub struct RunStatus {
    pub dir: PathBuf,
    pub name: String,
    /// `complete`, or for a run whose `run.toml` says `running`: `running` while a process
    /// holds the directory's lock, `interrupted` once none does (continue it with
    /// `--resume`), `running or interrupted` when the lock cannot tell (a run written
    /// before the lock existed, or a file system that cannot lock).
    pub status: String,
    pub shard: Option<Shard>,
    /// Segments of the stream each cell trains on.
    pub segments: usize,
    /// Source runs when the directory is a `bench aggregate` (then `cells` is empty).
    pub aggregate_of: usize,
    pub cells: Vec<CellStatus>,
}

#[derive(Deserialize)]
struct StateFile {
    progress: Progress,
}

#[derive(Deserialize)]
struct Progress {
    segments_done: usize,
}

/// Reads the progress of the run in `dir`.
pub fn status(dir: &Path) -> Result<RunStatus> {
    let rec = RunRecord::read(dir)?;
    let toml_path = dir.join("run.toml");
    let bad = |message: String| Error::Run { path: toml_path.clone(), message };
    let aggregate_of = rec.sources;
    // An aggregate's shard is `merged`; an unsharded run's `1/1`.
    let shard = match rec.str("shard") {
        _ if aggregate_of > 0 => None,
        "" => None,
        s => Some(Shard::parse(s).map_err(|e| bad(format!("[run] shard: {e}")))?).filter(|s| s.count > 1),
    };
    let methods: Vec<(String, String)> = rec.methods().into_iter().map(|(key, _)| key).collect();
    let seeds: Vec<u64> = rec.seeds().into_iter().filter_map(|s| u64::try_from(s).ok()).collect();
    let status = match rec.str("status") {
        "running" if aggregate_of == 0 => match crate::output::dir_locked(dir) {
            Some(true) => "running".to_string(),
            Some(false) => "interrupted (continue it with the same command and --resume)".to_string(),
            None => "running or interrupted".to_string(),
        },
        s => s.to_string(),
    };
    // Seed-independent method variants (`label` or `label/variant`) and the seed they run for.
    let independent: Vec<&str> = rec
        .run
        .get("seed_independent")
        .and_then(|v| v.as_array())
        .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
        .unwrap_or_default();
    let source =
        rec.run.get("seed_independent_source").and_then(|v| v.as_integer()).and_then(|s| u64::try_from(s).ok());
    let mut cells = Vec::new();
    if aggregate_of == 0 {
        let ids = recorded_cells(cells_of(&methods, &seeds), Some(&rec.run), shard);
        // As the runner decides: a copy when this run (shard) holds the source seed's cell.
        let copy_of = |id: &CellId| {
            let key = if id.variant == "default" { id.label.clone() } else { format!("{}/{}", id.label, id.variant) };
            let src = source.filter(|&s| s != id.seed && independent.contains(&key.as_str()))?;
            ids.iter().any(|c| c.method_index == id.method_index && c.seed == src).then_some(src)
        };
        for id in ids.clone() {
            let cdir = dir.join(".cells").join(id.dir_name());
            let (done, state) = (cdir.join("done.json"), cdir.join("state.json"));
            let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
            let (state, updated) = if done.exists() || status == "complete" {
                (CellState::Done, modified(&done))
            } else if state.exists() {
                let bytes = std::fs::read(&state).map_err(|e| Error::io(&state, e))?;
                let s: StateFile = serde_json::from_slice(&bytes).map_err(|e| Error::Run {
                    path: state.clone(),
                    message: format!("corrupt checkpoint ({e}); delete it to rerun this cell"),
                })?;
                (CellState::InProgress { segments_done: s.progress.segments_done }, modified(&state))
            } else if let Some(seed) = copy_of(&id) {
                (CellState::CopyOf { seed }, None)
            } else {
                (CellState::NotStarted, None)
            };
            cells.push(CellStatus { id, state, updated });
        }
    }
    Ok(RunStatus {
        dir: dir.to_path_buf(),
        name: rec.protocol.get("name").and_then(|v| v.as_str()).unwrap_or("").to_string(),
        status,
        shard,
        segments: rec.run.get("segments").and_then(|v| v.as_integer()).unwrap_or(0).max(0) as usize,
        aggregate_of,
        cells,
    })
}

impl RunStatus {
    /// Cells that are copies still to be written ([`CellState::CopyOf`]).
    pub fn copies(&self) -> usize {
        self.cells.iter().filter(|c| matches!(c.state, CellState::CopyOf { .. })).count()
    }

    /// (done, in progress, not started) cells, copies to be written left out.
    pub fn counts(&self) -> (usize, usize, usize) {
        let n = |f: fn(&CellState) -> bool| self.cells.iter().filter(|c| f(&c.state)).count();
        (
            n(|s| *s == CellState::Done),
            n(|s| matches!(s, CellState::InProgress { .. })),
            n(|s| *s == CellState::NotStarted),
        )
    }
}

fn stamp(t: SystemTime) -> String {
    let (y, m, d, h, min, _) = utc_civil(t);
    format!("{y:04}-{m:02}-{d:02} {h:02}:{min:02} UTC")
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let shard = self.shard.map(|s| format!(", shard {s}")).unwrap_or_default();
        if self.aggregate_of > 0 {
            return writeln!(
                f,
                "{}: protocol `{}`, aggregate of {} runs, {}",
                self.dir.display(),
                self.name,
                self.aggregate_of,
                self.status
            );
        }
        let (done, running, pending) = self.counts();
        let copies = match self.copies() {
            0 => String::new(),
            1 => ", 1 copy of a seed-independent cell, written at the end".to_string(),
            n => format!(", {n} copies of seed-independent cells, written at the end"),
        };
        writeln!(
            f,
            "{}: protocol `{}`{shard}, {}; {} cells: {done} done, {running} in progress, {pending} not started{copies}",
            self.dir.display(),
            self.name,
            self.status,
            self.cells.len()
        )?;
        let width = self.cells.iter().map(|c| c.id.label.len() + c.id.variant.len() + 1).max().unwrap_or(0);
        for c in &self.cells {
            let key = format!("{}/{}", c.id.label, c.id.variant);
            let what = match &c.state {
                CellState::Done => "done".to_string(),
                CellState::InProgress { segments_done } => {
                    format!("{segments_done}/{} segments", self.segments)
                }
                CellState::NotStarted => "not started".to_string(),
                CellState::CopyOf { seed } => {
                    format!("copy of seed {seed}'s cell, written at the end (seed-independent)")
                }
            };
            let when = c.updated.map(|t| format!("  (last written {})", stamp(t))).unwrap_or_default();
            writeln!(f, "  {key:<width$}  seed {:<3} {what}{when}", c.id.seed)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RUN: &str = r#"[run]
id = "r"
status = "running"
shard = "2/3"
segments = 4

[protocol]
name = "p"
seeds = [0, 1, 2]

[[protocol.methods]]
label = "a"
kind = "raw"
variant = "default"

[[protocol.methods]]
label = "b"
kind = "raw"
variant = "x"
"#;

    /// Shard 2/3 of 2 methods × 3 seeds holds the cells k = 1 and 4 of the protocol order:
    /// (a, seed 1) and (b, seed 1).
    #[test]
    fn status_lists_the_shards_cells_from_their_checkpoints() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("run.toml"), RUN).unwrap();
        let cell = |name: &str| {
            let d = dir.path().join(".cells").join(name);
            std::fs::create_dir_all(&d).unwrap();
            d
        };
        std::fs::write(cell("a__default__seed1").join("done.json"), "{}").unwrap();
        let st = status(dir.path()).unwrap();
        let got: Vec<(String, u64, CellState)> =
            st.cells.iter().map(|c| (c.id.label.clone(), c.id.seed, c.state.clone())).collect();
        assert_eq!(got, vec![("a".into(), 1, CellState::Done), ("b".into(), 1, CellState::NotStarted)]);
        assert!(st.cells[0].updated.is_some() && st.cells[1].updated.is_none());
        let text = st.to_string();
        // No lock file (a run written before the runner took one): the lock cannot tell.
        assert!(
            text.contains("shard 2/3, running or interrupted; 2 cells: 1 done, 0 in progress, 1 not started"),
            "{text}"
        );
        // While a process holds the directory's lock the run is running; once the holder
        // is gone (here: dropped, as when a killed process's descriptors close) it is
        // interrupted. The runner's own lock refuses a second holder meanwhile.
        let held = crate::output::try_lock_dir(dir.path()).unwrap().expect("this file system locks");
        assert_eq!(status(dir.path()).unwrap().status, "running");
        assert!(crate::output::try_lock_dir(dir.path()).is_err(), "a second holder is refused");
        drop(held);
        assert!(status(dir.path()).unwrap().to_string().contains("shard 2/3, interrupted (continue it"), "released");

        std::fs::write(cell("b__x__seed1").join("state.json"), r#"{"progress": {"segments_done": 3}}"#).unwrap();
        let st = status(dir.path()).unwrap();
        assert_eq!(st.cells[1].state, CellState::InProgress { segments_done: 3 });
        assert!(st.to_string().contains("  b/x        seed 1   3/4 segments  (last written 20"), "{st}");

        // A run that lists its shard's cells holds those, whatever the round robin says.
        let listed =
            RUN.replace("shard = \"2/3\"\n", "shard = \"2/3\"\nshard_cells = [\"a seed 0\", \"b/x seed 2\"]\n");
        std::fs::write(dir.path().join("run.toml"), &listed).unwrap();
        let st = status(dir.path()).unwrap();
        let got: Vec<(String, u64)> = st.cells.iter().map(|c| (c.id.label.clone(), c.id.seed)).collect();
        assert_eq!(got, vec![("a".into(), 0), ("b".into(), 2)]);
        std::fs::write(dir.path().join("run.toml"), RUN).unwrap();

        std::fs::write(cell("b__x__seed1").join("state.json"), "{").unwrap();
        let e = status(dir.path()).unwrap_err().to_string();
        assert!(e.contains("state.json") && e.contains("corrupt"), "{e}");
        let e = status(&dir.path().join("nothing")).unwrap_err().to_string();
        assert!(e.contains("run.toml"), "{e}");

        // An aggregate (shard `merged`, two sources) has no checkpoints of its own.
        let agg = RUN.replace("running", "complete").replace("\"2/3\"", "\"merged\"")
            + "\n[[sources]]\ndir = \"a\"\n\n[[sources]]\ndir = \"b\"\n";
        std::fs::write(dir.path().join("run.toml"), agg).unwrap();
        let st = status(dir.path()).unwrap();
        assert_eq!((st.aggregate_of, st.cells.len(), st.shard), (2, 0, None));
        assert!(st.to_string().contains("aggregate of 2 runs, complete"), "{st}");
    }

    /// A seed-independent method's cells for seeds 1 and 2 are copies of its seed-0 cell
    /// when the run holds that cell, and are not counted as cells still to start; a shard
    /// without the seed-0 cell runs them itself.
    #[test]
    fn status_tells_copies_of_seed_independent_cells_from_cells_to_run() {
        let dir = tempfile::tempdir().unwrap();
        let independent = "seed_independent = [\"a\"]\nseed_independent_source = 0\n";
        let unsharded = RUN.replace("shard = \"2/3\"\n", &format!("shard = \"1/1\"\n{independent}"));
        std::fs::write(dir.path().join("run.toml"), &unsharded).unwrap();
        let d = dir.path().join(".cells").join("a__default__seed0");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("done.json"), "{}").unwrap();
        let st = status(dir.path()).unwrap();
        let states: Vec<CellState> = st.cells.iter().map(|c| c.state.clone()).collect();
        use CellState::*;
        assert_eq!(states, vec![Done, CopyOf { seed: 0 }, CopyOf { seed: 0 }, NotStarted, NotStarted, NotStarted]);
        assert_eq!((st.counts(), st.copies()), ((1, 0, 3), 2));
        let text = st.to_string();
        assert!(text.contains("6 cells: 1 done, 0 in progress, 3 not started, 2 copies"), "{text}");
        assert!(text.contains("  a/default  seed 1   copy of seed 0's cell"), "{text}");

        // Shard 2/3 holds (a, seed 1) but not (a, seed 0): it runs that cell itself.
        let sharded = RUN.replace("shard = \"2/3\"\n", &format!("shard = \"2/3\"\n{independent}"));
        std::fs::write(dir.path().join("run.toml"), sharded).unwrap();
        let st = status(dir.path()).unwrap();
        assert_eq!(st.cells[0].state, NotStarted);
        assert_eq!(st.copies(), 0);
    }
}
