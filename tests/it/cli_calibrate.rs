//! `camreg calibrate` end to end on rendered board images (truth known), and its bad input.

use crate::common;

use common::{camreg, expect_error, read_json, s, stderr};
use std::path::Path;

use camreg::geometry::Iso3;

fn board_file() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("calib-targets/chessboard-9x6-25mm.toml")
        .display()
        .to_string()
}

fn camera() -> camreg::camera::Intrinsics {
    camreg::camera::Intrinsics {
        width: 640,
        height: 480,
        fx: 610.0,
        fy: 610.0,
        cx: 321.0,
        cy: 238.5,
        distortion: [-0.15, 0.05, 0.0, 0.0, 0.0],
    }
}

fn rows(p: &Iso3) -> String {
    let m = p.to_homogeneous();
    (0..4)
        .flat_map(|r| (0..4).map(move |c| format!("{:.9}", m[(r, c)])))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes `n` rendered views and the robot poses that go with them for a mount `x`.
fn station_set(dir: &Path, n: usize) -> (Vec<String>, std::path::PathBuf, Iso3) {
    let cam = camera();
    let poses = camreg::sim::handeye::calibration_views(&cam, [200.0, 125.0], n, 3);
    let tex = camreg::sim::handeye::ChessTexture {
        square_mm: 25.0,
        squares: [10, 7],
    };
    let imgs = camreg::sim::handeye::render_board_views(&tex, &cam, &poses, 1.5, 9);
    let x = Iso3::from_parts(
        nalgebra::Vector3::new(-30.0, 45.0, 80.0).into(),
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(0.2, 0.1, -1.4)),
    );
    let z = Iso3::from_parts(
        nalgebra::Vector3::new(550.0, -80.0, 20.0).into(),
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(3.1, 0.0, 0.2)),
    );
    let mut names = Vec::new();
    let mut lines = String::new();
    for (i, (img, c)) in imgs.iter().zip(&poses).enumerate() {
        let p = dir.join(format!("view_{i:02}.png"));
        img.save(&p).unwrap();
        names.push(p.display().to_string());
        lines += &format!("{}\n", rows(&(z * c.inverse() * x.inverse())));
    }
    let robot = dir.join("robot.txt");
    std::fs::write(&robot, lines).unwrap();
    (names, robot, x)
}

#[test]
fn intrinsics_then_hand_eye_from_rendered_views() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (images, robot, x) = station_set(d, 10);
    let board = board_file();
    let cam = d.join("camera.json");
    let pattern = d.join("view_*.png").display().to_string();
    let intrinsics = [
        "calibrate",
        "intrinsics",
        "--board",
        &board,
        "--images",
        &pattern,
        "--out",
        s(&cam),
        "-q",
    ];
    let o = camreg(&intrinsics);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let c = read_json(&cam);
    for k in [
        "fx", "fy", "cx", "cy", "dist", "width", "height", "rms_px", "images",
    ] {
        assert!(c.get(k).is_some(), "camera.json lacks {k}");
    }
    assert!(
        (c["fx"].as_f64().unwrap() - 610.0).abs() < 2.0 && c["rms_px"].as_f64().unwrap() < 0.2,
        "{c}"
    );
    assert_eq!(c["images"].as_array().unwrap().len(), 10);
    // Refuses to overwrite.
    let o = camreg(&intrinsics);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--force"));

    let he = d.join("handeye.json");
    let mut args = vec!["calibrate", "hand-eye", "--board", &board, "--images"];
    args.extend(images.iter().map(|s| s.as_str()));
    args.extend([
        "--robot-poses",
        s(&robot),
        "--camera",
        s(&cam),
        "--out",
        s(&he),
        "-q",
    ]);
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let h = read_json(&he);
    let est = camreg::io::json::iso_from_value(&h["T_flange_cam"], "T_flange_cam").unwrap();
    assert!(
        (est.translation.vector - x.translation.vector).norm() < 1.0,
        "{}",
        h["T_flange_cam"]
    );
    for m in ["tsai", "park", "horaud", "daniilidis", "andreff", "refined"] {
        assert!(
            h["methods"][m]["T_flange_cam"].is_array(),
            "methods lacks {m}"
        );
        assert!(h["methods"][m]["residuals"]["rotation_deg"].is_number());
    }
    assert!(
        h["verdict"].as_str().unwrap().starts_with("ok"),
        "{}",
        h["verdict"]
    );
}

