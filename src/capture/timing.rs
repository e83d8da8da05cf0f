//! Pairing images with robot poses by time, for captures where the robot streams its pose
//! (OpenIGTLink TRANSFORM from a KUKA Sunrise set-up) while the camera takes pictures: the pose
//! at an image's mid-exposure, corrected by the camera-to-robot clock latency, interpolated
//! between the two nearest poses (linear in translation, slerp in rotation), and how far the
//! flange moved during the exposure, so a blurred or mislocated frame is flagged.

use serde::Serialize;

use crate::geometry::pose::{Base, Flange};
use crate::geometry::{Iso3, Pose};
use crate::{Error, Result};

/// A robot pose with the time it held (ns, any epoch shared with the images).
#[derive(Debug, Clone, Copy)]
pub struct TimedPose {
    pub t_ns: i64,
    pub pose: Pose<Base, Flange>,
}

/// How an image was paired.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Pairing {
    #[serde(skip)]
    pub pose: Pose<Base, Flange>,
    /// Flange motion between the start and the end of the exposure (mm, degrees).
    pub motion_mm: f64,
    pub motion_deg: f64,
    /// Time from the image's (latency-corrected) mid-exposure to the nearest robot sample (ns).
    pub nearest_sample_ns: i64,
}

/// Options of the pairing.
#[derive(Debug, Clone, Copy)]
pub struct PairingOptions {
    /// Image time minus robot time for the same instant (ns): added to the robot clock.
    pub latency_ns: i64,
    pub exposure_ns: i64,
    /// An image further than this from every robot sample is refused (ns).
    pub max_gap_ns: i64,
    /// Motion during the exposure above these is flagged (mm, degrees).
    pub motion_mm: f64,
    pub motion_deg: f64,
}

impl Default for PairingOptions {
    fn default() -> Self {
        PairingOptions {
            latency_ns: 0,
            exposure_ns: 20_000_000,
            max_gap_ns: 100_000_000,
            motion_mm: 0.2,
            motion_deg: 0.05,
        }
    }
}

/// Time from `t_ns` to the nearest sample (ns; poses in time order).
pub fn nearest_sample_ns(poses: &[TimedPose], t_ns: i64) -> i64 {
    let k = poses.partition_point(|p| p.t_ns < t_ns);
    [k.checked_sub(1), Some(k)]
        .into_iter()
        .flatten()
        .filter_map(|i| poses.get(i))
        .map(|p| (p.t_ns - t_ns).abs())
        .min()
        .unwrap_or(i64::MAX)
}

/// The pose at `t_ns` (robot clock), interpolated; `None` outside the samples' span.
pub fn pose_at(poses: &[TimedPose], t_ns: i64) -> Option<Pose<Base, Flange>> {
    let k = poses.partition_point(|p| p.t_ns <= t_ns);
    if k == 0 {
        return None;
    }
    if k == poses.len() {
        // At or past the last sample: only the last instant itself is inside the span.
        return (poses[k - 1].t_ns == t_ns).then_some(poses[k - 1].pose);
    }
    let (a, b) = (&poses[k - 1], &poses[k]);
    let f = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns).max(1) as f64;
    let (ia, ib) = (a.pose.iso(), b.pose.iso());
    let t = ia.translation.vector.lerp(&ib.translation.vector, f);
    let r = ia.rotation.slerp(&ib.rotation, f);
    Some(Pose::from_iso(Iso3::from_parts(t.into(), r)))
}

/// Pairs each image time (camera clock, ns, the start of the exposure) with the robot pose at
/// its mid-exposure. Poses must be in time order; errors name the image at fault.
pub fn pair(
    image_t_ns: &[i64],
    poses: &[TimedPose],
    opts: &PairingOptions,
) -> Result<(Vec<Pairing>, Vec<String>)> {
    if poses.is_empty() {
        return Err(Error::invalid(
            "robot poses",
            "no timed poses to pair the images with",
        ));
    }
    if let Some(w) = poses.windows(2).position(|w| w[1].t_ns < w[0].t_ns) {
        return Err(Error::invalid(
            "robot poses",
            format!("pose {} is earlier than pose {w}: not in time order", w + 1),
        ));
    }
    let mut out = Vec::with_capacity(image_t_ns.len());
    let mut warnings = Vec::new();
    for (i, &t) in image_t_ns.iter().enumerate() {
        // Robot time of the image's start, middle and end of exposure.
        let start = t - opts.latency_ns;
        let (mid, end) = (start + opts.exposure_ns / 2, start + opts.exposure_ns);
        let nearest = nearest_sample_ns(poses, mid);
        if nearest > opts.max_gap_ns {
            return Err(Error::invalid(
                format!("image {i}"),
                format!("no robot pose within {} ms of it (nearest {} ms): check the clocks and --latency", opts.max_gap_ns / 1_000_000, nearest / 1_000_000),
            ));
        }
        let at = |t| {
            pose_at(poses, t).ok_or_else(|| {
                Error::invalid(
                    format!("image {i}"),
                    "taken outside the span of the robot poses",
                )
            })
        };
        let (p0, pm, p1) = (
            at(start.max(poses[0].t_ns))?,
            at(mid)?,
            at(end.min(poses[poses.len() - 1].t_ns))?,
        );
        let d = p0.inverse() * p1;
        let motion_mm = d.iso().translation.vector.norm();
        let motion_deg = d.iso().rotation.angle().to_degrees();
        if motion_mm > opts.motion_mm || motion_deg > opts.motion_deg {
            warnings.push(format!("image {i}: the robot moved {motion_mm:.2} mm / {motion_deg:.3}° during the exposure"));
        }
        out.push(Pairing {
            pose: pm,
            motion_mm,
            motion_deg,
            nearest_sample_ns: nearest,
        });
    }
    for w in &warnings {
        tracing::warn!("{w}");
    }
    Ok((out, warnings))
}

