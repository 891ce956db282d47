//! The lifelong runner: builds the stream, runs every cell (method variant × seed), possibly
//! in parallel, checkpoints after every segment, and writes the run's CSVs.
//!
//! The protocol is enforced here, not trusted to learners: a learner is handed only the
//! current segment, evaluation covers every domain (past, current, future) on both splits,
//! the untrained model is evaluated first (epoch 0), and descriptors are checked.
pub mod budget;
pub mod cell;
pub mod fidelity;
pub mod outputs;
pub mod progress;
pub mod status;
pub mod stream;
pub mod views;

use crate::data::Dataset;
use crate::datasets::{DatasetsFile, OpenMode};
use crate::error::{Error, Result};
use crate::evaluation::{EvalSet, EvalSplit};
use crate::learner::Learner;
use crate::output::{write_atomic, write_atomic_with};
use crate::protocol::Protocol;
use crate::registry::Registry;
use cell::{build_learner, run_cell, CellId, CellProgress, CellResults, CellStop};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use stream::{build_stream, StreamSegment};

/// How to run (command-line options that are not part of the protocol).
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Run directory (default: `<output_dir>/<name>-<UTC time>`).
    pub out_dir: Option<PathBuf>,
    /// Continue an interrupted run in `out_dir` (or the newest unfinished run of this protocol).
    pub resume: bool,
    /// No progress display (`progress`: the expected total, then a bar or log lines).
    pub quiet: bool,
    /// Cells run at the same time (default: rayon's thread count).
    pub jobs: Option<usize>,
    /// Test hook: every cell stops after this many segments (after its checkpoint).
    pub halt_after_segments: Option<usize>,
    /// The command line, recorded in `run.toml`.
    pub command_line: String,
    /// Only check (`bench validate`): open datasets read-only.
    pub inspect_only: bool,
    /// Run only this shard of the cells (`--shard i/n`).
    pub shard: Option<Shard>,
    /// Use this datasets file instead of the protocol's `datasets_file` (`--datasets`).
    pub datasets: Option<PathBuf>,
    /// Memory this run may use, in bytes (`--memory-limit`; default: what the machine or
    /// the cgroup has available), for the check of [`budget`].
    pub memory_limit: Option<u64>,
}

/// One of `count` disjoint parts of a protocol's cells (`--shard index/count`, 1-based), so
/// that a batch scheduler's array of `count` jobs runs every cell exactly once and `bench
/// aggregate` merges their run directories. The parts are balanced by the cost priors
/// ([`shard_cells`]); the run records the cells its shard holds (`shard_cells` in
/// `run.toml`), and a run recorded before that (cells round-robin: cell k of the protocol's
/// order in shard `k mod count + 1`, [`Shard::holds`]) resumes as it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `i/n` with 1 ≤ i ≤ n.
    pub fn parse(text: &str) -> std::result::Result<Shard, String> {
        let bad = || format!("--shard `{text}`: expected i/n with 1 ≤ i ≤ n (e.g. 2/8 for the second of eight jobs)");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) =
            (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// Whether the k-th cell (0-based, protocol order) belongs to this shard under the
    /// round-robin partition of runs recorded without `shard_cells`.
    pub fn holds(&self, k: usize) -> bool {
        k % self.count + 1 == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Every cell of the protocol in order (methods as listed, each variant, then seeds).
pub fn protocol_cells(p: &Protocol) -> Vec<CellId> {
    let methods: Vec<(String, String)> = p.methods.iter().map(|m| (m.label.clone(), m.variant.clone())).collect();
    cells_of(&methods, &p.seeds)
}

/// The cells of (label, variant) method variants in order × `seeds` (the order `--shard`
/// and `bench status` count in).
pub fn cells_of(methods: &[(String, String)], seeds: &[u64]) -> Vec<CellId> {
    methods
        .iter()
        .enumerate()
        .flat_map(|(i, (label, variant))| {
            seeds.iter().map(move |&s| CellId {
                method_index: i,
                label: label.clone(),
                variant: variant.clone(),
                seed: s,
            })
        })
        .collect()
}

/// The shard (0-based) of each of `costs.len()` units of work over `count` shards, by
/// longest processing time first: units in decreasing cost (ties in order) each go to the
/// shard with the least cost so far (ties: fewer units, then the lower index). Every
/// shard's total is at most the mean total plus the largest unit's cost, and no shard is
/// empty while there are at least `count` units.
pub fn balance(costs: &[f64], count: usize) -> Vec<usize> {
    let count = count.max(1);
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]).then(a.cmp(&b)));
    let (mut load, mut held) = (vec![0.0f64; count], vec![0usize; count]);
    let mut owner = vec![0usize; costs.len()];
    for u in order {
        let s = (0..count)
            .min_by(|&x, &y| load[x].total_cmp(&load[y]).then(held[x].cmp(&held[y])).then(x.cmp(&y)))
            .expect("at least one shard");
        owner[u] = s;
        load[s] += costs[u];
        held[s] += 1;
    }
    owner
}

