//! Side-by-side with `../shared/anchors/bench_peers.py`: the same operations on the same case
//! folder, one JSON line per measurement (median of 5 runs after a warm-up), at 1 and 2 threads.
//!
//! ```text
//! cargo run --release -- bench-case --out case
//! cargo bench --bench peer_case -- --case case
//! .venv/bin/python ../shared/anchors/bench_peers.py --case case
//! ```
//! Accuracy uses the peers' definitions: rotation angle and translation of
//! `E = T_est · T_gt⁻¹` (CT origin = head centre) and the RMS displacement of the true head points.

use std::path::PathBuf;
use std::time::Instant;

use camreg::cloud::downsample::leaf_centroids;
use camreg::cloud::normals::{estimate_normals, Orientation};
use camreg::cloud::ransac::{ransac, Plane, RansacParams};
use camreg::geometry::{Iso3, Point3};
use camreg::io::{json::read_transform, read_cloud, Unit};
use camreg::register::{icp, CloudTarget, IcpParams};
use serde_json::json;

fn median_ms<T>(mut f: impl FnMut() -> T) -> (f64, T) {
    f(); // warm-up
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..5 {
        let t = Instant::now();
        let out = f();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some(out);
    }
    times.sort_by(f64::total_cmp);
    (times[2], last.expect("five runs"))
}

fn accuracy(t: &Iso3, gt: &Iso3, head: &[Point3]) -> serde_json::Value {
    let e = t * gt.inverse();
    let d2: f64 = head
        .iter()
        .map(|p| (t * p - gt * p).norm_squared())
        .sum::<f64>()
        / head.len() as f64;
    json!({
        "rot_err_deg": e.rotation.angle().to_degrees(),
        "trans_err_mm": e.translation.vector.norm(),
        "tre_rms_mm": d2.sqrt(),
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(case) = args
        .iter()
        .position(|a| a == "--case")
        .and_then(|i| args.get(i + 1))
        .map(PathBuf::from)
    else {
        eprintln!("usage: cargo bench --bench peer_case -- --case DIR [--threads 1,2]  (write DIR with `camreg bench-case`)");
        return; // `cargo bench` without a case: nothing to compare
    };
    let threads: Vec<usize> = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .map(|s| {
            s.split(',')
                .map(|t| t.parse().expect("thread count"))
                .collect()
        })
        .unwrap_or_else(|| vec![1, 2]);
    let ct = read_cloud(&case.join("ct_skin.ply"), Unit::Mm).expect("ct_skin.ply");
    let src = read_cloud(&case.join("intraop.ply"), Unit::Mm).expect("intraop.ply");
    let gt = read_transform(&case.join("transform.json"), "T_ct_from_intraop").expect("truth");
    let init = read_transform(&case.join("transform.json"), "T_init").expect("init");
    let labels = src.labels.clone().expect("labelled source");
    let head: Vec<Point3> = (0..src.len())
        .filter(|&i| labels[i] == 0)
        .map(|i| src.points[i])
        .collect();
    let n_table = labels.iter().filter(|&&l| l == 1).count();

    for &n in &threads {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .expect("pool");
        pool.install(|| {
            let emit = |op: &str, ms: f64, extra: serde_json::Value| {
                let mut v = json!({"lib": "camreg", "op": op, "threads": n, "median_ms": (ms * 1000.0).round() / 1000.0});
                v.as_object_mut().unwrap().extend(extra.as_object().cloned().unwrap_or_default());
                println!("{v}");
            };
            let (ms, d) = median_ms(|| leaf_centroids(&ct, 1.0).unwrap());
            emit("leaf_centroids 200k, 1 mm", ms, json!({"n_out": d.len()}));
            let (ms, _) = median_ms(|| estimate_normals(&ct, 20, Orientation::None).unwrap());
            emit("kdtree + estimate_normals kNN 20, 200k", ms, json!({}));
            let params = RansacParams { threshold_mm: 1.0, iterations: 1000, seed: 1 };
            let (ms, fit) = median_ms(|| ransac::<Plane>(&src.points, &params).unwrap());
            let tp = fit.inliers.iter().filter(|&&i| labels[i] == 1).count();
            emit("ransac plane (1 mm, 1000 it)", ms, json!({"table_recall": tp as f64 / n_table as f64, "table_precision": tp as f64 / fit.inliers.len() as f64}));
            let mut keep = vec![true; src.len()];
            fit.inliers.iter().for_each(|&i| keep[i] = false);
            let clean = src.filter(&keep);
            let icp_params = IcpParams { max_correspondence_mm: 5.0, ..Default::default() };
            let (ms_prep, target) = median_ms(|| CloudTarget::new(&ct).unwrap());
            emit("prepare target (KD-tree over 200k)", ms_prep, json!({}));
            let (ms, reg) = median_ms(|| icp(&clean.points, &target, &init, &icp_params).unwrap());
            emit("point-to-plane ICP, full clouds (target prepared)", ms, json!({
                "n_source": clean.len(), "iterations": reg.iterations, "converged": reg.converged,
                "fitness": reg.fitness, "inlier_rmse_mm": reg.inlier_rmse_mm,
                "with_target_build_ms": ms + ms_prep,
                "accuracy": accuracy(&reg.target_from_source, &gt, &head)}));
            let s2 = leaf_centroids(&clean, 2.0).unwrap();
            let t2 = CloudTarget::new(&leaf_centroids(&ct, 2.0).unwrap()).unwrap();
            let (ms, reg) = median_ms(|| icp(&s2.points, &t2, &init, &icp_params).unwrap());
            emit("point-to-plane ICP, 2 mm leaves (target prepared)", ms, json!({
                "n_source": s2.len(), "iterations": reg.iterations, "converged": reg.converged,
                "accuracy": accuracy(&reg.target_from_source, &gt, &head)}));
        });
    }
}
