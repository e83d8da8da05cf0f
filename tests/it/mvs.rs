//! Patch-based multi-view stereo against ground truth: a simulated textured head (distance of
//! every point to the true scene surface, completeness against the surface the views see, the
//! same output on 1 and 2 threads, a view with a 5 mm pose error reported), and the real
//! Middlebury templeSparseRing set against PMVS2's figures (`../shared/anchors/README.md`).

use crate::common;

use camreg::capture::Capture;
use camreg::geometry::Point3;
use camreg::mesh::bvh::Bvh;
use camreg::metrics::tre;
use camreg::reconstruct::mvs::{reconstruct, reconstruct_views, MvsParams};
use camreg::reconstruct::{fuse_rgbd, FusionParams};
use camreg::register::pipeline::{register_head, PipelineParams};
use camreg::sim::rgbd::{simulate_rgbd_with, Poses, RgbdParams};
use kiddo::{KdTree, SquaredEuclidean};

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// An RGB-D simulation in a temporary folder: the folder, the capture's path, the truth and the
/// opened capture (stereo reads its colour images, the fusion its depth).
fn simulated(
    p: &RgbdParams,
) -> (
    tempfile::TempDir,
    std::path::PathBuf,
    camreg::sim::rgbd::RgbdTruth,
    Capture,
) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("cap");
    let truth = simulate_rgbd_with(&d, p, &Poses::Arcs, false).unwrap();
    let cap = Capture::open(&d).unwrap();
    (dir, d, truth, cap)
}

/// How close a stereo cloud is to the truth of its simulation.
struct Score {
    /// Distances of the points within 5 mm of the true skin to it (what the sphere extraction
    /// keeps), mm.
    head_mean: f64,
    head_median: f64,
    /// Share of those points 1–5 mm off the skin (the floaters), and the farthest of them (mm).
    floaters: f64,
    head_worst: f64,
    /// Points further than 5 mm from the skin (table, frame, clutter, outliers).
    off_head: usize,
    /// Median distance of every point to the whole true scene (head, table, frame), mm.
    scene_median: f64,
    /// Share of the visible head (the RGB-D fusion's points on the true skin) with a stereo
    /// point within 2 mm; and of the part of it stereo can reach: seen unoccluded, inside the
    /// image and within the patch angle by at least the views a patch needs (PMVS's
    /// minImageNum and 60°) — the rest is seen by one or two cameras only, or grazed.
    covered: f64,
    covered_reachable: f64,
}

