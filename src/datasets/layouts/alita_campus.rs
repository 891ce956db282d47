//! The `alita-campus` layout (docs/real-data.md).
use super::*;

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
