//! One cell of a run: one method variant with one seed, through the whole stream.
use super::stream::StreamSegment;
use super::views::{PcaRow, SimilarityView};
use super::{EvalCache, RunCtx};
use crate::data::{DomainInfo, Segment};
use crate::error::{Error, Result};
use crate::evaluation::{evaluate, EvalSplit, QueryOutcome};
use crate::learner::{Learner, TrainCtx};
use crate::method::BuildCtx;
use crate::protocol::MethodRun;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Identity of a cell.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CellId {
    /// Index of the method variant in the protocol.
    pub method_index: usize,
    pub label: String,
    pub variant: String,
    pub seed: u64,
}

impl CellId {
    /// Directory name of the cell's checkpoints.
    pub fn dir_name(&self) -> String {
        let clean = |s: &str| {
            s.chars()
                .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
                .collect::<String>()
        };
        format!("{}__{}__seed{}", clean(&self.label), clean(&self.variant), self.seed)
    }

    /// `label/variant seed N` (`label seed N` for the default variant): how `run.toml`'s
    /// `shard_cells` names the cell.
    pub fn name(&self) -> String {
        format!("{} seed {}", crate::protocol::variant_key(&self.label, &self.variant), self.seed)
    }
}

/// One evaluation: a point of the curves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    pub epoch: u64,
    /// Stream index of the segment trained last (−1: untrained model).
    pub segment: i64,
    /// Domain trained last (`none` for the untrained model).
    pub train_domain: String,
    pub eval_domain: String,
    pub split: EvalSplit,
    /// Queries with at least one positive (the recall denominator).
    pub queries: usize,
    /// recall@1..k.
    pub recall: Vec<f64>,
    pub wr: f64,
}

/// Loss and sample count of one training epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRow {
    pub epoch: u64,
    pub segment: i64,
    pub train_domain: String,
    pub loss: Option<f64>,
    pub samples: usize,
    /// The loss's terms (epoch means), when the learner reports them.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub terms: std::collections::BTreeMap<String, f64>,
}

/// One quantity of a learner's memory report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemoryRow {
    pub epoch: u64,
    pub segment: i64,
    /// `epoch` (after a training epoch) or `consolidated` (after `end_segment`).
    pub stage: String,
    pub quantity: String,
    pub group_kind: String,
    pub group: String,
    pub value: f64,
}

/// Wall time of one phase in one segment (segment −1: the untrained evaluation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingRow {
    pub segment: i64,
    pub phase: String,
    pub seconds: f64,
}

/// R[after][eval] for one split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RCell {
    pub split: EvalSplit,
    pub after_domain: usize,
    pub eval_domain: usize,
    pub wr: f64,
}

/// One cell of the trajectory-level R matrix (`trajectory_r.csv`): WR of a streamed
/// trajectory's query visits against its own references (`seen` split), evaluated at the
/// end of a segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryCell {
    /// The segment just ended (stream index) and its trajectory.
    pub after_segment: usize,
    pub after_trajectory: String,
    pub domain: String,
    pub trajectory: String,
    pub queries: usize,
    pub wr: f64,
}

/// One query of a test set, for the untrained model and after each domain (queries.csv).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QueryRow {
    pub epoch: u64,
    /// Domain trained last (`none`: the untrained model).
    pub after_domain: String,
    pub eval_domain: String,
    pub frame: u32,
    pub trajectory: String,
    pub x: f64,
    pub y: f64,
    pub outcome: QueryOutcome,
}

/// Everything a cell measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CellResults {
    pub curves: Vec<CurveRow>,
    pub train: Vec<TrainRow>,
    pub memory: Vec<MemoryRow>,
    pub timings: Vec<TimingRow>,
    pub r_cells: Vec<RCell>,
    pub parameters: usize,
    pub memory_store_bytes: u64,
    pub keeps_raw_frames: bool,
    pub descriptor_dim: usize,
    /// The report's qualitative views (absent from checkpoints written before them).
    #[serde(default)]
    pub queries: Vec<QueryRow>,
    /// The trajectory-level R matrix's cells (absent from checkpoints written before it).
    #[serde(default)]
    pub trajectory_cells: Vec<TrajectoryCell>,
    #[serde(default)]
    pub similarity: Vec<SimilarityView>,
    #[serde(default)]
    pub pca: Vec<PcaRow>,
    /// Peak RSS of the process(es) that ran the cell (`crate::resources`; absent from
    /// checkpoints written before it).
    #[serde(default)]
    pub peak_rss_bytes: Option<u64>,
    /// The most cells this process (or, resumed, any process that ran a segment of it) ran
    /// at once while the cell ran, itself included: 1 is alone, so its timings are its
    /// own. Absent from checkpoints written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub concurrent_cells: Option<usize>,
    /// A seed-independent method's cell not run but copied from this seed's (its
    /// timings left out: they are the source's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub copied_from_seed: Option<u64>,
}

