//! Simulated RGB-D capture → fusion, scored against the true head surface.

use crate::common;

use camreg::capture::Capture;
use camreg::geometry::Point3;
use camreg::mesh::Bvh;
use camreg::metrics::{cloud_to_mesh, DistanceStats};
use camreg::reconstruct::{fuse_rgbd, fuse_tsdf, FusionParams, TsdfParams};
use camreg::sim::rgbd::{simulate_rgbd, RgbdParams};

/// The default capture with only the depth camera's errors (`model`): robot and hand-eye
/// errors move the whole cloud, and the head frame adds points off the head; both are scored by
/// the registration tests.
fn depth_errors_only(model: camreg::sim::rgbd::DepthModel) -> RgbdParams {
    RgbdParams {
        scene: camreg::sim::scene::SceneParams {
            head_frame: false,
            ..Default::default()
        },
        depth_model: model,
        robot_noise_mm: 0.0,
        robot_noise_deg: 0.0,
        hand_eye_error_mm: 0.0,
        hand_eye_error_deg: 0.0,
        ..Default::default()
    }
}

#[test]
fn fused_head_is_accurate_and_complete() {
    let dir = tempfile::tempdir().unwrap();
    let params = depth_errors_only(camreg::sim::rgbd::DepthModel::Gaussian);
    let t0 = std::time::Instant::now();
    let truth = simulate_rgbd(dir.path(), &params, false).unwrap();
    eprintln!("simulate: {:.2} s", t0.elapsed().as_secs_f64());
    let capture = Capture::open(dir.path()).unwrap();
    assert_eq!(capture.manifest.frames.len(), 20);
    let t0 = std::time::Instant::now();
    let cloud = fuse_rgbd(&capture, &FusionParams::default()).unwrap();
    eprintln!(
        "fuse: {:.2} s, {} points",
        t0.elapsed().as_secs_f64(),
        cloud.len()
    );

    let head_base = truth.head_ct.transformed(truth.base_from_ct.iso());
    let bvh = Bvh::new(&head_base).unwrap();
    // head points: above the table
    let head_pts: Vec<Point3> = cloud.points.iter().copied().filter(|p| p.z > 3.0).collect();
    let d = cloud_to_mesh(&head_pts, &bvh);
    let st = DistanceStats::of(&d).unwrap();
    let sd_at_350 = params.depth_noise_base_mm + params.depth_noise_per_m2_mm * 0.35f64.powi(2);
    eprintln!("distance to truth: mean {:.3} mm, median {:.3}, p95 {:.3}, max {:.3} (per-pixel sd {sd_at_350:.3})", st.mean_mm, st.median_mm, st.p95_mm, st.max_mm);
    assert!(
        st.mean_mm <= sd_at_350,
        "mean {} > noise {sd_at_350}",
        st.mean_mm
    );
    // fused normals face outward and agree with the true surface
    let normals = cloud.normals.as_ref().unwrap();
    let angles: Vec<f64> = cloud
        .points
        .iter()
        .zip(normals)
        .filter(|(p, _)| p.z > 3.0)
        .filter_map(|(p, n)| {
            bvh.closest(p, 2.0)
                .map(|h| n.dot(&h.normal).clamp(-1.0, 1.0).acos().to_degrees())
        })
        .collect();
    let na = DistanceStats::of(&angles).unwrap();
    eprintln!(
        "normal error: mean {:.2} deg, p95 {:.2} deg",
        na.mean_mm, na.p95_mm
    );
    assert!(na.mean_mm < 10.0 && na.p95_mm < 25.0);

    // completeness: share of the visible true surface with a reconstructed point within 2 mm
    let completeness = camreg::eval::experiments::completeness(&cloud, &truth, 2.0).unwrap();
    eprintln!("completeness {completeness:.4} of the visible head");
    assert!(completeness >= 0.95, "completeness {completeness}");
}

