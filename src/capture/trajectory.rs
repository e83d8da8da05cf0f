//! Poses as datasets and tools save them, for `capture --backend files`:
//! - camreg's pose file: one row-major `T_base_flange` per line (the `RobotPosesVec.txt`
//!   layout), line i for frame i;
//! - Open3D's / Redwood's `trajectory.log`: blocks of a metadata line and four matrix rows, each
//!   the camera's pose in the world (`T_world_cam`, metres), block i for frame i;
//! - TUM's `groundtruth.txt`: `timestamp tx ty tz qx qy qz qw` (metres, Hamilton quaternion),
//!   the camera's pose in the world, interpolated at each frame's time.
//!
//! A camera pose becomes a flange pose through the hand-eye: `T_base_flange = T_world_cam ·
//! T_flange_cam⁻¹`, the world of the trajectory standing for the robot base. Without a
//! hand-eye the camera is its own flange (`T_flange_cam = I`), which the import states.

use std::path::Path;

use nalgebra::{Quaternion, Translation3, UnitQuaternion};

use super::timing::{nearest_sample_ns, pose_at, TimedPose};
use crate::geometry::pose::{Base, Flange};
use crate::geometry::{Iso3, Pose};
use crate::io::Unit;
use crate::{Error, Result};

/// How a pose file is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseFormat {
    /// camreg's: 16 numbers per line, row-major `T_base_flange` (mm unless told).
    Camreg,
    /// Open3D's `trajectory.log`: camera poses `T_world_cam` in metres.
    Open3d,
    /// TUM's `groundtruth.txt`: timed camera poses in metres with quaternions.
    Tum,
}

impl crate::choice::Choice for PoseFormat {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (
            PoseFormat::Camreg,
            "camreg",
            "camreg's: 16 numbers per line, row-major T_base_flange (mm unless told)",
        ),
        (
            PoseFormat::Open3d,
            "open3d",
            "Open3D's trajectory.log: camera poses T_world_cam in metres",
        ),
        (
            PoseFormat::Tum,
            "tum",
            "TUM's groundtruth.txt: timed camera poses in metres with quaternions",
        ),
    ];
}

impl PoseFormat {
    /// The unit of translations the format is written in.
    pub fn default_unit(self) -> Unit {
        match self {
            PoseFormat::Camreg => Unit::Mm,
            PoseFormat::Open3d | PoseFormat::Tum => Unit::M,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            PoseFormat::Camreg => "camreg pose file (T_base_flange per line)",
            PoseFormat::Open3d => "Open3D trajectory.log (T_world_cam per block)",
            PoseFormat::Tum => "TUM groundtruth (timed T_world_cam)",
        }
    }
}

/// The poses of a file, as the file states them.
#[derive(Debug, Clone)]
pub enum Trajectory {
    /// Flange poses, one per frame in order.
    Flange(Vec<Pose<Base, Flange>>),
    /// Camera poses `T_world_cam` (mm), one per frame in order.
    Camera(Vec<Iso3>),
    /// Camera poses `T_world_cam` (mm) at times (ns), in time order.
    CameraTimed(Vec<(i64, Iso3)>),
}

/// Tells the layout from the name and the first data line: `.log` is Open3D's, a line of 8
/// numbers TUM's, one of 16 camreg's.
pub fn detect(path: &Path) -> Result<PoseFormat> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("log"))
    {
        return Ok(PoseFormat::Open3d);
    }
    let text = read_text(path)?;
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .ok_or_else(|| Error::format(path, "no poses"))?;
    match numbers(first).len() {
        8 => Ok(PoseFormat::Tum),
        3 => Ok(PoseFormat::Open3d),
        _ => Ok(PoseFormat::Camreg),
    }
}

/// Reads `path` as `format`, translations in `unit`, scaled to mm.
pub fn read(path: &Path, format: PoseFormat, unit: Unit) -> Result<Trajectory> {
    match format {
        PoseFormat::Camreg => super::import::read_pose_file(path, unit).map(Trajectory::Flange),
        PoseFormat::Open3d => read_open3d_log(path, unit).map(Trajectory::Camera),
        PoseFormat::Tum => read_tum(path, unit).map(Trajectory::CameraTimed),
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

fn numbers(line: &str) -> Vec<&str> {
    line.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .collect()
}

fn parse_all(tokens: &[&str], path: &Path, line: usize) -> Result<Vec<f64>> {
    tokens
        .iter()
        .map(|t| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| Error::format(path, format!("line {line}: `{t}` is not a number")))
        })
        .collect()
}