/// The shard (0-based) of every cell of `all` (the whole protocol, in order) over `count`
/// shards: the cells that run are dealt out by [`balance`] on their expected cost (the
/// cost priors of `bench validate`), and the copies of a seed-independent method
/// variant's first-seed cell go with it. The partition depends only on the protocol, the
/// dataset and the build's priors: every task of an array computes the same one.
fn shard_of_cells(ctx: &RunCtx, cache: &EvalCache, all: &[CellId], count: usize) -> Vec<usize> {
    let head: Vec<usize> = (0..all.len()).map(|i| copy_source(ctx, all, &all[i]).unwrap_or(i)).collect();
    let heads: Vec<usize> = (0..all.len()).filter(|&i| head[i] == i).collect();
    let costs: Vec<f64> = cell_plans(ctx, all, &heads, cache).iter().map(|c| c.total()).collect();
    let owner = balance(&costs, count);
    let mut shard_of = vec![0; all.len()];
    for (u, &i) in heads.iter().enumerate() {
        shard_of[i] = owner[u];
    }
    head.iter().map(|&h| shard_of[h]).collect()
}

/// The cells of `shard` (all of the protocol's without one) in protocol order, by
/// [`shard_of_cells`], so that the shards of a job array take about the same time.
pub fn shard_cells(ctx: &RunCtx, cache: &EvalCache, shard: Option<Shard>) -> Vec<CellId> {
    let all = protocol_cells(&ctx.protocol);
    let Some(sh) = shard.filter(|s| s.count > 1) else { return all };
    let owner = shard_of_cells(ctx, cache, &all, sh.count);
    all.into_iter().zip(owner).filter(|(_, o)| o + 1 == sh.index).map(|(c, _)| c).collect()
}

/// The cells a recorded run holds of `all` (its protocol's, in order): those its
/// `[run]` table lists in `shard_cells`; for a sharded run recorded before that list, the
/// round-robin shard's; else all (what `--resume` and `bench status` read).
pub fn recorded_cells(all: Vec<CellId>, run: Option<&toml::Table>, shard: Option<Shard>) -> Vec<CellId> {
    match run.and_then(|r| r.get("shard_cells")).and_then(|v| v.as_array()) {
        Some(names) => {
            let names: Vec<&str> = names.iter().filter_map(|v| v.as_str()).collect();
            all.into_iter().filter(|c| names.contains(&c.name().as_str())).collect()
        }
        None => {
            all.into_iter().enumerate().filter(|(k, _)| shard.is_none_or(|sh| sh.holds(*k))).map(|(_, c)| c).collect()
        }
    }
}

/// Everything a run needs, prepared and checked (also what `bench validate` checks).
pub struct RunCtx {
    pub protocol: Protocol,
    pub protocol_path: PathBuf,
    pub datasets_file: DatasetsFile,
    pub dataset: Box<dyn Dataset>,
    pub registry: Registry,
    pub stream: Vec<StreamSegment>,
    pub options: RunOptions,
}

/// (domain, streamed trajectories) → the seen set over them.
type SeenKey = (String, Vec<String>);

/// Evaluation sets shared by all cells: test sets per domain, seen sets built on demand.
pub struct EvalCache {
    tests: Vec<Arc<EvalSet>>,
    seen: Mutex<HashMap<SeenKey, Arc<EvalSet>>>,
}

impl EvalCache {
    fn new(ctx: &RunCtx) -> Self {
        let tests = ctx
            .protocol
            .domains
            .iter()
            .map(|d| Arc::new(EvalSet::test(ctx.dataset.as_ref(), d, ctx.protocol.positive_radius_m)))
            .collect();
        EvalCache { tests, seen: Mutex::new(HashMap::new()) }
    }

    /// Test sets of every protocol domain, in protocol order.
    pub fn tests(&self) -> &[Arc<EvalSet>] {
        &self.tests
    }

    /// Test set of protocol domain `j`.
    pub fn test(&self, j: usize) -> Arc<EvalSet> {
        self.tests[j].clone()
    }

