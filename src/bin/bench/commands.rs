//! What each subcommand of `bench` does: the library calls behind `cli::Command`, and
//! what is printed.
use crate::cli::{Cli, Command};
use anyhow::{bail, Context};
use lifelong_bench::registry::Registry;
use lifelong_bench::runner::{self, RunOptions, RunStop};
use std::process::ExitCode;

fn print_report(s: &lifelong_bench::report::ReportSummary) {
    println!("report: {} ({} files)", s.report.display(), s.files.len());
    for m in &s.missing {
        println!("  not drawn: {m}");
    }
}

pub fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    let registry = Registry::builtin();
    match cli.command {
        Command::Run {
            protocol,
            out,
            resume,
            methods,
            seeds,
            jobs,
            memory_limit,
            shard,
            datasets,
            quiet,
            timings,
            halt_after_segments,
        } => {
            if jobs == Some(0) {
                bail!("--jobs must be at least 1");
            }
            if memory_limit.is_some_and(|g| !(g > 0.0 && g.is_finite())) {
                bail!("--memory-limit must be a positive number of GiB");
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
                memory_limit: memory_limit.map(|g| (g * (1u64 << 30) as f64) as u64),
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
        Command::Validate { protocol, datasets, shards } => {
            let ctx = runner::prepare(
                &protocol,
                registry,
                RunOptions { inspect_only: true, datasets, ..Default::default() },
            )?;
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
            if shards == Some(0) {
                anyhow::bail!("--shards 0: give the number of shards (1 or more)");
            }
            let cost = runner::expected_cost(&ctx, shards.unwrap_or(0));
            println!(
                "  {} method variants × {} seeds, expected time of a cell on one core:",
                p.methods.len(),
                p.seeds.len()
            );
            for m in &p.methods {
                let c = cost.variants.iter().find(|v| v.0 == m.key());
                let (minutes, cells) = c.map(|c| (c.1, c.2)).unwrap_or((0.0, 0));
                let each = lifelong_bench::runner::progress::duration(minutes * 60.0);
                println!("    {}/{} ({}): ≈ {each} × {cells} cell(s)", m.label, m.variant, m.kind);
            }
            let cells: usize = cost.variants.iter().map(|v| v.2).sum();
            println!(
                "  expected ≈ {:.0} core-minutes over {cells} cells (the methods' cost priors, one core per cell; the example reports' learned cells took 0.6–1.7× theirs; `bench run` corrects them as cells run)",
                cost.total
            );
            if !cost.shards.is_empty() {
                let n = cost.shards.len();
                let list: Vec<String> = cost.shards.iter().map(|&m| format!("{m:.0}")).collect();
                let most = cost.shards.iter().copied().fold(0.0, f64::max);
                println!(
                    "  --shard i/{n}: ≈ {} core-minutes (i = 1..{n}); the largest, ≈ {}, at one core per cell",
                    list.join(", "),
                    lifelong_bench::runner::progress::duration(most * 60.0)
                );
                if n > cells {
                    // Balanced shards fill in order: only the last ones can be empty.
                    println!(
                        "  shards {}..{n} would hold no cell (`bench run` refuses them): use at most {cells} shards",
                        cells + 1
                    );
                }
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
                        .map(|r| lifelong_bench::rundir::short_revision(r))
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
                "wrote {} (alita-urban, alita-campus, gpr, kitti, image-pairs, nordland)",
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
            let synthetic = file.is_synthetic(&dataset)?;
            print!("{}", lifelong_bench::calibration::to_markdown(&dataset, synthetic, &rows));
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchRetrieval { queries, refs, dim, k } => {
            let r = lifelong_bench::perf::retrieval::run(queries, refs, dim, k).context("retrieval benchmark")?;
            println!("{r}");
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchTrain { batch, steps, threads, no_spherical } => {
            if batch < 2 || steps == 0 || threads == 0 {
                anyhow::bail!("--batch must be ≥ 2, --steps and --threads ≥ 1");
            }
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
            let r = pool.install(|| lifelong_bench::perf::gpl::run(!no_spherical, batch, steps, 5));
            println!("{r}");
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchMemory { protocols, segments, epochs, methods, datasets } => {
            if segments == 0 {
                anyhow::bail!("--segments must be ≥ 1");
            }
            if epochs == Some(0) {
                anyhow::bail!("--epochs must be ≥ 1");
            }
            if let Some(e) = epochs {
                println!("(every cell runs {e} epoch(s) per segment instead of the protocol's: memory as the protocol's, time not)");
            }
            let exe = std::env::current_exe().context("locating the bench binary")?;
            let work = tempfile_dir()?;
            use lifelong_bench::perf::memory::gib;
            println!("protocol | method | segments run / of | peak RSS GiB | after each segment GiB | growth GiB/segment | at the last segment GiB");
            for p in &protocols {
                lifelong_bench::perf::memory::run(
                    &exe,
                    std::path::Path::new(p),
                    &datasets,
                    methods.as_deref(),
                    lifelong_bench::perf::memory::Budget { segments, epochs },
                    &work,
                    |r| {
                        let after: Vec<String> =
                            r.after_segment.iter().map(|b| b.map_or("?".into(), |b| gib(b as f64))).collect();
                        println!(
                            "{p} | {} | {} / {} | {} | {} | {} | {}",
                            r.key,
                            r.segments_run,
                            r.segments_total,
                            gib(r.peak as f64),
                            after.join(" "),
                            r.growth_per_segment.map(gib).unwrap_or_else(|| "—".into()),
                            r.extrapolated
                                .map(|b| format!("{} (extrapolated)", gib(b as f64)))
                                .unwrap_or_else(|| gib(r.peak as f64)),
                        );
                    },
                )?;
            }
            let _ = std::fs::remove_dir_all(&work);
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchBioslam { epochs, ends, threads } => {
            if epochs == 0 || ends == 0 || threads == 0 {
                anyhow::bail!("--epochs, --ends and --threads must be ≥ 1");
            }
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
            let r = pool.install(|| lifelong_bench::perf::bioslam::run(epochs, ends))?;
            println!("{r}");
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A fresh working directory for child runs, under the system's temporary directory.
fn tempfile_dir() -> anyhow::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("bench-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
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
