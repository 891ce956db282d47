//! KITTI odometry: velodyne scans (`.bin`, float32 x y z reflectance), pose files (one
//! 3×4 row-major matrix per line) and `calib.txt` (`Tr:` velodyne → camera).
use super::poses::Rigid;
use super::{FormatError, FormatResult, PointCloud};
use std::path::Path;

/// Reads a velodyne scan: 16 bytes per point, little-endian f32 x, y, z, reflectance.
pub fn read_bin(path: &Path, bytes: &[u8]) -> FormatResult<PointCloud> {
    if !bytes.len().is_multiple_of(16) {
        return Err(FormatError::byte(
            path,
            bytes.len() - bytes.len() % 16,
            format!("{} bytes is not a whole number of 16-byte points (truncated?)", bytes.len()),
        ));
    }
    let n = bytes.len() / 16;
    let mut points = Vec::with_capacity(n);
    let mut intensity = Vec::with_capacity(n);
    for c in bytes.chunks_exact(16) {
        let f = |k: usize| f32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]]);
        points.push([f(0), f(1), f(2)]);
        intensity.push(f(3));
    }
    Ok(PointCloud { points, intensity: Some(intensity) })
}

/// Writes a velodyne scan (tests, tools).
pub fn write_bin(cloud: &PointCloud) -> Vec<u8> {
    let mut out = Vec::with_capacity(cloud.len() * 16);
    for (i, p) in cloud.points.iter().enumerate() {
        let r = cloud.intensity.as_ref().and_then(|v| v.get(i)).copied().unwrap_or(0.0);
        for v in [p[0], p[1], p[2], r] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

fn parse_12(path: &Path, line_no: usize, toks: &[&str]) -> FormatResult<Rigid> {
    if toks.len() != 12 {
        return Err(FormatError::line(path, line_no, format!("{} numbers, a 3×4 matrix needs 12", toks.len())));
    }
    let mut m = [0.0f64; 12];
    for (k, t) in toks.iter().enumerate() {
        m[k] = t.parse::<f64>().map_err(|_| FormatError::line(path, line_no, format!("`{t}` is not a number")))?;
        if !m[k].is_finite() {
            return Err(FormatError::line(path, line_no, format!("`{t}` is not finite")));
        }
    }
    Ok(Rigid {
        rotation: [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]],
        translation: [m[3], m[7], m[11]],
    })
}

/// Reads a KITTI pose file: one 3×4 row-major [R | t] per line (camera 0 → world).
pub fn read_poses(path: &Path, text: &str) -> FormatResult<Vec<Rigid>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks.is_empty() {
            continue;
        }
        out.push(parse_12(path, i + 1, &toks)?);
    }
    Ok(out)
}

/// Reads `Tr` (velodyne → camera 0) from a KITTI `calib.txt`.
pub fn read_calib_tr(path: &Path, text: &str) -> FormatResult<Rigid> {
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = line.trim_start().strip_prefix("Tr:") {
            let toks: Vec<&str> = rest.split_whitespace().collect();
            return parse_12(path, i + 1, &toks);
        }
    }
    Err(FormatError::new(path, "no `Tr:` line (velodyne → camera calibration)"))
}
