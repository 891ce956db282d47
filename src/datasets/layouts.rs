//! The published layouts of the real datasets (docs/real-data.md), read into a [`Layout`]:
//! `image-pairs`, `kitti`, `gpr`, `alita-urban`, `alita-campus`. Each function takes the
//! entry's common options and its own keys (unknown keys are errors) and returns the
//! frames with their domain, trajectory, split, visit, role, position and source.
use super::real::{list_dirs, list_files, revisit_roles, Candidate, CloudFormat, Common, GlobalMap, Layout, Source};
use crate::data::{Split, VisitRole};
use crate::formats::poses::{read_pose_csv, Rigid, StampedPose};
use crate::formats::{self, kitti, npy};
use serde::Deserialize;
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

type R<T> = std::result::Result<T, String>;

fn own<T: serde::de::DeserializeOwned>(rest: toml::Table) -> R<T> {
    rest.try_into().map_err(|e: toml::de::Error| e.message().to_string())
}

fn text(path: &Path) -> R<String> {
    let b = formats::read_file(path).map_err(|e| e.to_string())?;
    String::from_utf8(b).map_err(|_| format!("{}: not UTF-8 text", path.display()))
}

fn cand(domain: &str, trajectory: &str, split: Split, visit: u32, role: VisitRole, source: Source) -> Candidate {
    Candidate {
        domain: domain.to_string(),
        trajectory: trajectory.to_string(),
        split,
        visit,
        role,
        position: [0.0; 3],
        yaw: 0.0,
        timestamp: 0.0,
        source,
        matches: Vec::new(),
        key: String::new(),
    }
}

fn name_of(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default()
}

/// Indices of the test trajectories among `n` in a domain: the last ⌈f·n⌉ (at least one
/// when n ≥ 2, none when n = 1).
fn test_indices(n: usize, fraction: f64) -> HashSet<usize> {
    let k = if n < 2 { 0 } else { ((fraction * n as f64).ceil() as usize).clamp(1, n - 1) };
    (n - k..n).collect()
}

// ---------------------------------------------------------------------------------------
// image-pairs

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct PairsConfig {
    /// Domain name when `root` holds one layout.
    domain: String,
    /// Several domains: each is a sub-folder of `root` with its own ref/, query/, gt.csv.
    domains: Vec<String>,
    /// Share of the references (in file order) in the train trajectory; the rest are test.
    train_fraction: f64,
    /// Metres between consecutive references (positions for training-tuple mining).
    ref_spacing_m: f64,
    /// Use the images' own size when they all share one (training-free methods at full size).
    native_size: bool,
}

impl Default for PairsConfig {
    fn default() -> Self {
        PairsConfig {
            domain: "pairs".into(),
            domains: vec![],
            train_fraction: 0.5,
            ref_spacing_m: 1.0,
            native_size: false,
        }
    }
}

const IMAGE_EXTS: &[&str] = &["png", "jpg", "jpeg"];

