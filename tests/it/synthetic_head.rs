//! Head-like synthetic cases with known truth (bundled fsaverage scalp): partial overlap,
//! 0.3 mm noise, a table under the head, 2 % outliers. ICP must reach the truth from 5° / 5 mm.

use crate::common;

use camreg::cloud::ransac::{ransac, Plane, RansacParams};
use camreg::mesh::Bvh;
use camreg::metrics::{sre, tre};
use camreg::register::{
    icp, CloudTarget, ConvergenceCriteria, IcpParams, MeshTarget, Method, RobustKernel, Verdict,
};
use camreg::sim::surface_case::{surface_case, SurfaceCaseParams, LABEL_HEAD};
use common::assert_pose_close;

fn case(seed: u64) -> camreg::sim::SurfaceCase {
    surface_case(&SurfaceCaseParams {
        head_points: 20_000,
        ct_points: 100_000,
        seed,
        ..Default::default()
    })
    .unwrap()
}

#[test]
fn point_to_plane_on_the_raw_cloud_reaches_the_truth() {
    // no cleaning at all: table and outliers must not pull the fit
    for seed in [1, 2, 3] {
        let c = case(seed);
        let target = CloudTarget::new(&c.ct_cloud).unwrap();
        let reg = icp(
            &c.intraop.points,
            &target,
            &c.ct_from_intraop_init,
            &IcpParams::default(),
        )
        .unwrap();
        assert!(reg.converged, "seed {seed}: {reg:?}");
        assert_pose_close(
            &reg.target_from_source,
            &c.ct_from_intraop,
            0.05,
            0.05,
            &format!("raw cloud, seed {seed}"),
        );
    }
}

#[test]
fn after_table_removal_against_the_mesh_the_tre_is_tiny() {
    let c = case(4);
    let plane = ransac::<Plane>(
        &c.intraop.points,
        &RansacParams {
            threshold_mm: 1.5,
            iterations: 500,
            seed: 1,
        },
    )
    .unwrap();
    let mut keep = vec![true; c.intraop.len()];
    plane.inliers.iter().for_each(|&i| keep[i] = false);
    let labels = c.intraop.labels.as_ref().unwrap();
    let head_removed = plane
        .inliers
        .iter()
        .filter(|&&i| labels[i] == LABEL_HEAD)
        .count();
    assert!(
        head_removed < 300,
        "plane removal took {head_removed} head points"
    );
    let cleaned = c.intraop.filter(&keep);
    let target = MeshTarget::new(&c.ct_mesh).unwrap();
    let reg = icp(
        &cleaned.points,
        &target,
        &c.ct_from_intraop_init,
        &IcpParams::default(),
    )
    .unwrap();
    assert_eq!(reg.verdict, Verdict::Ok);
    assert_pose_close(
        &reg.target_from_source,
        &c.ct_from_intraop,
        0.05,
        0.05,
        "mesh target after table removal",
    );
    // TRE at internal targets, against the truth
    let base_from_ct = c.ct_from_intraop.inverse();
    let targets_base: Vec<_> = c.targets_ct.iter().map(|p| base_from_ct * p).collect();
    let t = tre(
        &c.targets_ct,
        &targets_base,
        &reg.target_from_source.inverse(),
    )
    .unwrap();
    assert!(t.rms_mm < 0.05, "TRE {} mm", t.rms_mm);
    // SRE of the head points is the noise seen along the normal (~0.3 mm)
    let head: Vec<_> = (0..cleaned.len())
        .filter(|&i| cleaned.labels.as_ref().unwrap()[i] == LABEL_HEAD)
        .map(|i| cleaned.points[i])
        .collect();
    let s = sre(
        &head,
        &Bvh::new(&c.ct_mesh).unwrap(),
        &reg.target_from_source,
        5.0,
    )
    .unwrap();
    assert!((s - 0.3).abs() < 0.05, "SRE {s}");
}

#[test]
fn point_to_point_reaches_the_truth_given_enough_iterations() {
    let c = case(5);
    let target = MeshTarget::new(&c.ct_mesh).unwrap();
    let params = IcpParams {
        method: Method::PointToPoint,
        criteria: ConvergenceCriteria {
            max_iterations: 2000,
            ..Default::default()
        },
        ..Default::default()
    };
    let reg = icp(&c.intraop.points, &target, &c.ct_from_intraop_init, &params).unwrap();
    assert!(reg.converged, "{} iterations", reg.iterations);
    assert_pose_close(
        &reg.target_from_source,
        &c.ct_from_intraop,
        0.05,
        0.05,
        "point-to-point",
    );
}

#[test]
fn robust_kernels_reach_the_truth_too() {
    let c = case(6);
    let target = CloudTarget::new(&c.ct_cloud).unwrap();
    for kernel in [
        RobustKernel::Huber { k_mm: 1.0 },
        RobustKernel::Tukey { c_mm: 3.0 },
    ] {
        let params = IcpParams {
            kernel,
            ..Default::default()
        };
        let reg = icp(&c.intraop.points, &target, &c.ct_from_intraop_init, &params).unwrap();
        assert_pose_close(
            &reg.target_from_source,
            &c.ct_from_intraop,
            0.05,
            0.05,
            &format!("{kernel:?}"),
        );
    }
}

#[test]
fn one_and_two_threads_give_identical_results() {
    let c = case(7);
    let target = CloudTarget::new(&c.ct_cloud).unwrap();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                icp(
                    &c.intraop.points,
                    &target,
                    &c.ct_from_intraop_init,
                    &IcpParams::default(),
                )
                .unwrap()
            })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.target_from_source, b.target_from_source);
    assert_eq!(a.iterations, b.iterations);
}
