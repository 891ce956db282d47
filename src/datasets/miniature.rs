//! Miniature copies of the real datasets' layouts (docs/real-data.md), written from a small
//! pillar world: `bench mini <dir>` writes all six with a `datasets.toml` naming them, so
//! every real-data protocol runs end to end on a machine without the data
//! (`bench run protocols/kitti.toml --datasets <dir>/datasets.toml`). The tests read them
//! back through the loaders. Their numbers mean nothing: they check the plumbing.
use crate::error::{Error, Result};
use crate::formats::pcd::{self, Encoding};
use crate::formats::poses::Rigid;
use crate::formats::{kitti, npy, PointCloud};
use crate::output::write_atomic;
use crate::projection::Projection;
use image::{GrayImage, Luma};
use std::path::Path;

/// The world: vertical pillars sampled as points, and a ground ring around each.
pub fn world_points(seed: u64, n_pillars: usize, extent_m: f64) -> Vec<[f32; 3]> {
    let mut x = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
    let mut rnd = || {
        x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut pts = Vec::new();
    for _ in 0..n_pillars {
        let (cx, cy) = (rnd() * extent_m - extent_m / 2.0, rnd() * 24.0 - 12.0);
        let r = 0.3 + rnd() * 1.2;
        let h = 2.0 + rnd() * 8.0;
        for k in 0..24 {
            let a = k as f64 / 24.0 * std::f64::consts::TAU;
            for z in 0..(h * 2.0) as usize {
                pts.push([(cx + r * a.cos()) as f32, (cy + r * a.sin()) as f32, (z as f64 * 0.5 - 1.5) as f32]);
            }
        }
    }
    pts
}

/// Poses along the x axis, `n` frames `step` apart, heading +x (−x when `back`), offset in y.
pub fn line_poses(n: usize, step: f64, y: f64, back: bool) -> Vec<Rigid> {
    (0..n)
        .map(|i| {
            let x = if back { (n - 1 - i) as f64 * step } else { i as f64 * step } - (n as f64 - 1.0) * step / 2.0;
            let yaw: f64 = if back { std::f64::consts::PI } else { 0.0 };
            Rigid::from_euler_xyz([x, y, 0.0], 0.0, 0.0, yaw)
        })
        .collect()
}

/// World points within `radius` of the pose, in its sensor frame.
pub fn local_cloud(world: &[[f32; 3]], pose: &Rigid, radius: f64) -> PointCloud {
    let points: Vec<[f32; 3]> = world
        .iter()
        .map(|p| pose.apply_inverse([p[0] as f64, p[1] as f64, p[2] as f64]))
        .filter(|q| (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() <= radius)
        .map(|q| q.map(|v| v as f32))
        .collect();
    let intensity = Some(points.iter().map(|p| (p[2] + 2.0) / 10.0).collect());
    PointCloud { points, intensity }
}

fn put(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, bytes)
}

fn png_of(cloud: &PointCloud, h: usize, w: usize, night: bool) -> Result<Vec<u8>> {
    let p = Projection { height: h, width: w, ..Projection::default() };
    let plane = p.project(&cloud.points, 1);
    let mut img = GrayImage::new(w as u32, h as u32);
    for (i, v) in plane.iter().enumerate() {
        let v = if night { v * 0.4 } else { *v };
        img.put_pixel((i % w) as u32, (i / w) as u32, Luma([(v * 255.0) as u8]));
    }
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .map_err(|e| Error::Invalid(format!("PNG encoding: {e}")))?;
    Ok(out)
}

fn pose_csv(poses: &[Rigid], t0: f64, dt: f64) -> String {
    let mut s = String::from("timestamp,x,y,z,qx,qy,qz,qw\n");
    for (i, p) in poses.iter().enumerate() {
        let yaw = p.yaw();
        let (sz, cz) = (yaw / 2.0).sin_cos();
        let t = p.translation;
        s.push_str(&format!("{:.3},{},{},{},0,0,{sz},{cz}\n", t0 + dt * i as f64, t[0], t[1], t[2]));
    }
    s
}

/// Writes `image-pairs/` (ref/, query/, gt.csv): 12 references, 12 queries offset 0.5 m.
pub fn write_image_pairs(root: &Path) -> Result<()> {
    let world = world_points(1, 30, 60.0);
    let refs = line_poses(12, 4.0, 0.0, false);
    for (i, p) in refs.iter().enumerate() {
        put(&root.join(format!("ref/r{i:03}.png")), &png_of(&local_cloud(&world, p, 30.0), 32, 64, false)?)?;
        let q = Rigid { translation: [p.translation[0], 0.5, 0.0], ..*p };
        put(&root.join(format!("query/q{i:03}.png")), &png_of(&local_cloud(&world, &q, 30.0), 32, 64, true)?)?;
    }
    let mut gt = String::from("query,refs\n");
    for i in 0..12 {
        let mut m = vec![format!("r{i:03}.png")];
        if i + 1 < 12 {
            m.push(format!("r{:03}.png", i + 1));
        }
        gt.push_str(&format!("q{i:03}.png,{}\n", m.join(";")));
    }
    put(&root.join("gt.csv"), gt.as_bytes())
}

/// Places of the `nordland/` miniature, and the two tunnel places among them (black in
/// both seasons).
pub const NORDLAND_PLACES: usize = 72;
pub const NORDLAND_TUNNEL: [usize; 2] = [8, 9];

/// Writes `nordland/` (summer/, winter/): [`NORDLAND_PLACES`] places along a route, 64 × 32
/// grey images in RGB files, the same name the same place in both seasons. A place is a
/// window onto a texture that scrolls along the route (consecutive places overlap, as
/// consecutive Nordland frames do); winter is the same texture washed out and shifted.
pub fn write_nordland(root: &Path) -> Result<()> {
    let (w, h) = (64u32, 32u32);
    let wave = |u: f64, y: f64| {
        0.5 + 0.2 * (u * 0.11).sin() * (y * 0.3).cos() + 0.15 * (u * 0.037 + y * 0.2).sin() + 0.1 * (u * 0.71).cos()
    };
    for (season, lift, gain) in [("summer", 0.0, 1.0), ("winter", 0.35, 0.5)] {
        for i in 0..NORDLAND_PLACES {
            let mut img = image::RgbImage::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    let v = if NORDLAND_TUNNEL.contains(&i) {
                        0.02
                    } else {
                        lift + gain * wave(x as f64 + 16.0 * i as f64, y as f64)
                    };
                    let g = (v.clamp(0.0, 1.0) * 255.0) as u8;
                    img.put_pixel(x, y, image::Rgb([g, g, g]));
                }
            }
            let mut out = Vec::new();
            img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
                .map_err(|e| Error::Invalid(format!("PNG encoding: {e}")))?;
            put(&root.join(format!("{season}/images-{:05}.png", 10 * (i + 1))), &out)?;
        }
    }
    Ok(())
}

