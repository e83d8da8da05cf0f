//! Criterion benchmark of tracking: one 640 × 480 simulated depth frame of a still head (the
//! simulator's default noise, 450 mm away) through [`Tracker::update`], warm from the frame
//! before, as `camreg track` does per frame (frame in to report out, the source's decoding
//! not counted). `cargo bench --bench track`.

use std::time::Duration;

use camreg::sim::motion::{HeadMotion, Sequence};
use camreg::sim::rgbd::RgbdParams;
use camreg::track::source::SimFrames;
use camreg::track::{TrackParams, Tracker};
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let p = RgbdParams {
        distance_mm: 450.0,
        ..Default::default()
    };
    let seq = Sequence::new(&p, HeadMotion::default(), 2, 30.0).unwrap();
    let frames: Vec<_> = SimFrames::new(&seq).map(|f| f.unwrap().0).collect();
    let mut tracker = Tracker::new(
        seq.head_ct(),
        seq.rest_base_from_ct(),
        seq.targets_ct(),
        seq.intrinsics,
        TrackParams::default(),
    )
    .unwrap();
    tracker.update(&frames[0]).unwrap();
    let mut g = c.benchmark_group("track");
    g.sample_size(30).measurement_time(Duration::from_secs(10));
    g.bench_function("frame 640x480 still head", |b| {
        b.iter(|| tracker.update(&frames[1]).unwrap().state)
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