fn score(
    cloud: &camreg::cloud::PointCloud,
    cap: &Capture,
    truth: &camreg::sim::rgbd::RgbdTruth,
    p: &RgbdParams,
    params: &MvsParams,
) -> Score {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let scene = Bvh::new(&truth.scene_mesh).unwrap();
    let dist: Vec<f64> = cloud
        .points
        .iter()
        .map(|x| {
            scene
                .closest(x, 50.0)
                .map_or(50.0, |h| (h.point - x).norm())
        })
        .collect();
    let far = dist.iter().filter(|&&x| x > 2.0).count() as f64 / dist.len() as f64;
    let scene_median = median(dist);
    let mut head = truth.head_ct.clone();
    for v in head.vertices.iter_mut() {
        *v = truth.base_from_ct.iso() * *v;
    }
    let head = Bvh::new(&head).unwrap();
    let on_head: Vec<f64> = cloud
        .points
        .iter()
        .filter_map(|x| head.closest(x, 5.0).map(|h| (h.point - x).norm()))
        .collect();
    let head_mean = on_head.iter().sum::<f64>() / on_head.len() as f64;
    let floaters = on_head.iter().filter(|&&d| d > 1.0).count() as f64 / on_head.len() as f64;
    let head_worst = on_head.iter().copied().fold(0.0, f64::max);
    let n_head = on_head.len();
    let head_median = median(on_head);

    let mut tree: KdTree<f64, 3> = KdTree::new();
    for (i, x) in cloud.points.iter().enumerate() {
        tree.add(&[x.x, x.y, x.z], i as u64);
    }
    let near = |x: &Point3| {
        tree.nearest_one::<SquaredEuclidean>(&[x.x, x.y, x.z])
            .distance
            <= 4.0
    };
    let fused = fuse_rgbd(cap, &FusionParams::default()).unwrap();
    let seen: Vec<&Point3> = fused
        .points
        .iter()
        .filter(|x| head.closest(x, 1.0).is_some())
        .collect();
    let cos_max = params.max_angle_deg.to_radians().cos();
    let (w, h) = (p.width as f64, p.height as f64);
    let views_seeing = |x: &Point3| {
        let n = head.closest(x, 2.0).map(|c| c.normal).unwrap();
        truth
            .base_from_cam
            .iter()
            .filter(|c| {
                let iso = c.iso();
                let centre = Point3::from(iso.translation.vector);
                let (d, l) = ((x - centre).normalize(), (x - centre).norm());
                let in_image = truth
                    .intrinsics
                    .project(&(iso.inverse() * x))
                    .is_some_and(|(u, v)| u >= 0.0 && v >= 0.0 && u < w && v < h);
                d.dot(&n).abs() >= cos_max
                    && in_image
                    && scene
                        .ray_cast(&centre, &d, l + 10.0)
                        .is_none_or(|hit| hit.t >= l - 1.0)
            })
            .count()
    };
    let reachable: Vec<&&Point3> = seen
        .iter()
        .filter(|x| views_seeing(x) >= params.min_images)
        .collect();
    let share = |pts: &[&&Point3]| pts.iter().filter(|x| near(x)).count() as f64 / pts.len() as f64;
    let covered = share(&seen.iter().collect::<Vec<_>>());
    let covered_reachable = share(&reachable);
    eprintln!(
        "{} points, {far:.4} over 2 mm from the scene (median {scene_median:.3} mm); head: {n_head} \
         points, mean {head_mean:.3} mm, median {head_median:.3}, {floaters:.4} 1–5 mm off; completeness {covered:.3} of \
         the head any view sees, {covered_reachable:.3} of the {:.3} of it {} views see within {}°",
        cloud.len(),
        reachable.len() as f64 / seen.len() as f64,
        params.min_images,
        params.max_angle_deg
    );
    Score {
        head_mean,
        head_median,
        floaters,
        head_worst,
        off_head: cloud.len() - n_head,
        scene_median,
        covered,
        covered_reachable,
    }
}

#[test]
fn simulated_head_is_reconstructed_close_to_the_truth() {
    let p = RgbdParams {
        views: 12,
        width: 480,
        height: 360,
        seed: 4,
        ..Default::default()
    };
    let (_dir, d, truth, cap) = simulated(&p);
    let params = MvsParams {
        level: 0,
        ..Default::default()
    };
    let (cloud, stats) = in_pool(2, || reconstruct(&cap, &params)).unwrap();
    eprintln!("{stats:?}");
    assert!(cloud.len() > 5_000, "{} points", cloud.len());

    let s = score(&cloud, &cap, &truth, &p, &params);
    // measured: head mean 0.19, median 0.15 mm (0.25 and 0.17 before the depth polish and the
    // surface test); of the head three views see, 0.98 covered (0.71 of all the head any view
    // sees: the rest is seen by one or two views or grazed)
    assert!(
        s.head_median < 0.2 && s.head_mean < 0.25,
        "head mean {}, median {}",
        s.head_mean,
        s.head_median
    );
    assert!(
        s.floaters < 0.01,
        "{} of the head points 1–5 mm off",
        s.floaters
    );
    assert!(s.scene_median < 0.3, "scene median {}", s.scene_median);
    assert!(s.covered > 0.65, "completeness {}", s.covered);
    assert!(
        s.covered_reachable > 0.95,
        "completeness {}",
        s.covered_reachable
    );

    // under this capture's pose noise (robot 0.1 mm / 0.02°, hand-eye 0.3 mm) pairs of views
    // disagree by more than the two-view round allows, so the default leaves it out
    // (measured 0.5–0.6 px at nine pairs in ten; exact poses 0.26)
    let agreement = stats.pose_agreement_px.unwrap();
    assert!(
        agreement > 0.42 && stats.two_view_baseline_deg.is_none(),
        "pose agreement {agreement} px, two-view baseline {:?}",
        stats.two_view_baseline_deg
    );

    // the two-view round covers more of the head, at a cost in accuracy under pose noise
    let wide = MvsParams {
        two_view: camreg::reconstruct::mvs::TwoView::Baseline(10.0),
        ..params
    };
    let (two, _) = in_pool(2, || reconstruct(&cap, &wide)).unwrap();
    let t = score(&two, &cap, &truth, &p, &wide);
    assert!(
        t.covered > s.covered + 0.05 && t.head_mean < 0.3,
        "two-view round: {} covered, mean {} mm; without: {}",
        t.covered,
        t.head_mean,
        s.covered
    );

    // the same output on 1 thread
    let (one, _) = in_pool(1, || reconstruct(&cap, &params)).unwrap();
    assert!(
        one.points == cloud.points && one.normals == cloud.normals,
        "thread count changed the output"
    );

    // a view whose pose is 5 mm off is reported
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("manifest.json")).unwrap()).unwrap();
    let x = m["frames"][5]["T_base_flange"][0][3].as_f64().unwrap();
    m["frames"][5]["T_base_flange"][0][3] = serde_json::json!(x + 5.0);
    std::fs::write(d.join("manifest.json"), serde_json::to_string(&m).unwrap()).unwrap();
    let cap = Capture::open(&d).unwrap();
    let (_, bad) = in_pool(2, || reconstruct(&cap, &params)).unwrap();
    eprintln!("consistency {:?}", bad.view_consistency);
    assert_eq!(bad.suspect_views, [5], "{:?}", bad.view_consistency);
}