/// `image-pairs`: `<root>/ref/*`, `<root>/query/*`, `<root>/gt.csv` (`query,refs`, refs
/// separated by `;`). References get positions `ref_spacing_m` apart in file order; a query
/// sits at its first match; evaluation positives are gt.csv's, exactly.
pub fn image_pairs(common: &mut Common, rest: toml::Table, problems: &mut Vec<String>) -> R<Layout> {
    let cfg: PairsConfig = own(rest)?;
    if !(cfg.train_fraction > 0.0 && cfg.train_fraction < 1.0) {
        return Err("train_fraction must be in (0, 1)".into());
    }
    let domains: Vec<(String, PathBuf)> = if cfg.domains.is_empty() {
        vec![(cfg.domain.clone(), common.root.clone())]
    } else {
        cfg.domains.iter().map(|d| (d.clone(), common.root.join(d))).collect()
    };
    let mut out = Vec::new();
    let mut sizes = HashSet::new();
    for (domain, dir) in &domains {
        for sub in ["ref", "query"] {
            if !dir.join(sub).is_dir() {
                return Err(format!("{} is missing (layout: ref/, query/, gt.csv)", dir.join(sub).display()));
            }
        }
        let refs = list_files(&dir.join("ref"), IMAGE_EXTS)?;
        let queries = list_files(&dir.join("query"), IMAGE_EXTS)?;
        if refs.is_empty() {
            return Err(format!("{}: no .png/.jpg images", dir.join("ref").display()));
        }
        let gt_path = dir.join("gt.csv");
        let gt_text = text(&gt_path)?;
        let ref_names: Vec<String> = refs.iter().map(|p| name_of(p)).collect();
        let ref_index: BTreeMap<&str, usize> = ref_names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
        let query_names: HashSet<String> = queries.iter().map(|p| name_of(p)).collect();
        let mut gt: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for (i, line) in gt_text.lines().enumerate() {
            let l = line.trim();
            if l.is_empty() || (i == 0 && l.to_ascii_lowercase().starts_with("query")) {
                continue;
            }
            let (q, rs) = l
                .split_once(',')
                .ok_or_else(|| format!("{}: line {}: expected `query,refs`", gt_path.display(), i + 1))?;
            let q = q.trim().to_string();
            let mut bad = Vec::new();
            if !query_names.contains(&q) {
                bad.push(format!("query `{q}` is not in query/"));
            }
            let mut matches = Vec::new();
            for r in rs.split(';').map(str::trim).filter(|r| !r.is_empty()) {
                if ref_index.contains_key(r) {
                    matches.push(r.to_string());
                } else {
                    bad.push(format!("reference `{r}` is not in ref/"));
                }
            }
            if !bad.is_empty() {
                let msg = format!("{}: line {}: {}", gt_path.display(), i + 1, bad.join("; "));
                if !common.skip_bad {
                    return Err(format!("{msg} (set `skip_bad = true` to leave such entries out)"));
                }
                problems.push(format!("skipped: {msg}"));
                if !query_names.contains(&q) {
                    continue;
                }
            }
            gt.insert(q, matches);
        }
        let cut = ((cfg.train_fraction * refs.len() as f64).round() as usize).clamp(1, refs.len().max(2) - 1);
        let split_of = |i: usize| if i < cut { Split::Train } else { Split::Test };
        let traj = |s: Split| format!("{domain}-{}", if s == Split::Train { "train" } else { "test" });
        for (i, p) in refs.iter().enumerate() {
            let s = split_of(i);
            let mut c = cand(domain, &traj(s), s, 0, VisitRole::Reference, Source::Image { path: p.clone() });
            c.position = [i as f64 * cfg.ref_spacing_m, 0.0, 0.0];
            c.timestamp = i as f64;
            c.key = format!("ref/{}", ref_names[i]);
            out.push(c);
        }
        for (k, p) in queries.iter().enumerate() {
            let n = name_of(p);
            let matches = gt.get(&n).cloned().unwrap_or_default();
            if matches.is_empty() {
                problems.push(format!("{}: no reference matches (not in gt.csv, or none listed)", p.display()));
            }
            let first = matches.first().and_then(|m| ref_index.get(m.as_str()).copied());
            let i = first.unwrap_or(refs.len() - 1);
            let s = split_of(i);
            let mut c = cand(domain, &traj(s), s, 1, VisitRole::Query, Source::Image { path: p.clone() });
            c.position = [i as f64 * cfg.ref_spacing_m, 0.0, 0.0];
            c.timestamp = k as f64;
            c.key = format!("query/{n}");
            c.matches = matches.iter().map(|m| format!("ref/{m}")).collect();
            out.push(c);
        }
        if cfg.native_size {
            for p in refs.iter().chain(&queries) {
                if let Ok((w, h)) = image::image_dimensions(p) {
                    sizes.insert((h as usize, w as usize));
                }
            }
        }
    }
    if cfg.native_size {
        if sizes.len() == 1 {
            let (h, w) = sizes.into_iter().next().unwrap_or((common.height, common.width));
            common.height = h;
            common.width = w;
        } else {
            problems.push(format!(
                "native_size: the images have {} different sizes; frames resampled to {}×{}",
                sizes.len(),
                common.height,
                common.width
            ));
        }
    }
    // Train trajectory first, then test, per domain (ids follow this order).
    out.sort_by_key(|c| (domains.iter().position(|d| d.0 == c.domain), c.split == Split::Test, c.visit));
    Ok(Layout {
        candidates: out,
        domains: domains.iter().map(|(d, _)| (d.clone(), "rgb".to_string())).collect(),
        maps: vec![],
        problems: std::mem::take(problems),
        table_positives: true,
    })
}