/// Where a cell is in the stream, with what it measured so far (checkpointed).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CellProgress {
    pub segments_done: usize,
    pub global_epoch: u64,
    /// Names of the train trajectories streamed so far, per protocol domain.
    pub streamed: Vec<Vec<String>>,
    pub results: CellResults,
}

/// Why a cell stopped early.
#[derive(Debug)]
pub enum CellStop {
    /// The test hook `--halt-after-segments` stopped it after a checkpoint.
    Halted,
    Failed(Error),
}

impl From<Error> for CellStop {
    fn from(e: Error) -> Self {
        CellStop::Failed(e)
    }
}

struct SegmentClock {
    phases: Vec<(String, Duration)>,
}

impl SegmentClock {
    fn add(&mut self, phase: &str, d: Duration) {
        match self.phases.iter_mut().find(|(p, _)| p == phase) {
            Some((_, t)) => *t += d,
            None => self.phases.push((phase.to_string(), d)),
        }
    }

    fn flush(&mut self, segment: i64, out: &mut Vec<TimingRow>) {
        for (phase, d) in self.phases.drain(..) {
            out.push(TimingRow { segment, phase, seconds: d.as_secs_f64() });
        }
    }
}

/// Builds the learner of a cell.
pub fn build_learner(ctx: &RunCtx, method: &MethodRun, seed: u64) -> Result<Box<dyn Learner>> {
    let spec = ctx.registry.require(&method.kind)?;
    spec.build(&method.params, &BuildCtx { seed, shape: ctx.dataset.frame_shape() })
}

/// Evaluates every domain of the protocol on both splits.
#[allow(clippy::too_many_arguments)]
/// Outcomes of a cell's evaluations, for learners with a [`Learner::revision`]: keyed by
/// (revision, domain, split, trajectories streamed of the domain — the `seen` set only
/// grows), holding (scored queries, recall@k, WR).
type Reuse = HashMap<
    (u64, usize, EvalSplit, usize),
    (usize, Vec<f64>, f64, Vec<QueryOutcome>, Vec<crate::evaluation::TrajectoryOutcome>),
>;

#[allow(clippy::too_many_arguments)]
fn evaluate_all(
    ctx: &RunCtx,
    cache: &EvalCache,
    learner: &dyn Learner,
    progress: &mut CellProgress,
    segment: i64,
    train_domain: &str,
    r_row: Option<usize>,
    segment_end: Option<&str>,
    clock: &mut SegmentClock,
    reuse: &mut Reuse,
) -> Result<()> {
    let p = &ctx.protocol;
    let revision = learner.revision();
    for (j, domain) in p.domains.iter().enumerate() {
        for split in [EvalSplit::Seen, EvalSplit::Test] {
            let key =
                revision.map(|r| (r, j, split, if split == EvalSplit::Seen { progress.streamed[j].len() } else { 0 }));
            // A learner that describes as it did at the set's last evaluation: same outcome.
            let known = key.and_then(|k| reuse.get(&k)).cloned();
            let (queries, recall, wr, per_query, per_trajectory) = match known {
                Some(outcome) => outcome,
                None => {
                    let set = match split {
                        EvalSplit::Test => cache.test(j),
                        EvalSplit::Seen => {
                            if progress.streamed[j].is_empty() {
                                continue;
                            }
                            cache.seen(ctx.dataset.as_ref(), domain, &progress.streamed[j], p.positive_radius_m)
                        }
                    };
                    if set.scored_queries() == 0 {
                        continue;
                    }
                    let out = evaluate(learner, ctx.dataset.as_ref(), &set, p.recall_k)?;
                    clock.add("inference", out.inference);
                    clock.add("evaluation", out.retrieval);
                    let (Some(recall), Some(wr)) = (out.recall, out.wr) else { continue };
                    let outcome = (out.scored_queries, recall, wr, out.per_query, out.per_trajectory);
                    if let Some(k) = key {
                        reuse.insert(k, outcome.clone());
                    }
                    outcome
                }
            };
            // Per-query rows of the test sets, untrained and after each domain.
            if split == EvalSplit::Test && (segment == -1 || r_row.is_some()) {
                let set = cache.test(j);
                for (&f, o) in set.queries.iter().zip(&per_query) {
                    let m = ctx.dataset.meta(f);
                    progress.results.queries.push(QueryRow {
                        epoch: progress.global_epoch,
                        after_domain: train_domain.to_string(),
                        eval_domain: domain.clone(),
                        frame: f.0,
                        trajectory: m.trajectory.clone(),
                        x: m.position[0],
                        y: m.position[1],
                        outcome: *o,
                    });
                }
            }
            // The trajectory-level R matrix: at segment ends, the seen trajectories.
            if let (EvalSplit::Seen, Some(after)) = (split, segment_end) {
                for t in per_trajectory {
                    progress.results.trajectory_cells.push(TrajectoryCell {
                        after_segment: segment as usize,
                        after_trajectory: after.to_string(),
                        domain: domain.clone(),
                        trajectory: t.trajectory,
                        queries: t.queries,
                        wr: t.wr,
                    });
                }
            }
            progress.results.curves.push(CurveRow {
                epoch: progress.global_epoch,
                segment,
                train_domain: train_domain.to_string(),
                eval_domain: domain.clone(),
                split,
                queries,
                recall,
                wr,
            });
            if let Some(i) = r_row {
                progress.results.r_cells.push(RCell { split, after_domain: i, eval_domain: j, wr });
            }
        }
    }
    Ok(())
}

