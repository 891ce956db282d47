//! `bench preview`: a contact sheet of frames and a top-down map of the trajectories, so a
//! person can look at a world.
//!
//! The sheet has one row per domain (in the dataset's order): the first frames of the
//! first test trajectory's reference visit, each followed by its nearest query frame, at
//! 2× scale. The map draws every object footprint (grey), lamps (yellow) and each
//! trajectory's reference visit (one colour per trajectory; test trajectories dashed).
use super::dataset::SyntheticDataset;
use super::scene::Shape;
use crate::data::{Dataset, Split, VisitRole};
use crate::error::{Error, Result};
use image::{Rgb, RgbImage};
use std::path::{Path, PathBuf};

const SCALE: u32 = 2;
const PAIRS: usize = 4;

fn palette(i: usize) -> Rgb<u8> {
    const P: [[u8; 3]; 8] = [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [128, 128, 0],
    ];
    Rgb(P[i % P.len()])
}

fn put_frame(img: &mut RgbImage, data: &[f32], h: usize, w: usize, channels: usize, x0: u32, y0: u32) {
    let plane = h * w;
    for y in 0..h {
        for x in 0..w {
            let px = |c: usize| (data[c.min(channels - 1) * plane + y * w + x].clamp(0.0, 1.0) * 255.0) as u8;
            let c = Rgb([px(0), px(1), px(2)]);
            for dy in 0..SCALE {
                for dx in 0..SCALE {
                    img.put_pixel(x0 + x as u32 * SCALE + dx, y0 + y as u32 * SCALE + dy, c);
                }
            }
        }
    }
}

/// The contact sheet of any dataset: one row per domain, the first test trajectory's
/// reference frames (4 spread along it), each followed by its nearest query frame, at 2×.
pub fn contact_sheet(ds: &dyn Dataset) -> Result<RgbImage> {
    let shape = ds.frame_shape();
    let (h, w) = (shape.height, shape.width);
    let domains = ds.domains();
    let (cw, ch) = ((w as u32 * SCALE + 4) * 2 * PAIRS as u32, (h as u32 * SCALE + 4) * domains.len() as u32);
    let mut sheet = RgbImage::from_pixel(cw, ch, Rgb([255, 255, 255]));
    for (row, d) in domains.iter().enumerate() {
        let Some(t) = ds.trajectories().iter().find(|t| t.domain == d.name && t.split == Split::Test) else { continue };
        let refs = t.frames_with_role(VisitRole::Reference);
        let queries = t.frames_with_role(VisitRole::Query);
        for k in 0..PAIRS.min(refs.len()) {
            let r = refs[k * refs.len() / PAIRS];
            let q = queries
                .iter()
                .copied()
                .min_by(|a, b| ds.meta(*a).distance(ds.meta(r)).total_cmp(&ds.meta(*b).distance(ds.meta(r))));
            for (j, id) in std::iter::once(r).chain(q).enumerate() {
                let f = ds.load_frame(id)?;
                let x0 = ((2 * k + j) as u32) * (w as u32 * SCALE + 4);
                put_frame(&mut sheet, &f.data, h, w, shape.channels, x0, row as u32 * (h as u32 * SCALE + 4));
            }
        }
    }
    Ok(sheet)
}

/// Top-down map of every trajectory of a dataset (reference visits dark, query visits
/// light; one colour per trajectory; test trajectories dashed), 640 px, north up.
pub fn trajectory_map(ds: &dyn Dataset) -> RgbImage {
    let metas = ds.metas();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for m in metas {
        for a in 0..2 {
            lo[a] = lo[a].min(m.position[a]);
            hi[a] = hi[a].max(m.position[a]);
        }
    }
    let size = 640u32;
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-6) * 1.1;
    let (cx, cy) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
    let k = size as f64 / extent;
    let mut img = RgbImage::from_pixel(size, size, Rgb([250, 250, 245]));
    for (ti, t) in ds.trajectories().iter().enumerate() {
        let base = palette(ti).0;
        for v in &t.visits {
            let c = if v.role == VisitRole::Reference {
                Rgb(base)
            } else {
                Rgb(base.map(|b| ((b as u16 + 2 * 255) / 3) as u8))
            };
            for (n, id) in v.frames.iter().enumerate() {
                if t.split == Split::Test && n % 4 >= 2 {
                    continue;
                }
                let p = ds.meta(*id).position;
                let (px, py) =
                    ((size as f64 / 2.0 + (p[0] - cx) * k) as i64, (size as f64 / 2.0 - (p[1] - cy) * k) as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (u, w) = (px + dx, py + dy);
                        if u >= 0 && w >= 0 && (u as u32) < size && (w as u32) < size {
                            img.put_pixel(u as u32, w as u32, c);
                        }
                    }
                }
            }
        }
    }
    img
}

