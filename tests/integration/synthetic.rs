//! The synthetic worlds: determinism, geometry of revisits, sensors, and the cache.
use lifelong_bench::data::{Dataset, FrameId, Split, VisitRole};
use lifelong_bench::datasets::DatasetsFile;
use lifelong_bench::synthetic::cache;
use lifelong_bench::synthetic::dataset::{Sensor, SyntheticDataset};
use lifelong_bench::synthetic::sensors::Lighting;
use std::path::Path;

const TINY: &str = r#"
[tiny-city]
kind = "synthetic-city"
scale = 0.15
frames_per_visit = 12
height = 32
width = 32
cache_dir = "cache"
lidar = { beams = 32, azimuth_steps = 256 }

[tiny-campus]
kind = "synthetic-campus"
scale = 0.15
frames_per_visit = 8
height = 32
width = 32
cache_dir = "cache"
lidar = { beams = 32, azimuth_steps = 256 }
"#;

fn open(dir: &Path, name: &str) -> SyntheticDataset {
    let path = dir.join("datasets.toml");
    if !path.exists() {
        std::fs::write(&path, TINY).unwrap();
    }
    DatasetsFile::load(&path).unwrap().open_synthetic(name).unwrap()
}

#[test]
fn frames_are_pure_functions_of_the_seed_and_keys() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (open(dir.path(), "tiny-city"), open(dir.path(), "tiny-city"));
    assert_eq!(a.manifest_hash(), b.manifest_hash());
    for id in [0u32, 7, 100, a.metas().len() as u32 - 1] {
        let (x, y) = (a.render(FrameId(id)).unwrap(), b.render(FrameId(id)).unwrap());
        assert!(x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()), "frame {id} differs between two opens");
        assert!(x.iter().any(|&v| v > 0.0) && x.iter().all(|v| (0.0..=1.0).contains(v)));
    }
    // Rendering a frame alone or after others gives the same bytes (no hidden state).
    let late = a.render(FrameId(7)).unwrap();
    assert_eq!(late, b.render(FrameId(7)).unwrap());
    // Another seed is another world.
    let path = dir.path().join("datasets.toml");
    let mut file = DatasetsFile::load(&path).unwrap();
    file.set("tiny-city", "seed", toml::Value::Integer(99)).unwrap();
    let c = file.open_synthetic("tiny-city").unwrap();
    assert_ne!(c.render(FrameId(7)).unwrap(), a.render(FrameId(7)).unwrap());
}

#[test]
fn the_three_city_areas_have_train_and_test_trajectories_with_revisits() {
    let dir = tempfile::tempdir().unwrap();
    let ds = open(dir.path(), "tiny-city");
    let names: Vec<String> = ds.domains().into_iter().map(|d| d.name).collect();
    assert_eq!(names, vec!["area1", "area2", "area3"]);
    for d in &names {
        let trajs: Vec<_> = ds.trajectories().iter().filter(|t| &t.domain == d).collect();
        assert!(trajs.iter().any(|t| t.split == Split::Train) && trajs.iter().any(|t| t.split == Split::Test));
        for t in trajs {
            assert_eq!(t.visits.iter().filter(|v| v.role == VisitRole::Reference).count(), 1);
            assert!(t.visits.len() >= 2);
        }
    }
}

/// Column shift s (0..W) that best aligns `b` to `a` (sum of squared differences).
fn best_shift(a: &[f32], b: &[f32], h: usize, w: usize) -> usize {
    (0..w)
        .min_by(|&s, &t| {
            let cost = |s: usize| -> f64 {
                (0..h)
                    .flat_map(|y| (0..w).map(move |x| (y, x)))
                    .map(|(y, x)| (a[y * w + (x + s) % w] - b[y * w + x]) as f64)
                    .map(|d| d * d)
                    .sum()
            };
            cost(s).total_cmp(&cost(t))
        })
        .unwrap()
}

