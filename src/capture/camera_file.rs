//! Camera intrinsics as people save them: camreg's camera JSON (`fx fy cx cy distortion width
//! height`, with an optional `uncertainty`), Open3D's `PinholeCameraIntrinsic` JSON (`width`,
//! `height`, a column-major `intrinsic_matrix`), and a ROS `CameraInfo` as YAML — the
//! calibration file `camera_calibration` writes (`image_width`, `camera_matrix: {data}`,
//! `distortion_coefficients: {data}`) or a message as `rostopic echo` prints it (`width`, `K`,
//! `D`, or ROS 2's `k`, `d`). The format is told by the content, not the name.

use std::path::Path;

use serde_json::Value;

use crate::camera::Intrinsics;
use crate::uncertainty::{CaptureUncertainty, IntrinsicsCovariance};
use crate::{Error, Result};

/// A camera file read: its intrinsics, their covariance when the file states one, and the
/// format it was read as (for the import's log).
#[derive(Debug, Clone)]
pub struct CameraFile {
    pub intrinsics: Intrinsics,
    pub covariance: Option<IntrinsicsCovariance>,
    pub format: &'static str,
}

/// Reads the intrinsics of `path` in any of the formats above.
pub fn read(path: &Path) -> Result<CameraFile> {
    // a camera file is a few hundred bytes; a megabyte is not one
    let text = String::from_utf8(crate::io::read_bounded(path, 1 << 20)?)
        .map_err(|_| Error::format(path, "not a text file (a camera file is JSON or YAML)"))?;
    let what = path.display().to_string();
    let json: Option<Value> = serde_json::from_str(&text).ok();
    let (intrinsics, covariance, format) = match json {
        Some(v) if v.get("intrinsic_matrix").is_some() => (open3d(&v, &what)?, None, "Open3D"),
        Some(v) => {
            let c: Intrinsics = serde_json::from_value(v.clone()).map_err(|e| {
                Error::format(
                    path,
                    format!("not a camera file (fx, fy, cx, cy, distortion, width, height): {e}"),
                )
            })?;
            c.validate(&what)?;
            let cov = match v.get("uncertainty").filter(|u| !u.is_null()) {
                None => None,
                Some(u) => {
                    let k: IntrinsicsCovariance =
                        serde_json::from_value(u.clone()).map_err(|_| {
                            Error::format(path, "\"uncertainty\" is not a 9×9 covariance")
                        })?;
                    CaptureUncertainty {
                        intrinsics: Some(k.clone()),
                        ..Default::default()
                    }
                    .validate(&what)?;
                    Some(k)
                }
            };
            (c, cov, "camreg")
        }
        None => {
            let y: serde_yaml_ng::Value = serde_yaml_ng::from_str(&text).map_err(|e| {
                Error::format(
                    path,
                    format!("neither JSON nor YAML a camera file is written in ({e})"),
                )
            })?;
            (ros_yaml(&y, &what)?, None, "ROS CameraInfo")
        }
    };
    Ok(CameraFile {
        intrinsics,
        covariance,
        format,
    })
}

