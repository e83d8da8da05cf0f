//! Camera and hand-eye calibration on real and synthetic data, against OpenCV and ground truth.

use crate::common;

use std::path::{Path, PathBuf};

use camreg::calib::handeye::{self, Method};
use camreg::calib::{self, Board, BoardView, IntrinsicsOptions};
use camreg::geometry::Iso3;
use camreg::io::Unit;

fn board(name: &str) -> Board {
    Board::read(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("calib-targets")
            .join(name),
    )
    .unwrap()
}

fn views(dir: &Path, prefix: &str, board: &Board) -> (Vec<String>, Vec<BoardView>) {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().to_string();
            n.starts_with(prefix) && (n.ends_with(".jpg") || n.ends_with(".png"))
        })
        .collect();
    paths.sort();
    let pb = indicatif::ProgressBar::hidden();
    let found = calib::detect::detect_files(&paths, board, &pb).unwrap();
    let names = paths.iter().map(|p| p.display().to_string()).collect();
    (names, found.into_iter().map(|r| r.unwrap()).collect())
}

fn reference(name: &str) -> serde_json::Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn iso(v: &serde_json::Value) -> Iso3 {
    camreg::io::json::iso_from_value(v, "reference").unwrap()
}

fn robot_poses(dir: &Path) -> Vec<Iso3> {
    camreg::capture::import::read_pose_file(&dir.join("RobotPosesVec.txt"), Unit::M)
        .unwrap()
        .iter()
        .map(|p| *p.iso())
        .collect()
}

fn method<'a>(r: &'a handeye::HandEyeResult, name: &str) -> &'a handeye::MethodResult {
    r.methods
        .iter()
        .find(|(n, _)| n == name)
        .unwrap()
        .1
        .as_ref()
        .unwrap()
}

fn distance(a: &Iso3, b: &Iso3) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation).to_degrees(),
    )
}

/// OpenCV's left_intrinsics.yml (13 views, 9×6, 25 mm, fixed aspect ratio): fx = fy = 535.916,
/// cx 342.283, cy 235.571, RMS 0.393 px. Every image must be used, including left12 on which
/// the detector reports a 7×10 grid.
#[test]
fn intrinsics_match_opencv_on_its_sample_images() {
    let Some(data) = common::shared_data() else {
        return;
    };
    let b = board("chessboard-9x6-25mm.toml");
    let (names, v) = views(&data.join("opencv-chessboard"), "left", &b);
    assert_eq!(v.len(), 13);
    let r = calib::calibrate(&v, &names, &IntrinsicsOptions::default()).unwrap();
    let c = r.camera;
    for (f, name) in [(c.fx, "fx"), (c.fy, "fy")] {
        assert!((f / 535.9157 - 1.0).abs() < 0.005, "{name} {f}");
    }
    assert!(
        (c.cx - 342.283).abs() < 2.0 && (c.cy - 235.571).abs() < 2.0,
        "{c:?}"
    );
    assert!(r.rms_px <= 0.393 + 0.05, "RMS {}", r.rms_px);
    assert!(r.images.iter().all(|i| i.used), "{:?}", r.images);
}

#[test]
fn hand_eye_on_kuka2_agrees_with_opencv() {
    let Some(data) = common::shared_data() else {
        return;
    };
    let dir = data.join("handeye-kuka2-real");
    let b = board("chessboard-24x17-15mm.toml");
    let (names, v) = views(&dir.join("images"), "im_", &b);
    assert_eq!(v.len(), 28);
    let cam = calib::calibrate(&v, &names, &IntrinsicsOptions::default()).unwrap();
    let cv = reference("opencv_handeye_kuka2.json");
    assert!((cam.camera.fx / cv["fx"].as_f64().unwrap() - 1.0).abs() < 0.002);
    assert!((cam.camera.cx - cv["cx"].as_f64().unwrap()).abs() < 1.0);
    let refs: Vec<&BoardView> = v.iter().collect();
    let r =
        handeye::calibrate(&robot_poses(&dir), &refs, &cam.camera, &Default::default()).unwrap();
    for m in ["tsai", "park"] {
        let ours = method(&r, m);
        let theirs = iso(&cv["methods"][m]["T_flange_cam"]);
        let (mm, deg) = distance(&ours.flange_from_cam, &theirs);
        assert!(
            mm < 1.0 && deg < 0.1,
            "{m}: {mm:.3} mm / {deg:.4}° from OpenCV"
        );
        // The board stays put in the base frame to well under a millimetre per axis.
        assert!(
            ours.residuals.base_target_std_mm.iter().all(|s| *s < 0.5),
            "{m}: {:?}",
            ours.residuals
        );
    }
    let refined = method(&r, "refined");
    assert_eq!(r.recommended, "refined");
    // The refined model's reprojection error (with the robot-pose corrections it estimates) is
    // below the classic solvers', and the board stays put to under 0.5 mm per axis.
    let model_px = r.refinement.as_ref().unwrap().model_reprojection_px;
    for m in ["tsai", "park"] {
        let (mm, _) = distance(
            &refined.flange_from_cam,
            &iso(&cv["methods"][m]["T_flange_cam"]),
        );
        assert!(mm < 3.0, "refined is {mm:.2} mm from OpenCV's {m}");
        assert!(
            model_px < method(&r, m).residuals.reprojection_px,
            "{model_px} px"
        );
    }
    assert!(
        refined
            .residuals
            .base_target_std_mm
            .iter()
            .all(|s| *s < 0.5),
        "{:?}",
        refined.residuals
    );
    assert!(r.verdict.starts_with("ok"), "{}", r.verdict);
}

