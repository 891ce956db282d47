//! `scripts/example-report.sh` makes a copy that `bench report` redraws: every figure and
//! table of the copy's redraw equals the run's own, with the large CSVs stored compressed
//! and the qualitative views' inputs kept for the first seed only.
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bench"))
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| r.flatten().map(|e| e.file_name().to_string_lossy().to_string()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// `scripts/example-report.sh <from> <to>` with a 4 KiB limit, which compresses the bigger
/// CSVs of a tiny run.
fn example_copy(from: &Path, to: &Path) {
    let s = Command::new("bash")
        .arg(repo().join("scripts/example-report.sh"))
        .arg(from)
        .arg(to)
        .env("MAX_CSV_KB", "4")
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
}

#[test]
fn an_example_copy_redraws_the_same_report() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.toml");
    std::fs::write(
        &p,
        format!(
            "datasets_file = \"{}\"\nname = \"t\"\ndataset = \"toy-city-small\"\ndomains = [\"area1\", \"area2\"]\n\
             epochs_per_segment = 1\nrecall_k = 6\nseeds = [0, 1]\n[methods.raw]\n[methods.finetune]\nbatch = 8\n",
            repo().join("datasets.toml").display()
        ),
    )
    .unwrap();
    let run = dir.path().join("run");
    let r = bench().args(["run", "--quiet", "--out"]).arg(&run).arg(&p).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));

    let copy = dir.path().join("examples").join("t");
    example_copy(&run, &copy);
    let top = files(&copy);
    assert!(top.contains(&"curves.csv.gz".to_string()) && !top.contains(&"curves.csv".to_string()), "{top:?}");
    assert!(top.contains(&"r_matrix.csv".to_string()), "small CSVs stay plain: {top:?}");
    // Qualitative inputs: seed 0 only.
    let sim = files(&copy.join("similarity"));
    assert!(!sim.is_empty() && sim.iter().all(|f| f.contains("__seed0__") && f.ends_with(".csv.gz")), "{sim:?}");
    let q = std::fs::read_to_string(copy.join("queries.csv"))
        .or_else(|_| {
            use std::io::Read;
            let mut s = String::new();
            flate2::read::GzDecoder::new(std::fs::File::open(copy.join("queries.csv.gz")).unwrap())
                .read_to_string(&mut s)
                .map(|_| s)
        })
        .unwrap();
    // Seed 0's rows, and the other seeds' rows of their cell's last evaluation only.
    let rows: Vec<Vec<&str>> = q.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let mut last: std::collections::BTreeMap<(&str, &str, &str), u64> = Default::default();
    for r in &rows {
        let e = last.entry((r[0], r[1], r[2])).or_insert(0);
        *e = (*e).max(r[3].parse().unwrap());
    }
    assert!(rows.iter().any(|r| r[2] != "0"), "every seed's last evaluation is kept");
    assert!(
        rows.iter().all(|r| r[2] == "0" || r[3].parse::<u64>().unwrap() == last[&(r[0], r[1], r[2])]),
        "of the other seeds, their last evaluation only"
    );
    assert!(std::fs::read_to_string(copy.join("report.md")).unwrap().contains("## How this copy was made"));

    // Redrawn: the same tables and figures, byte for byte.
    let redraw = bench().arg("report").arg(&copy).output().unwrap();
    assert!(redraw.status.success(), "{}", String::from_utf8_lossy(&redraw.stderr));
    for sub in ["tables", "figures"] {
        let (a, b) = (files(&run.join(sub)), files(&copy.join(sub)));
        assert_eq!(a, b, "{sub}");
        assert!(a.iter().any(|f| f.starts_with("similarity_")) || sub == "tables", "{a:?}");
        for f in &a {
            let (x, y) =
                (std::fs::read(run.join(sub).join(f)).unwrap(), std::fs::read(copy.join(sub).join(f)).unwrap());
            assert!(x == y, "{sub}/{f} differs after the redraw");
        }
    }

    // A copy of the (redrawn) copy: its compressed CSVs and similarity matrices are read
    // and stored again alike, and report.md keeps one account of how it was made.
    let again = dir.path().join("examples").join("t2");
    example_copy(&copy, &again);
    for sub in [".", "similarity"] {
        let (a, b) = (files(&copy.join(sub)), files(&again.join(sub)));
        let data: Vec<&String> = a.iter().filter(|f| f.contains(".csv")).collect();
        assert!(!data.is_empty() && data.iter().all(|f| b.contains(f)), "{sub}: {a:?} vs {b:?}");
        for f in data {
            let (x, y) =
                (std::fs::read(copy.join(sub).join(f)).unwrap(), std::fs::read(again.join(sub).join(f)).unwrap());
            assert!(x == y, "{sub}/{f} differs in the copy of the copy");
        }
    }
    let md = std::fs::read_to_string(again.join("report.md")).unwrap();
    assert_eq!(md.matches("## How this copy was made").count(), 1, "{md}");
}
