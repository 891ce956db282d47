//! The runner end to end: byte-identical reruns, resume after an interruption, and the
//! lifelong contract as seen from inside a learner.
use crate::common;

use common::{repo, write_protocol, NoParams};
use lifelong_bench::data::FrameId;
use lifelong_bench::prelude::*;
use lifelong_bench::runner::status::CellState;
use lifelong_bench::runner::{self, RunOptions, RunStop};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

const DETERMINISTIC: &[&str] = &[
    "curves.csv",
    "recall_at_k.csv",
    "r_matrix.csv",
    "continual_metrics.csv",
    "train.csv",
    "memory.csv",
    "queries.csv",
    "pca.csv",
    "similarity/raw__default__seed3__after-area2__area1.csv",
    "similarity/raw__default__seed4__after-none__area3.csv",
];

/// A stateful learner: describes frames relative to a mean image built from a random
/// subset (drawn with `ctx.rng`) of every training epoch's frames.
struct MeanSub {
    mean: Vec<f32>,
    seen: u64,
    seed: u64,
}

impl Method for MeanSub {
    type Params = NoParams;
    const NAME: &'static str = "mean-sub";
    const SUMMARY: &'static str = "test learner with state";
    fn build(_p: NoParams, ctx: &BuildCtx) -> Result<Self> {
        Ok(MeanSub { mean: vec![0.0; ctx.shape.len()], seen: 0, seed: ctx.seed })
    }
}

impl Learner for MeanSub {
    fn name(&self) -> &str {
        Self::NAME
    }
    fn descriptor_dim(&self) -> usize {
        self.mean.len()
    }
    fn train_epoch(&mut self, s: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
        let mut used = 0;
        for f in &s.frames {
            if ctx.rng.random_bool(0.5) {
                self.seen += 1;
                let w = 1.0 / self.seen as f32;
                for (m, v) in self.mean.iter_mut().zip(&f.data) {
                    *m += w * (v - *m);
                }
                used += 1;
            }
        }
        Ok(EpochStats { loss: Some(self.seed as f64 + used as f64 / 100.0), samples: used, ..Default::default() })
    }
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        let mut d = Descriptors::zeros(frames.len(), self.mean.len());
        for (i, f) in frames.iter().enumerate() {
            for ((o, v), m) in d.row_mut(i).iter_mut().zip(&f.data).zip(&self.mean) {
                *o = v - m;
            }
        }
        d.normalize_rows();
        Ok(d)
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        Ok(Some(serde_json::to_vec(&(&self.mean, self.seen)).unwrap()))
    }
    fn load_state(&mut self, b: &[u8]) -> Result<()> {
        let (m, s): (Vec<f32>, u64) =
            serde_json::from_slice(b).map_err(|e| Error::learner(Self::NAME, "load_state", e.to_string()))?;
        self.mean = m;
        self.seen = s;
        Ok(())
    }
}

fn registry() -> Registry {
    Registry::builtin().with::<MeanSub>().with::<Spy>()
}

fn run(protocol: &Path, out: &Path, resume: bool, halt: Option<usize>) -> std::result::Result<(), RunStop> {
    let opts = RunOptions {
        out_dir: Some(out.to_path_buf()),
        resume,
        quiet: true,
        halt_after_segments: halt,
        ..Default::default()
    };
    let ctx = runner::prepare(protocol, registry(), opts)?;
    runner::run(ctx).map(|_| ())
}

fn assert_same_csvs(a: &Path, b: &Path) {
    for f in DETERMINISTIC {
        let x = std::fs::read(a.join(f)).unwrap();
        let y = std::fs::read(b.join(f)).unwrap();
        assert!(x == y, "{f} differs between {} and {}", a.display(), b.display());
    }
}

