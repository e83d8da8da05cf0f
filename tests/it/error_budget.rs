//! The error budget (issue 15): the predicted target error includes hand-eye, robot, intrinsics
//! and depth scale, and is checked against the simulator's truth.

use crate::common;
use common::{camreg, read_json, s, stderr};

use camreg::geometry::Point3;

/// TRE of a result file's `T_base_ct` at the simulation's targets (RMS, per target).
fn true_tre(dir: &std::path::Path, result: &serde_json::Value) -> (f64, Vec<f64>) {
    let est = camreg::io::json::iso_from_value(&result["T_base_ct"], "result").unwrap();
    let truth = camreg::io::json::read_transform(&dir.join("truth.json"), "T_base_ct").unwrap();
    let ts = camreg::io::points::read_csv(&dir.join("targets_ct.csv")).unwrap();
    let e: Vec<f64> = ts
        .iter()
        .map(|p| (est * p.position - truth * p.position).norm())
        .collect();
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    (rms, e)
}

fn simulate(dir: &std::path::Path, extra: &[&str]) {
    common::simulate_rgbd(dir, "2", extra);
}

fn register(
    dir: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> (i32, serde_json::Value) {
    let ct = dir.join("ct_skin.ply");
    let targets = dir.join("targets_ct.csv");
    let mut args = vec![
        "register",
        "--capture",
        s(dir),
        "--ct",
        s(&ct),
        "--targets",
        s(&targets),
        "--position",
        "supine",
        "--out",
        s(out),
        "-q",
    ];
    args.extend_from_slice(extra);
    let o = camreg(&args);
    let code = o.status.code().unwrap();
    assert!(code == 0 || code == 1, "{}", stderr(&o));
    (code, read_json(out))
}

/// A depth-scale bias is a source of one parameter: the linearised prediction at its stated
/// size must match the true error it causes (within 15 %), and a hand-eye offset's prediction
/// (its size spread over the axes) must hold the true error within its 95 % bound.
#[test]
fn the_budget_tracks_the_error_each_source_causes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("depth");
    simulate(
        &d,
        &[
            "--depth-scale-error",
            "0.005",
            "--hand-eye-error-mm",
            "0",
            "--hand-eye-error-deg",
            "0",
            "--robot-noise-mm",
            "0",
            "--robot-noise-deg",
            "0",
        ],
    );
    let (code, r) = register(&d, &d.join("result.json"), &["--max-tre-mm", "10"]);
    let (tre, _) = true_tre(&d, &r);
    let p = &r["predicted_error"];
    let predicted = p["total_tre_mm"].as_f64().unwrap();
    let depth = p["budget_mm"]["depth"].as_f64().unwrap();
    eprintln!(
        "depth scale 0.5 %: true TRE {tre:.3} mm, predicted {predicted:.3} (depth {depth:.3})"
    );
    assert!(tre > 0.5, "the bias should move the head: {tre}");
    assert!((predicted / tre - 1.0).abs() < 0.15, "{predicted} vs {tre}");
    assert!(depth > 0.95 * predicted);
    assert_eq!(code, 0);
    assert!(
        p["assumed"].as_array().unwrap().is_empty(),
        "{}",
        p["assumed"]
    );

    let h = dir.path().join("handeye");
    simulate(
        &h,
        &["--hand-eye-error-mm", "2", "--hand-eye-error-deg", "0.3"],
    );
    let (_, r) = register(&h, &h.join("result.json"), &[]);
    let (tre, per) = true_tre(&h, &r);
    let p = &r["predicted_error"];
    let predicted = p["total_tre_mm"].as_f64().unwrap();
    eprintln!("hand-eye 2 mm / 0.3°: true TRE {tre:.3} mm, predicted {predicted:.3}");
    assert!(
        (0.6..1.6).contains(&(predicted / tre)),
        "{predicted} vs {tre}"
    );
    let targets = p["per_target"].as_array().unwrap();
    assert_eq!(targets.len(), per.len());
    for (t, e) in targets.iter().zip(&per) {
        assert!(t["name"].as_str().unwrap().starts_with('T'));
        assert!(*e <= t["bound95_mm"].as_f64().unwrap(), "{t} vs true {e}");
    }
    // over the tolerance: a named verdict and exit code 1
    let (code, r) = register(
        &h,
        &h.join("tight.json"),
        &["--max-tre-mm", "0.5", "--force"],
    );
    assert_eq!(code, 1);
    assert_eq!(r["verdict"], "exceeds_tolerance");
    assert!(
        r["warnings"].to_string().contains("hand_eye"),
        "{}",
        r["warnings"]
    );
}