    /// Seen set of `domain` over the given streamed trajectories.
    pub fn seen(&self, dataset: &dyn Dataset, domain: &str, trajectories: &[String], radius_m: f64) -> Arc<EvalSet> {
        let key = (domain.to_string(), trajectories.to_vec());
        if let Some(s) = self.seen.lock().expect("eval cache lock").get(&key) {
            return s.clone();
        }
        let set = Arc::new(EvalSet::build(dataset, domain, EvalSplit::Seen, trajectories, radius_m));
        self.seen.lock().expect("eval cache lock").entry(key).or_insert(set).clone()
    }
}

/// What a finished run produced.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub dir: PathBuf,
    pub cells: usize,
    pub files: Vec<PathBuf>,
}

/// Why a run stopped without finishing.
#[derive(Debug, thiserror::Error)]
pub enum RunStop {
    #[error("run halted after {segments} segment(s) per cell by --halt-after-segments; continue it with --resume --out {}", dir.display())]
    Halted { dir: PathBuf, segments: usize },
    #[error(transparent)]
    Failed(#[from] Error),
}

/// Loads and checks a protocol with its dataset and methods; nothing is written.
pub fn prepare(protocol_path: &Path, registry: Registry, options: RunOptions) -> Result<RunCtx> {
    let mut protocol = Protocol::load(protocol_path, &registry)?;
    if let Some(d) = &options.datasets {
        protocol.datasets_file = d.clone();
    }
    let datasets_file = DatasetsFile::load(&protocol.datasets_file)?;
    let mode = if options.inspect_only { OpenMode::Inspect } else { OpenMode::Prepare { quiet: options.quiet } };
    let dataset = datasets_file.open_with(&protocol.dataset, mode)?;
    protocol.check_dataset(dataset.as_ref(), protocol_path)?;
    let stream = build_stream(dataset.as_ref(), &protocol);
    let ctx = RunCtx {
        protocol,
        protocol_path: protocol_path.to_path_buf(),
        datasets_file,
        dataset,
        registry,
        stream,
        options,
    };
    // Every method must build for this dataset (frame shape) before anything runs.
    for m in &ctx.protocol.methods {
        build_learner(&ctx, m, ctx.protocol.seeds[0]).map_err(|e| Error::Protocol {
            path: protocol_path.to_path_buf(),
            message: format!("[methods.{}] variant `{}`: {e}", m.label, m.variant),
        })?;
    }
    Ok(ctx)
}

/// Checks that `dir` could be created and written, without writing anything.
pub fn check_writable(dir: &Path) -> Result<()> {
    let mut probe = dir.to_path_buf();
    while !probe.exists() {
        match probe.parent() {
            Some(p) if !p.as_os_str().is_empty() => probe = p.to_path_buf(),
            _ => probe = PathBuf::from("."),
        }
        if probe == Path::new(".") {
            break;
        }
    }
    let meta = std::fs::metadata(&probe).map_err(|e| Error::io(&probe, e))?;
    if !meta.is_dir() {
        return Err(Error::Run {
            path: dir.to_path_buf(),
            message: format!("{} is a file, not a directory: choose another output directory", probe.display()),
        });
    }
    if meta.permissions().readonly() {
        return Err(Error::Run {
            path: dir.to_path_buf(),
            message: format!("{} is read-only: choose a writable output directory (--out)", probe.display()),
        });
    }
    Ok(())
}

/// `YYYYMMDD-HHMMSS` in UTC, for run ids.
fn utc_stamp() -> String {
    let (y, m, d, h, min, s) = utc_civil(std::time::SystemTime::now());
    format!("{y:04}{m:02}{d:02}-{h:02}{min:02}{s:02}")
}

/// (year, month, day, hour, minute, second) of `t` in UTC.
pub(crate) fn utc_civil(t: std::time::SystemTime) -> (i64, i64, i64, u64, u64, u64) {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d, rem / 3600, rem % 3600 / 60, rem % 60)
}

#[derive(Debug, Serialize, Deserialize)]
struct CellState {
    progress: CellProgress,
    learner_file: Option<String>,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| Error::Run {
        path: path.to_path_buf(),
        message: format!("corrupt checkpoint ({e}); delete it to rerun this cell"),
    })
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let bytes = serde_json::to_vec(value).map_err(|e| Error::Invalid(format!("cannot encode checkpoint: {e}")))?;
    write_atomic(path, &bytes)
}

