//! `bench report` on the hand-made run directory of tests/fixtures/report-run (values
//! chosen by hand in tests/fixtures/make_report_run.py, so the statistics are checked
//! against numbers worked out by hand).
use lifelong_bench::report::report;
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/report-run")
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

const FIGURES: &[&str] = &[
    "wr_test",
    "wr_test_variants",
    "wr_seen",
    "wr_seen_variants",
    "recall_at_k",
    "recall_at_k_variants",
    "ablation",
    "memory_bioslam",
    "memory_bioslam_no-rex",
    "runtime",
    "hero",
    "r_matrix",
    "acc_forgetting",
];
const TABLES: &[&str] = &["final_wr", "claims", "memory", "runtime"];

/// Width and height attributes of an SVG's root element (the document must parse).
fn svg_size(path: &Path) -> (u32, u32) {
    let text = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    let num = |a: &str| root.attribute(a).unwrap().trim_end_matches("px").parse::<u32>().unwrap();
    (num("width"), num("height"))
}

/// The texts of an SVG's `<text>` elements, trimmed (titles, axis labels, legend entries).
fn svg_texts(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| {
            n.descendants().filter(|t| t.is_text()).filter_map(|t| t.text()).collect::<String>().trim().to_string()
        })
        .collect()
}

#[test]
fn report_draws_every_figure_and_table_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    copy_dir(&fixture(), &run);
    let s = report(&run).unwrap();
    for f in FIGURES {
        let png = run.join("figures").join(format!("{f}.png"));
        let svg = run.join("figures").join(format!("{f}.svg"));
        let img = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        let (w, h) = svg_size(&svg);
        assert_eq!((img.width(), img.height()), (w, h), "{f}: PNG and SVG sizes differ");
        assert!(w >= 600 && h >= 200, "{f}: {w}×{h}");
        // Not blank: the figure has drawn pixels of several colours.
        let rgb = img.to_rgb8();
        let mut colours: Vec<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
        colours.sort();
        colours.dedup();
        assert!(colours.len() > 20, "{f}: only {} colours", colours.len());
    }
    for t in TABLES {
        for ext in ["md", "tex"] {
            assert!(run.join("tables").join(format!("{t}.{ext}")).exists(), "{t}.{ext}");
        }
    }
    // The run holds finetune, bioslam and bioslam/no-rex: the main curves show the defaults,
    // the variants figure bioslam next to its ablation.
    for f in ["wr_test", "wr_seen", "recall_at_k"] {
        let main = svg_texts(&run.join("figures").join(format!("{f}.svg")));
        let var = svg_texts(&run.join("figures").join(format!("{f}_variants.svg")));
        let has = |t: &[String], s: &str| t.iter().any(|x| x == s);
        assert!(has(&main, "finetune") && has(&main, "bioslam") && !has(&main, "bioslam/no-rex"), "{f}: {main:?}");
        assert!(has(&var, "bioslam") && has(&var, "bioslam/no-rex") && !has(&var, "finetune"), "{f}: {var:?}");
    }
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("**Synthetic data**"), "{md}");
    for f in FIGURES {
        assert!(md.contains(&format!("figures/{f}.png")), "report.md does not show {f}");
    }
    assert_eq!(s.files.len(), 2 * FIGURES.len() + 2 * TABLES.len() + 1);

    // The claims by hand (2 seeds: every verdict inconclusive): forgetting finetune −
    // bioslam 0.30 − 0.10 and 0.21 − 0.01; ACC bioslam − finetune (the best other) 0.70 −
    // 0.60 and 0.80 − 0.65; bioslam − bioslam/no-rex 0.05 and 0.05.
    let claims = std::fs::read_to_string(run.join("tables/claims.md")).unwrap();
    let row = |prefix: &str| {
        claims.lines().find(|l| l.starts_with(&format!("| {prefix}"))).unwrap_or_else(|| panic!("{prefix}: {claims}"))
    };
    let forgets = row("bioslam forgets less than finetune");
    assert!(
        // Equal differences (no spread) would settle at 2 seeds.
        forgets.contains("| 0.200, 0.200 | 0.200 |") && forgets.ends_with("| inconclusive (2 seeds) | 2 |"),
        "{forgets}"
    );
    assert!(row("bioslam reaches the best final WR (best other: finetune)").contains("| 0.100, 0.150 | 0.125 |"));
    assert!(row("the ablation bioslam/no-rex lowers the final WR").contains("| 0.050, 0.050 |"));

    // Final WR by hand: bioslam on d1 over seeds 0.60 and 0.70 → mean 0.650, sample std
    // 0.1/√2 = 0.0707; ACC of finetune: seed means (0.40+0.80)/2 = 0.60 and (0.50+0.80)/2
    // = 0.65 → 0.625 ± 0.035; BWT of bioslam: 0.60 − 0.70 = −0.10 and 0.70 − 0.71 = −0.01
    // → −0.055 ± 0.064.
    let table = std::fs::read_to_string(run.join("tables/final_wr.md")).unwrap();
    let row = |m: &str| table.lines().find(|l| l.starts_with(&format!("| {m} |"))).unwrap().to_string();
    let bio_row = row("bioslam");
    let bio: Vec<&str> = bio_row.trim_matches('|').split('|').map(str::trim).collect();
    assert_eq!(bio[1], "0.650 ± 0.071", "{table}");
    assert_eq!(bio[4], "-0.055 ± 0.064", "{table}");
    assert!(row("finetune").contains("| 0.625 ± 0.035 |"), "{table}");
    let tex = std::fs::read_to_string(run.join("tables/final_wr.tex")).unwrap();
    assert!(tex.contains("0.650 $\\pm$ 0.071") && tex.contains("\\toprule") && tex.contains("bioslam/no-rex"), "{tex}");
    // Run time per training segment (2 segments), from bioslam's seed 0 alone (seed 1 ran
    // beside another cell, its times doubled): optimization is logged for segments 0 and
    // 1 → 2 × 1.5 / 2 = 1.50; replay 0.10; other training 2.0 − 1.5 − 0.1 = 0.40;
    // inference also before training (segment −1) → 3 × 0.5 / 2 = 0.75. With seed 1
    // averaged in, optimization would read 2.25.
    let rt = std::fs::read_to_string(run.join("tables/runtime.md")).unwrap();
    let row_of = |m: &str| -> Vec<String> {
        let l = rt.lines().find(|l| l.starts_with(&format!("| {m} |"))).unwrap_or_else(|| panic!("{m}: {rt}"));
        l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect()
    };
    let cells = row_of("bioslam");
    assert_eq!(&cells[1..4], ["1.50", "0.10", "0.40"], "{rt}");
    assert_eq!(cells[7], "0.75", "{rt}");
    assert_eq!(cells[11], "1 alone (1 with other cells left out)", "{rt}");
    // finetune's seeds all ran with other cells: both kept, the row marked.
    let ft = row_of("finetune *");
    assert_eq!((ft[1].as_str(), ft[11].as_str()), ("1.50", "2 (with other cells)"), "{rt}");
    assert_eq!(row_of("bioslam/no-rex")[11], "2 alone", "{rt}");
    let svg = svg_texts(&run.join("figures/runtime.svg"));
    assert!(
        svg.iter().any(|t| t == "finetune *") && svg.iter().any(|t| t.contains("* ran with other cells")),
        "{svg:?}"
    );

    // Deleting figures and reporting again recreates them byte-identical.
    let before: Vec<Vec<u8>> = ["wr_test.png", "wr_test.svg", "ablation.png"]
        .iter()
        .map(|f| std::fs::read(run.join("figures").join(f)).unwrap())
        .collect();
    for f in ["wr_test.png", "wr_test.svg", "ablation.png"] {
        std::fs::remove_file(run.join("figures").join(f)).unwrap();
    }
    report(&run).unwrap();
    for (f, b) in ["wr_test.png", "wr_test.svg", "ablation.png"].iter().zip(before) {
        assert!(std::fs::read(run.join("figures").join(f)).unwrap() == b, "{f} changed");
    }
}

