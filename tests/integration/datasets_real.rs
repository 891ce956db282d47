//! The real-dataset loaders on miniature datasets written in the published layouts
//! (`datasets::miniature`): structure, positions, positives, projection of loaded clouds,
//! the frame cache, and every kind of bad input through the loaders.
use lifelong_bench::data::{Dataset, FrameId, Split, VisitRole};
use lifelong_bench::datasets::{miniature, DatasetsFile, OpenMode};
use lifelong_bench::formats::{self, kitti};
use lifelong_bench::projection::Projection;
use std::path::{Path, PathBuf};
use std::process::Command;

fn mini() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    miniature::write_all(dir.path()).unwrap();
    let toml = dir.path().join("datasets.toml");
    (dir, toml)
}

fn open(toml: &Path, name: &str) -> lifelong_bench::error::Result<Box<dyn Dataset>> {
    DatasetsFile::load(toml).unwrap().open_with(name, OpenMode::Prepare { quiet: true })
}

/// The error of opening `name`, as text.
fn open_err(toml: &Path, name: &str) -> String {
    match open(toml, name) {
        Ok(_) => panic!("{name} opened"),
        Err(e) => e.to_string(),
    }
}

fn set(toml: &Path, name: &str, key: &str, value: &str) -> PathBuf {
    let s = std::fs::read_to_string(toml).unwrap();
    let s = s.replace(&format!("[{name}]\n"), &format!("[{name}]\n{key} = {value}\n"));
    let out = toml.with_file_name(format!("datasets-{name}-{key}.toml"));
    std::fs::write(&out, s).unwrap();
    out
}

#[test]
fn image_pairs_positives_are_gt_csv() {
    let (_d, toml) = mini();
    let ds = open(&toml, "image-pairs").unwrap();
    assert_eq!(ds.frame_shape().height, 64);
    let t: Vec<_> = ds.trajectories().iter().map(|t| (t.name.clone(), t.split)).collect();
    assert_eq!(t, vec![("pairs-train".into(), Split::Train), ("pairs-test".into(), Split::Test)]);
    let test = &ds.trajectories()[1];
    let refs = test.frames_with_role(VisitRole::Reference);
    let qs = test.frames_with_role(VisitRole::Query);
    assert_eq!((refs.len(), qs.len()), (6, 6));
    // gt.csv: q_i matches r_i and r_{i+1}; the test split holds r006..r011 and q006..q011.
    let pos = ds.positives(&qs, &refs, 3.0);
    let want: Vec<Vec<u32>> = (0..6).map(|i| if i < 5 { vec![i, i + 1] } else { vec![i] }).collect();
    assert_eq!(pos, want);
    // native_size: the files are 32 × 64.
    let ds = open(&set(&toml, "image-pairs", "native_size", "true"), "image-pairs").unwrap();
    let s = ds.frame_shape();
    assert_eq!((s.channels, s.height, s.width), (3, 32, 64));
    let f = ds.load_frame(FrameId(0)).unwrap();
    let img = image::open(_d.path().join("image-pairs/ref/r000.png")).unwrap().to_luma8();
    assert!((f.at(1, 10, 20) - img.get_pixel(20, 10).0[0] as f32 / 255.0).abs() < 1e-6, "native pixels kept");
}