/// CS_synthetic_1's folder, its board views and the intrinsics from them alone.
fn cs_synthetic() -> Option<(PathBuf, Vec<BoardView>, calib::IntrinsicsResult)> {
    let dir = common::shared_data()?.join("handeye-cs-synthetic1-gt");
    let b = board("chessboard-9x6-200mm.toml");
    let (names, v) = views(&dir.join("images"), "im_", &b);
    let cam = calib::calibrate(&v, &names, &IntrinsicsOptions::default()).unwrap();
    Some((dir, v, cam))
}

/// CS_synthetic_1's true X: diag(1, −1, −1), t = 0.
fn cs_truth() -> Iso3 {
    Iso3::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::x_axis(),
            std::f64::consts::PI,
        ),
    )
}

/// CS_synthetic_1: the truth is X = diag(1, −1, −1), t = 0; the robot poses are exact, so the
/// refinement takes them as exact and refines the intrinsics with X and T_base_target. From the
/// images alone the focal length comes out 0.1 % short (the boards are 2–8 m away), which puts
/// every classic solver 5–18 mm off (OpenCV's Park 7.1 mm); the full bundle recovers the
/// renderer's camera (f = 1080, principal point at the centre) and X.
#[test]
fn hand_eye_on_cs_synthetic_is_near_the_ground_truth() {
    let Some((dir, v, cam)) = cs_synthetic() else {
        return;
    };
    let refs: Vec<&BoardView> = v.iter().collect();
    let exact = handeye::RefineOptions {
        robot_sigma_mm: 0.0,
        robot_sigma_deg: 0.0,
        intrinsics: true,
        ..Default::default()
    };
    let r = handeye::calibrate(&robot_poses(&dir), &refs, &cam.camera, &exact).unwrap();
    assert_eq!(r.recommended, "refined");
    let truth = cs_truth();
    let (mm, deg) = distance(&r.flange_from_cam, &truth);
    assert!(
        mm < 6.0 && deg < 0.05,
        "{mm:.2} mm / {deg:.4}° from the truth"
    );
    let cv = reference("opencv_handeye_cs_synthetic1.json");
    let (cv_mm, _) = distance(&iso(&cv["methods"]["park"]["T_flange_cam"]), &truth);
    assert!(mm < cv_mm, "ours {mm:.2} mm, OpenCV Park {cv_mm:.2} mm");
}

/// CS_synthetic_1 with the default options (robot poses not taken as exact, intrinsics fixed at
/// what the images alone give, 0.1 % short): X lands 16 mm from the truth, so the stated 95 %
/// bound must hold the truth, and the verdict must not be ok.
#[test]
fn hand_eye_on_cs_synthetic_with_defaults_states_its_error() {
    let Some((dir, v, cam)) = cs_synthetic() else {
        return;
    };
    let refs: Vec<&BoardView> = v.iter().collect();
    let r = handeye::calibrate_with(
        &robot_poses(&dir),
        &refs,
        &cam.camera,
        Some(&cam.covariance),
        &Default::default(),
    )
    .unwrap();
    let truth = cs_truth();
    let (mm, deg) = distance(&r.flange_from_cam, &truth);
    let u = r.uncertainty.as_ref().unwrap();
    eprintln!(
        "{mm:.2} mm / {deg:.4}° from the truth; 95 % bound {:.2} mm / {:.4}°; verdict {}",
        u.translation_95_mm, u.rotation_95_deg, r.verdict
    );
    assert!(
        mm > 5.0,
        "the default options are expected to miss here: {mm}"
    );
    assert!(mm <= u.translation_95_mm && deg <= u.rotation_95_deg);
    assert!(!r.verdict.starts_with("ok"), "{}", r.verdict);
    assert!(u.intrinsics_included && u.inflation > 1.0);
}