fn memory_rows(learner: &dyn Learner, progress: &mut CellProgress, segment: i64, stage: &str) -> Result<()> {
    let Some(m) = learner.memory() else { return Ok(()) };
    m.check().map_err(|e| Error::learner(learner.name(), "memory", e))?;
    let epoch = progress.global_epoch;
    let row = |quantity: &str, group_kind: &str, group: &str, value: f64| MemoryRow {
        epoch,
        segment,
        stage: stage.to_string(),
        quantity: quantity.to_string(),
        group_kind: group_kind.to_string(),
        group: group.to_string(),
        value,
    };
    let rows = &mut progress.results.memory;
    rows.push(row("store_bytes", "", "", m.store_bytes as f64));
    rows.push(row("static_traces", "", "", m.static_traces as f64));
    rows.push(row("clusters", "", "", m.clusters as f64));
    rows.push(row("dynamic_traces", "", "", m.dynamic_traces as f64));
    rows.push(row("replays", "", "", m.replays as f64));
    for s in &m.shares {
        rows.push(row("share", &s.kind, &s.group, s.share));
        if let Some(r) = s.reward_ratio {
            rows.push(row("reward_ratio", &s.kind, &s.group, r));
        }
    }
    for q in &m.quantities {
        rows.push(row(&q.quantity, &q.group_kind, &q.group, q.value));
    }
    progress.results.memory_store_bytes = m.store_bytes;
    Ok(())
}

