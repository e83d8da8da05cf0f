//! Hostile input (issue 16): absurd parameters fail with a clear error before any work, readers
//! refuse what their headers contradict and never read past what they declare, and a command
//! that fails writes nothing. Each case named in the issue is reproduced here.

use crate::common;
use common::{camreg, s, stderr};

use std::path::Path;

/// `args` must fail with exit code 2, an error naming `says`, and no file at `out`.
fn refused(args: &[&str], out: &Path, says: &str) {
    let o = camreg(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(says), "{args:?}: wanted `{says}` in: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "{args:?} left {}", out.display());
}

#[test]
fn absurd_counts_and_sizes_fail_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let case = d.join("case");
    let o = camreg(&["bench-case", "--out", s(&case), "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cloud = case.join("intraop.ply");
    let out = d.join("out.ply");
    for (args, says) in [
        (
            vec![
                "cloud",
                "plane",
                s(&cloud),
                "--iterations",
                "18446744073709551615",
            ],
            "iterations",
        ),
        (
            vec!["cloud", "plane", s(&cloud), "--iterations", "1000000000000"],
            "iterations",
        ),
        (vec!["cloud", "normals", s(&cloud), "--k", "10000000"], "k"),
        (
            vec![
                "cloud",
                "outliers",
                s(&cloud),
                "--radius-mm",
                "1",
                "--min-neighbors",
                "100000000",
            ],
            "min_neighbors",
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--out", s(&out), "-q"]);
        refused(&a, &out, says);
    }
    // a radius holding the whole cloud is as cheap as a small one, and keeps every point
    let o = camreg(&[
        "cloud",
        "outliers",
        s(&cloud),
        "--radius-mm",
        "1e9",
        "--min-neighbors",
        "5",
        "--out",
        s(&out),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let sim = d.join("sim");
    for (extra, says) in [
        (
            vec!["--width", "100000", "--height", "100000"],
            "100000×100000",
        ),
        (vec!["--views", "100000000"], "views"),
    ] {
        let mut a = vec!["simulate", "--out", s(&sim), "-q"];
        a.extend(extra);
        refused(&a, &sim.join("manifest.json"), says);
    }
    let c2 = d.join("c2");
    refused(
        &[
            "bench-case",
            "--head-points",
            "10000000000",
            "--out",
            s(&c2),
            "-q",
        ],
        &c2.join("intraop.ply"),
        "head_points",
    );
}

/// A small CT volume written by camreg, for header surgery.
fn nifti(dir: &Path) -> std::path::PathBuf {
    let mut data = vec![-1000.0f32; 16 * 16 * 16];
    for z in 4..12 {
        for y in 4..12 {
            for x in 4..12 {
                data[(z * 16 + y) * 16 + x] = 40.0;
            }
        }
    }
    let v = camreg::ct::Volume::from_affine(
        [16, 16, 16],
        &nalgebra::Matrix3::identity(),
        camreg::geometry::Point3::origin(),
        data,
        "test",
    )
    .unwrap();
    let p = dir.join("ct.nii");
    camreg::ct::nifti_write::write(&p, &v, false).unwrap();
    p
}

fn patch(src: &Path, dst: &Path, offset: usize, bytes: &[u8]) {
    let mut b = std::fs::read(src).unwrap();
    b[offset..offset + bytes.len()].copy_from_slice(bytes);
    std::fs::write(dst, b).unwrap();
}

#[test]
fn volume_readers_refuse_contradictions_and_mask_nan_voxels() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = nifti(d);
    let out = d.join("skin.ply");
    // vox_offset negative: the header's own bytes would be read as voxels
    let neg = d.join("neg.nii");
    patch(&good, &neg, 108, &(-200.0f32).to_le_bytes());
    refused(
        &["ct", "skin", s(&neg), "--out", s(&out)],
        &out,
        "vox_offset",
    );
    // a NaN intensity slope
    let nan = d.join("nanslope.nii");
    patch(&good, &nan, 112, &f32::NAN.to_le_bytes());
    refused(&["ct", "info", s(&nan)], &out, "scl_slope");
    // a NaN in the affine is named as such, not as a zero axis
    let aff = d.join("nanaffine.nii");
    patch(&good, &aff, 280, &f32::NAN.to_le_bytes());
    refused(&["ct", "info", s(&aff)], &out, "NaN");
    // NaN voxels (float data): counted, reported and masked; the range stays finite
    let mut v = camreg::ct::read_volume(&good).unwrap();
    v.data[0] = f32::NAN;
    v.data[1] = f32::INFINITY;
    assert_eq!(v.mask_non_finite("v").unwrap(), 2);
    assert!(v.data.iter().all(|x| x.is_finite()));
    // a MetaImage whose data file never ends is read only as far as its header says
    let mhd = d.join("endless.mhd");
    std::fs::write(
        &mhd,
        "NDims = 3\nDimSize = 4 4 4\nElementType = MET_SHORT\nElementDataFile = /dev/zero\n",
    )
    .unwrap();
    let v = camreg::ct::read_volume(&mhd).unwrap();
    assert_eq!(v.data.len(), 64);
    // a gzip NIfTI whose header declares more than a run may hold is refused before inflating
    let big = d.join("bomb.nii");
    patch(&good, &big, 42, &[0xff, 0x7f, 0xff, 0x7f, 0xff, 0x7f]);
    let gz = d.join("bomb.nii.gz");
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut e, &std::fs::read(&big).unwrap()).unwrap();
    std::fs::write(&gz, e.finish().unwrap()).unwrap();
    refused(&["ct", "info", s(&gz)], &out, "GiB");
}

#[test]
fn point_and_cloud_readers_refuse_contradictions() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out.ply");
    let pcd = d.join("c.pcd");
    std::fs::write(
        &pcd,
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n0 0 0\n1 0 0\n",
    )
    .unwrap();
    refused(&["cloud", "info", s(&pcd)], &out, "POINTS");
    // two coordinate_system lines that disagree
    let csv = d.join("t.csv");
    std::fs::write(
        &csv,
        "# coordinate_system: LPS\nname,x,y,z\nA,1,2,3\n# coordinate_system: RAS\nB,1,2,3\n",
    )
    .unwrap();
    let e = camreg::io::points::read_csv(&csv).unwrap_err().to_string();
    assert!(e.contains("contradicts") && e.contains("t.csv"), "{e}");
    // a crop holding nothing writes nothing
    let ply = d.join("p.ply");
    let cloud = camreg::cloud::PointCloud::from_points(
        (0..10)
            .map(|i| camreg::geometry::Point3::new(i as f64, 0.0, 0.0))
            .collect(),
    );
    camreg::io::write_cloud(&ply, &cloud, Default::default()).unwrap();
    refused(
        &[
            "cloud",
            "crop",
            s(&ply),
            "--sphere",
            "1000,0,0,1",
            "--out",
            s(&out),
        ],
        &out,
        "none of the 10 points",
    );
}

#[test]
fn absurd_calibrations_and_poses_are_named() {
    let mut k = camreg::sim::rgbd::default_intrinsics(640, 480);
    assert!(k.validate("camera").is_ok());
    k.distortion[0] = 1e300;
    let e = k.validate("camera.json").unwrap_err().to_string();
    assert!(e.contains("k1") && e.contains("camera.json"), "{e}");
    let mut k = camreg::sim::rgbd::default_intrinsics(640, 480);
    k.cx = 1e9;
    let e = k.validate("camera.json").unwrap_err().to_string();
    assert!(e.contains("cx"), "{e}");
    let rows = [
        [1.0, 0.0, 0.0, 1e300],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let e = camreg::geometry::pose::iso_from_matrix(
        &camreg::geometry::pose::matrix_from_rows(&rows),
        "frame 3 T_base_flange",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("frame 3") && e.contains("translation"), "{e}");
}

/// A registration whose report cannot be written leaves no result.json (nor mapped targets).
#[test]
fn a_failed_output_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sim = d.join("sim");
    let o = camreg(&[
        "simulate",
        "--rgbd",
        "--width",
        "320",
        "--height",
        "240",
        "--out",
        s(&sim),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let blocker = d.join("blocker");
    std::fs::write(&blocker, "a file where the report folder should go").unwrap();
    let out = d.join("res").join("result.json");
    let report = blocker.join("report");
    refused(
        &[
            "register",
            "--capture",
            s(&sim),
            "--ct",
            s(&sim.join("ct_skin.ply")),
            "--targets",
            s(&sim.join("targets_ct.csv")),
            "--report",
            s(&report),
            "--out",
            s(&out),
            "-q",
        ],
        &out,
        "blocker",
    );
    assert!(!out.with_file_name("targets_base.csv").exists());
    let left: Vec<_> = std::fs::read_dir(out.parent().unwrap())
        .map(|r| r.flatten().map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "{left:?}");
}

/// A cloud of nothing but the table says so, not "needs at least 1 points".
#[test]
fn a_table_only_cloud_is_named() {
    let plane = camreg::cloud::PointCloud::from_points(
        (0..200 * 200)
            .map(|i| {
                camreg::geometry::Point3::new((i % 200) as f64 * 2.0, (i / 200) as f64 * 2.0, 0.0)
            })
            .collect(),
    );
    let skin = camreg::sim::head::fsaverage_head().unwrap();
    let e = camreg::register::pipeline::register_head(
        &plane,
        &skin,
        &camreg::register::pipeline::PipelineParams::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("table plane"), "{e}");
}

#[test]
fn messages_name_the_file_and_what_is_wrong_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out.ply");
    // a cloud too small for its operation: the error names the file, not just "cloud"
    let two = d.join("two_points.ply");
    std::fs::write(
        &two,
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n",
    )
    .unwrap();
    refused(
        &[
            "cloud",
            "normals",
            s(&two),
            "--k",
            "10",
            "--out",
            s(&out),
            "-q",
        ],
        &out,
        "two_points.ply",
    );
    // a negative face index is named as such, not as a missing list
    let neg = d.join("negative_face.ply");
    std::fs::write(
        &neg,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n",
    )
    .unwrap();
    refused(
        &[
            "align",
            "--source",
            s(&two),
            "--target",
            s(&neg),
            "--out",
            s(&d.join("r.json")),
            "-q",
        ],
        &d.join("r.json"),
        "face 0: vertex_indices",
    );
    let e = stderr(&camreg(&[
        "align",
        "--source",
        s(&two),
        "--target",
        s(&neg),
        "--out",
        s(&d.join("r.json")),
        "-q",
    ]));
    assert!(
        e.contains("indices ≥ 0") && e.contains("negative_face.ply"),
        "{e}"
    );
    // a CT with no skin: the message names the volume
    let air = d.join("air.nii");
    let v = camreg::ct::Volume::from_affine(
        [8, 8, 8],
        &nalgebra::Matrix3::identity(),
        camreg::geometry::Point3::origin(),
        vec![-1000.0; 512],
        "air",
    )
    .unwrap();
    camreg::ct::nifti_write::write(&air, &v, false).unwrap();
    refused(
        &["ct", "skin", s(&air), "--out", s(&out), "-q"],
        &out,
        "air.nii",
    );
}
