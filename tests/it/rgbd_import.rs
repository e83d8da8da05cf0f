//! RGB-D sequences imported as people save them (issue 17): Open3D's folder layout with its
//! intrinsics JSON and trajectory.log (the real frames in `../shared/data/open3d-rgbd`), TUM's
//! lists with a ROS camera YAML and a timed ground truth (built from a simulated capture with
//! known truth), and the bad inputs an import must refuse before it writes anything.

use crate::common;
use common::{camreg, read_json, s, shared_data, stderr};

use std::path::Path;

use camreg::cloud::KdTree;
use camreg::geometry::{Iso3, Point3};

/// Open3D's back-projection of frame `i` (`PointCloud.create_from_depth_image` with depth
/// scale 1000 and the given truncation, then the trajectory's camera pose): every pixel with
/// 0 < z ≤ trunc, through the pinhole, into the world, in mm.
fn open3d_points(data: &Path, i: usize, trunc_mm: f64) -> Vec<Point3> {
    let cam = read_json(&data.join("camera_primesense.json"));
    let m: Vec<f64> = cam["intrinsic_matrix"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let (fx, fy, cx, cy) = (m[0], m[4], m[6], m[7]);
    let log = std::fs::read_to_string(data.join("trajectory.log")).unwrap();
    let rows: Vec<Vec<f64>> = log
        .lines()
        .skip(5 * i + 1)
        .take(4)
        .map(|l| l.split_whitespace().map(|t| t.parse().unwrap()).collect())
        .collect();
    let pose =
        nalgebra::Matrix4::from_fn(|r, c| rows[r][c] * if c == 3 && r < 3 { 1000.0 } else { 1.0 });
    let depth = image::open(data.join(format!("depth/{i:05}.png")))
        .unwrap()
        .into_luma16();
    let mut out = Vec::new();
    for (u, v, px) in depth.enumerate_pixels() {
        let z = px.0[0] as f64;
        if z > 0.0 && z <= trunc_mm {
            let p =
                nalgebra::Vector4::new((u as f64 - cx) * z / fx, (v as f64 - cy) * z / fy, z, 1.0);
            let w = pose * p;
            out.push(Point3::new(w.x, w.y, w.z));
        }
    }
    out
}

/// `camreg capture` of the Open3D sample folder into `cap` (succeeding).
fn import_open3d(data: &Path, cap: &Path) -> std::process::Output {
    let o = camreg(&[
        "capture",
        "--backend",
        "files",
        "--images",
        s(&data.join("color")),
        "--depth",
        s(&data.join("depth")),
        "--camera",
        s(&data.join("camera_primesense.json")),
        "--poses",
        s(&data.join("trajectory.log")),
        "--out",
        s(cap),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    o
}

/// `reconstruct --fusion tsdf` of the real Open3D sample against Open3D 0.19's
/// `ScalableTSDFVolume` on the same five frames with the same settings (4 mm voxels, 20 mm
/// truncation, 1.5 m; every 8th of its surface points in `tests/data/open3d_tsdf_points.ply`,
/// written by `tools/open3d_tsdf_reference.py`): the two surfaces agree to a fraction of a
/// voxel and camreg's is as complete.
#[test]
fn open3d_rgbd_tsdf_matches_open3ds_scalable_tsdf_volume() {
    let Some(shared) = shared_data() else { return };
    let data = shared.join("open3d-rgbd");
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("cap");
    import_open3d(&data, &cap);
    let fused = dir.path().join("tsdf.ply");
    let stats = dir.path().join("stats.json");
    let o = camreg(&[
        "reconstruct",
        s(&cap),
        "--fusion",
        "tsdf",
        "--voxel-mm",
        "4",
        "--truncation-mm",
        "20",
        "--max-depth-mm",
        "1500",
        "--out",
        s(&fused),
        "--stats",
        s(&stats),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let st = read_json(&stats);
    assert_eq!(st["method"], "tsdf");
    assert_eq!(st["tsdf"]["truncation_mm"], 20.0);
    let cloud = camreg::io::read_cloud(&fused, camreg::io::Unit::Mm).unwrap();
    assert!(cloud.normals.is_some() && cloud.colors.is_some());
    let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let meta = read_json(&here.join("open3d_tsdf_points.json"));
    let theirs =
        camreg::io::read_cloud(&here.join("open3d_tsdf_points.ply"), camreg::io::Unit::Mm).unwrap();
    let total = meta["points"].as_f64().unwrap();
    let ratio = cloud.len() as f64 / total;
    let tree = KdTree::new(&cloud.points).unwrap();
    let mut d: Vec<f64> = theirs.points.iter().map(|p| tree.nearest(p).1).collect();
    d.sort_by(f64::total_cmp);
    let (median, p90) = (d[d.len() / 2], d[d.len() * 9 / 10]);
    eprintln!(
        "Open3D {total} TSDF points, camreg {} ({ratio:.3}×): Open3D's to camreg's median {median:.3} mm, p90 {p90:.3} mm",
        cloud.len()
    );
    assert!(median <= 1.0, "median {median} mm");
    assert!(p90 <= 2.0, "p90 {p90} mm");
    assert!((0.9..1.2).contains(&ratio), "{ratio}× Open3D's points");
}

/// The real Open3D sample (5 PrimeSense frames, depth 1–2.7 m) in one `capture` command, fused
/// with the defaults: camreg's cloud covers what Open3D back-projects from the same pixels up
/// to the same 1.5 m limit.
#[test]
fn open3d_rgbd_folder_imports_and_fuses_to_open3ds_points() {
    let Some(shared) = shared_data() else { return };
    let data = shared.join("open3d-rgbd");
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("cap");
    let o = import_open3d(&data, &cap);
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("5 RGB-D frames"), "{said}");
    assert!(
        said.contains("Open3D trajectory.log") && said.contains("in m"),
        "{said}"
    );
    assert!(said.contains("T_flange_cam = I"), "{said}");
    let m = read_json(&cap.join("manifest.json"));
    assert_eq!(m["intrinsics"]["fx"], 525.0);
    assert_eq!(m["frames"][0]["depth_unit_mm"], 1.0);
    let fused = dir.path().join("fused.ply");
    let stats = dir.path().join("stats.json");
    let o = camreg(&[
        "reconstruct",
        s(&cap),
        "--out",
        s(&fused),
        "--stats",
        s(&stats),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let st = read_json(&stats);
    assert_eq!(st["fusion"]["max_depth_mm"], 1500.0);
    let cloud = camreg::io::read_cloud(&fused, camreg::io::Unit::Mm).unwrap();
    let tree = KdTree::new(&cloud.points).unwrap();
    let mut d: Vec<f64> = (0..5)
        .flat_map(|i| open3d_points(&data, i, 1500.0))
        .map(|p| tree.nearest(&p).1)
        .collect();
    let n = d.len();
    assert!(n > 100_000, "only {n} Open3D points");
    d.sort_by(f64::total_cmp);
    let within = d.iter().filter(|&&x| x <= 5.0).count() as f64 / n as f64;
    let median = d[n / 2];
    eprintln!(
        "{n} Open3D points, camreg {} points: {:.2} % within 5 mm, median {median:.3} mm",
        cloud.len(),
        100.0 * within
    );
    assert!(within >= 0.95, "{:.1} % within 5 mm", 100.0 * within);
    assert!(median <= 1.0, "median {median} mm");
}

/// A simulated RGB-D capture rewritten as TUM stores a sequence (timestamp-named frames,
/// `rgb.txt`, `depth.txt` at factor 5000 and 5 ms off the colour, `groundtruth.txt` of camera
/// poses in metres with quaternions, a ROS camera YAML): one `capture` command imports it and
/// the head registers to its CT as the original capture does.
#[test]
fn a_tum_sequence_imports_and_registers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sim = common::simulate(
        &d.join("sim"),
        &[
            "--rgbd", "--width", "320", "--height", "240", "--views", "10",
        ],
    );
    let c = camreg::capture::Capture::open(&sim).unwrap();
    let tum = d.join("tum");
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(tum.join(sub)).unwrap();
    }
    let (mut rgb_txt, mut depth_txt) = (
        String::from("# color images\n"),
        String::from("# depth maps\n"),
    );
    let mut gt = String::from("# timestamp tx ty tz qx qy qz qw\n");
    let x = c.flange_from_cam.unwrap();
    for (i, f) in c.manifest.frames.iter().enumerate() {
        let t = 1305031102.0 + i as f64 * 0.5;
        let name = format!("{t:.6}.png");
        std::fs::copy(
            sim.join(f.rgb.as_ref().unwrap()),
            tum.join("rgb").join(&name),
        )
        .unwrap();
        let raw = image::open(sim.join(f.depth.as_ref().unwrap()))
            .unwrap()
            .into_luma16();
        let unit = f.depth_unit_mm.unwrap();
        let z = image::ImageBuffer::from_fn(raw.width(), raw.height(), |u, v| {
            image::Luma([(raw.get_pixel(u, v).0[0] as f64 * unit / 0.2).round() as u16])
        });
        let dname = format!("{:.6}.png", t + 0.005);
        image::DynamicImage::ImageLuma16(z)
            .save(tum.join("depth").join(&dname))
            .unwrap();
        rgb_txt += &format!("{t:.6} rgb/{name}\n");
        depth_txt += &format!("{:.6} depth/{dname}\n", t + 0.005);
        let cam: Iso3 = c.base_from_flange[i].iso() * x.iso();
        let (p, q) = (cam.translation.vector / 1000.0, cam.rotation.quaternion());
        for dt in [-0.01, 0.01] {
            gt += &format!(
                "{:.4} {:.9} {:.9} {:.9} {:.12} {:.12} {:.12} {:.12}\n",
                t + dt,
                p.x,
                p.y,
                p.z,
                q.i,
                q.j,
                q.k,
                q.w
            );
        }
    }
    std::fs::write(tum.join("rgb.txt"), rgb_txt).unwrap();
    std::fs::write(tum.join("depth.txt"), depth_txt).unwrap();
    std::fs::write(tum.join("groundtruth.txt"), gt).unwrap();
    let k = c.manifest.intrinsics;
    std::fs::write(
        tum.join("camera_info.yaml"),
        format!(
            "image_width: {}\nimage_height: {}\ncamera_name: sim\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}, 0, {}, 0, {}, {}, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{}, {}, {}, {}, {}]\n",
            k.width, k.height, k.fx, k.cx, k.fy, k.cy,
            k.distortion[0], k.distortion[1], k.distortion[2], k.distortion[3], k.distortion[4]
        ),
    )
    .unwrap();
    let cap = d.join("cap");
    let o = camreg(&[
        "capture",
        "--backend",
        "files",
        "--images",
        s(&tum.join("rgb.txt")),
        "--depth",
        s(&tum.join("depth.txt")),
        "--camera",
        s(&tum.join("camera_info.yaml")),
        "--poses",
        s(&tum.join("groundtruth.txt")),
        "--out",
        s(&cap),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("10 RGB-D frames") && said.contains("TUM"),
        "{said}"
    );
    assert!(said.contains("0.2 mm per count"), "{said}");
    let out = d.join("r.json");
    let o = camreg(&[
        "register",
        "--capture",
        s(&cap),
        "--ct",
        s(&sim.join("ct_skin.ply")),
        "--out",
        s(&out),
        // an import states no uncertainties: the budget assumes defaults (a 5 mm bound at this
        // small image size), which is honest and not what this test is about
        "--max-tre-mm",
        "10",
    ]);
    let said = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert_eq!(o.status.code(), Some(0), "{said}");
    let r = read_json(&out);
    assert_eq!(r["verdict"], "ok", "{r}");
    let truth = read_json(&sim.join("truth.json"));
    let est = camreg::io::json::iso_from_value(&r["T_base_ct"], "result").unwrap();
    let tru = camreg::io::json::iso_from_value(&truth["T_base_ct"], "truth").unwrap();
    let targets = camreg::io::points::read_points(&sim.join("targets_ct.csv")).unwrap();
    let tre = targets
        .iter()
        .map(|t| (est * t.position - tru * t.position).norm())
        .fold(0.0, f64::max);
    assert!(tre < 1.0, "max TRE {tre} mm");
}

/// The bad inputs of the issue, each refused with the file named and nothing written.
#[test]
fn bad_rgbd_imports_name_the_file_and_write_nothing() {
    let Some(shared) = shared_data() else { return };
    let data = shared.join("open3d-rgbd");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let copy = |name: &str| {
        let root = d.join(name);
        for sub in ["color", "depth"] {
            std::fs::create_dir_all(root.join(sub)).unwrap();
            for e in std::fs::read_dir(data.join(sub)).unwrap() {
                let e = e.unwrap();
                std::fs::copy(e.path(), root.join(sub).join(e.file_name())).unwrap();
            }
        }
        root
    };
    let run = |root: &Path, poses: &Path, expect: &[&str]| {
        let out = d.join("out");
        let o = camreg(&[
            "capture",
            "--backend",
            "files",
            "--images",
            s(&root.join("color")),
            "--depth",
            s(&root.join("depth")),
            "--camera",
            s(&data.join("camera_primesense.json")),
            "--poses",
            s(poses),
            "--out",
            s(&out),
        ]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        for x in expect {
            assert!(e.contains(x), "`{x}` not in: {e}");
        }
        assert!(!out.exists(), "{e}: left {}", out.display());
    };
    let log = data.join("trajectory.log");
    // depth of another size
    let a = copy("a");
    let small = image::open(a.join("depth/00002.png"))
        .unwrap()
        .into_luma16();
    let small = image::imageops::crop_imm(&small, 0, 0, 320, 240).to_image();
    small.save(a.join("depth/00002.png")).unwrap();
    run(&a, &log, &["00002.png", "320×240", "640×480"]);
    // a missing depth frame
    let b = copy("b");
    std::fs::remove_file(b.join("depth/00003.png")).unwrap();
    run(&b, &log, &["00003.jpg", "no depth image"]);
    // 8-bit depth
    let c = copy("c");
    let eight = image::open(c.join("depth/00001.png")).unwrap().into_luma8();
    eight.save(c.join("depth/00001.png")).unwrap();
    run(&c, &log, &["00001.png", "not 16-bit"]);
    // a trajectory with fewer poses than frames
    let e = copy("e");
    let short = d.join("short.log");
    let text = std::fs::read_to_string(&log).unwrap();
    std::fs::write(&short, text.lines().take(20).collect::<Vec<_>>().join("\n")).unwrap();
    run(&e, &short, &["short.log", "4 poses for 5 frames"]);
}