/// The peer script's recipe for synthetic sets (20 stations, 0.5 mm / 0.1° per axis on robot
/// and board poses, 50 sets), run by OpenCV on the very same sets
/// (`tests/data/opencv_handeye_synthetic.json`, written by `tools/opencv_handeye_sets.py`):
/// each median error no worse than OpenCV's (1 % for rounding), and no silent failure — where
/// OpenCV's Daniilidis lands 17° off on one set, ours refuses the sets it cannot solve. Park and
/// Horaud agree with OpenCV's to the digit. Tsai follows the published equations (modified
/// Rodrigues parameters with w ≥ 0 over all pairs) and lands 8 % above OpenCV's Tsai in
/// rotation (0.128° against 0.119°; OpenCV converts rotations past 120° differently) and below
/// it in translation, so its rotation bound is 10 % above OpenCV's Tsai.
#[test]
fn classic_solvers_match_opencv_accuracy_on_noisy_synthetic_sets() {
    let cv = reference("opencv_handeye_synthetic.json");
    let sets: Vec<_> = (0..50)
        .map(|s| camreg::sim::handeye::handeye_set(s, 20, 0.5, 0.1))
        .collect();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n.is_multiple_of(2) {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        } else {
            v[n / 2]
        }
    };
    let mut failures = Vec::new();
    for m in Method::ALL {
        let (mut deg, mut mm) = (Vec::new(), Vec::new());
        let mut refused = 0;
        for s in &sets {
            let ms = handeye::motions(&s.base_from_flange, &s.cam_from_target);
            let Ok(x) = handeye::solve(&ms, m) else {
                // Only Daniilidis may refuse a set, and it must say so rather than answer wrongly.
                assert_eq!(m, Method::Daniilidis);
                refused += 1;
                continue;
            };
            let (t, r) = distance(&x, &s.flange_from_cam);
            mm.push(t);
            deg.push(r);
        }
        assert!(refused <= 8, "{m:?} refused {refused} of 50 sets");
        let worst = (
            deg.iter().copied().fold(0.0, f64::max),
            mm.iter().copied().fold(0.0, f64::max),
        );
        let (md, mt) = (median(&mut deg), median(&mut mm));
        let theirs = &cv["methods"][m.name()];
        let (mut cd, ct) = (
            theirs["rot_err_deg_median"].as_f64().unwrap(),
            theirs["trans_err_mm_median"].as_f64().unwrap(),
        );
        if m == Method::Tsai {
            cd *= 1.1;
        }
        eprintln!("{m:?}: median {md:.4}° / {mt:.3} mm (OpenCV {cd:.4}° / {ct:.3} mm), worst {:.3}° / {:.2} mm, refused {refused}", worst.0, worst.1);
        if md > 1.01 * cd || mt > 1.01 * ct {
            failures.push(format!(
                "{m:?}: {md:.4}° / {mt:.3} mm against OpenCV's {cd:.4}° / {ct:.3} mm"
            ));
        }
        assert!(
            worst.0 < 1.0 && worst.1 < 6.0,
            "{m:?}: worst {:.3}° / {:.3} mm",
            worst.0,
            worst.1
        );
    }
    assert!(failures.is_empty(), "{failures:?}");
}

