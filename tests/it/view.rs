//! `camreg view` and the WebGL viewer: pages open offline in headless Chromium, draw the distance
//! colours and the grey skin, change under a programmatic orbit, read back a picked point's
//! distance, and stay small for a 600 k point cloud.

use crate::common;

use camreg::geometry::Point3;
use camreg::mesh::{uv_sphere, Bvh};
use common::{camreg, s, stderr};
use serde_json::json;

/// A 600 k point cloud about a sphere of 80 mm, each point off it by a known amount in ±1.5 mm,
/// the sphere as an STL and a result with `T_ct_base` = identity: the viewer's scene in CT.
fn sphere_case(dir: &std::path::Path) -> (std::path::PathBuf, Vec<Point3>) {
    let mesh = uv_sphere(Point3::origin(), 80.0, 90, 180);
    camreg::io::write_mesh(
        &dir.join("skin.stl"),
        &mesh,
        camreg::io::WriteOptions::default(),
    )
    .unwrap();
    let n = 600_000;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let pts: Vec<Point3> = (0..n)
        .map(|i| {
            // a Fibonacci sphere, only the front (y < 20) half shifted out by up to 1.5 mm
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64;
            let dir = nalgebra::Vector3::new(r * a.cos(), r * a.sin(), z);
            let off = 1.5 * (a * 0.37).sin();
            Point3::from(dir * (80.0 + off))
        })
        .collect();
    camreg::io::write_cloud(
        &dir.join("cloud.ply"),
        &camreg::cloud::PointCloud::from_points(pts.clone()),
        camreg::io::WriteOptions::default(),
    )
    .unwrap();
    let identity = camreg::io::json::iso_rows(&camreg::geometry::Iso3::identity());
    std::fs::write(
        dir.join("result.json"),
        json!({"T_ct_base": identity, "verdict": "ok"}).to_string(),
    )
    .unwrap();
    (dir.join("page.html"), pts)
}

use common::{CANVAS_RECT, READY};

#[test]
fn a_600k_point_view_is_small_draws_offline_and_reads_back_picked_distances() {
    let dir = tempfile::tempdir().unwrap();
    let (page, pts) = sphere_case(dir.path());
    let o = camreg(&[
        "view",
        s(&dir.path().join("result.json")),
        s(&dir.path().join("cloud.ply")),
        s(&dir.path().join("skin.stl")),
        "-o",
        s(&page),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), s(&page));
    let bytes = std::fs::metadata(&page).unwrap().len();
    assert!(bytes < 25_000_000, "{bytes} bytes");
    // the page is never replaced unasked
    let again = camreg(&[
        "view",
        s(&dir.path().join("cloud.ply")),
        "-o",
        s(&page),
        "-q",
    ]);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
    assert!(stderr(&again).contains("exists"), "{}", stderr(&again));

    let shot1 = dir.path().join("a.png");
    let shot2 = dir.path().join("b.png");
    let Some(r) = common::browse(
        &common::file_url(&page),
        (1200, 900),
        json!([
            {"wait": READY, "timeout": 60},
            {"eval": "camregViews[0].canvas.scrollIntoView(); 0"},
            {"sleep": 0.3},
            {"eval": "camregViews[0].layerInfo()"},
            {"eval": CANVAS_RECT},
            {"screenshot": shot1},
            {"eval": "camregViews[0].orbit(90, 30); 0"},
            {"sleep": 0.3},
            {"screenshot": shot2},
            // pick the point the page holds nearest the middle of the view
            {"eval": "(function(){var v=camregViews[0], c=v.canvas, o=v.layer('cloud.ply'), mx=v.matrices(), best=null;\
                for (var i=0;i<o.n;i+=7){var s=v.screen(mx,o.pos[3*i],o.pos[3*i+1],o.pos[3*i+2]); if(!s) continue;\
                var d=Math.hypot(s[0]-c.clientWidth/2,s[1]-c.clientHeight/2); if(!best||d<best[0]) best=[d,s];}\
                return v.pick(best[1][0], best[1][1]);})()"},
            {"eval": "document.querySelector('.cv-pick').textContent"},
        ]),
    ) else {
        return;
    };
    assert_eq!(r["errors"], json!([]), "{r}");
    eprintln!(
        "600 k point page: {bytes} bytes, ready in {:.2} s",
        r["load_s"]
    );
    let layers = &r["values"][1];
    let cloud = layers
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["name"] == "cloud.ply")
        .expect("the cloud layer");
    assert_eq!(cloud["total"], 600_000, "{layers}");
    assert_eq!(cloud["count"], 300_000, "{layers}");
    let rect = &r["values"][2];
    let a = image::open(&shot1).unwrap().to_rgb8();
    let b = image::open(&shot2).unwrap().to_rgb8();
    let (coloured, grey) = common::colour_counts(&a, rect);
    assert!(coloured > 5_000, "{coloured} distance-coloured pixels");
    // the cloud covers the sphere's front; the skin shows at the rim and through gaps
    assert!(grey > 500, "{grey} grey pixels");
    let changed = a
        .pixels()
        .zip(b.pixels())
        .filter(|(p, q)| p.0.iter().zip(q.0).any(|(x, y)| x.abs_diff(y) > 30))
        .count();
    assert!(changed > 20_000, "the orbit changed {changed} pixels");
    // the picked point's distance is the signed distance to the skin at that point
    let pick = &r["values"][4];
    let p: Vec<f64> = serde_json::from_value(pick["position"].clone()).unwrap();
    let p = Point3::new(p[0], p[1], p[2]);
    let bvh = Bvh::new(&uv_sphere(Point3::origin(), 80.0, 90, 180)).unwrap();
    let h = bvh.closest(&p, 20.0).unwrap();
    let want = h.normal.dot(&(p - h.point));
    let got = pick["value"].as_f64().unwrap();
    assert!((got - want).abs() < 1e-3, "picked {got}, truth {want}");
    // it is one of the cloud's points (f32 in the page)
    assert!(pts.iter().any(|q| (q - p).norm() < 1e-3), "{p:?}");
    let text = r["values"][5].as_str().unwrap();
    assert!(
        text.contains(&format!("{got:+.3} mm")),
        "{text} vs {got:+.3}"
    );
}