/// Writes `<out>/<dataset>-frames.png` and `<out>/<dataset>-map-<area>.png`; returns the paths.
pub fn write_preview(ds: &SyntheticDataset, out: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let sheet = contact_sheet(ds)?;
    let mut written = Vec::new();
    let sheet_path = out.join(format!("{}-frames.png", ds.name()));
    save(&sheet, &sheet_path)?;
    written.push(sheet_path);

    for (ai, area) in ds.areas.iter().enumerate() {
        let g = area.grid;
        let (x0, y0) = (g.origin[0] - 20.0, g.origin[1] - 20.0);
        let extent = g.block * g.n as f64 + 40.0;
        let size = 640u32;
        let k = size as f64 / extent;
        let to_px = |x: f64, y: f64| (((x - x0) * k) as i64, (size as f64 - (y - y0) * k) as i64);
        let mut img = RgbImage::from_pixel(size, size, Rgb([250, 250, 245]));
        let dot = |img: &mut RgbImage, x: f64, y: f64, r: i64, c: Rgb<u8>| {
            let (px, py) = to_px(x, y);
            for dy in -r..=r {
                for dx in -r..=r {
                    let (u, v) = (px + dx, py + dy);
                    if u >= 0 && v >= 0 && (u as u32) < size && (v as u32) < size {
                        img.put_pixel(u as u32, v as u32, c);
                    }
                }
            }
        };
        for o in &area.scene.objects {
            match o.shape {
                Shape::Box { x, y, hx, hy, yaw, .. } | Shape::Prism { x, y, hx, hy, yaw, .. } => {
                    let (s, c) = yaw.sin_cos();
                    let steps = ((hx.max(hy) * 2.0 * k).ceil() as i64).max(1) * 2;
                    for i in 0..=steps {
                        for j in 0..=steps {
                            let (lx, ly) =
                                (-hx + 2.0 * hx * i as f64 / steps as f64, -hy + 2.0 * hy * j as f64 / steps as f64);
                            dot(&mut img, x + c * lx - s * ly, y + s * lx + c * ly, 0, Rgb([150, 150, 150]));
                        }
                    }
                }
                Shape::Cylinder { x, y, .. } => dot(&mut img, x, y, 0, Rgb([110, 80, 50])),
                Shape::Ellipsoid { c, r } => {
                    dot(&mut img, c[0], c[1], ((r[0] * k) as i64).max(1), Rgb([120, 190, 110]))
                }
            }
        }
        for l in &area.lamps {
            dot(&mut img, l[0], l[1], 1, Rgb([230, 190, 0]));
        }
        let area_domain = ds.trajectories().iter().filter(|t| ds.visits_area(t) == Some(ai));
        for (ti, t) in area_domain.enumerate() {
            let color = palette(ti);
            for (n, id) in t.frames_with_role(VisitRole::Reference).iter().enumerate() {
                if t.split == Split::Test && n % 4 >= 2 {
                    continue;
                }
                let m = ds.meta(*id);
                dot(&mut img, m.position[0], m.position[1], 1, color);
            }
        }
        let name = if ds.areas.len() == 1 { "campus".to_string() } else { format!("area{}", ai + 1) };
        let path = out.join(format!("{}-map-{name}.png", ds.name()));
        save(&img, &path)?;
        written.push(path);
    }
    Ok(written)
}

/// Writes a PNG atomically.
pub fn save(img: &RgbImage, path: &Path) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| Error::Invalid(format!("PNG encoding failed: {e}")))?;
    crate::output::write_atomic(path, &bytes)
}
