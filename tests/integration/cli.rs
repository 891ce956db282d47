//! The `bench` binary on good and bad input: clear errors, non-zero exit, no panic, no output.
use std::path::{Path, PathBuf};
use std::process::Command;

fn bench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bench"))
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Writes a protocol into `dir` that uses the repository's datasets.toml.
fn protocol(dir: &Path, body: &str) -> PathBuf {
    let path = dir.join("p.toml");
    let text = format!("datasets_file = \"{}\"\n{body}", repo().join("datasets.toml").display());
    std::fs::write(&path, text).unwrap();
    path
}

const GOOD: &str = r#"name = "t"
dataset = "toy-city-small"
domains = ["area1", "area2"]
epochs_per_segment = 1
recall_k = 6
[methods.raw]
"#;

/// Runs `bench run` on the protocol body and returns (exit code, stderr); asserts that it
/// failed cleanly and wrote nothing.
fn run_fails(body: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = protocol(dir.path(), body);
    let out_dir = dir.path().join("out");
    let out = bench().args(["run", "--quiet", "--out"]).arg(&out_dir).arg(&p).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "expected a clean error exit, got {:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out_dir.exists(), "no output may be written on bad input");
    // The same protocol must fail `validate` too.
    let v = bench().arg("validate").arg(&p).output().unwrap();
    assert_eq!(v.status.code(), Some(2));
    stderr
}

#[test]
fn good_protocol_validates_and_runs() {
    let dir = tempfile::tempdir().unwrap();
    let p = protocol(dir.path(), GOOD);
    let v = bench().arg("validate").arg(&p).output().unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
    let said = String::from_utf8_lossy(&v.stdout);
    assert!(said.contains("area1 → area2"), "{said}");
    // The expected cost: raw is seed-independent, one cell; and the same total `run` prints.
    assert!(said.contains("raw/default (raw): ≈ ") && said.contains(" × 1 cell(s)"), "{said}");
    let expected = said.lines().find(|l| l.contains("expected ≈ ")).unwrap_or_default().to_string();
    assert!(expected.contains("core-minutes over 1 cells"), "{said}");
    let s = bench().arg("validate").arg(&p).args(["--shards", "0"]).output().unwrap();
    assert!(!s.status.success() && String::from_utf8_lossy(&s.stderr).contains("--shards 0"));
    // One cell in three shards: the second and third would be empty, and say so.
    let s = bench().arg("validate").arg(&p).args(["--shards", "3"]).output().unwrap();
    let said = String::from_utf8_lossy(&s.stdout);
    assert!(s.status.success() && said.contains("--shard i/3: ≈ ") && !said.contains("-0"), "{said}");
    assert!(said.contains("shards 2..3 would hold no cell (`bench run` refuses them): use at most 1 shards"), "{said}");
    let out = dir.path().join("out");
    // Not --quiet, stderr a pipe: the expected total first, then one line per finished
    // cell (raw is seed-independent: one cell runs).
    let r = bench().args(["run", "--out"]).arg(&out).arg(&p).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert!(lines[0].starts_with("1 cells to run, expected ≈ ") && lines[0].contains("at --jobs 1"), "{err}");
    assert!(lines.iter().any(|l| l.contains("] 1/1 cells done, 100 % of the expected work")), "{err}");
    for f in [
        "run.toml",
        "curves.csv",
        "recall_at_k.csv",
        "r_matrix.csv",
        "continual_metrics.csv",
        "timings.csv",
        "resources.csv",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    // A second run into the same directory is refused (no silent overwrite).
    let again = bench().args(["run", "--quiet", "--out"]).arg(&out).arg(&p).output().unwrap();
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
}

#[test]
fn unknown_key_names_file_and_line() {
    let e = run_fails(
        &format!("{GOOD}\n[methods.row-fft]\nharmonic = 4\n").replace("recall_k = 6", "recall_k = 6\nepochs = 3"),
    );
    assert!(e.contains("p.toml"), "{e}");
    assert!(e.contains("unknown field `epochs`"), "{e}");
    assert!(e.contains("line 7"), "{e}");
}

#[test]
fn unknown_method_parameter_names_section_and_line() {
    let e = run_fails(&format!("{GOOD}[methods.row-fft]\nharmonic = 4\n"));
    assert!(e.contains("[methods.row-fft]") && e.contains("unknown field `harmonic`"), "{e}");
    assert!(e.contains("line 9"), "{e}");
}

#[test]
fn domain_not_in_dataset() {
    let e = run_fails(&GOOD.replace("\"area2\"]", "\"area9\"]"));
    assert!(e.contains("domain `area9`") && e.contains("area1, area2, area3"), "{e}");
}

#[test]
fn zero_epochs() {
    let e = run_fails(&GOOD.replace("epochs_per_segment = 1", "epochs_per_segment = 0"));
    assert!(e.contains("epochs_per_segment") && e.contains("line 5"), "{e}");
}

#[test]
fn unknown_method() {
    let e = run_fails(&GOOD.replace("[methods.raw]", "[methods.nope]"));
    assert!(e.contains("unknown method") && e.contains("row-fft"), "{e}");
}

#[test]
fn invalid_parameter_value() {
    let e = run_fails(&format!("{GOOD}[methods.row-fft]\nharmonics = 0\n"));
    assert!(e.contains("harmonics must be ≥ 1"), "{e}");
}

#[test]
fn missing_datasets_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.toml");
    std::fs::write(&p, format!("datasets_file = \"/nonexistent/datasets.toml\"\n{GOOD}")).unwrap();
    let out = bench().arg("validate").arg(&p).output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(e.contains("/nonexistent/datasets.toml") && e.contains("cannot read"), "{e}");
}

