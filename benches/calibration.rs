//! Criterion benchmarks of calibration on deterministic simulated data: chessboard detection in
//! one VGA view, ChArUco detection in OpenCV's tutorial photo (when `../shared/data` is there), the intrinsics bundle on 13 VGA views (detection done beforehand), the five
//! hand-eye solvers on 20 noisy stations, and the whole hand-eye (board poses, solvers,
//! refinement) on 15 rendered views. `cargo bench --bench calibration`; the figures and
//! OpenCV's are in BENCHMARKS.md.

use std::time::Duration;

use camreg::calib::handeye::{self, Method};
use camreg::calib::{self, Board, BoardView, IntrinsicsOptions};
use camreg::sim::handeye as sim;
use criterion::{criterion_group, criterion_main, Criterion};

fn benches(c: &mut Criterion) {
    let cam = camreg::camera::Intrinsics {
        width: 640,
        height: 480,
        fx: 600.0,
        fy: 602.0,
        cx: 318.7,
        cy: 243.2,
        distortion: [-0.22, 0.07, 0.0012, -0.0008, 0.0],
    };
    let board = Board::chessboard(9, 6, 25.0).expect("board");
    let tex = sim::ChessTexture {
        square_mm: 25.0,
        squares: [10, 7],
    };
    let poses = sim::calibration_views(&cam, [200.0, 125.0], 13, 7);
    let images = sim::render_board_views(&tex, &cam, &poses, 2.0, 1);
    let views: Vec<BoardView> = images
        .iter()
        .map(|im| calib::detect(im, &board, "view").expect("board"))
        .collect();
    let names: Vec<String> = (0..views.len()).map(|i| format!("view {i}")).collect();
    let set = sim::handeye_set(0, 20, 0.5, 0.1);
    let ms = handeye::motions(&set.base_from_flange, &set.cam_from_target);
    let x = camreg::geometry::Iso3::translation(30.0, -20.0, 90.0);
    let z = camreg::geometry::Iso3::translation(600.0, 0.0, 0.0);
    let robot: Vec<_> = poses
        .iter()
        .map(|p| z * p.inverse() * x.inverse())
        .collect();
    let refs: Vec<&BoardView> = views.iter().collect();

    let mut g = c.benchmark_group("calibration");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    g.bench_function("detect chessboard 640x480", |b| {
        b.iter(|| calib::detect(&images[0], &board, "view").expect("board"))
    });
    // OpenCV's 13 sample photos (9×6), the set `tools/opencv_calib_timing.py` times OpenCV on
    let photos: Vec<_> = (1..=14)
        .filter_map(|i| {
            image::open(
                std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join(format!("../shared/data/opencv-chessboard/left{i:02}.jpg")),
            )
            .ok()
            .map(|im| im.to_luma8())
        })
        .collect();
    if !photos.is_empty() {
        let cb = Board::chessboard(9, 6, 25.0).expect("board");
        g.bench_function(
            format!(
                "detect chessboard opencv left*.jpg ({} photos)",
                photos.len()
            ),
            |b| {
                b.iter(|| {
                    photos
                        .iter()
                        .filter(|im| calib::detect(im, &cb, "photo").is_ok())
                        .count()
                })
            },
        );
    }
    // ChArUco: OpenCV's tutorial photo when the shared data is beside the clone
    let photo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/opencv-charuco/choriginal.jpg");
    if let Ok(img) = image::open(&photo) {
        let grey = img.to_luma8();
        let charuco = Board::read(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("calib-targets/charuco-5x7-40mm-6x6.toml"),
        )
        .expect("board");
        g.bench_function("detect charuco choriginal.jpg 640x480", |b| {
            b.iter(|| calib::detect::charuco_corners(&grey, &charuco, "photo").expect("board"))
        });
    }
    g.bench_function("intrinsics bundle 13 views", |b| {
        b.iter(|| {
            calib::calibrate(&views, &names, &IntrinsicsOptions::default()).expect("calibrated")
        })
    });
    for m in Method::ALL {
        g.bench_function(format!("hand-eye {} 20 stations", m.name()), |b| {
            b.iter(|| handeye::solve(&ms, m))
        });
    }
    g.bench_function("hand-eye all + refinement 13 views", |b| {
        b.iter(|| handeye::calibrate(&robot, &refs, &cam, &Default::default()).expect("calibrated"))
    });
    g.finish();
}

criterion_group!(calibration, benches);
criterion_main!(calibration);