/// TSDF fusion (`--fusion tsdf`, 1 mm voxels, 4 mm truncation) of the simulated head with
/// the D4xx-style depth camera (disparity steps, noise growing with z², edge fattening,
/// holes): the surface read back from the volume is as close to the true head as the
/// camera's per-pixel noise, its normals agree with the truth, and it covers the visible
/// head as leaf fusion does.
#[test]
fn tsdf_fusion_of_camera_like_depth_is_accurate_and_complete() {
    let dir = tempfile::tempdir().unwrap();
    let params = depth_errors_only(camreg::sim::rgbd::DepthModel::D4xx(Default::default()));
    let truth = simulate_rgbd(dir.path(), &params, false).unwrap();
    let capture = Capture::open(dir.path()).unwrap();
    let head_base = truth.head_ct.transformed(truth.base_from_ct.iso());
    let bvh = Bvh::new(&head_base).unwrap();
    let score = |cloud: &camreg::cloud::PointCloud, what: &str| {
        let head: Vec<(Point3, camreg::geometry::Vector3)> = cloud
            .points
            .iter()
            .zip(cloud.normals.as_ref().unwrap())
            .filter(|(p, _)| p.z > 3.0)
            .map(|(p, n)| (*p, *n))
            .collect();
        let pts: Vec<Point3> = head.iter().map(|h| h.0).collect();
        let d = DistanceStats::of(&cloud_to_mesh(&pts, &bvh)).unwrap();
        let angles: Vec<f64> = head
            .iter()
            .filter_map(|(p, n)| {
                bvh.closest(p, 2.0)
                    .map(|h| n.dot(&h.normal).clamp(-1.0, 1.0).acos().to_degrees())
            })
            .collect();
        let a = DistanceStats::of(&angles).unwrap();
        let c = camreg::eval::experiments::completeness(cloud, &truth, 2.0).unwrap();
        eprintln!(
            "{what}: {} points, distance to truth mean {:.3} mm p95 {:.3}, normals mean {:.2}° p95 {:.2}°, completeness {c:.4}",
            cloud.len(), d.mean_mm, d.p95_mm, a.mean_mm, a.p95_mm
        );
        (d, a, c)
    };
    let t0 = std::time::Instant::now();
    let (tsdf, stats) = fuse_tsdf(&capture, &TsdfParams::default()).unwrap();
    eprintln!("tsdf: {:.2} s, {stats:?}", t0.elapsed().as_secs_f64());
    let leaves = fuse_rgbd(&capture, &FusionParams::default()).unwrap();
    let (d, a, c) = score(&tsdf, "tsdf");
    let (dl, _, cl) = score(&leaves, "leaves");
    // the D4xx model's depth sd at the capture's 350 mm: subpixel noise of 0.08 px on a
    // disparity of f·B/z, i.e. z²·0.08/(f·B)
    let f = capture.manifest.intrinsics.fx;
    let sd_at_350 = 350.0f64.powi(2) * 0.08 / (f * 50.0);
    assert!(
        d.mean_mm <= sd_at_350,
        "mean {} mm (sd {sd_at_350})",
        d.mean_mm
    );
    assert!(
        d.mean_mm <= dl.mean_mm * 1.1,
        "tsdf {} mm, leaves {} mm",
        d.mean_mm,
        dl.mean_mm
    );
    assert!(a.mean_mm < 10.0 && a.p95_mm < 25.0, "normals {a:?}");
    assert!(
        c >= 0.95 && c >= cl - 0.02,
        "completeness {c} (leaves {cl})"
    );
}

#[test]
fn bad_manifests_name_the_frame_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let p = RgbdParams {
        views: 3,
        width: 64,
        height: 48,
        masks: true,
        ..Default::default()
    };
    simulate_rgbd(dir.path(), &p, false).unwrap();
    image::GrayImage::new(10, 10)
        .save(dir.path().join("masks/small.png"))
        .unwrap();
    let mpath = dir.path().join("manifest.json");
    let good = std::fs::read_to_string(&mpath).unwrap();
    let check = |edit: &dyn Fn(&mut serde_json::Value), must: &str| {
        let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
        edit(&mut v);
        std::fs::write(&mpath, v.to_string()).unwrap();
        let e = Capture::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains(must), "expected `{must}` in: {e}");
    };
    check(
        &|v| v["frames"][1]["rgb"] = "rgb/missing.png".into(),
        "frame 1 rgb",
    );
    check(
        &|v| v["frames"][2]["T_base_flange"][0][0] = 3.0.into(),
        "frame 2 T_base_flange",
    );
    check(&|v| v["version"] = 99.into(), "version 99");
    check(
        &|v| v["frames"][0]["depth"] = "rgb/001.png".into(),
        "frame 0 depth",
    );
    // masks: missing, of another size than the camera's, on a frame without colour
    check(
        &|v| v["frames"][1]["mask"] = "masks/missing.png".into(),
        "frame 1 mask",
    );
    check(
        &|v| v["frames"][2]["mask"] = "masks/small.png".into(),
        "is 10×10, the camera is 64×48",
    );
    check(
        &|v| {
            v["frames"][0].as_object_mut().unwrap().remove("rgb");
        },
        "masks a colour image the frame lacks",
    );
    // a depth image of the wrong size
    check(&|v| v["intrinsics"]["width"] = 65.into(), "frame 0");
    std::fs::write(&mpath, &good).unwrap();
    assert!(Capture::open(dir.path()).is_ok());
    // an existing capture is not overwritten without being asked
    assert!(simulate_rgbd(dir.path(), &p, false)
        .unwrap_err()
        .to_string()
        .contains("exists"));
}