#[test]
fn a_reversed_revisit_is_close_to_a_half_turn_column_shift() {
    let dir = tempfile::tempdir().unwrap();
    let ds = open(dir.path(), "tiny-city");
    let (h, w) = (32, 32);
    let mut shifts = Vec::new();
    for t in ds.trajectories() {
        let refs = t.frames_with_role(VisitRole::Reference);
        // Visit 2 of a City trajectory drives the route backwards.
        let Some(rev) = t.visits.iter().find(|v| v.visit == 2) else { continue };
        for &q in rev.frames.iter().skip(2).take(rev.frames.len() - 4) {
            let r = *refs
                .iter()
                .min_by(|a, b| ds.meta(**a).distance(ds.meta(q)).total_cmp(&ds.meta(**b).distance(ds.meta(q))))
                .unwrap();
            let dyaw = (ds.meta(q).yaw - ds.meta(r).yaw).rem_euclid(std::f64::consts::TAU);
            if ds.meta(q).distance(ds.meta(r)) < 3.0 && (dyaw - std::f64::consts::PI).abs() < 0.1 {
                shifts.push(best_shift(&ds.render(r).unwrap()[..h * w], &ds.render(q).unwrap()[..h * w], h, w));
            }
        }
    }
    assert!(shifts.len() >= 10, "too few reversed pairs: {}", shifts.len());
    let near_half = shifts.iter().filter(|&&s| (s as i64 - 16).abs() <= 2).count();
    assert!(
        near_half * 10 >= shifts.len() * 7,
        "most reversed revisits should align by a half-turn shift (16 of 32 columns): {shifts:?}"
    );
}

#[test]
fn day_and_night_differ_but_the_lidar_of_a_pose_is_the_same_in_every_domain() {
    let dir = tempfile::tempdir().unwrap();
    let ds = open(dir.path(), "tiny-campus");
    let find = |traj: &str, visit: u32, index: u32| {
        ds.metas().iter().find(|m| m.trajectory == traj && m.visit == visit && m.index == index).map(|m| m.id).unwrap()
    };
    let (lidar, day) = (find("lidar-route00", 1, 3), find("day-route00", 1, 3));
    assert_eq!(ds.meta(lidar).position, ds.meta(day).position);
    // The LiDAR of the day frame's pose and visit is the lidar domain's frame, bit for bit.
    assert_eq!(ds.lidar_points(day), ds.lidar_points(lidar));
    assert_eq!(ds.render_with(day, Some(Sensor::Lidar)).unwrap(), ds.render(lidar).unwrap());
    // The fast LiDAR path equals projecting the point cloud through the shared projection.
    let projected = ds.projection().project(&ds.lidar_points(lidar), 3);
    let fast = ds.render(lidar).unwrap();
    let same = projected.iter().zip(&fast).filter(|(a, b)| (*a - *b).abs() < 1e-6).count();
    assert!(same as f64 >= 0.999 * fast.len() as f64, "{same} of {} pixels agree", fast.len());
    // Day and night renderings of the same pose differ, and night is darker.
    let d = ds.render(day).unwrap();
    let n = ds.render_with(day, Some(Sensor::Camera(Lighting::Night { windows_key: 1 }))).unwrap();
    let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
    assert!(mean(&d) > mean(&n) + 0.1, "day {} vs night {}", mean(&d), mean(&n));
    let diff = d.iter().zip(&n).map(|(a, b)| (a - b).abs() as f64).sum::<f64>() / d.len() as f64;
    assert!(diff > 0.1, "mean absolute difference {diff}");
    // Every campus domain has the 8-visit structure: lidar 8, day 4, night 4 visits per route.
    for (prefix, visits) in [("lidar", 8), ("day", 4), ("night", 4)] {
        let t = ds.trajectories().iter().find(|t| t.name == format!("{prefix}-route00")).unwrap();
        assert_eq!(t.visits.len(), visits);
    }
}

