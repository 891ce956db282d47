//! The committed documents point at files that exist: every relative link and image of the
//! README, ARCHITECTURE.md, reports/README.md and the committed example reports resolves, and
//! every example report says whether its data is synthetic or real.

use std::path::{Path, PathBuf};

/// The committed example reports `bench results` summarizes (docs/results.md), in its order.
fn example_runs() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    ["reports/examples/city", "reports/examples/campus", "reports/examples/nordland"]
        .iter()
        .map(|r| root.join(r))
        .collect()
}

/// The targets of `[text](target)` and `![alt](target)` in Markdown, without `#anchors`;
/// absolute URLs and pure anchors are left out. Inline code spans are skipped.
fn relative_links(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in md.lines() {
        let mut in_code = false;
        let b = line.as_bytes();
        let mut i = 0;
        while i < b.len() {
            match b[i] {
                b'`' => in_code = !in_code,
                b']' if !in_code && b.get(i + 1) == Some(&b'(') => {
                    if let Some(end) = line[i + 2..].find(')') {
                        let target = &line[i + 2..i + 2 + end];
                        let target = target.split('#').next().unwrap_or("").trim();
                        if !target.is_empty() && !target.contains("://") && !target.starts_with("mailto:") {
                            out.push(target.to_string());
                        }
                        i += 2 + end;
                    }
                }
                _ => {}
            }
            i += 1;
        }
    }
    out
}

fn documents() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut docs: Vec<PathBuf> =
        ["README.md", "ARCHITECTURE.md", "reports/README.md"].iter().map(|p| root.join(p)).collect();
    if let Ok(entries) = std::fs::read_dir(root.join("reports/examples")) {
        for e in entries.flatten() {
            let report = e.path().join("report.md");
            if report.is_file() {
                docs.push(report);
            }
        }
    }
    // Every Markdown file under docs/ (and its subfolders).
    let mut dirs = vec![root.join("docs")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "md") {
                docs.push(p);
            }
        }
    }
    docs.push(root.join("CHANGELOG.md"));
    docs.retain(|p| p.is_file());
    docs
}

/// Relative links of `doc` whose target is missing or lies outside `root` (the repository:
/// a clone holds nothing beyond it).
fn broken_links(doc: &Path, root: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(doc).unwrap();
    let dir = doc.parent().unwrap();
    let root = root.canonicalize().unwrap();
    relative_links(&text)
        .into_iter()
        .filter(|t| !dir.join(t).canonicalize().is_ok_and(|p| p.starts_with(&root)))
        .collect()
}

#[test]
fn the_link_parser_finds_links_and_images_and_skips_code_and_urls() {
    let md = "See [a](x/a.md#top), ![fig](figures/f.png) and `[no](code.md)`;\n\
              [web](https://example.org) [anchor](#here) [b](b.csv).";
    assert_eq!(relative_links(md), vec!["x/a.md", "figures/f.png", "b.csv"]);
}

#[test]
fn a_missing_target_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("there.png"), b"x").unwrap();
    let doc = dir.path().join("doc.md");
    std::fs::write(&doc, "![a](there.png) [b](gone.csv)\n").unwrap();
    assert_eq!(broken_links(&doc, dir.path()), vec!["gone.csv"]);
    // A link that leaves the root is reported even when its target exists.
    let inner = dir.path().join("repo");
    std::fs::create_dir(&inner).unwrap();
    let doc = inner.join("doc.md");
    std::fs::write(&doc, "[up](../there.png)\n").unwrap();
    assert_eq!(broken_links(&doc, &inner), vec!["../there.png"]);
}

#[test]
fn every_relative_link_of_the_committed_documents_resolves() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let docs = documents();
    assert!(docs.iter().any(|d| d.ends_with("README.md")), "no README.md found");
    let broken: Vec<String> = docs
        .iter()
        .flat_map(|d| broken_links(d, root).into_iter().map(move |t| format!("{}: {t}", d.display())))
        .collect();
    assert!(broken.is_empty(), "links to files that do not exist or leave the repository:\n{}", broken.join("\n"));
}