// ---------------------------------------------------------------------------------------
// kitti

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct KittiConfig {
    sequences: Vec<String>,
    /// Each sequence is a domain (true), or all sequences one domain `kitti` (false).
    sequences_as_domains: bool,
    /// Share of each sequence's frames (chronological) in its train trajectory.
    train_fraction: f64,
    /// A frame is a revisit (query) when an earlier frame of its part lies within this
    /// radius and at least `min_gap_s` before it.
    revisit_radius_m: f64,
    min_gap_s: f64,
}

impl Default for KittiConfig {
    fn default() -> Self {
        KittiConfig {
            sequences: ["00", "02", "05", "08"].map(String::from).to_vec(),
            sequences_as_domains: true,
            train_fraction: 0.5,
            revisit_radius_m: 3.0,
            min_gap_s: 30.0,
        }
    }
}

/// KITTI camera world (x right, y down, z forward) → z-up (x forward, y left, z up).
fn kitti_world_to_z_up() -> Rigid {
    Rigid { rotation: [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], translation: [0.0; 3] }
}

/// `kitti`: `sequences/NN/velodyne/*.bin`, `poses/NN.txt`, `sequences/NN/calib.txt`
/// (`times.txt` when present, else 10 Hz). Each sequence is cut chronologically into a
/// train and a test trajectory; within each, revisits are the queries.
pub fn kitti(common: &Common, rest: toml::Table) -> R<Layout> {
    let cfg: KittiConfig = own(rest)?;
    if !(cfg.train_fraction > 0.0 && cfg.train_fraction < 1.0) {
        return Err("train_fraction must be in (0, 1)".into());
    }
    let mut out = Vec::new();
    let mut domains = Vec::new();
    for seq in &cfg.sequences {
        let dir = common.require(&format!("sequences/{seq}"))?;
        let bins = list_files(&dir.join("velodyne"), &["bin"])?;
        let poses_path = common.require(&format!("poses/{seq}.txt"))?;
        let poses = kitti::read_poses(&poses_path, &text(&poses_path)?).map_err(|e| e.to_string())?;
        let calib_path = dir.join("calib.txt");
        let tr = kitti::read_calib_tr(&calib_path, &text(&calib_path)?).map_err(|e| e.to_string())?;
        if poses.len() != bins.len() {
            return Err(format!(
                "sequence {seq}: {} has {} poses but {} has {} scans",
                poses_path.display(),
                poses.len(),
                dir.join("velodyne").display(),
                bins.len()
            ));
        }
        let times: Vec<f64> = match std::fs::read_to_string(dir.join("times.txt")) {
            Ok(t) => {
                let v: Vec<f64> = t.lines().filter_map(|l| l.trim().parse().ok()).collect();
                if v.len() != bins.len() {
                    return Err(format!(
                        "{}: {} times for {} scans",
                        dir.join("times.txt").display(),
                        v.len(),
                        bins.len()
                    ));
                }
                v
            }
            Err(_) => (0..bins.len()).map(|i| i as f64 * 0.1).collect(),
        };
        let w = kitti_world_to_z_up();
        let velo: Vec<Rigid> = poses.iter().map(|p| w.compose(p).compose(&tr)).collect();
        let domain = if cfg.sequences_as_domains { seq.clone() } else { "kitti".to_string() };
        if !domains.iter().any(|(d, _)| d == &domain) {
            domains.push((domain.clone(), "lidar".to_string()));
        }
        let cut = ((cfg.train_fraction * bins.len() as f64).round() as usize).clamp(1, bins.len().max(2) - 1);
        for (split, range) in [(Split::Train, 0..cut), (Split::Test, cut..bins.len())] {
            let name = format!("{seq}-{}", if split == Split::Train { "train" } else { "test" });
            let pos: Vec<[f64; 3]> = range.clone().map(|i| velo[i].translation).collect();
            let ts: Vec<f64> = range.clone().map(|i| times[i]).collect();
            let roles = revisit_roles(&pos, &ts, cfg.revisit_radius_m, cfg.min_gap_s);
            for (k, i) in range.enumerate() {
                let role = roles[k];
                let visit = if role == VisitRole::Reference { 0 } else { 1 };
                let src = Source::Cloud { path: bins[i].clone(), format: CloudFormat::KittiBin, to_sensor: None };
                let mut c = cand(&domain, &name, split, visit, role, src);
                c.position = velo[i].translation;
                c.yaw = velo[i].yaw();
                c.timestamp = times[i];
                out.push(c);
            }
        }
    }
    out.sort_by_key(|c| {
        (domains.iter().position(|d| d.0 == c.domain), c.split == Split::Test, c.trajectory.clone(), c.visit)
    });
    Ok(Layout { candidates: out, domains, maps: vec![], problems: vec![], table_positives: false })
}

