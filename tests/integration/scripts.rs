//! `scripts/run-parts.sh` with the built `bench`: parts run once, stored without their
//! checkpoints, skipped when they cannot end before DEADLINE, and the stored parts merge
//! into the files of the whole run (seed 0's per-query rows and similarity matrices only);
//! `land` makes them an example report once every part of the protocol is stored.
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

const PROTOCOL: &str = r#"name = "t"
dataset = "toy-city-small"
domains = ["area1", "area2"]
epochs_per_segment = 1
recall_k = 6
seeds = [0, 1]
[methods.raw]
[methods.finetune]
"#;

fn lane(parts: &Path, work: &Path, store: &Path, deadline: &str) -> String {
    let out = Command::new("bash")
        .arg(repo().join("scripts/run-parts.sh"))
        .arg(parts)
        .arg(work)
        .arg("1")
        .arg(store)
        .env("BENCH", env!("CARGO_BIN_EXE_bench"))
        .env("DEADLINE", deadline)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    stdout
}

#[test]
fn run_parts_stores_finished_parts_that_merge_into_the_whole_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.toml");
    std::fs::write(&p, format!("datasets_file = \"{}\"\n{PROTOCOL}", repo().join("datasets.toml").display())).unwrap();
    let parts = dir.path().join("parts.txt");
    let pp = p.display();
    std::fs::write(
        &parts,
        format!(
            "# comment\n{pp} 0,1 raw t-free 1\n{pp} 0 finetune t-s0-finetune 1\n\n{pp} 1 finetune t-s1-finetune 1\n\
             {pp} 1 finetune t-never 100000\n"
        ),
    )
    .unwrap();
    let (work, store) = (dir.path().join("work"), dir.path().join("store"));
    let log = lane(&parts, &work, &store, "+30 minutes");
    assert!(log.contains("no part left"), "{log}");
    // The part expected to take 100 000 minutes is not started before a deadline 30 minutes away.
    assert!(!work.join("t-never").exists() && !store.join("t-never").exists(), "{log}");
    for name in ["t-free", "t-s0-finetune", "t-s1-finetune"] {
        let toml = std::fs::read_to_string(store.join(name).join("run.toml")).unwrap();
        assert!(toml.contains("status = \"complete\""), "{name}: {toml}");
        // What `bench aggregate` reads, nothing else (no checkpoints, figures, tables or report).
        for e in std::fs::read_dir(store.join(name)).unwrap().flatten() {
            let f = e.file_name().to_string_lossy().into_owned();
            assert!(f == "run.toml" || f == "similarity" || f.ends_with(".csv"), "{name}: {f} stored");
        }
        assert!(store.join(name).join("curves.csv").is_file() && store.join(name).join("queries.csv").is_file());
    }
    // Similarity matrices (compressed) and per-query rows are kept for seed 0 only, and of
    // the other seeds the per-query rows of their last evaluation.
    let sims: Vec<String> = std::fs::read_dir(store.join("t-s0-finetune/similarity"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!sims.is_empty() && sims.iter().all(|f| f.contains("__seed0__") && f.ends_with(".csv.gz")), "{sims:?}");
    assert!(!store.join("t-s1-finetune/similarity").exists());
    let queries = std::fs::read_to_string(store.join("t-s1-finetune/queries.csv")).unwrap();
    let epochs: std::collections::BTreeSet<&str> =
        queries.lines().skip(1).filter_map(|l| l.split(',').nth(3)).collect();
    assert_eq!(epochs.len(), 1, "seed 1: its last evaluation's query rows only, {epochs:?}");
    assert!(queries.lines().skip(1).all(|l| l.split(',').nth(2) == Some("1")));
    let queries = std::fs::read_to_string(store.join("t-s0-finetune/queries.csv")).unwrap();
    assert!(queries.lines().count() > 1 && queries.lines().skip(1).all(|l| l.split(',').nth(2) == Some("0")));

    // `status` says where each part stands.
    let st = Command::new("bash")
        .arg(repo().join("scripts/run-parts.sh"))
        .args([parts.as_path(), work.as_path()])
        .arg("status")
        .arg(&store)
        .output()
        .unwrap();
    let st = String::from_utf8_lossy(&st.stdout);
    assert!(st.lines().any(|l| l.starts_with("t-s1-finetune") && l.ends_with("stored")), "{st}");
    assert!(st.lines().any(|l| l.starts_with("t-never") && l.ends_with("to do")), "{st}");
    // Per protocol, then in all: 100 000 minutes of one core, 50 000 on the default 2 lanes.
    assert!(st.contains(&format!("  {pp}: 1 parts not finished, ≈ 1666 h 40 min of one core\n")), "{st}");
    assert!(
        st.contains(
            "3 parts finished, 1 not: ≈ 1666 h 40 min of one core expected for them (≈ 833 h 20 min on 2 lanes)"
        ),
        "{st}"
    );

    // A second pass finds every part done and runs nothing.
    let again = lane(&parts, &work, &store, "+30 minutes");
    assert_eq!(again.lines().count(), 1, "{again}");

    // The stored parts merge into the whole run's files.
    let bench = env!("CARGO_BIN_EXE_bench");
    let agg = dir.path().join("agg");
    let a = Command::new(bench)
        .arg("aggregate")
        .args(["t-free", "t-s0-finetune", "t-s1-finetune"].map(|n| store.join(n)))
        .arg("--out")
        .arg(&agg)
        .output()
        .unwrap();
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let whole = dir.path().join("whole");
    let w = Command::new(bench).args(["run", "--quiet", "--jobs", "1", "--out"]).arg(&whole).arg(&p).output().unwrap();
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    // The report draws from the merged parts (compressed similarity matrices included).
    let r = Command::new(bench).arg("report").arg(&agg).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(agg.join("figures/wr_test.png").is_file());
    for csv in ["curves.csv", "r_matrix.csv", "continual_metrics.csv", "recall_at_k.csv"] {
        let (x, y) = (std::fs::read(agg.join(csv)).unwrap(), std::fs::read(whole.join(csv)).unwrap());
        assert!(x == y, "{csv} of the merged parts differs from the whole run's");
    }

    // `land` refuses while a part of the protocol is not stored, and changes nothing.
    let land = |parts: &Path| {
        Command::new("bash")
            .arg(repo().join("scripts/run-parts.sh"))
            .args([parts, work.as_path()])
            .arg("land")
            .arg(&store)
            .arg(&p)
            .arg(dir.path().join("example"))
            .env("BENCH", bench)
            .output()
            .unwrap()
    };
    let before = std::fs::read_to_string(&parts).unwrap();
    let refused = land(&parts);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && err.contains("1 of the 4 parts") && err.contains("t-never"), "{err}");
    assert!(store.join("t-free/run.toml").is_file() && !dir.path().join("example").exists());
    assert_eq!(std::fs::read_to_string(&parts).unwrap(), before);
    // Without the part that never ran, it merges the stored parts into an example report,
    // removes them from the store and comments out their lines.
    std::fs::write(&parts, before.replace(&format!("{pp} 1 finetune t-never 100000\n"), "")).unwrap();
    let landed = land(&parts);
    assert!(landed.status.success(), "{}", String::from_utf8_lossy(&landed.stderr));
    let example = dir.path().join("example");
    assert!(example.join("report.md").is_file() && example.join("run.toml").is_file());
    assert!(
        std::fs::read(example.join("curves.csv")).unwrap() == std::fs::read(whole.join("curves.csv")).unwrap(),
        "the landed example's curves.csv differs from the whole run's"
    );
    for name in ["t-free", "t-s0-finetune", "t-s1-finetune"] {
        assert!(!store.join(name).exists(), "{name} is still stored");
    }
    assert_eq!(
        std::fs::read_to_string(&parts).unwrap(),
        format!("# comment\n# {pp} 0,1 raw t-free 1\n# {pp} 0 finetune t-s0-finetune 1\n\n# {pp} 1 finetune t-s1-finetune 1\n")
    );
}