#[test]
fn the_example_reports_are_labelled_synthetic_or_real_and_hold_their_tables() {
    for doc in documents().into_iter().filter(|d| d.to_string_lossy().contains("reports/examples/")) {
        let text = std::fs::read_to_string(&doc).unwrap();
        let dir = doc.parent().unwrap();
        // Nordland's example is computed on real data; every other one on a built-in world.
        let (label, other) = if dir.ends_with("nordland") {
            ("**Real data**", "**Synthetic data**")
        } else {
            ("**Synthetic data**", "**Real data**")
        };
        assert!(text.contains(label) && !text.contains(other), "{} is not labelled {label}", doc.display());
        for needed in ["run.toml", "tables/final_wr.md", "tables/final_wr.tex", "figures/wr_test.png"] {
            assert!(dir.join(needed).is_file(), "{}: {needed} missing", dir.display());
        }
        // The committed PNGs are whole images: they decode.
        for e in std::fs::read_dir(dir.join("figures")).unwrap().flatten() {
            if e.path().extension().is_some_and(|x| x == "png") {
                image::open(e.path()).unwrap_or_else(|err| panic!("{}: {err}", e.path().display()));
            }
        }
    }
}

/// No file of the repository points at the team's design brief outside it (the folder
/// `shared` next to the clone): a clone does not hold it. Source, docs, protocols and
/// scripts are read.
#[test]
fn no_file_points_outside_the_repository_at_the_design_brief() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let needle = ["..", "shared"].join("/");
    let mut found = Vec::new();
    let mut dirs: Vec<PathBuf> =
        ["src", "baselines", "docs", "protocols", "scripts", "tests", "benches", "examples", "clients", "reports"]
            .iter()
            .map(|d| root.join(d))
            .collect();
    let mut files: Vec<PathBuf> = ["README.md", "ARCHITECTURE.md", "CHANGELOG.md", "datasets.toml", "Cargo.toml"]
        .iter()
        .map(|f| root.join(f))
        .collect();
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else {
                files.push(p);
            }
        }
    }
    // The brief's file names too: the repository's own docs/ say it in its own words.
    let brief: Vec<String> =
        ["SPEC", "METHODS", "FORMATS", "SYNTHETIC", "STYLE"].iter().map(|n| [*n, "md"].join(".")).collect();
    for f in files {
        if let Ok(text) = std::fs::read_to_string(&f) {
            if text.contains(&needle) {
                found.push(format!("{}: {needle}", f.display()));
            }
            for b in &brief {
                if text.contains(b.as_str()) {
                    found.push(format!("{}: {b}", f.display()));
                }
            }
        }
    }
    assert!(found.is_empty(), "files that point at the design brief outside the repository: {found:?}");
}

/// `docs/results.md` is what `bench results` gives for the committed example reports: the
/// summary quotes the reports' tables and cannot drift from them.
#[test]
fn the_results_summary_is_regenerated_from_the_example_reports() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let runs = example_runs();
    let doc = root.join("docs/results.md");
    let expected = lifelong_bench::report::results::results_doc(&runs, &doc).unwrap();
    let committed = std::fs::read_to_string(&doc).unwrap();
    assert!(
        committed == expected,
        "docs/results.md differs from the example reports' tables: run \
         `bench results reports/examples/city reports/examples/campus reports/examples/nordland --out docs/results.md`"
    );
}

/// The README's results section quotes the claims' glance table of the committed example
/// reports as `bench results` writes it: its verdicts are the reports', not retyped.
#[test]
fn the_readme_quotes_the_claims_table_of_the_example_reports() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let runs = example_runs();
    let glance = lifelong_bench::report::results::claims_glance(&runs).unwrap();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(
        readme.contains(&glance),
        "README.md does not quote the claims table of the example reports: copy the table under \
         \"The claims at a glance\" of docs/results.md (after `bench results ... --out docs/results.md`)"
    );
}

/// The README stays a five-minute read: at most 15 KB, the two commands first.
#[test]
fn the_readme_is_short_and_starts_with_the_two_commands() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(text.len() <= 15 * 1024, "README.md is {} bytes (> 15 KiB): move detail into docs/", text.len());
    let head: String = text.lines().take(25).collect::<Vec<_>>().join("\n");
    assert!(head.contains("bench -- run protocols/city.toml"), "the run command is not near the top");
    assert!(head.contains("cargo test"), "the test command is not near the top");
}
