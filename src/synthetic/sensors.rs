//! The simulated sensors: a spinning LiDAR whose points go through the shared spherical
//! projection, and an equirectangular RGB camera under day or night lighting.
use super::scene::{cast, cast_fan, Hit, Scene, Surface, V3};
use super::world::{hash01, rng_for, Area, Ground, Pose};
use crate::projection::Projection;
use rand::Rng;
use rand_distr_free::normal;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Height of the sensors above the ground, metres.
pub const SENSOR_HEIGHT_M: f64 = 1.8;

/// Box–Muller normal samples without an extra crate.
mod rand_distr_free {
    use rand::Rng;
    /// One standard normal sample.
    pub fn normal(rng: &mut impl Rng) -> f64 {
        let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
        let u2: f64 = rng.random_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Approximately normal sample (Irwin–Hall sum of four 16-bit uniforms, unit variance)
/// from one 64-bit draw: cheap enough for one per LiDAR return.
#[inline]
fn fast_normal(rng: &mut impl Rng) -> f64 {
    let bits: u64 = rng.random();
    let sum: f64 = (0..4).map(|k| ((bits >> (16 * k)) & 0xFFFF) as f64 / 65536.0).sum();
    (sum - 2.0) * 3f64.sqrt()
}

/// LiDAR model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    pub beams: usize,
    pub azimuth_steps: usize,
    /// Upper edge of the vertical field of view, degrees.
    pub fov_up_deg: f64,
    /// Lower edge of the vertical field of view, degrees (negative: below the horizon).
    pub fov_down_deg: f64,
    pub max_range_m: f64,
    /// Range noise σ, metres.
    pub noise_m: f64,
    /// Probability that a return is lost.
    pub dropout: f64,
}

impl Default for LidarConfig {
    /// 64 beams over ±50° (a wide field, like the map-cropped clouds of the paper's data)
    /// × 1024 azimuth steps, 30 m range (paper §VI-A), σ = 2 cm, 5 % dropout.
    fn default() -> Self {
        LidarConfig {
            beams: 64,
            azimuth_steps: 1024,
            fov_up_deg: 50.0,
            fov_down_deg: -50.0,
            max_range_m: 30.0,
            noise_m: 0.02,
            dropout: 0.05,
        }
    }
}

impl LidarConfig {
    /// Checks the values.
    pub fn check(&self) -> Result<(), String> {
        if self.beams == 0 || self.azimuth_steps == 0 {
            return Err("lidar beams and azimuth_steps must be ≥ 1".into());
        }
        if !(self.fov_up_deg > self.fov_down_deg && self.fov_up_deg <= 90.0 && self.fov_down_deg >= -90.0) {
            return Err("lidar field of view must satisfy −90 ≤ fov_down_deg < fov_up_deg ≤ 90".into());
        }
        if !(self.max_range_m > 0.0 && self.noise_m >= 0.0 && (0.0..1.0).contains(&self.dropout)) {
            return Err("lidar max_range_m > 0, noise_m ≥ 0 and dropout in [0, 1) are required".into());
        }
        Ok(())
    }

    /// Unit ray directions in the sensor frame, beam-major.
    pub fn directions(&self) -> Vec<V3> {
        let mut out = Vec::with_capacity(self.beams * self.azimuth_steps);
        for b in 0..self.beams {
            let f = if self.beams == 1 { 0.5 } else { b as f64 / (self.beams - 1) as f64 };
            let pitch = (self.fov_down_deg + f * (self.fov_up_deg - self.fov_down_deg)).to_radians();
            for a in 0..self.azimuth_steps {
                let az = (a as f64 + 0.5) / self.azimuth_steps as f64 * 2.0 * PI;
                out.push([pitch.cos() * az.cos(), pitch.cos() * az.sin(), pitch.sin()]);
            }
        }
        out
    }
}

/// Rotates a sensor-frame direction into the world by the heading.
#[inline]
fn to_world(d: V3, yaw: f64) -> V3 {
    let (s, c) = yaw.sin_cos();
    [c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]]
}

/// One LiDAR sweep: calls `emit(direction index, range)` for every return, with noise
/// and dropout applied. The beams of one azimuth step share their horizontal direction, so
/// they are cast together ([`cast_fan`]).
fn lidar_sweep(
    cfg: &LidarConfig,
    dirs: &[V3],
    scenes: &[&Scene],
    pose: Pose,
    noise_seed: u64,
    mut emit: impl FnMut(usize, f64),
) {
    let mut rng = rng_for(noise_seed, &[0x11DA]);
    let o = [pose.x, pose.y, pose.z];
    let (steps, beams) = (cfg.azimuth_steps, cfg.beams);
    let pitches: Vec<(f64, f64)> = (0..beams)
        .map(|b| {
            let d = dirs[b * steps];
            (d[0].hypot(d[1]), d[2])
        })
        .collect();
    let mut scratch = Vec::new();
    let mut hits = vec![None; beams];
    // The first `steps` directions are beam 0's: one per azimuth step.
    for (a, &d0) in dirs.iter().take(steps).enumerate() {
        let c0 = d0[0].hypot(d0[1]);
        let hw = to_world([d0[0] / c0, d0[1] / c0, 0.0], pose.yaw);
        cast_fan(scenes, o, [hw[0], hw[1]], &pitches, cfg.max_range_m, &mut scratch, &mut hits);
        for (b, hit) in hits.iter().enumerate() {
            let Some(t) = *hit else { continue };
            if cfg.dropout > 0.0 && rng.random_bool(cfg.dropout) {
                continue;
            }
            emit(b * steps + a, t + if cfg.noise_m > 0.0 { cfg.noise_m * fast_normal(&mut rng) } else { 0.0 });
        }
    }
}

