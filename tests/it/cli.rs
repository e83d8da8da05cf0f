//! The `camreg` binary: the result file's keys, exit codes, and bad input (each gives an error
//! naming the file or value at fault, no panic, and no output file).

use crate::common;

use common::{camreg, expect_error, read_json, s, stderr};
use std::path::Path;

use camreg::geometry::Point3;
use camreg::io::{write_cloud, WriteOptions};

#[test]
fn align_writes_the_documented_result_and_refuses_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let c = common::bench_case(dir.path());
    // --init takes "T_target_source" or "matrix": give it the case's start as "matrix"
    let t = read_json(&c.join("transform.json"));
    let init = common::bench_init(dir.path(), &c);
    let out = dir.path().join("result.json");
    let (src, tgt) = (c.join("intraop.ply"), c.join("ct_skin_mesh.ply"));
    let args = [
        "align",
        "--source",
        s(&src),
        "--target",
        s(&tgt),
        "--init",
        s(&init),
        "--out",
        s(&out),
        "-q",
    ];
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = read_json(&out);
    for key in [
        "T_target_source",
        "fitness",
        "inlier_rmse_mm",
        "iterations",
        "converged",
        "verdict",
        "source",
        "target",
    ] {
        assert!(r.get(key).is_some(), "result lacks {key}");
    }
    assert_eq!(r["verdict"], "ok");
    assert_eq!(r["target"]["kind"], "mesh");
    let est = camreg::io::json::iso_from_value(&r["T_target_source"], "result").unwrap();
    let truth = camreg::io::json::iso_from_value(&t["T_ct_from_intraop"], "truth").unwrap();
    let e = camreg::metrics::pose_error(&est, &truth);
    assert!(e.rotation_deg < 0.1 && e.translation_mm < 0.1, "{e:?}");
    // the same key works as --init, and an existing output is not replaced without --force
    let before = std::fs::read(&out).unwrap();
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("exists"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&out).unwrap(), before);
    let out2 = dir.path().join("again.json");
    let o = camreg(&[
        "align",
        "--source",
        s(&src),
        "--target",
        s(&tgt),
        "--init",
        s(&out),
        "--out",
        s(&out2),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[test]
fn metres_are_declared_and_converted() {
    let dir = tempfile::tempdir().unwrap();
    let c = common::bench_case(dir.path());
    let conv = dir.path().join("in_m.ply");
    // write the source in metres, then align it declaring --source-unit m
    let cloud = camreg::io::read_cloud(&c.join("intraop.ply"), camreg::io::Unit::Mm).unwrap();
    let mut m = cloud.clone();
    m.scale(0.001);
    write_cloud(&conv, &m, WriteOptions::default()).unwrap();
    let t = read_json(&c.join("transform.json"));
    let init = dir.path().join("init.json");
    std::fs::write(
        &init,
        serde_json::json!({ "T_target_source": t["T_init"] }).to_string(),
    )
    .unwrap();
    let out = dir.path().join("r.json");
    let tgt = c.join("ct_skin.ply");
    let o = camreg(&[
        "align",
        "--source",
        s(&conv),
        "--source-unit",
        "m",
        "--target",
        s(&tgt),
        "--init",
        s(&init),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("taken as m"),
        "the CLI must say which unit it assumed: {}",
        stderr(&o)
    );
    assert_eq!(read_json(&out)["source"]["unit"], "m");
}

/// `camreg align --source S --target T EXTRA… --out OUT` must fail with `must_contain`.
fn expect_align_error(
    source: &Path,
    target: &Path,
    extra: &[&str],
    out: &Path,
    must_contain: &str,
) {
    let mut args = vec!["align", "--source", s(source), "--target", s(target)];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", s(out)]);
    expect_error(&args, out, must_contain);
}

#[test]
fn bad_input_is_a_clear_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let c = common::bench_case(d);
    let target = c.join("ct_skin_mesh.ply");
    let source = c.join("intraop.ply");
    let out = d.join("never.json");

    // empty cloud
    let empty = d.join("empty.ply");
    std::fs::write(&empty, b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap();
    expect_align_error(&empty, &target, &[], &out, "empty.ply");

    // NaN coordinates
    let nan = d.join("nan.ply");
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
    [f32::NAN, 0.0, 0.0]
        .iter()
        .for_each(|v| b.extend(v.to_le_bytes()));
    std::fs::write(&nan, &b).unwrap();
    expect_align_error(&nan, &target, &[], &out, "nan.ply");

    // mesh without faces (an STL with zero triangles)
    let stl = d.join("nofaces.stl");
    let mut b = vec![0u8; 80];
    b.extend(0u32.to_le_bytes());
    std::fs::write(&stl, &b).unwrap();
    expect_align_error(&source, &stl, &[], &out, "nofaces.stl");

    // PLY with a truncated body, and with a wrong header
    let bytes = std::fs::read(&source).unwrap();
    let trunc = d.join("trunc.ply");
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    expect_align_error(&trunc, &target, &[], &out, "trunc.ply");
    let hdr = d.join("header.ply");
    std::fs::write(
        &hdr,
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty flaot x\nend_header\n1\n",
    )
    .unwrap();
    expect_align_error(&hdr, &target, &[], &out, "header.ply");

    // source and target with no overlap (a cloud a metre away, identity start)
    let far = d.join("far.ply");
    write_cloud(
        &far,
        &camreg::cloud::PointCloud::from_points(
            vec![Point3::new(5000.0, 0.0, 0.0); 10]
                .iter()
                .enumerate()
                .map(|(i, p)| p + nalgebra::Vector3::new(i as f64, (i * i) as f64, 0.0))
                .collect(),
        ),
        WriteOptions::default(),
    )
    .unwrap();
    expect_align_error(&far, &target, &[], &out, "do not overlap");

    // a singular init matrix, and one that is not a rotation
    let sing = d.join("singular.json");
    std::fs::write(
        &sing,
        r#"{"T_target_source": [[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,1]]}"#,
    )
    .unwrap();
    expect_align_error(&source, &target, &["--init", s(&sing)], &out, "singular");
    let scaled = d.join("scaled.json");
    std::fs::write(
        &scaled,
        r#"{"T_target_source": [[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]}"#,
    )
    .unwrap();
    expect_align_error(
        &source,
        &target,
        &["--init", s(&scaled)],
        &out,
        "scaled.json",
    );

    // a parameter out of range
    expect_align_error(
        &source,
        &target,
        &["--max-correspondence-mm=-1"],
        &out,
        "max_correspondence_mm",
    );
}

#[test]
fn cloud_ops_run_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let c = common::bench_case(d);
    let src = c.join("intraop.ply");
    let ok = |args: &[&str]| {
        let o = camreg(args);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let info = ok(&["cloud", "info", s(&src), "-q"]);
    let v: serde_json::Value = serde_json::from_str(&info).unwrap();
    assert!(v["points"].as_u64().unwrap() > 8000 && v["has_labels"] == true);
    ok(&[
        "cloud",
        "downsample",
        s(&src),
        "--leaf-mm",
        "2",
        "--out",
        s(&d.join("ds.ply")),
        "-q",
    ]);
    ok(&[
        "cloud",
        "outliers",
        s(&src),
        "--k",
        "16",
        "--std-ratio",
        "2",
        "--out",
        s(&d.join("so.ply")),
        "-q",
    ]);
    ok(&[
        "cloud",
        "outliers",
        s(&src),
        "--radius-mm",
        "3",
        "--min-neighbors",
        "3",
        "--out",
        s(&d.join("ro.ply")),
        "-q",
    ]);
    let p = ok(&[
        "cloud",
        "plane",
        s(&src),
        "--threshold-mm",
        "1.5",
        "--seed",
        "2",
        "--out",
        s(&d.join("nt.ply")),
        "--inliers-out",
        s(&d.join("table.ply")),
        "-q",
    ]);
    assert!(p.contains("plane: normal"), "{p}");
    ok(&[
        "cloud",
        "normals",
        s(&d.join("ds.ply")),
        "--k",
        "12",
        "--outward",
        "--out",
        s(&d.join("n.ply")),
        "-q",
    ]);
    ok(&[
        "cloud",
        "sphere",
        s(&d.join("nt.ply")),
        "--threshold-mm",
        "3",
        "--seed",
        "1",
        "--out",
        s(&d.join("head.ply")),
        "-q",
    ]);
    ok(&[
        "cloud",
        "cluster",
        s(&d.join("head.ply")),
        "--tolerance-mm",
        "4",
        "--out",
        s(&d.join("cl.ply")),
        "-q",
    ]);
    ok(&[
        "cloud",
        "crop",
        s(&src),
        "--sphere",
        "450,-120,300,200",
        "--out",
        s(&d.join("crop.pcd")),
        "-q",
    ]);
    ok(&[
        "cloud",
        "convert",
        s(&d.join("crop.pcd")),
        "--out",
        s(&d.join("crop.ply")),
        "-q",
    ]);
    let table = camreg::io::read_cloud(&d.join("table.ply"), camreg::io::Unit::Mm).unwrap();
    let labels = table.labels.unwrap();
    let on_table = labels.iter().filter(|&&l| l == 1).count() as f64 / labels.len() as f64;
    assert!(on_table > 0.95, "plane inliers are {on_table} table points");
    // the same seed gives the same bytes
    ok(&[
        "cloud",
        "plane",
        s(&src),
        "--threshold-mm",
        "1.5",
        "--seed",
        "2",
        "--out",
        s(&d.join("nt2.ply")),
        "-q",
    ]);
    assert_eq!(
        std::fs::read(d.join("nt.ply")).unwrap(),
        std::fs::read(d.join("nt2.ply")).unwrap()
    );
}

#[test]
fn demo_scores_against_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = camreg(&["demo", "--out", s(&out), "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let result = read_json(&out.join("result.json"));
    let truth = read_json(&out.join("truth.json"));
    // how far the fine stage moved the coarse pose, well inside its basin on the demo
    let margin = &result["coarse_margin"];
    let fraction = margin["fraction"].as_f64().expect("coarse_margin.fraction");
    assert!(fraction > 0.0 && fraction < 0.5, "{margin}");
    assert!(margin["basin_mm"].as_f64().unwrap() > 0.0, "{margin}");
    // re-score the written result from the truth file alone
    let est = camreg::io::json::iso_from_value(&result["T_base_ct"], "result").unwrap();
    let tru = camreg::io::json::iso_from_value(&truth["T_base_ct"], "truth").unwrap();
    let targets: Vec<Point3> = truth["targets_base"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            Point3::new(
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
            )
        })
        .collect();
    let targets_ct: Vec<Point3> = targets.iter().map(|p| tru.inverse() * p).collect();
    let t = camreg::metrics::tre(&targets_ct, &targets, &est).unwrap();
    assert!(t.rms_mm < 1.5, "TRE {}", t.rms_mm);
    assert_eq!(result["verdict"], "ok");
    // the demo scores from targets_ct.csv (0.1 µm rounding), this from the truth transform
    assert!(
        (result["score_against_truth"]["tre_rms_mm"]
            .as_f64()
            .unwrap()
            - t.rms_mm)
            .abs()
            < 1e-3
    );
    // the report: the pictures are PNGs camreg rendered, the plots inline SVG, and the page
    // loads in a browser with the registered surface drawn
    let page = out.join("report/index.html");
    let html = std::fs::read_to_string(&page).unwrap();
    let pngs = common::embedded_pngs(&html);
    // three views of the surface, the mark on its template, two of the cameras
    assert_eq!(pngs.len(), 6);
    assert!(pngs.iter().all(|p| (p.width(), p.height()) == (420, 420)));
    assert!(html.matches("<svg").count() >= 2, "histogram and TRE plot");
    assert!(html.contains("TRE against the truth"));
    if let Some(shot) = common::screenshot(&page, 4000) {
        // the distance colours (white to red or blue) and the grey skin are on screen
        let coloured = shot
            .pixels()
            .filter(|p| {
                let [r, g, b] = p.0;
                (r as i32 - b as i32).abs() > 60 && g < 235
            })
            .count();
        let grey = shot
            .pixels()
            .filter(|p| {
                let [r, g, b] = p.0;
                r == g && g == b && (60..220).contains(&r)
            })
            .count();
        assert!(
            coloured > 2000 && grey > 20_000,
            "{coloured} coloured, {grey} grey pixels"
        );
    }
    // the report's 3D view, and `camreg view` of the demo folder (the result, its cloud and CT)
    common::assert_view_draws(
        &page,
        &["CT skin", "registered cloud", "targets", "cameras", "mark"],
        true,
    );
    let o = camreg(&["view", s(&out), "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let viewed = std::path::PathBuf::from(String::from_utf8_lossy(&o.stdout).trim());
    assert_eq!(viewed, out.join("demo.view.html"));
    common::assert_view_draws(&viewed, &["ct.nii.gz skin", "head.ply", "cameras"], true);
}

#[test]
fn simulate_then_reconstruct_rgbd() {
    let dir = tempfile::tempdir().unwrap();
    let cap = common::simulate(
        &dir.path().join("cap"),
        &[
            "--rgbd", "--views", "4", "--width", "160", "--height", "120",
        ],
    );
    let truth = read_json(&cap.join("truth.json"));
    for key in ["T_base_ct", "T_flange_cam", "targets_base"] {
        assert!(truth.get(key).is_some(), "truth lacks {key}");
    }
    assert_eq!(truth["targets_base"].as_array().unwrap().len(), 13);
    let out = dir.path().join("head.ply");
    let o = camreg(&["reconstruct", s(&cap), "--out", s(&out), "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let c = camreg::io::read_cloud(&out, camreg::io::Unit::Mm).unwrap();
    assert!(c.len() > 1000 && c.normals.is_some() && c.colors.is_some());
    // the same seed renders the same images
    let cap2 = dir.path().join("cap2");
    let o = camreg(&[
        "simulate",
        "--rgbd",
        "--views",
        "4",
        "--width",
        "160",
        "--height",
        "120",
        "--out",
        s(&cap2),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(
        std::fs::read(cap.join("depth/002.png")).unwrap(),
        std::fs::read(cap2.join("depth/002.png")).unwrap()
    );
    // an RGB-only capture is refused with a reason, nothing written
    let rgb = dir.path().join("rgb");
    assert_eq!(
        camreg(&[
            "simulate",
            "--views",
            "2",
            "--width",
            "64",
            "--height",
            "48",
            "--out",
            s(&rgb),
            "-q"
        ])
        .status
        .code(),
        Some(0)
    );
    let out2 = dir.path().join("never.ply");
    let o = camreg(&["reconstruct", s(&rgb), "--out", s(&out2)]);
    assert_eq!(o.status.code(), Some(2));
    // an RGB capture goes to multi-view stereo, which needs three views
    assert!(
        stderr(&o).contains("2 views, fewer than the 3"),
        "{}",
        stderr(&o)
    );
    assert!(!out2.exists());
    // the head's masks from the simulator reach the stereo, which says it used them
    let masked = common::simulate(
        &dir.path().join("masked"),
        &[
            "--masks", "--views", "6", "--width", "240", "--height", "180",
        ],
    );
    assert!(masked.join("masks/005.png").is_file());
    let (out3, stats) = (dir.path().join("m.ply"), dir.path().join("m.json"));
    let o = camreg(&[
        "reconstruct",
        s(&masked),
        "--level",
        "0",
        "--out",
        s(&out3),
        "--stats",
        s(&stats),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("stereo of 6 views (6 with masks)"), "{said}");
    assert_eq!(read_json(&stats)["stats"]["masked_views"], 6);
    assert!(
        camreg::io::read_cloud(&out3, camreg::io::Unit::Mm)
            .unwrap()
            .len()
            > 1000
    );
    // the stereo's parameters are checked before the capture is read
    for (flag, value, says) in [
        ("--mls-neighbours", "5", "MLS neighbours"),
        ("--two-view-baseline", "95", "two-view baseline"),
        (
            "--two-view-baseline",
            "wide",
            "expected auto, off or a baseline",
        ),
    ] {
        expect_error(
            &["reconstruct", s(&rgb), "--out", s(&out2), flag, value],
            &out2,
            says,
        );
    }
}

#[test]
fn register_without_a_head_is_not_a_confident_answer() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // a table and a few scattered points, no head
    let mut pts = Vec::new();
    for i in 0..200 {
        for j in 0..200 {
            pts.push(Point3::new(
                i as f64 * 2.0,
                j as f64 * 2.0,
                ((i * 7 + j * 13) % 5) as f64 * 0.05,
            ));
        }
    }
    for k in 0..300 {
        pts.push(Point3::new(
            (k * 37 % 400) as f64,
            (k * 91 % 400) as f64,
            5.0 + (k * 53 % 100) as f64,
        ));
    }
    let cloud = d.join("table.ply");
    write_cloud(
        &cloud,
        &camreg::cloud::PointCloud::from_points(pts),
        WriteOptions::default(),
    )
    .unwrap();
    let skin = d.join("skin.ply");
    camreg::io::write_mesh(
        &skin,
        &camreg::sim::fsaverage_head().unwrap(),
        WriteOptions::default(),
    )
    .unwrap();
    let out = d.join("r.json");
    let o = camreg(&[
        "register",
        "--cloud",
        s(&cloud),
        "--ct",
        s(&skin),
        "--out",
        s(&out),
        "-q",
    ]);
    // either an error naming the problem, or a result whose verdict is not ok: never exit 0
    assert_ne!(o.status.code(), Some(0), "{}", stderr(&o));
    if out.exists() {
        assert_ne!(read_json(&out)["verdict"], "ok");
    }
}

#[test]
fn capture_imports_the_kuka_set_and_presets_are_planned() {
    let Some(data) = std::env::var_os("CAMREG_SHARED_DATA")
        .map(std::path::PathBuf::from)
        .or_else(|| Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data")))
        .filter(|p| p.is_dir())
    else {
        assert!(
            std::env::var_os("CI").is_none(),
            "shared data missing under CI"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let kuka = data.join("handeye-kuka2-real");
    // the OpenCV cross-check intrinsics from SOURCES.md §2c
    let cam = d.join("camera.json");
    std::fs::write(&cam, r#"{"width":1920,"height":1200,"fx":1056.4,"fy":1056.5,"cx":958.7,"cy":586.9,"distortion":[-0.131,0.099,0.0001,0.0003,-0.049]}"#).unwrap();
    let out = d.join("cap");
    let imgs = kuka.join("images");
    let poses = kuka.join("RobotPosesVec.txt");
    // the kuka images and poses imported into `out`, with `extra` flags
    let import = |out: &Path, extra: &[&str]| {
        let args = [
            "capture",
            "--backend",
            "files",
            "--images",
            s(&imgs),
            "--poses",
            s(&poses),
            "--pose-unit",
            "m",
            "--camera",
            s(&cam),
            "--out",
            s(out),
            "-q",
        ];
        camreg(&[&args[..], extra].concat())
    };
    let o = import(&out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cap = camreg::capture::Capture::open(&out).unwrap();
    assert_eq!(cap.manifest.frames.len(), 28);
    // metres became mm: the first pose's translation is (−567.4, 1129.8, 606.3) mm
    let t = cap.base_from_flange[0].iso().translation.vector;
    assert!(
        (t - nalgebra::Vector3::new(-567.412354, 1129.812866, 606.329834)).norm() < 1e-3,
        "{t}"
    );
    // segmentation masks come along, one per image by its name; a missing one is named and
    // nothing is written
    let masks = d.join("masks");
    std::fs::create_dir_all(&masks).unwrap();
    let mask = image::GrayImage::from_pixel(1920, 1200, image::Luma([255]));
    for k in 1..=28 {
        mask.save(masks.join(format!("im_{k:02}.png"))).unwrap();
    }
    let import_masked = |out: &Path| import(out, &["--mask-dir", s(&masks)]);
    let masked = d.join("masked");
    let o = import_masked(&masked);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let m = camreg::capture::Capture::open(&masked).unwrap().manifest;
    assert_eq!(m.frames[4].mask.as_deref(), Some("masks/im_05.png"));
    assert!(masked.join("masks/im_28.png").is_file());
    std::fs::remove_file(masks.join("im_07.png")).unwrap();
    let o = import_masked(&d.join("masked2"));
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("im_07.png") && stderr(&o).contains("has no mask"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("masked2").exists());
    // a pose file with a line short of 16 numbers names the line
    let bad = d.join("bad.txt");
    std::fs::write(&bad, "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n1 2 3\n").unwrap();
    let o = camreg(&[
        "capture",
        "--backend",
        "files",
        "--images",
        s(&imgs),
        "--poses",
        s(&bad),
        "--camera",
        s(&cam),
        "--out",
        s(&d.join("cap2")),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("line 2"), "{}", stderr(&o));

    // presets: camera poses look at the head centre from the requested distance
    let he = d.join("he.json");
    std::fs::write(
        &he,
        r#"{"T_flange_cam": [[0,-1,0,10],[1,0,0,-50],[0,0,1,90],[0,0,0,1]]}"#,
    )
    .unwrap();
    let pre = d.join("presets.json");
    let o = camreg(&[
        "presets",
        "--head-centre",
        "600,0,100",
        "--hand-eye",
        s(&he),
        "--out",
        s(&pre),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let p = read_json(&pre);
    let list = p["presets"].as_array().unwrap();
    assert!(!list.is_empty());
    for q in list {
        let c = camreg::io::json::iso_from_value(&q["T_base_cam"], "cam").unwrap();
        let f = camreg::io::json::iso_from_value(&q["T_base_flange"], "flange").unwrap();
        let x = camreg::io::json::iso_from_value(&p["T_flange_cam"], "x").unwrap();
        assert!(camreg::metrics::pose_error(&(f * x), &c).translation_mm < 1e-6);
        let eye = c.translation.vector;
        let axis = c.rotation * nalgebra::Vector3::z();
        let to_head = nalgebra::Vector3::new(600.0, 0.0, 100.0) - eye;
        assert!(
            (to_head.norm() - 350.0).abs() < 1e-6 && axis.dot(&to_head.normalize()) > 1.0 - 1e-9
        );
    }
    // an unreachable head is refused
    let o = camreg(&[
        "presets",
        "--head-centre",
        "5000,0,100",
        "--hand-eye",
        s(&he),
        "--out",
        s(&d.join("p2.json")),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn simulate_places_the_patient_and_voxelises_the_ct_as_asked() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("prone");
    let o = camreg(&[
        "simulate",
        "--views",
        "2",
        "--width",
        "64",
        "--height",
        "48",
        "--position",
        "prone",
        "--roll-deg",
        "-20",
        "--ct-spacing",
        "2,2,2.5",
        "--out",
        s(&cap),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let truth = read_json(&cap.join("truth.json"));
    assert_eq!(truth["scene"]["placement"]["position"], "prone");
    assert_eq!(truth["scene"]["placement"]["roll_deg"], -20.0);
    assert_eq!(truth["ct_spacing_mm"], serde_json::json!([2.0, 2.0, 2.5]));
    let v = camreg::ct::read_volume(&cap.join("ct.nii.gz")).unwrap();
    assert_eq!(
        v.spacing_mm.map(|x| (x * 1000.0).round() / 1000.0),
        [2.0, 2.0, 2.5]
    );
    // the CT's axes are oblique, as a scanner's are, but still read as R, A, S
    assert!(
        (v.direction - nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(-1.0, -1.0, 1.0)))
            .abs()
            .max()
            > 0.01
    );
    assert_eq!(v.axis_codes(), ["R", "A", "S"]);
    // the posterior of a prone head faces up: the truth maps CT +y (posterior) to base +z
    let rows: [[f64; 4]; 4] = serde_json::from_value(truth["T_base_ct"].clone()).unwrap();
    assert!(rows[2][1] > 0.9, "{rows:?}");
    let bad = dir.path().join("bad");
    let o = camreg(&[
        "simulate",
        "--views",
        "2",
        "--ct-spacing",
        "0,1,1",
        "--out",
        s(&bad),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("spacing"), "{}", stderr(&o));
    assert!(!bad.join("manifest.json").exists());
}

#[test]
fn capture_sim_plans_presets_and_plays_a_presets_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sim = [
        "--rgbd", "--views", "9", "--width", "96", "--height", "72", "-q",
    ];
    // planned by the backend itself, with the hand-eye the robot side believes
    let a = d.join("planned");
    let mut args = vec!["capture", "--backend", "sim", "--out", s(&a)];
    args.extend(sim);
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let plan = camreg::capture::plan::read(&a.join("presets.json")).unwrap();
    let cap = camreg::capture::Capture::open(&a).unwrap();
    assert_eq!(cap.manifest.frames.len(), plan.base_from_flange.len());
    assert!(cap.manifest.is_rgbd());
    // the reported flange poses are the commanded ones up to the simulated robot noise
    // (0.1 mm, 0.02° sd per axis)
    for (got, want) in cap.base_from_flange.iter().zip(&plan.base_from_flange) {
        let dt = (got.iso().translation.vector - want.iso().translation.vector).norm();
        let dr = got
            .iso()
            .rotation
            .angle_to(&want.iso().rotation)
            .to_degrees();
        assert!(dt < 1.0 && dr < 0.2, "{dt} mm, {dr}°");
    }
    // the camera rode on the simulator's true hand-eye, not the believed one
    let truth = read_json(&a.join("truth.json"));
    let x = camreg::io::json::iso_from_value(&truth["T_flange_cam"], "x").unwrap();
    let cams = truth["T_base_cam"].as_array().unwrap();
    for (c, f) in cams.iter().zip(&plan.base_from_flange) {
        let c = camreg::io::json::iso_from_value(c, "cam").unwrap();
        assert!(camreg::metrics::pose_error(&(f.iso() * x), &c).translation_mm < 1e-6);
    }
    // the same presets played from the file into a second capture: the same camera poses
    let b = d.join("played");
    let presets = a.join("presets.json");
    let mut args = vec![
        "capture",
        "--backend",
        "sim",
        "--presets",
        s(&presets),
        "--out",
        s(&b),
    ];
    args.extend(sim);
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!b.join("presets.json").exists());
    let played = read_json(&b.join("truth.json"));
    let played = played["T_base_cam"].as_array().unwrap();
    assert_eq!(played.len(), cams.len());
    for (p, c) in played.iter().zip(cams) {
        let p = camreg::io::json::iso_from_value(p, "played").unwrap();
        let c = camreg::io::json::iso_from_value(c, "planned").unwrap();
        assert!(camreg::metrics::pose_error(&p, &c).translation_mm < 1e-6);
    }
    // a second run into the same folder is refused without --force, a broken presets file
    // is named
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let bad = d.join("bad.json");
    std::fs::write(
        &bad,
        r#"{"format": "camreg-presets", "version": 1, "presets": []}"#,
    )
    .unwrap();
    let o = camreg(&[
        "capture",
        "--backend",
        "sim",
        "--presets",
        s(&bad),
        "--out",
        s(&d.join("c")),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.json"), "{}", stderr(&o));
    assert!(!d.join("c").exists());
}

/// A fake robot on loopback speaking OpenIGTLink: each goal it receives it approaches in six
/// streamed steps, then holds there for three samples; "DONE" ends it.
fn fake_robot() -> (u16, std::thread::JoinHandle<usize>) {
    use camreg::igtl::net::{read_message, send};
    use camreg::igtl::{Body, Message, Timestamp};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let handle = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        let mut clock_ms: u64 = 1_000_000;
        let mut current: Option<camreg::geometry::Iso3> = None;
        let mut goals = 0;
        while let Ok(Some(m)) = read_message(&mut s, 1 << 20) {
            if m.body.kind() == "STRING" {
                break;
            }
            let goal = camreg::io::json::iso_from_value(
                &serde_json::json!(m.body.matrix().unwrap()),
                "goal",
            )
            .unwrap();
            goals += 1;
            let from =
                current.unwrap_or(goal * camreg::geometry::Iso3::translation(80.0, 0.0, 0.0));
            for k in 1..=9 {
                let f = (k as f64 / 6.0).min(1.0);
                let pose = from.lerp_slerp(&goal, f);
                clock_ms += 10;
                let mut out = Message::new(
                    "T_base_flange",
                    Body::transform(&camreg::io::json::iso_rows(&pose)),
                );
                out.timestamp = Timestamp {
                    seconds: (clock_ms / 1000) as u32,
                    fraction: (((clock_ms % 1000) << 32) / 1000) as u32,
                };
                send(&mut s, &out).unwrap();
            }
            current = Some(goal);
        }
        goals
    });
    (port, handle)
}

#[test]
fn capture_driven_by_a_robot_over_openigtlink_matches_the_simulator_alone() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sim = [
        "--rgbd", "--views", "6", "--width", "96", "--height", "72", "-q",
    ];
    let planned = d.join("planned");
    let mut args = vec!["capture", "--backend", "sim", "--out", s(&planned)];
    args.extend(sim);
    assert_eq!(camreg(&args).status.code(), Some(0));
    let presets = planned.join("presets.json");
    // the simulator alone, playing the presets exactly
    let alone = d.join("alone");
    let mut args = vec![
        "capture",
        "--backend",
        "sim",
        "--presets",
        s(&presets),
        "--robot-noise-mm",
        "0",
        "--robot-noise-deg",
        "0",
        "--out",
        s(&alone),
    ];
    args.extend(sim);
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // the same presets, driven through the fake robot
    let (port, robot) = fake_robot();
    let addr = format!("127.0.0.1:{port}");
    let driven = d.join("driven");
    let mut args = vec![
        "capture",
        "--backend",
        "sim",
        "--presets",
        s(&presets),
        "--robot",
        &addr,
        "--out",
        s(&driven),
    ];
    args.extend(sim);
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let a = camreg::capture::Capture::open(&alone).unwrap();
    let b = camreg::capture::Capture::open(&driven).unwrap();
    assert_eq!(robot.join().unwrap(), a.manifest.frames.len());
    assert_eq!(a.manifest.frames.len(), b.manifest.frames.len());
    for (fa, fb) in a.base_from_flange.iter().zip(&b.base_from_flange) {
        // OpenIGTLink carries float32: a few 1e-5 mm at a metre
        let e = camreg::metrics::pose_error(fa.iso(), fb.iso());
        assert!(e.translation_mm < 1e-3 && e.rotation_deg < 1e-4, "{e:?}");
    }
    // the robot's clock stamps the frames, 10 ms a sample
    let t: Vec<u64> = b.manifest.frames.iter().map(|f| f.t_ns).collect();
    assert!(t.windows(2).all(|w| w[1] > w[0]) && t[0] > 1_000_000_000_000);
    // the pictures are the same, up to a pixel at a silhouette here and there
    for (fa, fb) in a.manifest.frames.iter().zip(&b.manifest.frames) {
        for (x, y) in [(&fa.rgb, &fb.rgb), (&fa.depth, &fb.depth)] {
            let ia = image::open(alone.join(x.as_ref().unwrap()))
                .unwrap()
                .to_rgb16();
            let ib = image::open(driven.join(y.as_ref().unwrap()))
                .unwrap()
                .to_rgb16();
            let same = ia.pixels().zip(ib.pixels()).filter(|(p, q)| p == q).count();
            assert!(
                same as f64 >= 0.995 * ia.len() as f64 / 3.0,
                "{same} of {}",
                ia.len() / 3
            );
        }
    }
}