/// Open3D's `trajectory.log`: a metadata line of three integers, then four rows of the 4×4.
pub fn read_open3d_log(path: &Path, unit: Unit) -> Result<Vec<Iso3>> {
    let text = read_text(path)?;
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty())
        .collect();
    if lines.is_empty() || !lines.len().is_multiple_of(5) {
        return Err(Error::format(
            path,
            format!(
                "{} non-empty lines: a trajectory.log is blocks of 5 (a metadata line, 4 matrix rows)",
                lines.len()
            ),
        ));
    }
    lines
        .chunks(5)
        .map(|block| {
            let (ln, meta) = block[0];
            if numbers(meta).len() != 3 {
                return Err(Error::format(
                    path,
                    format!("line {ln}: `{meta}` is not a metadata line of three numbers"),
                ));
            }
            let mut rows = [[0.0; 4]; 4];
            for (r, &(ln, l)) in block[1..].iter().enumerate() {
                let v = parse_all(&numbers(l), path, ln)?;
                if v.len() != 4 {
                    return Err(Error::format(
                        path,
                        format!("line {ln}: {} numbers in a matrix row, expected 4", v.len()),
                    ));
                }
                rows[r].copy_from_slice(&v);
            }
            for row in rows.iter_mut().take(3) {
                row[3] *= unit.to_mm();
            }
            let at = format!("{} line {ln}", path.display());
            Pose::<Base, Flange>::from_rows(&rows, &at).map(|p| *p.iso())
        })
        .collect()
}

/// TUM's `groundtruth.txt`: `timestamp tx ty tz qx qy qz qw` per line, `#` comments; sorted by
/// time on reading.
pub fn read_tum(path: &Path, unit: Unit) -> Result<Vec<(i64, Iso3)>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v = parse_all(&numbers(line), path, i + 1)?;
        if v.len() != 8 {
            return Err(Error::format(
                path,
                format!(
                    "line {}: {} numbers, expected 8 (timestamp tx ty tz qx qy qz qw)",
                    i + 1,
                    v.len()
                ),
            ));
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(Error::format(
                path,
                format!(
                    "line {}: quaternion (qx {}, qy {}, qz {}, qw {}) is not a unit quaternion",
                    i + 1,
                    v[4],
                    v[5],
                    v[6],
                    v[7]
                ),
            ));
        }
        let s = unit.to_mm();
        out.push((
            seconds_to_ns(v[0], path, i + 1)?,
            Iso3::from_parts(
                Translation3::new(v[1] * s, v[2] * s, v[3] * s),
                UnitQuaternion::from_quaternion(q),
            ),
        ));
    }
    if out.is_empty() {
        return Err(Error::format(path, "no poses"));
    }
    out.sort_by_key(|(t, _)| *t);
    Ok(out)
}

/// A timestamp in seconds (TUM's, any epoch) as ns.
pub fn seconds_to_ns(s: f64, path: &Path, line: usize) -> Result<i64> {
    if s.is_finite() && (0.0..9.0e9).contains(&s) {
        Ok((s * 1e9).round() as i64)
    } else {
        Err(Error::format(
            path,
            format!("line {line}: timestamp {s} s is not a time"),
        ))
    }
}