/// A capture too large to hold is fused in two streamed passes: the same clouds, bit for bit,
/// for the whole capture and for its halves.
#[test]
fn streamed_fusion_is_the_held_fusion() {
    let dir = tempfile::tempdir().unwrap();
    let params = RgbdParams {
        views: 8,
        width: 320,
        height: 240,
        ..Default::default()
    };
    simulate_rgbd(dir.path(), &params, false).unwrap();
    let capture = Capture::open(dir.path()).unwrap();
    let halves = capture.halves().unwrap();
    let p = FusionParams::default();
    let (held, held_parts) = camreg::reconstruct::fuse_rgbd_parts(&capture, &p, &halves).unwrap();
    let (streamed, streamed_parts) =
        camreg::reconstruct::fuse_rgbd_streamed(&capture, &p, &halves).unwrap();
    assert!(held.len() > 10_000, "{} points", held.len());
    for (a, b) in std::iter::once((&held, &streamed)).chain(held_parts.iter().zip(&streamed_parts))
    {
        assert_eq!(a.points, b.points);
        assert_eq!(a.normals, b.normals);
        assert_eq!(a.colors, b.colors);
    }
    assert_eq!(held_parts.len(), 2);
    assert!(held_parts[0].len() < held.len());
}

/// The demo's capture (20 RGB-D views, seed 1) with a D4xx-style depth camera instead of the
/// Gaussian model: the left band, holes and disparity steps are there, and the registration's
/// TRE stays within 0.2 mm of the Gaussian model's (issue 17).
#[test]
fn a_d4xx_depth_camera_registers_as_the_gaussian_model_does() {
    let dir = tempfile::tempdir().unwrap();
    let mut tre = Vec::new();
    for model in ["gaussian", "d4xx"] {
        let cap = common::simulate(&dir.path().join(model), &["--rgbd", "--depth-model", model]);
        let out = dir.path().join(format!("{model}.json"));
        let o = common::camreg(&[
            "register",
            "--capture",
            common::s(&cap),
            "--ct",
            common::s(&cap.join("ct_skin.ply")),
            "--out",
            common::s(&out),
            "-q",
        ]);
        assert_eq!(o.status.code(), Some(0), "{model}: {}", common::stderr(&o));
        let r = common::read_json(&out);
        let truth = common::read_json(&cap.join("truth.json"));
        let est = camreg::io::json::iso_from_value(&r["T_base_ct"], "result").unwrap();
        let tru = camreg::io::json::iso_from_value(&truth["T_base_ct"], "truth").unwrap();
        let targets = camreg::io::points::read_points(&cap.join("targets_ct.csv")).unwrap();
        let mean = targets
            .iter()
            .map(|t| (est * t.position - tru * t.position).norm())
            .sum::<f64>()
            / targets.len() as f64;
        if model == "d4xx" {
            assert!(
                truth["noise"]["depth_model"]["d4xx"]["baseline_mm"] == 50.0,
                "{truth}"
            );
            // the band the right imager does not see: f·B/z px at the left edge
            let d = image::open(cap.join("depth/000.png"))
                .unwrap()
                .into_luma16();
            let first = (0..d.width())
                .find(|&x| (0..d.height()).any(|y| d.get_pixel(x, y).0[0] > 0))
                .unwrap();
            assert!(first > 40, "depth from column {first}");
        }
        eprintln!("{model}: mean TRE {mean:.3} mm");
        tre.push(mean);
    }
    assert!((tre[0] - tre[1]).abs() <= 0.2, "TRE {tre:?}");
}
