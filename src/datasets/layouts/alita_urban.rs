//! The `alita-urban` layout (docs/real-data.md).
use super::*;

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