// ---------------------------------------------------------------------------------------
// gpr

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct GprConfig {
    domain: String,
    /// Training folders (relative to root); default: the sub-folders of `train/`, or of the
    /// root, that hold PCDs (`val_*` excluded).
    train: Vec<String>,
    /// Validation folders; default: every `val_*`.
    val: Vec<String>,
    /// `sensor`: the PCD points are in the submap's own frame; `world`: in the pose frame
    /// (moved into the sensor frame with the inverse pose).
    points_frame: String,
}

impl Default for GprConfig {
    fn default() -> Self {
        GprConfig { domain: "gpr".into(), train: vec![], val: vec![], points_frame: "sensor".into() }
    }
}

/// Finds the N×6 pose file of a folder of PCDs: `poses_6d.npy` or `*_pose6d.npy` inside it,
/// or `<folder>_pose6d.npy` beside it.
fn gpr_pose_file(dir: &Path) -> R<PathBuf> {
    let inside = dir.join("poses_6d.npy");
    if inside.is_file() {
        return Ok(inside);
    }
    if let Ok(files) = list_files(dir, &["npy"]) {
        if let Some(p) =
            files.into_iter().find(|p| name_of(p).ends_with("_pose6d.npy") || name_of(p).ends_with("_poses6d.npy"))
        {
            return Ok(p);
        }
    }
    let beside = dir.with_file_name(format!("{}_pose6d.npy", name_of(dir)));
    if beside.is_file() {
        return Ok(beside);
    }
    Err(format!("{}: no pose file (poses_6d.npy or <name>_pose6d.npy, N×6 x y z roll pitch yaw)", dir.display()))
}

fn gpr_folder(dir: &Path) -> R<(Vec<PathBuf>, Vec<Rigid>)> {
    let pcds = list_files(dir, &["pcd"])?;
    if pcds.is_empty() {
        return Err(format!("{}: no .pcd files", dir.display()));
    }
    let pf = gpr_pose_file(dir)?;
    let bytes = formats::read_file(&pf).map_err(|e| e.to_string())?;
    let (n, v) = npy::read_matrix(&pf, &bytes, 6).map_err(|e| e.to_string())?;
    if n != pcds.len() {
        return Err(format!("{}: {n} poses for {} .pcd files in {}", pf.display(), pcds.len(), dir.display()));
    }
    let poses = (0..n)
        .map(|i| {
            let r = &v[6 * i..6 * i + 6];
            if r.iter().any(|x| !x.is_finite()) {
                return Err(format!("{}: row {i} is not finite", pf.display()));
            }
            Ok(Rigid::from_euler_xyz([r[0], r[1], r[2]], r[3], r[4], r[5]))
        })
        .collect::<R<Vec<_>>>()?;
    Ok((pcds, poses))
}

