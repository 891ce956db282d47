//! `bench`: the command-line interface of the harness.
use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use lifelong_bench::methods::Registry;
use lifelong_bench::runner::{self, RunOptions, RunStop};
use std::path::PathBuf;
use std::process::ExitCode;

/// mimalloc keeps freed pages for reuse: the training loop allocates and frees large
/// tensors every step, which with the system allocator means mmap/munmap and page faults.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

extern "C" {
    /// mimalloc's `mi_option_set` (linked in by `libmimalloc-sys`).
    fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
}

/// `mi_option_purge_delay` in mimalloc v3's `mi_option_e` (libmimalloc-sys 0.1.49, pinned
/// by Cargo.lock; its `c_src/mimalloc/v3/include/mimalloc.h`).
const MI_OPTION_PURGE_DELAY: std::ffi::c_int = 15;

/// Never hand freed pages back to the OS: a training step frees and reallocates the same
/// large buffers, and each purge made the next step fault and zero them again (measured
/// with `bench bench-bioslam`: a BioSLAM step 475 → 427 ms).
fn keep_freed_pages() {
    // SAFETY: sets a process-wide allocator option; takes plain integers and is safe to
    // call at any time (mimalloc reads the option each time it considers a purge).
    unsafe { mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

#[derive(Parser)]
#[command(name = "bench", version, about = "Benchmark harness for lifelong place recognition")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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
    /// Check a protocol (dataset, domains, methods, parameters, output dir) without running it.
    Validate { protocol: PathBuf },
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
    /// KITTI, image pairs) and a datasets.toml naming them: the real-data protocols then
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
struct WorldArgs {
    /// The datasets file.
    #[arg(long, default_value = "datasets.toml")]
    datasets: PathBuf,
    /// Multiply the number of trajectories (0.1 tiny, 1 default, ≥10 towards paper scale).
    #[arg(long)]
    scale: Option<f64>,
}

impl WorldArgs {
    fn open(&self, name: &str) -> anyhow::Result<lifelong_bench::synthetic::dataset::SyntheticDataset> {
        let mut file = lifelong_bench::datasets::DatasetsFile::load(&self.datasets)?;
        if let Some(s) = self.scale {
            file.set(name, "scale", toml::Value::Float(s))?;
        }
        Ok(file.open_synthetic(name)?)
    }
}

fn print_report(s: &lifelong_bench::report::ReportSummary) {
    println!("report: {} ({} files)", s.report.display(), s.files.len());
    for m in &s.missing {
        println!("  not drawn: {m}");
    }
}

fn main() -> ExitCode {
    keep_freed_pages();
    // A closed stdout (`bench status run | head -1`) ends the process quietly, as other
    // command-line tools do, instead of panicking in println!.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    let registry = Registry::builtin();
    match cli.command {
        Command::Run {
            protocol,
            out,
            resume,
            methods,
            seeds,
            jobs,
            shard,
            datasets,
            quiet,
            timings,
            halt_after_segments,
        } => {
            if jobs == Some(0) {
                bail!("--jobs must be at least 1");
            }
            let options = RunOptions {
                out_dir: out,
                resume,
                quiet,
                jobs,
                halt_after_segments,
                command_line: std::env::args().collect::<Vec<_>>().join(" "),
                inspect_only: false,
                shard,
                datasets,
            };
            let mut ctx = runner::prepare(&protocol, registry, options)?;
            ctx.protocol.narrow(methods.as_deref(), seeds.as_deref(), &protocol)?;
            if ctx.protocol.methods.is_empty() {
                bail!("no method left to run after --methods");
            }
            match runner::run(ctx) {
                Ok(summary) => {
                    println!("run complete: {} cells → {}", summary.cells, summary.dir.display());
                    for f in &summary.files {
                        println!("  {}", f.display());
                    }
                    if timings {
                        print_timings(&summary.dir.join("timings.csv"))?;
                    }
                    print_report(&lifelong_bench::report::report(&summary.dir)?);
                    Ok(ExitCode::SUCCESS)
                }
                Err(RunStop::Halted { dir, segments }) => {
                    eprintln!(
                        "halted after {segments} segment(s) per cell; resume with: bench run {} --resume --out {}",
                        protocol.display(),
                        dir.display()
                    );
                    Ok(ExitCode::from(3))
                }
                Err(RunStop::Failed(e)) => Err(e.into()),
            }
        }
        Command::Validate { protocol } => {
            let ctx = runner::prepare(&protocol, registry, RunOptions { inspect_only: true, ..Default::default() })?;
            let out = &ctx.protocol.output_dir;
            runner::check_writable(out)?;
            let p = &ctx.protocol;
            println!("protocol `{}` is valid", p.name);
            println!(
                "  dataset `{}` ({} frames of {}), manifest {}",
                p.dataset,
                ctx.dataset.metas().len(),
                ctx.dataset.frame_shape(),
                &ctx.dataset.manifest_hash()[..16]
            );
            println!(
                "  stream: {} → {} segments × {} epochs, evaluation every {} epochs",
                p.domains.join(" → "),
                ctx.stream.len(),
                p.epochs_per_segment,
                p.eval_every
            );
            println!("  {} method variants × {} seeds:", p.methods.len(), p.seeds.len());
            for m in &p.methods {
                println!("    {}/{} ({})", m.label, m.variant, m.kind);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Report { run } => {
            let s = lifelong_bench::report::report(&run)?;
            print_report(&s);
            Ok(ExitCode::SUCCESS)
        }
        Command::Compare { runs, out } => {
            let s = lifelong_bench::report::compare(&runs, &out)?;
            print!("{}", s.table);
            for f in &s.files {
                println!("  {}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Results { runs, out } => {
            let md = lifelong_bench::report::results::results_doc(&runs, &out)?;
            lifelong_bench::output::write_atomic(&out, md.as_bytes())?;
            println!("{}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Aggregate { runs, out } => {
            let s = lifelong_bench::aggregate::aggregate(&runs, &out)?;
            println!("aggregated {} run(s): {} cells, seeds {:?} → {}", runs.len(), s.cells, s.seeds, out.display());
            if s.revisions.len() > 1 {
                eprintln!(
                    "note: the runs were computed by {} different builds ({}); run.toml lists each source's",
                    s.revisions.len(),
                    s.revisions
                        .iter()
                        .map(|r| lifelong_bench::aggregate::short_revision(r))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            for f in &s.files {
                println!("  {}", f.display());
            }
            print_report(&lifelong_bench::report::report(&out)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Status { runs } => {
            let (mut cells, mut done) = (0, 0);
            for dir in &runs {
                let st = runner::status::status(dir)?;
                print!("{st}");
                cells += st.cells.len();
                done += st.counts().0;
            }
            if runs.len() > 1 {
                println!("all {} runs: {done} of {cells} cells done", runs.len());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Methods => {
            for spec in registry.specs() {
                println!("{} — {}", spec.name, spec.summary);
                for p in spec.params() {
                    println!("    {:<12} = {:<10} {}", p.name, p.default, p.doc);
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Gen { dataset, world, timings, quiet } => {
            let mut ds = world.open(&dataset)?;
            let report = lifelong_bench::synthetic::cache::ensure(&mut ds, quiet)?;
            if timings || !quiet {
                print!("{report}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Preview { dataset, world, out } => {
            let ds = world.open(&dataset)?;
            for p in lifelong_bench::synthetic::preview::write_preview(&ds, &out)? {
                println!("{}", p.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Inspect { dataset, datasets, out } => {
            let file = lifelong_bench::datasets::DatasetsFile::load(&datasets)?;
            let r = lifelong_bench::datasets::inspect::inspect(&file, &dataset, &out)?;
            print!("{}", r.text);
            for f in &r.files {
                println!("{}", f.display());
            }
            Ok(if r.problems.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(1) })
        }
        Command::Mini { dir } => {
            lifelong_bench::datasets::miniature::write_all(&dir)?;
            println!(
                "wrote {} (alita-urban, alita-campus, gpr, kitti, image-pairs)",
                dir.join("datasets.toml").display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Calibrate { dataset, world, quiet } => {
            let mut file = lifelong_bench::datasets::DatasetsFile::load(&world.datasets)?;
            if let Some(s) = world.scale {
                file.set(&dataset, "scale", toml::Value::Float(s))?;
            }
            let ds = file.open_with(&dataset, lifelong_bench::datasets::OpenMode::Prepare { quiet })?;
            let rows = lifelong_bench::calibration::calibrate(ds.as_ref(), &registry)?;
            print!("{}", lifelong_bench::calibration::to_markdown(&dataset, &rows));
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchRetrieval { queries, refs, dim, k } => {
            let r = lifelong_bench::retrieval::bench::run(queries, refs, dim, k).context("retrieval benchmark")?;
            println!("{r}");
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchTrain { batch, steps, threads, no_spherical } => {
            if batch < 2 || steps == 0 || threads == 0 {
                anyhow::bail!("--batch must be ≥ 2, --steps and --threads ≥ 1");
            }
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
            let r = pool.install(|| lifelong_bench::gpl::bench::run(!no_spherical, batch, steps, 5));
            println!("{r}");
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchBioslam { epochs, ends, threads } => {
            if epochs == 0 || ends == 0 || threads == 0 {
                anyhow::bail!("--epochs, --ends and --threads must be ≥ 1");
            }
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
            let r = pool.install(|| lifelong_bench::bioslam::bench::run(epochs, ends))?;
            println!("{r}");
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn print_timings(path: &std::path::Path) -> anyhow::Result<()> {
    let mut rdr = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let mut totals: std::collections::BTreeMap<(String, String, String), f64> = Default::default();
    for rec in rdr.records() {
        let rec = rec?;
        let key = (rec[0].to_string(), rec[1].to_string(), rec[4].to_string());
        *totals.entry(key).or_default() += rec[5].parse::<f64>().unwrap_or(0.0);
    }
    println!("time per phase (seconds, summed over seeds and segments):");
    for ((m, v, phase), s) in totals {
        println!("  {m}/{v:<12} {phase:<14} {s:>10.3}");
    }
    Ok(())
}