#[test]
fn same_seed_gives_byte_identical_csvs_and_resume_continues_identically() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.mean-sub]\n[methods.raw]\n");
    let (a, b, c) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("c"));
    run(&p, &a, false, None).unwrap();
    run(&p, &b, false, None).unwrap();
    assert_same_csvs(&a, &b);

    // Interrupted after the first segment of every cell, then resumed.
    match run(&p, &c, false, Some(1)) {
        Err(RunStop::Halted { segments: 1, .. }) => {}
        other => panic!("expected a halt, got {other:?}"),
    }
    assert!(!c.join("curves.csv").exists(), "a halted run writes no final CSV");
    assert!(std::fs::read_to_string(c.join("run.toml")).unwrap().contains("status = \"running\""));
    // `bench status` of the halted run: 2 methods × seeds 3, 4, each checkpointed after one
    // segment, but raw's seed 4, a copy of its seed 3 written when the run ends (shown as such); a
    // complete run's cells are all done.
    // The halted process let go of the directory's lock: interrupted, not running.
    let st = runner::status::status(&c).unwrap();
    assert!(st.status.starts_with("interrupted"), "{}", st.status);
    let cells: Vec<(String, u64, CellState)> =
        st.cells.iter().map(|x| (x.id.label.clone(), x.id.seed, x.state.clone())).collect();
    let one = CellState::InProgress { segments_done: 1 };
    assert_eq!(
        cells,
        [
            ("mean-sub", 3, one.clone()),
            ("mean-sub", 4, one.clone()),
            ("raw", 3, one),
            ("raw", 4, CellState::CopyOf { seed: 3 })
        ]
        .map(|(m, s, st)| (m.to_string(), s, st))
        .to_vec()
    );
    assert!(
        st.to_string().contains("4 cells: 0 done, 3 in progress, 0 not started, 1 copy of a seed-independent cell"),
        "{st}"
    );
    assert!(st.to_string().contains(&format!("1/{} segments", st.segments)), "{st}");
    run(&p, &c, true, None).unwrap();
    assert_same_csvs(&a, &c);
    assert!(std::fs::read_to_string(c.join("run.toml")).unwrap().contains("status = \"complete\""));
    let st = runner::status::status(&c).unwrap();
    assert_eq!((st.status.as_str(), st.counts()), ("complete", (4, 0, 0)));

    // The learned state matters: mean-sub differs from raw, and the seeds differ.
    let curves = std::fs::read_to_string(a.join("curves.csv")).unwrap();
    let rows = |m: &str, s: &str| {
        curves
            .lines()
            .filter(|l| l.starts_with(&format!("{m},default,{s},")))
            .map(|l| l.split(',').skip(3).collect::<Vec<_>>().join(","))
            .collect::<Vec<_>>()
    };
    assert_ne!(rows("mean-sub", "3"), rows("raw", "3"));
    assert_ne!(rows("mean-sub", "3"), rows("mean-sub", "4"));
    assert_eq!(rows("raw", "3"), rows("raw", "4"), "a training-free method does not depend on the seed");

    // raw is seed-independent: its seed-4 cell is a copy of seed 3's, said in run.toml,
    // and has no timings of its own.
    let toml = std::fs::read_to_string(a.join("run.toml")).unwrap();
    assert!(toml.contains("seed_independent = [\"raw\"]") && toml.contains("seed_independent_source = 3"), "{toml}");
    let done = std::fs::read_to_string(a.join(".cells/raw__default__seed4/done.json")).unwrap();
    assert!(done.contains("\"copied_from_seed\":3"));
    let timings = std::fs::read_to_string(a.join("timings.csv")).unwrap();
    assert!(timings.lines().any(|l| l.starts_with("raw,default,3,")));
    assert!(!timings.lines().any(|l| l.starts_with("raw,default,4,")));
    assert!(timings.lines().any(|l| l.starts_with("mean-sub,default,4,")));
}

#[test]
fn resume_refuses_a_different_protocol() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.raw]\n");
    let out = dir.path().join("r");
    assert!(matches!(run(&p, &out, false, Some(1)), Err(RunStop::Halted { .. })));
    let q = write_protocol(dir.path(), "[methods.raw]\nheight = 8\n");
    let err = run(&q, &out, true, None).unwrap_err();
    assert!(err.to_string().contains("differs"), "{err}");
}

