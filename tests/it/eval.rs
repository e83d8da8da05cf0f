//! `camreg eval`: the experiments of seed `002` run small, their files and their numbers.

use crate::common;

use camreg::eval::{images, ImagesParams};
use camreg::sim::rgbd::RgbdParams;
use common::{camreg, read_json, s, stderr};

#[test]
fn more_images_cover_more_of_the_head_and_register_repeatably() {
    let p = ImagesParams {
        capture: RgbdParams {
            width: 320,
            height: 240,
            ..Default::default()
        },
        repeats: 2,
        seed: 5,
    };
    let mut done = 0;
    let (rows, worst) = images(&[6, 14], &p, || done += 1).unwrap();
    assert_eq!((rows.len(), done), (2, 4));
    let worst_tre = rows
        .iter()
        .flat_map(|r| &r.tre_mm)
        .fold(0.0, |a, &b| b.max(a));
    common::assert_shows_the_worst(
        &camreg::eval::pages::images_page(&rows, worst.as_ref()).unwrap(),
        worst.as_ref(),
        worst_tre,
        &["cameras"],
    );
    let views = worst.as_ref().map_or(0, |w| w.cameras.len());
    assert!(views == 6 || views == 14, "{views} cameras");
    for r in &rows {
        println!(
            "{} views: TRE {:?} mm, repeatability {:.3} mm, completeness {:?}, verdicts {:?}",
            r.views, r.tre_mm, r.repeatability_mm, r.completeness, r.verdicts
        );
        assert_eq!(r.tre_mm.len(), 2);
        // scored against the simulation's truth (default noise: robot, hand-eye, depth)
        assert!(r.tre_mm.iter().all(|&t| t < 1.5), "{:?}", r.tre_mm);
        assert!(r.repeatability_mm.is_finite() && r.repeatability_mm < 1.0);
        assert!(r.completeness.iter().all(|&c| c > 0.3 && c <= 1.0));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&rows[1].completeness) > mean(&rows[0].completeness),
        "14 views should see more of the head than 6"
    );
    assert!(images(&[], &p, || {}).is_err());
}

