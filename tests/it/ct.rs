//! Volume readers on the real data in `../shared/data` (SOURCES.md §1a, §1b).

use crate::common;

use camreg::ct::read_volume;
use nalgebra::Vector3;

#[test]
fn headsq_metaimage_series_reads_with_its_geometry() {
    let Some(data) = common::shared_data() else {
        return;
    };
    let v = read_volume(&data.join("head-ct-vtk-headsq/headsq_quarter.mhd")).unwrap();
    assert_eq!(v.dims, [64, 64, 93]);
    assert_eq!(v.spacing_mm, [3.2, 3.2, 1.5]);
    let max = v.data.iter().cloned().fold(f32::MIN, f32::max);
    let min = v.data.iter().cloned().fold(f32::MAX, f32::min);
    assert_eq!((min, max), (0.0, 3926.0), "value range from SOURCES.md");
    // the skin level (500) encloses a head-sized share of the box
    let inside = v.data.iter().filter(|&&x| x > 500.0).count() as f64 / v.data.len() as f64;
    assert!((0.2..0.8).contains(&inside), "{inside}");
    let far = v.index_to_lps(&Vector3::new(63.0, 63.0, 92.0));
    assert!((far.coords - Vector3::new(201.6, 201.6, 138.0)).norm() < 1e-9);
}

#[test]
fn avg152_nifti_affine_becomes_lps() {
    let Some(data) = common::shared_data() else {
        return;
    };
    let v = read_volume(&data.join("head-mri-avg152t1/avg152T1_RL_nifti.nii.gz")).unwrap();
    assert_eq!(v.dims, [91, 109, 91]);
    assert_eq!(v.spacing_mm, [2.0, 2.0, 2.0]);
    // RAS affine diag(2, 2, 2), offset (−90, −126, −72): in LPS x and y change sign
    assert!(
        (v.origin_lps.coords - Vector3::new(90.0, 126.0, -72.0)).norm() < 1e-6,
        "{}",
        v.origin_lps
    );
    assert_eq!(v.axis_codes(), ["R", "A", "S"]);
    let max = v.data.iter().cloned().fold(f32::MIN, f32::max);
    assert!(max > 100.0 && max <= 255.0);
}

#[test]
fn bad_volumes_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.mhd");
    std::fs::write(
        &p,
        "NDims = 3\nDimSize = 4 4 4\nElementType = MET_USHORT\nElementDataFile = missing.raw\n",
    )
    .unwrap();
    assert!(read_volume(&p)
        .unwrap_err()
        .to_string()
        .contains("missing.raw"));
    std::fs::write(
        &p,
        "NDims = 3\nDimSize = 4 4 4\nElementType = MET_USHORT\nElementDataFile = LOCAL\nxx",
    )
    .unwrap();
    let e = read_volume(&p).unwrap_err().to_string();
    assert!(e.contains("bad.mhd") && e.contains("bytes"), "{e}");
    let n = dir.path().join("short.nii");
    std::fs::write(&n, [0u8; 100]).unwrap();
    assert!(read_volume(&n)
        .unwrap_err()
        .to_string()
        .contains("short.nii"));
    assert!(read_volume(&dir.path().join("x.dcm")).is_err());
}

#[test]
fn headsq_skin_is_a_closed_head_surface() {
    use camreg::ct::skin::{skin_surface, SkinParams};
    let Some(data) = common::shared_data() else {
        return;
    };
    let v = read_volume(&data.join("head-ct-vtk-headsq/headsq_quarter.mhd")).unwrap();
    let t = std::time::Instant::now();
    let m = skin_surface(
        &v,
        &SkinParams {
            threshold: 500.0,
            smoothing_iterations: 10,
            ..Default::default()
        },
    )
    .unwrap();
    eprintln!(
        "skin: {} triangles in {:.2} s",
        m.faces.len(),
        t.elapsed().as_secs_f64()
    );
    let (lo, hi) = camreg::cloud::bounds(&m.vertices).unwrap();
    let ext = hi - lo;
    // a head: 15–21 cm across in-plane, within the 204.8 × 204.8 × 139.5 mm field of view
    assert!(
        ext.x > 140.0 && ext.x < 205.0 && ext.y > 140.0 && ext.y < 205.0 && ext.z > 80.0,
        "{ext}"
    );
    let c = nalgebra::center(&lo, &hi);
    let vol: f64 = (0..m.faces.len())
        .map(|i| {
            let [a, b, d] = m.triangle(i);
            (a - c).dot(&(b - c).cross(&(d - c))) / 6.0
        })
        .sum();
    assert!(vol > 1.0e6, "outward-wound head volume {vol} mm³");
    // vertices sit near the iso-level: the median trilinear value is close to 500
    // (values span 0–3926 and change by thousands across one 3.2 mm voxel at the skin)
    let mut err: Vec<f64> = m
        .vertices
        .iter()
        .filter_map(|p| v.sample_lps(p))
        .map(|x| (x as f64 - 500.0).abs())
        .collect();
    assert!(err.len() as f64 > 0.9 * m.vertices.len() as f64);
    err.sort_by(f64::total_cmp);
    let median = err[err.len() / 2];
    eprintln!("median |value − 500| at vertices: {median:.1}");
    assert!(median < 150.0, "{median}");
}