/// What the spy learner saw, per seed.
#[derive(Debug, Default, Clone)]
struct Seen {
    domains: Vec<String>,
    /// (segment index, trajectory, epoch_in_segment, frame ids).
    epochs: Vec<(usize, String, u32, Vec<FrameId>)>,
    ended: Vec<usize>,
}

static SPY: Mutex<Vec<(u64, Seen)>> = Mutex::new(Vec::new());

struct Spy {
    seed: u64,
    seen: Seen,
}

impl Method for Spy {
    type Params = NoParams;
    const NAME: &'static str = "spy";
    const SUMMARY: &'static str = "records what the runner hands it";
    fn build(_p: NoParams, ctx: &BuildCtx) -> Result<Self> {
        Ok(Spy { seed: ctx.seed, seen: Seen::default() })
    }
}

impl Learner for Spy {
    fn name(&self) -> &str {
        "spy"
    }
    fn descriptor_dim(&self) -> usize {
        1
    }
    fn begin_domain(&mut self, d: &DomainInfo) -> Result<()> {
        self.seen.domains.push(d.name.clone());
        Ok(())
    }
    fn train_epoch(&mut self, s: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
        self.seen.epochs.push((
            s.index,
            s.trajectory.clone(),
            ctx.epoch_in_segment,
            s.frames.iter().map(|f| f.meta.id).collect(),
        ));
        for f in &s.frames {
            assert_eq!(f.meta.trajectory, s.trajectory, "a segment holds frames of one trajectory");
        }
        Ok(EpochStats::default())
    }
    fn end_segment(&mut self, s: &Segment, _c: &mut TrainCtx) -> Result<()> {
        self.seen.ended.push(s.index);
        if s.index == 11 {
            SPY.lock().unwrap().push((self.seed, self.seen.clone()));
        }
        Ok(())
    }
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        Ok(Descriptors::from_vec(frames.len(), 1, vec![1.0; frames.len()]).unwrap())
    }
}

#[test]
fn learners_see_only_the_current_segment_in_stream_order() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.spy]\n");
    let out = dir.path().join("spy");
    run(&p, &out, false, None).unwrap();
    let spy = SPY.lock().unwrap().clone();
    assert_eq!(spy.len(), 2, "one report per seed");
    for (_, seen) in spy {
        assert_eq!(seen.domains, vec!["area1", "area2", "area3"], "begin_domain once per domain, in stream order");
        // toy-city-small: 2 train trajectories × 12 reference frames / 6 per segment = 4 segments per domain.
        assert_eq!(seen.ended, (0..12).collect::<Vec<_>>());
        assert_eq!(seen.epochs.len(), 12 * 2);
        let mut all: Vec<FrameId> = Vec::new();
        for (i, (seg, _, e, frames)) in seen.epochs.iter().enumerate() {
            assert_eq!(*seg, i / 2, "epochs of one segment are consecutive, segments in order");
            assert_eq!(*e as usize, i % 2 + 1);
            if i % 2 == 0 {
                // A new segment shares no frame with any earlier one: old data is never handed back.
                assert!(frames.iter().all(|f| !all.contains(f)), "segment {seg} repeats earlier frames");
                all.extend(frames);
            }
        }
        // Every train frame of the stream is seen exactly once (segments partition the trajectories).
        assert_eq!(all.len(), 3 * 2 * 12 * 3);
    }
    // Every evaluation covers every domain, with the untrained model first (epoch 0).
    let curves = std::fs::read_to_string(out.join("curves.csv")).unwrap();
    let epoch0: Vec<&str> = curves.lines().filter(|l| l.contains(",0,-1,none,")).collect();
    assert_eq!(epoch0.len(), 2 * 3, "epoch 0: test split of 3 domains, 2 seeds (nothing seen yet)");
    let future = curves.lines().filter(|l| l.contains(",area1,area3,test,")).count();
    assert!(future > 0, "future domains are evaluated while training on the first");
}

/// Returns a NaN loss on its second epoch.
struct NanLoss {
    epochs: u32,
}

impl Method for NanLoss {
    type Params = NoParams;
    const NAME: &'static str = "nan-loss";
    const SUMMARY: &'static str = "diverges";
    fn build(_p: NoParams, _ctx: &BuildCtx) -> Result<Self> {
        Ok(NanLoss { epochs: 0 })
    }
}