#[test]
fn calibration_bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (images, robot, _) = station_set(d, 4);
    let board = board_file();
    let out = d.join("out.json");
    // Images without the board.
    let blank = d.join("blank.png");
    image::GrayImage::from_pixel(320, 240, image::Luma([128]))
        .save(&blank)
        .unwrap();
    expect_error(
        &[
            "calibrate",
            "intrinsics",
            "--board",
            &board,
            "--images",
            s(&blank),
            s(&blank),
            s(&blank),
            "--out",
            s(&out),
        ],
        &out,
        "at least 3 images with the board",
    );
    expect_error(
        &[
            "calibrate",
            "intrinsics",
            "--board",
            &board,
            "--images",
            "/nonexistent/*.png",
            "--out",
            s(&out),
        ],
        &out,
        "no image matches",
    );
    // A robot pose file whose count differs from the images.
    let mut args = vec!["calibrate", "hand-eye", "--board", &board, "--images"];
    args.extend(images[..3].iter().map(|s| s.as_str()));
    args.extend(["--robot-poses", s(&robot), "--out", s(&out)]);
    expect_error(&args, &out, "4 robot poses for 3 images");
    // Fewer than 3 stations.
    let two = d.join("two.txt");
    let text = std::fs::read_to_string(&robot).unwrap();
    std::fs::write(&two, text.lines().take(2).collect::<Vec<_>>().join("\n")).unwrap();
    let mut args = vec!["calibrate", "hand-eye", "--board", &board, "--images"];
    args.extend(images[..2].iter().map(|s| s.as_str()));
    args.extend(["--robot-poses", s(&two), "--out", s(&out)]);
    expect_error(&args, &out, "at least 3");
    // Poses that are all translations.
    let tr = d.join("translations.txt");
    let lines: Vec<String> = (0..4)
        .map(|i| {
            rows(&Iso3::translation(
                100.0 + 20.0 * i as f64,
                5.0 * (i * i) as f64,
                300.0,
            ))
        })
        .collect();
    std::fs::write(&tr, lines.join("\n")).unwrap();
    let mut args = vec!["calibrate", "hand-eye", "--board", &board, "--images"];
    args.extend(images.iter().map(|s| s.as_str()));
    args.extend(["--robot-poses", s(&tr), "--out", s(&out)]);
    expect_error(&args, &out, "translations");
    // The planner's diagnosis says so too, with exit code 1.
    let o = camreg(&["calibrate", "plan", "--diagnose", s(&tr)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("two non-parallel axes"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn board_plan_pivot_and_bracket_commands() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let svg = d.join("board.svg");
    let o = camreg(&["calibrate", "board", &board_file(), "--out", s(&svg)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
    // A plan around a board 600 mm in front of the base, facing it.
    let bp = d.join("board_pose.json");
    std::fs::write(
        &bp,
        r#"{"T_base_target": [[1,0,0,600],[0,-1,0,0],[0,0,-1,0],[0,0,0,1]]}"#,
    )
    .unwrap();
    let plan = d.join("plan.json");
    let o = camreg(&[
        "calibrate",
        "plan",
        "--board",
        &board_file(),
        "--board-pose",
        s(&bp),
        "--stations",
        "12",
        "--out",
        s(&plan),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(read_json(&plan)["presets"].as_array().unwrap().len(), 12);
    // Pivot: a tip 120 mm along z, turned about a fixed divot.
    let tip = nalgebra::Vector3::new(2.0, -1.0, 120.0);
    let divot = nalgebra::Vector3::new(500.0, 20.0, 100.0);
    let lines: Vec<String> = (0..10)
        .map(|i| {
            let r = nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(
                0.3 * ((i % 3) as f64 - 1.0),
                0.25 * ((i % 4) as f64 - 1.5),
                0.4 * i as f64,
            ));
            rows(&Iso3::from_parts((divot - r * tip).into(), r))
        })
        .collect();
    let pf = d.join("pivot.txt");
    std::fs::write(&pf, lines.join("\n")).unwrap();
    let pout = d.join("tip.json");
    let o = camreg(&["calibrate", "pivot", "--poses", s(&pf), "--out", s(&pout)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let t = read_json(&pout);
    assert!(
        (t["tip_tool_mm"][2].as_f64().unwrap() - 120.0).abs() < 1e-6,
        "{t}"
    );
    assert!(t["T_flange_tool"][2][3].as_f64().unwrap() > 119.0);
    // Bracket: three faces of a 90 × 60 × 40 mm corner, 500 mm in front of the camera.
    let pose = Iso3::from_parts(
        nalgebra::Vector3::new(10.0, -5.0, 500.0).into(),
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(2.2, 0.6, 0.3)),
    );
    let arms = [90.0, 60.0, 40.0];
    let mut pts = Vec::new();
    for face in 0..3 {
        let (a, b) = ((face + 1) % 3, (face + 2) % 3);
        for i in 0..40 {
            for j in 0..40 {
                let mut p = nalgebra::Vector3::zeros();
                p[a] = arms[a] * (i as f64 + 0.5) / 40.0;
                p[b] = arms[b] * (j as f64 + 0.5) / 40.0;
                pts.push(pose * nalgebra::Point3::from(p));
            }
        }
    }
    let cloud = d.join("bracket.ply");
    camreg::io::write_cloud(
        &cloud,
        &camreg::cloud::PointCloud::from_points(pts),
        camreg::io::WriteOptions::default(),
    )
    .unwrap();
    let bout = d.join("bracket.json");
    let o = camreg(&[
        "calibrate",
        "bracket",
        "--cloud",
        s(&cloud),
        "--arms",
        "90,60,40",
        "--out",
        s(&bout),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let b = camreg::io::json::iso_from_value(&read_json(&bout)["T_cam_target"], "T_cam_target")
        .unwrap();
    assert!(
        (b.translation.vector - pose.translation.vector).norm() < 0.5,
        "{b:?}"
    );
    assert!(b.rotation.angle_to(&pose.rotation) < 0.01);
    let o = camreg(&[
        "calibrate",
        "bracket",
        "--cloud",
        s(&cloud),
        "--arms",
        "90,90,40",
        "--out",
        s(&d.join("b2.json")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("differ"), "{}", stderr(&o));
}

/// Target poses measured otherwise (the RGB-D bracket) go in through `--target-poses`.
#[test]
fn hand_eye_from_target_poses() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let set = camreg::sim::handeye::handeye_set(5, 12, 0.0, 0.0);
    let (robot, target) = (d.join("robot.txt"), d.join("target.txt"));
    std::fs::write(
        &robot,
        set.base_from_flange
            .iter()
            .map(rows)
            .collect::<Vec<_>>()
            .join("\n"),
    )
    .unwrap();
    std::fs::write(
        &target,
        set.cam_from_target
            .iter()
            .map(rows)
            .collect::<Vec<_>>()
            .join("\n"),
    )
    .unwrap();
    let out = d.join("he.json");
    let o = camreg(&[
        "calibrate",
        "hand-eye",
        "--target-poses",
        s(&target),
        "--robot-poses",
        s(&robot),
        "--out",
        s(&out),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let h = read_json(&out);
    let x = camreg::io::json::iso_from_value(&h["T_flange_cam"], "X").unwrap();
    assert!((x.translation.vector - set.flange_from_cam.translation.vector).norm() < 1e-5);
    assert!(h["refinement"].is_null());
}
