//! What `bench run` says about its progress: the share of the expected work done, the
//! time left, and the cells in progress.
//!
//! An epoch count is no measure of work (a training-free method's epoch is instantaneous,
//! a BioSLAM epoch takes seconds), so every epoch of every cell carries an expected cost
//! in seconds: its training (the method's [`CostPrior`] relative to `finetune`, times the
//! frames the epoch passes over: the segment's, or every segment streamed so far for a
//! cumulative schedule, times [`TRAIN_SECONDS_PER_FRAME`]) and the evaluations that follow
//! it (the frames of every evaluation set times [`DESCRIBE_SECONDS_PER_FRAME`] times the
//! method's describing cost), both scaled by the frame's size. As cells run, the [`Estimator`] corrects the priors by what they measure: a
//! method with measured epochs has its own ratio of measured to expected seconds, the
//! others the ratio over all measured epochs. The time left is the remaining expected
//! work list-scheduled on `--jobs` lanes (the running cells first, then the queue in
//! order). Times come from the caller (seconds since the start), so the estimator is
//! tested on a fake clock.
pub use crate::method::CostPrior;
use std::collections::BTreeMap;

/// Seconds of a `finetune` training epoch per frame of 3 × 64 × 64 values on one core,
/// with a run on the other core beside it (how the example reports ran): `finetune`,
/// `joint` and `si` of the three example reports' seed 0 (their `timings.csv` training
/// phase over `train.csv`'s samples) took 3.4–3.6 ms per frame on Campus, 4.4–4.7 on City
/// and 3.7–5.6 on Nordland; ≈ 0.0045 s. (0.003 s, the development protocol's cells
/// alone on the machine, made the expected totals of City and Nordland ≈ 1.5× low.)
pub const TRAIN_SECONDS_PER_FRAME: f64 = 0.0045;
/// Seconds for `finetune`'s network to describe a frame of 3 × 64 × 64 values and rank it,
/// per evaluation. 0.003 s (the development protocol's cells alone on the machine: 77 s of
/// inference over 10 evaluations) expected 1.5–2× the inference the example reports'
/// `finetune` cells measured (City 4.5 min of seed 0, Campus 5.2, Nordland 1.1); ≈ 0.002 s.
pub const DESCRIBE_SECONDS_PER_FRAME: f64 = 0.002;
/// Values per frame the constants above are given for.
pub const REFERENCE_FRAME_VALUES: f64 = (3 * 64 * 64) as f64;

/// What a cell's schedule holds, for its [`CellPlan`].
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Training frames of each segment, in stream order.
    pub frames: Vec<usize>,
    pub epochs_per_segment: usize,
    /// An evaluation every this many epochs (and after every segment, and before any).
    pub eval_every: usize,
    /// Frames described by one evaluation (every domain's evaluation sets).
    pub eval_frames: usize,
    /// Values per frame.
    pub frame_values: usize,
}

/// The expected seconds of each epoch of one cell, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct CellPlan {
    /// `label` or `label/variant`: cells of one key share their measured correction.
    pub key: String,
    /// Shown for a running cell: `label/variant seed s`.
    pub name: String,
    /// (segment index, expected seconds) per epoch, each holding the evaluations that
    /// follow it (the first also the one before any training).
    pub epochs: Vec<(usize, f64)>,
    /// Its measured pace corrects the methods not measured yet: a learned method's
    /// cost scales with the frames; a training-free method's is its evaluations, which the
    /// prior knows far less well.
    pub paces_others: bool,
}

impl CellPlan {
    pub fn new(key: &str, name: &str, prior: CostPrior, s: &Schedule) -> Self {
        let scale = s.frame_values as f64 / REFERENCE_FRAME_VALUES;
        let train = TRAIN_SECONDS_PER_FRAME * scale * prior.per_epoch;
        let eval = DESCRIBE_SECONDS_PER_FRAME * scale * prior.per_frame_described * s.eval_frames as f64;
        let every = s.eval_every.max(1);
        let mut so_far = 0usize;
        let mut epochs = Vec::new();
        let mut global = 0usize;
        for (seg, &n) in s.frames.iter().enumerate() {
            so_far += n;
            let passed = if prior.cumulative { so_far } else { n };
            for e in 1..=s.epochs_per_segment {
                global += 1;
                let evals = usize::from(e < s.epochs_per_segment && global.is_multiple_of(every))
                    + usize::from(e == s.epochs_per_segment)
                    + usize::from(global == 1);
                epochs.push((seg, train * passed as f64 + eval * evals as f64));
            }
        }
        CellPlan { key: key.to_string(), name: name.to_string(), epochs, paces_others: prior.per_epoch >= 0.5 }
    }