/// Writes `kitti/` with sequences 00, 02, 05, 08: 24 scans each, out along a street and back
/// 1 m to the side, twice (the ways back are the revisits).
pub fn write_kitti(root: &Path) -> Result<()> {
    for (si, seq) in ["00", "02", "05", "08"].iter().enumerate() {
        let world = world_points(10 + si as u64, 30, 60.0);
        // Out and back twice: each half of the sequence (train, test) holds its own revisits.
        let mut poses = line_poses(6, 4.0, 0.0, false);
        poses.extend(line_poses(6, 4.0, 1.0, true));
        poses.extend(line_poses(6, 4.0, 0.3, false));
        poses.extend(line_poses(6, 4.0, 1.3, true));
        // velodyne → camera: x_cam = −y_velo, y_cam = −z_velo, z_cam = x_velo.
        let tr = Rigid { rotation: [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]], translation: [0.0; 3] };
        // z-up world → KITTI camera world (the inverse of the loader's fixed rotation).
        let w_inv = Rigid { rotation: [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]], translation: [0.0; 3] };
        let mut lines = String::new();
        let mut times = String::new();
        for (i, velo) in poses.iter().enumerate() {
            let tr_inv =
                Rigid { rotation: [0, 1, 2].map(|r| [0, 1, 2].map(|c| tr.rotation[c][r])), translation: [0.0; 3] };
            let cam = w_inv.compose(velo).compose(&tr_inv);
            let (r, t) = (cam.rotation, cam.translation);
            lines.push_str(&format!(
                "{} {} {} {} {} {} {} {} {} {} {} {}\n",
                r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1], r[2][2], t[2]
            ));
            times.push_str(&format!("{:.6}\n", i as f64 * 2.0));
            let c = local_cloud(&world, velo, 40.0);
            put(&root.join(format!("sequences/{seq}/velodyne/{i:06}.bin")), &kitti::write_bin(&c))?;
        }
        put(&root.join(format!("poses/{seq}.txt")), lines.as_bytes())?;
        put(&root.join(format!("sequences/{seq}/times.txt")), times.as_bytes())?;
        put(
            &root.join(format!("sequences/{seq}/calib.txt")),
            b"P0: 7.1e2 0 6.0e2 0 0 7.1e2 1.8e2 0 0 0 1 0\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n",
        )?;
    }
    Ok(())
}

