//! Reading and writing PLY, PCD, STL and OBJ: round trips, units, and bad files.

use crate::common;

use std::io::Write;
use std::path::Path;

use camreg::cloud::PointCloud;
use camreg::geometry::{Point3, Vector3};
use camreg::io::{
    read_cloud, read_mesh, read_surface, write_cloud, write_mesh, Surface, Unit, WriteOptions,
};
use camreg::mesh::uv_sphere;

fn rich_cloud() -> PointCloud {
    let n = 50;
    PointCloud {
        points: (0..n)
            .map(|i| Point3::new(i as f64 * 1.25, -(i as f64) * 0.5, 3.0 + i as f64 * 0.125))
            .collect(),
        normals: Some(
            (0..n)
                .map(|i| Vector3::new(1.0, i as f64, 2.0).normalize())
                .collect(),
        ),
        colors: Some((0..n).map(|i| [i as u8, 255 - i as u8, 7]).collect()),
        labels: Some((0..n).map(|i| i % 3).collect()),
        scalars: vec![(
            "confidence".into(),
            (0..n).map(|i| i as f64 / 64.0).collect(),
        )],
    }
}

/// Writes a cloud to a new file, ASCII or binary.
fn write_new(p: &Path, c: &PointCloud, ascii: bool) {
    write_cloud(
        p,
        c,
        WriteOptions {
            ascii,
            force: false,
        },
    )
    .unwrap();
}

fn assert_same(a: &PointCloud, b: &PointCloud) {
    assert_eq!(a.len(), b.len());
    for (p, q) in a.points.iter().zip(&b.points) {
        assert!((p - q).norm() < 1e-4, "{p} vs {q}");
    }
    if let (Some(x), Some(y)) = (&a.normals, &b.normals) {
        assert!(x.iter().zip(y).all(|(u, v)| (u - v).norm() < 1e-6));
    }
    assert_eq!(a.colors, b.colors);
    assert_eq!(a.labels, b.labels);
}

#[test]
fn ply_round_trips_ascii_and_binary_with_all_attributes() {
    let dir = tempfile::tempdir().unwrap();
    let c = rich_cloud();
    for ascii in [false, true] {
        let p = dir.path().join(format!("c{ascii}.ply"));
        write_new(&p, &c, ascii);
        let back = read_cloud(&p, Unit::Mm).unwrap();
        assert_same(&c, &back);
        let conf = back.scalar("confidence").unwrap();
        assert!((conf[10] - 10.0 / 64.0).abs() < 1e-6);
        // a second write without force is refused and leaves the file alone
        assert!(write_cloud(
            &p,
            &c,
            WriteOptions {
                ascii,
                force: false
            }
        )
        .is_err());
    }
}

#[test]
fn meshes_round_trip_through_ply_stl_and_obj() {
    let dir = tempfile::tempdir().unwrap();
    let m = uv_sphere(Point3::new(1.0, 2.0, 3.0), 40.0, 8, 16);
    for (name, ascii) in [
        ("m.ply", false),
        ("a.ply", true),
        ("m.stl", false),
        ("a.stl", true),
        ("m.obj", false),
    ] {
        let p = dir.path().join(name);
        write_mesh(
            &p,
            &m,
            WriteOptions {
                ascii,
                force: false,
            },
        )
        .unwrap();
        let back = read_mesh(&p, Unit::Mm).unwrap();
        assert_eq!(back.faces.len(), m.faces.len(), "{name}");
        assert!((back.area() - m.area()).abs() / m.area() < 1e-5, "{name}");
        assert!(matches!(
            read_surface(&p, Unit::Mm).unwrap(),
            Surface::Mesh(_)
        ));
    }
}

#[test]
fn pcd_round_trips_and_reads_open3d_binary() {
    let dir = tempfile::tempdir().unwrap();
    let c = PointCloud {
        scalars: vec![],
        ..rich_cloud()
    };
    for ascii in [false, true] {
        let p = dir.path().join(format!("c{ascii}.pcd"));
        write_new(&p, &c, ascii);
        assert_same(&c, &read_cloud(&p, Unit::Mm).unwrap());
    }
    let Some(data) = common::shared_data() else {
        return;
    };
    let o3d = read_cloud(
        &data.join("open3d-icp-pair/Feature/cloud_bin_0.pcd"),
        Unit::M,
    )
    .unwrap();
    assert_eq!(o3d.len(), 3903);
    let ns = o3d.normals.as_ref().unwrap();
    assert!(ns.iter().all(|n| (n.norm() - 1.0).abs() < 1e-3));
    // scene is a room a few metres across: metres became mm
    let (lo, hi) = o3d.bounds().unwrap();
    assert!((hi - lo).max() > 1000.0 && (hi - lo).max() < 5000.0);
    assert!(o3d.colors.as_ref().unwrap().iter().any(|c| c != &[0, 0, 0]));
}

