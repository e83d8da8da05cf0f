//! Criterion micro-benchmarks on a deterministic head-sized case (60 k head points + table +
//! 2 % outliers against 200 k CT points, `camreg::sim::surface_case` with its defaults), at 1
//! and 2 threads: leaf downsampling, normals, plane RANSAC, point-to-plane ICP (target prepared).
//! `cargo bench --bench cloud_and_icp`; figures and the peer comparison are in BENCHMARKS.md.

use std::time::Duration;

use camreg::cloud::downsample::leaf_centroids;
use camreg::cloud::normals::{estimate_normals, Orientation};
use camreg::cloud::ransac::{ransac, Plane, RansacParams};
use camreg::register::{icp, CloudTarget, IcpParams, MeshTarget};
use camreg::sim::{surface_case, SurfaceCaseParams};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn benches(c: &mut Criterion) {
    let case = surface_case(&SurfaceCaseParams::default()).expect("case");
    let ransac_params = RansacParams {
        threshold_mm: 1.0,
        iterations: 1000,
        seed: 1,
    };
    let plane = ransac::<Plane>(&case.intraop.points, &ransac_params).expect("plane");
    let mut keep = vec![true; case.intraop.len()];
    plane.inliers.iter().for_each(|&i| keep[i] = false);
    let source = case.intraop.filter(&keep).points;
    let cloud_target = CloudTarget::new(&case.ct_cloud).expect("target");
    let mesh_target = MeshTarget::new(&case.ct_mesh).expect("mesh target");
    let icp_params = IcpParams {
        max_correspondence_mm: 5.0,
        ..Default::default()
    };

    let mut g = c.benchmark_group("head_case");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        g.bench_with_input(
            BenchmarkId::new("leaf_centroids_200k_1mm", threads),
            &threads,
            |b, _| b.iter(|| pool.install(|| leaf_centroids(&case.ct_cloud, 1.0).unwrap())),
        );
        g.bench_with_input(
            BenchmarkId::new("normals_knn20_200k", threads),
            &threads,
            |b, _| {
                b.iter(|| {
                    pool.install(|| {
                        estimate_normals(&case.ct_cloud, 20, Orientation::None).unwrap()
                    })
                })
            },
        );
        g.bench_with_input(
            BenchmarkId::new("ransac_plane_1000it", threads),
            &threads,
            |b, _| {
                b.iter(|| {
                    pool.install(|| ransac::<Plane>(&case.intraop.points, &ransac_params).unwrap())
                })
            },
        );
        g.bench_with_input(
            BenchmarkId::new("icp_point_to_plane_cloud", threads),
            &threads,
            |b, _| {
                b.iter(|| {
                    pool.install(|| {
                        icp(
                            &source,
                            &cloud_target,
                            &case.ct_from_intraop_init,
                            &icp_params,
                        )
                        .unwrap()
                    })
                })
            },
        );
        g.bench_with_input(
            BenchmarkId::new("icp_point_to_plane_mesh", threads),
            &threads,
            |b, _| {
                b.iter(|| {
                    pool.install(|| {
                        icp(
                            &source,
                            &mesh_target,
                            &case.ct_from_intraop_init,
                            &icp_params,
                        )
                        .unwrap()
                    })
                })
            },
        );
    }
    g.finish();
}

criterion_group!(cloud_and_icp, benches);
criterion_main!(cloud_and_icp);