#[test]
fn unknown_dataset_entry() {
    let e = run_fails(&GOOD.replace("toy-city-small", "no-such-data"));
    assert!(e.contains("no-such-data") && e.contains("toy-city"), "{e}");
}

#[test]
fn unwritable_reports_directory() {
    let dir = tempfile::tempdir().unwrap();
    let p = protocol(dir.path(), GOOD);
    // A regular file where the run directory's parent should be.
    let blocker = dir.path().join("blocker");
    std::fs::write(&blocker, "x").unwrap();
    let out = bench().args(["run", "--quiet", "--out"]).arg(blocker.join("run")).arg(&p).output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{e}");
    assert!(e.contains("blocker") && e.contains("not a directory"), "{e}");
    // A read-only directory.
    let ro = dir.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&ro, perm).unwrap();
    let out = bench().args(["run", "--quiet", "--out"]).arg(ro.join("run")).arg(&p).output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{e}");
    assert!(e.contains("read-only"), "{e}");
    assert!(!ro.join("run").exists());
}

#[test]
fn malformed_toml_points_at_the_line() {
    let e = run_fails(&GOOD.replace("recall_k = 6", "recall_k = = 6"));
    assert!(e.contains("line 6"), "{e}");
}

#[test]
fn committed_protocols_parse() {
    for p in ["smoke.toml", "toy.toml", "external.toml"] {
        let out = bench().arg("validate").arg(repo().join("protocols").join(p)).output().unwrap();
        assert!(out.status.success(), "{p}: {}", String::from_utf8_lossy(&out.stderr));
    }
    // city and campus name the synthetic worlds: validating them must not render anything.
    // City: 20 variants (with scan-context, er and bioslam/no-replay); Campus: 19
    // (scan-context is LiDAR only). The paper-scale ones: the paper's 7 methods with
    // bioslam's 4 ablations, 60 epochs.
    for (p, n, epochs) in
        [("city.toml", 20, 20), ("campus.toml", 19, 5), ("paper/city.toml", 11, 60), ("paper/campus.toml", 11, 60)]
    {
        let out = bench().arg("validate").arg(repo().join("protocols").join(p)).output().unwrap();
        let s = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{p}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(s.contains(&format!("{n} method variants × 3 seeds")) && s.contains("frames of 3x64x64"), "{s}");
        assert!(s.contains(&format!("segments × {epochs} epochs")), "{p}: {s}");
    }
}

#[test]
fn methods_lists_parameters_with_defaults() {
    let out = bench().arg("methods").output().unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("row-fft") && s.contains("harmonics") && s.contains("16"), "{s}");
    assert!(s.contains("raw") && s.contains("\"mean\""), "{s}");
}