/// Issue 20's setting: 20 views of `width × height`, exact robot poses and hand-eye.
fn exact_poses(seed: u64, width: u32, height: u32) -> RgbdParams {
    RgbdParams {
        views: 20,
        width,
        height,
        seed,
        robot_noise_mm: 0.0,
        robot_noise_deg: 0.0,
        hand_eye_error_mm: 0.0,
        hand_eye_error_deg: 0.0,
        ..Default::default()
    }
}

/// Issue 20's three exact-pose heads.
const EXACT_HEADS: [(u64, u32, u32); 3] = [(1, 482, 362), (2, 482, 362), (1, 640, 480)];

#[test]
#[ignore = "full size (three heads, ≈ 1 min on 2 cores): tools/long_tests.sh"]
fn exact_poses_beat_pmvs2_on_accuracy_and_completeness_on_three_heads() {
    exact_poses_beat_pmvs2(&EXACT_HEADS);
}

/// The first of the three heads (where the thread count is checked too).
#[test]
fn exact_poses_beat_pmvs2_on_accuracy_and_completeness() {
    exact_poses_beat_pmvs2(&EXACT_HEADS[..1]);
}

fn exact_poses_beat_pmvs2(heads: &[(u64, u32, u32)]) {
    // issue 20's setting: 20 views of 482×362 (seed 002's quarter resolution) with exact poses,
    // and 640×480; PMVS2 at level 0 on such renders: mean 0.097 mm / 81.4 % and 0.089 / 81.2 %
    // of the visible head (two heads). Measured: 0.083 / 86.0 %, 0.083 / 85.0 %, and at 640×480
    // 0.060 / 82.9 %; floaters 0.03–0.07 % (2.2–2.5 % at issue 20's filing, 0.07–0.2 % before
    // the small pieces at the rim were dropped).
    for &(seed, width, height) in heads {
        let p = exact_poses(seed, width, height);
        let (_dir, _, truth, cap) = simulated(&p);
        let params = MvsParams {
            level: 0,
            ..Default::default()
        };
        let (cloud, stats) = in_pool(2, || reconstruct(&cap, &params)).unwrap();
        let s = score(&cloud, &cap, &truth, &p, &params);
        let case = format!("seed {seed} at {width}×{height}");
        // the poses agree: the two-view round runs, at ≈ 15°
        let baseline = stats.two_view_baseline_deg.unwrap_or(0.0);
        assert!(
            (10.0..20.0).contains(&baseline),
            "{case}: two-view baseline {baseline}, agreement {:?}",
            stats.pose_agreement_px
        );
        assert!(s.head_mean <= 0.1, "{case}: head mean {}", s.head_mean);
        assert!(s.covered >= 0.814, "{case}: completeness {}", s.covered);
        assert!(s.floaters < 0.0012, "{case}: floaters {}", s.floaters);
        // the agreement, the two-view round and the quadric fit on 1 thread as on 2
        if seed == 1 && width == 482 {
            let (one, _) = in_pool(1, || reconstruct(&cap, &params)).unwrap();
            assert!(
                one.points == cloud.points && one.normals == cloud.normals,
                "thread count changed the output"
            );
        }
    }
}