#[test]
fn degenerate_stations_are_refused_with_a_reason() {
    let s = camreg::sim::handeye::handeye_set(3, 10, 0.0, 0.0);
    let cam = camreg::camera::Intrinsics {
        width: 640,
        height: 480,
        fx: 600.0,
        fy: 600.0,
        cx: 320.0,
        cy: 240.0,
        distortion: [0.0; 5],
    };
    let view = BoardView {
        image_px: vec![[0.0, 0.0]; 4],
        board_mm: vec![nalgebra::Point3::origin(); 4],
        width: 640,
        height: 480,
        origin_ambiguous: false,
        note: None,
    };
    let two = vec![&view, &view];
    let e = handeye::calibrate(&s.base_from_flange[..2], &two, &cam, &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 3"), "{e}");
    let e = handeye::calibrate(&s.base_from_flange[..3], &two, &cam, &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 robot poses for 2"), "{e}");
    // Pure translations.
    let tr: Vec<Iso3> = (0..5)
        .map(|i| Iso3::translation(10.0 * i as f64, (i * i) as f64, 3.0 * i as f64))
        .collect();
    let d = calib::plan::diagnose(&tr);
    assert!(d.error.unwrap().contains("translations"));
    let ms = handeye::motions(&tr, &tr);
    for m in Method::ALL {
        assert!(
            handeye::solve(&ms, m).is_err(),
            "{m:?} solved a translation-only set"
        );
    }
}

fn sim_camera() -> camreg::camera::Intrinsics {
    camreg::camera::Intrinsics {
        width: 640,
        height: 480,
        fx: 600.0,
        fy: 602.5,
        cx: 318.7,
        cy: 243.2,
        distortion: [-0.22, 0.07, 0.0012, -0.0008, 0.0],
    }
}

/// Largest pixel distance between where two cameras put the same points, over the part of
/// the image the board's corners covered (outside it distortion is extrapolated).
fn model_difference(
    a: &camreg::camera::Intrinsics,
    b: &camreg::camera::Intrinsics,
    views: &[BoardView],
) -> f64 {
    let mut covered = [[false; 16]; 12];
    for p in views.iter().flat_map(|v| &v.image_px) {
        covered[(p[1] / 40.0) as usize][(p[0] / 40.0) as usize] = true;
    }
    let mut worst: f64 = 0.0;
    for v in (20..460).step_by(20) {
        for u in (20..620).step_by(20) {
            if !covered[v / 40][u / 40] {
                continue;
            }
            let p = a.back_project(u as f64, v as f64, 1.0);
            let (x, y) = b.project(&p).unwrap();
            worst = worst.max((x - u as f64).hypot(y - v as f64));
        }
    }
    worst
}

fn synthetic_intrinsics(
    board: &Board,
    texture: &dyn camreg::sim::handeye::BoardTexture,
    extent: [f64; 2],
) {
    let cam = sim_camera();
    let poses = camreg::sim::handeye::calibration_views(&cam, extent, 12, 7);
    assert_eq!(poses.len(), 12);
    let images = camreg::sim::handeye::render_board_views(texture, &cam, &poses, 2.0, 1);
    let views: Vec<BoardView> = images
        .iter()
        .enumerate()
        .map(|(i, im)| calib::detect(im, board, &format!("view {i}")).unwrap())
        .collect();
    let names: Vec<String> = (0..views.len()).map(|i| format!("view {i}")).collect();
    let r = calib::calibrate(&views, &names, &IntrinsicsOptions::default()).unwrap();
    let c = r.camera;
    assert!(
        (c.fx / cam.fx - 1.0).abs() < 0.002 && (c.fy / cam.fy - 1.0).abs() < 0.002,
        "{c:?}"
    );
    assert!(
        (c.cx - cam.cx).abs() < 1.0 && (c.cy - cam.cy).abs() < 1.0,
        "{c:?}"
    );
    assert!(r.rms_px < 0.15, "RMS {}", r.rms_px);
    // The whole model, distortion included, maps the image like the truth to a fraction of a pixel.
    let d = model_difference(&cam, &c, &views);
    assert!(
        d < 0.3,
        "calibrated camera differs from the truth by {d:.3} px"
    );
    // The board poses too.
    for (img, truth) in r.images.iter().zip(&poses) {
        let est = img.cam_from_target.unwrap();
        let (mm, deg) = distance(&est, truth);
        assert!(
            mm < 1.0 && deg < 0.2,
            "{}: {mm:.3} mm / {deg:.3}°",
            img.image
        );
    }
}

#[test]
fn intrinsics_recover_a_simulated_camera_from_chessboard_views() {
    let b = board("chessboard-9x6-25mm.toml");
    let tex = camreg::sim::handeye::ChessTexture {
        square_mm: 25.0,
        squares: [10, 7],
    };
    synthetic_intrinsics(&b, &tex, [200.0, 125.0]);
}

#[test]
fn intrinsics_recover_a_simulated_camera_from_charuco_views() {
    let b = board("charuco-11x8-25mm-4x4.toml");
    let mut doc = b.charuco_document().unwrap();
    doc.render.png_dpi = 254; // 10 px per mm
    let layout = doc.resolve_layout().unwrap();
    let png = calib_targets::printable::render_target_bundle(&doc)
        .unwrap()
        .png_bytes;
    let tex = camreg::sim::handeye::RasterTexture {
        image: image::load_from_memory(&png).unwrap().to_luma8(),
        px_per_mm: 10.0,
        origin_mm: [layout.board_origin_mm[0], layout.board_origin_mm[1]],
    };
    synthetic_intrinsics(&b, &tex, [275.0, 200.0]);
}

/// Hand-eye from rendered images with known X, 0.1 mm / 0.02° robot noise: the refinement
/// (robot noise modelled) is within 0.5 mm / 0.05° of the truth, as close as Park–Martin, and
/// its robot-pose corrections are of the size of the noise.
#[test]
fn hand_eye_recovers_a_simulated_mount_from_rendered_views() {
    let cam = sim_camera();
    let b = board("chessboard-9x6-25mm.toml");
    let tex = camreg::sim::handeye::ChessTexture {
        square_mm: 25.0,
        squares: [10, 7],
    };
    let poses = camreg::sim::handeye::calibration_views(&cam, [200.0, 125.0], 15, 11);
    let images = camreg::sim::handeye::render_board_views(&tex, &cam, &poses, 2.0, 2);
    let views: Vec<BoardView> = images
        .iter()
        .map(|im| calib::detect(im, &b, "view").unwrap())
        .collect();
    let x = Iso3::from_parts(
        nalgebra::Vector3::new(35.0, -20.0, 95.0).into(),
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(0.1, -0.3, 1.2)),
    );
    let z = Iso3::from_parts(
        nalgebra::Vector3::new(600.0, 50.0, -100.0).into(),
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(3.0, 0.2, 0.1)),
    );
    let noisy = camreg::sim::handeye::handeye_set(4, poses.len(), 0.1, 0.02);
    // Robot poses F_i = Z C_i⁻¹ X⁻¹, perturbed by the noise of another set's flange poses.
    let robot: Vec<Iso3> = poses
        .iter()
        .zip(noisy.base_from_flange.iter().zip(&noisy.cam_from_target))
        .map(|(c, (nf, nc))| {
            let clean = z * c.inverse() * x.inverse();
            let exact = noisy.base_from_target * nc.inverse() * noisy.flange_from_cam.inverse();
            clean * (exact.inverse() * nf)
        })
        .collect();
    let refs: Vec<&BoardView> = views.iter().collect();
    let r = handeye::calibrate(&robot, &refs, &cam, &Default::default()).unwrap();
    let (mm, deg) = distance(&r.flange_from_cam, &x);
    assert_eq!(r.recommended, "refined");
    assert!(
        mm < 0.5 && deg < 0.05,
        "refined X {mm:.3} mm / {deg:.4}° from the truth"
    );
    let (pmm, pdeg) = distance(&method(&r, "park").flange_from_cam, &x);
    assert!(
        mm < 1.5 * pmm + 0.05 && deg < 1.5 * pdeg + 0.005,
        "refined {mm:.3}/{deg:.4} vs Park {pmm:.3}/{pdeg:.4}"
    );
    let f = r.refinement.as_ref().unwrap();
    assert!(
        f.robot_correction_rms_mm < 0.5 && f.robot_correction_rms_deg < 0.1,
        "{f:?}"
    );
    let (zmm, zdeg) = distance(&r.base_from_target, &z);
    assert!(
        zmm < 1.0 && zdeg < 0.05,
        "T_base_target {zmm:.3} mm / {zdeg:.4}°"
    );
    assert!(r.verdict == "ok", "{} {:?}", r.verdict, r.warnings);
}