/// One LiDAR sweep at `pose`: the point cloud in the sensor frame.
pub fn lidar_points(cfg: &LidarConfig, dirs: &[V3], scenes: &[&Scene], pose: Pose, noise_seed: u64) -> Vec<[f32; 3]> {
    let mut pts = Vec::with_capacity(dirs.len());
    lidar_sweep(cfg, dirs, scenes, pose, noise_seed, |i, r| {
        let d = dirs[i];
        pts.push([(r * d[0]) as f32, (r * d[1]) as f32, (r * d[2]) as f32]);
    });
    pts
}

/// Pixel of every LiDAR direction under `proj` (the projection of a point depends only on
/// its direction, so the sweep can skip the per-point trigonometry).
pub fn direction_pixels(proj: &Projection, dirs: &[V3]) -> Vec<u32> {
    dirs.iter().map(|&d| proj.pixel(d).map_or(u32::MAX, |(v, u)| (v * proj.width + u) as u32)).collect()
}

/// A LiDAR range image at `pose`: the sweep through the spherical projection, with the
/// per-direction pixels precomputed by [`direction_pixels`]. Equal to
/// `proj.project(&lidar_points(..), channels)` (tested).
#[allow(clippy::too_many_arguments)]
pub fn lidar_frame(
    cfg: &LidarConfig,
    dirs: &[V3],
    pixels: &[u32],
    proj: &Projection,
    scenes: &[&Scene],
    pose: Pose,
    noise_seed: u64,
    channels: usize,
) -> Vec<f32> {
    let mut depth = vec![f32::INFINITY; proj.height * proj.width];
    lidar_sweep(cfg, dirs, scenes, pose, noise_seed, |i, r| {
        let d = (r as f32) as f64;
        let px = pixels[i];
        if d > 0.0 && d <= proj.max_range && px != u32::MAX {
            let slot = &mut depth[px as usize];
            if (d as f32) < *slot {
                *slot = d as f32;
            }
        }
    });
    depth.iter_mut().filter(|d| d.is_infinite()).for_each(|d| *d = 0.0);
    let plane = proj.normalize(depth);
    let mut out = Vec::with_capacity(plane.len() * channels);
    for _ in 0..channels {
        out.extend_from_slice(&plane);
    }
    out
}

/// Lighting of one camera visit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lighting {
    /// Sunlight from a unit direction (towards the sun).
    Day { sun: V3 },
    /// Street lamps and lit windows; `windows_key` picks which windows are lit.
    Night { windows_key: u64 },
}

const GAMMA: f64 = 1.0 / 2.2;