impl Learner for NanLoss {
    fn name(&self) -> &str {
        Self::NAME
    }
    fn descriptor_dim(&self) -> usize {
        1
    }
    fn train_epoch(&mut self, _s: &Segment, _c: &mut TrainCtx) -> Result<EpochStats> {
        self.epochs += 1;
        Ok(EpochStats { loss: Some(if self.epochs == 2 { f64::NAN } else { 1.0 }), samples: 1, ..Default::default() })
    }
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        Descriptors::from_vec(frames.len(), 1, vec![1.0; frames.len()])
    }
}

#[test]
fn nan_in_training_stops_the_run_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.nan-loss]\n");
    let out = dir.path().join("nan");
    let opts = RunOptions { out_dir: Some(out.clone()), quiet: true, ..Default::default() };
    let ctx = runner::prepare(&p, registry().with::<NanLoss>(), opts).unwrap();
    let err = runner::run(ctx).unwrap_err().to_string();
    assert!(
        err.contains("nan-loss") && err.contains("train_epoch") && err.contains("NaN") && err.contains("epoch 2"),
        "{err}"
    );
    assert!(!out.join("curves.csv").exists());
}

#[test]
fn run_toml_records_the_resolved_protocol_and_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.row-fft]\nharmonics = 5\n");
    let out = dir.path().join("rec");
    run(&p, &out, false, None).unwrap();
    let doc: toml::Table = toml::from_str(&std::fs::read_to_string(out.join("run.toml")).unwrap()).unwrap();
    let recorded: lifelong_bench::protocol::Protocol = doc["protocol"].clone().try_into().unwrap();
    let expected = lifelong_bench::protocol::Protocol::load(&p, &registry()).unwrap();
    assert_eq!(recorded, expected, "run.toml holds the fully resolved protocol");
    assert_eq!(recorded.methods[0].params.get("rows").and_then(|v| v.as_integer()), Some(32), "defaults are recorded");
    let ds = lifelong_bench::datasets::DatasetsFile::load(&repo().join("datasets.toml"))
        .unwrap()
        .open("toy-city-small")
        .unwrap();
    assert_eq!(doc["run"]["dataset_manifest_hash"].as_str(), Some(ds.manifest_hash().as_str()));
    assert_eq!(doc["dataset"]["kind"].as_str(), Some("toy"));
    assert_eq!(doc["run"]["crate_version"].as_str(), Some(env!("CARGO_PKG_VERSION")));
}

static DESCRIBED: [std::sync::atomic::AtomicUsize; 2] =
    [std::sync::atomic::AtomicUsize::new(0), std::sync::atomic::AtomicUsize::new(0)];

/// A training-free learner that counts its `describe` calls; `revision = true` declares
/// that its descriptors never change.
struct Counted {
    dim: usize,
    revision: bool,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct CountedParams {
    revision: bool,
}

impl MethodParams for CountedParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[("revision", "declare a revision")];
}

impl Method for Counted {
    type Params = CountedParams;
    const NAME: &'static str = "counted";
    const SUMMARY: &'static str = "test learner counting describe calls";
    fn build(p: CountedParams, ctx: &BuildCtx) -> Result<Self> {
        Ok(Counted { dim: ctx.shape.len(), revision: p.revision })
    }
}

impl Learner for Counted {
    fn name(&self) -> &str {
        Self::NAME
    }
    fn descriptor_dim(&self) -> usize {
        self.dim
    }
    fn revision(&self) -> Option<u64> {
        self.revision.then_some(0)
    }
    fn end_segment(&mut self, _s: &Segment, ctx: &mut TrainCtx) -> Result<()> {
        ctx.time("consolidation", |_| std::thread::sleep(std::time::Duration::from_millis(2)));
        Ok(())
    }
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        DESCRIBED[usize::from(self.revision)].fetch_add(frames.len(), std::sync::atomic::Ordering::SeqCst);
        let mut d =
            Descriptors::from_vec(frames.len(), self.dim, frames.iter().flat_map(|f| f.data.clone()).collect())?;
        d.normalize_rows();
        Ok(d)
    }
}