/// The memory check of [`budget`]: the `jobs` largest of the cells that run (`work`), at
/// the end of the stream, and what they share, against the memory this run may use.
fn check_memory(ctx: &RunCtx, cells: &[CellId], work: &[usize], jobs: usize) -> std::result::Result<(), String> {
    let Some((available, source)) = budget::available(ctx.options.memory_limit) else { return Ok(()) };
    let shape = ctx.dataset.frame_shape();
    let streamed: u64 = ctx.stream.iter().map(|s| s.frames.len() as u64).sum();
    let needs: Vec<budget::CellNeed> = work
        .iter()
        .map(|&i| {
            let id = &cells[i];
            let m = &ctx.protocol.methods[id.method_index];
            let prior = ctx
                .registry
                .get(&m.kind)
                .and_then(|s| s.memory_prior(&m.params, shape))
                .unwrap_or_else(|| crate::method::MemoryPrior::learned(shape));
            budget::need(format!("{} seed {}", m.key(), id.seed), prior, streamed)
        })
        .collect();
    budget::check(&needs, budget::shared_bytes(shape.len()), jobs, available, source)
}

/// Finds the run directory to use.
fn run_dir(ctx: &RunCtx) -> Result<PathBuf> {
    let p = &ctx.protocol;
    if let Some(d) = &ctx.options.out_dir {
        return Ok(d.clone());
    }
    if ctx.options.resume {
        // The newest unfinished run of this protocol.
        let mut candidates: Vec<PathBuf> = std::fs::read_dir(&p.output_dir)
            .map_err(|e| Error::io(&p.output_dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|d| d.file_name().is_some_and(|n| n.to_string_lossy().starts_with(&format!("{}-", p.name))))
            .filter(|d| std::fs::read_to_string(d.join("run.toml")).is_ok_and(|s| s.contains("status = \"running\"")))
            .collect();
        candidates.sort();
        return candidates.pop().ok_or_else(|| Error::Run {
            path: p.output_dir.clone(),
            message: format!("no unfinished run of protocol `{}` to resume; pass --out <run-dir>", p.name),
        });
    }
    Ok(p.output_dir.join(format!("{}-{}", p.name, utc_stamp())))
}

/// The progress display's plan of the cells `work` of `cells` (the ones that run, copies
/// cost nothing): each epoch's expected seconds by the methods' cost priors.
fn cell_plans(ctx: &RunCtx, cells: &[CellId], work: &[usize], cache: &EvalCache) -> Vec<progress::CellPlan> {
    let p = &ctx.protocol;
    // One evaluation describes every domain's test set and a seen set of about as many
    // frames (the seen sets grow with the stream; twice the test sets is the estimate).
    let test_frames: usize = cache.tests().iter().map(|t| t.references.len() + t.queries.len()).sum();
    let schedule = progress::Schedule {
        frames: ctx.stream.iter().map(|s| s.frames.len()).collect(),
        epochs_per_segment: p.epochs_per_segment as usize,
        eval_every: p.eval_every as usize,
        eval_frames: 2 * test_frames,
        frame_values: ctx.dataset.frame_shape().len(),
    };
    work.iter()
        .map(|&i| {
            let id = &cells[i];
            let m = &p.methods[id.method_index];
            let prior = ctx.registry.get(&m.kind).map(|s| s.cost_prior(&m.params)).unwrap_or_default();
            let key = m.key();
            let name = format!("{key} seed {}", id.seed);
            progress::CellPlan::new(&key, &name, prior, &schedule)
        })
        .collect()
}

/// What a protocol is expected to cost before it runs, by the cost priors (`bench
/// validate`): one core per cell.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpectedCost {
    /// Per method variant (`label/variant`), in protocol order: expected core-minutes of
    /// one cell, and the cells that run (seed-independent methods run one seed's cell).
    pub variants: Vec<(String, f64, usize)>,
    /// Core-minutes of the whole protocol.
    pub total: f64,
    /// Core-minutes of each shard of `--shard i/n` (empty without shards): the cells
    /// [`shard_cells`] deals to it.
    pub shards: Vec<f64>,
}