    /// Expected seconds of the whole cell.
    pub fn total(&self) -> f64 {
        self.epochs.iter().map(|e| e.1).sum()
    }
}

#[derive(Debug, Clone, Default)]
struct CellState {
    /// Epochs done (restored from a checkpoint or run here).
    done: usize,
    /// Time of the cell's last event while it runs.
    last: Option<f64>,
    finished: bool,
}

/// The work done and left over a run's cells (see the module documentation).
#[derive(Debug, Clone)]
pub struct Estimator {
    plans: Vec<CellPlan>,
    state: Vec<CellState>,
    /// Per key: (measured seconds, expected seconds of the same epochs, paces others).
    measured: BTreeMap<String, (f64, f64, bool)>,
    jobs: usize,
}

impl Estimator {
    pub fn new(plans: Vec<CellPlan>, jobs: usize) -> Self {
        let state = vec![CellState::default(); plans.len()];
        Estimator { plans, state, measured: BTreeMap::new(), jobs: jobs.max(1) }
    }

    /// Cell `cell` starts at `now`, `restored` epochs already done by an earlier process.
    pub fn start(&mut self, cell: usize, restored: usize, now: f64) {
        let s = &mut self.state[cell];
        s.done = restored.min(self.plans[cell].epochs.len());
        s.last = Some(now);
    }

    /// Cell `cell` finished an epoch at `now`.
    pub fn epoch(&mut self, cell: usize, now: f64) {
        let plan = &self.plans[cell];
        let s = &mut self.state[cell];
        let Some(&(_, expected)) = plan.epochs.get(s.done) else { return };
        if let Some(last) = s.last {
            let m = self.measured.entry(plan.key.clone()).or_insert((0.0, 0.0, plan.paces_others));
            m.0 += (now - last).max(0.0);
            m.1 += expected;
        }
        s.done += 1;
        s.last = Some(now);
    }

    /// Cell `cell` is done (run, restored from its finished checkpoint, or copied).
    pub fn finish(&mut self, cell: usize) {
        let s = &mut self.state[cell];
        s.done = self.plans[cell].epochs.len();
        s.last = None;
        s.finished = true;
    }

    /// Measured over expected seconds for `key`: its own ratio once it has measured
    /// epochs, else the ratio over every measured epoch of the methods that pace others
    /// ([`CellPlan::paces_others`]), else 1.
    pub fn correction(&self, key: &str) -> f64 {
        let ratio = |m: f64, e: f64| if e > 0.0 && m > 0.0 { Some(m / e) } else { None };
        if let Some(r) = self.measured.get(key).and_then(|m| ratio(m.0, m.1)) {
            return r;
        }
        let all = self.measured.values().filter(|m| m.2).fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
        ratio(all.0, all.1).unwrap_or(1.0)
    }

    /// Expected seconds of cell `cell` still to run.
    pub fn remaining(&self, cell: usize) -> f64 {
        let plan = &self.plans[cell];
        let left: f64 = plan.epochs[self.state[cell].done.min(plan.epochs.len())..].iter().map(|e| e.1).sum();
        left * self.correction(&plan.key)
    }

    /// Expected core-seconds of the whole run (done and left), corrected.
    pub fn total(&self) -> f64 {
        (0..self.plans.len()).map(|i| self.plans[i].total() * self.correction(&self.plans[i].key)).sum()
    }

    /// Share of the expected work done, in [0, 1].
    pub fn fraction_done(&self) -> f64 {
        let total = self.total();
        if total <= 0.0 {
            return if self.state.iter().all(|s| s.finished) { 1.0 } else { 0.0 };
        }
        let left: f64 = (0..self.plans.len()).map(|i| self.remaining(i)).sum();
        (1.0 - left / total).clamp(0.0, 1.0)
    }