#[test]
fn a_declared_revision_evaluates_each_set_once_with_the_same_results() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.counted]\n[methods.counted.variants.rev]\nrevision = true\n");
    let out = dir.path().join("r");
    let opts = RunOptions { out_dir: Some(out.clone()), quiet: true, ..Default::default() };
    let ctx = runner::prepare(&p, registry().with::<Counted>(), opts).unwrap();
    runner::run(ctx).unwrap();
    let curves = std::fs::read_to_string(out.join("curves.csv")).unwrap();
    let rows = |v: &str| {
        curves
            .lines()
            .filter(|l| l.starts_with(&format!("counted,{v},")))
            .map(|l| l.split(',').skip(2).collect::<Vec<_>>().join(","))
            .collect::<Vec<_>>()
    };
    assert!(!rows("rev").is_empty());
    assert_eq!(rows("rev"), rows("default"), "same curves whether or not evaluations are reused");
    let (none, rev) = (
        DESCRIBED[0].load(std::sync::atomic::Ordering::SeqCst),
        DESCRIBED[1].load(std::sync::atomic::Ordering::SeqCst),
    );
    // Without a revision every evaluation describes again; with one, the test sets are
    // described once and a `seen` set once per trajectory streamed into it.
    assert!(rev > 0 && rev * 2 < none, "described {rev} frames with a revision, {none} without");

    // A learner's own phase inside end_segment is a part of the call's time, not added to it.
    let timings = std::fs::read_to_string(out.join("timings.csv")).unwrap();
    let phase = |seg: &str, name: &str| -> f64 {
        timings
            .lines()
            .filter(|l| l.starts_with("counted,default,3,"))
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|c| c[3] == seg && c[4] == name)
            .map(|c| c[5].parse().unwrap())
            .unwrap_or_else(|| panic!("no {name} timing for segment {seg}"))
    };
    for seg in ["0", "1", "2"] {
        let (inner, call) = (phase(seg, "consolidation"), phase(seg, "end_segment"));
        assert!(inner >= 0.002 && inner <= call, "segment {seg}: consolidation {inner} s, end_segment {call} s");
    }
}

/// The cells a run directory holds, `method/variant/seed`, as its resources.csv rows them.
fn resource_cells(dir: &Path) -> Vec<String> {
    let res = std::fs::read_to_string(dir.join("resources.csv")).unwrap();
    res.lines().skip(1).map(|l| l.split(',').take(3).collect::<Vec<_>>().join("/")).collect()
}

fn run_shard(protocol: &Path, out: &Path, shard: &str) {
    let opts = RunOptions {
        out_dir: Some(out.to_path_buf()),
        quiet: true,
        shard: Some(runner::Shard::parse(shard).unwrap()),
        ..Default::default()
    };
    let ctx = runner::prepare(protocol, registry(), opts).unwrap();
    runner::run(ctx).unwrap();
}

