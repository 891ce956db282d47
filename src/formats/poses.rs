//! Rigid poses: the pose CSVs of ALITA (timestamp, x, y, z, quaternion), rotations from
//! quaternions and Euler angles, and moving points between frames.
use super::{FormatError, FormatResult};
use std::path::Path;

/// A rigid transform p ↦ R·p + t (sensor → world for a pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Row-major rotation.
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

impl Default for Rigid {
    fn default() -> Self {
        Rigid { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] }
    }
}

impl Rigid {
    /// R·p + t.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let mut o = self.translation;
        for i in 0..3 {
            o[i] += r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2];
        }
        o
    }

    /// Rᵀ·(p − t): world → sensor for a pose.
    pub fn apply_inverse(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [p[0] - self.translation[0], p[1] - self.translation[1], p[2] - self.translation[2]];
        let r = &self.rotation;
        [0, 1, 2].map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
    }

    /// self ∘ other (apply `other` first).
    pub fn compose(&self, other: &Rigid) -> Rigid {
        let (a, b) = (&self.rotation, &other.rotation);
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        Rigid { rotation: r, translation: self.apply(other.translation) }
    }

    /// Heading: the yaw of the sensor's x axis in the world's x–y plane.
    pub fn yaw(&self) -> f64 {
        self.rotation[1][0].atan2(self.rotation[0][0])
    }

    /// From a unit quaternion (x, y, z, w); normalized first.
    pub fn from_quaternion(t: [f64; 3], q: [f64; 4]) -> Rigid {
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let [x, y, z, w] = if n > 0.0 { q.map(|v| v / n) } else { [0.0, 0.0, 0.0, 1.0] };
        Rigid {
            rotation: [
                [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
                [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
                [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
            ],
            translation: t,
        }
    }

    /// From Euler angles `xyz` (extrinsic, SciPy's `from_euler('xyz', [roll, pitch, yaw])`):
    /// R = Rz(yaw)·Ry(pitch)·Rx(roll).
    pub fn from_euler_xyz(t: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> Rigid {
        let (sr, cr) = roll.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sy, cy) = yaw.sin_cos();
        Rigid {
            rotation: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            translation: t,
        }
    }
}

/// One row of a pose CSV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    pub timestamp: f64,
    pub pose: Rigid,
}

/// Column names accepted for each quantity (case-insensitive).
const ALIASES: [(&str, &[&str]); 8] = [
    ("timestamp", &["timestamp", "time", "stamp", "t", "#timestamp", "# timestamp", "sec"]),
    ("x", &["x", "px", "pos_x", "tx", "position_x"]),
    ("y", &["y", "py", "pos_y", "ty", "position_y"]),
    ("z", &["z", "pz", "pos_z", "tz", "position_z"]),
    ("qx", &["qx", "q_x", "orientation_x", "rx"]),
    ("qy", &["qy", "q_y", "orientation_y", "ry"]),
    ("qz", &["qz", "q_z", "orientation_z", "rz"]),
    ("qw", &["qw", "q_w", "orientation_w", "rw"]),
];

/// Reads a pose CSV: `timestamp, x, y, z[, qx, qy, qz, qw]`, comma or whitespace separated.
///
/// With a header row the columns are found by name (aliases: `time`, `pos_x`, `q_x`, …);
/// without one they are positional: 8 columns (timestamp, x, y, z, qx, qy, qz, qw),
/// 7 (x, y, z, qx, qy, qz, qw; the row number is the timestamp) or 4 (timestamp, x, y, z;
/// no rotation). A malformed line is an error naming its number.
pub fn read_pose_csv(path: &Path, text: &str) -> FormatResult<Vec<StampedPose>> {
    let split = |l: &str| -> Vec<String> {
        l.split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .map(|s| s.to_string())
            .collect()
    };
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((first_i, first)) = lines.next() else {
        return Err(FormatError::new(path, "empty pose file"));
    };
    let first_toks = split(first);
    let is_header = first_toks.iter().any(|t| t.parse::<f64>().is_err());
    // cols[k] = column of quantity k (timestamp, x, y, z, qx, qy, qz, qw), if present.
    let (cols, width): ([Option<usize>; 8], usize) = if is_header {
        let names: Vec<String> = first_toks.iter().map(|t| t.trim_matches('"').trim().to_ascii_lowercase()).collect();
        let mut cols = [None; 8];
        for (k, (_, aliases)) in ALIASES.iter().enumerate() {
            cols[k] = names.iter().position(|n| aliases.contains(&n.as_str()));
        }
        for (k, q) in ["x", "y", "z"].iter().enumerate() {
            if cols[k + 1].is_none() {
                return Err(FormatError::line(
                    path,
                    first_i + 1,
                    format!("header has no `{q}` column (columns: {})", names.join(", ")),
                ));
            }
        }
        let q = cols[4..].iter().filter(|c| c.is_some()).count();
        if q != 0 && q != 4 {
            return Err(FormatError::line(
                path,
                first_i + 1,
                "header names some quaternion columns (qx qy qz qw) but not all four",
            ));
        }
        (cols, names.len())
    } else {
        let n = first_toks.len();
        let c = |v: [Option<usize>; 8]| (v, n);
        match n {
            8 => c([Some(0), Some(1), Some(2), Some(3), Some(4), Some(5), Some(6), Some(7)]),
            7 => c([None, Some(0), Some(1), Some(2), Some(3), Some(4), Some(5), Some(6)]),
            4 => c([Some(0), Some(1), Some(2), Some(3), None, None, None, None]),
            _ => {
                return Err(FormatError::line(
                    path,
                    first_i + 1,
                    format!("{n} columns and no header: expected 8 (timestamp x y z qx qy qz qw), 7 (x y z qx qy qz qw) or 4 (timestamp x y z)"),
                ))
            }
        }
    };
    let data_lines: Box<dyn Iterator<Item = (usize, &str)>> =
        if is_header { Box::new(lines) } else { Box::new(std::iter::once((first_i, first)).chain(lines)) };
    let mut out = Vec::new();
    for (row, (i, line)) in data_lines.enumerate() {
        let toks = split(line);
        if toks.len() != width {
            return Err(FormatError::line(path, i + 1, format!("{} columns, expected {width}", toks.len())));
        }
        let mut v = [0.0f64; 8];
        for k in 0..8 {
            if let Some(c) = cols[k] {
                let t = &toks[c];
                v[k] = t
                    .parse::<f64>()
                    .map_err(|_| FormatError::line(path, i + 1, format!("column {}: `{t}` is not a number", c + 1)))?;
                if !v[k].is_finite() {
                    return Err(FormatError::line(path, i + 1, format!("column {}: `{t}` is not finite", c + 1)));
                }
            }
        }
        let timestamp = if cols[0].is_some() { v[0] } else { row as f64 };
        let t = [v[1], v[2], v[3]];
        let pose = if cols[4].is_some() {
            if v[4..].iter().all(|&q| q == 0.0) {
                return Err(FormatError::line(path, i + 1, "quaternion is all zeros"));
            }
            Rigid::from_quaternion(t, [v[4], v[5], v[6], v[7]])
        } else {
            Rigid { translation: t, ..Rigid::default() }
        };
        out.push(StampedPose { timestamp, pose });
    }
    if out.is_empty() {
        return Err(FormatError::new(path, "no pose rows"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
    }

    #[test]
    fn quaternion_of_a_quarter_turn_about_z() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let r = Rigid::from_quaternion([1.0, 2.0, 3.0], [0.0, 0.0, s, s]);
        assert!(close(r.apply([1.0, 0.0, 0.0]), [1.0, 3.0, 3.0]));
        assert!((r.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(close(r.apply_inverse(r.apply([0.3, -2.0, 5.0])), [0.3, -2.0, 5.0]));
    }

    #[test]
    fn euler_xyz_matches_the_quaternion_of_the_same_rotation() {
        // Yaw only: Rz(θ) is the quaternion (0, 0, sin θ/2, cos θ/2).
        let th: f64 = 0.7;
        let a = Rigid::from_euler_xyz([0.0; 3], 0.0, 0.0, th);
        let b = Rigid::from_quaternion([0.0; 3], [0.0, 0.0, (th / 2.0).sin(), (th / 2.0).cos()]);
        for i in 0..3 {
            assert!(close(a.rotation[i], b.rotation[i]));
        }
        // Extrinsic xyz: roll applied first. Roll π/2 sends y to z; then yaw π/2 leaves z.
        let c = Rigid::from_euler_xyz([0.0; 3], std::f64::consts::FRAC_PI_2, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(close(c.apply([0.0, 1.0, 0.0]), [0.0, 0.0, 1.0]));
        assert!(close(c.apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
    }

    #[test]
    fn csv_with_named_reordered_columns_and_without_header() {
        let p = Path::new("poses.csv");
        let named = "qw,qx,qy,qz,time,x,y,z\n1,0,0,0,10.5,1,2,3\n1,0,0,0,11.5,4,5,6\n";
        let a = read_pose_csv(p, named).unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a[1].timestamp, 11.5);
        assert_eq!(a[1].pose.translation, [4.0, 5.0, 6.0]);
        let positional = "10.5 1 2 3 0 0 0 1\n11.5 4 5 6 0 0 0 1\n";
        assert_eq!(read_pose_csv(p, positional).unwrap(), a);
        let no_rot = "10.5,1,2,3\n";
        assert_eq!(
            read_pose_csv(p, no_rot).unwrap()[0].pose,
            Rigid { translation: [1.0, 2.0, 3.0], ..Rigid::default() }
        );
    }

    #[test]
    fn malformed_line_is_named() {
        let p = Path::new("poses.csv");
        let e = read_pose_csv(p, "timestamp,x,y,z,qx,qy,qz,qw\n0,1,2,3,0,0,0,1\n1,1,oops,3,0,0,0,1\n").unwrap_err();
        assert_eq!(e.at, Some(super::super::Location::Line(3)), "{e}");
        assert!(e.to_string().contains("oops"), "{e}");
        let e = read_pose_csv(p, "0,1,2,3,0,0,0,1\n0,1,2\n").unwrap_err();
        assert_eq!(e.at, Some(super::super::Location::Line(2)), "{e}");
    }
}
