//! Registration on real public data (`../shared/data`, see its SOURCES.md) against the ground
//! truth shipped with it.

use crate::common;

use camreg::cloud::normals::{with_normals, Orientation};
use camreg::geometry::{rotation, Iso3, Vector3};
use camreg::io::{read_cloud, Unit};
use camreg::register::{icp, CloudTarget, IcpParams, Method, Verdict};
use common::{assert_pose_close, perturbation, shared_data};
use nalgebra::Translation3;

/// `world_from_scan` for a scan of `bun.conf`: `p_world = Rᵀ p_scan + t`, with
/// `R` from the quaternion (q1, q2, q3, q4), q4 scalar (SOURCES.md §3a), t in metres.
fn bun_conf_pose(conf: &str, scan: &str) -> Iso3 {
    let line = conf
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some(scan))
        .unwrap_or_else(|| panic!("{scan} not in bun.conf"));
    let v: Vec<f64> = line
        .split_whitespace()
        .skip(2)
        .map(|t| t.parse().unwrap())
        .collect();
    let q = rotation::quaternion_wxyz(v[6], v[3], v[4], v[5]).unwrap();
    let t = Vector3::new(v[0], v[1], v[2]) * 1000.0;
    Iso3::from_parts(Translation3::from(t), q.inverse())
}

#[test]
fn bunny_045_to_000_recovers_bun_conf_from_perturbed_starts_both_directions() {
    let Some(data) = shared_data() else { return };
    let dir = data.join("stanford-bunny-scans");
    let conf = std::fs::read_to_string(dir.join("bun.conf")).unwrap();
    let world_from_000 = bun_conf_pose(&conf, "bun000.ply");
    let world_from_045 = bun_conf_pose(&conf, "bun045.ply");
    let s000 = read_cloud(&dir.join("bun000.ply"), Unit::M).unwrap();
    let s045 = read_cloud(&dir.join("bun045.ply"), Unit::M).unwrap();
    let t000 =
        CloudTarget::new(&with_normals(s000.clone(), 20, Orientation::None).unwrap()).unwrap();
    let t045 =
        CloudTarget::new(&with_normals(s045.clone(), 20, Orientation::None).unwrap()).unwrap();
    let truth_000_045 = world_from_000.inverse() * world_from_045;
    let params = IcpParams {
        max_correspondence_mm: 10.0,
        ..Default::default()
    };
    for seed in 0..4 {
        let start = perturbation(5.0, 5.0, seed) * truth_000_045;
        let reg = icp(&s045.points, &t000, &start, &params).unwrap();
        assert!(reg.converged && reg.verdict == Verdict::Ok, "{reg:?}");
        assert_pose_close(
            &reg.target_from_source,
            &truth_000_045,
            0.2,
            0.5,
            &format!("045→000 start {seed}"),
        );

        let truth_045_000 = truth_000_045.inverse();
        let start = perturbation(5.0, 5.0, 100 + seed) * truth_045_000;
        let reg = icp(&s000.points, &t045, &start, &params).unwrap();
        assert!(reg.converged, "{reg:?}");
        assert_pose_close(
            &reg.target_from_source,
            &truth_045_000,
            0.2,
            0.5,
            &format!("000→045 start {seed}"),
        );
    }
}

#[test]
fn bunny_point_to_point_also_recovers_bun_conf() {
    let Some(data) = shared_data() else { return };
    let dir = data.join("stanford-bunny-scans");
    let conf = std::fs::read_to_string(dir.join("bun.conf")).unwrap();
    let truth = bun_conf_pose(&conf, "bun000.ply").inverse() * bun_conf_pose(&conf, "bun045.ply");
    let s000 = read_cloud(&dir.join("bun000.ply"), Unit::M).unwrap();
    let s045 = read_cloud(&dir.join("bun045.ply"), Unit::M).unwrap();
    let target = CloudTarget::new(&s000).unwrap();
    let params = IcpParams {
        method: Method::PointToPoint,
        criteria: camreg::register::ConvergenceCriteria {
            max_iterations: 300,
            ..Default::default()
        },
        ..Default::default()
    };
    let reg = icp(
        &s045.points,
        &target,
        &(perturbation(5.0, 5.0, 9) * truth),
        &params,
    )
    .unwrap();
    assert_pose_close(
        &reg.target_from_source,
        &truth,
        0.2,
        0.5,
        "point-to-point 045→000",
    );
}

#[test]
fn open3d_pair_recovers_an_applied_transform() {
    let Some(data) = shared_data() else { return };
    let dir = data.join("open3d-icp-pair/Feature");
    let c0 = read_cloud(&dir.join("cloud_bin_0.pcd"), Unit::M).unwrap();
    let c1 = read_cloud(&dir.join("cloud_bin_1.pcd"), Unit::M).unwrap();
    // put the common frame's origin at the scene centre, where translation errors mean something
    let centre = c0.points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / c0.len() as f64;
    let to_centre = Iso3::translation(-centre.x, -centre.y, -centre.z);
    let (c0, c1) = (c0.transformed(&to_centre), c1.transformed(&to_centre));
    assert!(c0.normals.is_some() && c0.colors.is_some() && c0.len() == 3903 && c1.len() == 3458);
    let target = CloudTarget::new(&c1).unwrap();
    // the pair is in a common frame (truth = identity); move the source by a known 8° / 30 mm
    // transform and recover it
    let applied = Iso3::new(
        Vector3::new(30.0, -12.0, 9.0).normalize() * 30.0,
        Vector3::new(1.0, 2.0, -1.0).normalize() * 8f64.to_radians(),
    );
    let moved = c0.transformed(&applied);
    let params = IcpParams {
        max_correspondence_mm: 150.0,
        ..Default::default()
    };
    // reference: the same ICP from the unmoved source gives the pair's own optimum
    let reference = icp(&c0.points, &target, &Iso3::identity(), &params).unwrap();
    let reg = icp(&moved.points, &target, &Iso3::identity(), &params).unwrap();
    assert!(reg.converged, "{reg:?}");
    let recovered_applied = reference.target_from_source.inverse() * reg.target_from_source;
    assert_pose_close(
        &recovered_applied.inverse(),
        &applied,
        0.1,
        0.2,
        "open3d pair, applied 8°/30 mm",
    );
    // and the optimum itself sits at the published common frame (identity) within the data's
    // ~5 cm sampling: well under one point spacing
    assert_pose_close(
        &reference.target_from_source,
        &Iso3::identity(),
        1.0,
        20.0,
        "open3d pair vs identity",
    );
}