/// `gpr`: training folders of `NNNNNN.pcd` + `poses_6d.npy` (train trajectories, one
/// visit each), and `val_k/DATABASE` (reference) + `val_k/QUERY/<folder>` (query visits) as
/// the test trajectories.
pub fn gpr(common: &Common, rest: toml::Table) -> R<Layout> {
    let cfg: GprConfig = own(rest)?;
    let world = match cfg.points_frame.as_str() {
        "sensor" => false,
        "world" => true,
        o => return Err(format!("points_frame `{o}`: expected sensor or world")),
    };
    let train: Vec<PathBuf> = if cfg.train.is_empty() {
        let base = if common.root.join("train").is_dir() { common.root.join("train") } else { common.root.clone() };
        list_dirs(&base, |n| !n.starts_with("val_"))?
            .into_iter()
            .filter(|d| list_files(d, &["pcd"]).map(|f| !f.is_empty()).unwrap_or(false))
            .collect()
    } else {
        cfg.train.iter().map(|t| common.require(t)).collect::<R<_>>()?
    };
    let val: Vec<PathBuf> = if cfg.val.is_empty() {
        list_dirs(&common.root, |n| n.starts_with("val_"))?
    } else {
        cfg.val.iter().map(|t| common.require(t)).collect::<R<_>>()?
    };
    if train.is_empty() {
        return Err(format!("{}: no training folders with .pcd files", common.root.display()));
    }
    if val.is_empty() {
        return Err(format!("{}: no val_* folders (the test split)", common.root.display()));
    }
    let d = cfg.domain.as_str();
    let mut out = Vec::new();
    let push = |out: &mut Vec<Candidate>, traj: &str, split: Split, visit: u32, role: VisitRole, dir: &Path| -> R<()> {
        let (pcds, poses) = gpr_folder(dir)?;
        for (i, (p, pose)) in pcds.into_iter().zip(poses).enumerate() {
            let to_sensor = world.then(|| Rigid {
                rotation: [0, 1, 2].map(|r| [0, 1, 2].map(|c| pose.rotation[c][r])),
                translation: pose.apply_inverse([0.0; 3]),
            });
            let mut c =
                cand(d, traj, split, visit, role, Source::Cloud { path: p, format: CloudFormat::Pcd, to_sensor });
            c.position = pose.translation;
            c.yaw = pose.yaw();
            c.timestamp = i as f64;
            out.push(c);
        }
        Ok(())
    };
    for t in &train {
        push(&mut out, &format!("train-{}", name_of(t)), Split::Train, 0, VisitRole::Reference, t)?;
    }
    for v in &val {
        let name = name_of(v);
        let db = v.join("DATABASE");
        if !db.is_dir() {
            return Err(format!("{} is missing (layout: val_k/DATABASE, val_k/QUERY/<folder>)", db.display()));
        }
        push(&mut out, &name, Split::Test, 0, VisitRole::Reference, &db)?;
        let queries = list_dirs(&v.join("QUERY"), |_| true)?;
        if queries.is_empty() {
            return Err(format!("{}: no query folders", v.join("QUERY").display()));
        }
        for (k, q) in queries.iter().enumerate() {
            push(&mut out, &name, Split::Test, k as u32 + 1, VisitRole::Query, q)?;
        }
    }
    Ok(Layout {
        candidates: out,
        domains: vec![(d.to_string(), "lidar".into())],
        maps: vec![],
        problems: vec![],
        table_positives: false,
    })
}

// ---------------------------------------------------------------------------------------
// alita-urban and alita-campus

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct UrbanConfig {
    /// Domain name → trajectory folders (`Traj_01`, …); default: one domain `urban`, all.
    domains: BTreeMap<String, Vec<String>>,
    /// Order of the domains (default: the table's, alphabetical).
    domain_order: Vec<String>,
    /// Trajectories held out for testing; default: the last ⌈test_fraction·n⌉ of each domain.
    test_trajectories: Vec<String>,
    test_fraction: f64,
    /// Local clouds: map points within this radius of the key pose (docs/real-data.md: 50 m).
    crop_radius_m: f64,
    revisit_radius_m: f64,
    min_gap_s: f64,
}

impl Default for UrbanConfig {
    fn default() -> Self {
        UrbanConfig {
            domains: BTreeMap::new(),
            domain_order: vec![],
            test_trajectories: vec![],
            test_fraction: 0.2,
            crop_radius_m: 50.0,
            revisit_radius_m: 3.0,
            min_gap_s: 30.0,
        }
    }
}

fn poses_of(path: &Path) -> R<Vec<StampedPose>> {
    read_pose_csv(path, &text(path)?).map_err(|e| e.to_string())
}