/// The masked heads: issue 20's, with seed 3 for seed 2.
const MASKED_HEADS: [(u64, u32, u32); 3] = [(1, 482, 362), (3, 482, 362), (1, 640, 480)];

#[test]
#[ignore = "full size (three heads, ≈ 1 min on 2 cores): tools/long_tests.sh"]
fn masks_leave_no_fringe_on_three_heads_and_an_all_object_mask_changes_nothing() {
    masks_leave_no_fringe(&MASKED_HEADS);
}

/// The first of the three heads (where the all-object mask is checked too).
#[test]
fn masks_leave_no_fringe_and_an_all_object_mask_changes_nothing() {
    masks_leave_no_fringe(&MASKED_HEADS[..1]);
}

fn masks_leave_no_fringe(heads: &[(u64, u32, u32)]) {
    // issue 20's heads with the simulator's masks of the head (PMVS2's optional masks): the
    // fringe grown 1–3 px outside the silhouettes (17 / 40 / 15 points 1–5 mm off without
    // masks) goes with the table and the frame, and so does a patch 25 mm off in front of the
    // head that the silhouettes of most views leave out; what stays over 1 mm off is the tail
    // of the accuracy (measured: at most 1.5 mm off, 5 / 6 / 6 points over 1 mm; 0.083 / 0.082
    // / 0.061 mm mean; completeness 85.6 / 85.2 / 82.5 %)
    for &(seed, width, height) in heads {
        let p = RgbdParams {
            masks: true,
            ..exact_poses(seed, width, height)
        };
        let (_dir, _, truth, cap) = simulated(&p);
        let params = MvsParams {
            level: 0,
            ..Default::default()
        };
        let (cloud, stats) = in_pool(2, || reconstruct(&cap, &params)).unwrap();
        assert_eq!(stats.masked_views, 20);
        let s = score(&cloud, &cap, &truth, &p, &params);
        let case = format!("seed {seed} at {width}×{height} with masks");
        assert_eq!(s.off_head, 0, "{case}: points off the head");
        assert!(
            s.head_worst < 2.0,
            "{case}: a point {} mm off",
            s.head_worst
        );
        assert!(s.floaters < 0.0004, "{case}: floaters {}", s.floaters);
        assert!(s.head_mean <= 0.1, "{case}: head mean {}", s.head_mean);
        assert!(s.covered >= 0.814, "{case}: completeness {}", s.covered);
        if seed == 1 && width == 482 {
            // masks that call every pixel the object leave the stereo as it is without masks
            let mut views = camreg::reconstruct::mvs::views::load_views(&cap, 0).unwrap();
            let bare = in_pool(2, || {
                for v in views.iter_mut() {
                    v.mask = None;
                }
                let (bare, _) = reconstruct_views(&views, &params).unwrap();
                for v in views.iter_mut() {
                    v.mask = Some(vec![true; v.width * v.height]);
                }
                let (all, _) = reconstruct_views(&views, &params).unwrap();
                (bare, all)
            });
            assert!(bare.0.points == bare.1.points && bare.0.normals == bare.1.normals);
            assert!(bare.0.len() > cloud.len(), "the masks dropped nothing");
        }
    }
}

