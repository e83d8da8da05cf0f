//! Criterion micro-benchmarks on a deterministic head-sized case (60 k head points + table +
//! 2 % outliers against 200 k CT points, `camreg::sim::surface_case` with its defaults), at 1
//! and 2 threads: leaf downsampling, normals, plane RANSAC, point-to-plane ICP (target prepared);
//! and the CT mesh's closest-point queries and a camera view of it (ray casting, z-buffer).
//! `cargo bench --bench cloud_and_icp`; figures and the peer comparison are in BENCHMARKS.md.

use std::time::Duration;

use camreg::cloud::downsample::leaf_centroids;
use camreg::cloud::normals::{estimate_normals, Orientation};
use camreg::cloud::ransac::{ransac, Plane, RansacParams};
use camreg::geometry::{Iso3, Point3, Vector3};
use camreg::mesh::raster::first_hits;
use camreg::mesh::Bvh;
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

    // The queries under ICP and the error budget: the head points against the CT mesh's
    // hierarchy, bounded at ICP's 5 mm, with the face of a nearby earlier answer as the hint
    // (ICP's next iteration) and unbounded; the simulator's renderer: every pixel of a view.
    let bvh = Bvh::new(&case.ct_mesh).expect("bvh");
    let queries: Vec<Point3> = source
        .iter()
        .map(|p| case.ct_from_intraop_init * p)
        .collect();
    let hints: Vec<Option<usize>> = queries
        .iter()
        .map(|p| {
            bvh.closest(&(p + Vector3::new(0.3, -0.2, 0.1)), 5.0)
                .map(|h| h.face)
        })
        .collect();
    let mut g = c.benchmark_group("bvh");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    g.bench_function("closest_within_5mm", |b| {
        b.iter(|| queries.iter().filter_map(|p| bvh.closest(p, 5.0)).count())
    });
    g.bench_function("closest_within_5mm_hinted", |b| {
        b.iter(|| {
            queries
                .iter()
                .zip(&hints)
                .filter_map(|(p, &h)| bvh.closest_with_hint(p, 5.0, h))
                .count()
        })
    });
    g.bench_function("closest_unbounded", |b| {
        b.iter(|| {
            queries
                .iter()
                .filter_map(|p| bvh.closest(p, f64::INFINITY))
                .count()
        })
    });
    // a 640 x 480 view of the head from 400 mm: one ray cast per pixel, or the z-buffer
    let n = case.ct_mesh.vertices.len() as f64;
    let centre = Point3::from(
        case.ct_mesh
            .vertices
            .iter()
            .fold(Vector3::zeros(), |a, v| a + v.coords)
            / n,
    );
    let eye = Iso3::face_towards(
        &(centre + Vector3::new(0.0, -150.0, 370.0)),
        &centre,
        &Vector3::y(),
    );
    let rays: Vec<Vector3> = (0..640 * 480)
        .map(|i| {
            let (u, v) = ((i % 640) as f64 - 319.5, (i / 640) as f64 - 239.5);
            Vector3::new(u / 460.0, v / 460.0, 1.0).normalize()
        })
        .collect();
    let origin = Point3::from(eye.translation.vector);
    g.bench_function("view_640x480_ray_cast", |b| {
        b.iter(|| {
            rays.iter()
                .filter_map(|r| bvh.ray_cast(&origin, &eye.transform_vector(r), 5000.0))
                .count()
        })
    });
    g.bench_function("view_640x480_first_hits", |b| {
        b.iter(|| {
            first_hits(&case.ct_mesh, &eye, &rays, 5000.0)
                .unwrap()
                .len()
        })
    });
    g.finish();
}

criterion_group!(cloud_and_icp, benches);
criterion_main!(cloud_and_icp);