#[test]
fn smoke_protocol_is_byte_identical_across_runs_and_after_resume() {
    let dir = tempfile::tempdir().unwrap();
    let smoke = repo().join("protocols").join("smoke.toml");
    let run = |out: &Path, extra: &[&str]| {
        bench().args(["run", "--quiet", "--out"]).arg(out).arg(&smoke).args(extra).output().unwrap()
    };
    let (a, b, c) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("c"));
    assert!(run(&a, &[]).status.success());
    assert!(run(&b, &["--jobs", "1"]).status.success());
    let halted = run(&c, &["--halt-after-segments", "1"]);
    assert_eq!(halted.status.code(), Some(3), "{}", String::from_utf8_lossy(&halted.stderr));
    assert!(String::from_utf8_lossy(&halted.stderr).contains("--resume"));
    let st = bench().arg("status").arg(&c).output().unwrap();
    let text = String::from_utf8_lossy(&st.stdout);
    assert!(
        st.status.success()
            && text.contains("interrupted (continue it with the same command and --resume);")
            && text.contains(" 0 done, "),
        "{text}"
    );
    let resumed = run(&c, &["--resume"]);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    let mut files: Vec<String> = [
        "curves.csv",
        "recall_at_k.csv",
        "r_matrix.csv",
        "continual_metrics.csv",
        "train.csv",
        "memory.csv",
        "queries.csv",
        "pca.csv",
    ]
    .map(String::from)
    .to_vec();
    let mut sims: Vec<String> = std::fs::read_dir(a.join("similarity"))
        .unwrap()
        .map(|e| format!("similarity/{}", e.unwrap().file_name().to_string_lossy()))
        .collect();
    sims.sort();
    assert!(sims.len() >= 12, "similarity matrices: {sims:?}");
    files.extend(sims);
    for f in &files {
        let x = std::fs::read(a.join(f)).unwrap();
        assert!(x == std::fs::read(b.join(f)).unwrap(), "{f}: two runs differ");
        assert!(x == std::fs::read(c.join(f)).unwrap(), "{f}: the resumed run differs");
    }
    // memory.csv holds one row per (cell, epoch, segment, stage, quantity, group): the
    // replay fidelity of a dynamic memory whose traces interleave domains once repeated a
    // domain's diversity rows.
    let mem = std::fs::read_to_string(a.join("memory.csv")).unwrap();
    let mut keys = std::collections::BTreeSet::new();
    for l in mem.lines().skip(1) {
        let key: Vec<&str> = l.split(',').take(9).collect();
        assert!(keys.insert(key.join(",")), "memory.csv repeats {}", key.join(","));
    }
    assert!(keys.iter().any(|k| k.contains(",decoded_l2,domain,")), "bioslam's fidelity rows are there");
    // queries.csv agrees with the curves: the share of scored queries whose top-1 is
    // correct is r@1, for every (method, seed, evaluation) recorded.
    let q = std::fs::read_to_string(a.join("queries.csv")).unwrap();
    let mut hits: std::collections::BTreeMap<(String, String, String, String), (usize, usize)> = Default::default();
    for l in q.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if f[10] == "1" {
            let e = hits
                .entry((format!("{},{},{}", f[0], f[1], f[2]), f[3].into(), f[5].into(), "test".into()))
                .or_default();
            e.0 += usize::from(f[11] == "1");
            e.1 += 1;
        }
    }
    assert!(hits.len() >= 12, "{}", hits.len());
    let curves = std::fs::read_to_string(a.join("curves.csv")).unwrap();
    for ((cell, epoch, domain, split), (correct, scored)) in &hits {
        let prefix = format!("{cell},{epoch},");
        let row = curves
            .lines()
            .find(|l| l.starts_with(&prefix) && l.contains(&format!(",{domain},{split},")))
            .unwrap_or_else(|| panic!("no curve row for {prefix} {domain}"));
        let f: Vec<&str> = row.split(',').collect();
        let (queries, r1): (usize, f64) = (f[8].parse().unwrap(), f[9].parse().unwrap());
        assert_eq!(queries, *scored, "{row}");
        assert!((r1 - *correct as f64 / *scored as f64).abs() < 1e-12, "{row}: {correct}/{scored}");
    }
    // bench run ends with the report, the qualitative views included.
    for f in [
        "report.md",
        "figures/wr_test.png",
        "figures/similarity_raw.svg",
        "figures/pca_finetune.png",
        "figures/confidence_raw.png",
    ] {
        assert!(a.join(f).exists(), "{f}");
    }
    // Narrowing a run: only row-fft/no-dc, seed 1.
    let d = dir.path().join("d");
    let out = run(&d, &["--methods", "row-fft/no-dc", "--seeds", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let curves = std::fs::read_to_string(d.join("curves.csv")).unwrap();
    assert!(curves.lines().skip(1).all(|l| l.starts_with("row-fft,no-dc,1,")), "{curves}");
}

/// scripts/slurm/run_array.sh as a scheduler would start it (task ids 1..N in the
/// environment), then `bench aggregate` over the shard directories and its report.
#[test]
fn slurm_array_script_runs_every_shard_and_they_aggregate() {
    let dir = tempfile::tempdir().unwrap();
    let body = GOOD.replace("[methods.raw]\n", "seeds = [0, 1]\n[methods.raw]\n[methods.row-fft]\nharmonics = 4\n");
    let p = protocol(dir.path(), &body);
    let out = dir.path().join("arr");
    // Two units of work (raw's and row-fft's cells, each a run and a copy): two tasks.
    for i in 1..=2 {
        let o = Command::new("bash")
            .arg(repo().join("scripts/slurm/run_array.sh"))
            .arg(&p)
            .arg(&out)
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .env("SHARDS", "2")
            .env("BENCH", env!("CARGO_BIN_EXE_bench"))
            .output()
            .unwrap();
        assert!(o.status.success(), "task {i}: {}", String::from_utf8_lossy(&o.stderr));
        let run = std::fs::read_to_string(out.join(format!("shard-{i}/run.toml"))).unwrap();
        assert!(run.contains(&format!("shard = \"{i}/2\"")) && run.contains("status = \"complete\""), "{run}");
    }
    // A restarted task resumes (its cells are done) instead of refusing the directory.
    let again = Command::new("bash")
        .arg(repo().join("scripts/slurm/run_array.sh"))
        .arg(&p)
        .arg(&out)
        .env("SLURM_ARRAY_TASK_ID", "2")
        .env("SHARDS", "2")
        .env("BENCH", env!("CARGO_BIN_EXE_bench"))
        .output()
        .unwrap();
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    let all = dir.path().join("all");
    let o = bench()
        .arg("aggregate")
        .args((1..=2).map(|i| out.join(format!("shard-{i}"))))
        .arg("--out")
        .arg(&all)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("4 cells, seeds [0, 1]"), "{stdout}");
    assert!(all.join("report.md").exists() && all.join("figures/wr_test.png").exists());
    // Not a job-array task: a clear message.
    let o = Command::new("bash")
        .arg(repo().join("scripts/slurm/run_array.sh"))
        .arg(&p)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("SLURM_ARRAY_TASK_ID"));
}