#[test]
fn report_refuses_bad_run_directories_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let e = report(dir.path()).unwrap_err().to_string();
    assert!(e.contains("run.toml"), "{e}");

    let run = dir.path().join("run");
    copy_dir(&fixture(), &run);
    let text = std::fs::read_to_string(run.join("run.toml")).unwrap();
    std::fs::write(run.join("run.toml"), text.replace("status = \"complete\"", "status = \"running\"")).unwrap();
    let e = report(&run).unwrap_err().to_string();
    assert!(e.contains("not complete") && e.contains("--resume"), "{e}");
    std::fs::write(run.join("run.toml"), &text).unwrap();

    let curves = std::fs::read_to_string(run.join("curves.csv")).unwrap();
    std::fs::write(run.join("curves.csv"), format!("{curves}finetune,default,0,1\n")).unwrap();
    let e = report(&run).unwrap_err().to_string();
    assert!(e.contains("curves.csv") && e.contains("row"), "{e}");
    // Nothing was drawn from the broken directory.
    assert!(!run.join("report.md").exists());
}

/// The cross-protocol table: the fixture's bioslam mean final WR over domains per seed is
/// (0.60 + 0.80)/2 = 0.70 and (0.70 + 0.90)/2 = 0.80 → 0.750 ± 0.071; its recall@1 equals
/// its WR by construction (make_report_run.py), so the same.
#[test]
fn compare_tabulates_methods_against_protocols() {
    let dir = tempfile::tempdir().unwrap();
    let s = lifelong_bench::report::compare(&[fixture()], dir.path()).unwrap();
    let row = s.table.lines().find(|l| l.starts_with("| bioslam |")).unwrap();
    assert_eq!(row, "| bioslam | 0.750 ± 0.071 | 0.750 ± 0.071 |", "{}", s.table);
    let md = std::fs::read_to_string(dir.path().join("compare.md")).unwrap();
    assert!(md.contains("synthetic data") && md.contains("fixture mean WR"), "{md}");
    assert!(std::fs::read_to_string(dir.path().join("compare.tex")).unwrap().contains("0.750 $\\pm$ 0.071"));
}