/// `alita-urban`: `Traj_NN/{CloudGlobal.pcd, poses.csv}`; each trajectory one route in its
/// own frame, local clouds cropped from its global map, revisits within it the queries.
/// (`correspondence.csv` and `gps.txt` are not used: cross-trajectory pairs are not in
/// this build.)
pub fn alita_urban(common: &Common, rest: toml::Table) -> R<Layout> {
    let cfg: UrbanConfig = own(rest)?;
    let domains: Vec<(String, Vec<String>)> = if cfg.domains.is_empty() {
        let all = list_dirs(&common.root, |n| n.starts_with("Traj_"))?;
        if all.is_empty() {
            return Err(format!("{}: no Traj_* folders", common.root.display()));
        }
        vec![("urban".into(), all.iter().map(|p| name_of(p)).collect())]
    } else {
        let order: Vec<String> =
            if cfg.domain_order.is_empty() { cfg.domains.keys().cloned().collect() } else { cfg.domain_order.clone() };
        order
            .iter()
            .map(|d| {
                cfg.domains
                    .get(d)
                    .map(|t| (d.clone(), t.clone()))
                    .ok_or_else(|| format!("domain_order names `{d}`, not in `domains`"))
            })
            .collect::<R<_>>()?
    };
    let mut out = Vec::new();
    let mut maps = Vec::new();
    for (domain, trajs) in &domains {
        let tests = test_indices(trajs.len(), cfg.test_fraction);
        for (ti, t) in trajs.iter().enumerate() {
            let split = if cfg.test_trajectories.is_empty() {
                if tests.contains(&ti) {
                    Split::Test
                } else {
                    Split::Train
                }
            } else if cfg.test_trajectories.contains(t) {
                Split::Test
            } else {
                Split::Train
            };
            let map_path = common.require(&format!("{t}/CloudGlobal.pcd"))?;
            let poses = poses_of(&common.require(&format!("{t}/poses.csv"))?)?;
            maps.push(GlobalMap::new(map_path));
            let map = maps.len() - 1;
            let pos: Vec<[f64; 3]> = poses.iter().map(|p| p.pose.translation).collect();
            let ts: Vec<f64> = poses.iter().map(|p| p.timestamp).collect();
            let roles = revisit_roles(&pos, &ts, cfg.revisit_radius_m, cfg.min_gap_s);
            for (p, role) in poses.iter().zip(roles) {
                let src = Source::Crop { map, pose: p.pose, radius_m: cfg.crop_radius_m };
                let mut c = cand(domain, t, split, if role == VisitRole::Reference { 0 } else { 1 }, role, src);
                c.position = p.pose.translation;
                c.yaw = p.pose.yaw();
                c.timestamp = p.timestamp;
                out.push(c);
            }
        }
    }
    out.sort_by_key(|c| {
        (domains.iter().position(|d| d.0 == c.domain), c.split == Split::Test, c.trajectory.clone(), c.visit)
    });
    Ok(Layout {
        candidates: out,
        domains: domains.iter().map(|(d, _)| (d.clone(), "lidar".into())).collect(),
        maps,
        problems: vec![],
        table_positives: false,
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct CampusConfig {
    /// Which of lidar, day, night, in stream order.
    domains: Vec<String>,
    test_trajectories: Vec<String>,
    test_fraction: f64,
    crop_radius_m: f64,
    /// A panorama belongs to the pose whose timestamp is nearest, within this tolerance.
    timestamp_tolerance_s: f64,
}

impl Default for CampusConfig {
    fn default() -> Self {
        CampusConfig {
            domains: ["lidar", "day", "night"].map(String::from).to_vec(),
            test_trajectories: vec![],
            test_fraction: 0.3,
            crop_radius_m: 50.0,
            timestamp_tolerance_s: 0.05,
        }
    }
}

/// The 8 visits of a Campus route, in the order they are numbered (visit 0 = day_forward_1).
pub const CAMPUS_VISITS: [&str; 8] = [
    "day_forward_1",
    "day_forward_2",
    "day_back_1",
    "day_back_2",
    "night_forward_1",
    "night_forward_2",
    "night_back_1",
    "night_back_2",
];

/// `alita-campus`: `Traj_NN/<visit>/{CloudGlobal.pcd, poses_intra.csv, poses_inter.csv,
/// Panoramas/<timestamp>.png}` for the 8 visits. Domain `lidar`: crops of each visit's map
/// at its intra poses, all 8 visits (day_forward_1 the reference); `day` / `night`: the
/// panoramas of the 4 day / night visits (day_forward_1 / night_forward_1 the reference).
/// Positions are the inter poses (every visit in day_forward_1's frame).
pub fn alita_campus(common: &Common, rest: toml::Table, problems: &mut Vec<String>) -> R<Layout> {
    let cfg: CampusConfig = own(rest)?;
    for d in &cfg.domains {
        if !["lidar", "day", "night"].contains(&d.as_str()) {
            return Err(format!("domain `{d}`: expected lidar, day or night"));
        }
    }
    let routes = list_dirs(&common.root, |n| n.starts_with("Traj_"))?;
    if routes.is_empty() {
        return Err(format!("{}: no Traj_* folders", common.root.display()));
    }
    let tests = test_indices(routes.len(), cfg.test_fraction);
    let mut out = Vec::new();
    let mut maps = Vec::new();
    for (ri, route) in routes.iter().enumerate() {
        let rname = name_of(route);
        let split = if cfg.test_trajectories.is_empty() {
            if tests.contains(&ri) {
                Split::Test
            } else {
                Split::Train
            }
        } else if cfg.test_trajectories.contains(&rname) {
            Split::Test
        } else {
            Split::Train
        };
        for (vi, visit) in CAMPUS_VISITS.iter().enumerate() {
            let vdir = route.join(visit);
            if !vdir.is_dir() {
                let msg = format!(
                    "{} is missing (a Campus route has the 8 visits {})",
                    vdir.display(),
                    CAMPUS_VISITS.join(", ")
                );
                if common.skip_bad {
                    problems.push(format!("skipped: {msg}"));
                    continue;
                }
                return Err(msg);
            }
            let inter = poses_of(&vdir.join("poses_inter.csv"))?;
            let is_day = visit.starts_with("day");
            for domain in &cfg.domains {
                let (role, vnum) = match domain.as_str() {
                    "lidar" => (if vi == 0 { VisitRole::Reference } else { VisitRole::Query }, vi as u32),
                    "day" if is_day => (if vi == 0 { VisitRole::Reference } else { VisitRole::Query }, vi as u32),
                    "night" if !is_day => {
                        (if vi == 4 { VisitRole::Reference } else { VisitRole::Query }, vi as u32 - 4)
                    }
                    _ => continue,
                };
                let traj = format!("{rname}-{domain}");
                let sources: Vec<Option<Source>> = if domain == "lidar" {
                    let intra = poses_of(&vdir.join("poses_intra.csv"))?;
                    if intra.len() != inter.len() {
                        return Err(format!(
                            "{}: {} intra poses but {} inter poses",
                            vdir.display(),
                            intra.len(),
                            inter.len()
                        ));
                    }
                    maps.push(GlobalMap::new(vdir.join("CloudGlobal.pcd")));
                    let map = maps.len() - 1;
                    intra
                        .iter()
                        .map(|p| Some(Source::Crop { map, pose: p.pose, radius_m: cfg.crop_radius_m }))
                        .collect()
                } else {
                    let pano = list_files(&vdir.join("Panoramas"), &["png", "jpg"])?;
                    let stamped: Vec<(f64, PathBuf)> = pano
                        .into_iter()
                        .filter_map(|p| {
                            p.file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<f64>().ok()).map(|t| (t, p))
                        })
                        .collect();
                    inter
                        .iter()
                        .map(|p| {
                            let best = stamped
                                .iter()
                                .min_by(|a, b| (a.0 - p.timestamp).abs().total_cmp(&(b.0 - p.timestamp).abs()));
                            match best {
                                Some((t, path)) if (t - p.timestamp).abs() <= cfg.timestamp_tolerance_s => {
                                    Some(Source::Image { path: path.clone() })
                                }
                                _ => {
                                    problems.push(format!(
                                        "{}: no panorama within {} s of pose time {} (pose left out)",
                                        vdir.join("Panoramas").display(),
                                        cfg.timestamp_tolerance_s,
                                        p.timestamp
                                    ));
                                    None
                                }
                            }
                        })
                        .collect()
                };
                for (p, s) in inter.iter().zip(sources) {
                    let Some(s) = s else { continue };
                    let mut c = cand(domain, &traj, split, vnum, role, s);
                    c.position = p.pose.translation;
                    c.yaw = p.pose.yaw();
                    c.timestamp = p.timestamp;
                    out.push(c);
                }
            }
        }
    }
    let order = |d: &str| cfg.domains.iter().position(|x| x == d);
    out.sort_by_key(|c| (order(&c.domain), c.split == Split::Test, c.trajectory.clone(), c.visit));
    let modality = |d: &str| if d == "lidar" { "lidar" } else { "rgb" }.to_string();
    Ok(Layout {
        candidates: out,
        domains: cfg.domains.iter().map(|d| (d.clone(), modality(d))).collect(),
        maps,
        problems: std::mem::take(problems),
        table_positives: false,
    })
}