#[test]
fn pcd_binary_compressed_is_decoded() {
    // 2 points, fields x y z (F4): columns x0 x1 y0 y1 z0 z1, LZF-coded as one literal run of
    // the first 12 bytes followed by a back-reference repeating them (so z = y = x... no: the
    // reference copies the x column into y), then a literal z column.
    let xs = [1.0f32, 2.0];
    let zs = [5.0f32, 6.0];
    let mut raw = Vec::new();
    xs.iter().for_each(|v| raw.extend(v.to_le_bytes()));
    let mut lzf = vec![7u8]; // literal of 8 bytes
    lzf.extend(&raw);
    // back-reference: length 8 → (8 - 2) = 6 in the top 3 bits, offset 8 - 1 = 7
    lzf.push((6 << 5) as u8);
    lzf.push(7);
    lzf.push(7); // literal of 8 bytes
    zs.iter().for_each(|v| lzf.extend(v.to_le_bytes()));
    let mut f = Vec::new();
    write!(f, "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary_compressed\n").unwrap();
    f.extend((lzf.len() as u32).to_le_bytes());
    f.extend(24u32.to_le_bytes());
    f.extend(&lzf);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.pcd");
    std::fs::write(&p, &f).unwrap();
    let c = read_cloud(&p, Unit::Mm).unwrap();
    assert_eq!(
        c.points,
        vec![Point3::new(1.0, 1.0, 5.0), Point3::new(2.0, 2.0, 6.0)]
    );
}

#[test]
fn units_scale_to_mm() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.ply");
    write_cloud(
        &p,
        &PointCloud::from_points(vec![Point3::new(0.1, 0.2, -0.3)]),
        WriteOptions::default(),
    )
    .unwrap();
    let c = read_cloud(&p, Unit::M).unwrap();
    assert!((c.points[0] - Point3::new(100.0, 200.0, -300.0)).norm() < 1e-3);
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn bad_files_give_errors_that_name_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = d.join("good.ply");
    write_cloud(&good, &rich_cloud(), WriteOptions::default()).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    // truncated binary body
    let trunc = d.join("trunc.ply");
    write(&trunc, &bytes[..bytes.len() - 100]);
    let e = read_cloud(&trunc, Unit::Mm).unwrap_err().to_string();
    assert!(e.contains("trunc.ply"), "{e}");
    // wrong header
    let bad = d.join("bad.ply");
    write(&bad, b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty floot y\nend_header\n1 2\n3 4\n");
    let e = read_cloud(&bad, Unit::Mm).unwrap_err().to_string();
    assert!(e.contains("bad.ply"), "{e}");
    // missing z
    let noz = d.join("noz.ply");
    write(&noz, b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n");
    assert!(read_cloud(&noz, Unit::Mm)
        .unwrap_err()
        .to_string()
        .contains("`z`"));
    // NaN coordinates
    let nan = d.join("nan.ply");
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
    for v in [1.0f32, 2.0, 3.0, f32::NAN, 0.0, 0.0] {
        b.extend(v.to_le_bytes());
    }
    write(&nan, &b);
    let e = read_cloud(&nan, Unit::Mm).unwrap_err().to_string();
    assert!(e.contains("nan.ply") && e.contains("point 1"), "{e}");
    // mesh without faces
    let e = read_mesh(&good, Unit::Mm).unwrap_err().to_string();
    assert!(e.contains("good.ply") && e.contains("no triangles"), "{e}");
    // truncated PCD
    let pcd = d.join("t.pcd");
    write(&pcd, b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA binary\n\x00\x00");
    let e = read_cloud(&pcd, Unit::Mm).unwrap_err().to_string();
    assert!(e.contains("t.pcd") && e.contains("truncated"), "{e}");
    // unknown extension, missing file
    assert!(read_cloud(&d.join("x.xyz"), Unit::Mm)
        .unwrap_err()
        .to_string()
        .contains("x.xyz"));
    assert!(read_cloud(&d.join("missing.ply"), Unit::Mm)
        .unwrap_err()
        .to_string()
        .contains("missing.ply"));
}
