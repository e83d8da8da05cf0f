//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use camreg::geometry::{Iso3, Vector3};
use camreg::metrics::{pose_error, PoseError};
use rand::{Rng, SeedableRng};

/// `../shared/data` beside the repository (CAMREG_SHARED_DATA overrides). `None` only outside
/// CI; under CI a missing data folder fails the test instead of skipping it.
pub fn shared_data() -> Option<PathBuf> {
    let p = std::env::var_os("CAMREG_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    if p.is_dir() {
        Some(p)
    } else if std::env::var_os("CI").is_some() {
        panic!("shared data folder {} is missing under CI", p.display());
    } else {
        eprintln!("skipping: shared data folder {} not found", p.display());
        None
    }
}

/// A small case written by `camreg bench-case` (8 000 head points, 30 000 CT points) in
/// `dir/case`.
pub fn bench_case(dir: &Path) -> PathBuf {
    let c = dir.join("case");
    let o = camreg(&[
        "bench-case",
        "--out",
        s(&c),
        "--head-points",
        "8000",
        "--ct-points",
        "30000",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    c
}

/// The start of [`bench_case`]'s `case` (its "T_init") as an `--init` file under the key
/// "matrix", in `dir/init.json`.
pub fn bench_init(dir: &Path, case: &Path) -> PathBuf {
    let t = read_json(&case.join("transform.json"));
    let init = dir.join("init.json");
    std::fs::write(
        &init,
        serde_json::json!({ "matrix": t["T_init"] }).to_string(),
    )
    .unwrap();
    init
}

/// `camreg simulate --rgbd` at 424×318 with `seed` and `extra` flags into `dir`.
pub fn simulate_rgbd(dir: &std::path::Path, seed: &str, extra: &[&str]) {
    let mut args = vec![
        "simulate", "--rgbd", "--width", "424", "--height", "318", "--seed", seed, "--out",
    ];
    args.push(s(dir));
    args.extend_from_slice(extra);
    args.push("-q");
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// A rigid perturbation of exactly `deg` degrees and `mm` millimetres in seeded directions.
pub fn perturbation(deg: f64, mm: f64, seed: u64) -> Iso3 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut unit = || {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize()
    };
    let axis = unit();
    let dir = unit();
    Iso3::new(dir * mm, axis * deg.to_radians())
}

/// Asserts `estimate` is within the tolerances of `truth`, printing both errors.
pub fn assert_pose_close(
    estimate: &Iso3,
    truth: &Iso3,
    max_deg: f64,
    max_mm: f64,
    what: &str,
) -> PoseError {
    let e = pose_error(estimate, truth);
    eprintln!(
        "{what}: rotation error {:.5} deg, translation error {:.5} mm",
        e.rotation_deg, e.translation_mm
    );
    assert!(
        e.rotation_deg <= max_deg && e.translation_mm <= max_mm,
        "{what}: error {:.5} deg / {:.5} mm exceeds {max_deg} deg / {max_mm} mm",
        e.rotation_deg,
        e.translation_mm
    );
    e
}

/// Runs the `camreg` binary.
pub fn camreg(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_camreg"))
        .args(args)
        .output()
        .expect("run camreg")
}

/// `camreg simulate --out OUT -q` with `extra` options, which must succeed: the simulated
/// capture (its truth, CT and manifest) in `out`.
pub fn simulate(out: &Path, extra: &[&str]) -> PathBuf {
    let o = camreg(&[&["simulate", "--out", s(out), "-q"][..], extra].concat());
    assert_eq!(o.status.code(), Some(0), "{extra:?}: {}", stderr(&o));
    out.to_path_buf()
}

pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

pub fn read_json(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The records of a JSON-lines file (`camreg igtl listen --out`), one value a line.
pub fn read_json_lines(p: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Runs camreg expecting exit code 2, a message containing `must_contain`, no panic, and no
/// `out` written.
pub fn expect_error(args: &[&str], out: &std::path::Path, must_contain: &str) {
    let o = camreg(args);
    assert_eq!(o.status.code(), Some(2), "args {args:?}: {}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains(must_contain),
        "expected `{must_contain}` in: {e}"
    );
    assert!(!e.contains("panicked"), "{e}");
    assert!(!out.exists(), "{} was written", out.display());
}

/// A Python (`CAMREG_PYTHON`, else `python3`) that imports `modules` (comma-separated). `None`
/// only outside CI; under CI a missing peer fails the test (`.ci/run` installs them).
pub fn python_with(modules: &str) -> Option<String> {
    let py = std::env::var("CAMREG_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = std::process::Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        Some(py)
    } else if std::env::var_os("CI").is_some() {
        panic!("{modules} not importable by {py} under CI (.ci/run installs it)");
    } else {
        eprintln!("skipping: no python with {modules} ({py})");
        None
    }
}

/// Headless Chromium (Debian's `chromium`, installed by `.ci/run`; `CAMREG_CHROMIUM` overrides).
/// Missing outside CI: `None`; missing under CI: a failure.
pub fn chromium() -> Option<PathBuf> {
    let found = std::env::var_os("CAMREG_CHROMIUM")
        .map(PathBuf::from)
        .into_iter()
        .chain(
            [
                "/usr/bin/chromium",
                "/usr/bin/chromium-browser",
                "/usr/bin/google-chrome",
            ]
            .map(PathBuf::from),
        )
        .find(|p| p.is_file());
    assert!(
        found.is_some() || std::env::var_os("CI").is_none(),
        "chromium missing under CI"
    );
    found
}

/// The PNG pictures embedded in an HTML page as data URIs, decoded.
pub fn embedded_pngs(html: &str) -> Vec<image::DynamicImage> {
    use base64::Engine;
    html.split("src=\"data:image/png;base64,")
        .skip(1)
        .map(|rest| {
            let b64 = &rest[..rest.find('"').expect("closing quote")];
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(b64)
                .expect("valid base64");
            image::load_from_memory(&bytes).expect("a PNG")
        })
        .collect()
}

/// Loads `page` in headless Chromium and returns a screenshot of its first `height` pixels
/// (1200 wide); `None` when Chromium is not installed (outside CI).
pub fn screenshot(page: &Path, height: u32) -> Option<image::RgbImage> {
    let chrome = chromium()?;
    let dir = tempfile::tempdir().unwrap();
    let shot = dir.path().join("shot.png");
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    let mut child = std::process::Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--no-first-run",
            &format!("--user-data-dir={}", dir.path().join("profile").display()),
            &format!("--window-size=1200,{height}"),
            &format!("--screenshot={}", shot.display()),
            &url,
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start chromium");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            child.stderr.take().unwrap().read_to_string(&mut err).ok();
            assert!(status.success(), "chromium failed: {err}");
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "chromium did not finish within 120 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    Some(image::open(&shot).expect("a screenshot").to_rgb8())
}

/// The DOM of `page` after headless Chromium has loaded it (`--dump-dom`); `None` when Chromium
/// is not installed (outside CI).
pub fn dom(page: &Path) -> Option<String> {
    let chrome = chromium()?;
    let dir = tempfile::tempdir().unwrap();
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    let o = std::process::Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            &format!("--user-data-dir={}", dir.path().join("profile").display()),
            "--dump-dom",
            &url,
        ])
        .output()
        .expect("start chromium");
    assert!(
        o.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    Some(String::from_utf8_lossy(&o.stdout).into_owned())
}

/// A page as Chromium renders it holds a table and a plot, and every row of `csv` (header
/// skipped) in one table row: the text of its column `key` as a cell, and the value of its
/// column `col` (to the page's 3 decimals; `-` for an empty cell). Outside CI without Chromium
/// the file itself is read.
pub fn assert_page_has_csv_rows(page: &Path, csv: &str, key: usize, col: usize) {
    let html = std::fs::read_to_string(page).expect("the page");
    let text = dom(page).unwrap_or(html);
    assert!(
        text.contains("<table") && text.contains("<svg"),
        "no table or plot in {}",
        page.display()
    );
    let cells_of = |row: &str| -> Vec<String> {
        row.split("<td>")
            .skip(1)
            .map(|c| c[..c.find("</td>").unwrap_or(c.len())].to_string())
            .collect()
    };
    let rows: Vec<Vec<String>> = text.split("<tr>").skip(1).map(cells_of).collect();
    for line in csv.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        let want = cells[col].parse::<f64>().ok();
        let found = rows.iter().any(|r| {
            r.iter().any(|c| c == cells[key])
                && r.iter().any(|c| match want {
                    Some(v) => c.parse::<f64>().is_ok_and(|x| (x - v).abs() <= 6e-4),
                    None => c == "-",
                })
        });
        assert!(
            found,
            "{}: no table row with {} and {:?} (CSV row {line})",
            page.display(),
            cells[key],
            want
        );
    }
}

/// Loads `url` in headless Chromium driven over the DevTools protocol (tests/common/browser.py,
/// standard-library Python), the network off, and runs `steps` (see that script); returns its
/// report: `values` of the evals, `errors` (console errors, exceptions, failed loads), `load_s`
/// and `failed`. `None` when Chromium is not installed (outside CI).
pub fn browse(url: &str, size: (u32, u32), steps: serde_json::Value) -> Option<serde_json::Value> {
    let chrome = chromium()?;
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("script.json");
    // a page from a file must work with the network off; a served one needs loopback
    let offline = url.starts_with("file:");
    let body = serde_json::json!({"url": url, "width": size.0, "height": size.1, "offline": offline, "steps": steps});
    std::fs::write(&script, body.to_string()).unwrap();
    let py = std::env::var("CAMREG_PYTHON").unwrap_or_else(|_| "python3".into());
    let o = std::process::Command::new(py)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/common/browser.py"))
        .arg(chrome)
        .arg(&script)
        .output()
        .expect("run tests/common/browser.py");
    assert!(
        o.status.success(),
        "browser.py failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("browser.py JSON");
    assert!(
        v["failed"].is_null(),
        "{url}: timed out waiting for {}",
        v["failed"]
    );
    Some(v)
}

/// The file URL of `page`.
pub fn file_url(page: &Path) -> String {
    format!("file://{}", page.canonicalize().unwrap().display())
}

/// Pixels of `shot` inside a CSS rectangle `[x, y, w, h]` (device scale 1) that are distance
/// colours (red or blue over white) and that are the grey of a shaded skin.
pub fn colour_counts(shot: &image::RgbImage, rect: &serde_json::Value) -> (usize, usize) {
    let r: Vec<u32> = (0..4)
        .map(|i| rect[i].as_f64().unwrap().max(0.0) as u32)
        .collect();
    let (mut coloured, mut grey) = (0, 0);
    for y in r[1]..(r[1] + r[3]).min(shot.height()) {
        for x in r[0]..(r[0] + r[2]).min(shot.width()) {
            let [red, g, b] = shot.get_pixel(x, y).0;
            if (red as i32 - b as i32).abs() > 60 && g < 235 {
                coloured += 1;
            }
            if (red as i32 - g as i32).abs() <= 3
                && (g as i32 - b as i32).abs() <= 3
                && (50..215).contains(&red)
            {
                grey += 1;
            }
        }
    }
    (coloured, grey)
}

/// True once the page's first 3D view has drawn a frame.
pub const READY: &str = "window.camregViews && camregViews.length > 0 && camregViews[0].frames > 0";
/// The first view's canvas as a CSS rectangle `[x, y, w, h]`.
pub const CANVAS_RECT: &str =
    "(function(){var r=camregViews[0].canvas.getBoundingClientRect();return [r.x,r.y,r.width,r.height];})()";

/// A page's first 3D view, in headless Chromium with the network off: no console errors, a
/// layer whose name holds each of `layers`, inside the canvas distance colours and grey skin
/// (`skin`) or else at least something other than the background, and a different picture after
/// a programmatic orbit. Nothing is checked without Chromium outside CI.
pub fn assert_view_draws(page: &Path, layers: &[&str], skin: bool) {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    let Some(r) = browse(
        &file_url(page),
        (1200, 900),
        serde_json::json!([
            {"wait": READY, "timeout": 60},
            {"eval": "camregViews[0].canvas.scrollIntoView(); 0"},
            {"sleep": 0.3},
            {"eval": CANVAS_RECT},
            {"eval": "camregViews[0].layerInfo().map(function(l){return l.name;})"},
            {"screenshot": a},
            {"eval": "camregViews[0].orbit(120, 0); 0"},
            {"sleep": 0.3},
            {"screenshot": b},
        ]),
    ) else {
        return;
    };
    assert_eq!(
        r["errors"],
        serde_json::json!([]),
        "{}: {r}",
        page.display()
    );
    // values: the scroll, the canvas rectangle, the layer names, the orbit
    let names = r["values"][2].to_string();
    for want in layers {
        assert!(
            names.contains(want),
            "{}: no {want} layer in {names}",
            page.display()
        );
    }
    let a = image::open(&a).unwrap().to_rgb8();
    let b = image::open(&b).unwrap().to_rgb8();
    let rect = &r["values"][1];
    if skin {
        let (coloured, grey) = colour_counts(&a, rect);
        assert!(
            coloured > 3_000 && grey > 3_000,
            "{}: {coloured} coloured, {grey} grey pixels in the view",
            page.display()
        );
    } else {
        // the viewer's background is #f4f4f4
        let (x0, y0) = (
            rect[0].as_f64().unwrap() as u32,
            rect[1].as_f64().unwrap() as u32,
        );
        let (w, h) = (
            rect[2].as_f64().unwrap() as u32,
            rect[3].as_f64().unwrap() as u32,
        );
        let drawn = (y0..(y0 + h).min(a.height()))
            .flat_map(|y| (x0..(x0 + w).min(a.width())).map(move |x| (x, y)))
            .filter(|&(x, y)| a.get_pixel(x, y).0.iter().any(|&c| c.abs_diff(244) > 20))
            .count();
        assert!(
            drawn > 3_000,
            "{}: {drawn} pixels drawn in the view",
            page.display()
        );
    }
    let changed = a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count();
    assert!(
        changed > 10_000,
        "{}: the orbit changed {changed} pixels",
        page.display()
    );
}

/// An experiment's page draws its worst run in 3D: the exemplar's registration, scored again
/// here against its truth, has the worst row's mean TRE (`worst_tre_mm`), and the page's view
/// draws the CT skin, the registered cloud, the targets and `layers`.
pub fn assert_shows_the_worst(
    page: &camreg::eval::report::Report,
    worst: Option<&camreg::eval::Exemplar>,
    worst_tre_mm: f64,
    layers: &[&str],
) {
    let ex = worst.expect("an exemplar run");
    let r = ex.registration.as_ref().expect("a registration");
    let truth: Vec<_> = ex.targets_ct.iter().map(|t| ex.base_from_ct * t).collect();
    let tre = camreg::metrics::tre(&ex.targets_ct, &truth, &r.ct_from_base.inverse()).unwrap();
    assert!(
        (tre.stats.mean_mm - worst_tre_mm).abs() < 1e-9,
        "exemplar TRE {} against the worst row's {worst_tre_mm}",
        tre.stats.mean_mm
    );
    assert!(page.has_view(), "no 3D view on the page");
    let dir = tempfile::tempdir().unwrap();
    let path = page.write(dir.path(), false).unwrap();
    assert!(std::fs::read_to_string(&path)
        .unwrap()
        .contains("The worst"));
    let mut want = vec!["CT skin", "registered cloud", "targets"];
    want.extend_from_slice(layers);
    assert_view_draws(&path, &want, true);
}