/// Runs a cell from `progress` (fresh or restored) to the end of the stream.
pub fn run_cell(
    ctx: &RunCtx,
    cache: &EvalCache,
    id: &CellId,
    learner: &mut dyn Learner,
    mut progress: CellProgress,
    on_epoch: &(dyn Fn() + Sync),
    checkpoint: &mut dyn FnMut(&CellProgress, &dyn Learner) -> Result<()>,
) -> Result<CellResults, CellStop> {
    let p = &ctx.protocol;
    let stream: &[StreamSegment] = &ctx.stream;
    let mut clock = SegmentClock { phases: Vec::new() };
    let mut reuse = Reuse::new();
    if progress.streamed.len() != p.domains.len() {
        progress.streamed = vec![Vec::new(); p.domains.len()];
    }
    if progress.segments_done == 0 && progress.results.curves.is_empty() {
        // The untrained model (epoch 0): the FWT baseline b_j.
        evaluate_all(ctx, cache, learner, &mut progress, -1, "none", None, None, &mut clock, &mut reuse)?;
        let t = Instant::now();
        let views = super::views::record(ctx, cache.tests(), learner, progress.global_epoch, "none")?;
        progress.results.similarity.extend(views.similarity);
        progress.results.pca.extend(views.pca);
        clock.add("views", t.elapsed());
        clock.flush(-1, &mut progress.results.timings);
    }
    let domains = ctx.dataset.domains();
    for seg in &stream[progress.segments_done..] {
        let first_of_domain = seg.index == 0 || stream[seg.index - 1].domain_index != seg.domain_index;
        if first_of_domain {
            let mut info: DomainInfo = domains.iter().find(|d| d.name == seg.domain).cloned().unwrap_or(DomainInfo {
                name: seg.domain.clone(),
                modality: String::new(),
                stream_index: 0,
            });
            info.stream_index = seg.domain_index;
            learner.begin_domain(&info)?;
        }
        let t = Instant::now();
        let frames = ctx.dataset.load_frames(&seg.frames)?;
        clock.add("loading", t.elapsed());
        let segment = Segment {
            index: seg.index,
            index_in_trajectory: seg.index_in_trajectory,
            domain: seg.domain.clone(),
            trajectory: seg.trajectory.clone(),
            frames,
            positive_radius_m: p.positive_radius_m,
            negative_radius_m: p.negative_radius_m,
        };
        if !progress.streamed[seg.domain_index].contains(&seg.trajectory) {
            progress.streamed[seg.domain_index].push(seg.trajectory.clone());
        }
        let sidx = seg.index as i64;
        for e in 1..=p.epochs_per_segment {
            let mut tctx = TrainCtx::new(
                id.seed,
                seg.index,
                progress.global_epoch + 1,
                e,
                p.positive_radius_m,
                p.negative_radius_m,
            );
            let t = Instant::now();
            let stats = learner.train_epoch(&segment, &mut tctx)?;
            clock.add("training", t.elapsed());
            for (phase, d) in tctx.phases() {
                clock.add(phase, *d);
            }
            progress.global_epoch += 1;
            if let Some(l) = stats.loss {
                if !l.is_finite() {
                    return Err(CellStop::Failed(Error::learner(
                        learner.name(),
                        "train_epoch",
                        format!("training loss is {l} at epoch {} (segment {}, domain `{}`): lower the learning rate or check the inputs", progress.global_epoch, seg.index, seg.domain),
                    )));
                }
            }
            progress.results.train.push(TrainRow {
                epoch: progress.global_epoch,
                segment: sidx,
                train_domain: seg.domain.clone(),
                loss: stats.loss,
                samples: stats.samples,
                terms: stats.terms,
            });
            memory_rows(learner, &mut progress, sidx, "epoch")?;
            if e < p.epochs_per_segment && progress.global_epoch.is_multiple_of(p.eval_every as u64) {
                evaluate_all(
                    ctx,
                    cache,
                    learner,
                    &mut progress,
                    sidx,
                    &seg.domain,
                    None,
                    None,
                    &mut clock,
                    &mut reuse,
                )?;
            }
            on_epoch();
        }
        let mut tctx =
            TrainCtx::new(id.seed, seg.index, progress.global_epoch, 0, p.positive_radius_m, p.negative_radius_m);
        let t = Instant::now();
        learner.end_segment(&segment, &mut tctx)?;
        // The call's wall time; the learner's own phases (rewards, consolidation, …) are
        // parts of it, as optimization and replay are parts of `training`.
        clock.add("end_segment", t.elapsed());
        for (phase, d) in tctx.phases() {
            clock.add(phase, *d);
        }
        memory_rows(learner, &mut progress, sidx, "consolidated")?;
        if seg.last_of_domain || progress.global_epoch.is_multiple_of(p.eval_every as u64) {
            let r_row = seg.last_of_domain.then_some(seg.domain_index);
            evaluate_all(
                ctx,
                cache,
                learner,
                &mut progress,
                sidx,
                &seg.domain,
                r_row,
                Some(&seg.trajectory),
                &mut clock,
                &mut reuse,
            )?;
            let t = Instant::now();
            let cells = &progress.results.trajectory_cells;
            let real_wr = |traj: &str| {
                cells.iter().find(|c| c.after_segment as i64 == sidx && c.trajectory == traj).map(|c| c.wr)
            };
            let measured = super::fidelity::measure(ctx, learner, &progress.streamed, real_wr)?;
            if !measured.is_empty() {
                clock.add("fidelity", t.elapsed());
            }
            let epoch = progress.global_epoch;
            progress.results.memory.extend(measured.into_iter().map(|(quantity, group_kind, group, value)| {
                MemoryRow { epoch, segment: sidx, stage: "consolidated".into(), quantity, group_kind, group, value }
            }));
            if seg.last_of_domain {
                let t = Instant::now();
                let views = super::views::record(ctx, cache.tests(), learner, progress.global_epoch, &seg.domain)?;
                progress.results.similarity.extend(views.similarity);
                progress.results.pca.extend(views.pca);
                clock.add("views", t.elapsed());
            }
        }
        clock.flush(sidx, &mut progress.results.timings);
        progress.segments_done += 1;
        record_learner_facts(learner, &mut progress.results);
        checkpoint(&progress, learner)?;
        if ctx.options.halt_after_segments == Some(progress.segments_done) && progress.segments_done < stream.len() {
            return Err(CellStop::Halted);
        }
    }
    record_learner_facts(learner, &mut progress.results);
    Ok(progress.results)
}

/// What the resources table reports about a learner (read after every segment).
fn record_learner_facts(learner: &dyn Learner, results: &mut CellResults) {
    results.parameters = learner.parameter_count();
    results.keeps_raw_frames = learner.keeps_raw_frames();
    results.descriptor_dim = learner.descriptor_dim();
}