#[test]
fn nordland_sections_runs_guards_and_tunnels() {
    let (_d, toml) = mini();
    let ds = open(&toml, "nordland").unwrap();
    let names: Vec<_> = ds.domains().iter().map(|d| (d.name.clone(), d.modality.clone())).collect();
    let want: Vec<_> = (1..=4).map(|k| (format!("section{k}"), "rgb".to_string())).collect();
    assert_eq!(names, want);
    // 72 places: 4 sections of 18, 3 runs of 6 each, run 3 test, 1 place dropped at each
    // end of a run: run b of section k keeps places 18k + 6b + 1 ..= 18k + 6b + 4, and the
    // tunnel places 8 and 9 (section 1, run 2) are dropped.
    let t = ds.trajectories();
    assert_eq!(t.len(), 12);
    for (j, tr) in t.iter().enumerate() {
        let (k, b) = (j / 3, j % 3);
        assert_eq!(tr.name, format!("section{}-run{}", k + 1, b + 1));
        assert_eq!(tr.domain, format!("section{}", k + 1));
        assert_eq!(tr.split, if b == 2 { Split::Test } else { Split::Train });
        let mut want: Vec<usize> = (18 * k + 6 * b + 1..=18 * k + 6 * b + 4).collect();
        want.retain(|i| !miniature::NORDLAND_TUNNEL.contains(i));
        for role in [VisitRole::Reference, VisitRole::Query] {
            let at: Vec<usize> =
                tr.frames_with_role(role).iter().map(|f| ds.metas()[f.0 as usize].position[0] as usize).collect();
            assert_eq!(at, want, "{} {role:?}", tr.name);
        }
    }
    assert!(ds.metas().iter().all(|m| m.position[1] == 0.0 && m.position[2] == 0.0));
    // No kept test place is within 2 places of a kept train place (2·guard + 1 = 3).
    let xs = |s: Split| -> Vec<f64> {
        t.iter()
            .filter(|tr| tr.split == s)
            .flat_map(|tr| tr.frames_with_role(VisitRole::Reference))
            .map(|f| ds.metas()[f.0 as usize].position[0])
            .collect()
    };
    let (train, test) = (xs(Split::Train), xs(Split::Test));
    let gap = test.iter().flat_map(|a| train.iter().map(move |b| (a - b).abs())).fold(f64::INFINITY, f64::min);
    assert_eq!(gap, 3.0);
    // Positives by radius along the route: a winter frame's own place, then its neighbours.
    let test1 = &t[2];
    let (refs, qs) = (test1.frames_with_role(VisitRole::Reference), test1.frames_with_role(VisitRole::Query));
    assert_eq!(ds.positives(&qs, &refs, 0.5), vec![vec![0], vec![1], vec![2], vec![3]]);
    assert_eq!(ds.positives(&qs, &refs, 1.5), vec![vec![0, 1], vec![0, 1, 2], vec![1, 2, 3], vec![2, 3]]);
    // The seasons differ; frames are resampled to the default 64 × 64.
    let s = ds.frame_shape();
    assert_eq!((s.channels, s.height, s.width), (3, 64, 64));
    let (a, b) = (ds.load_frame(refs[0]).unwrap(), ds.load_frame(qs[0]).unwrap());
    assert!((a.at(0, 10, 10) - b.at(0, 10, 10)).abs() > 0.05, "summer and winter frames differ");
    // dark_threshold = 0 keeps the tunnels.
    let keep = open(&set(&toml, "nordland", "dark_threshold", "0.0"), "nordland").unwrap();
    assert_eq!(keep.trajectories()[1].frames_with_role(VisitRole::Query).len(), 4);
    assert_eq!(keep.metas().len(), ds.metas().len() + 4);
    let file = DatasetsFile::load(&toml).unwrap();
    let real = file.open_real("nordland").unwrap();
    assert!(real.problems().iter().any(|p| p.contains("2 of 72 places dropped as tunnels")), "{:?}", real.problems());
}