/// The largest deviation (mm, degrees) of the flange over robot time `[t0, t1]` from its pose at
/// `t0`: every sample inside and the interpolated end points. `None` when the window leaves the
/// span of the samples.
pub fn motion_within(poses: &[TimedPose], t0: i64, t1: i64) -> Option<(f64, f64)> {
    let p0 = pose_at(poses, t0)?;
    let p1 = pose_at(poses, t1)?;
    let (a, b) = (
        poses.partition_point(|p| p.t_ns < t0),
        poses.partition_point(|p| p.t_ns <= t1),
    );
    let inv = p0.inverse();
    let worst = poses[a..b]
        .iter()
        .map(|p| p.pose)
        .chain([p1])
        .map(|p| {
            let d = inv * p;
            (
                d.iso().translation.vector.norm(),
                d.iso().rotation.angle().to_degrees(),
            )
        })
        .fold((0.0f64, 0.0f64), |(m, r), (dm, dr)| (m.max(dm), r.max(dr)));
    Some(worst)
}

/// Reads a timed pose log of `T_base_flange` samples, sorted by time: either what `camreg igtl
/// listen` writes (`.jsonl`: TRANSFORM messages of `device`, `timestamp` in seconds, `matrix`
/// row-major), or text lines of a time in seconds and 16 numbers of a row-major 4×4. Translations
/// are in `unit`; errors name the line.
pub fn read_pose_log(
    path: &std::path::Path,
    unit: crate::io::Unit,
    device: &str,
) -> Result<Vec<TimedPose>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let jsonl = path.extension().is_some_and(|e| e == "jsonl");
    let mut out = Vec::new();
    let mut devices = std::collections::BTreeSet::new();
    for (ln, line) in text.lines().enumerate() {
        let at = format!("{} line {}", path.display(), ln + 1);
        let bad = |m: String| Error::format(path, format!("line {}: {m}", ln + 1));
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (t_s, rows) = if jsonl {
            let v: serde_json::Value =
                serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
            let dev = v["device"].as_str().unwrap_or_default();
            devices.insert(dev.to_string());
            if v["type"] != "TRANSFORM" || dev != device {
                continue;
            }
            let t = v["timestamp"]
                .as_f64()
                .ok_or_else(|| bad("no numeric `timestamp`".into()))?;
            let m: [[f64; 4]; 4] = serde_json::from_value(v["matrix"].clone())
                .map_err(|e| bad(format!("`matrix` is not a 4x4: {e}")))?;
            (t, m)
        } else {
            let (t, rest) = line
                .split_once(|c: char| c.is_whitespace() || c == ',')
                .ok_or_else(|| bad("expected a time and 16 numbers".into()))?;
            let t: f64 = t
                .parse()
                .map_err(|_| bad(format!("time `{t}` is not a number of seconds")))?;
            let p = super::import::parse_pose_line(rest, crate::io::Unit::Mm, &at)
                .map_err(bad)?
                .ok_or_else(|| bad("a time without a pose".into()))?;
            (t, p.to_rows())
        };
        if !t_s.is_finite() || t_s < 0.0 {
            return Err(bad(format!("time {t_s} s")));
        }
        let mut rows = rows;
        for row in rows.iter_mut().take(3) {
            row[3] *= unit.to_mm();
        }
        out.push(TimedPose {
            t_ns: (t_s * 1e9).round() as i64,
            pose: Pose::from_rows(&rows, &at)?,
        });
    }
    if out.is_empty() {
        let seen = if jsonl && !devices.is_empty() {
            format!(
                "; devices in the log: {}",
                devices.into_iter().collect::<Vec<_>>().join(", ")
            )
        } else {
            String::new()
        };
        return Err(Error::format(
            path,
            format!("no poses of device `{device}`{seen}"),
        ));
    }
    out.sort_by_key(|p| p.t_ns);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn pose(x: f64, deg: f64) -> Pose<Base, Flange> {
        Pose::from_iso(Iso3::from_parts(
            Vector3::new(x, 0.0, 500.0).into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians()),
        ))
    }

    #[test]
    fn pose_logs_read_from_listen_output_and_text() {
        let dir = tempfile::tempdir().unwrap();
        let j = dir.path().join("poses.jsonl");
        std::fs::write(
            &j,
            concat!(
                r#"{"type":"TRANSFORM","device":"T_base_flange","timestamp":2.5,"matrix":[[1,0,0,0.1],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]}"#,
                "\n",
                r#"{"type":"STRING","device":"note","timestamp":2.0,"string":"hi"}"#,
                "\n",
                r#"{"type":"TRANSFORM","device":"T_base_flange","timestamp":1.25,"matrix":[[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]}"#,
                "\n"
            ),
        )
        .unwrap();
        let p = read_pose_log(&j, crate::io::Unit::M, "T_base_flange").unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].t_ns, p[1].t_ns), (1_250_000_000, 2_500_000_000));
        assert!((p[1].pose.iso().translation.vector.x - 100.0).abs() < 1e-9);
        let e = read_pose_log(&j, crate::io::Unit::M, "Flange")
            .unwrap_err()
            .to_string();
        assert!(e.contains("devices in the log: T_base_flange, note"), "{e}");
        let t = dir.path().join("poses.txt");
        std::fs::write(
            &t,
            "# t  T\n0.5 1 0 0 3 0 1 0 0 0 0 1 0 0 0 0 1\n0.5 1 0 0\n",
        )
        .unwrap();
        let e = read_pose_log(&t, crate::io::Unit::Mm, "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3"), "{e}");
    }

    #[test]
    fn motion_within_a_window() {
        let ms = 1_000_000i64;
        let poses: Vec<TimedPose> = (0..10)
            .map(|k| TimedPose {
                t_ns: 100 * ms * k,
                pose: pose(if k < 5 { 0.0 } else { (k - 4) as f64 }, 0.0),
            })
            .collect();
        assert_eq!(motion_within(&poses, 0, 400 * ms), Some((0.0, 0.0)));
        let (mm, _) = motion_within(&poses, 300 * ms, 700 * ms).unwrap();
        assert!((mm - 3.0).abs() < 1e-12, "{mm}");
        assert_eq!(motion_within(&poses, 800 * ms, 1000 * ms), None);
    }

    #[test]
    fn pairs_by_mid_exposure_with_latency_and_flags_motion() {
        // The robot moves 100 mm/s along x and turns 10°/s from t = 1 s to 2 s, then stands still.
        let ms = 1_000_000i64;
        let mut poses: Vec<TimedPose> = (0..=100)
            .map(|k| TimedPose {
                t_ns: 1000 * ms + 10 * ms * k,
                pose: pose(k as f64, 0.1 * k as f64),
            })
            .collect();
        poses.extend((1..=10).map(|k| TimedPose {
            t_ns: 2000 * ms + 100 * ms * k,
            pose: pose(100.0, 10.0),
        }));
        let opts = PairingOptions {
            latency_ns: 30 * ms,
            ..Default::default()
        };
        // Camera clock 30 ms ahead: an image stamped 1.53 s started at robot 1.50 s, mid 1.51 s.
        let (p, w) = pair(&[1530 * ms, 2530 * ms], &poses, &opts).unwrap();
        let t = p[0].pose.iso().translation.vector;
        assert!((t.x - 51.0).abs() < 1e-9, "{t}");
        assert!((p[0].pose.iso().rotation.angle().to_degrees() - 5.1).abs() < 1e-9);
        assert!((p[0].motion_mm - 2.0).abs() < 1e-9, "20 ms at 100 mm/s");
        assert!(w.len() == 1 && w[0].starts_with("image 0"), "{w:?}");
        // Standing still: no motion, no warning for the second image.
        assert!(p[1].motion_mm < 1e-9);
        // Far from every sample, or outside the span: a clear error.
        let e = pair(&[10_000 * ms], &poses, &opts).unwrap_err().to_string();
        assert!(
            e.contains("image 0") && e.contains("no robot pose within"),
            "{e}"
        );
        poses.swap(3, 4);
        assert!(pair(&[1530 * ms], &poses, &opts)
            .unwrap_err()
            .to_string()
            .contains("time order"));
    }
}