/// A reader that closes the pipe before reading (`bench methods | true`) ends bench
/// quietly: no panic message on stderr.
#[cfg(unix)]
#[test]
fn a_closed_stdout_ends_bench_without_a_panic() {
    let mut child = bench()
        .arg("methods")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end at once, before bench (still starting) writes.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bench_memory_measures_each_learned_variant_in_its_own_process() {
    // The smoke protocol, two of its learned variants, one segment each: one row per
    // variant with a positive peak RSS below 4 GiB, and no other variant measured.
    let out = bench()
        .current_dir(repo())
        .args(["bench-memory", "protocols/smoke.toml", "--segments", "1", "--epochs", "1"])
        .args(["--methods", "finetune,bioslam/no-cluster"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<&str> = text.lines().filter(|l| l.starts_with("protocols/smoke.toml | ")).collect();
    assert_eq!(rows.len(), 2, "{text}");
    for (row, key) in rows.iter().zip(["finetune/default", "bioslam/no-cluster"]) {
        let cols: Vec<&str> = row.split(" | ").collect();
        assert_eq!(cols[1], key);
        assert!(cols[2].starts_with("1 / "), "{row}");
        let peak: f64 = cols[3].parse().unwrap();
        assert!(peak > 0.0 && peak < 4.0, "{row}");
    }
    // A bad argument is refused before anything runs.
    let bad =
        bench().current_dir(repo()).args(["bench-memory", "protocols/smoke.toml", "--segments", "0"]).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--segments must be ≥ 1"));
    assert!(text.contains("1 epoch(s) per segment instead of the protocol's"), "{text}");
}

#[test]
fn a_run_expected_not_to_fit_in_memory_is_refused_before_anything_is_written() {
    // 10 MiB cannot hold the smoke protocol's cells: refused, naming the cells and the
    // budget's source, and no run directory is created.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let r = bench()
        .current_dir(repo())
        .args(["run", "protocols/smoke.toml", "--quiet", "--jobs", "2", "--memory-limit", "0.01", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "{err}");
    assert!(err.contains("--jobs 2: the cells expected to run side by side would need"), "{err}");
    assert!(err.contains("0.01 GiB are available (--memory-limit)") && err.contains("seed "), "{err}");
    assert!(err.contains("even one cell alone"), "{err}");
    assert!(!out.exists(), "a refused run writes nothing");
    let bad = bench().current_dir(repo()).args(["run", "protocols/smoke.toml", "--memory-limit=0"]).output().unwrap();
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--memory-limit must be a positive number of GiB"));
}