#[test]
fn nordland_bad_input_names_the_folder_or_file() {
    let (d, toml) = mini();
    let root = d.path().join("nordland");
    // Reference and query the same season; too many runs for the places.
    assert!(open_err(&set(&toml, "nordland", "query", "\"summer\""), "nordland").contains("both `summer`"));
    let e = open_err(&set(&toml, "nordland", "sections", "30"), "nordland");
    assert!(e.contains("72 places cannot make 30 sections"), "{e}");
    assert!(open_err(&set(&toml, "nordland", "no_such_key", "1"), "nordland").contains("no_such_key"));
    // A summer file with no winter twin.
    std::fs::copy(root.join("summer/images-00010.png"), root.join("summer/images-99990.png")).unwrap();
    let e = open_err(&toml, "nordland");
    assert!(
        e.contains("images-99990.png") && e.contains("winter") && e.contains("skip_bad") && e.contains("`nordland`"),
        "{e}"
    );
    let skip = set(&toml, "nordland", "skip_bad", "true");
    let ds = DatasetsFile::load(&skip).unwrap().open_real("nordland").unwrap();
    assert!(ds.problems().iter().any(|p| p.contains("images-99990.png")), "{:?}", ds.problems());
    std::fs::remove_file(root.join("summer/images-99990.png")).unwrap();
    // A winter image that does not decode (place 2, kept: section 1, run 1).
    std::fs::write(root.join("winter/images-00030.png"), b"not a png").unwrap();
    let e = open_err(&toml, "nordland");
    assert!(e.contains("winter/images-00030.png") && e.contains("not a readable image"), "{e}");
    let ds = open(&skip, "nordland").unwrap();
    assert_eq!(ds.trajectories()[0].frames_with_role(VisitRole::Query).len(), 3, "the bad place is left out");
    // A season folder that is missing.
    std::fs::remove_dir_all(root.join("winter")).unwrap();
    let e = open_err(&toml, "nordland");
    assert!(e.contains("winter is missing"), "{e}");
}