/// The [`ExpectedCost`] of `ctx`'s protocol, split into `shards` shards (0: none).
pub fn expected_cost(ctx: &RunCtx, shards: usize) -> ExpectedCost {
    let cache = EvalCache::new(ctx);
    let all = protocol_cells(&ctx.protocol);
    let work: Vec<usize> = (0..all.len()).filter(|&i| copy_source(ctx, &all, &all[i]).is_none()).collect();
    let minutes: Vec<f64> = cell_plans(ctx, &all, &work, &cache).iter().map(|c| c.total() / 60.0).collect();
    let keys: Vec<String> = work.iter().map(|&i| ctx.protocol.methods[all[i].method_index].key()).collect();
    let variants = ctx
        .protocol
        .methods
        .iter()
        .filter_map(|m| {
            let key = m.key();
            let mine: Vec<f64> = keys.iter().zip(&minutes).filter(|(k, _)| **k == key).map(|(_, &v)| v).collect();
            (!mine.is_empty()).then(|| (key, mine[0], mine.len()))
        })
        .collect();
    // Each shard runs the cells dealt to it (a copy goes with its source).
    let mut per_shard = vec![0.0; shards];
    if shards > 0 {
        let owner = shard_of_cells(ctx, &cache, &all, shards);
        for (&i, m) in work.iter().zip(&minutes) {
            per_shard[owner[i]] += m;
        }
    }
    ExpectedCost { variants, total: minutes.iter().sum(), shards: per_shard }
}

/// Runs every cell of the protocol and writes the run directory.
pub fn run(ctx: RunCtx) -> std::result::Result<RunSummary, RunStop> {
    let dir = run_dir(&ctx)?;
    let p = &ctx.protocol;
    let mut recorded = None;
    if ctx.options.resume {
        let text = std::fs::read_to_string(dir.join("run.toml")).map_err(|e| Error::Run {
            path: dir.clone(),
            message: format!("nothing to resume here: cannot read run.toml ({e})"),
        })?;
        let shard = ctx.options.shard.map(|s| s.to_string()).unwrap_or_else(|| "1/1".into());
        // Runs recorded before sharding existed hold no shard: they are whole (1/1).
        let same_shard =
            if text.contains("\nshard = ") { text.contains(&format!("\nshard = \"{shard}\"")) } else { shard == "1/1" };
        if !same_shard {
            return Err(Error::Run {
                path: dir.clone(),
                message: format!(
                    "this run was started with another --shard than {shard}; resume with the same --shard"
                ),
            }
            .into());
        }
        if !text.contains(&format!("protocol_hash = \"{}\"", p.hash())) {
            return Err(Error::Run {
                path: dir.clone(),
                message: "the protocol (or --methods/--seeds) differs from the one this run was started with; resume with the same arguments or start a new run".into(),
            }
            .into());
        }
        // A resumed shard keeps the cells it started with, whatever this build's priors.
        let doc: Option<toml::Table> = text.parse().ok();
        let run = doc.as_ref().and_then(|d| d.get("run")).and_then(|r| r.as_table());
        recorded = Some(recorded_cells(protocol_cells(p), run, ctx.options.shard));
    } else if dir.join("run.toml").exists() {
        return Err(Error::Run {
            path: dir.clone(),
            message: "already holds a run; use --resume to continue it or choose another --out".into(),
        }
        .into());
    }
    let cache = EvalCache::new(&ctx);
    let cells = recorded.unwrap_or_else(|| shard_cells(&ctx, &cache, ctx.options.shard));
    if cells.is_empty() {
        let all = protocol_cells(p);
        let units = all.iter().filter(|c| copy_source(&ctx, &all, c).is_none()).count();
        return Err(Error::Run {
            path: dir.clone(),
            message: format!(
                "shard {} holds no cell: the protocol's {} cell(s) are {units} unit(s) of work (a seed-independent method's copies go with its cell); use at most {units} shards",
                ctx.options.shard.map(|s| s.to_string()).unwrap_or_default(),
                all.len()
            ),
        }
        .into());
    }
    // Cells of seed-independent methods for other seeds than the first are copies of the
    // first seed's cell, when this run (shard) holds it.
    let source: Vec<Option<usize>> = cells.iter().map(|id| copy_source(&ctx, &cells, id)).collect();
    let work: Vec<usize> = (0..cells.len()).filter(|&i| source[i].is_none()).collect();
    let jobs = ctx.options.jobs.unwrap_or_else(rayon::current_num_threads).clamp(1, work.len().max(1));
    check_memory(&ctx, &cells, &work, jobs).map_err(|message| Error::Run { path: dir.clone(), message })?;
    check_writable(&dir)?;
    std::fs::create_dir_all(&dir).map_err(|e| Error::Run {
        path: dir.clone(),
        message: format!("cannot create the run directory ({e}); choose a writable --out"),
    })?;
    // Held while this process runs the directory: `bench status` tells a live run from
    // an interrupted one by it, and a second process (e.g. two lanes resuming the same
    // run) is refused instead of writing the same checkpoints.
    let _lock = crate::output::try_lock_dir(&dir).map_err(|()| Error::Run {
        path: dir.clone(),
        message: "another process is running this run directory (it holds its .lock); wait for it to end, or choose another --out".into(),
    })?;
    outputs::write_run_toml(&ctx, &dir, &cells, "running")?;

    // Cells run on `jobs` plain threads taking cells from a shared counter; the learners'
    // own parallel kernels run on rayon's global pool. (Cells as rayon tasks in the same
    // pool nest: a worker waiting inside one cell's kernel steals another whole cell and
    // runs it on top of its stack, which serializes the cells.)
    // The progress display's plan of the cells that run (copies cost nothing).
    let lane_of: Vec<Option<usize>> = {
        let mut k = 0;
        (0..cells.len())
            .map(|i| {
                if source[i].is_none() {
                    k += 1;
                    Some(k - 1)
                } else {
                    None
                }
            })
            .collect()
    };
    let plans = cell_plans(&ctx, &cells, &work, &cache);
    let bar = progress::Progress::new(progress::Estimator::new(plans, jobs), ctx.options.quiet);
    bar.announce(work.len(), jobs);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let concurrency = Concurrency::default();
    let slots: Vec<Mutex<Option<std::result::Result<CellResults, CellStop>>>> =
        cells.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(&i) = work.get(k) else { break };
                let lane = lane_of[i].expect("a cell that runs has a plan");
                let r = run_one(&ctx, &cache, &dir, (i, &cells[i]), (lane, &bar), &concurrency, jobs == 1);
                *slots[i].lock().expect("cell result slot") = Some(r);
            });
        }
    });
    let mut results: Vec<Option<std::result::Result<CellResults, CellStop>>> =
        slots.into_iter().map(|m| m.into_inner().expect("cell result slot")).collect();
    for (i, src) in source.iter().enumerate() {
        let Some(src) = *src else { continue };
        let copied = match &results[src] {
            Some(Ok(res)) => {
                let mut res = res.clone();
                res.timings.clear();
                res.concurrent_cells = None;
                res.copied_from_seed = Some(cells[src].seed);
                write_json(&dir.join(".cells").join(cells[i].dir_name()).join("done.json"), &res)?;
                Ok(res)
            }
            _ => Err(CellStop::Halted),
        };
        results[i] = Some(copied);
    }
    let results: Vec<std::result::Result<CellResults, CellStop>> =
        results.into_iter().map(|r| r.expect("every cell ran or was copied")).collect();
    bar.clear();

    let mut done = Vec::new();
    let mut halted = false;
    for (id, r) in cells.iter().zip(results) {
        match r {
            Ok(res) => done.push((id.clone(), res)),
            Err(CellStop::Halted) => halted = true,
            Err(CellStop::Failed(e)) => return Err(e.into()),
        }
    }
    if halted {
        return Err(RunStop::Halted { dir, segments: ctx.options.halt_after_segments.unwrap_or(0) });
    }
    let files = outputs::write_csvs(&ctx, &dir, &done)?;
    outputs::write_run_toml(&ctx, &dir, &cells, "complete")?;
    Ok(RunSummary { dir, cells: done.len(), files })
}