    /// Wall seconds left: the running cells' remaining work on their lanes, then each
    /// queued cell (in order) on the lane that frees first.
    pub fn wall_left(&self) -> f64 {
        let mut lanes: Vec<f64> = Vec::new();
        for (i, s) in self.state.iter().enumerate() {
            if s.last.is_some() && !s.finished {
                lanes.push(self.remaining(i));
            }
        }
        lanes.resize(lanes.len().max(self.jobs), 0.0);
        for (i, s) in self.state.iter().enumerate() {
            if s.last.is_none() && !s.finished {
                let lane = (0..lanes.len()).min_by(|&a, &b| lanes[a].total_cmp(&lanes[b])).unwrap_or(0);
                lanes[lane] += self.remaining(i);
            }
        }
        lanes.into_iter().fold(0.0, f64::max)
    }

    /// The cells in progress: (name, segment index of the next epoch, segments).
    pub fn running(&self) -> Vec<(String, usize, usize)> {
        self.state
            .iter()
            .enumerate()
            .filter(|(_, s)| s.last.is_some() && !s.finished)
            .map(|(i, s)| {
                let plan = &self.plans[i];
                let segments = plan.epochs.last().map_or(0, |e| e.0 + 1);
                let seg = plan.epochs.get(s.done).map_or(segments.saturating_sub(1), |e| e.0);
                (plan.name.clone(), seg, segments)
            })
            .collect()
    }

    /// (cells finished, cells).
    pub fn cells_done(&self) -> (usize, usize) {
        (self.state.iter().filter(|s| s.finished).count(), self.state.len())
    }

    /// One line: cells done, share of the work, time left.
    pub fn summary(&self) -> String {
        let (d, n) = self.cells_done();
        format!(
            "{d}/{n} cells done, {:.0} % of the expected work, about {} left",
            100.0 * self.fraction_done(),
            duration(self.wall_left())
        )
    }

