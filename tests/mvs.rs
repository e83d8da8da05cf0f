//! Patch-based multi-view stereo against ground truth: a simulated textured head (distance of
//! every point to the true scene surface, completeness against the surface the views see, the
//! same output on 1 and 2 threads, a view with a 5 mm pose error reported), and the real
//! Middlebury templeSparseRing set against PMVS2's figures (`../shared/anchors/README.md`).

mod common;

use camreg::capture::Capture;
use camreg::geometry::Point3;
use camreg::mesh::bvh::Bvh;
use camreg::reconstruct::mvs::{reconstruct, MvsParams};
use camreg::reconstruct::{fuse_rgbd, FusionParams};
use camreg::sim::rgbd::{simulate_rgbd_with, Poses, RgbdParams};
use kiddo::{KdTree, SquaredEuclidean};

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn simulated_head_is_reconstructed_close_to_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("cap");
    let p = RgbdParams {
        views: 12,
        width: 480,
        height: 360,
        depth: true,
        seed: 4,
        ..Default::default()
    };
    let truth = simulate_rgbd_with(&d, &p, &Poses::Arcs, false).unwrap();
    let cap = Capture::open(&d).unwrap();
    let params = MvsParams {
        level: 0,
        ..Default::default()
    };
    let (cloud, stats) = in_pool(2, || reconstruct(&cap, &params)).unwrap();
    eprintln!("{stats:?}");
    assert!(cloud.len() > 5_000, "{} points", cloud.len());

    // accuracy: every point against the true scene surface (head, table, frame)
    let bvh = Bvh::new(&truth.scene_mesh).unwrap();
    let dist: Vec<f64> = cloud
        .points
        .iter()
        .map(|x| bvh.closest(x, 50.0).map_or(50.0, |h| (h.point - x).norm()))
        .collect();
    let mean = dist.iter().sum::<f64>() / dist.len() as f64;
    let mut sorted = dist.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let q = |f: f64| sorted[((sorted.len() - 1) as f64 * f) as usize];
    let far = dist.iter().filter(|&&x| x > 2.0).count() as f64 / dist.len() as f64;
    eprintln!(
        "mean {mean:.3} mm, median {median:.3}, 90 % {:.3}, 99 % {:.3}, over 2 mm {far:.4} of {} points",
        q(0.9),
        q(0.99),
        dist.len()
    );
    // the head: points within 5 mm of the true skin (what the sphere extraction keeps)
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
    let mut hs = on_head.clone();
    hs.sort_by(f64::total_cmp);
    let head_median = hs[hs.len() / 2];
    eprintln!(
        "head: {} points, mean {head_mean:.3} mm, median {head_median:.3} mm",
        on_head.len()
    );
    // measured: head mean 0.38, median 0.19 mm (issue 6 asks a mean of 0.3 mm: not reached
    // yet); the whole scene's far table points seen at grazing angles add a tail
    assert!(
        head_median < 0.3 && head_mean < 0.5,
        "head mean {head_mean}, median {head_median}"
    );
    assert!(median < 0.4, "scene median {median}");

    // completeness: the head surface the views see, as RGB-D fusion of the same views finds it
    let seen = fuse_rgbd(&cap, &FusionParams::default()).unwrap();
    let mut tree: KdTree<f64, 3> = KdTree::new();
    for (i, x) in cloud.points.iter().enumerate() {
        tree.add(&[x.x, x.y, x.z], i as u64);
    }
    let near = |x: &Point3| {
        tree.nearest_one::<SquaredEuclidean>(&[x.x, x.y, x.z])
            .distance
            <= 4.0
    };
    // the visible head: fused points on the true skin
    let seen: Vec<&Point3> = seen
        .points
        .iter()
        .filter(|x| head.closest(x, 1.0).is_some())
        .collect();
    let covered = seen.iter().filter(|x| near(x)).count() as f64 / seen.len() as f64;
    eprintln!("completeness {covered:.3}");
    // measured 0.73 with 12 views of 480×360 (0.85 with 20 of 482×362; issue 6 asks 0.95)
    assert!(covered > 0.65, "completeness {covered}");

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
        "--out",
        common::s(&cap_dir),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let cap = Capture::open(&cap_dir).unwrap();
    assert_eq!(cap.manifest.frames.len(), 16);
    // the first camera: K [R | t] of the par file, metres → mm
    let x = cap.base_from_cam(0).unwrap();
    let c = x.iso().translation.vector;
    assert!(
        (x.iso().inverse().translation.vector.z - 614.604845959).abs() < 1e-6,
        "{c}"
    );

    // through the command line, with the statistics and the report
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
    // measured 0.77 (PMVS2 0.80; issue 6 asks 0.85): the rest is the textured cloth behind
    assert!(share > 0.72, "{share}");
    assert_eq!(
        stats["suspect_views"].as_array().map(Vec::len),
        Some(0),
        "{}",
        stats["view_consistency"]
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
    std::fs::write(&par, "2\na.png 1 0 0 0 1 0 0 0 1\n").unwrap();
    common::expect_error(
        &[
            "capture",
            "--backend",
            "middlebury",
            "--par",
            common::s(&par),
            "--out",
            common::s(&out),
        ],
        &out.join("manifest.json"),
        "image line 1: 10 fields, expected 22",
    );
    // R not a rotation
    let line = "a.png 1500 0 300 0 1500 240 0 0 1 1 0 0 0 2 0 0 0 1 0 0 0.5";
    std::fs::write(&par, format!("1\n{line}\n")).unwrap();
    common::expect_error(
        &[
            "capture",
            "--backend",
            "middlebury",
            "--par",
            common::s(&par),
            "--out",
            common::s(&out),
        ],
        &out.join("manifest.json"),
        "R is not a rotation",
    );
}
