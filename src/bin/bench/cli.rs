//! The command line of `bench`: every subcommand with its arguments and their help, as
//! clap parses them. What each does is in `commands.rs`.
use clap::{Parser, Subcommand};
use lifelong_bench::runner;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "bench", version, about = "Benchmark harness for lifelong place recognition")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Train and evaluate every method of a protocol; write reports/<run-id>/.
    Run {
        /// Protocol file (TOML).
        protocol: PathBuf,
        /// Run directory (default: <output_dir>/<name>-<UTC time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Continue an interrupted run (in --out, or the newest unfinished run of the protocol).
        #[arg(long)]
        resume: bool,
        /// Only these methods (label or label/variant), comma-separated.
        #[arg(long, value_delimiter = ',')]
        methods: Option<Vec<String>>,
        /// Only these seeds, comma-separated.
        #[arg(long, value_delimiter = ',')]
        seeds: Option<Vec<u64>>,
        /// Cells (method variant × seed) run at the same time.
        #[arg(long)]
        jobs: Option<usize>,
        /// Memory this run may use, in GiB (e.g. a batch job's limit); the run is refused
        /// when its cells side by side are expected to need more. Default: what the
        /// machine (MemAvailable) or the process's cgroup has available.
        #[arg(long)]
        memory_limit: Option<f64>,
        /// Run only shard i of n (1-based) of the cells, e.g. a Slurm array task:
        /// `--shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT` with `--array=1-N`;
        /// merge the shards' run directories with `bench aggregate`.
        #[arg(long, value_parser = runner::Shard::parse)]
        shard: Option<runner::Shard>,
        /// Datasets file to use instead of the protocol's `datasets_file` (the same protocol
        /// on another machine's or a miniature copy of the data).
        #[arg(long)]
        datasets: Option<PathBuf>,
        /// No progress display (neither the expected total nor the bar or its log lines).
        #[arg(long)]
        quiet: bool,
        /// Print the time spent per phase when the run ends.
        #[arg(long)]
        timings: bool,
        /// Test hook: stop every cell after N segments (after its checkpoint).
        #[arg(long, hide = true)]
        halt_after_segments: Option<usize>,
    },
    /// Draw every table and figure of a run directory (or aggregate) from its CSVs:
    /// figures/*.png|svg, tables/*.md|tex and report.md.
    Report {
        /// Run directory.
        run: PathBuf,
    },
    /// The paper's results table across protocols: one row per method, one column pair
    /// (mean final WR, mean recall@1) per run directory; compare.md and compare.tex.
    Compare {
        /// Run directories (e.g. a City and a Campus run or aggregate).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// The results summary (e.g. docs/results.md) assembled from run directories' report
    /// tables (final WR, claims) and run.toml: protocol, seeds, builds. Never retyped.
    Results {
        /// Run directories or aggregates whose report has been drawn (`bench report`).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// The Markdown file to write (its links are relative to its folder).
        #[arg(long)]
        out: PathBuf,
    },
    /// Merge run directories (seeds, shards, machines) into one: per-seed CSVs in protocol
    /// order plus summary/<csv> with mean, std and n over seeds.
    Aggregate {
        /// Run directories to merge.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// How far run directories have got (running, interrupted or complete): each cell done, at
    /// segment k of n, or not started, with the time of its last checkpoint (e.g. every shard
    /// of a cluster run: `bench status reports/paper-city/shard-*`).
    Status {
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// Check a protocol (dataset, domains, methods, parameters, output dir) without running it, and print what it is expected to cost.
    Validate {
        protocol: PathBuf,
        /// Datasets file to use instead of the protocol's `datasets_file` (as `bench run` takes it).
        #[arg(long)]
        datasets: Option<PathBuf>,
        /// Also print the expected core-minutes of each shard of `--shard i/N` (e.g. a job
        /// array's N tasks: the largest is the time to ask each task for, on one core).
        #[arg(long)]
        shards: Option<usize>,
    },
    /// List every method with its parameters and defaults.
    Methods,
    /// Render a synthetic world to its on-disk cache (skips files already intact).
    Gen {
        /// Dataset entry of datasets.toml (synthetic-city, synthetic-campus, ...).
        dataset: String,
        #[command(flatten)]
        world: WorldArgs,
        /// Print rendering throughput (frames/s) per sensor.
        #[arg(long)]
        timings: bool,
        #[arg(long)]
        quiet: bool,
    },
    /// Write a contact sheet of frames and top-down trajectory maps (PNG) of a world.
    Preview {
        dataset: String,
        #[command(flatten)]
        world: WorldArgs,
        /// Output directory.
        #[arg(long, default_value = "reports/examples")]
        out: PathBuf,
    },
    /// What a dataset entry holds and what is wrong with it: counts per domain, trajectory
    /// and visit, positives per query, bad files (real datasets are scanned frame by frame,
    /// filling their frame cache), a contact sheet and a map. Exit 1 when problems were found.
    Inspect {
        dataset: String,
        /// Datasets file.
        #[arg(long, default_value = "datasets.toml")]
        datasets: PathBuf,
        /// Output directory of the images.
        #[arg(long, default_value = "reports/inspect")]
        out: PathBuf,
    },
    /// Write miniature copies of the real datasets' layouts (ALITA Urban/Campus, GPR,
    /// KITTI, image pairs, Nordland) and a datasets.toml naming them: the real-data protocols then
    /// run without the data (`bench run protocols/kitti.toml --datasets DIR/datasets.toml`).
    Mini {
        /// Output directory.
        dir: PathBuf,
    },
    /// Training-free WR (raw, row-fft) per domain on the test split: is the task sane?
    Calibrate {
        dataset: String,
        #[command(flatten)]
        world: WorldArgs,
        #[arg(long)]
        quiet: bool,
    },
    /// Time exact top-k retrieval on random descriptors and report peak memory.
    BenchRetrieval {
        #[arg(long, default_value_t = 10_000)]
        queries: usize,
        #[arg(long, default_value_t = 100_000)]
        refs: usize,
        #[arg(long, default_value_t = 256)]
        dim: usize,
        #[arg(long, default_value_t = 25)]
        k: usize,
    },
    /// Time training steps and 200-frame inference of the GPL network (compare with
    /// `benches/reference/run.sh`, which runs the PyTorch reference too).
    BenchTrain {
        #[arg(long, default_value_t = 30)]
        batch: usize,
        #[arg(long, default_value_t = 20)]
        steps: usize,
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Time E + NetVLAD without the spherical convolution (`netvlad`'s network without its
        /// three context convolutions: the shape of the PyTorch reference).
        #[arg(long)]
        no_spherical: bool,
    },
    /// Peak RSS of every learned method variant of each protocol, each cell alone in a
    /// child process for its first `--segments` segments; growing memories extrapolated to
    /// the protocol's last segment (and marked so).
    BenchMemory {
        /// Protocols to measure.
        #[arg(default_values_t = ["protocols/city.toml".to_string(), "protocols/campus.toml".to_string()])]
        protocols: Vec<String>,
        /// Segments to run per cell.
        #[arg(long, default_value_t = 4)]
        segments: usize,
        /// Epochs per segment instead of the protocol's (a cell's memory depends on the
        /// segments it has seen, not on the passes over them): the same peaks in less time.
        #[arg(long)]
        epochs: Option<u32>,
        /// Only these methods (label or label/variant), comma-separated; default: every learned one.
        #[arg(long, value_delimiter = ',')]
        methods: Option<Vec<String>>,
        /// The datasets file.
        #[arg(long, default_value = "datasets.toml")]
        datasets: PathBuf,
    },
    /// Time BioSLAM's phases at default sizes: a training step with replay, the rewards and
    /// the consolidation + forgetting + refresh of a 200-frame segment.
    BenchBioslam {
        #[arg(long, default_value_t = 3)]
        epochs: usize,
        #[arg(long, default_value_t = 10)]
        ends: usize,
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
}

/// Which world to open, and at what scale.
#[derive(clap::Args)]
pub struct WorldArgs {
    /// The datasets file.
    #[arg(long, default_value = "datasets.toml")]
    pub datasets: PathBuf,
    /// Multiply the number of trajectories (0.1 tiny, 1 default, ≥10 towards paper scale).
    #[arg(long)]
    pub scale: Option<f64>,
}

impl WorldArgs {
    pub fn open(&self, name: &str) -> anyhow::Result<lifelong_bench::synthetic::dataset::SyntheticDataset> {
        let mut file = lifelong_bench::datasets::DatasetsFile::load(&self.datasets)?;
        if let Some(s) = self.scale {
            file.set(name, "scale", toml::Value::Float(s))?;
        }
        Ok(file.open_synthetic(name)?)
    }
}