    /// The cells in progress, one per line (`  name: segment k/n`).
    pub fn running_lines(&self) -> String {
        self.running()
            .iter()
            .map(|(name, seg, n)| format!("  {name}: segment {}/{n}", seg + 1))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// `2h 05m`, `12m 30s`, `45s`.
pub fn duration(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s}s"),
        60..=3599 => format!("{}m {:02}s", s / 60, s % 60),
        _ => format!("{}h {:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// How often a run whose stderr is not a terminal writes a progress line between cells.
pub const LOG_EVERY_SECONDS: f64 = 600.0;

enum Mode {
    Quiet,
    /// stderr is a terminal: a bar with the running cells under it.
    Bar(indicatif::ProgressBar),
    /// stderr is a file or a pipe (nohup, a batch scheduler's log): a line when a cell
    /// finishes and every [`LOG_EVERY_SECONDS`].
    Log {
        last: Mutex<f64>,
    },
}

/// The display of a run's progress over an [`Estimator`] (thread-safe: cells call it from
/// their lanes).
pub struct Progress {
    est: Mutex<Estimator>,
    start: std::time::Instant,
    mode: Mode,
}

use std::sync::Mutex;

impl Progress {
    /// A display for `est`: nothing when `quiet`, a bar on a terminal, lines otherwise.
    pub fn new(est: Estimator, quiet: bool) -> Self {
        use std::io::IsTerminal;
        let mode = if quiet {
            Mode::Quiet
        } else if std::io::stderr().is_terminal() {
            let bar = indicatif::ProgressBar::new(1000);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {prefix}\n{msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            Mode::Bar(bar)
        } else {
            Mode::Log { last: Mutex::new(0.0) }
        };
        Progress { est: Mutex::new(est), start: std::time::Instant::now(), mode }
    }

    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn est(&self) -> std::sync::MutexGuard<'_, Estimator> {
        self.est.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Prints `line` above the bar (or as a line), unless quiet.
    pub fn say(&self, line: &str) {
        match &self.mode {
            Mode::Quiet => {}
            Mode::Bar(bar) => bar.println(line),
            Mode::Log { .. } => eprintln!("{line}"),
        }
    }

    /// The expected total of the run before it starts: core-minutes and wall time.
    pub fn announce(&self, cells: usize, jobs: usize) {
        let (total, wall) = {
            let e = self.est();
            (e.total(), e.wall_left())
        };
        self.say(&format!(
            "{cells} cells to run, expected ≈ {:.0} core-minutes, ≈ {} at --jobs {jobs} (a prior per method and frame, corrected as cells run; a resumed run skips what its checkpoints hold)",
            total / 60.0,
            duration(wall)
        ));
    }

    pub fn start(&self, cell: usize, restored: usize) {
        let now = self.now();
        self.est().start(cell, restored, now);
        self.refresh(false);
    }

    pub fn epoch(&self, cell: usize) {
        let now = self.now();
        self.est().epoch(cell, now);
        self.refresh(false);
    }

    pub fn finish(&self, cell: usize) {
        self.est().finish(cell);
        self.refresh(true);
    }

    fn refresh(&self, cell_finished: bool) {
        match &self.mode {
            Mode::Quiet => {}
            Mode::Bar(bar) => {
                let e = self.est();
                bar.set_position((e.fraction_done() * 1000.0).round() as u64);
                bar.set_prefix(e.summary());
                bar.set_message(e.running_lines());
            }
            Mode::Log { last } => {
                let now = self.now();
                let mut last = last.lock().unwrap_or_else(|e| e.into_inner());
                if cell_finished || now - *last >= LOG_EVERY_SECONDS {
                    *last = now;
                    let e = self.est();
                    let running: Vec<String> =
                        e.running().iter().map(|(n, k, m)| format!("{n} (segment {}/{m})", k + 1)).collect();
                    let running =
                        if running.is_empty() { String::new() } else { format!("; running: {}", running.join(", ")) };
                    eprintln!("[{}] {}{running}", duration(now), e.summary());
                }
            }
        }
    }

    /// Removes the bar.
    pub fn clear(&self) {
        if let Mode::Bar(bar) = &self.mode {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two segments of 10 and 20 frames, 2 epochs each, no evaluation cost (training
    /// only: a unit is one frame-epoch of finetune), reference-sized frames.
    fn plan(key: &str, per_epoch: f64, cumulative: bool) -> CellPlan {
        let schedule = Schedule {
            frames: vec![10, 20],
            epochs_per_segment: 2,
            eval_every: 1,
            eval_frames: 0,
            frame_values: 3 * 64 * 64,
        };
        CellPlan::new(key, key, CostPrior { per_epoch, per_frame_described: 1.0, cumulative }, &schedule)
    }

    #[test]
    fn plans_weigh_epochs_by_frames_and_prior() {
        let p = plan("a", 2.0, false);
        let e: Vec<f64> = p.epochs.iter().map(|e| e.1).collect();
        let s = TRAIN_SECONDS_PER_FRAME * 2.0;
        for (got, want) in e.iter().zip([10.0 * s, 10.0 * s, 20.0 * s, 20.0 * s]) {
            assert!((got - want).abs() < 1e-12, "{e:?}");
        }
        // Cumulative: the second segment's epochs pass over 10 + 20 frames.
        let c = plan("j", 1.0, true);
        assert!((c.epochs[2].1 - 30.0 * TRAIN_SECONDS_PER_FRAME).abs() < 1e-12);
        assert_eq!(c.epochs.iter().map(|e| e.0).collect::<Vec<_>>(), [0, 0, 1, 1]);
        // Evaluations of 100 frames: before training, every 3rd epoch inside a segment and
        // after each segment. 2 segments × 4 epochs: global epochs 1..8; evaluations after
        // epoch 3 (inside), 4 (end), 6 (inside), 8 (end), and one before epoch 1. A frame of
        // a quarter of the values costs a quarter.
        let schedule = Schedule {
            frames: vec![10, 10],
            epochs_per_segment: 4,
            eval_every: 3,
            eval_frames: 100,
            frame_values: 3 * 32 * 32,
        };
        let q = CellPlan::new("q", "q", CostPrior::training_free(2.0), &schedule);
        let ev = DESCRIBE_SECONDS_PER_FRAME * 100.0 * 2.0 / 4.0;
        let got: Vec<f64> = q.epochs.iter().map(|e| e.1 / ev).collect();
        let want = [1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0];
        assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-9), "{got:?}");
        assert!(!q.paces_others);
    }

    #[test]
    fn the_estimate_follows_a_fake_clock() {
        // Cell 0 ("slow", prior 1) and cell 1 (same key), cell 2 ("fast", prior 1 too:
        // the prior is wrong, it is ten times cheaper), one lane.
        let plans = vec![plan("slow", 1.0, false), plan("slow", 1.0, false), plan("fast", 1.0, false)];
        let unit = TRAIN_SECONDS_PER_FRAME; // seconds of one frame-epoch by the prior
        let total_prior = 3.0 * 60.0 * unit; // 3 cells × (2·10 + 2·20) frame-epochs
        let mut est = Estimator::new(plans, 1);
        assert!((est.total() - total_prior).abs() < 1e-9);
        assert!((est.wall_left() - total_prior).abs() < 1e-9);
        assert_eq!(est.fraction_done(), 0.0);

        // Cell 0's first epoch (expected 10 units) takes twice as long: 20 units.
        est.start(0, 0, 0.0);
        est.epoch(0, 20.0 * unit);
        assert!((est.correction("slow") - 2.0).abs() < 1e-9);
        assert!((est.correction("fast") - 2.0).abs() < 1e-9, "unmeasured keys take the overall ratio");
        assert!((est.total() - 2.0 * total_prior).abs() < 1e-9);
        // Done: 2 × 10 units of 2 × 180 units.
        assert!((est.fraction_done() - 20.0 / 360.0).abs() < 1e-9);
        assert!((est.wall_left() - 340.0 * unit).abs() < 1e-9);
        assert_eq!(est.running(), vec![("slow".to_string(), 0, 2)]);
        assert_eq!(est.running_lines(), "  slow: segment 1/2");

        // The rest of cell 0 at the same pace; then cell 1 resumed after two epochs.
        est.epoch(0, 40.0 * unit);
        est.epoch(0, 80.0 * unit);
        assert_eq!(est.running(), vec![("slow".to_string(), 1, 2)]);
        est.epoch(0, 120.0 * unit);
        est.finish(0);
        est.start(1, 2, 120.0 * unit);
        assert_eq!(est.cells_done(), (1, 3));
        // Left: cell 1's second segment (2 × 20 × 2) and cell 2 (60 × 2) = 200 units.
        assert!((est.wall_left() - 200.0 * unit).abs() < 1e-9);

        // Cell 2 measures its own pace: a tenth of its prior.
        est.finish(1);
        est.start(2, 0, 200.0 * unit);
        est.epoch(2, 201.0 * unit);
        assert!((est.correction("fast") - 0.1).abs() < 1e-9);
        assert!((est.correction("slow") - 2.0).abs() < 1e-9);
        assert!((est.wall_left() - 5.0 * unit).abs() < 1e-9, "{}", est.wall_left());
        est.finish(2);
        assert_eq!(est.fraction_done(), 1.0);
        assert_eq!(est.wall_left(), 0.0);
        assert!(est.summary().starts_with("3/3 cells done, 100 % of the expected work"), "{}", est.summary());
    }

    #[test]
    fn a_training_free_pace_corrects_only_itself() {
        let plans = vec![plan("raw", 0.005, false), plan("finetune", 1.0, false)];
        let unit = TRAIN_SECONDS_PER_FRAME;
        let mut est = Estimator::new(plans, 1);
        // raw's first epoch (expected 0.05 units) takes 10 units: evaluations, not frames.
        est.start(0, 0, 0.0);
        est.epoch(0, 10.0 * unit);
        assert!((est.correction("raw") - 200.0).abs() < 1e-6);
        assert_eq!(est.correction("finetune"), 1.0, "finetune keeps its prior");
    }

    #[test]
    fn queued_cells_fill_the_lane_that_frees_first() {
        // Two lanes; cells of 60 units each by the prior; cell 0 half done.
        let plans: Vec<CellPlan> = (0..3).map(|_| plan("m", 1.0, false)).collect();
        let unit = TRAIN_SECONDS_PER_FRAME;
        let mut est = Estimator::new(plans, 2);
        est.start(0, 2, 0.0); // restored: 2 epochs (20 units) done, 40 left
        est.start(1, 0, 0.0);
        // Lanes 40 and 60; cell 2 (60) goes after cell 0: 100.
        assert!((est.wall_left() - 100.0 * unit).abs() < 1e-9, "{}", est.wall_left());
    }

    #[test]
    fn durations_read_naturally() {
        assert_eq!(duration(45.2), "45s");
        assert_eq!(duration(750.0), "12m 30s");
        assert_eq!(duration(7500.0), "2h 05m");
        assert_eq!(duration(-3.0), "0s");
    }
}