#[test]
fn a_corrupt_truncated_or_stale_cache_is_rendered_again_never_read() {
    let dir = tempfile::tempdir().unwrap();
    let mut ds = open(dir.path(), "tiny-city");
    let first = cache::ensure(&mut ds, true).unwrap();
    assert_eq!(first.files_rendered, first.files_total);
    let cdir = first.dir.clone();
    let id = FrameId(5);
    let expected = ds.render(id).unwrap();
    assert_eq!(ds.load_frame(id).unwrap().data, expected, "cached frames equal rendered ones");

    // Second open: everything intact, nothing rendered.
    let mut again = open(dir.path(), "tiny-city");
    assert_eq!(cache::ensure(&mut again, true).unwrap().files_rendered, 0);

    // Truncate one file and flip a byte of another.
    let files = ds.visit_files();
    let (a, b) = (cdir.join(&files[0].0), cdir.join(&files[1].0));
    let bytes = std::fs::read(&a).unwrap();
    std::fs::write(&a, &bytes[..bytes.len() / 2]).unwrap();
    let mut bytes = std::fs::read(&b).unwrap();
    bytes[100] ^= 0x55;
    std::fs::write(&b, &bytes).unwrap();
    let mut repaired = open(dir.path(), "tiny-city");
    let report = cache::ensure(&mut repaired, true).unwrap();
    assert_eq!(report.files_rendered, 2);
    assert_eq!(report.repaired.len(), 2, "{report}");
    assert_eq!(repaired.load_frame(id).unwrap().data, expected);
    for &fid in &files[1].1 {
        assert_eq!(repaired.load_frame(fid).unwrap().data, repaired.render(fid).unwrap());
    }

    // A manifest from another generator version: every file is rendered again.
    let manifest = cdir.join("manifest.json");
    let version = lifelong_bench::synthetic::dataset::GENERATOR_VERSION;
    let text = std::fs::read_to_string(&manifest)
        .unwrap()
        .replace(&format!("\"generator_version\": {version}"), &format!("\"generator_version\": {}", version + 1));
    assert!(text.contains(&format!("\"generator_version\": {}", version + 1)), "the manifest names its version");
    std::fs::write(&manifest, text).unwrap();
    let mut stale = open(dir.path(), "tiny-city");
    let report = cache::ensure(&mut stale, true).unwrap();
    assert_eq!(report.files_rendered, report.files_total);
}

/// Where the bar cannot draw (stderr a pipe: nohup, a batch job), `bench gen` and `bench
/// run` say what they render, with the number of frames, and say nothing once it is cached.
#[test]
fn rendering_into_a_log_is_announced_with_its_frames_and_only_once() {
    let dir = tempfile::tempdir().unwrap();
    let ds = open(dir.path(), "tiny-city");
    let frames: usize = ds.visit_files().iter().map(|(_, ids)| ids.len()).sum();
    let gen = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_bench"))
            .args(["gen", "tiny-city", "--datasets"])
            .arg(dir.path().join("datasets.toml"))
            .output()
            .unwrap()
    };
    let first = gen();
    let err = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{err}");
    assert!(err.contains(&format!("rendering tiny-city: {frames} frames into ")), "{frames} frames expected: {err}");
    let second = gen();
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success() && !err.contains("rendering"), "{err}");
}

#[test]
fn processes_preparing_one_world_at_once_render_it_once() {
    let dir = tempfile::tempdir().unwrap();
    open(dir.path(), "tiny-city"); // writes datasets.toml before the threads read it
    let start = std::sync::Barrier::new(2);
    let reports: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|_| {
                s.spawn(|| {
                    let mut ds = open(dir.path(), "tiny-city");
                    start.wait();
                    cache::ensure(&mut ds, true).unwrap()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    // One of the two renders every file; the other waits for it and finds them intact.
    let rendered: Vec<usize> = reports.iter().map(|r| r.files_rendered).collect();
    assert_eq!(rendered.iter().sum::<usize>(), reports[0].files_total, "{rendered:?}");
    assert!(rendered.contains(&0), "{rendered:?}");
}

#[test]
fn unknown_or_non_generated_dataset_names_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    open(dir.path(), "tiny-city");
    let file = DatasetsFile::load(&dir.path().join("datasets.toml")).unwrap();
    let e = file.open_synthetic("nope").err().unwrap().to_string();
    assert!(e.contains("nope") && e.contains("tiny-city"), "{e}");
}

#[test]
fn an_unwritable_cache_directory_is_a_clear_error_and_runs_fall_back_to_rendering() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("blocker"), "a file, not a directory").unwrap();
    std::fs::write(
        dir.path().join("datasets.toml"),
        TINY.replace("cache_dir = \"cache\"", "cache_dir = \"blocker/cache\""),
    )
    .unwrap();
    let file = DatasetsFile::load(&dir.path().join("datasets.toml")).unwrap();
    let mut ds = file.open_synthetic("tiny-city").unwrap();
    let e = cache::ensure(&mut ds, true).unwrap_err().to_string();
    assert!(e.contains("cache_dir") && e.contains("blocker"), "{e}");
    // Opening for a run still works: frames are rendered on demand (a warning is printed).
    let ds = file.open_with("tiny-city", lifelong_bench::datasets::OpenMode::Prepare { quiet: true }).unwrap();
    let f = ds.load_frame(FrameId(3)).unwrap();
    assert_eq!(f.data.len(), 3 * 32 * 32);
}
