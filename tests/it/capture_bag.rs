//! `camreg capture --backend bag` on recordings written by `rosbags` (PyPI, an independent ROS 1
//! bag writer; `tools/write_realsense_bag.py`): a simulated RGB-D capture played as a robot that
//! stops at each station while a RealSense streams, in the SDK recorder's topic layout and in
//! realsense-ros's. The capture read back must be the simulator's: one frame per station, the same
//! pixels, the same flange poses and intrinsics.

use crate::common;

use std::path::Path;

use common::{camreg, s};

fn png(p: &Path) -> image::DynamicImage {
    image::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn max_pose_difference(a: &serde_json::Value, b: &serde_json::Value) -> f64 {
    let m = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .collect()
    };
    m(a).iter()
        .zip(m(b))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn realsense_recordings_become_the_capture_they_recorded() {
    let Some(py) = common::python_with("rosbags, PIL, numpy") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sim = common::simulate(
        &d.join("sim"),
        &[
            "--rgbd", "--views", "5", "--width", "320", "--height", "240", "--seed", "5",
        ],
    );
    let want = common::read_json(&sim.join("manifest.json"));
    let writer = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/write_realsense_bag.py");
    let write = |args: &[&str]| {
        let o = std::process::Command::new(&py)
            .arg(&writer)
            .arg(&sim)
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let frames = |cap: &Path| {
        let m = common::read_json(&cap.join("manifest.json"));
        assert_eq!(m["intrinsics"], want["intrinsics"], "camera info");
        let f = m["frames"].as_array().unwrap().clone();
        assert_eq!(f.len(), 5, "one frame per station");
        for (k, (g, w)) in f.iter().zip(want["frames"].as_array().unwrap()).enumerate() {
            let dp = max_pose_difference(&g["T_base_flange"], &w["T_base_flange"]);
            assert!(dp < 1e-9, "frame {k}: pose off by {dp}");
            let (a, b) = (
                png(&cap.join(g["rgb"].as_str().unwrap())).to_rgb8(),
                png(&sim.join(w["rgb"].as_str().unwrap())).to_rgb8(),
            );
            assert!(a == b, "frame {k}: colour differs");
        }
        f
    };
    // depth of frame k, mm per pixel
    let depth_mm = |cap: &Path, f: &serde_json::Value| -> Vec<f64> {
        let img = png(&cap.join(f["depth"].as_str().unwrap())).to_luma16();
        let unit = f["depth_unit_mm"].as_f64().unwrap();
        img.pixels().map(|p| p.0[0] as f64 * unit).collect()
    };
    let truth: Vec<Vec<f64>> = want["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| depth_mm(&sim, f))
        .collect();

    // 1. SDK recorder layout, poses from an `igtl listen` log: bit-exact depth (0.1 mm units
    //    recorded as the `Depth Units` option)
    let (bag, log) = (d.join("rs.bag"), d.join("poses.jsonl"));
    write(&["--out", s(&bag), "--poses-out", s(&log)]);
    let cap = d.join("cap_rs");
    let o = camreg(&[
        "capture",
        "--backend",
        "bag",
        "--bag",
        s(&bag),
        "--poses",
        s(&log),
        "--out",
        s(&cap),
        "-q",
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("5 frames (5 stations) of 46") && out.contains("while the robot moved"),
        "{out}"
    );
    for (k, f) in frames(&cap).iter().enumerate() {
        assert_eq!(f["depth_unit_mm"].as_f64(), Some(0.1));
        assert!(depth_mm(&cap, f) == truth[k], "frame {k}: depth differs");
    }

    // 2. realsense-ros layout (bgr8, aligned depth in mm), poses on a PoseStamped topic (m)
    let bag = d.join("ros.bag");
    write(&[
        "--out",
        s(&bag),
        "--layout",
        "ros",
        "--pose-topic",
        "/robot/flange_pose",
    ]);
    let cap = d.join("cap_ros");
    let o = camreg(&[
        "capture",
        "--backend",
        "bag",
        "--bag",
        s(&bag),
        "--pose-topic",
        "/robot/flange_pose",
        "--out",
        s(&cap),
        "-q",
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    for (k, f) in frames(&cap).iter().enumerate() {
        let worst = depth_mm(&cap, f)
            .iter()
            .zip(&truth[k])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= 0.5 + 1e-9,
            "frame {k}: mm rounding only, got {worst}"
        );
    }

    // depth recorded by its own imager, aligned to colour on import: per frame, the error
    // against the truth where both have depth (median, 95 %) and the share of the truth's
    // pixels that got depth
    let aligned = |bag: &Path, name: &str| -> Vec<(f64, f64, f64)> {
        let cap = d.join(name);
        let o = camreg(&[
            "capture",
            "--backend",
            "bag",
            "--bag",
            s(bag),
            "--poses",
            s(&log),
            "--out",
            s(&cap),
        ]);
        assert!(o.status.success(), "{}", common::stderr(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("aligned to colour here"));
        frames(&cap)
            .iter()
            .enumerate()
            .map(|(k, f)| {
                let mut err: Vec<f64> = depth_mm(&cap, f)
                    .iter()
                    .zip(&truth[k])
                    .filter(|(g, t)| **g > 0.0 && **t > 0.0)
                    .map(|(g, t)| (g - t).abs())
                    .collect();
                let seen = truth[k].iter().filter(|t| **t > 0.0).count();
                let covered = err.len() as f64 / seen as f64;
                err.sort_by(f64::total_cmp);
                (err[err.len() / 2], err[err.len() * 95 / 100], covered)
            })
            .collect()
    };

    // 3. depth from its own half-resolution imager: a half-resolution depth pixel stands for
    //    2×2 colour pixels, so the surface's slope across one colour pixel (≈ 1 mm on the head
    //    at 320×240) bounds the error
    let bag = d.join("half.bag");
    write(&["--out", s(&bag), "--depth-half", "--poses-out", s(&log)]);
    for (k, (median, p95, covered)) in aligned(&bag, "cap_half").into_iter().enumerate() {
        assert!(
            median < 1.0 && p95 < 5.0 && covered > 0.95,
            "frame {k}: median {median}, 95 % {p95} mm, {covered} of the pixels"
        );
    }

    // 4. depth from its own imager with the colour intrinsics, 15 mm beside the colour camera
    //    (a D4xx): the same camera info, so only the recorded extrinsics say it must be aligned
    //    (unaligned, it is 13 mm off at the median). The depth imager does not see what the
    //    head hides from it 15 mm aside.
    let bag_off = d.join("offset.bag");
    write(&["--out", s(&bag_off), "--depth-offset-mm", "15"]);
    for (k, (median, p95, covered)) in aligned(&bag_off, "cap_offset").into_iter().enumerate() {
        assert!(
            median < 1.0 && p95 < 5.0 && covered > 0.9,
            "frame {k}: median {median}, 95 % {p95} mm, {covered} of the pixels"
        );
    }

    // 5. clocks that do not meet: a clear error, no capture
    let cap = d.join("cap_late");
    common::expect_error(
        &[
            "capture",
            "--backend",
            "bag",
            "--bag",
            s(&bag),
            "--poses",
            s(&log),
            "--latency-ms",
            "5000",
            "--out",
            s(&cap),
        ],
        &cap.join("manifest.json"),
        "check the clocks",
    );
    // the output is never replaced unasked
    let cap = d.join("cap_rs");
    common::expect_error(
        &[
            "capture",
            "--backend",
            "bag",
            "--bag",
            s(&d.join("rs.bag")),
            "--poses",
            s(&log),
            "--out",
            s(&cap),
        ],
        &d.join("nothing"),
        "exists",
    );
}