/// Writes the 50 synthetic sets of the accuracy test (JSON: per set the stations' T_base_flange
/// and T_cam_target, and the true X) to `$CAMREG_WRITE_SETS`, for
/// `tools/opencv_handeye_sets.py` to run OpenCV on the very same data. Ignored because it is a
/// generator for that tool (it writes a file and checks nothing), not a test; its output lives in
/// `tests/data/opencv_handeye_synthetic.json`, which the accuracy test reads.
#[test]
#[ignore = "writes the sets for tools/opencv_handeye_sets.py; run with --ignored"]
fn write_synthetic_handeye_sets() {
    let path = std::env::var("CAMREG_WRITE_SETS").expect("set CAMREG_WRITE_SETS");
    let rows = |p: &Iso3| camreg::io::json::iso_rows(p);
    let sets: Vec<serde_json::Value> = (0..50)
        .map(|s| {
            let set = camreg::sim::handeye::handeye_set(s, 20, 0.5, 0.1);
            serde_json::json!({
                "X": rows(&set.flange_from_cam),
                "T_base_flange": set.base_from_flange.iter().map(rows).collect::<Vec<_>>(),
                "T_cam_target": set.cam_from_target.iter().map(rows).collect::<Vec<_>>(),
            })
        })
        .collect();
    std::fs::write(path, serde_json::to_string(&sets).unwrap()).unwrap();
}