#[test]
fn shards_aggregate_to_the_unsharded_run() {
    use lifelong_bench::aggregate::aggregate;
    let dir = tempfile::tempdir().unwrap();
    // 3 methods × 2 seeds = 6 cells, 4 units of work over 4 shards: mean-sub's two cells
    // apart, and each seed-independent method's two cells (one run, one copy) together.
    let p = write_protocol(dir.path(), "[methods.mean-sub]\n[methods.raw]\n[methods.row-fft]\nharmonics = 4\n");
    let whole = dir.path().join("whole");
    run(&p, &whole, false, None).unwrap();
    let shards: Vec<PathBuf> = (1..=4).map(|i| dir.path().join(format!("shard{i}"))).collect();
    let mut held: Vec<Vec<String>> = Vec::new();
    for (i, s) in shards.iter().enumerate() {
        run_shard(&p, s, &format!("{}/4", i + 1));
        let text = std::fs::read_to_string(s.join("run.toml")).unwrap();
        assert!(text.contains(&format!("shard = \"{}/4\"", i + 1)), "{text}");
        let cells = resource_cells(s);
        // run.toml names the cells its shard holds, as resources.csv rows them.
        let named: Vec<String> = cells
            .iter()
            .map(|c| {
                let f: Vec<&str> = c.split('/').collect();
                format!("\"{} seed {}\"", f[0], f[2])
            })
            .collect();
        assert!(text.contains(&format!("shard_cells = [{}]", named.join(", "))), "{text}");
        held.push(cells);
    }
    held.sort();
    assert_eq!(
        held,
        [
            vec!["mean-sub/default/3"],
            vec!["mean-sub/default/4"],
            vec!["raw/default/3", "raw/default/4"],
            vec!["row-fft/default/3", "row-fft/default/4"],
        ]
    );

    let (a, b) = (dir.path().join("agg-whole"), dir.path().join("agg-shards"));
    aggregate(std::slice::from_ref(&whole), &a).unwrap();
    // Shards in another order than their numbers: the merge order comes from the protocol.
    let mut reversed = shards.clone();
    reversed.reverse();
    let summary = aggregate(&reversed, &b).unwrap();
    // One build computed every shard: one revision, the aggregate's, named by each source.
    let own = lifelong_bench::rundir::RunRecord::load(&whole).unwrap().revisions;
    assert_eq!(own.len(), 1);
    assert_eq!(summary.revisions, own);
    assert_eq!(lifelong_bench::rundir::RunRecord::load(&b).unwrap().revisions, own);
    for f in DETERMINISTIC {
        let whole_bytes = std::fs::read(whole.join(f)).unwrap();
        assert!(std::fs::read(a.join(f)).unwrap() == whole_bytes, "{f}: aggregate of the whole run changed it");
        assert!(std::fs::read(b.join(f)).unwrap() == whole_bytes, "{f}: shards do not merge to the whole run");
        let (sa, sb) = (std::fs::read(a.join("summary").join(f)), std::fs::read(b.join("summary").join(f)));
        assert_eq!(sa.ok(), sb.ok(), "summary/{f}");
    }

    // Mean and sample std over the two seeds, by hand: for n = 2, mean = (x + y)/2 and
    // std = |x − y|/√2.
    let rm = std::fs::read_to_string(whole.join("r_matrix.csv")).unwrap();
    let wr = |seed: &str| -> f64 {
        rm.lines()
            .find(|l| l.starts_with(&format!("raw,default,{seed},test,area1,area2,")))
            .and_then(|l| l.rsplit(',').next())
            .unwrap()
            .parse()
            .unwrap()
    };
    let (x, y) = (wr("3"), wr("4"));
    let summary = std::fs::read_to_string(a.join("summary/r_matrix.csv")).unwrap();
    let line = summary.lines().find(|l| l.starts_with("raw,default,test,area1,area2,wr,")).unwrap();
    let f: Vec<f64> = line.split(',').skip(6).map(|v| v.parse().unwrap()).collect();
    assert!((f[0] - (x + y) / 2.0).abs() < 1e-12, "{line}");
    assert!((f[1] - (x - y).abs() / 2f64.sqrt()).abs() < 1e-12, "{line}");
    assert_eq!(f[2], 2.0);

    // A cell in two runs, the same run twice, and a different protocol are refused.
    let e = aggregate(&[whole.clone(), shards[1].clone()], &dir.path().join("x")).unwrap_err().to_string();
    assert!(e.contains("also in") && e.contains("one run"), "{e}");
    let e = aggregate(&[shards[1].clone(), shards[1].clone()], &dir.path().join("x")).unwrap_err().to_string();
    assert!(e.contains("named twice"), "{e}");
    let other_dir = dir.path().join("other");
    std::fs::create_dir_all(&other_dir).unwrap();
    let text = std::fs::read_to_string(&p).unwrap().replace("epochs_per_segment = 2", "epochs_per_segment = 1");
    let p2 = other_dir.join("p.toml");
    std::fs::write(&p2, text).unwrap();
    let other = dir.path().join("other-run");
    run(&p2, &other, false, None).unwrap();
    let e = aggregate(&[whole.clone(), other], &dir.path().join("x")).unwrap_err().to_string();
    assert!(e.contains("protocol.epochs_per_segment: 2 vs 1"), "{e}");
    // Nothing half-written: the refused merges left no output directory.
    assert!(!dir.path().join("x").exists());
    // A shard with no cell is refused before anything is written.
    let opts = RunOptions {
        out_dir: Some(dir.path().join("empty")),
        quiet: true,
        shard: Some(runner::Shard::parse("7/7").unwrap()),
        ..Default::default()
    };
    let e = runner::run(runner::prepare(&p, registry(), opts).unwrap()).unwrap_err().to_string();
    assert!(e.contains("holds no cell") && e.contains("6 cell(s) are 4 unit(s)"), "{e}");
    assert!(!dir.path().join("empty").exists());
}