fn mul(a: [f64; 3], k: f64) -> [f64; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

/// Albedo and emission of a surface point.
fn material(area: &Area, scenes: &[&Scene], hit: &Hit, si: usize, p: V3, lighting: Lighting) -> ([f64; 3], [f64; 3]) {
    let Some(oi) = hit.object else {
        let g = area.ground_at([p[0], p[1]]);
        let n = hash01((p[0] * 2.0).floor() as i64, (p[1] * 2.0).floor() as i64, 7);
        let base = match g {
            Ground::Road => [0.22, 0.22, 0.24],
            Ground::Sidewalk => [0.55, 0.54, 0.52],
            Ground::Path => [0.62, 0.55, 0.42],
            Ground::Grass => [0.22, 0.42, 0.16],
        };
        return (mul(base, 0.85 + 0.3 * n), [0.0; 3]);
    };
    let obj = &scenes[si].objects[oi as usize];
    let a = [obj.albedo[0] as f64, obj.albedo[1] as f64, obj.albedo[2] as f64];
    let id = obj.id as u64;
    match obj.surface {
        Surface::Facade => {
            // Window grid on walls: 3 m columns, 3.5 m floors; the coordinate along the wall is
            // the hit point projected on the wall's horizontal tangent.
            let n = hit.normal;
            if n[2].abs() > 0.5 {
                return (mul(a, 0.8), [0.0; 3]);
            }
            let s = p[0] * -n[1] + p[1] * n[0];
            let (col, floor) = ((s / 3.0).floor(), (p[2] / 3.5).floor());
            let (fs, fz) = (s / 3.0 - col, p[2] / 3.5 - floor);
            let window = (0.3..0.7).contains(&fs) && (0.3..0.75).contains(&fz) && floor >= 0.0;
            if !window {
                let brick = hash01((s * 4.0).floor() as i64, (p[2] * 8.0).floor() as i64, id);
                return (mul(a, 0.9 + 0.2 * brick), [0.0; 3]);
            }
            let emission = match lighting {
                Lighting::Night { windows_key } if hash01(col as i64, floor as i64, id ^ windows_key) < 0.3 => {
                    [1.0, 0.8, 0.5]
                }
                _ => [0.0; 3],
            };
            ([0.08, 0.1, 0.14], emission)
        }
        Surface::Leaves => {
            let v = hash01((p[0] * 3.0).floor() as i64, ((p[1] + p[2]) * 3.0).floor() as i64, id);
            (mul(a, 0.6 + 0.5 * v), [0.0; 3])
        }
        Surface::Roof => {
            let stripe = if ((p[2] * 4.0).floor() as i64) % 2 == 0 { 1.0 } else { 0.85 };
            (mul(a, stripe), [0.0; 3])
        }
        _ => (a, [0.0; 3]),
    }
}

fn sky(d: V3, lighting: Lighting) -> [f64; 3] {
    match lighting {
        Lighting::Day { .. } => {
            let t = d[2].max(0.0);
            [0.75 - 0.4 * t, 0.8 - 0.25 * t, 0.9 - 0.05 * t]
        }
        Lighting::Night { .. } => [0.01, 0.012, 0.03],
    }
}

/// Radiance along one camera ray.
fn shade(area: &Area, scenes: &[&Scene], o: V3, d: V3, lighting: Lighting) -> [f64; 3] {
    let Some((hit, si)) = cast(scenes, o, d, 200.0) else { return sky(d, lighting) };
    let p = [o[0] + hit.t * d[0], o[1] + hit.t * d[1], o[2] + hit.t * d[2]];
    let (albedo, emission) = material(area, scenes, &hit, si, p, lighting);
    let n = hit.normal;
    let lifted = [p[0] + 0.02 * n[0], p[1] + 0.02 * n[1], p[2] + 0.02 * n[2]];
    let light = match lighting {
        Lighting::Day { sun } => {
            let lambert = (n[0] * sun[0] + n[1] * sun[1] + n[2] * sun[2]).max(0.0);
            let lit = if lambert > 0.0
                && cast(scenes, lifted, sun, 300.0).is_none_or(|(h, _)| h.object.is_none() && h.t > 299.0)
            {
                1.0
            } else {
                0.0
            };
            [0.32 + 0.85 * lambert * lit; 3]
        }
        Lighting::Night { .. } => {
            let mut acc = [0.05; 3];
            for l in &area.lamps {
                let v = [l[0] - p[0], l[1] - p[1], l[2] - p[2]];
                let d2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
                if d2 > 900.0 {
                    continue;
                }
                let dist = d2.sqrt();
                let cos = ((n[0] * v[0] + n[1] * v[1] + n[2] * v[2]) / dist).max(0.0);
                let k = 30.0 * cos / (d2 + 4.0);
                acc = [acc[0] + k, acc[1] + 0.85 * k, acc[2] + 0.6 * k];
            }
            acc
        }
    };
    [albedo[0] * light[0] + emission[0], albedo[1] * light[1] + emission[1], albedo[2] * light[2] + emission[2]]
}

/// An equirectangular RGB panorama (channel-major 3×H×W) at `pose`, 2×2 supersampled.
pub fn camera_frame(
    area: &Area,
    scenes: &[&Scene],
    pose: Pose,
    lighting: Lighting,
    h: usize,
    w: usize,
    noise_seed: u64,
) -> Vec<f32> {
    let o = [pose.x, pose.y, pose.z];
    let mut out = vec![0.0f32; 3 * h * w];
    let mut rng = rng_for(noise_seed, &[0xCA4E]);
    for v in 0..h {
        for u in 0..w {
            let mut acc = [0.0; 3];
            for (sv, su) in [(0.25, 0.25), (0.25, 0.75), (0.75, 0.25), (0.75, 0.75)] {
                // Inverse of the projection: pixel → (yaw, pitch) → sensor-frame direction.
                let yaw = ((u as f64 + su) / w as f64 * 2.0 - 1.0) * PI;
                let pitch = PI / 2.0 - (v as f64 + sv) / h as f64 * PI;
                let a = -yaw;
                let d = [pitch.cos() * a.cos(), pitch.cos() * a.sin(), pitch.sin()];
                let c = shade(area, scenes, o, to_world(d, pose.yaw), lighting);
                acc = [acc[0] + c[0] / 4.0, acc[1] + c[1] / 4.0, acc[2] + c[2] / 4.0];
            }
            for (ch, &value) in acc.iter().enumerate() {
                let noisy = match lighting {
                    Lighting::Day { .. } => value + 0.01 * normal(&mut rng),
                    // Night: read noise + shot noise, as a dark exposure pushed up.
                    Lighting::Night { .. } => {
                        value + 0.06 * normal(&mut rng) + 0.15 * value.max(0.0).sqrt() * normal(&mut rng)
                    }
                };
                out[(ch * h + v) * w + u] = noisy.clamp(0.0, 1.0).powf(GAMMA) as f32;
            }
        }
    }
    out
}
