//! Criterion benchmarks of the CT stage and the whole head registration: skin extraction of a
//! 512 × 512 × 200 CT at 0.5 × 0.5 × 0.8 mm (seed 002's voxels; a head-sized ellipsoid with a
//! neck, partial-volume values across the skin), and `register_head` on a point-level head scene
//! (supine, mark, table, head frame, 0.3 mm noise, 1 % outliers) against a prepared CT.
//! `cargo bench --bench ct_and_register`; the figures are in BENCHMARKS.md.

use std::time::Duration;

use camreg::ct::skin::{skin_surface, SkinParams};
use camreg::ct::Volume;
use camreg::geometry::Point3;
use camreg::register::pipeline::{register_prepared, PipelineParams, PreparedCt};
use camreg::register::template::PatientPosition;
use camreg::sim::scene::{
    capture_points, Placement, PointCaptureParams, Scene, SceneParams, LABEL_HEAD,
};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// A 512 × 512 × 200 head phantom: HU from the distance to an ellipsoid (with a neck cylinder),
/// a 1 mm ramp across the skin.
pub fn phantom_ct() -> Volume {
    let dims = [512usize, 512, 200];
    let spacing = [0.5, 0.5, 0.8];
    let origin = Point3::new(-128.0, -128.0, -80.0);
    let data: Vec<f32> = (0..dims[2])
        .into_par_iter()
        .flat_map_iter(|z| {
            let mut out = Vec::with_capacity(dims[0] * dims[1]);
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let p = Vector3::new(
                        origin.x + spacing[0] * x as f64,
                        origin.y + spacing[1] * y as f64,
                        origin.z + spacing[2] * z as f64,
                    );
                    let e =
                        (p.x / 75.0).powi(2) + (p.y / 95.0).powi(2) + ((p.z - 10.0) / 85.0).powi(2);
                    let head = (e.sqrt() - 1.0) * 80.0;
                    let neck = if p.z < -20.0 {
                        p.xy().norm() - 55.0
                    } else {
                        f64::INFINITY
                    };
                    let d = head.min(neck);
                    out.push((-500.0 - 500.0 * d.clamp(-1.0, 1.0)) as f32);
                }
            }
            out
        })
        .collect();
    Volume {
        dims,
        spacing_mm: spacing,
        origin_lps: origin,
        direction: Matrix3::identity(),
        data,
    }
}

fn benches(c: &mut Criterion) {
    let ct = phantom_ct();
    let mut g = c.benchmark_group("ct");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("skin 512x512x200 at 1 mm", |b| {
        b.iter(|| skin_surface(&ct, &SkinParams::default()).unwrap())
    });
    g.finish();

    let scene = Scene::build(&SceneParams {
        placement: Placement::new(PatientPosition::Supine),
        ..Default::default()
    })
    .unwrap();
    let skin = camreg::sim::ct::synthesize_ct(&scene.head_ct, [1.0, 1.0, 1.0])
        .and_then(|v| skin_surface(&v, &SkinParams::default()))
        .unwrap();
    let p = PipelineParams {
        position: Some(PatientPosition::Supine),
        ..Default::default()
    };
    let prepared = PreparedCt::new(&skin, &p).unwrap();
    let mut g = c.benchmark_group("register");
    g.sample_size(10).measurement_time(Duration::from_secs(15));
    g.bench_function("prepare CT skin", |b| {
        b.iter(|| PreparedCt::new(&skin, &p).unwrap())
    });
    // the size (56 k head points) and a denser capture (67 k)
    for density in [0.5, 0.6] {
        let cloud = capture_points(
            &scene,
            &PointCaptureParams {
                density_per_mm2: density,
                ..Default::default()
            },
        )
        .unwrap();
        let head = cloud
            .labels
            .as_ref()
            .map_or(0, |l| l.iter().filter(|&&x| x == LABEL_HEAD).count());
        let once = register_prepared(&cloud, &prepared, &p).unwrap();
        eprintln!(
            "{} points, {head} of them on the head ({} at the fine leaves); stages (s): {:?}",
            cloud.len(),
            once.points_head,
            once.timings_s
        );
        g.bench_function(
            format!(
                "register head (mark, prepared CT, {}k head points)",
                head / 1000
            ),
            |b| b.iter(|| register_prepared(&cloud, &prepared, &p).unwrap()),
        );
    }
    g.finish();
}

criterion_group!(ct_and_register, benches);
criterion_main!(ct_and_register);