#[test]
fn view_refuses_what_it_cannot_show() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.ply");
    let o = camreg(&["view", s(&missing), "-o", s(&dir.path().join("p.html"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope.ply"), "{}", stderr(&o));
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"T_ct_base\": [[1, 0], [0, 1]]}").unwrap();
    let o = camreg(&["view", s(&bad), "-o", s(&dir.path().join("p.html"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.json"), "{}", stderr(&o));
    let o = camreg(&["view", s(&bad), "--max-points", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--max-points"), "{}", stderr(&o));
    assert!(
        !dir.path().join("p.html").exists(),
        "nothing written on an error"
    );
}

#[test]
fn view_serves_the_page_on_loopback() {
    use std::io::{BufRead, Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let mesh = uv_sphere(Point3::origin(), 30.0, 10, 20);
    let m = dir.path().join("m.stl");
    camreg::io::write_mesh(&m, &mesh, camreg::io::WriteOptions::default()).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_camreg"))
        .args(["view", s(&m), "--serve", "127.0.0.1:0", "-q"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .split_whitespace()
        .nth(1)
        .unwrap_or_else(|| panic!("no URL in {line:?}"))
        .to_string();
    let addr = url.trim_start_matches("http://").trim_end_matches('/');
    let get = |path: &str| -> String {
        let mut c = std::net::TcpStream::connect(addr).unwrap();
        write!(
            c,
            "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut body = String::new();
        c.read_to_string(&mut body).unwrap();
        body
    };
    let page = get("/");
    let nope = get("/etc/passwd");
    let browsed = common::browse(&url, (800, 600), json!([{"wait": READY, "timeout": 60}]));
    child.kill().ok();
    child.wait().ok();
    assert!(
        page.starts_with("HTTP/1.1 200"),
        "{}",
        &page[..page.len().min(200)]
    );
    assert!(page.contains("camreg-scene"));
    assert!(nope.starts_with("HTTP/1.1 404"), "{nope}");
    if let Some(r) = browsed {
        assert_eq!(r["errors"], json!([]), "{r}");
    }
}