/// report.md names the build that computed the results, and says so in bold when an
/// aggregate merged runs of different builds (each counted once, nested aggregates
/// included).
#[test]
fn report_names_the_builds_that_computed_the_results() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    copy_dir(&fixture(), &run);
    report(&run).unwrap();
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("Computed by the build of git revision `fixture`."), "{md}");
    assert!(!md.contains("different builds"));

    let text = std::fs::read_to_string(run.join("run.toml")).unwrap();
    let merged = format!(
        "{}\n[[sources]]\nid = \"a\"\ngit_revision = \"3b02ee7f87b0712e\"\n\n[[sources]]\nid = \"b\"\n\
         git_revision = \"0330fb3aaaaaaaaa\"\n\n[[sources]]\nid = \"c\"\ngit_revision = \"3b02ee7f87b0712e\"\n\n\
         [[sources]]\nid = \"nested\"\ngit_revisions = [\"0330fb3aaaaaaaaa\", \"ecc04acbbbbbbbbb\"]\n",
        text.replace("git_revision = \"fixture\"\n", "")
    );
    std::fs::write(run.join("run.toml"), merged).unwrap();
    let rec = lifelong_bench::rundir::RunRecord::load(&run).unwrap();
    assert_eq!(rec.sources, 4);
    assert_eq!(rec.revisions, ["3b02ee7f87b0712e", "0330fb3aaaaaaaaa", "ecc04acbbbbbbbbb"]);
    report(&run).unwrap();
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("**Computed by 3 different builds** (git revisions `3b02ee7`, `0330fb3`, `ecc04ac`;"), "{md}");
    assert!(!md.contains("Computed by the build of"));
}

/// A run on a real dataset is labelled real (the header and every figure title), and the
/// protocol's `not_run` methods are listed with their reasons; the fixture as it is stays
/// labelled synthetic and lists none.
#[test]
fn report_labels_real_data_real_and_lists_the_methods_not_run() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    copy_dir(&fixture(), &run);
    report(&run).unwrap();
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("**Synthetic data**") && !md.contains("Real data") && !md.contains("Not run"), "{md}");
    let text = std::fs::read_to_string(run.join("run.toml")).unwrap();
    let text = text.replace("kind = \"toy-city\"", "kind = \"nordland\"").replace(
        "description = \"hand-made\"\n",
        "description = \"hand-made\"\nnot_run = { scan-context = \"LiDAR only\" }\n",
    );
    std::fs::write(run.join("run.toml"), text).unwrap();
    report(&run).unwrap();
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("**Real data**: dataset `toy-city-small`, read from disk in the `nordland` layout"), "{md}");
    assert!(!md.contains("Synthetic data") && !md.contains("(synthetic)"), "{md}");
    assert!(md.contains("Not run on this protocol: `scan-context` (LiDAR only)."), "{md}");
    let titles = svg_texts(&run.join("figures/wr_test.svg"));
    assert!(titles.iter().any(|t| t.contains("(real)")), "{titles:?}");
}