fn npy6(poses: &[Rigid]) -> Vec<u8> {
    let data: Vec<f64> =
        poses.iter().flat_map(|p| [p.translation[0], p.translation[1], p.translation[2], 0.0, 0.0, p.yaw()]).collect();
    npy::write_f64(&[poses.len(), 6], &data, false, false, false)
}

/// Writes `gpr/`: two training folders (binary PCD) and `val_1` with DATABASE and two
/// QUERY folders (binary_compressed and ascii PCD), 12 submaps each.
pub fn write_gpr(root: &Path) -> Result<()> {
    let world = world_points(3, 30, 60.0);
    let folder = |dir: &Path, poses: &[Rigid], enc: Encoding, pose_file: &Path| -> Result<()> {
        for (i, p) in poses.iter().enumerate() {
            put(&dir.join(format!("{:06}.pcd", i + 1)), &pcd::write(&local_cloud(&world, p, 30.0), enc))?;
        }
        put(pose_file, &npy6(poses))
    };
    for (k, y) in [(1, 0.0), (2, 0.7)] {
        let d = root.join(format!("train/round{k}"));
        folder(&d, &line_poses(12, 4.0, y, false), Encoding::Binary, &d.join("poses_6d.npy"))?;
    }
    let v = root.join("val_1");
    folder(
        &v.join("DATABASE"),
        &line_poses(12, 4.0, 0.2, false),
        Encoding::BinaryCompressed,
        &v.join("DATABASE_pose6d.npy"),
    )?;
    for (k, y) in [(1, 0.6), (2, -0.5)] {
        let d = v.join(format!("QUERY/{k:02}"));
        folder(&d, &line_poses(12, 4.0, y, k == 2), Encoding::Ascii, &d.join(format!("{k:02}_pose6d.npy")))?;
    }
    Ok(())
}

/// Writes `alita-urban/`: Traj_01..Traj_06 (global map as binary_compressed PCD in the
/// trajectory's frame, poses.csv out and back so the way back revisits).
pub fn write_alita_urban(root: &Path) -> Result<()> {
    for t in 1..=6u64 {
        let world = world_points(20 + t, 30, 60.0);
        let mut poses = line_poses(10, 4.0, 0.0, false);
        poses.extend(line_poses(10, 4.0, 1.0, true));
        let dir = root.join(format!("Traj_{t:02}"));
        put(
            &dir.join("CloudGlobal.pcd"),
            &pcd::write(&PointCloud { points: world, intensity: None }, Encoding::BinaryCompressed),
        )?;
        // One pose every 4 s: the way back comes ≥ 4 s after the way out.
        let csv = pose_csv(&poses, 1000.0, 4.0);
        put(&dir.join("poses.csv"), csv.as_bytes())?;
    }
    Ok(())
}