/// A capture whose manifest states no uncertainty still registers, and names what it assumed;
/// `camreg position` carries the budget to the plan's entry and target.
#[test]
fn missing_uncertainty_is_assumed_and_named_and_the_plan_gets_its_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("cap");
    simulate(&d, &[]);
    let path = d.join("manifest.json");
    let mut m: serde_json::Value = read_json(&path);
    m.as_object_mut().unwrap().remove("uncertainty");
    std::fs::write(&path, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    let out = d.join("result.json");
    // the assumed intrinsics (2 px principal point) put the 95 % bound past the default 2 mm
    let (code, r) = register(&d, &out, &["--max-tre-mm", "10"]);
    assert_eq!(code, 0, "{}", r["warnings"]);
    let assumed = r["predicted_error"]["assumed"].to_string();
    for source in ["robot", "hand-eye", "intrinsics", "depth scale"] {
        assert!(assumed.contains(source), "{source} not in {assumed}");
    }
    let budget = &r["predicted_error"]["budget_mm"];
    assert!(budget["hand_eye"].as_f64().unwrap() > budget["fit"].as_f64().unwrap());

    // position: the predicted error at the entry and the target of a trajectory
    let t = &camreg::io::points::read_csv(&d.join("targets_ct.csv")).unwrap()[0].position;
    let entry = Point3::new(t.x, t.y, t.z + 80.0);
    let plan = dir.path().join("plan.json");
    std::fs::write(
        &plan,
        serde_json::json!({"entry_ct": [entry.x, entry.y, entry.z], "target_ct": [t.x, t.y, t.z], "standoff_mm": 20.0}).to_string(),
    )
    .unwrap();
    let tool = dir.path().join("tool.json");
    std::fs::write(
        &tool,
        serde_json::json!({"T_flange_tool": [[1,0,0,0],[0,1,0,0],[0,0,1,150],[0,0,0,1]]})
            .to_string(),
    )
    .unwrap();
    let goal = dir.path().join("goal.json");
    let o = camreg(&[
        "position",
        "--registration",
        s(&out),
        "--tool",
        s(&tool),
        "--plan",
        s(&plan),
        "--out",
        s(&goal),
        "-q",
    ]);
    assert!(o.status.code().unwrap() <= 1, "{}", stderr(&o));
    let g = read_json(&goal);
    let pe = g["predicted_error"].as_array().unwrap();
    assert_eq!(pe[0]["name"], "entry");
    assert_eq!(pe[1]["name"], "target");
    // the target is one of the registration's own targets: the same prediction
    let own = r["predicted_error"]["per_target"][0]["predicted_mm"]
        .as_f64()
        .unwrap();
    assert!((pe[1]["predicted_mm"].as_f64().unwrap() - own).abs() < 1e-9);
}

/// The demo prints the whole budget's prediction, within ±30 % of its true TRE.
#[test]
fn the_demo_prediction_is_within_30_percent_of_its_true_tre() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = camreg(&["demo", "--out", s(&out), "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("predicted TRE"), "{text}");
    let r = read_json(&out.join("result.json"));
    let tre = r["score_against_truth"]["tre_rms_mm"].as_f64().unwrap();
    let predicted = r["predicted_error"]["total_tre_mm"].as_f64().unwrap();
    eprintln!("demo: true {tre:.3} mm, predicted {predicted:.3} mm");
    assert!((predicted / tre - 1.0).abs() <= 0.3, "{predicted} vs {tre}");
}

/// RGB captures through the stereo (issue 38): with exact poses the stereo's own matching
/// error is the budget, with 0.5 mm / 0.08° robot noise the poses are; in both the truth lies
/// inside every target's 95 % bound, the bound is not a blanket (within 6× the worst true
/// error), and the budget triangulates from the stereo's own patch views.
#[test]
fn rgb_captures_hold_their_truth_inside_the_bound_with_exact_and_noisy_poses() {
    let dir = tempfile::tempdir().unwrap();
    for (name, seed, mm, deg) in [("exact", "5", "0", "0"), ("noisy", "11", "0.5", "0.08")] {
        let d = common::simulate(
            &dir.path().join(name),
            &[
                "--seed",
                seed,
                "--robot-noise-mm",
                mm,
                "--robot-noise-deg",
                deg,
                "--hand-eye-error-mm",
                "0",
                "--hand-eye-error-deg",
                "0",
            ],
        );
        let (code, r) = register(&d, &d.join("result.json"), &["--max-tre-mm", "10"]);
        let (tre, per) = true_tre(&d, &r);
        let p = &r["predicted_error"];
        let bounds: Vec<f64> = p["per_target"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["bound95_mm"].as_f64().unwrap())
            .collect();
        let worst = per.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "{name}: true {tre:.3} (max {worst:.3}) mm, predicted {:.3}, bound {:.3}, {}",
            p["total_tre_mm"], p["bound95_mm"], p["budget_mm"]
        );
        assert_eq!((code, r["verdict"].as_str()), (0, Some("ok")), "{name}");
        assert_eq!(bounds.len(), per.len());
        for (i, (e, b)) in per.iter().zip(&bounds).enumerate() {
            assert!(
                e <= b,
                "{name}: target {i}: true {e:.3} mm outside its bound {b:.3}"
            );
        }
        let bound = p["bound95_mm"].as_f64().unwrap();
        assert!(
            bound <= 6.0 * worst,
            "{name}: bound {bound:.3} mm, worst {worst:.3}"
        );
        assert!(
            p["assumed"].as_array().unwrap().iter().any(|a| a
                .as_str()
                .is_some_and(|a| a.starts_with("stereo: each point"))),
            "{name}: {}",
            p["assumed"]
        );
    }
}