/// The cells running in this process, each with the most cells it has seen running at once
/// (itself included), for `resources.csv`'s `concurrent_cells`.
#[derive(Debug, Default)]
pub struct Concurrency {
    running: Mutex<Vec<(usize, usize)>>,
}

impl Concurrency {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<(usize, usize)>> {
        self.running.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Cell `cell` starts: every running cell (it included) has now seen as many at once
    /// as are running.
    pub fn enter(&self, cell: usize) {
        let mut r = self.lock();
        r.push((cell, 0));
        let n = r.len();
        for e in r.iter_mut() {
            e.1 = e.1.max(n);
        }
    }

    /// The most cells seen at once by running cell `cell` so far (0 when it is not running).
    pub fn peak(&self, cell: usize) -> usize {
        self.lock().iter().find(|e| e.0 == cell).map_or(0, |e| e.1)
    }

    /// Cell `cell` ends; returns its peak.
    pub fn leave(&self, cell: usize) -> usize {
        let mut r = self.lock();
        match r.iter().position(|e| e.0 == cell) {
            Some(i) => r.remove(i).1,
            None => 0,
        }
    }
}

/// Raises `seen` to `now` (a resumed cell keeps the most of every process that ran it).
fn raise(seen: &mut Option<usize>, now: usize) {
    *seen = Some(seen.map_or(now, |s| s.max(now)));
}

/// For a cell of a seed-independent method and a seed other than the protocol's first:
/// the index in `cells` of the first seed's cell of the same variant, if held.
fn copy_source(ctx: &RunCtx, cells: &[CellId], id: &CellId) -> Option<usize> {
    let first = *ctx.protocol.seeds.first()?;
    let kind = &ctx.protocol.methods[id.method_index].kind;
    let independent = ctx.registry.get(kind).is_some_and(|s| s.seed_independent);
    if !independent || id.seed == first {
        return None;
    }
    cells.iter().position(|c| c.method_index == id.method_index && c.seed == first)
}

/// Labels (`label` or `label/variant`) of the protocol's seed-independent method variants:
/// with more than one seed, their cells of the other seeds are copies of the first's.
pub fn seed_independent_cells(ctx: &RunCtx) -> Vec<String> {
    if ctx.protocol.seeds.len() < 2 {
        return Vec::new();
    }
    ctx.protocol
        .methods
        .iter()
        .filter(|m| ctx.registry.get(&m.kind).is_some_and(|s| s.seed_independent))
        .map(|m| m.key())
        .collect()
}

/// A cell in progress, for as long as it lives: counted by the [`Concurrency`] registry,
/// marked finished in the progress display when dropped (on every return path).
struct Running<'a> {
    concurrency: &'a Concurrency,
    index: usize,
    bar: &'a progress::Progress,
    lane: usize,
}

