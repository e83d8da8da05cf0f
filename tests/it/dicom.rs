//! The DICOM series reader against series written by an independent writer (pydicom, from PyPI,
//! installed by `.ci/run`; see `tools/write_dicom_series.py`): geometry, values, slice order
//! from positions, and the refusals.

use crate::common;

use camreg::ct::{dicom::read_series, read_volume};
use nalgebra::Vector3;

fn series() -> Option<(tempfile::TempDir, serde_json::Value)> {
    let py = common::python_with("pydicom, numpy")?;
    let dir = tempfile::tempdir().unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/write_dicom_series.py");
    let out = std::process::Command::new(py)
        .args([script, common::s(dir.path())])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let expect = common::read_json(&dir.path().join("expect.json"));
    Some((dir, expect))
}

#[test]
fn series_read_as_pydicom_wrote_them() {
    let Some((dir, expect)) = series() else {
        return;
    };
    for name in ["a", "b"] {
        let e = &expect[name];
        // the folder, and one file of it (its siblings are found)
        let v = read_volume(&dir.path().join(name)).unwrap();
        let file = std::fs::read_dir(dir.path().join(name))
            .unwrap()
            .map(|f| f.unwrap().path())
            .find(|p| p.extension().is_some_and(|x| x == "dcm"))
            .unwrap();
        assert_eq!(read_volume(&file).unwrap(), v);
        let dims: Vec<usize> = serde_json::from_value(e["dims"].clone()).unwrap();
        assert_eq!(v.dims.to_vec(), dims);
        let a: [[f64; 4]; 4] = serde_json::from_value(e["affine"].clone()).unwrap();
        for (k, ijk) in [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [7.0, 5.0, 3.0],
        ]
        .iter()
        .enumerate()
        {
            let want = Vector3::new(
                a[0][0] * ijk[0] + a[0][1] * ijk[1] + a[0][2] * ijk[2] + a[0][3],
                a[1][0] * ijk[0] + a[1][1] * ijk[1] + a[1][2] * ijk[2] + a[1][3],
                a[2][0] * ijk[0] + a[2][1] * ijk[1] + a[2][2] * ijk[2] + a[2][3],
            );
            let got = v.index_to_lps(&Vector3::new(ijk[0], ijk[1], ijk[2]));
            assert!(
                (got.coords - want).norm() < 1e-4,
                "{name} {k}: {got} vs {want}"
            );
        }
        for s in e["samples"].as_array().unwrap() {
            let (i, j, k, hu) = (
                s[0].as_u64().unwrap() as usize,
                s[1].as_u64().unwrap() as usize,
                s[2].as_u64().unwrap() as usize,
                s[3].as_f64().unwrap(),
            );
            assert_eq!(v.at(i, j, k) as f64, hu, "{name} ({i},{j},{k})");
        }
        // the ball lies where pydicom put it (LPS): tissue at its centre, air 12 mm off it
        let c: Vec<f64> = serde_json::from_value(expect["centre_lps"].clone()).unwrap();
        let c = camreg::geometry::Point3::new(c[0], c[1], c[2]);
        assert!(v.sample_lps(&c).unwrap() > 0.0, "{name}");
        for d in [
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
        ] {
            if let Some(hu) = v.sample_lps(&(c + d * 12.0)) {
                assert!(hu < -500.0, "{name}: {hu} at {d}");
            }
        }
    }
}

#[test]
fn mixed_or_gappy_series_are_refused_by_name() {
    let Some((dir, _)) = series() else { return };
    let e = read_series(&dir.path().join("mixed"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("2 series in one folder"), "{e}");
    let e = read_series(&dir.path().join("gap"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("slice gap") && e.contains(".dcm"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    let e = read_series(empty.path()).unwrap_err().to_string();
    assert!(e.contains("no DICOM files"), "{e}");
}

#[test]
fn camreg_ct_reads_a_dicom_folder() {
    let Some((dir, _)) = series() else { return };
    let out = common::camreg(&["ct", "info", common::s(&dir.path().join("a"))]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("40") && text.contains("24"), "{text}");
}
