//! The `gpr` layout (docs/real-data.md).
use super::*;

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