/// A sharded run recorded before `run.toml` listed its shard's cells held the round-robin
/// shard's (cell k of the protocol's order in shard k mod n + 1): resumed by this build it
/// finishes those cells, not the balanced shard's.
#[test]
fn a_shard_recorded_round_robin_resumes_with_its_own_cells() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.mean-sub]\n[methods.raw]\n[methods.row-fft]\nharmonics = 4\n");
    let out = dir.path().join("old");
    let opts = |resume: bool, halt: Option<usize>| RunOptions {
        out_dir: Some(out.clone()),
        quiet: true,
        resume,
        halt_after_segments: halt,
        shard: Some(runner::Shard::parse("1/4").unwrap()),
        ..Default::default()
    };
    assert!(runner::run(runner::prepare(&p, registry(), opts(false, Some(1))).unwrap()).is_err(), "halted");
    let toml_path = out.join("run.toml");
    let text = std::fs::read_to_string(&toml_path).unwrap();
    let line =
        text.lines().find(|l| l.starts_with("shard_cells = ")).expect("a sharded run lists its cells").to_string();
    std::fs::write(&toml_path, text.replace(&format!("{line}\n"), "")).unwrap();
    runner::run(runner::prepare(&p, registry(), opts(true, None)).unwrap()).unwrap();
    // Round-robin shard 1 of 4 holds cells 0 and 4: mean-sub seed 3, row-fft seed 3.
    assert_eq!(resource_cells(&out), ["mean-sub/default/3", "row-fft/default/3"]);
    let text = std::fs::read_to_string(&toml_path).unwrap();
    assert!(text.contains("shard_cells = [\"mean-sub seed 3\", \"row-fft seed 3\"]"), "{text}");
}

/// `bench validate`'s expected cost by the cost priors: a seed-independent method runs
/// one cell, a learned one a cell per seed; the whole is the sum of its cells, and so is
/// the sum of the shards (the toy protocol's units of work are raw (seed 3 and its copy),
/// finetune 3 and finetune 4: the two finetune cells open the two shards, raw joins the
/// first, as ties go to the lower index).
#[test]
fn expected_cost_counts_cells_as_the_runner_runs_them() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_protocol(dir.path(), "[methods.raw]\n[methods.finetune]\n");
    let ctx = runner::prepare(&p, registry(), RunOptions { quiet: true, ..Default::default() }).unwrap();
    let c = runner::expected_cost(&ctx, 2);
    let (raw, ft) = (&c.variants[0], &c.variants[1]);
    assert_eq!((raw.0.as_str(), raw.2, ft.0.as_str(), ft.2), ("raw", 1, "finetune", 2), "{c:?}");
    assert!(ft.1 > 10.0 * raw.1 && raw.1 > 0.0, "training costs more than describing: {c:?}");
    assert!((c.total - (raw.1 + 2.0 * ft.1)).abs() < 1e-9);
    assert_eq!(c.shards.len(), 2);
    assert!((c.shards[0] - (raw.1 + ft.1)).abs() < 1e-9 && (c.shards[1] - ft.1).abs() < 1e-9, "{c:?}");
    assert!((c.shards.iter().sum::<f64>() - c.total).abs() < 1e-9);
    // One shard is the whole; no shards, none listed.
    assert_eq!(runner::expected_cost(&ctx, 1).shards, vec![c.total]);
    assert!(runner::expected_cost(&ctx, 0).shards.is_empty());
}