/// `tables/controls.md` on the fixture with a `joint` and a `raw` cell added by hand:
/// joint's ACC 0.9 / 0.7 against every other cell (2 seeds: inconclusive; joint −
/// finetune 0.30 and 0.05, mean 0.175), and right after each domain every training cell
/// against raw's 0.70 (d1) and 0.80 (d2): equal counts as met, bioslam/no-rex's 0.75 on d2
/// of seed 0 is the one pair below; raw itself reports no loss and is not judged.
#[test]
fn report_judges_the_controls_by_hand() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    copy_dir(&fixture(), &run);
    report(&run).unwrap();
    assert!(!run.join("tables/controls.md").exists(), "no joint and no raw: no controls table");

    let append = |file: &str, text: &str| {
        let old = std::fs::read_to_string(run.join(file)).unwrap();
        std::fs::write(run.join(file), format!("{old}{text}")).unwrap();
    };
    for kind in ["joint", "raw"] {
        append(
            "run.toml",
            &format!("\n[[protocol.methods]]\nlabel = \"{kind}\"\nkind = \"{kind}\"\nvariant = \"default\"\n"),
        );
    }
    let mut r = String::new();
    let mut cm = String::new();
    let mut train = String::new();
    for seed in [0, 1] {
        for (m, d1, d2, acc) in [("joint", 0.9, 0.9, [0.9, 0.7][seed]), ("raw", 0.7, 0.8, 0.5)] {
            r.push_str(&format!("{m},default,{seed},test,d1,d1,{d1}\n{m},default,{seed},test,d2,d2,{d2}\n"));
            r.push_str(&format!("{m},default,{seed},test,d1,d2,0.1\n{m},default,{seed},test,d2,d1,0.2\n"));
            cm.push_str(&format!("{m},default,{seed},test,acc,{acc}\n"));
            let loss = if m == "joint" { "0.5" } else { "" };
            train.push_str(&format!("{m},default,{seed},1,0,d1,{loss},30\n"));
        }
    }
    append("r_matrix.csv", &r);
    append("continual_metrics.csv", &cm);
    append("train.csv", &train);
    report(&run).unwrap();
    let t = std::fs::read_to_string(run.join("tables/controls.md")).unwrap();
    assert!(run.join("tables/controls.tex").exists());
    let row = |control: &str, cell: &str| -> Vec<String> {
        let l = t
            .lines()
            .find(|l| l.starts_with(&format!("| {control} | {cell} |")))
            .unwrap_or_else(|| panic!("{control} / {cell}: {t}"));
        l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect()
    };
    let ft = row("joint is an upper bound", "finetune");
    assert_eq!(ft[3..6], ["0, 1", "0.900, 0.700 vs 0.600, 0.650", "0.175"], "{ft:?}");
    assert_eq!(ft[7], "inconclusive (2 seeds)");
    assert_eq!(row("joint is an upper bound", "raw")[5], "0.300");
    assert!(!t.contains("| joint is an upper bound | joint |"));
    let learns = |cell: &str| row("learns what it is shown", cell)[7].clone();
    assert_eq!(learns("finetune"), "met: 4 of 4 pairs at or above raw");
    assert_eq!(learns("bioslam"), "met: 4 of 4 pairs at or above raw");
    assert_eq!(learns("joint"), "met: 4 of 4 pairs at or above raw");
    assert_eq!(learns("bioslam/no-rex"), "not met: 3 of 4 pairs at or above raw (below: d2, seed 0: 0.750 vs 0.800)");
    assert_eq!(row("learns what it is shown", "finetune")[4], "d1 0.705 vs 0.700; d2 0.800 vs 0.800");
    assert!(!t.contains("| learns what it is shown | raw |"));
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("([Markdown](tables/controls.md)"), "{md}");
}