#[test]
fn eval_commands_write_json_and_csv_and_refuse_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pos");
    let args = [
        "eval",
        "positions",
        "--untilted",
        "--methods",
        "mark",
        "--out",
        s(&out),
        "-q",
    ];
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = read_json(&out.join("positions.json"));
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for r in rows {
        assert_eq!(r["verdict"], "ok");
        assert!(r["fine_tre_mm"].as_f64().unwrap() < 1.0);
    }
    let csv = std::fs::read_to_string(out.join("positions.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5);
    assert!(csv.starts_with("position,roll_deg,yaw_deg,method,verdict"));
    // its page, rendered, has a row per CSV row (fine TRE, column 7)
    common::assert_page_has_csv_rows(&out.join("index.html"), &csv, 0, 7);
    common::assert_view_draws(
        &out.join("index.html"),
        &["CT skin", "registered cloud"],
        true,
    );
    // a second run does not replace the results
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("exists"), "{}", stderr(&o));

    let out = dir.path().join("stab");
    let o = camreg(&[
        "eval",
        "stability",
        "--runs",
        "3",
        "--positions",
        "prone",
        "--out",
        s(&out),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = read_json(&out.join("stability.json"));
    let row = &v["rows"][0];
    assert_eq!(row["position"], "prone");
    assert_eq!(row["samples"].as_array().unwrap().len(), 3);
    assert!(row["fine_tre_mm"]["max"].as_f64().unwrap() < 2.0);
    let csv = std::fs::read_to_string(out.join("stability.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4);
    common::assert_page_has_csv_rows(&out.join("index.html"), &csv, 0, 7);
}

/// Seed 003's two criteria: with no calibration error the reconstruction is where its shape
/// is (localisation = representation, both at the depth noise); calibration errors move it
/// more than they deform it.
#[test]
fn calibration_errors_move_the_reconstruction_more_than_they_deform_it() {
    use camreg::eval::{representation, ErrorLevel};
    let capture = RgbdParams {
        width: 320,
        height: 240,
        ..Default::default()
    };
    let (rows, worst) = representation(
        &[ErrorLevel::scaled(0.0), ErrorLevel::scaled(5.0)],
        &capture,
        3,
        || {},
    )
    .unwrap();
    // the page draws the level that errs most: its head points where the reconstruction put
    // them, against the true head in the base frame
    let ex = worst.as_ref().unwrap();
    assert!(ex.registration.is_none());
    assert_eq!(ex.cloud.len(), rows[1].points);
    let page = camreg::eval::pages::representation_page(&rows, worst.as_ref()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = page.write(dir.path(), false).unwrap();
    common::assert_view_draws(
        &path,
        &["true head", "reconstructed head", "targets", "cameras"],
        true,
    );
    for r in &rows {
        println!(
            "hand-eye {:.2} mm / {:.3}°: {} points, representation RMSE {:.3} mm, localisation {:.3} mm",
            r.hand_eye_error_mm, r.hand_eye_error_deg, r.points, r.representation.rms_mm, r.localisation.rms_mm
        );
        assert!(r.points > 1000);
        // aligning can only bring the points closer to the true surface (up to the difference
        // between the point-to-plane cost ICP minimises and the distances measured)
        assert!(r.representation.rms_mm <= r.localisation.rms_mm + 0.005);
    }
    let (exact, off) = (&rows[0], &rows[1]);
    // per-pixel depth noise at 350 mm is about 0.3 mm sd; fusion averages it down
    assert!(exact.localisation.rms_mm < 0.3, "{:?}", exact.localisation);
    assert!(exact.localisation.rms_mm - exact.representation.rms_mm < 0.02);
    assert!(off.localisation.rms_mm > exact.localisation.rms_mm + 0.5);
    assert!(off.localisation.rms_mm - off.representation.rms_mm > 0.1);
    assert!(representation(&[], &capture, 3, || {}).is_err());
}

/// `camreg eval error-budget ARGS --out OUT -q`, which must succeed; prints its summary lines.
fn run_error_budget(out: &std::path::Path, args: &[&str]) {
    let o = camreg(
        &[
            &["eval", "error-budget"][..],
            args,
            &["--out", s(out), "-q"],
        ]
        .concat(),
    );
    assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
}

/// `camreg eval error-budget` run short (24 runs at 240×180): its files, and the prediction
/// judged as the full experiment judges it, with bounds loosened for the small sample (the
/// 100-run figures are in BENCHMARKS.md).
#[test]
fn error_budget_predictions_track_the_truth_over_simulated_calibrations() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("budget");
    run_error_budget(
        &out,
        &[
            "--capture",
            "rgbd",
            "--runs",
            "24",
            "--width",
            "240",
            "--height",
            "180",
            "--seed",
            "3",
        ],
    );
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("run,path,target,predicted_mm,bound95_mm,true_mm,median_mm")
    );
    let rows: Vec<Vec<f64>> = lines
        .inspect(|l| assert_eq!(l.split(',').nth(1), Some("rgbd"), "{l}"))
        .map(|l| l.split(',').skip(3).map(|v| v.parse().unwrap()).collect())
        .collect();
    let summary = &read_json(&out.join("summary.json"))["summary"];
    assert_eq!(summary.as_object().unwrap().len(), 1, "{summary}");
    let s = &summary["rgbd"];
    eprintln!("{s}");
    assert_eq!(s["failed"], 0);
    assert_eq!(s["flagged"], 0, "a registration rejected by its verdict");
    assert_eq!(rows.len(), 24 * 13);
    assert_eq!(s["targets"].as_u64().unwrap() as usize, rows.len());
    // the summary follows from the rows
    let covered = rows.iter().filter(|r| r[2] <= r[1]).count() as f64 / rows.len() as f64;
    assert!((covered - s["coverage95"].as_f64().unwrap()).abs() < 1e-12);
    // a right RMS prediction: true/predicted RMS near 1, true/predicted median near 1
    for key in ["rms_ratio", "median_ratio_to_median"] {
        let v = s[key].as_f64().unwrap();
        assert!((0.7..1.4).contains(&v), "{key} {v}");
    }
    assert!((0.85..=1.0).contains(&covered), "coverage {covered}");
    let rho = s["spearman"].as_f64().unwrap();
    assert!(rho >= 0.6, "{rho}");
    // the perfect-predictor reference: ordered quantiles, and the prediction near its range
    let perfect: Vec<f64> = s["spearman_perfect"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(perfect[1] <= perfect[0] && perfect[0] <= perfect[2] && perfect[2] <= 1.0);
    assert!(rho >= perfect[1] - 0.15, "{rho} against {perfect:?}");
    // the calibrations vary enough that the true error spans a decade
    let (lo, hi) = (
        s["true_rms_min_mm"].as_f64().unwrap(),
        s["true_rms_max_mm"].as_f64().unwrap(),
    );
    assert!(hi > 5.0 * lo, "{lo}–{hi} mm");
    // the page as Chromium renders it (the file itself without Chromium, outside CI)
    let page = out.join("index.html");
    let html = common::dom(&page).unwrap_or_else(|| std::fs::read_to_string(&page).unwrap());
    assert!(
        html.contains("<svg") && html.contains("predicted against true") && html.contains("<table"),
        "page lacks its plot or table"
    );
    // its 3D view draws the run whose prediction fell shortest of the truth
    let runs = read_json(&out.join("summary.json"))["runs"].clone();
    let ratio = |r: &serde_json::Value| {
        r["true_rms_mm"].as_f64().unwrap() / r["predicted_rms_mm"].as_f64().unwrap()
    };
    let worst = runs
        .as_array()
        .unwrap()
        .iter()
        .max_by(|a, b| ratio(a).total_cmp(&ratio(b)))
        .unwrap();
    let text = std::fs::read_to_string(&page).unwrap();
    assert!(
        text.contains(&format!("understated most: run {},", worst["run"])),
        "the view is not of run {}",
        worst["run"]
    );
    common::assert_view_draws(
        &page,
        &["CT skin", "registered cloud", "targets", "cameras"],
        true,
    );
}

/// `camreg eval error-budget --capture both` run short (4 runs a path): the RGB runs go
/// through the stereo at 640 × 480, each path is summarised apart in `summary.json` and on the
/// page, `runs.csv` names each row's path, and the RGB prediction holds its truth (bounds loose
/// for 4 runs; the 100-run figures are in BENCHMARKS.md).
#[test]
fn error_budget_judges_the_rgb_and_rgbd_paths_apart() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("budget");
    run_error_budget(
        &out,
        &[
            "--capture",
            "both",
            "--runs",
            "4",
            "--width",
            "240",
            "--height",
            "180",
            "--seed",
            "5",
        ],
    );
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let paths: Vec<&str> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1))
        .collect();
    for path in ["rgbd", "rgb"] {
        assert_eq!(
            paths.iter().filter(|p| **p == path).count(),
            4 * 13,
            "{path}"
        );
    }
    let json = read_json(&out.join("summary.json"));
    let summary = json["summary"].as_object().unwrap();
    assert_eq!(summary.keys().collect::<Vec<_>>(), ["rgb", "rgbd"]);
    for (path, s) in summary {
        eprintln!("{path}: {s}");
        assert_eq!(s["path"], path.as_str());
        assert_eq!(
            (s["runs"].as_u64(), s["failed"].as_u64()),
            (Some(4), Some(0)),
            "{s}"
        );
    }
    let rgb = &summary["rgb"];
    assert_eq!(rgb["flagged"], 0, "{rgb}");
    let v = rgb["rms_ratio"].as_f64().unwrap();
    assert!((0.5..2.0).contains(&v), "RGB RMS ratio {v}");
    let c = rgb["coverage95"].as_f64().unwrap();
    assert!(c >= 0.75, "RGB coverage {c}");
    // each run states its intrinsics error and the sd it was drawn from; RGB renders at 640 px
    for r in json["runs"].as_array().unwrap() {
        let (sd, e) = (
            r["principal_point_sd_px"].as_f64().unwrap(),
            r["principal_point_error_px"].as_f64().unwrap(),
        );
        let width = if r["path"] == "rgb" { 640.0 } else { 240.0 };
        assert!((0.1..=1.5).contains(&(sd * 640.0 / width)), "{r}");
        assert!(e.abs() <= 5.0 * sd, "{r}");
        let f = r["focal_sd_rel"].as_f64().unwrap();
        assert!((3e-4..=3e-3).contains(&f), "{r}");
    }
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    for h in [
        "RGB-D captures (depth fusion)",
        "RGB captures (multi-view stereo)",
    ] {
        assert!(page.contains(h), "page lacks {h}");
    }
    assert!(page.contains("The rgb run the prediction understated most"));
}

/// The full size of the test above (issue 38's checks): 200 runs on each path with a seed no
/// default test uses (at 100 the coverage's sampling error, ±2.5 % with the 13 targets of a run
/// moving together, is as wide as half the window it is judged in). Per path: the median of true over predicted median error in [0.8, 1.25]
/// (true over predicted RMS is 0.67–0.89 for a right prediction, so it is reported, not
/// judged); the 95 % bound covering 90–99 % of the targets; Spearman inside the 5–95 % range
/// a perfect predictor scores on the same runs; of the runs beyond the 2 mm tolerance at a
/// target at most 5 % `ok` (or, when that is less than a run, no more than a perfect
/// predictor lets through 19 times in 20: `over_tolerance_ok_perfect`); at most 2 % false `moved`/`anatomy_mismatch`/`mirrored`; and the
/// gross failures the verdict rejects (the RGB path's come from a mark the stereo did not
/// reconstruct) bounded.
#[test]
#[ignore = "full size (200 runs a path, ≈ 30 min): tools/long_tests.sh"]
fn error_budget_holds_on_both_paths_over_200_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("budget");
    run_error_budget(&out, &["--runs", "200", "--seed", "101"]);
    let json = read_json(&out.join("summary.json"));
    for (path, max_flagged) in [("rgbd", 16), ("rgb", 50)] {
        let s = &json["summary"][path];
        let n = |k: &str| s[k].as_u64().unwrap();
        let v = |k: &str| s[k].as_f64().unwrap();
        assert_eq!(n("runs"), 200, "{path}");
        assert!(n("failed") <= 4, "{path}: {s}");
        assert!(n("flagged") <= max_flagged, "{path}: {s}");
        let m = v("median_ratio_to_median");
        assert!((0.8..=1.25).contains(&m), "{path}: median ratio {m}");
        let c = v("coverage95");
        assert!((0.90..=0.99).contains(&c), "{path}: coverage {c}");
        let rho = v("spearman");
        let perfect = &s["spearman_perfect"];
        let (lo, hi) = (perfect[1].as_f64().unwrap(), perfect[2].as_f64().unwrap());
        assert!(
            (lo..=hi).contains(&rho),
            "{path}: Spearman {rho} outside {lo}–{hi}"
        );
        // the drawn errors span the range the budget must judge, past the tolerance
        let (lo, hi) = (v("true_rms_min_mm"), v("true_rms_max_mm"));
        assert!(lo < 0.2 && hi > 2.0, "{path}: true RMS {lo}–{hi} mm");
        assert!(n("over_tolerance") >= 3, "{path}: {s}");
        // at most 5 %, or what a perfect predictor lets through 19 times in 20 when fewer
        // runs come near the tolerance than make 5 % a whole run
        let perfect = s["over_tolerance_ok_perfect"][1].as_f64().unwrap() as u64;
        let allowed = (n("over_tolerance") / 20).max(perfect);
        assert!(
            n("over_tolerance_ok") <= allowed,
            "{path}: {} of {} runs beyond the tolerance ok (allowed {allowed})",
            n("over_tolerance_ok"),
            n("over_tolerance")
        );
        assert!(
            n("false_alarms") <= 2,
            "{path}: {} false alarms",
            n("false_alarms")
        );
    }
}