impl Drop for Running<'_> {
    fn drop(&mut self) {
        self.concurrency.leave(self.index);
        self.bar.finish(self.lane);
    }
}

fn run_one(
    ctx: &RunCtx,
    cache: &EvalCache,
    dir: &Path,
    (index, id): (usize, &CellId),
    (lane, bar): (usize, &progress::Progress),
    concurrency: &Concurrency,
    solo: bool,
) -> std::result::Result<CellResults, CellStop> {
    concurrency.enter(index);
    let _running = Running { concurrency, index, bar, lane };
    let cdir = dir.join(".cells").join(id.dir_name());
    let done_path = cdir.join("done.json");
    let state_path = cdir.join("state.json");
    if ctx.options.resume && done_path.exists() {
        return Ok(read_json(&done_path)?);
    }
    // From before the learner is built: its parameters are part of the cell's peak. With
    // cells running together the mark is theirs to share, so it is not reset.
    if solo {
        crate::resources::reset_peak_rss();
    }
    let method = &ctx.protocol.methods[id.method_index];
    let mut learner: Box<dyn Learner> = build_learner(ctx, method, id.seed)?;
    let mut progress = CellProgress::default();
    if ctx.options.resume && state_path.exists() {
        let state: CellState = read_json(&state_path)?;
        if let Some(file) = &state.learner_file {
            let path = cdir.join(file);
            let f = std::fs::File::open(&path).map_err(|e| Error::io(&path, e))?;
            learner.read_state(&mut std::io::BufReader::with_capacity(1 << 20, f))?;
            progress = state.progress;
        }
    }
    bar.start(lane, ctx.protocol.epochs_for(progress.segments_done) as usize);
    let mut checkpoint = |prog: &CellProgress, l: &dyn Learner| -> Result<()> {
        // Streamed into a temporary file renamed when complete: the state is never copied
        // whole into memory.
        let name = format!("learner-{}.bin", prog.segments_done);
        let learner_file = if write_atomic_with(&cdir.join(&name), |w| l.write_state(w))? {
            Some(name)
        } else {
            let _ = std::fs::remove_file(cdir.join(&name));
            None
        };
        let mut state = CellState { progress: prog.clone(), learner_file };
        crate::resources::update_peak(&mut state.progress.results.peak_rss_bytes);
        raise(&mut state.progress.results.concurrent_cells, concurrency.peak(index));
        write_json(&state_path, &state)?;
        if prog.segments_done > 0 {
            let _ = std::fs::remove_file(cdir.join(format!("learner-{}.bin", prog.segments_done - 1)));
        }
        Ok(())
    };
    let on_epoch = || bar.epoch(lane);
    let mut results = run_cell(ctx, cache, id, learner.as_mut(), progress, &on_epoch, &mut checkpoint)?;
    crate::resources::update_peak(&mut results.peak_rss_bytes);
    raise(&mut results.concurrent_cells, concurrency.peak(index));
    write_json(&done_path, &results)?;
    if let Ok(entries) = std::fs::read_dir(&cdir) {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with("learner-") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let _ = std::fs::remove_file(&state_path);
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn shard_parses_one_based_and_refuses_the_rest() {
        assert_eq!(Shard::parse("2/8"), Ok(Shard { index: 2, count: 8 }));
        assert_eq!(Shard::parse(" 1 / 1 "), Ok(Shard { index: 1, count: 1 }));
        for bad in ["0/3", "4/3", "1/0", "3", "a/b", "1/2/3", ""] {
            let e = Shard::parse(bad).unwrap_err();
            assert!(e.contains(&format!("`{bad}`")) && e.contains("1 ≤ i ≤ n"), "{bad}: {e}");
        }
        assert_eq!(Shard { index: 3, count: 4 }.to_string(), "3/4");
    }

    #[test]
    fn concurrency_counts_every_cell_that_overlapped() {
        let c = Concurrency::default();
        c.enter(0);
        assert_eq!(c.peak(0), 1);
        c.enter(1);
        assert_eq!((c.peak(0), c.peak(1)), (2, 2));
        assert_eq!(c.leave(1), 2);
        // Cell 0 keeps its peak after the other left; cell 2 starts beside it.
        c.enter(2);
        assert_eq!((c.peak(0), c.peak(2)), (2, 2));
        assert_eq!(c.leave(0), 2);
        assert_eq!(c.leave(2), 2);
        // A cell alone.
        c.enter(3);
        assert_eq!(c.leave(3), 1);
        assert_eq!((c.peak(3), c.leave(3)), (0, 0), "not running");
        let mut seen = Some(2);
        raise(&mut seen, 1);
        assert_eq!(seen, Some(2), "a resumed cell keeps the earlier process's count");
        let mut none = None;
        raise(&mut none, 1);
        assert_eq!(none, Some(1));
    }

    /// Longest processing time first, by hand: 5 and 4 open the two shards, then each 3
    /// goes to the lighter one (4 → 7, 5 → 8, 7 → 10): loads 8 and 10 (the best is 9).
    #[test]
    fn balance_deals_the_largest_units_first_to_the_lightest_shard() {
        assert_eq!(balance(&[3.0, 5.0, 3.0, 4.0, 3.0], 2), [1, 0, 0, 1, 1]);
        // Equal costs go round: ties break by fewer units, then the lower index.
        assert_eq!(balance(&[1.0; 5], 3), [0, 1, 2, 0, 1]);
        // Zero-cost units still fill every shard.
        assert_eq!(balance(&[0.0; 3], 3), [0, 1, 2]);
        assert_eq!(balance(&[2.0], 1), [0]);
        assert!(balance(&[], 4).is_empty());
    }

    proptest! {
        /// Over random costs: every unit has one shard in range, no shard is empty while
        /// there are at least as many units as shards, and every shard's total is within
        /// the largest unit of the mean (list scheduling's bound).
        #[test]
        fn balance_is_within_the_largest_unit_of_the_mean(
            costs in proptest::collection::vec(0.0f64..100.0, 0..40),
            n in 1usize..10,
        ) {
            let owner = balance(&costs, n);
            prop_assert_eq!(owner.len(), costs.len());
            let mut load = vec![0.0; n];
            let mut held = vec![0usize; n];
            for (u, &s) in owner.iter().enumerate() {
                prop_assert!(s < n);
                load[s] += costs[u];
                held[s] += 1;
            }
            if costs.len() >= n {
                prop_assert!(held.iter().all(|&h| h > 0), "{:?}", held);
            }
            let mean = costs.iter().sum::<f64>() / n as f64;
            let largest = costs.iter().cloned().fold(0.0, f64::max);
            for l in load {
                prop_assert!(l <= mean + largest + 1e-9, "{} > {} + {}", l, mean, largest);
            }
        }

        /// The round-robin shards of runs recorded before `shard_cells` partition the
        /// cells: every cell is in exactly one, and shard sizes differ by at most one.
        #[test]
        fn shards_partition_the_cells(cells in 0usize..60, n in 1usize..12) {
            let mut owner = vec![0usize; cells];
            let mut sizes = Vec::new();
            for i in 1..=n {
                let sh = Shard { index: i, count: n };
                let held: Vec<usize> = (0..cells).filter(|&k| sh.holds(k)).collect();
                sizes.push(held.len());
                for k in held {
                    owner[k] += 1;
                }
            }
            prop_assert!(owner.iter().all(|&c| c == 1));
            prop_assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1);
        }
    }
}