/// Writes `alita-campus/`: Traj_01..Traj_03, each with the 8 visits (global map in the
/// visit's frame = the route frame shifted by the visit's offset; poses_intra in the
/// visit's frame, poses_inter in day_forward_1's; one panorama per pose).
pub fn write_alita_campus(root: &Path) -> Result<()> {
    use super::layouts::CAMPUS_VISITS;
    for t in 1..=3u64 {
        let world = world_points(40 + t, 30, 60.0);
        for (vi, visit) in CAMPUS_VISITS.iter().enumerate() {
            let back = visit.contains("back");
            let y = [0.0, 0.5, 0.3, -0.4, 0.1, 0.6, -0.2, 0.4][vi];
            let inter = line_poses(10, 4.0, y, back);
            // The visit's own frame: shifted by (5·vi, −3·vi) metres from the route frame.
            let shift = Rigid { translation: [5.0 * vi as f64, -3.0 * vi as f64, 0.0], ..Rigid::default() };
            let intra: Vec<Rigid> = inter.iter().map(|p| shift.compose(p)).collect();
            let map: Vec<[f32; 3]> =
                world.iter().map(|p| shift.apply([p[0] as f64, p[1] as f64, p[2] as f64]).map(|v| v as f32)).collect();
            let dir = root.join(format!("Traj_{t:02}/{visit}"));
            put(
                &dir.join("CloudGlobal.pcd"),
                &pcd::write(&PointCloud { points: map, intensity: None }, Encoding::Binary),
            )?;
            let t0 = 5000.0 + 100.0 * vi as f64;
            put(&dir.join("poses_intra.csv"), pose_csv(&intra, t0, 1.0).as_bytes())?;
            put(&dir.join("poses_inter.csv"), pose_csv(&inter, t0, 1.0).as_bytes())?;
            for (i, p) in inter.iter().enumerate() {
                let png = png_of(&local_cloud(&world, p, 30.0), 32, 64, visit.starts_with("night"))?;
                put(&dir.join(format!("Panoramas/{:.3}.png", t0 + i as f64)), &png)?;
            }
        }
    }
    Ok(())
}

/// The `datasets.toml` naming the six miniature datasets under `root`.
pub const DATASETS_TOML: &str = r#"# Miniature copies of the real datasets' layouts, written by `bench mini` (not real data).
[alita-urban]
kind = "alita-urban"
root = "alita-urban"
miniature = true
min_gap_s = 10.0
[alita-urban.domains]
area1 = ["Traj_01", "Traj_02"]
area2 = ["Traj_03", "Traj_04"]
area3 = ["Traj_05", "Traj_06"]

[alita-campus]
kind = "alita-campus"
root = "alita-campus"
miniature = true

[gpr]
kind = "gpr"
root = "gpr"
miniature = true

[kitti]
kind = "kitti"
root = "kitti"
miniature = true
min_gap_s = 4.0

[image-pairs]
kind = "image-pairs"
root = "image-pairs"
miniature = true

[nordland]
kind = "nordland"
root = "nordland"
miniature = true
blocks_per_section = 3
guard = 1
"#;

/// Writes all six miniature datasets and their `datasets.toml` under `root`.
pub fn write_all(root: &Path) -> Result<()> {
    write_image_pairs(&root.join("image-pairs"))?;
    write_nordland(&root.join("nordland"))?;
    write_kitti(&root.join("kitti"))?;
    write_gpr(&root.join("gpr"))?;
    write_alita_urban(&root.join("alita-urban"))?;
    write_alita_campus(&root.join("alita-campus"))?;
    put(&root.join("datasets.toml"), DATASETS_TOML.as_bytes())
}