/// The flange pose of each frame: by order for the ordered layouts (which must have a pose per
/// frame), by time for TUM's (interpolated, a frame more than `max_gap_ns` from every pose
/// refused). `times_ns` are the frames' times, `None` where a frame has none. `path` names the
/// pose file in errors.
pub fn flange_poses(
    traj: &Trajectory,
    times_ns: &[Option<i64>],
    flange_from_cam: &Iso3,
    max_gap_ns: i64,
    path: &Path,
) -> Result<Vec<Pose<Base, Flange>>> {
    let n = times_ns.len();
    let count = |have: usize| {
        if have == n {
            Ok(())
        } else {
            Err(Error::invalid(
                path.display().to_string(),
                format!("{have} poses for {n} frames: a pose per frame, in frame order, is needed"),
            ))
        }
    };
    let cam_to_flange = |c: &Iso3| Pose::from_iso(c * flange_from_cam.inverse());
    match traj {
        Trajectory::Flange(p) => count(p.len()).map(|_| p.clone()),
        Trajectory::Camera(c) => count(c.len()).map(|_| c.iter().map(cam_to_flange).collect()),
        Trajectory::CameraTimed(c) => {
            let timed: Vec<TimedPose> = c
                .iter()
                .map(|(t, p)| TimedPose {
                    t_ns: *t,
                    pose: Pose::from_iso(*p),
                })
                .collect();
            times_ns
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    let t = t.ok_or_else(|| {
                        Error::invalid(
                            path.display().to_string(),
                            format!("timed poses, but frame {i} has no time (name the frames by timestamp or give TUM's rgb.txt)"),
                        )
                    })?;
                    let gap = nearest_sample_ns(&timed, t);
                    let pose = pose_at(&timed, t).filter(|_| gap <= max_gap_ns).ok_or_else(|| {
                        Error::invalid(
                            path.display().to_string(),
                            format!(
                                "no pose within {} ms of frame {i} at {:.6} s (nearest {:.1} ms away)",
                                max_gap_ns / 1_000_000,
                                t as f64 * 1e-9,
                                gap as f64 * 1e-6
                            ),
                        )
                    })?;
                    Ok(cam_to_flange(pose.iso()))
                })
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn open3d_log_and_tum_read_as_camera_poses_in_mm() {
        let d = tempfile::tempdir().unwrap();
        let log = file(
            d.path(),
            "trajectory.log",
            "0 0 1\n1 0 0 0.1\n0 1 0 0.2\n0 0 1 0.3\n0 0 0 1\n1 1 2\n0 -1 0 1\n1 0 0 0\n0 0 1 0\n0 0 0 1\n",
        );
        assert_eq!(detect(&log).unwrap(), PoseFormat::Open3d);
        let Trajectory::Camera(c) = read(&log, PoseFormat::Open3d, Unit::M).unwrap() else {
            panic!()
        };
        assert_eq!(c.len(), 2);
        assert!(
            (c[0].translation.vector - nalgebra::Vector3::new(100.0, 200.0, 300.0)).norm() < 1e-9
        );
        // 90° about z
        assert!((c[1].rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        let tum = file(
            d.path(),
            "groundtruth.txt",
            "# timestamp tx ty tz qx qy qz qw\n10.0 0 0 0 0 0 0 1\n10.1 0.01 0 0 0 0 0.7071067811865476 0.7071067811865476\n",
        );
        assert_eq!(detect(&tum).unwrap(), PoseFormat::Tum);
        let t = read(&tum, PoseFormat::Tum, Unit::M).unwrap();
        // halfway in time: 5 mm along x and 45° about z, through a 100 mm hand-eye offset
        let x = Iso3::translation(0.0, 0.0, 100.0);
        let p = flange_poses(&t, &[Some(10_050_000_000)], &x, 100_000_000, &tum).unwrap();
        let cam = p[0].iso() * x;
        assert!((cam.translation.vector.x - 5.0).abs() < 1e-6, "{cam:?}");
        assert!((cam.rotation.angle() - std::f64::consts::FRAC_PI_4).abs() < 1e-6);
    }

    #[test]
    fn missing_poses_and_bad_lines_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        let log = file(
            d.path(),
            "t.log",
            "0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
        );
        let t = read(&log, PoseFormat::Open3d, Unit::M).unwrap();
        let e = flange_poses(&t, &[None, None], &Iso3::identity(), 0, &log)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.log") && e.contains("1 poses for 2 frames"),
            "{e}"
        );
        let cut = file(d.path(), "cut.log", "0 0 1\n1 0 0 0\n0 1 0 0\n");
        let e = read(&cut, PoseFormat::Open3d, Unit::M)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cut.log") && e.contains("blocks of 5"), "{e}");
        let q = file(d.path(), "gt.txt", "1.0 0 0 0 0 0 0 2\n");
        let e = read(&q, PoseFormat::Tum, Unit::M).unwrap_err().to_string();
        assert!(e.contains("gt.txt") && e.contains("unit quaternion"), "{e}");
        let ok = file(
            d.path(),
            "gt2.txt",
            "1.0 0 0 0 0 0 0 1\n1.1 0 0 0 0 0 0 1\n",
        );
        let t = read(&ok, PoseFormat::Tum, Unit::M).unwrap();
        let e = flange_poses(
            &t,
            &[Some(5_000_000_000)],
            &Iso3::identity(),
            20_000_000,
            &ok,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no pose within 20 ms of frame 0"), "{e}");
    }
}