#[test]
fn twenty_views_meet_accuracy_completeness_and_the_tre_of_the_rgbd_path() {
    // the simulation's default capture (20 views of 640×480, seed 1), its colour images through
    // the stereo and its depth through the fusion: the same views, poses and hand-eye error
    let p = RgbdParams::default();
    let (_dir, _, truth, cap) = simulated(&p);
    let params = MvsParams {
        level: 0,
        ..Default::default()
    };
    let (stereo, _) = in_pool(2, || reconstruct(&cap, &params)).unwrap();
    // issue 6's checks on this capture: mean ≤ 0.3 mm, ≥ 95 % of the reachable head covered
    // (measured 0.21 mm and 0.99)
    let s = score(&stereo, &cap, &truth, &p, &params);
    assert!(s.head_mean <= 0.3, "head mean {}", s.head_mean);
    assert!(
        s.covered_reachable >= 0.95,
        "completeness {}",
        s.covered_reachable
    );
    let fused = fuse_rgbd(&cap, &FusionParams::default()).unwrap();
    let targets_base: Vec<Point3> = truth
        .targets_ct
        .iter()
        .map(|t| truth.base_from_ct.iso() * t)
        .collect();
    let tre_of = |cloud: &camreg::cloud::PointCloud| {
        let r = register_head(
            cloud,
            &truth.head_ct,
            &PipelineParams {
                position: Some(p.scene.placement.position),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.verdict, "ok", "{:?}", r.warnings);
        tre(&truth.targets_ct, &targets_base, &r.ct_from_base.inverse()).unwrap()
    };
    let (on_stereo, on_fused) = (tre_of(&stereo), tre_of(&fused));
    eprintln!(
        "TRE RMS {:.3} mm (max {:.3}) on the stereo cloud, {:.3} (max {:.3}) on the RGB-D fusion",
        on_stereo.rms_mm, on_stereo.stats.max_mm, on_fused.rms_mm, on_fused.stats.max_mm
    );
    // measured 0.22 mm on the stereo cloud against 0.40 on the fusion (seed 2 at 482×362:
    // 0.42 against 0.35): the same within the 0.2 mm the two paths differ by either way
    assert!(
        on_stereo.rms_mm <= on_fused.rms_mm + 0.2,
        "stereo {on_stereo:?} against fusion {on_fused:?}"
    );
    assert!(on_stereo.rms_mm < 1.0 && on_fused.rms_mm < 1.0);
}

#[test]
fn temple_sparse_ring_at_level_1_matches_pmvs2_inside_the_box() {
    let Some(data) = common::shared_data() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cap_dir = dir.path().join("temple");
    let o = common::camreg(&[
        "capture",
        "--backend",
        "middlebury",
        "--par",
        common::s(&data.join("mvs-templeSparseRing/templeSR_par.txt")),
        "--robot-accuracy-mm",
        "0.3",
        "--robot-accuracy-deg",
        "0.03",
        "--out",
        common::s(&cap_dir),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let cap = Capture::open(&cap_dir).unwrap();
    assert_eq!(cap.manifest.frames.len(), 16);
    // what the import states: the pose accuracy given, the hand-eye exact (camera poses), the
    // intrinsics' covariance not known (assumed by the registration, and said so)
    let u = cap
        .manifest
        .uncertainty
        .as_ref()
        .expect("stated uncertainty");
    let r = u.robot.expect("the stated pose accuracy");
    assert_eq!((r.translation_mm, r.rotation_deg), (0.3, 0.03));
    let he = u.hand_eye.as_ref().expect("the hand-eye stated");
    assert!(he.covariance.iter().flatten().all(|c| *c == 0.0));
    assert!(u.intrinsics.is_none() && u.depth_scale_sd.is_none());
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("robot pose accuracy: 0.3 mm / 0.03° per axis, as stated")
            && said.contains("hand-eye: stated exact")
            && said.contains("intrinsics covariance: not stated; the registration assumes"),
        "{said}"
    );
    // the first camera: K [R | t] of the par file, metres → mm
    let x = cap.base_from_cam(0).unwrap();
    let c = x.iso().translation.vector;
    assert!(
        (x.iso().inverse().translation.vector.z - 614.604845959).abs() < 1e-6,
        "{c}"
    );

    // through the command line, with the statistics and the report, at the defaults: camreg
    // measures that pairs of these views disagree by up to 0.74 px (nine in ten; real images at
    // half size, against 0.26 px for exact simulated poses) and leaves the two-view round out;
    // the later rounds' lower NCC threshold (PMVS2's) makes up the count (12 436 inside without)
    let (out, stats_json, report) = (
        dir.path().join("temple.ply"),
        dir.path().join("stats.json"),
        dir.path().join("report"),
    );
    let o = common::camreg(&[
        "-q",
        "reconstruct",
        common::s(&cap_dir),
        "--threads",
        "2",
        "--out",
        common::s(&out),
        "--stats",
        common::s(&stats_json),
        "--report",
        common::s(&report),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let cloud = camreg::io::read_cloud(&out, camreg::io::Unit::Mm).unwrap();
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats_json).unwrap()).unwrap();
    let stats = &stats["stats"];
    eprintln!("{stats}");
    assert_eq!(stats["patches"].as_u64(), Some(cloud.len() as u64));
    assert!(
        stats["two_view_baseline_deg"].is_null(),
        "{}",
        stats["two_view_baseline_deg"]
    );
    let agreement = stats["pose_agreement_px"].as_f64().unwrap();
    assert!(
        (0.5..1.2).contains(&agreement),
        "pose agreement {agreement}"
    );
    // the tight bounding box of the README (m → mm)
    let lo = [-73.568, 21.728, -12.445];
    let hi = [28.855, 181.892, 62.736];
    let inside = cloud
        .points
        .iter()
        .filter(|p| (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]))
        .count();
    let share = inside as f64 / cloud.len() as f64;
    eprintln!(
        "{inside} of {} points inside the box ({share:.3})",
        cloud.len()
    );
    // PMVS2 at level 1: 16 397 points, 80 % inside → 13 118 inside
    assert!(inside >= 13_118, "{inside} inside");
    // measured 0.876, 13 209 inside (PMVS2 0.80; issue 6 asks 0.85): the rest is the textured
    // cloth behind
    assert!(share >= 0.85, "{share}");
    assert_eq!(
        stats["suspect_views"].as_array().map(Vec::len),
        Some(0),
        "{}",
        stats["view_consistency"]
    );

    // the report's 3D view draws the cloud and its cameras
    common::assert_view_draws(
        &report.join("index.html"),
        &["stereo cloud", "cameras"],
        false,
    );
    // the report shows the temple: three pictures, each mostly the cloud's own colours in the
    // middle (the cloud framed, not a blank page)
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    let pictures: Vec<&str> = html
        .split("data:image/png;base64,")
        .skip(1)
        .map(|p| &p[..p.find('"').unwrap()])
        .collect();
    assert_eq!(pictures.len(), 3, "pictures in the report");
    use base64::Engine;
    for p in pictures {
        let png = base64::engine::general_purpose::STANDARD.decode(p).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        let (w, h) = img.dimensions();
        let centre = (w / 4..3 * w / 4)
            .flat_map(|x| (h / 4..3 * h / 4).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 != [255, 255, 255])
            .count() as f64
            / (w * h / 4) as f64;
        assert!(centre > 0.3, "{centre} of the picture's middle drawn");
    }
}

#[test]
fn bad_middlebury_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let par = dir.path().join("x_par.txt");
    let out = dir.path().join("cap");
    // `capture --backend middlebury` of `par` with `extra` fails saying `said`, writing nothing
    let refused = |extra: &[&str], said: &str| {
        let mut args = vec![
            "capture",
            "--backend",
            "middlebury",
            "--par",
            common::s(&par),
        ];
        args.extend(extra);
        args.extend(["--out", common::s(&out)]);
        common::expect_error(&args, &out.join("manifest.json"), said);
    };
    std::fs::write(&par, "2\na.png 1 0 0 0 1 0 0 0 1\n").unwrap();
    refused(&[], "image line 1: 10 fields, expected 22");
    // R not a rotation
    let line = "a.png 1500 0 300 0 1500 240 0 0 1 1 0 0 0 2 0 0 0 1 0 0 0.5";
    std::fs::write(&par, format!("1\n{line}\n")).unwrap();
    refused(&[], "R is not a rotation");
    // options the backend cannot use are refused, not ignored
    let line = "a.png 1500 0 300 0 1500 240 0 0 1 1 0 0 0 1 0 0 0 1 0 0 0.5";
    std::fs::write(&par, format!("1\n{line}\n")).unwrap();
    refused(&["--depth-scale-sd", "0.01"], "cannot use --depth-scale-sd");
    refused(&["--hand-eye", "he.json"], "cannot use --hand-eye");
    // a camera file of another camera states nothing about this one
    image::RgbImage::new(600, 480)
        .save(dir.path().join("a.png"))
        .unwrap();
    let camera = dir.path().join("camera.json");
    let identity: Vec<Vec<f64>> = (0..9)
        .map(|i| (0..9).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    std::fs::write(
        &camera,
        serde_json::json!({
            "width": 600, "height": 480, "fx": 1400.0, "fy": 1500.0, "cx": 300.0, "cy": 240.0,
            "distortion": [0.0, 0.0, 0.0, 0.0, 0.0],
            "uncertainty": {"covariance": identity}
        })
        .to_string(),
    )
    .unwrap();
    refused(
        &["--camera", common::s(&camera)],
        "its covariance is not this camera's",
    );
}