/// `eval images` and `eval representation` run small through the CLI: each writes its page,
/// and the page Chromium renders has a plot and a table row per CSV row (issue 21).
#[test]
fn images_and_representation_write_pages_with_their_rows() {
    let dir = tempfile::tempdir().unwrap();
    // experiment, its options, the CSV column keying a row and the column of a value
    let runs: [(&str, &[&str], usize, usize); 3] = [
        // views, repeatability
        ("images", &["--views", "6,10", "--repeats", "1"], 0, 4),
        // points, representation RMSE
        ("representation", &["--levels", "0,3"], 4, 5),
        // views, accuracy (the all-view reference and one subset)
        (
            "completeness",
            &[
                "--of",
                "12",
                "--views",
                "6",
                "--repeats",
                "1",
                "--level",
                "0",
            ],
            0,
            4,
        ),
    ];
    for (what, options, key, col) in runs {
        let out = dir.path().join(what);
        let small = ["--width", "320", "--height", "240", "--out", s(&out), "-q"];
        let o = camreg(&[&["eval", what][..], options, &small].concat());
        assert_eq!(o.status.code(), Some(0), "{what}: {}", stderr(&o));
        let csv = std::fs::read_to_string(out.join(format!("{what}.csv"))).unwrap();
        assert_eq!(csv.lines().count(), 3, "{what}");
        common::assert_page_has_csv_rows(&out.join("index.html"), &csv, key, col);
    }
}

