//! The `kitti` layout (docs/real-data.md).
use super::*;
use crate::formats::kitti;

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
