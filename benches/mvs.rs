//! Criterion benchmark of the multi-view stereo: 20 simulated views of the textured head at
//! 482 × 362 (seed 002's 1928 × 1448 at 1/4), level 0, all cores. `cargo bench --bench mvs`;
//! templeSparseRing against PMVS2 is timed with `/usr/bin/time` (BENCHMARKS.md).

use std::time::Duration;

use camreg::capture::Capture;
use camreg::reconstruct::mvs::{reconstruct, MvsParams};
use camreg::sim::rgbd::{simulate_rgbd_with, Poses, RgbdParams};
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("cap");
    let p = RgbdParams {
        views: 20,
        width: 482,
        height: 362,
        depth: false,
        seed: 2,
        ..Default::default()
    };
    simulate_rgbd_with(&d, &p, &Poses::Arcs, false).unwrap();
    let cap = Capture::open(&d).unwrap();
    let params = MvsParams {
        level: 0,
        ..Default::default()
    };
    let mut g = c.benchmark_group("mvs");
    g.sample_size(10).measurement_time(Duration::from_secs(60));
    g.bench_function("head_20_views_482x362", |b| {
        b.iter(|| reconstruct(&cap, &params).unwrap().0.len())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