/// Seed 002 Fig. 9 for the stereo, small: subsets of a 16-view capture against the all-view
/// reconstruction and against the true head.
#[test]
fn stereo_completeness_grows_with_the_views_against_the_reference_and_the_truth() {
    use camreg::eval::completeness::{completeness_experiment, CompletenessParams};
    use camreg::reconstruct::mvs::MvsParams;
    let p = CompletenessParams {
        capture: RgbdParams {
            views: 16,
            width: 480,
            height: 360,
            seed: 3,
            // exact poses, as `camreg eval completeness` has them
            robot_noise_mm: 0.0,
            robot_noise_deg: 0.0,
            hand_eye_error_mm: 0.0,
            hand_eye_error_deg: 0.0,
            ..Default::default()
        },
        mvs: MvsParams {
            level: 0,
            ..Default::default()
        },
        counts: vec![8, 10, 16],
        repeats: 2,
        seed: 5,
    };
    let dir = tempfile::tempdir().unwrap();
    let (c, worst) = completeness_experiment(&p, dir.path(), || {}).unwrap();
    let mean = |r: &camreg::eval::completeness::CompletenessRow| r.of_reference.unwrap().mean;
    for r in &c.rows {
        for run in &r.runs {
            eprintln!(
                "{} views {:?}: {:.3} of the reference, {:.3} of the visible head, {:.3} mm, {} points",
                r.views, run.views, run.of_reference, run.of_visible, run.accuracy_mm, run.points_head
            );
        }
    }
    // the reference is complete by definition, and all the views again give it exactly; with
    // exact poses the two-view round runs, at the baseline the all-view run chose
    assert_eq!(c.all.of_reference, 1.0);
    let baseline = c.two_view_baseline_deg.unwrap_or(0.0);
    assert!((10.0..25.0).contains(&baseline), "{baseline}");
    let full = &c.rows[2];
    assert_eq!(full.runs.len(), 1);
    assert_eq!(full.runs[0].of_reference, 1.0);
    assert_eq!(full.runs[0].points_head, c.all.points_head);
    assert_eq!(full.runs[0].of_visible, c.all.of_visible);
    // fewer views cover less; every subset is drawn a quarter per side of the head
    assert!(
        mean(&c.rows[0]) < mean(&c.rows[1]) && mean(&c.rows[1]) < 1.0,
        "{} {}",
        mean(&c.rows[0]),
        mean(&c.rows[1])
    );
    let sides = camreg::sim::rgbd::arc_groups(16);
    for r in &c.rows[..2] {
        assert_eq!(r.runs.len(), 2);
        assert_ne!(r.runs[0].views, r.runs[1].views, "the draws repeat");
        for run in &r.runs {
            assert_eq!(run.views.len(), r.views);
            for (g, side) in sides.iter().enumerate() {
                let k = run.views.iter().filter(|i| side.contains(*i)).count();
                let quarter = r.views / 4 + usize::from(g < r.views % 4);
                assert_eq!(k, quarter, "{:?} on {side:?}", run.views);
            }
            assert!(run.of_visible <= c.all.of_visible + 0.02);
        }
    }
    // against the truth: the stereo's head points lie on the true head (measured 0.107 mm, within 0.15 at
    // this resolution), and the views together cover most of what they see
    assert!(c.all.accuracy_mm < 0.15, "{}", c.all.accuracy_mm);
    assert!(c.all.of_visible > 0.5, "{}", c.all.of_visible);
    // the page draws the subset of the lowest completeness with its cameras
    let lowest = c
        .rows
        .iter()
        .flat_map(|r| &r.runs)
        .min_by(|a, b| a.of_reference.total_cmp(&b.of_reference))
        .unwrap();
    let ex = worst.expect("an exemplar");
    assert!(ex.registration.is_none());
    assert_eq!(ex.cloud.len(), lowest.points_head);
    assert_eq!(ex.cameras.len(), lowest.views.len());
    let page = camreg::eval::pages::completeness_page(&c, &p, Some(&ex)).unwrap();
    assert!(page.has_view());
    let path = page.write(&dir.path().join("page"), false).unwrap();
    assert!(std::fs::read_to_string(&path)
        .unwrap()
        .contains("lowest completeness"));
    common::assert_view_draws(&path, &["true head", "reconstructed head", "cameras"], true);

    // subsets the capture cannot give are clear errors, before any work
    let out = dir.path().join("bad");
    for (views, baseline, says) in [
        ("2", "0", "views a patch needs"),
        ("20", "0", "the 12 captured"),
        ("8", "95", "two-view baseline"),
    ] {
        let args = [
            "eval",
            "completeness",
            "--of",
            "12",
            "--views",
            views,
            "--two-view-baseline",
            baseline,
            "--out",
            s(&out),
            "-q",
        ];
        common::expect_error(&args, &out.join("index.html"), says);
    }
}