#[test]
fn validate_takes_the_datasets_file_as_run_does() {
    let (d, toml) = mini();
    let validate = |extra: &[&std::ffi::OsStr]| {
        Command::new(env!("CARGO_BIN_EXE_bench"))
            .args(["validate", "protocols/nordland.toml"])
            .args(extra)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap()
    };
    let o = validate(&["--datasets".as_ref(), toml.as_os_str()]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(s.contains("section1 → section2 → section3 → section4 → 8 segments"), "{s}");
    assert!(s.contains("14 method variants × 3 seeds") && s.contains("8 segments × 20 epochs"), "{s}");
    // A datasets file whose entry points at no data: the error names the missing folder.
    let empty = d.path().join("empty.toml");
    std::fs::write(&empty, "[nordland]\nkind = \"nordland\"\nroot = \"nowhere\"\n").unwrap();
    let o = validate(&["--datasets".as_ref(), empty.as_os_str()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("nowhere") && e.contains("summer is missing"), "{e}");
}

#[test]
fn kitti_revisits_positions_and_projection() {
    let (d, toml) = mini();
    let ds = open(&toml, "kitti").unwrap();
    let names: Vec<String> = ds.domains().into_iter().map(|d| d.name).collect();
    assert_eq!(names, ["00", "02", "05", "08"]);
    let t = &ds.trajectories()[0];
    assert_eq!((t.name.as_str(), t.split), ("00-train", Split::Train));
    // Out along y = 0 (12 s), back along y = 1: the first way-back frames within 3 m of an
    // out frame at least 4 s older are queries.
    let qs = t.frames_with_role(VisitRole::Query);
    assert!(!qs.is_empty() && qs.len() < 6, "{} queries", qs.len());
    for &q in &qs {
        let m = ds.meta(q);
        assert!((m.position[1] - 1.0).abs() < 1e-9, "queries are on the way back (y = 1): {:?}", m.position);
        assert!((m.position[2]).abs() < 1e-9, "z-up world: the street is at z = 0");
    }
    // Loader positions: the z-up velodyne poses the miniature writer started from.
    let first = ds.meta(FrameId(0));
    assert!((first.position[0] + 10.0).abs() < 1e-9 && first.position[1].abs() < 1e-9, "{:?}", first.position);
    assert!(first.yaw.abs() < 1e-9);
    // The projection of a loaded cloud equals the projection of the same points given directly.
    let bin = d.path().join("kitti/sequences/00/velodyne/000000.bin");
    let cloud = kitti::read_bin(&bin, &std::fs::read(&bin).unwrap()).unwrap();
    assert_eq!(ds.load_frame(FrameId(0)).unwrap().data, Projection::default().project(&cloud.points, 3));
}

#[test]
fn alita_crops_equal_the_points_moved_into_the_sensor_frame() {
    let (_d, toml) = mini();
    let ds = open(&toml, "alita-urban").unwrap();
    let names: Vec<String> = ds.domains().into_iter().map(|d| d.name).collect();
    assert_eq!(names, ["area1", "area2", "area3"]);
    let world = miniature::world_points(21, 30, 60.0);
    let poses = miniature::line_poses(10, 4.0, 0.0, false);
    let want = Projection::default().project(&miniature::local_cloud(&world, &poses[3], 50.0).points, 3);
    let id = ds.trajectories()[0].visits[0].frames[3];
    let got = ds.load_frame(id).unwrap().data;
    let diff = got.iter().zip(&want).filter(|(a, b)| (*a - *b).abs() > 1e-5).count();
    assert!(diff <= 2, "{diff} pixels differ (f32 rounding of the map ↔ pose transform may flip a border pixel)");
    let ds = open(&toml, "alita-campus").unwrap();
    let lidar: Vec<_> = ds.trajectories().iter().filter(|t| t.domain == "lidar").collect();
    assert_eq!(lidar[0].visits.len(), 8);
    assert_eq!(ds.trajectories().iter().find(|t| t.domain == "night").unwrap().visits.len(), 4);
    // Lidar frames of visit 5 (night_forward_2, its own map frame shifted by (25, −15) m) sit
    // at their inter pose (the route frame), and their crop equals the route-frame cloud.
    let t = lidar[0];
    let id = t.visits[5].frames[2];
    let inter = miniature::line_poses(10, 4.0, 0.6, false)[2];
    assert!((ds.meta(id).position[0] - inter.translation[0]).abs() < 1e-9);
    let want = Projection::default()
        .project(&miniature::local_cloud(&miniature::world_points(41, 30, 60.0), &inter, 50.0).points, 3);
    let got = ds.load_frame(id).unwrap().data;
    let diff = got.iter().zip(&want).filter(|(a, b)| (*a - *b).abs() > 1e-4).count();
    assert!(diff <= 6, "{diff} pixels differ");
}

#[test]
fn gpr_train_and_validation_split() {
    let (_d, toml) = mini();
    let ds = open(&toml, "gpr").unwrap();
    let t: Vec<_> = ds.trajectories().iter().map(|t| (t.name.as_str(), t.split, t.visits.len())).collect();
    assert_eq!(
        t,
        vec![("train-round1", Split::Train, 1), ("train-round2", Split::Train, 1), ("val_1", Split::Test, 3)]
    );
    let v = &ds.trajectories()[2];
    let (refs, qs) = (v.frames_with_role(VisitRole::Reference), v.frames_with_role(VisitRole::Query));
    let pos = ds.positives(&qs, &refs, 3.0);
    assert!(pos.iter().all(|p| p.len() == 1), "each query submap has its database submap within 3 m");
}

#[test]
fn second_load_reads_the_cache() {
    let (d, toml) = mini();
    let ds = open(&toml, "gpr").unwrap();
    let cache = d.path().join(".cache/frames/gpr");
    let files: Vec<_> = std::fs::read_dir(&cache).unwrap().collect();
    assert_eq!(files.len(), ds.metas().len() + 2, "preparing cached every frame (+ hashes.tsv and .lock)");
    // Overwrite every cached frame with 0.5: a load that re-projected would not see it.
    for f in std::fs::read_dir(&cache).unwrap() {
        let p = f.unwrap().path();
        if p.extension().is_none_or(|e| e != "f32") {
            continue;
        }
        let n = std::fs::metadata(&p).unwrap().len() as usize / 4;
        std::fs::write(&p, std::iter::repeat_n(0.5f32.to_le_bytes(), n).flatten().collect::<Vec<u8>>()).unwrap();
    }
    let ds = open(&toml, "gpr").unwrap();
    assert!(ds.load_frame(FrameId(7)).unwrap().data.iter().all(|&v| v == 0.5));
    // A changed projection parameter is another key: re-projected.
    let ds = open(&set(&toml, "gpr", "max_range_m", "20.0"), "gpr").unwrap();
    assert!(ds.load_frame(FrameId(7)).unwrap().data.iter().any(|&v| v != 0.5));
    let ds = open(&toml, "gpr").unwrap();
    // With the hash index, a cached frame's source is not even read: a file made unreadable
    // (same size and time) still loads from the cache.
    let src = d.path().join("gpr/train/round1/000008.pcd");
    let mtime = std::fs::metadata(&src).unwrap().modified().unwrap();
    let len = std::fs::metadata(&src).unwrap().len();
    std::fs::write(&src, vec![b'#'; len as usize]).unwrap();
    std::fs::File::options().write(true).open(&src).unwrap().set_modified(mtime).unwrap();
    assert!(ds.load_frame(FrameId(7)).unwrap().data.iter().all(|&v| v == 0.5), "frame 7 is round1/000008.pcd");
    // A changed file (new modification time) is hashed again: its old frame is not used.
    std::fs::File::options()
        .write(true)
        .open(&src)
        .unwrap()
        .set_modified(mtime + std::time::Duration::from_secs(5))
        .unwrap();
    let e = ds.load_frame(FrameId(7)).unwrap_err().to_string();
    assert!(e.contains("000008.pcd"), "{e}");
}

#[test]
fn processes_preparing_one_entry_at_once_project_it_once() {
    let (_d, toml) = mini();
    let file = DatasetsFile::load(&toml).unwrap();
    let start = std::sync::Barrier::new(2);
    let made: Vec<(usize, usize)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|_| {
                s.spawn(|| {
                    // A pool of its own, as another process would have (the global pool
                    // would run the two scans one after the other).
                    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
                    let ds = file.open_real("gpr").unwrap();
                    start.wait();
                    let ds = pool.install(|| ds.prepare(false)).unwrap();
                    (ds.frames_made(), ds.metas().len())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    // One of the two projects every frame; the other waits for its lock and reads its cache.
    let frames = made[0].1;
    assert!(frames > 0);
    let mut counts: Vec<usize> = made.iter().map(|m| m.0).collect();
    counts.sort();
    assert_eq!(counts, vec![0, frames], "frames made by each of the two: {made:?}");
}

#[test]
fn bad_files_name_the_file_and_the_entry_or_are_skipped() {
    let (d, toml) = mini();
    // Truncated PCD in a GPR training folder.
    let bad = d.path().join("gpr/train/round1/000003.pcd");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() - 10]).unwrap();
    let e = open_err(&toml, "gpr");
    assert!(
        e.contains("000003.pcd") && e.contains("truncated") && e.contains("`gpr`") && e.contains("skip_bad"),
        "{e}"
    );
    let skip = set(&toml, "gpr", "skip_bad", "true");
    let file = DatasetsFile::load(&skip).unwrap();
    let ds = file.open_real("gpr").unwrap().prepare(false).unwrap();
    assert_eq!(ds.metas().len(), 59, "one frame left out");
    assert!(ds.problems().iter().any(|p| p.contains("000003.pcd")), "{:?}", ds.problems());
    // An empty cloud is a bad frame too.
    std::fs::write(&bad, formats::pcd::write(&Default::default(), formats::pcd::Encoding::Binary)).unwrap();
    assert!(open_err(&toml, "gpr").contains("empty point cloud"));
    // A pose NPY of the wrong shape.
    let npy = d.path().join("gpr/train/round2/poses_6d.npy");
    std::fs::write(&npy, formats::npy::write_f64(&[12, 3], &[0.0; 36], false, false, false)).unwrap();
    let e = open_err(&toml, "gpr");
    assert!(e.contains("poses_6d.npy") && e.contains("expected N×6"), "{e}");

    // An image that does not decode; a gt.csv naming a file that does not exist.
    std::fs::write(d.path().join("image-pairs/query/q004.png"), b"not a png").unwrap();
    let e = open_err(&toml, "image-pairs");
    assert!(e.contains("q004.png") && e.contains("does not decode"), "{e}");
    let gt = d.path().join("image-pairs/gt.csv");
    let s = std::fs::read_to_string(&gt).unwrap().replace("q002.png,r002.png", "q002.png,r099.png");
    std::fs::write(&gt, s).unwrap();
    let e = open_err(&toml, "image-pairs");
    assert!(e.contains("gt.csv") && e.contains("line 4") && e.contains("r099.png"), "{e}");
    let ds = open(&set(&toml, "image-pairs", "skip_bad", "true"), "image-pairs").unwrap();
    assert_eq!(ds.metas().len(), 23, "the undecodable query left out");
    // Ids renumbered, gt.csv still right: q002's bad reference r099 dropped (r003 kept),
    // q004 gone; q005's second match r006 is in the test split.
    let t = &ds.trajectories()[0];
    let (refs, qs) = (t.frames_with_role(VisitRole::Reference), t.frames_with_role(VisitRole::Query));
    assert_eq!(ds.positives(&qs, &refs, 3.0), vec![vec![0, 1], vec![1, 2], vec![3], vec![3, 4], vec![5]]);

    // A malformed poses line; a missing folder of the layout.
    let p = d.path().join("alita-urban/Traj_02/poses.csv");
    let s = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<&str> = s.lines().collect();
    lines[5] = "1016.000,3,oops";
    std::fs::write(&p, lines.join("\n")).unwrap();
    let e = open_err(&toml, "alita-urban");
    assert!(e.contains("Traj_02/poses.csv") && e.contains("line 6"), "{e}");
    std::fs::remove_dir_all(d.path().join("kitti/sequences/05")).unwrap();
    let e = open_err(&toml, "kitti");
    assert!(e.contains("sequences/05") && e.contains("does not exist") && e.contains("`kitti`"), "{e}");
    // NaN points: an error by default, dropped with non_finite = "drop".
    let nan = d.path().join("gpr/val_1/DATABASE/000001.pcd");
    let mut c = formats::pcd::read(&nan, &std::fs::read(&nan).unwrap()).unwrap();
    c.points[0] = [f32::NAN, 0.0, 0.0];
    std::fs::write(&nan, formats::pcd::write(&c, formats::pcd::Encoding::Ascii)).unwrap();
    std::fs::write(&bad, &bytes).unwrap();
    std::fs::write(&npy, formats::npy::write_f64(&[12, 6], &[0.0; 72], false, false, false)).unwrap();
    let e = open_err(&toml, "gpr");
    assert!(e.contains("DATABASE/000001.pcd") && e.contains("non-finite"), "{e}");
    assert!(open(&set(&toml, "gpr", "non_finite", "\"drop\""), "gpr").is_ok());
}

#[test]
fn every_real_data_protocol_runs_on_the_miniatures() {
    let (d, toml) = mini();
    for p in ["image-pairs", "nordland", "kitti", "gpr", "alita-city", "alita-campus"] {
        let out = d.path().join(format!("run-{p}"));
        let o = Command::new(env!("CARGO_BIN_EXE_bench"))
            .args(["run", &format!("protocols/{p}.toml"), "--datasets"])
            .arg(&toml)
            .args(["--methods", "raw,row-fft", "--seeds", "0", "--quiet", "--out"])
            .arg(&out)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{p}: {}", String::from_utf8_lossy(&o.stderr));
        let curves = std::fs::read_to_string(out.join("curves.csv")).unwrap();
        assert!(curves.lines().count() > 4, "{p}: curves.csv has rows");
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(
            md.contains("**Synthetic data**") && md.contains("miniature"),
            "{p}: a miniature's report is labelled synthetic"
        );
    }
    let o = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(["inspect", "kitti", "--datasets"])
        .arg(&toml)
        .arg("--out")
        .arg(d.path().join("inspect"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("| 00 | train | 00-train |") && text.contains("problems (0)"),
        "{text}"
    );
    assert!(d.path().join("inspect/kitti-frames.png").exists() && d.path().join("inspect/kitti-map.png").exists());
}