/// Open3D's `PinholeCameraIntrinsic`: the 3×3 matrix stored column by column.
fn open3d(v: &Value, what: &str) -> Result<Intrinsics> {
    let size = |k: &str| {
        v.get(k)
            .and_then(Value::as_u64)
            .and_then(|n| u32::try_from(n).ok())
            .ok_or_else(|| Error::invalid(what, format!("Open3D intrinsics without a `{k}`")))
    };
    let m: Vec<f64> = v["intrinsic_matrix"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    if m.len() != 9 {
        return Err(Error::invalid(
            what,
            "`intrinsic_matrix` is not 9 numbers (Open3D stores the 3×3 column by column)",
        ));
    }
    // column-major → row-major
    let k: Vec<f64> = (0..9).map(|i| m[(i % 3) * 3 + i / 3]).collect();
    Intrinsics::from_ros(size("width")?, size("height")?, "none", &[], &k, what)
}

/// A ROS `CameraInfo`: the calibration file's keys, or the message's (ROS 1 or 2).
fn ros_yaml(y: &serde_yaml_ng::Value, what: &str) -> Result<Intrinsics> {
    let get = |keys: &[&str]| keys.iter().find_map(|k| y.get(*k));
    let numbers = |v: Option<&serde_yaml_ng::Value>| -> Option<Vec<f64>> {
        // `{rows, cols, data: [...]}` in a calibration file, a bare list in a message
        let v = v?;
        let list = v.get("data").unwrap_or(v).as_sequence()?;
        list.iter().map(serde_yaml_ng::Value::as_f64).collect()
    };
    let size = |keys: &[&str]| {
        get(keys)
            .and_then(serde_yaml_ng::Value::as_u64)
            .and_then(|n| u32::try_from(n).ok())
            .ok_or_else(|| {
                Error::invalid(
                    what,
                    format!(
                        "not a camera file: no `{}` (a ROS CameraInfo has one)",
                        keys[0]
                    ),
                )
            })
    };
    let (width, height) = (
        size(&["image_width", "width"])?,
        size(&["image_height", "height"])?,
    );
    let k = numbers(get(&["camera_matrix", "K", "k"]))
        .ok_or_else(|| Error::invalid(what, "no camera matrix (`camera_matrix`, `K` or `k`)"))?;
    let d = numbers(get(&["distortion_coefficients", "D", "d"])).unwrap_or_default();
    let model = get(&["distortion_model"])
        .and_then(serde_yaml_ng::Value::as_str)
        .unwrap_or(if d.is_empty() { "none" } else { "plumb_bob" });
    Intrinsics::from_ros(width, height, model, &d, &k, what)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_text(name: &str, text: &str) -> Result<CameraFile> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        read(&p)
    }

    #[test]
    fn open3d_json_is_column_major() {
        let c = read_text(
            "o3d.json",
            r#"{"width": 640, "height": 480, "intrinsic_matrix": [525.0, 0, 0, 0, 526.0, 0, 319.5, 239.5, 1]}"#,
        )
        .unwrap();
        let k = c.intrinsics;
        assert_eq!(c.format, "Open3D");
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (525.0, 526.0, 319.5, 239.5));
        assert_eq!((k.width, k.height), (640, 480));
    }

    #[test]
    fn ros_calibration_file_and_message_read_alike() {
        let file = "image_width: 640\nimage_height: 480\ncamera_name: rgb\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [615.1, 0, 322.5, 0, 615.7, 241.2, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, -0.2, 0.001, 0.002, 0.05]\n";
        let msg = "header:\n  frame_id: camera_color_optical_frame\nheight: 480\nwidth: 640\ndistortion_model: \"plumb_bob\"\nD: [0.1, -0.2, 0.001, 0.002, 0.05]\nK: [615.1, 0.0, 322.5, 0.0, 615.7, 241.2, 0.0, 0.0, 1.0]\n";
        let ros2 = msg.replace("\nD:", "\nd:").replace("\nK:", "\nk:");
        for (name, t) in [("a.yaml", file), ("b.yaml", msg), ("c.yml", &ros2)] {
            let c = read_text(name, t).unwrap();
            assert_eq!(c.format, "ROS CameraInfo");
            let k = c.intrinsics;
            assert_eq!(
                (k.fx, k.fy, k.cx, k.cy),
                (615.1, 615.7, 322.5, 241.2),
                "{name}"
            );
            assert_eq!(k.distortion, [0.1, -0.2, 0.001, 0.002, 0.05], "{name}");
        }
    }

    #[test]
    fn foreign_models_and_broken_files_are_refused_by_name() {
        let fisheye = "image_width: 640\nimage_height: 480\ncamera_matrix: {data: [300, 0, 320, 0, 300, 240, 0, 0, 1]}\ndistortion_model: equidistant\ndistortion_coefficients: {data: [0.1, 0.01, 0, 0]}\n";
        let e = read_text("f.yaml", fisheye).unwrap_err().to_string();
        assert!(e.contains("f.yaml") && e.contains("equidistant"), "{e}");
        let e = read_text("g.yaml", "image_width: 640\nimage_height: 480\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no camera matrix"), "{e}");
        let e = read_text(
            "h.json",
            r#"{"width": 640, "height": 480, "intrinsic_matrix": [1, 2]}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("h.json") && e.contains("9 numbers"), "{e}");
        let e = read_text("i.txt", "\u{0}\u{1}[").unwrap_err().to_string();
        assert!(e.contains("i.txt"), "{e}");
    }
}
